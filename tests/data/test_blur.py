"""The linear motion blur m(Z): kernels against pyblur, per-sample batching, borders, sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bdtrack.data.blur import (
    KINDS,
    LENGTHS,
    angles_for,
    line_kernel,
    motion_blur,
    random_motion_blur,
    sample_blur_params,
)

FAMILY = [(n, float(a), k) for n in LENGTHS for a in angles_for(n) for k in KINDS]


def test_family_size_and_angle_sets() -> None:
    assert len(FAMILY) == 3 * (4 + 8 + 12 + 16)
    np.testing.assert_allclose(angles_for(3), [0, 45, 90, 135])
    np.testing.assert_allclose(angles_for(9)[:3], [0, 11.25, 22.5])


@pytest.mark.parametrize(("length", "angle", "kind"), FAMILY)
def test_kernel_sums_to_one_and_is_a_line_average(length: int, angle: float, kind: str) -> None:
    k = line_kernel(length, angle, kind)
    assert k.shape == (length, length) and k.dtype == np.float32
    assert k.sum() == pytest.approx(1.0, abs=1e-6)
    cells = np.count_nonzero(k)
    np.testing.assert_allclose(k[k > 0], 1.0 / cells)
    c = length // 2
    assert k[c, c] > 0  # every line goes through the centre
    assert cells == (length if kind == "full" else c + 1)


def test_known_kernels() -> None:
    np.testing.assert_array_equal(line_kernel(3, 0, "full") > 0, [[0, 0, 0], [1, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(line_kernel(3, 90, "full") > 0, [[0, 1, 0], [0, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(line_kernel(3, 45, "full") > 0, [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
    np.testing.assert_array_equal(line_kernel(5, 0, "right") > 0, _row(5, 2, 2, 4))
    np.testing.assert_array_equal(line_kernel(5, 0, "left") > 0, _row(5, 2, 0, 2))
    np.testing.assert_array_equal(line_kernel(5, 90, "right") > 0, _row(5, 2, 0, 2).T)  # up: rows 0..2


def _row(n: int, r: int, c0: int, c1: int) -> np.ndarray:
    out = np.zeros((n, n), bool)
    out[r, c0 : c1 + 1] = True
    return out


def test_kernels_equal_pyblur_for_the_whole_family() -> None:
    """pyblur's kernel factory and its PIL path (a delta image blurred by ``linear_motion_blur``)."""
    pyblur = pytest.importorskip("pyblur")
    from PIL import Image

    kernel_factory = getattr(getattr(pyblur, "_kernels", None), "line_kernel", None)
    delta = np.zeros((31, 31), np.uint8)
    delta[15, 15] = 255
    ours_delta = torch.zeros(len(FAMILY), 1, 31, 31)
    ours_delta[:, 0, 15, 15] = 1.0
    blurred = motion_blur(ours_delta, *zip(*FAMILY, strict=True))
    for b, (n, a, kind) in enumerate(FAMILY):
        ours = line_kernel(n, a, kind)
        if kernel_factory is not None:
            np.testing.assert_allclose(ours, kernel_factory(n, a, kind), atol=1e-7, err_msg=f"{(n, a, kind)}")
        theirs = np.asarray(pyblur.linear_motion_blur(Image.fromarray(delta), n, a, kind), dtype=np.float64)
        # The image's centre 9×9: pyblur truncates 255/cells to uint8, and pads with white only at the edges.
        window = blurred[b, 0, 11:20, 11:20].numpy()
        np.testing.assert_array_equal(window > 0, theirs[11:20, 11:20] > 0, err_msg=f"{(n, a, kind)}")
        np.testing.assert_allclose(window, theirs[11:20, 11:20] / 255.0, atol=1.01 / 255, err_msg=f"{(n, a, kind)}")


def test_convolution_direction_right_line_smears_towards_plus_x() -> None:
    img = torch.zeros(1, 1, 9, 9)
    img[0, 0, 4, 4] = 1.0
    out = motion_blur(img, [5], [0.0], ["right"])[0, 0]
    np.testing.assert_allclose(out[4, 4:7].numpy(), [1 / 3] * 3, atol=1e-6)
    assert out[4, :4].abs().sum() == 0


def test_batch_gets_per_sample_kernels_same_on_every_channel() -> None:
    g = torch.Generator().manual_seed(0)
    images = torch.rand(4, 3, 20, 24, generator=g)
    lengths, angles, kinds = [3, 9, 5, 7], [45.0, 11.25, 90.0, 150.0], ["full", "left", "right", 0]
    out = motion_blur(images, lengths, angles, kinds)
    for b in range(4):
        single = motion_blur(images[b : b + 1], lengths[b : b + 1], angles[b : b + 1], kinds[b : b + 1])
        torch.testing.assert_close(out[b : b + 1], single)
        # the same kernel on each channel: blurring channel c alone gives channel c
        for c in range(3):
            alone = motion_blur(images[b : b + 1, c : c + 1], lengths[b : b + 1], angles[b : b + 1], kinds[b : b + 1])
            torch.testing.assert_close(out[b, c], alone[0, 0])
    # interior pixel against a direct sum with the kernel
    k = line_kernel(9, 11.25, "left")
    patch = images[1, 2, 10 - 4 : 10 + 5, 12 - 4 : 12 + 5].numpy()
    assert out[1, 2, 10, 12].item() == pytest.approx(float((patch * k[::-1, ::-1]).sum()), abs=1e-5)


def test_replicate_border_keeps_a_flat_image_flat_and_range() -> None:
    flat = torch.full((2, 3, 16, 16), 0.7)
    out = random_motion_blur(flat, torch.Generator().manual_seed(1))
    torch.testing.assert_close(out, flat)
    x = torch.rand(8, 3, 16, 16)
    y = random_motion_blur(x, torch.Generator().manual_seed(2))
    assert y.shape == x.shape and y.dtype == x.dtype and y.min() >= 0 and y.max() <= 1


def test_random_blur_is_seeded_and_matches_sampled_params() -> None:
    x = torch.rand(16, 3, 24, 24, generator=torch.Generator().manual_seed(3))
    a = random_motion_blur(x, torch.Generator().manual_seed(7))
    b = random_motion_blur(x, torch.Generator().manual_seed(7))
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    lengths, angles, kinds = sample_blur_params(16, torch.Generator().manual_seed(7))
    torch.testing.assert_close(a, motion_blur(x, lengths, angles, kinds))
    assert not torch.equal(a, random_motion_blur(x, torch.Generator().manual_seed(8)))


def test_sampled_params_cover_the_family_uniformly_per_level() -> None:
    lengths, angles, kinds = sample_blur_params(8000, torch.Generator().manual_seed(0), "cpu")
    assert lengths.dtype == torch.int64 and angles.dtype == torch.float32 and kinds.dtype == torch.int64
    for n in LENGTHS:
        frac = (lengths == n).float().mean().item()
        assert abs(frac - 0.25) < 0.03
        sel = angles[lengths == n].numpy()
        assert set(np.round(sel, 4)) <= set(np.round(angles_for(n), 4))
        counts = np.array([(np.abs(sel - v) < 1e-3).sum() for v in angles_for(n)])
        assert counts.min() > 0.6 * counts.mean()
    assert all(abs((kinds == k).float().mean().item() - 1 / 3) < 0.03 for k in range(3))


def test_bad_inputs_are_named() -> None:
    with pytest.raises(ValueError, match="length 4 is not a positive odd number"):
        line_kernel(4, 0, "full")
    with pytest.raises(ValueError, match="kind 'up' is not one of full, right, left"):
        line_kernel(3, 0, "up")
    with pytest.raises(ValueError, match="batch of 2 images but 1 lengths"):
        motion_blur(torch.zeros(2, 3, 8, 8), [3], [0.0], ["full"])
    with pytest.raises(ValueError, match=r"\(B, C, H, W\) batch"):
        random_motion_blur(torch.zeros(3, 8, 8))


def test_bf16_input_stays_bf16() -> None:
    x = torch.rand(2, 3, 16, 16).to(torch.bfloat16)
    out = random_motion_blur(x, torch.Generator().manual_seed(0))
    assert out.dtype == torch.bfloat16


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_gpu_matches_cpu() -> None:
    x = torch.rand(8, 3, 32, 32)
    cpu = random_motion_blur(x, torch.Generator().manual_seed(5))
    gpu = random_motion_blur(x.cuda(), torch.Generator().manual_seed(5))
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-5, rtol=1e-5)
