"""``render`` frozen: short scenes give the same JPEG frames, boxes, geometry and target alpha, byte for byte,
as the hashes below, recorded from ``render`` at commit df54fc3, before it was split into steps (a change that
reorders the noise draws, or any arithmetic, changes them). The sampled cases cover bystanders, look-alikes,
occluders (partial and full), a target leaving the frame, motion blur, cloud shadows, vignetting and sensor
noise; the hand-built ones a target crossing the frame edge under a tree beside a look-alike, with clouds, white
balance and noise, and the same scene with no lighting and no noise. The frame hashes are of the JPEG bytes
(recorded with OpenCV 5.1.0 and NumPy 2.4.6; other versions may encode differently), one set per pair of
NumPy SIMD family (its sin, cos and exp differ in the last bits between AVX-512 and AVX2) and OpenBLAS kernel
family (its matrix products round differently between its AVX-512 and AVX2 kernels)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tests.data import synth_helpers as sh
from tests.data.synth_helpers import digest, recorded

from bdtrack.data.synth.render import Rendered, render
from bdtrack.data.synth.scene import Cloud, Lighting, ScenePlan, sample_scene, sequence_name, sequence_rng
from bdtrack.data.synth.targets import Actor, GroundPath
from bdtrack.data.synth.writer import SynthSettings

# Per (NumPy, OpenBLAS) family (synth_helpers.simd_family): (avx512, avx512) recorded on the Xeon from render
# at df54fc3; (avx2, avx2) on the AVX2-only EPYC 25/1 from the code that gave the Xeon's (commit 1e7961d);
# (avx512, avx2) on the AVX-512 EPYC 26/2 from the generator of 0e8938b (its render restructured in 788f4f1
# with the same hashes), which there gives the Xeon's set with OPENBLAS_CORETYPE=SkylakeX. Only the geometry
# hashes depend on the OpenBLAS kernel.
# (split, index, size, frames): (JPEG frames, boxes, geometry, target alpha) hashes
SAMPLED = {
    ("avx512", "avx512"): {
        ("test", 1, (128, 72), 24): ("a984325c0209ab22", "379d866ac624d39a", "043d2e87a96750d4", "115fe04d58f07a50"),
        ("test", 5, (128, 72), 24): ("2549bc84ced2923e", "c0980c0b0ecc4c5d", "d9b838377c12fdd4", "ad2cb3f2b40c57fc"),
        ("test", 19, (128, 72), 24): ("0bf1a58b61a4d004", "3ca01f9cc031036a", "e023cf70b640ee7c", "cb27a4b22625b1eb"),
        ("train", 5, (96, 64), 24): ("9a2c1c9522ee62bb", "d42f0a574dd5669c", "e6782f5a8cab26ae", "dfb8713d214d598a"),
    },
    ("avx2", "avx2"): {
        ("test", 1, (128, 72), 24): ("a984325c0209ab22", "39638a920bcfe978", "69650282de4ec0f6", "115fe04d58f07a50"),
        ("test", 5, (128, 72), 24): ("2549bc84ced2923e", "c0980c0b0ecc4c5d", "a8c1889e1a368c88", "ad2cb3f2b40c57fc"),
        ("test", 19, (128, 72), 24): ("c6ebe5a7b564333a", "3ca01f9cc031036a", "90b867cf9bf9eb11", "cb27a4b22625b1eb"),
        ("train", 5, (96, 64), 24): ("9a2c1c9522ee62bb", "4dd0906bafa10586", "4918626c9533e7e0", "dfb8713d214d598a"),
    },
    ("avx512", "avx2"): {
        ("test", 1, (128, 72), 24): ("a984325c0209ab22", "379d866ac624d39a", "32564fa54933470d", "115fe04d58f07a50"),
        ("test", 5, (128, 72), 24): ("2549bc84ced2923e", "c0980c0b0ecc4c5d", "a8c1889e1a368c88", "ad2cb3f2b40c57fc"),
        ("test", 19, (128, 72), 24): ("0bf1a58b61a4d004", "3ca01f9cc031036a", "90b867cf9bf9eb11", "cb27a4b22625b1eb"),
        ("train", 5, (96, 64), 24): ("9a2c1c9522ee62bb", "d42f0a574dd5669c", "9b411a47fb8fb993", "dfb8713d214d598a"),
    },
}
CASES = list(SAMPLED["avx512", "avx512"])
# The first sampled case rendered without noise and without keeping the target alpha.
SAMPLED_QUIET = {
    ("avx512", "avx512"): ("4886bd9b2233df63", "379d866ac624d39a", "043d2e87a96750d4", "a7965634a8050f55"),
    ("avx2", "avx2"): ("4886bd9b2233df63", "39638a920bcfe978", "69650282de4ec0f6", "a7965634a8050f55"),
    ("avx512", "avx2"): ("4886bd9b2233df63", "379d866ac624d39a", "32564fa54933470d", "a7965634a8050f55"),
}
# Hand-built: (JPEG frames, boxes, geometry, target alpha) hashes
BUILT = {
    ("avx512", "avx512"): {
        "edge_tree_twin_lit_noisy": ("c39a40a45fb0c61c", "843515de2fd6fdc9", "4559f48a9821876f", "f36178213119d864"),
        "edge_tree_twin_plain": ("c45eb2a30bdfa6de", "843515de2fd6fdc9", "4977e836011fc35e", "f36178213119d864"),
    },
    ("avx2", "avx2"): {
        "edge_tree_twin_lit_noisy": ("c39a40a45fb0c61c", "843515de2fd6fdc9", "1c3ef77686d70a5d", "f36178213119d864"),
        "edge_tree_twin_plain": ("c45eb2a30bdfa6de", "843515de2fd6fdc9", "ec7546e7c8835479", "f36178213119d864"),
    },
    ("avx512", "avx2"): {
        "edge_tree_twin_lit_noisy": ("c39a40a45fb0c61c", "843515de2fd6fdc9", "1c3ef77686d70a5d", "f36178213119d864"),
        "edge_tree_twin_plain": ("c45eb2a30bdfa6de", "843515de2fd6fdc9", "ec7546e7c8835479", "f36178213119d864"),
    },
}


def digests(rendered: Rendered) -> tuple[str, str, str, str]:
    g = rendered.geometry
    return digest(rendered.jpeg), digest((g.boxes, g.full_boxes)), digest(g), digest(rendered.target_alpha)


def sampled(split: str, index: int, size: tuple[int, int], frames: int) -> tuple[ScenePlan, int]:
    settings = SynthSettings(split, 7, size, frames)
    rng = sequence_rng(settings.seed, split, index)
    plan = sample_scene(rng, settings.pool(), sequence_name(split, index), size, frames, long=False)
    return plan, int(rng.integers(2**62))


def built(lit_and_noisy: bool) -> ScenePlan:
    """A look-alike beside the target, which drives under a tree and out over the right frame edge, filmed by
    a tilted camera with motion blur; optionally with clouds, vignetting, white balance and sensor noise."""
    n = 10
    lighting = Lighting(
        np.linspace(1.1, 0.7, n),
        (Cloud((-20.0, 10.0), (4.0, 0.0), 25.0, 0.4), Cloud((40.0, -20.0), (0.0, 3.0), 15.0, 0.3)),
        0.3,
        (0.95, 1.0, 1.08),
    )
    twin = Actor(
        sh.coffee_sprite((20.0, 10.0)),
        GroundPath(sh.line(n, (-10.0, 25.0), (6.0, 0.0)), np.zeros(n)),
        1.0,
        "distractor",
    )
    plan = sh.plan(
        frames=n,
        size=(128, 96),
        centres=sh.line(n, (-10.0, 0.0), (12.0, 1.0)),
        headings=np.radians(np.linspace(0.0, 30.0, n)),
        camera=sh.tilted_camera(n, sh.plan(frames=1, size=(128, 96)).intrinsics.focal, yaw_deg=10, tilt_deg=12),
        sprite=sh.coffee_sprite((20.0, 10.0)),
        occluders=[sh.tree(n, (12.0, 0.0), 12.0)],
        distractors=[twin],
        exposure=0.8,
        lighting=lighting if lit_and_noisy else None,
    )
    return dataclasses.replace(plan, noise_sigma=2.5 if lit_and_noisy else 0.0)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}{c[1]}_{c[2][0]}x{c[2][1]}_{c[3]}")
def test_a_sampled_scene_renders_the_recorded_frames_and_geometry(case):
    plan, seed = sampled(*case)
    ticks: list[int] = []
    rendered = render(plan, seed, progress=ticks.append, keep_target_alpha=True)
    assert ticks == [1] * plan.frames
    assert digests(rendered) == recorded(SAMPLED)[case]


def test_without_noise_or_alpha_a_sampled_scene_renders_the_recorded_frames():
    plan, seed = sampled(*CASES[0])
    rendered = render(plan, seed, noise=False)
    assert rendered.target_alpha == []
    assert digests(rendered) == recorded(SAMPLED_QUIET)


@pytest.mark.parametrize("name", list(BUILT["avx512", "avx512"]))
def test_a_hand_built_scene_renders_the_recorded_frames_and_geometry(name):
    plan = built(name == "edge_tree_twin_lit_noisy")
    rendered = render(plan, 11, keep_target_alpha=True)
    g = rendered.geometry
    # The paths this case is here for: the target partly and wholly out of the frame, under the tree, next to
    # the look-alike, and blurred.
    assert (g.in_frame == 0).any() and ((g.in_frame > 0) & (g.in_frame < 1)).any()
    assert (np.nan_to_num(g.occluded) > 0).any() and np.isfinite(g.distractor_distance).any()
    assert (g.blur_target > 0.5).all()
    assert digests(rendered) == recorded(BUILT)[name]
