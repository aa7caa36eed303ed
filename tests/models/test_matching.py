"""The matching head's input maps: where the parts are sampled, where the kernel's peak lands."""

import pytest
import torch
import torch.nn.functional as F

from bdtrack.models.matching import REF_CELLS, MatchingHead, kernel_map, part_descriptors, part_maps


def test_parts_are_the_means_of_the_cells_around_each_grid_point():
    torch.manual_seed(0)
    t = torch.randn(2, 5, 16, 16)
    # A box over cells 4..11 (x) and 2..9 (y): a 4 × 4 grid puts its points at cells 5, 7, 9, 11 (x) and
    # 3, 5, 7, 9 (y), the corners of four cells each.
    box = torch.tensor([[4 / 16, 2 / 16, 8 / 16, 8 / 16]] * 2)
    d = part_descriptors(t, box, parts=4)
    assert d.shape == (2, 16, 5)
    for py in range(4):
        for px in range(4):
            y, x = 2 + 2 * py, 4 + 2 * px  # the grid point lies at the corner of cells (y, x) … (y+1, x+1)
            expected = F.normalize(t[0, :, y : y + 2, x : x + 2].mean(dim=(1, 2)), dim=0)
            assert torch.allclose(d[0, 4 * py + px], expected, atol=1e-5), (py, px)


def test_a_part_matches_itself_with_similarity_one():
    torch.manual_seed(1)
    s = torch.randn(1, 6, 8, 8)
    d = F.normalize(s[0, :, 3, 5], dim=0)[None, None]  # one part: cell (3, 5) itself
    m = part_maps(s, d)
    assert m.shape == (1, 1, 8, 8)
    assert int(m.flatten().argmax()) == 3 * 8 + 5
    assert float(m[0, 0, 3, 5]) == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("cells", [5, 6])
def test_the_kernel_peak_lands_on_the_pasted_target(cells):
    torch.manual_seed(2)
    template = torch.randn(1, 4, 16, 16)
    top = (16 - cells) // 2
    target = template[:, :, top : top + cells, top : top + cells]
    search = torch.zeros(1, 4, 32, 32) + 0.01 * torch.randn(1, 4, 32, 32)
    search[:, :, 10 : 10 + cells, 20 : 20 + cells] = target
    r = kernel_map(search, template, float(cells), float(cells))
    assert r.shape == (1, 1, 32, 32)
    iy, ix = divmod(int(r.flatten().argmax()), 32)
    # The pasted target's centre is at 10 + cells/2 (rows) and 20 + cells/2 (columns), in cell units.
    assert abs(iy + 0.5 - (10 + cells / 2)) <= 0.5 and abs(ix + 0.5 - (20 + cells / 2)) <= 0.5


def test_head_inputs_and_outputs():
    torch.manual_seed(3)
    head = MatchingHead(parts=3, width=16)
    search, template = torch.randn(2, 8, 32, 32), torch.randn(2, 8, 16, 16)
    boxes = torch.tensor([[0.25, 0.25, 0.5, 0.5], [0.3, 0.2, 0.4, 0.6]])
    ref = torch.tensor([[REF_CELLS, REF_CELLS], [2 * REF_CELLS, REF_CELLS / 2]])
    maps = head.inputs(search, head.template_kernels(template, boxes), ref)
    assert maps.shape == (2, 9 + 1 + 2, 32, 32)
    # The last two maps are the previous box's log size over the reference size, constant over the map.
    assert torch.allclose(maps[0, -2:], torch.zeros(2, 32, 32))
    assert torch.allclose(maps[1, -2], torch.full((32, 32), float(torch.log(torch.tensor(2.0)))))
    assert torch.allclose(maps[1, -1], torch.full((32, 32), -float(torch.log(torch.tensor(2.0)))))
    out = head(maps)
    assert out["score"].shape == (2, 32, 32) and out["offset"].shape == (2, 2, 32, 32)
    assert out["size"].shape == (2, 2, 32, 32)
    assert float(out["offset"].min()) > 0 and float(out["offset"].max()) < 1
    # A new head predicts no size change (its size layer starts at zero).
    assert float(out["size"].abs().max()) == 0.0


def test_the_scaled_kernel_matches_a_target_seen_larger():
    torch.manual_seed(4)
    template = torch.randn(1, 4, 16, 16)
    # The search holds the template's centre seen 1.5 times larger (the same bilinear resize).
    larger = F.interpolate(template, scale_factor=1.5, mode="bilinear", align_corners=False)  # 24 × 24
    search = 0.01 * torch.randn(1, 4, 32, 32)
    search[:, :, 4:28, 4:28] = larger
    peaks = {s: float(kernel_map(search, template, 6.0, 6.0, scale=s).max()) for s in (1.0, 1.5)}
    assert peaks[1.5] == pytest.approx(1.0, abs=1e-4)
    assert peaks[1.0] < peaks[1.5] - 0.05


def test_head_has_one_kernel_map_per_scale():
    head = MatchingHead(parts=2, width=8, scales=(0.8, 1.0, 1.25))
    kernels = head.template_kernels(torch.randn(1, 4, 16, 16), torch.tensor([[0.3, 0.3, 0.4, 0.4]]))
    maps = head.inputs(torch.randn(1, 4, 32, 32), kernels, torch.tensor([[8.0, 8.0]]))
    assert maps.shape == (1, 4 + 3 + 2, 32, 32)
    assert head.body[0].in_channels == 9
