"""The online correlation filter with its features computed in OpenVINO: PyTorch's boxes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("openvino")
cv2 = pytest.importorskip("cv2")
skimage_data = pytest.importorskip("skimage.data")

from tests.tracking.test_dcf import shifted_track  # noqa: E402


def test_openvino_features_give_pytorchs_boxes():
    photo = cv2.cvtColor(skimage_data.astronaut(), cv2.COLOR_RGB2BGR)
    torch_boxes, _ = shifted_track(photo, "torch")
    openvino_boxes, errors = shifted_track(photo, "openvino")
    assert max(errors) < 4.0, errors
    assert np.abs(np.asarray(torch_boxes) - np.asarray(openvino_boxes)).max() < 0.05
