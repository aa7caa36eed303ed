"""The linear motion blur m(Z) of MBRV (the paper's §3.2), as a batched torch op for CPU and GPU.

The kernel family is that of the "Cut, Paste and Learn" generator, i.e. pyblur's linear motion blur:
line length L ∈ {3, 5, 7, 9}; type ``full`` (the whole line through the centre), ``right`` (centre to
the end in the angle's direction) or ``left`` (the opposite end to the centre); angle from
``linspace(0, 180, 4·floor(L/2), endpoint=False)``, measured counter-clockwise from the +x axis with
rows growing downwards. The line runs from the centre to where it leaves the L×L square, endpoints
rounded half up, drawn with Bresenham's algorithm; the kernel is 1/n on its n cells (a box average along
the line). The kernel is a point-spread function applied by convolution (as ``scipy.signal.convolve2d``
in pyblur), so a ``right`` line smears the image towards +x.

Differences from pyblur (``linear_motion_blur``), all deliberate:

* border: replicate (pyblur pads with white, 255) [choice: the paper does not say];
* no rounding: float in, float out (pyblur truncates to uint8);
* exact angles of the discrete set (the generator truncates them with ``int()``; pyblur ≥ 1.2 then
  uses the truncated angle as is, pyblur 0.2.3 snapped it back to the set);
* no shared-state mutation (pyblur 0.2.3's half lines overwrote its table of lines in place, so after a
  ``right`` and a ``left`` call an (L, angle) entry became a one-pixel kernel: no blur).

Each sample of a batch gets its own kernel; the same kernel blurs all channels. Kernels are zero-padded
to 9×9 and applied in one grouped ``conv2d``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F

LENGTHS = (3, 5, 7, 9)
KINDS = ("full", "right", "left")
KERNEL_SIZE = 9


def angles_for(length: int) -> np.ndarray:
    """The discrete angle set of a line length, in degrees."""
    return np.linspace(0.0, 180.0, 4 * (length // 2), endpoint=False)


def _bresenham(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int]]:
    """Cells of the integer line from (r0, c0) to (r1, c1), both ends included.

    On an exact tie (the ideal line through a cell corner) neither axis wins a strict comparison, so
    only one coordinate steps; this is the convention of pyblur ≥ 1.2. ``skimage.draw.line`` resolves
    ties the other way.
    """
    cells = [(r0, c0)]
    dc, dr = abs(c1 - c0), -abs(r1 - r0)
    sc, sr = (1 if c1 > c0 else -1), (1 if r1 > r0 else -1)
    err = dc + dr
    r, c = r0, c0
    while (r, c) != (r1, c1):
        e2 = 2 * err
        if e2 > dr:
            err += dr
            c += sc
        if e2 < dc:
            err += dc
            r += sr
        cells.append((r, c))
    return cells


def line_endpoints(length: int, angle: float) -> tuple[tuple[int, int], tuple[int, int]]:
    """(row, col) of the two border cells of the line through the centre at ``angle`` degrees.

    The first is the end opposite the angle's direction, the second the end in that direction.
    """
    c = length // 2
    theta = math.radians(math.fmod(angle, 180.0))
    dr, dc = -math.sin(theta), math.cos(theta)
    t = c / max(abs(dr), abs(dc))

    def cell(sign: float) -> tuple[int, int]:
        return (
            min(max(math.floor(c + sign * t * dr + 0.5), 0), length - 1),
            min(max(math.floor(c + sign * t * dc + 0.5), 0), length - 1),
        )

    return cell(-1.0), cell(1.0)


@functools.lru_cache(maxsize=512)
def _line_kernel(length: int, angle: float, kind: str) -> np.ndarray:
    if length < 1 or length % 2 == 0:
        raise ValueError(f"motion blur length {length} is not a positive odd number")
    if kind not in KINDS:
        raise ValueError(f"motion blur kind {kind!r} is not one of {', '.join(KINDS)}")
    kernel = np.zeros((length, length), dtype=np.float32)
    if length == 1:
        kernel[0, 0] = 1.0
        return kernel
    start, end = line_endpoints(length, angle)
    centre = (length // 2, length // 2)
    if kind == "right":
        start = centre
    elif kind == "left":
        end = centre
    for r, c in _bresenham(*start, *end):
        kernel[r, c] = 1.0
    kernel /= kernel.sum()
    kernel.setflags(write=False)
    return kernel


def line_kernel(length: int, angle: float, kind: str) -> np.ndarray:
    """The length×length float32 motion-blur kernel (a point-spread function; it sums to 1)."""
    return _line_kernel(int(length), float(angle), str(kind)).copy()


def _as_kind(kind: object) -> str:
    if isinstance(kind, str):
        return kind
    k = int(kind)  # type: ignore[call-overload]
    if not 0 <= k < len(KINDS):
        raise ValueError(f"motion blur kind index {k} is not in 0..{len(KINDS) - 1} ({', '.join(KINDS)})")
    return KINDS[k]


def _padded(kernel: np.ndarray, size: int) -> np.ndarray:
    pad = (size - kernel.shape[0]) // 2
    return np.pad(kernel, pad)


def _convolve(images: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Per-sample convolution: images (B,C,H,W), kernels (B,K,K) point-spread functions."""
    b, c, h, w = images.shape
    k = kernels.shape[-1]
    # conv2d correlates; flipping the PSF makes it a convolution, as pyblur's convolve2d.
    weight = kernels.flip(-1, -2).to(images.dtype).repeat_interleave(c, dim=0).unsqueeze(1)
    padded = F.pad(images, (k // 2,) * 4, mode="replicate")
    out = F.conv2d(padded.reshape(1, b * c, h + k - 1, w + k - 1), weight, groups=b * c)
    return out.reshape(b, c, h, w)


def motion_blur(
    images: torch.Tensor,
    lengths: torch.Tensor | list[int],
    angles: torch.Tensor | list[float],
    kinds: torch.Tensor | list[int] | list[str],
) -> torch.Tensor:
    """Blurs each image of a (B,C,H,W) batch with its own line kernel (replicate border).

    Args:
        images: Float batch, any device.
        lengths: (B,) odd line lengths.
        angles: (B,) angles in degrees.
        kinds: (B,) ``full``/``right``/``left`` or their indices 0/1/2.
    """
    if images.ndim != 4:
        raise ValueError(f"motion_blur takes a (B, C, H, W) batch, got shape {tuple(images.shape)}")
    lengths = [int(v) for v in (lengths.tolist() if torch.is_tensor(lengths) else lengths)]
    angles = [float(v) for v in (angles.tolist() if torch.is_tensor(angles) else angles)]
    kinds = [_as_kind(v) for v in (kinds.tolist() if torch.is_tensor(kinds) else kinds)]
    if not len(lengths) == len(angles) == len(kinds) == images.shape[0]:
        raise ValueError(
            f"batch of {images.shape[0]} images but {len(lengths)} lengths, {len(angles)} angles, {len(kinds)} kinds"
        )
    size = max([KERNEL_SIZE, *lengths])
    kernels = np.stack([_padded(_line_kernel(n, a, k), size) for n, a, k in zip(lengths, angles, kinds, strict=True)])
    return _convolve(images, torch.from_numpy(kernels).to(images.device))


@functools.lru_cache(maxsize=1)
def _family() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every kernel of the family, padded to 9×9: (bank, first bank row of each length, angle counts, angles)."""
    bank, first, counts, angles = [], [], [], []
    for n in LENGTHS:
        first.append(len(bank))
        counts.append(len(angles_for(n)))
        for a in angles_for(n):
            angles.append(a)
            for k in KINDS:
                bank.append(_padded(_line_kernel(n, float(a), k), KERNEL_SIZE))
    return np.stack(bank), np.asarray(first), np.asarray(counts), np.asarray(angles)


@functools.lru_cache(maxsize=8)
def _bank(device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    return torch.from_numpy(_family()[0]).to(device=device, dtype=dtype)


def _sample_rows(batch_size: int, generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """Rows of the kernel bank: length uniform, kind uniform, then an angle uniform in that length's set."""
    _, first, counts, _ = _family()
    li = torch.randint(len(LENGTHS), (batch_size,), generator=generator, device=device)
    ki = torch.randint(len(KINDS), (batch_size,), generator=generator, device=device)
    u = torch.rand(batch_size, generator=generator, device=device)
    n_angles = torch.as_tensor(counts, device=device)[li]
    ai = torch.minimum((u * n_angles).long(), n_angles - 1)
    return torch.as_tensor(first, device=device)[li] + ai * len(KINDS) + ki


def _rows_to_params(rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    _, first, _, angles = _family()
    rows_np = rows.cpu().numpy()
    li = np.searchsorted(first, rows_np, side="right") - 1
    lengths = np.asarray(LENGTHS)[li]
    angle_rows = rows_np // len(KINDS)
    return (
        torch.as_tensor(lengths, dtype=torch.int64),
        torch.as_tensor(angles[angle_rows], dtype=torch.float32),
        torch.as_tensor(rows_np % len(KINDS), dtype=torch.int64),
    )


def sample_blur_params(
    batch_size: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random (lengths, angles, kinds) for a batch, each (B,): length uniform in {3,5,7,9}, kind
    uniform in full/right/left (indices 0/1/2), angle uniform in the length's discrete set.

    Drawn with ``generator`` on its device (CPU when None), returned on ``device``.
    """
    gen_device = generator.device if generator is not None else torch.device("cpu")
    rows = _sample_rows(batch_size, generator, gen_device)
    target = torch.device(device) if device is not None else gen_device
    return tuple(t.to(target) for t in _rows_to_params(rows))  # type: ignore[return-value]


def random_motion_blur(images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """m(Z): a fresh random line kernel per sample on a (B,3,H,W) batch in [0, 1] (before normalisation).

    The same draws as :func:`sample_blur_params` with the same generator state; kernels come from a
    precomputed bank on the images' device, so nothing waits for the host.
    """
    if images.ndim != 4:
        raise ValueError(f"random_motion_blur takes a (B, C, H, W) batch, got shape {tuple(images.shape)}")
    gen_device = generator.device if generator is not None else torch.device("cpu")
    rows = _sample_rows(images.shape[0], generator, gen_device).to(images.device, non_blocking=True)
    kernels = _bank(images.device, images.dtype).index_select(0, rows)
    return _convolve(images, kernels)
