"""The network cut into the graphs an exported runtime runs, as small PyTorch modules to trace.

Every graph reuses the weights of a :class:`~bdtrack.models.bdtrack.BDTrackNet`; only the input side
changes: crops come in as uint8 ``(1, H, W, 3)`` RGB and the ``/255``, ImageNet mean/std normalisation is
folded into the patch-embedding weights (exact: the patch convolution has no padding). The template's
tokens are computed once per track by their own graph and fed to every per-frame graph.

Graphs (names as in the manifest, see :mod:`bdtrack.export.manifest`):

* ``template``: template crop → template tokens (patch embedding + position embedding).
* ``stem``: template tokens, search crop → tokens after the first ``n_enf`` blocks, and the exit score
  of the first gate (it reads exactly those tokens).
* ``block_b`` (b = n_enf .. L-1): tokens → tokens after block b, and the exit score of gate b+1.
* ``head``: tokens → score, size and offset maps.
* ``depth_k`` (k = n_enf .. L): stem, blocks up to k and head in one graph, plus every exit score and
  the tokens at every depth n_enf .. k as extra outputs, so that a host can check the exit rule after
  one request and fall back to ``head`` or ``block_b`` when the depth it guessed was wrong.
* ``full``: template and search crops → maps at full depth; needs no host loop.
* ``trackervit``: the full-depth network in the interface of OpenCV's ``cv2.TrackerVit``.

With candidate elimination (``model.ce_blocks``) the stem and every ``block_b`` also return ``keep`` /
``keep_out``, the indices of the search tokens still running (int64, one width per depth), which the next
``block_b`` takes as its ``keep`` input and ``depth_k`` returns as ``keep_j`` beside ``tokens_j``; the tokens
keep every position, so ``head`` and the gates take the same inputs as without it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bdtrack.models.bdtrack import BDTrackNet
from bdtrack.models.preprocess import IMAGENET_MEAN, IMAGENET_STD

MAP_OUTPUTS = ("score_map", "size_map", "offset_map")


def folded_patch_embedding(net: BDTrackNet, bgr_normalised: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Patch-embedding weight and bias that take raw pixels instead of normalised ones.

    Args:
        net: The network.
        bgr_normalised: Fold for OpenCV ``cv2.TrackerVit``'s blob instead of uint8 RGB: BGR channel
            order, each channel position normalised with the ImageNet RGB mean/std of that position
            (OpenCV's default, no channel swap). The fold undoes that and swaps to RGB.

    Returns:
        (weight (d, 3, p, p), bias (d,)) for a stride-p convolution.
    """
    proj = net.backbone.patch_embed.proj
    w = proj.weight.detach().double()
    b = proj.bias.detach().double()
    mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float64)
    std = torch.tensor(IMAGENET_STD, dtype=torch.float64)
    if not bgr_normalised:
        # conv(w, (x/255 - m)/s) = conv(w/(255 s), x) - Σ w·m/s
        wf = w / (255.0 * std).view(1, 3, 1, 1)
        bf = b - (w * (mean / std).view(1, 3, 1, 1)).sum(dim=(1, 2, 3))
    else:
        # Input channel j holds y_j = (v_j/255 - m_j)/s_j with v = (B, G, R). RGB channel c = v_{2-c}, so
        # the normalised RGB value is x_c = (s_{2-c}·y_{2-c} + m_{2-c} - m_c)/s_c.
        flip = [2, 1, 0]
        wf = torch.empty_like(w)
        for c in range(3):
            j = flip[c]
            wf[:, j] = w[:, c] * (std[j] / std[c])
        shift = (mean[flip] - mean) / std  # per RGB channel c: (m_{2-c} - m_c)/s_c
        bf = b + (w * shift.view(1, 3, 1, 1)).sum(dim=(1, 2, 3))
    return wf.float(), bf.float()


class _Graph(nn.Module):
    """Shared pieces: the network, the folded patch embedding, the gated block range."""

    def __init__(self, net: BDTrackNet) -> None:
        super().__init__()
        self.net = net
        self.cnn_stem = net.cfg.stem != "patch"
        if self.cnn_stem:
            # A CNN stem has nothing to fold into: the graph normalises, then runs the stem as it is.
            self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
            self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        else:
            w, b = folded_patch_embedding(net)
            # Parameters, not buffers: the exporter keeps them as initializers, which the export stores once.
            self.patch_weight = nn.Parameter(w, requires_grad=False)
            self.patch_bias = nn.Parameter(b, requires_grad=False)

    @property
    def cfg(self):
        return self.net.cfg

    def gated(self, block: int) -> bool:
        return self.net.exit_gates is not None and self.cfg.n_enf <= block < self.cfg.depth

    def embed_pixels(self, image: torch.Tensor) -> torch.Tensor:
        """uint8 (1, H, W, 3) RGB → patch tokens (1, HW/p², d), normalisation folded in."""
        x = image.permute(0, 3, 1, 2).to(torch.float32)
        if self.cnn_stem:
            return self.net.backbone.patch_embed((x / 255.0 - self.mean) / self.std)
        x = F.conv2d(x, self.patch_weight, self.patch_bias, stride=self.cfg.patch_size)
        return x.flatten(2).transpose(1, 2)

    def search_tokens(self, template_tokens: torch.Tensor, search: torch.Tensor) -> torch.Tensor:
        x = self.embed_pixels(search) + self.net.backbone.pos_embed_x
        return torch.cat([template_tokens, x], dim=1)

    def maps(self, tokens: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.net.head(tokens)
        return tuple(out[k] for k in MAP_OUTPUTS)

    def run_blocks(self, t: torch.Tensor, first: int, end: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Blocks ``first`` .. ``end - 1``; with candidate elimination also the running search tokens
        (every index while none was dropped yet)."""
        keep = None
        for b in range(first, end):
            t, keep = self.net.step(b, t, keep)
        if keep is None and self.net.eliminates:
            keep = self.net.every_search_token(1, t.device)
        return t, keep


class TemplateGraph(_Graph):
    def forward(self, template: torch.Tensor) -> torch.Tensor:
        return self.embed_pixels(template) + self.net.backbone.pos_embed_z


class StemGraph(_Graph):
    """With candidate elimination the running search tokens (``keep``) come out after the tokens."""

    def forward(self, template_tokens: torch.Tensor, search: torch.Tensor) -> tuple[torch.Tensor, ...]:
        t, keep = self.run_blocks(self.search_tokens(template_tokens, search), 0, self.cfg.n_enf)
        outs = (t, keep) if self.net.eliminates else (t,)
        if self.gated(self.cfg.n_enf):
            return *outs, self.net.exit_score(self.cfg.n_enf, t)
        return outs


class BlockGraph(_Graph):
    """One block; with candidate elimination it takes and returns the running search tokens too."""

    def __init__(self, net: BDTrackNet, block: int) -> None:
        super().__init__(net)
        self.block = block

    def forward(self, tokens: torch.Tensor, keep: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
        t, keep = self.net.step(self.block, tokens, keep)
        outs = (t, keep) if self.net.eliminates else (t,)
        if self.gated(self.block + 1):
            return *outs, self.net.exit_score(self.block + 1, t)
        return outs


class HeadGraph(_Graph):
    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.maps(tokens)


class DepthGraph(_Graph):
    """Exactly ``depth`` blocks and the head; with gates, every exit score and intermediate tokens too."""

    def __init__(self, net: BDTrackNet, depth: int) -> None:
        super().__init__(net)
        self.depth = depth

    def output_names(self) -> list[str]:
        names = list(MAP_OUTPUTS)
        if self.net.exit_gates is not None:
            names += [f"exit_score_{b}" for b in range(self.cfg.n_enf, self.depth + 1) if self.gated(b)]
            names += [f"tokens_{j}" for j in range(self.cfg.n_enf, self.depth + 1)]
            if self.net.eliminates:
                names += [f"keep_{j}" for j in range(self.cfg.n_enf, self.depth + 1)]
        return names

    def forward(self, template_tokens: torch.Tensor, search: torch.Tensor) -> tuple[torch.Tensor, ...]:
        scores: list[torch.Tensor] = []
        tokens: list[torch.Tensor] = []
        kept: list[torch.Tensor] = []
        every = self.net.every_search_token(1, search.device)

        def record(j: int, t: torch.Tensor, keep: torch.Tensor | None) -> None:
            # t holds the tokens after j blocks; gate j reads them to decide whether block j runs.
            if self.net.exit_gates is not None and j >= self.cfg.n_enf:
                tokens.append(t)
                kept.append(every if keep is None else keep)
                if self.gated(j):
                    scores.append(self.net.exit_score(j, t))

        t, keep = self.search_tokens(template_tokens, search), None
        record(0, t, keep)
        for b in range(self.depth):
            t, keep = self.net.step(b, t, keep)
            record(b + 1, t, keep)
        return (*self.maps(t), *scores, *tokens, *(kept if self.net.eliminates else ()))


class FullGraph(_Graph):
    """Template and search crops (uint8 RGB) → maps at full depth: one request, no host loop."""

    def forward(self, template: torch.Tensor, search: torch.Tensor) -> tuple[torch.Tensor, ...]:
        z = self.embed_pixels(template) + self.net.backbone.pos_embed_z
        t, _ = self.run_blocks(self.search_tokens(z, search), 0, self.cfg.depth)
        return self.maps(t)


TRACKERVIT_TEMPLATE, TRACKERVIT_SEARCH, TRACKERVIT_MAP = 128, 256, 16  # fixed in OpenCV's TrackerVit


def trackervit_scales(cfg) -> tuple[int, int, int] | None:
    """(template pool, search pool, map upsampling) that fit a model into ``cv2.TrackerVit``'s fixed
    128/256 px blobs and 16×16 maps, or None when its sizes do not divide them."""
    sizes = (
        (TRACKERVIT_TEMPLATE, cfg.template_size),
        (TRACKERVIT_SEARCH, cfg.search_size),
        (TRACKERVIT_MAP, cfg.feat_size),
    )
    if any(own > fixed or fixed % own for fixed, own in sizes):
        return None
    return tuple(fixed // own for fixed, own in sizes)  # type: ignore[return-value]


class TrackerVitGraph(nn.Module):
    """Full depth in ``cv2.TrackerVit``'s interface: ``template`` (1,3,128,128) and ``search``
    (1,3,256,256) blobs (BGR, normalised by OpenCV) → ``output1`` score, ``output2`` size, ``output3``
    offset maps (16×16). The BGR→RGB swap and OpenCV's per-position normalisation are folded into the weights.

    OpenCV fixes those sizes. A model with smaller crops that divide them (64/128 px, 8×8 maps) gets its
    crops average-pooled from the blobs (the same image region: TrackerVit crops 2× and 4× the box side, as
    the tracker's defaults) and its maps repeated to 16×16, the offsets rewritten so that each 16×16 cell
    decodes to the model's position ((j + o₁₆)/16 = (i + o)/n with i = j·n/16). The results match the
    model's own up to the crops' resampling and TrackerVit's 16×16 Hann window.
    """

    def __init__(self, net: BDTrackNet) -> None:
        super().__init__()
        self.net = net
        scales = trackervit_scales(net.cfg)
        if scales is None:
            c = net.cfg
            raise ValueError(
                f"cv2.TrackerVit feeds 128/256 px blobs and reads 16x16 maps; model {c.name!r} has "
                f"{c.template_size}/{c.search_size} px and {c.feat_size}x{c.feat_size} maps, which do not divide them"
            )
        self.pool_z, self.pool_x, self.up = scales
        self.cnn_stem = net.cfg.stem != "patch"
        if self.cnn_stem:
            mean = torch.tensor(IMAGENET_MEAN)
            std = torch.tensor(IMAGENET_STD)
            flip = [2, 1, 0]
            # RGB channel c normalised = (s_{2-c}·y_{2-c} + m_{2-c} − m_c)/s_c for OpenCV's BGR blob y.
            self.register_buffer("bgr_scale", (std[flip] / std).view(1, 3, 1, 1), persistent=False)
            self.register_buffer("bgr_shift", ((mean[flip] - mean) / std).view(1, 3, 1, 1), persistent=False)
        else:
            w, b = folded_patch_embedding(net, bgr_normalised=True)
            self.register_buffer("patch_weight", w, persistent=False)
            self.register_buffer("patch_bias", b, persistent=False)
        j = torch.arange(TRACKERVIT_MAP, dtype=torch.float32) % self.up
        phase = torch.stack([j.view(1, -1).expand(TRACKERVIT_MAP, -1), j.view(-1, 1).expand(-1, TRACKERVIT_MAP)])
        self.register_buffer("phase", phase.unsqueeze(0), persistent=False)  # (1, 2 = x, y, 16, 16)

    def _embed(self, blob: torch.Tensor) -> torch.Tensor:
        if self.cnn_stem:
            return self.net.backbone.patch_embed(blob.flip(1) * self.bgr_scale + self.bgr_shift)
        p = self.net.cfg.patch_size
        return F.conv2d(blob, self.patch_weight, self.patch_bias, stride=p).flatten(2).transpose(1, 2)

    def forward(self, template: torch.Tensor, search: torch.Tensor) -> tuple[torch.Tensor, ...]:
        bb = self.net.backbone
        if self.pool_z > 1:  # averaging commutes with OpenCV's per-channel normalisation: exact
            template = F.avg_pool2d(template, self.pool_z)
        if self.pool_x > 1:
            search = F.avg_pool2d(search, self.pool_x)
        z = self._embed(template)
        x = self._embed(search)
        t, keep = torch.cat([z + bb.pos_embed_z, x + bb.pos_embed_x], dim=1), None
        for b in range(self.net.cfg.depth):
            t, keep = self.net.step(b, t, keep)
        out = self.net.head(t)
        score, size, offset = out["score_map"], out["size_map"], out["offset_map"]
        if self.up > 1:
            k = self.up
            score = F.interpolate(score, scale_factor=k, mode="nearest")
            size = F.interpolate(size, scale_factor=k, mode="nearest")
            offset = k * F.interpolate(offset, scale_factor=k, mode="nearest") - self.phase
        return score, size, offset
