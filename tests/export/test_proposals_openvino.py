"""The appearance proposals' whole-frame features in OpenVINO (``redetect_search=proposals`` on the openvino
backend): the same features and proposals as PyTorch's, one compiled graph per frame shape, and the tracker
asks for them when OpenVINO runs its network."""

import numpy as np
import pytest
import torch
from tests.tracking.test_robust_tracking import _scene

from bdtrack.config import TrackConfig
from bdtrack.tracking import Tracker
from bdtrack.tracking.frames import to_rgb
from bdtrack.tracking.proposals import AppearanceProposals

pytest.importorskip("openvino")


def test_openvino_gives_pytorchs_features_and_proposals():
    frames, gt = _scene(12, 6)
    first, last = (to_rgb(f, "bgr", "frame") for f in (frames[0], frames[-1]))
    found = {}
    for runtime in ("torch", "openvino"):
        props = AppearanceProposals(count=3, runtime=runtime, threads=1)
        props.set_template(first, gt[0])
        found[runtime] = props(last, gt[0])
    # The same cells in the same order (a cell is 8 px of the resized frame), cosines to 1e-4.
    places = {k: [(round(x), round(y)) for x, y, _ in v] for k, v in found.items()}
    assert places["openvino"] == places["torch"]
    assert np.allclose([v for *_, v in found["openvino"]], [v for *_, v in found["torch"]], atol=1e-4)
    x, y, w, h = gt[-1]
    cx, cy, _ = found["openvino"][0]
    assert x <= cx <= x + w and y <= cy <= y + h


def test_one_graph_per_frame_shape_and_the_features_match():
    props = AppearanceProposals(runtime="openvino", threads=1)
    rng = np.random.default_rng(0)
    ov_features = props._frame_features
    for shape in ((96, 128), (64, 80), (96, 128)):
        small = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
        x = props._features.normalised(small)
        with torch.no_grad():
            ref = props._features.features(x)
        got = ov_features(x)
        assert got.shape == ref.shape == (1, 40, shape[0] // 8, shape[1] // 8)
        assert torch.allclose(got, ref, atol=1e-3 * float(ref.abs().max()))
    assert sorted(ov_features._requests) == [(1, 3, 64, 80), (1, 3, 96, 128)]


def test_the_tracker_runs_proposals_where_its_network_runs():
    from bdtrack.models.checkpoint import load_model

    net = load_model(None)
    cfg = TrackConfig(redetect_search="proposals")
    frames, gt = _scene(2, 6)
    for backend, runtime in (("openvino", "openvino"), ("torch", "torch")):
        t = Tracker.from_net(net, cfg, backend=backend, threads=1)
        t.initialize(frames[0], gt[0])
        assert t.proposals.runtime == runtime, backend
        assert t.proposals._frame_features is None or t.proposals._frame_features._config["INFERENCE_NUM_THREADS"] == 1


def test_the_least_recently_used_shape_is_dropped():
    props = AppearanceProposals(runtime="openvino", precision="bf16", threads=1)
    features = props._frame_features
    assert features._config["INFERENCE_PRECISION_HINT"] == "bf16"
    shapes = [(16, 16 + 8 * i) for i in range(5)]
    for shape in shapes[:4] + shapes[:1] + shapes[4:]:  # the first is used again before the fifth comes
        features(props._features.normalised(np.zeros((*shape, 3), np.uint8)))
    assert [k[2:] for k in features._requests] == [shapes[2], shapes[3], shapes[0], shapes[4]]


def test_a_bad_runtime_precision_or_device_is_named():
    with pytest.raises(ValueError, match="runtime='tensorrt'"):
        AppearanceProposals(runtime="tensorrt")
    with pytest.raises(ValueError, match="precision='int8'"):
        AppearanceProposals(runtime="openvino", precision="int8")
    with pytest.raises(ValueError, match="device='cuda'"):
        AppearanceProposals(runtime="openvino", device="cuda")
