import numpy as np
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


def test_center_head_outputs_and_names():
    head = CenterHead(32, 32, 8).eval()
    out = head(torch.randn(2, 32, 8, 8))
    assert out["score_map"].shape == (2, 1, 8, 8) and out["size_map"].shape == (2, 2, 8, 8)
    assert out["offset_map"].shape == (2, 2, 8, 8)
    assert {"conv1_ctr.0.weight", "conv4_offset.1.running_var", "conv5_size.bias"} <= set(head.state_dict())
