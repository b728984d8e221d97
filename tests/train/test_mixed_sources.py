"""Training on several sources at once: weighted sampling, partial labels (road surface only), the road head."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import load_file
from test_segmentation import TINY, TINY_MODEL, H, W

from _helpers import write_bdd
from freespace.core.errors import FreespaceInputError
from freespace.drive import get_scheme, load_road_dataset
from freespace.train.segmentation import (
    SegTrainConfig,
    SlotData,
    TrainSource,
    TrainSourceSpec,
    augment_sample,
    road_target_lut,
    train_segmentation,
)

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def write_camvid(root: Path, n: int = 4, seed: int = 0) -> Path:
    """CamVid's layout: road (3) below a horizon, sky (0) above, a car (8) on the road."""
    rng = np.random.default_rng(seed)
    for split in ("train", "val"):
        (root / split).mkdir(parents=True, exist_ok=True)
        (root / f"{split}annot").mkdir(parents=True, exist_ok=True)
        for i in range(n):
            ids = np.zeros((H, W), np.uint8)
            ids[H // 2 :] = 3
            ids[H // 2 : H // 2 + 4, 5:12] = 8
            image = np.stack([ids * 30, 200 - ids * 20, np.full_like(ids, 90)], -1).astype(np.int16)
            image = np.clip(image + rng.integers(-10, 11, image.shape), 0, 255).astype(np.uint8)
            Image.fromarray(image).save(root / split / f"0001TP_{i:06d}.png")
            Image.fromarray(ids).save(root / f"{split}annot" / f"0001TP_{i:06d}.png")
    return root


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    bdd = load_road_dataset(write_bdd(tmp_path_factory.mktemp("bdd")), "bdd100k", "train")
    camvid = load_road_dataset(write_camvid(tmp_path_factory.mktemp("camvid")), "camvid", "train")
    return bdd, camvid


def test_road_target_lut_of_the_default_scheme():
    s = get_scheme("default")
    lut = road_target_lut(s)
    road, not_road = s.partial_id("road_surface"), s.partial_id("not_drivable")
    # background unknown (BDD's background holds road that is not drivable), lanes road, obstacle not road
    assert lut[[0, 1, 2, 3]].tolist() == [255, 1, 1, 0]
    assert lut[road] == 1 and lut[not_road] == 0 and lut[255] == 255


def test_weighted_sampling_is_seeded_and_follows_the_weights(sources):
    bdd, camvid = sources
    config = replace(TINY, seed=3)
    stream = SlotData([TrainSource("bdd", bdd, 3.0), TrainSource("camvid", camvid, 1.0)], config, (0.5,) * 3)
    picks = [stream.source_of(k)[0] for k in range(2000)]
    assert 0.70 < picks.count(0) / 2000 < 0.80  # 3 : 1
    again = SlotData([TrainSource("bdd", bdd, 3.0), TrainSource("camvid", camvid, 1.0)], config, (0.5,) * 3)
    assert [again.source_of(k) for k in range(50)] == [stream.source_of(k) for k in range(50)]
    x, y = stream[5]
    assert x.shape == (3, *config.crop_size) and y.shape == config.crop_size


def test_mixed_training_learns_from_partial_labels_without_the_lane_split(sources, tmp_path):
    """A source of road surface only moves each pixel out of the classes its label rules out (the loss's own test,
    test_losses.py, shows that the gradient keeps the lane split as it is)."""
    _, camvid = sources
    config = replace(TINY, iterations=8, lr=0.05, hflip=False, color_jitter=0.0, scale_range=(1.0, 1.0))
    before = train_segmentation(
        [TrainSource("camvid", camvid)], replace(config, iterations=1), tmp_path / "a", stop_after=0, log=None
    ).model
    after = train_segmentation([TrainSource("camvid", camvid)], config, tmp_path / "b", log=None).model
    x = torch.from_numpy(np.array(camvid[0].image)).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        p0, p1 = before(x).softmax(1)[0], after(x).softmax(1)[0]
    road = torch.from_numpy(camvid[0].labels == get_scheme("default").partial_id("road_surface"))
    # not-road pixels lose drivable probability: what the partial label rules out
    sky = ~road
    assert float((p1[1] + p1[2])[sky].mean()) < float((p0[1] + p0[2])[sky].mean())
    # road pixels lose obstacle probability
    assert float(p1[3][road].mean()) < float(p0[3][road].mean())


def test_mixed_training_with_road_head_is_deterministic_and_resumes(sources, tmp_path):
    bdd, camvid = sources
    model = replace(TINY_MODEL, road_head=True)
    config = replace(TINY, model=model, road_weight=0.5, blur_prob=0.5, jpeg_prob=0.5, iterations=4)
    mixed = [TrainSource("bdd", bdd, 1.0), TrainSource("camvid", camvid, 1.0)]
    full = train_segmentation(mixed, config, tmp_path / "full", log=None)
    train_segmentation(mixed, config, tmp_path / "again", log=None)
    half = train_segmentation(mixed, config, tmp_path / "half", stop_after=2, log=None)
    assert half.iteration == 2
    rest = train_segmentation(mixed, config, tmp_path / "half", resume=True, log=None)
    a, b, c = (load_file(tmp_path / d / "model.safetensors") for d in ("full", "again", "half"))
    assert all(torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]) for k in a)
    assert "road.weight" in a and rest.iteration == 4
    assert all(np.isfinite(v) for v in full.history["loss"])


def test_road_weight_needs_a_road_head(sources, tmp_path):
    bdd, _ = sources
    with pytest.raises(FreespaceInputError, match="road_head"):
        train_segmentation(bdd, replace(TINY, road_weight=1.0), tmp_path / "x", log=None)


def test_blur_and_jpeg_change_only_the_image():
    rng_image = np.random.default_rng(0)
    image = rng_image.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    labels = rng_image.integers(0, 4, (30, 40), dtype=np.uint8)
    plain = augment_sample(image, labels, np.random.default_rng(1), crop_size=(30, 40), scale_range=(1, 1))
    # probabilities 0 draw nothing: the crop is the one older recipes made
    zero = augment_sample(
        image, labels, np.random.default_rng(1), crop_size=(30, 40), scale_range=(1, 1), blur_prob=0.0, jpeg_prob=0.0
    )
    assert np.array_equal(plain[0], zero[0])
    both = augment_sample(
        image, labels, np.random.default_rng(1), crop_size=(30, 40), scale_range=(1, 1), blur_prob=1.0, jpeg_prob=1.0
    )
    assert np.array_equal(both[1], plain[1]) and not np.allclose(both[0], plain[0])
    assert both[0].dtype == np.float32 and both[0].min() >= 0 and both[0].max() <= 1


def test_sources_in_a_config_file_round_trip(tmp_path):
    text = (REPO / "configs" / "drive" / "real_roads.toml").read_text()
    config = SegTrainConfig.from_dict(tomllib.loads(text))
    assert [s.name for s in config.sources] == ["sim", "camvid", "idd"]
    assert config.backbone_weights == "imagenet" and config.model.road_head
    assert SegTrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(FreespaceInputError, match="unknown key"):
        SegTrainConfig.from_dict({"sources": [{"name": "a", "path": "x", "colour": 1}]})
    with pytest.raises(FreespaceInputError, match="duplicate"):
        SegTrainConfig.from_dict({"sources": [{"name": "a", "path": "x"}, {"name": "a", "path": "y"}]})
    with pytest.raises(FreespaceInputError, match="weight"):
        TrainSourceSpec("a", "x", weight=float("nan"))


def _road_factored(iterations: int) -> SegTrainConfig:
    """The tiny recipe with a road-factored head taught by its road head, on whole unmirrored frames."""
    model = replace(TINY_MODEL, road_head=True, road_factored=True)
    return replace(
        TINY, model=model, road_weight=1.0, iterations=iterations, lr=0.05, hflip=False, color_jitter=0.0,
        scale_range=(1.0, 1.0),
    )  # fmt: skip


def test_road_factored_training_carries_road_into_the_drivable_classes(sources, tmp_path):
    """Trained on road-surface labels alone, a road-factored model's drivable classes come to tell road from the
    rest, though no pixel was labelled with a lane class: P(ego) + P(other) = P(road) P(drivable | road)."""
    _, camvid = sources
    config = _road_factored(iterations=24)
    before = train_segmentation([TrainSource("camvid", camvid)], config, tmp_path / "a", stop_after=0, log=None)
    after = train_segmentation([TrainSource("camvid", camvid)], config, tmp_path / "b", log=None)
    x = torch.from_numpy(np.array(camvid[0].image)).permute(2, 0, 1)[None].float() / 255
    with torch.no_grad():
        p0, p1 = before.model(x).exp()[0], after.model(x).exp()[0]
    road = torch.from_numpy(camvid[0].labels == get_scheme("default").partial_id("road_surface"))
    drivable0, drivable1 = p0[1] + p0[2], p1[1] + p1[2]
    assert abs(float(drivable0[road].mean()) - float(drivable0[~road].mean())) < 0.03
    assert float(drivable1[road].mean()) > float(drivable1[~road].mean()) + 0.08


def test_road_drivable_prior_raises_the_drivable_share_of_road(sources, tmp_path):
    """With the prior, road-surface pixels learn P(drivable | road) towards 1; without it that share is untaught."""
    _, camvid = sources
    config = _road_factored(iterations=12)
    x = torch.from_numpy(np.array(camvid[0].image)).permute(2, 0, 1)[None].float() / 255
    road = torch.from_numpy(camvid[0].labels == get_scheme("default").partial_id("road_surface"))
    share = {}
    for w in (0.0, 1.0):
        net = train_segmentation(
            [TrainSource("camvid", camvid)], replace(config, road_drivable_prior=w), tmp_path / f"w{w}", log=None
        ).model
        with torch.no_grad():
            logits, r = net.forward_with_road(x)
        p = logits.exp()[0]
        share[w] = float(((p[1] + p[2]) / torch.sigmoid(r[0, 0]))[road].mean())  # P(drivable | road)
    assert share[1.0] > share[0.0] + 0.1
    with pytest.raises(FreespaceInputError, match="road_drivable_prior"):
        SegTrainConfig(road_drivable_prior=-1.0)


def test_paste_hood_covers_the_bottom_and_labels_it():
    from freespace.train.segmentation import paste_hood

    rng = np.random.default_rng(0)
    image = rng.random((60, 80, 3), dtype=np.float32)
    labels = np.full((60, 80), 4, np.uint8)  # road surface everywhere
    out, lab = paste_hood(image, labels, np.random.default_rng(1), 5)
    hood = lab == 5
    assert hood[-1].all() and not hood[:40].any()  # the bottom row is hood, the top two thirds never
    rows = np.flatnonzero(hood.any(axis=1))
    assert np.all(np.diff(rows) == 1)  # one band from its edge down
    unchanged = np.abs(out - image).max(axis=2) == 0
    assert unchanged[:40].all() and not unchanged[-1].any()
    again = paste_hood(image, labels, np.random.default_rng(1), 5)
    assert np.array_equal(again[0], out) and np.array_equal(again[1], lab)  # seeded
    assert out.dtype == np.float32 and 0 <= out.min() and out.max() <= 1


def test_paste_dashboard_covers_the_bottom_and_labels_it():
    from freespace.train.segmentation import paste_dashboard

    rng = np.random.default_rng(0)
    image = rng.random((100, 160, 3), dtype=np.float32)
    labels = np.full((100, 160), 4, np.uint8)
    for seed in range(20):
        out, lab = paste_dashboard(image, labels, np.random.default_rng(seed), 5)
        dash = lab == 5
        assert dash[-1].all() and not dash[:70].any()  # the bottom row always, never above 0.75 of the height
        assert np.array_equal(lab[~dash], labels[~dash])  # the rest keeps its labels
        assert np.abs(out - image)[:50].max() == 0  # the windscreen glow stays near the edge
        assert out.dtype == np.float32 and 0 <= out.min() and out.max() <= 1
    again = paste_dashboard(image, labels, np.random.default_rng(19), 5)
    assert np.array_equal(again[0], out) and np.array_equal(again[1], lab)  # seeded


def test_dashboard_prob_zero_draws_nothing_so_older_recipes_keep_their_crops():
    from freespace.train.segmentation import augment_sample

    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)
    labels = rng.integers(0, 4, (90, 160), dtype=np.uint8)
    kw = {"crop_size": (64, 96), "hood_prob": 0.5, "blur_prob": 0.3, "jpeg_prob": 0.3}
    a = augment_sample(image, labels, np.random.default_rng(3), **kw)
    b = augment_sample(image, labels, np.random.default_rng(3), **kw, dashboard_prob=0.0)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = augment_sample(image, labels, np.random.default_rng(3), **kw, dashboard_prob=1.0, hood_label=5)
    assert (c[1][-1] == 5).all()
