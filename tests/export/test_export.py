"""The staged export: files and manifest, each graph against PyTorch, and the cv2.TrackerVit file in OpenCV."""

import cv2
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from tests.conftest import tiny_model_config
from tests.export.export_nets import shared_export, test_clip

from bdtrack.cli.main import main
from bdtrack.export.graphs import folded_patch_embedding
from bdtrack.export.manifest import ExportError, read_manifest
from bdtrack.export.onnx import export_trackervit
from bdtrack.models import build_model
from bdtrack.models.checkpoint import save_model
from bdtrack.models.preprocess import IMAGENET_MEAN, IMAGENET_STD, Normalize
from bdtrack.tracking.engines_export import ensure_export


@pytest.fixture(scope="module")
def exported(net, tmp_path_factory):
    return shared_export(net, tmp_path_factory)


def _crops(seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (128, 128, 3), dtype=np.uint8), rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)


def _session(manifest, name):
    return ort.InferenceSession(str(manifest.path(name)), providers=["CPUExecutionProvider"])


def _torch(net, z, x, policy="full"):
    """Tokens, exit scores and maps of the PyTorch network on uint8 RGB crops."""
    norm = Normalize()
    with torch.no_grad():
        out = net(norm(torch.from_numpy(z)[None]), norm(torch.from_numpy(x)[None]), policy=policy)
    return {k: v.numpy() for k, v in out.items()}


def test_manifest_lists_every_graph_with_its_tensors(exported, net):
    cfg = net.cfg
    names = {"template", "stem", "head", "full", "trackervit"}
    names |= {f"block_{b}" for b in range(cfg.n_enf, cfg.depth)}
    names |= {f"depth_{k}" for k in range(cfg.n_enf, cfg.depth + 1)}
    assert set(exported.graphs) == names
    rule = exported.exit_rule
    assert (rule["n_enf"], rule["depth"], rule["lambda"], rule["eps"]) == (2, 6, 1.0, 0.05)
    assert rule["threshold"] == pytest.approx(0.95) and rule["gated_blocks"] == [2, 3, 4, 5]
    assert exported.preprocessing["search"] == {"size": 256, "layout": "NHWC", "dtype": "uint8", "color": "RGB"}
    assert exported.graphs["stem"].blocks == (0, 2) and exported.graphs["block_3"].blocks == (3, 4)
    assert list(exported.graphs["depth_4"].outputs) == [
        "score_map",
        "size_map",
        "offset_map",
        "exit_score_2",
        "exit_score_3",
        "exit_score_4",
        "tokens_2",
        "tokens_3",
        "tokens_4",
    ]
    assert "exit_score" not in exported.graphs["block_5"].outputs  # no gate after the last block
    # The manifest on disk reads back the same, and says what each ONNX file really declares.
    again = read_manifest(exported.root)
    assert again.graphs == exported.graphs and again.weights_sha256 == exported.weights_sha256
    for spec in exported.graphs.values():
        model = onnx.load(str(exported.root / spec.file))
        onnx.checker.check_model(model)
        assert [i.name for i in model.graph.input] == list(spec.inputs)
        assert [o.name for o in model.graph.output] == list(spec.outputs)
        for o in model.graph.output:
            dims = tuple(d.dim_value for d in o.type.tensor_type.shape.dim)
            assert dims == spec.outputs[o.name].shape


def test_folded_normalisation_equals_normalising_first(net):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (1, 256, 256, 3), dtype=np.uint8)
    ref = net.backbone.patch_embed.proj(Normalize()(torch.from_numpy(img)))
    w, b = folded_patch_embedding(net)
    x = torch.from_numpy(img).permute(0, 3, 1, 2).float()
    assert torch.allclose(torch.nn.functional.conv2d(x, w, b, stride=16), ref, atol=1e-4)
    # OpenCV's blob: BGR, each channel position normalised with the RGB mean/std of that position.
    mean, std = np.array(IMAGENET_MEAN), np.array(IMAGENET_STD)
    blob = (img[..., ::-1] / 255.0 - mean) / std
    w, b = folded_patch_embedding(net, bgr_normalised=True)
    y = torch.from_numpy(blob.astype(np.float32)).permute(0, 3, 1, 2)
    assert torch.allclose(torch.nn.functional.conv2d(y, w, b, stride=16), ref, atol=1e-4)


def test_stages_chained_by_hand_equal_the_network(exported, net):
    z, x = _crops()
    ref = _torch(net, z, x, "full")
    zt = _session(exported, "template").run(None, {"template": z[None]})[0]
    tokens, e = _session(exported, "stem").run(None, {"template_tokens": zt, "search": x[None]})
    scores = [e[0]]
    for b in range(net.cfg.n_enf, net.cfg.depth):
        outs = _session(exported, f"block_{b}").run(None, {"tokens": tokens})
        tokens = outs[0]
        scores += [o[0] for o in outs[1:]]
    np.testing.assert_allclose(tokens, ref["tokens"], atol=2e-4)
    np.testing.assert_allclose(scores, ref["exit_scores"][0], atol=1e-5)
    maps = _session(exported, "head").run(None, {"tokens": tokens})
    for got, key in zip(maps, ("score_map", "size_map", "offset_map"), strict=True):
        np.testing.assert_allclose(got, ref[key], atol=1e-4)


def test_depth_graphs_return_maps_scores_and_tokens_of_their_depth(exported, net):
    z, x = _crops(1)
    zt = _session(exported, "template").run(None, {"template": z[None]})[0]
    for k in (net.cfg.n_enf, 4, net.cfg.depth):
        ref = _torch(net, z, x, f"fixed:{k}")
        sess = _session(exported, f"depth_{k}")
        out = dict(
            zip(
                [o.name for o in sess.get_outputs()],
                sess.run(None, {"template_tokens": zt, "search": x[None]}),
                strict=True,
            )
        )
        np.testing.assert_allclose(out["score_map"], ref["score_map"], atol=1e-4)
        np.testing.assert_allclose(out[f"tokens_{k}"], ref["tokens"], atol=2e-4)
        for b in range(net.cfg.n_enf, k):  # the gates in front of the blocks that ran
            np.testing.assert_allclose(out[f"exit_score_{b}"][0], ref["exit_scores"][0, b - net.cfg.n_enf], atol=1e-5)
        if k < net.cfg.depth:  # and the gate in front of the next block, from the tokens at depth k
            with torch.no_grad():
                e = net.exit_score(k, torch.from_numpy(ref["tokens"])).numpy()
            np.testing.assert_allclose(out[f"exit_score_{k}"], e, atol=1e-5)


def test_full_graph_needs_no_host_loop(exported, net):
    z, x = _crops(2)
    ref = _torch(net, z, x, "full")
    maps = _session(exported, "full").run(None, {"template": z[None], "search": x[None]})
    for got, key in zip(maps, ("score_map", "size_map", "offset_map"), strict=True):
        np.testing.assert_allclose(got, ref[key], atol=1e-4)


def _opencv_blob(bgr):
    """The blob cv2.TrackerVit makes from a crop (its default mean/std, no channel swap)."""
    p = cv2.dnn.Image2BlobParams()
    p.mean = tuple(np.array(IMAGENET_MEAN) * 255.0)
    p.scalefactor = tuple(1.0 / np.array(IMAGENET_STD) / 255.0)
    return cv2.dnn.blobFromImageWithParams(bgr, p)


def test_trackervit_file_matches_torch_in_opencv_dnn(exported, net):
    z, x = _crops(4)  # RGB crops; OpenCV sees them as BGR images
    ref = _torch(net, z, x, "full")
    dnn = cv2.dnn.readNet(str(exported.path("trackervit")))
    dnn.setInput(_opencv_blob(np.ascontiguousarray(z[..., ::-1])), "template")
    dnn.setInput(_opencv_blob(np.ascontiguousarray(x[..., ::-1])), "search")
    outs = dnn.forward(["output1", "output2", "output3"])
    for got, key in zip(outs, ("score_map", "size_map", "offset_map"), strict=True):
        assert got.shape == ref[key].shape
        np.testing.assert_allclose(got, ref[key], atol=1e-4)


def test_trackervit_tracks_a_moving_patch_in_cv2_trackervit(exported):
    params = cv2.TrackerVit_Params()
    params.net = str(exported.path("trackervit"))
    tracker = cv2.TrackerVit.create(params)
    clip = test_clip(8)
    x, y, w, h = (int(v) for v in clip.box(0))
    tracker.init(clip.frame(0), (x, y, w, h))
    for i in range(1, len(clip)):
        ok, box = tracker.update(clip.frame(i))
        assert ok is True  # the score head's bias keeps the score above the 0.2 threshold
        assert len(box) == 4 and all(isinstance(v, int) for v in box)
        assert 0.2 <= tracker.getTrackingScore() <= 1.0


def test_trackervit_file_of_a_smaller_model_decodes_to_the_models_boxes(tmp_path):
    from bdtrack.models.head import decode_boxes

    torch.manual_seed(0)
    small = build_model(tiny_model_config(template_size=64, search_size=128)).eval()  # 8x8 maps
    with torch.no_grad():
        small.box_head.conv5_ctr.bias.fill_(2.0)  # scores above TrackerVit's 0.2 threshold
    path = export_trackervit(small, tmp_path / "tv.onnx")
    rng = np.random.default_rng(3)
    for _ in range(3):
        z = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
        x = rng.integers(0, 256, (128, 128, 3), dtype=np.uint8)
        ref = _torch(small, z, x, "full")
        want = decode_boxes(*(torch.from_numpy(ref[k]) for k in ("score_map", "size_map", "offset_map")))[0]
        # TrackerVit's crops at 128/256 px of the same region; pixel doubling makes the pooled crops exact.
        big_z, big_x = (np.ascontiguousarray(a.repeat(2, 0).repeat(2, 1)[..., ::-1]) for a in (z, x))
        dnn = cv2.dnn.readNet(str(path))
        dnn.setInput(_opencv_blob(big_z), "template")
        dnn.setInput(_opencv_blob(big_x), "search")
        maps = [torch.from_numpy(np.asarray(m)) for m in dnn.forward(["output1", "output2", "output3"])]
        assert [tuple(m.shape) for m in maps] == [(1, 1, 16, 16), (1, 2, 16, 16), (1, 2, 16, 16)]
        torch.testing.assert_close(decode_boxes(*maps)[0], want, atol=1e-4, rtol=0)
    params = cv2.TrackerVit_Params()
    params.net = str(path)
    tracker = cv2.TrackerVit.create(params)  # OpenCV itself runs it
    clip = test_clip(3)
    tracker.init(clip.frame(0), tuple(int(v) for v in clip.box(0)))
    ok, box = tracker.update(clip.frame(1))
    assert ok is True and len(box) == 4


def test_trackervit_refuses_sizes_that_do_not_divide_its_blobs(tmp_path):
    odd = build_model(tiny_model_config(template_size=48, search_size=96))
    with pytest.raises(ValueError, match=r"feeds 128/256 px blobs .* 48/96 px and 6x6 maps, which do not divide"):
        export_trackervit(odd, tmp_path / "tv.onnx")


def test_export_folders_are_checked(exported, net, tmp_path):
    # The folder of this network is reused as it is ...
    assert ensure_export(net, exported.root).weights_sha256 == exported.weights_sha256
    # ... but another network's folder is not overwritten.
    other = build_model(net.cfg)
    with pytest.raises(ExportError, match="holds another network"):
        ensure_export(other, exported.root)
    with pytest.raises(ExportError, match=r"has no manifest\.json"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text((exported.root / "manifest.json").read_text())
    with pytest.raises(ExportError, match="incomplete: missing"):
        read_manifest(tmp_path)


def test_cli_exports_a_checkpoint(tmp_path, capsys):
    weights = save_model(build_model(tiny_model_config(n_enf=4)), tmp_path / "tiny.safetensors")
    assert main(["export", "onnx", str(weights), "--out", str(tmp_path / "out")]) == 0
    text = capsys.readouterr().out
    assert "depth_6.onnx" in text and "n_enf=4" in text and "trackervit" in text  # 32/64 px fit TrackerVit too
    manifest = read_manifest(tmp_path / "out")
    assert manifest.model["n_enf"] == 4 and set(manifest.graphs) >= {"stem", "block_4", "block_5", "depth_4"}
