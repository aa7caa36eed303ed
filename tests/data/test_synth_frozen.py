"""The generator's output frozen: fixed seeds give the same plans, frames and geometry, byte for byte, as the
code recorded in the hashes below (written by ``sample_scene`` and ``render`` before they were split into
steps; a change that reorders a random draw changes them). The cases cover roads, look-alikes, bystanders,
scattered trees, full and partial occlusions, a bridge and the long split's occlusions. The frame hashes
are of the JPEG bytes (recorded with OpenCV 5.1.0 and NumPy 2.4.6; other versions may encode differently),
one set per pair of NumPy SIMD family (its sin, cos and exp differ in the last bits between AVX-512 and AVX2)
and OpenBLAS kernel family (its matrix products round differently between its AVX-512 and AVX2 kernels; the
geometry goes through them)."""

from __future__ import annotations

import pytest
from tests.data.synth_helpers import digest, recorded

from bdtrack.data.synth.render import render
from bdtrack.data.synth.scene import sample_scene, sequence_name, sequence_rng
from bdtrack.data.synth.writer import SynthSettings

# (split, index, size, frames): (plan, JPEG frames, geometry, target alpha) hashes, per (NumPy, OpenBLAS)
# family (synth_helpers.simd_family): (avx512, avx512) recorded on the Xeon; (avx2, avx2) on the AVX2-only
# EPYC 25/1 from the code that gave the Xeon's (commit 1e7961d); (avx512, avx2) on the AVX-512 EPYC 26/2 from
# the generator of 0e8938b (render restructured in 788f4f1 with the same hashes), which there gives the
# Xeon's set with OPENBLAS_CORETYPE=SkylakeX.
FROZEN = {
    ("avx512", "avx512"): {
        ("test", 16, (160, 96), 40): ("e3900870861e6729", "4736af6bfd27db5f", "1a9cda71175faf4b", "38331fea4e1bf3b7"),
        ("test", 6, (160, 96), 40): ("b36c6c6f2a619828", "1135ea3d6c539aae", "61e4c2ed891a99a0", "c01922fd9ce08716"),
        ("test", 1, (320, 180), 30): ("834d79f305fff8ce", "f925b09e7f507eba", "50f1537b564f8725", "b5107b7f83440ca7"),
        ("test", 9, (320, 180), 30): ("d9b553f135d1193a", "5942e005a4557f8f", "5a33879ba09b1c9b", "2338fc02463e7c31"),
        ("long", 0, (160, 96), 500): ("3b43fdd452badcd5", "3346522cf10c8bdd", "ce35716bc49c6e02", "5e4cb5d7136230cf"),
    },
    ("avx2", "avx2"): {
        ("test", 16, (160, 96), 40): ("e3900870861e6729", "4736af6bfd27db5f", "3e8945eada3ff114", "38331fea4e1bf3b7"),
        ("test", 6, (160, 96), 40): ("bc66062e30259cb4", "1135ea3d6c539aae", "0d2ceed0522e407d", "c01922fd9ce08716"),
        ("test", 1, (320, 180), 30): ("67f595a9a860b1ef", "7ad806ece485a115", "68b3ffbb38088667", "b5107b7f83440ca7"),
        ("test", 9, (320, 180), 30): ("9f12f0da3e0586a1", "a2628c1fd62b4d03", "d5a920ea0a6f800a", "2338fc02463e7c31"),
        ("long", 0, (160, 96), 500): ("76026177381d13f0", "3346522cf10c8bdd", "a5d3a818397e5713", "5e4cb5d7136230cf"),
    },
    ("avx512", "avx2"): {
        ("test", 16, (160, 96), 40): ("e3900870861e6729", "4736af6bfd27db5f", "3e8945eada3ff114", "38331fea4e1bf3b7"),
        ("test", 6, (160, 96), 40): ("b36c6c6f2a619828", "1135ea3d6c539aae", "c571739916d3a6a7", "c01922fd9ce08716"),
        ("test", 1, (320, 180), 30): ("834d79f305fff8ce", "f925b09e7f507eba", "f44d00388ae00c2f", "b5107b7f83440ca7"),
        ("test", 9, (320, 180), 30): ("d9b553f135d1193a", "5942e005a4557f8f", "095fec7772a4c497", "2338fc02463e7c31"),
        ("long", 0, (160, 96), 500): ("3b43fdd452badcd5", "3346522cf10c8bdd", "83e3ea4a299939f3", "5e4cb5d7136230cf"),
    },
}
CASES = list(FROZEN["avx512", "avx512"])


def digests(split: str, index: int, size: tuple[int, int], frames: int) -> tuple[str, str, str, str]:
    settings = SynthSettings(split, 7, size, frames)
    rng = sequence_rng(settings.seed, split, index)
    plan = sample_scene(rng, settings.pool(), sequence_name(split, index), size, frames, long=split == "long")
    rendered = render(plan, int(rng.integers(2**62)), keep_target_alpha=True)
    return digest(plan), digest(rendered.jpeg), digest(rendered.geometry), digest(rendered.target_alpha)


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}{c[1]}_{c[2][0]}x{c[2][1]}_{c[3]}")
def test_a_fixed_seed_gives_the_recorded_plan_frames_and_geometry(case):
    assert digests(*case) == recorded(FROZEN)[case]
