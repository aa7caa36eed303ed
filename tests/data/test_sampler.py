"""Pair sampling, determinism, sharding and the DataLoader's batch contract on tiny real-layout trees."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.data.fake_trees import (
    draw_frame,
    moving_boxes,
    write_boxes_txt,
    write_coco,
    write_folder,
    write_got10k,
    write_lasot,
    write_trackingnet,
)

from bdtrack.data.config import DataConfig, DatasetEntry
from bdtrack.data.sampler import EpochSampler, PairDataset, build_loader, load_sources, sample_frame_pair

KEYS = {"template", "search", "template_box", "search_box", "template_valid", "search_valid"}


@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    write_got10k(root / "got10k", num=3, frames=30, absent={0: [5, 6, 7]})
    write_lasot(root / "lasot", classes=("cat",), per_class=2, frames=24)
    write_trackingnet(root / "trackingnet", chunks=(0,), per_chunk=2, frames=24)
    write_coco(root / "coco")
    write_folder(root / "folder", frames=24)
    return root


def cfg_for(
    root: Path, names: tuple[str, ...] = ("got10k",), weights: tuple[float, ...] | None = None, **kw: object
) -> DataConfig:
    splits = {"got10k": "train", "lasot": "all", "trackingnet": "TRAIN_0", "coco": "train2017", "folder": ""}
    weights = weights or (1.0,) * len(names)
    entries = tuple(
        DatasetEntry(n, root=str(root / n), split=splits[n], weight=w) for n, w in zip(names, weights, strict=True)
    )
    base = dict(datasets=entries, samples_per_epoch=32, template_size=32, search_size=64, num_workers=0)
    base.update(kw)
    return DataConfig(**base)


def test_frame_pairs_are_causal_visible_and_within_the_gap() -> None:
    rng = np.random.default_rng(0)
    visible = np.ones(300, bool)
    visible[[10, 11, 12, 299]] = False
    gaps = []
    for _ in range(3000):
        t, s = sample_frame_pair(visible, 200, 5, rng)
        assert visible[t] and visible[s] and 1 <= s - t <= 200
        gaps.append(s - t)
    assert max(gaps) > 190 and min(gaps) == 1


def test_gap_grows_until_a_search_frame_is_found() -> None:
    visible = np.zeros(60, bool)
    visible[[0, 50]] = True
    rng = np.random.default_rng(1)
    assert all(sample_frame_pair(visible, 10, 5, rng) == (0, 50) for _ in range(20))
    with pytest.raises(ValueError, match="no visible frame is followed"):
        sample_frame_pair(np.eye(1, 10, 9, dtype=bool)[0], 10, 5, rng)


def test_pairs_are_deterministic_per_seed_epoch_index(trees: Path) -> None:
    cfg = cfg_for(trees, ("got10k", "coco"))
    ds = PairDataset(cfg, *load_sources(cfg))
    a, b = ds.sample(0, 5), ds.sample(0, 5)
    for k in KEYS:
        np.testing.assert_array_equal(a[k], b[k])
    other = PairDataset(cfg, *load_sources(cfg))  # a fresh object, as a worker or a resumed run has
    np.testing.assert_array_equal(other.sample(0, 5)["search"], a["search"])
    assert not np.array_equal(ds.sample(0, 6)["search"], a["search"])
    assert not np.array_equal(ds.sample(1, 5)["search"], a["search"])
    reseeded = PairDataset(cfg_for(trees, ("got10k", "coco"), seed=1), *load_sources(cfg))
    assert not np.array_equal(reseeded.sample(0, 5)["search"], a["search"])


def test_samples_respect_visibility_and_the_mixture(trees: Path) -> None:
    names = ("got10k", "lasot", "trackingnet", "coco", "folder")
    cfg = cfg_for(trees, names, weights=(4.0, 1.0, 1.0, 1.0, 1.0), samples_per_epoch=400)
    ds = PairDataset(cfg, *load_sources(cfg))
    counts: Counter[str] = Counter()
    got_first = ds.sources[0]
    for i in range(400):
        _, (name, seq, t, s) = ds.sample_with_origin(0, i)
        counts[name] += 1
        if name == "coco":
            assert t == s == 0
        else:
            assert t < s <= t + cfg.max_gap
        if name == "got10k" and seq == got_first.sequence_name(0):
            assert t not in (5, 6, 7) and s not in (5, 6, 7)  # absent frames are never drawn
    assert set(counts) == set(names)
    assert abs(counts["got10k"] / 400 - 0.5) < 0.08 and all(abs(counts[n] / 400 - 0.125) < 0.06 for n in names[1:])


def test_epoch_sampler_shards_reassemble_the_global_batch() -> None:
    one = list(EpochSampler(24, 0, 1, epoch=3))
    assert one[:2] == [(3, 0), (3, 1)] and len(one) == 24
    shards = [list(EpochSampler(24, r, 2, epoch=3)) for r in range(2)]
    assert [len(s) for s in shards] == [12, 12]
    b = 4  # per-rank batch; the single process uses 8
    for g in range(3):
        union = sorted(i for r in range(2) for _, i in shards[r][g * b : (g + 1) * b])
        assert union == [i for _, i in one[g * 8 : (g + 1) * 8]]
    resumed = EpochSampler(24, 1, 2, epoch=3, start=8)
    assert list(resumed) == shards[1][8:]
    resumed.set_epoch(4)
    assert next(iter(resumed)) == (4, 1) and len(resumed) == 12
    with pytest.raises(ValueError, match="rank 2 is not in"):
        EpochSampler(24, 2, 2)


def test_loader_yields_the_batch_contract(trees: Path) -> None:
    cfg = cfg_for(trees, ("got10k", "coco"), samples_per_epoch=20)
    loader = build_loader(cfg, batch_size=8, device="cpu")
    batches = list(loader)
    assert len(batches) == 2 and len(loader) == 2  # drop_last: 20 // 8
    for batch in batches:
        assert set(batch) == KEYS
        assert batch["template"].shape == (8, 3, 32, 32) and batch["search"].shape == (8, 3, 64, 64)
        assert batch["template_box"].shape == (8, 4) and batch["search_box"].shape == (8, 4)
        assert batch["template_valid"].shape == (8, 32, 32) and batch["search_valid"].shape == (8, 64, 64)
        for k in ("template", "search", "template_box", "search_box"):
            assert batch[k].dtype == torch.float32
        assert batch["template_valid"].dtype == torch.bool
        for k in ("template", "search"):
            assert batch[k].min() >= 0 and batch[k].max() <= 1 and batch[k].max() > 0.5
        wh = batch["search_box"][:, 2:]
        assert (wh > 0).all() and (wh < 1).all()
        centre = batch["search_box"][:, :2] + wh / 2
        assert (centre > 0.05).all() and (centre < 0.95).all()  # within the jitter's ±3/8 of the centre
        # the template is not jittered: its box sits at the crop centre, a quarter-ish of the side
        t_centre = batch["template_box"][:, :2] + batch["template_box"][:, 2:] / 2
        assert torch.allclose(t_centre, torch.full_like(t_centre, 0.5), atol=0.05)
    assert not batch["template"].is_pinned()


def test_batches_do_not_depend_on_workers_and_resume_mid_epoch(trees: Path) -> None:
    cfg = cfg_for(trees, ("got10k", "trackingnet"), samples_per_epoch=24)
    sources = load_sources(cfg)
    serial = list(build_loader(cfg, batch_size=4, sources=sources, epoch=2))
    parallel = list(build_loader(cfg, batch_size=4, sources=sources, epoch=2, num_workers=2))
    resumed = list(build_loader(cfg, batch_size=4, sources=sources, epoch=2, skip_batches=4))
    assert len(serial) == len(parallel) == 6 and len(resumed) == 2
    for a, b in zip(serial, parallel, strict=True):
        torch.testing.assert_close(a["search"], b["search"], rtol=0, atol=0)
    for a, b in zip(serial[4:], resumed, strict=True):
        torch.testing.assert_close(a["search_box"], b["search_box"], rtol=0, atol=0)
    # two ranks with batch 2 give exactly the single process's batch of 4
    ranks = [list(build_loader(cfg, batch_size=2, sources=sources, epoch=2, rank=r, world_size=2)) for r in range(2)]
    for g in range(6):  # global batch g holds indices 4g..4g+3: rank 0 the even ones, rank 1 the odd ones
        for r in range(2):
            torch.testing.assert_close(ranks[r][g]["template"], serial[g]["template"][r::2], rtol=0, atol=0)


def test_set_epoch_changes_the_pairs(trees: Path) -> None:
    cfg = cfg_for(trees, samples_per_epoch=8)
    loader = build_loader(cfg, batch_size=8, sources=load_sources(cfg))
    first = next(iter(loader))["search"]
    loader.sampler.set_epoch(1)
    assert not torch.equal(next(iter(loader))["search"], first)
    loader.sampler.set_epoch(0)
    torch.testing.assert_close(next(iter(loader))["search"], first, rtol=0, atol=0)


def test_unreadable_frame_is_an_error_not_a_skip(tmp_path: Path) -> None:
    write_got10k(tmp_path, num=1, frames=24)
    for f in (tmp_path / "train" / "GOT-10k_Train_000001").glob("000000[1-2]*.jpg"):
        f.write_bytes(b"not a jpeg")
    cfg = DataConfig(
        datasets=(DatasetEntry("got10k", root=str(tmp_path), split="train"),),
        template_size=32,
        search_size=64,
        samples_per_epoch=8,
    )
    ds = PairDataset(cfg, *load_sources(cfg))
    with pytest.raises(OSError, match=r"cannot be decoded"):
        for i in range(8):
            ds.sample(0, i)


def test_roots_from_the_command_line_win(trees: Path, tmp_path: Path) -> None:
    cfg = DataConfig(
        datasets=(DatasetEntry("got10k", root=str(tmp_path / "nowhere"), split="train"),),
        template_size=32,
        search_size=64,
        samples_per_epoch=8,
    )
    with pytest.raises(ValueError, match=r"nowhere' of dataset 'got10k' \(from data.datasets\[0\].root\)"):
        load_sources(cfg)
    sources, weights = load_sources(cfg, roots={"got10k": str(trees / "got10k")})
    assert len(sources) == 1 and weights.tolist() == [1.0] and len(sources[0]) == 3


def test_a_uav123_layout_tree_trains_through_the_benchmark_loader(tmp_path: Path) -> None:
    for name in ("synth_0000", "synth_0001"):  # the synthetic train split's layout
        boxes = moving_boxes(24)
        boxes[3] = np.nan
        for i in range(24):
            draw_frame(tmp_path / "data_seq" / "UAV123" / name / f"{i + 1:06d}.jpg", boxes[i])
        write_boxes_txt(tmp_path / "anno" / "UAV123" / f"{name}.txt", boxes)
    cfg = DataConfig(
        datasets=(DatasetEntry("uav123", root=str(tmp_path)),), template_size=32, search_size=64, samples_per_epoch=8
    )
    ds = PairDataset(cfg, *load_sources(cfg))
    origins = [ds.sample_with_origin(0, i)[1] for i in range(40)]
    assert {o[1] for o in origins} == {"synth_0000", "synth_0001"}
    assert all(o[0] == "uav123" and 3 not in o[2:] and o[2] < o[3] for o in origins)


def test_pairs_say_whether_their_size_is_a_target(trees: Path) -> None:
    entries = (
        DatasetEntry("got10k", root=str(trees / "got10k"), split="train"),
        DatasetEntry("coco", root=str(trees / "coco"), split="train2017", size_loss=False),
    )
    cfg = DataConfig(datasets=entries, samples_per_epoch=40, template_size=32, search_size=64, num_workers=0)
    # As the trainer calls it (sources loaded first) and without sources: the flags follow the config.
    for sources in (load_sources(cfg), None):
        loader = build_loader(cfg, batch_size=40, device="cpu", sources=sources)
        ds = loader.dataset
        (batch,) = list(loader)
        origins = [ds.sample_with_origin(0, i)[1][0] for i in range(40)]
        want = [0.0 if name == "coco" else 1.0 for name in origins]
        assert batch["size_supervised"].tolist() == want and 0.0 in want and 1.0 in want
    # Every dataset a size target (the default): the pairs keep the paper's keys only.
    plain = DataConfig(datasets=entries[:1], samples_per_epoch=8, template_size=32, search_size=64, num_workers=0)
    assert set(next(iter(build_loader(plain, batch_size=8, device="cpu")))) == KEYS
