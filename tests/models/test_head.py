import math

import numpy as np
import pytest
import torch

from bdtrack.models.head import CenterHead, decode_boxes, hann_window


def test_decode_boxes_by_hand():
    score = torch.zeros(2, 1, 4, 4)
    size = torch.zeros(2, 2, 4, 4)
    offset = torch.zeros(2, 2, 4, 4)
    score[0, 0, 1, 2] = 0.9  # row (y) 1, column (x) 2
    size[0, :, 1, 2] = torch.tensor([0.25, 0.5])
    offset[0, :, 1, 2] = torch.tensor([0.5, 0.25])
    score[1, 0, 3, 0] = 0.7
    size[1, :, 3, 0] = torch.tensor([0.1, 0.2])
    offset[1, :, 3, 0] = torch.tensor([-0.5, 1.0])
    boxes, best = decode_boxes(score, size, offset)
    # ((x + off_x)/4, (y + off_y)/4, w, h)
    torch.testing.assert_close(boxes[0], torch.tensor([2.5 / 4, 1.25 / 4, 0.25, 0.5]))
    torch.testing.assert_close(boxes[1], torch.tensor([-0.5 / 4, 4.0 / 4, 0.1, 0.2]))
    torch.testing.assert_close(best, torch.tensor([0.9, 0.7]))


def test_hann_window_values():
    w = hann_window(16)
    k = np.arange(1, 17)
    one_d = 0.5 * (1 - np.cos(2 * np.pi * k / 17))
    np.testing.assert_allclose(w.numpy(), np.outer(one_d, one_d), rtol=1e-6)
    assert abs(one_d[0] - 0.0337638) < 1e-6 and abs(one_d[7] - 0.9914865) < 1e-6
    assert w.shape == (16, 16) and torch.equal(w, w.T) and torch.equal(w, w.flip(0).flip(1))


def _silent_towers(head):
    """Every conv and BatchNorm parameter of the towers at zero: each tower's input to its 1×1 closing conv is 0."""
    with torch.no_grad():
        for p in head.parameters():
            p.zero_()
    return head


def test_each_map_comes_from_its_own_tower():
    # With silent towers each map is its closing conv's bias: sigmoid for score and size, raw for offset.
    head = _silent_towers(CenterHead(32, 32, 8)).eval()
    with torch.no_grad():
        head.conv5_ctr.bias.fill_(2.0)
        head.conv5_size.bias.copy_(torch.tensor([math.log(3.0), -math.log(3.0)]))  # sigmoid: 0.75, 0.25
        head.conv5_offset.bias.copy_(torch.tensor([0.3, -0.2]))
        out = head(torch.randn(2, 32, 8, 8))
    assert out["score_map"].shape == (2, 1, 8, 8) and out["size_map"].shape == (2, 2, 8, 8)
    torch.testing.assert_close(out["score_map"], torch.full((2, 1, 8, 8), 1 / (1 + math.exp(-2.0))))
    expected_size = torch.tensor([0.75, 0.25]).view(1, 2, 1, 1).expand(2, 2, 8, 8)
    torch.testing.assert_close(out["size_map"], expected_size)
    torch.testing.assert_close(out["offset_map"], torch.tensor([0.3, -0.2]).view(1, 2, 1, 1).expand(2, 2, 8, 8))


def test_score_and_size_are_clamped_away_from_0_and_1():
    head = _silent_towers(CenterHead(32, 32, 8)).eval()
    with torch.no_grad():
        head.conv5_ctr.bias.fill_(40.0)
        head.conv5_size.bias.copy_(torch.tensor([-40.0, 40.0]))
        head.conv5_offset.bias.copy_(torch.tensor([40.0, -40.0]))  # raw: not clamped
        out = head(torch.zeros(1, 32, 8, 8))
    assert out["score_map"].unique().tolist() == [pytest.approx(1 - 1e-4)]
    assert out["size_map"][0, 0].unique().tolist() == [pytest.approx(1e-4)]
    assert out["size_map"][0, 1].unique().tolist() == [pytest.approx(1 - 1e-4)]
    assert out["offset_map"][0, 0].unique().tolist() == [40.0] and out["offset_map"][0, 1].unique().tolist() == [-40.0]


def test_a_cell_sees_four_cells_around_it():
    # Four 3×3 convs then a 1×1: a change at one feature cell reaches exactly the cells within 4 of it
    # (Chebyshev distance), and nothing else.
    head = CenterHead(32, 32, 12).eval()
    feat = torch.randn(1, 32, 12, 12)
    poked = feat.clone()
    poked[0, :, 3, 5] += 5.0
    with torch.no_grad():
        a, b = head(feat), head(poked)
    rows, cols = torch.meshgrid(torch.arange(12), torch.arange(12), indexing="ij")
    near = torch.maximum((rows - 3).abs(), (cols - 5).abs()) <= 4
    for name in ("score_map", "size_map", "offset_map"):
        changed = (a[name] != b[name]).any(dim=1)[0]
        assert torch.equal(changed & ~near, torch.zeros_like(near)), name  # nothing beyond the receptive field
        assert changed[3, 5] and changed[3, 1] and changed[7, 9], name  # the cell itself and the field's corners


def test_parameter_names_are_ostrack_s():
    head = CenterHead(32, 32, 8)
    assert {"conv1_ctr.0.weight", "conv4_offset.1.running_var", "conv5_size.bias"} <= set(head.state_dict())
