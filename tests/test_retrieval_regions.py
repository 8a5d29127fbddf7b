"""The region stream: mask pooling, colour and geometry features, region-aware scores, and a model that
must use regions to rank (the whole image carries no answer)."""

import math

import cv2
import numpy as np
import pytest
import torch

from retrieval.encoders.base import torch_threads
from retrieval.encoders.regions import (
    COLOUR_DIM,
    GEOM_DIM,
    REGION_DIM,
    RegionEncoder,
    colour_stats,
    geometry,
    pool_mask,
)
from retrieval.model import Gallery, GalleryIndex, RelaXFormer, RelaXFormerConfig
from retrieval.train import SplitData, TrainConfig, evaluate_model, train


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):
        yield


class _Labels:
    """A segmenter double: fixed labels for every image."""

    version = "fixed-v1"

    def __init__(self, labels):
        self.labels = labels

    def __call__(self, image, path):
        return self.labels


def test_pool_mask_averages_the_cells_under_the_mask():
    fmap = torch.arange(16.0).reshape(1, 4, 4)
    mask = torch.zeros(1, 8, 8, dtype=torch.bool)
    mask[0, :4, :4] = True  # the top-left 2x2 cells: values 0, 1, 4, 5
    assert pool_mask(fmap, mask)[0, 0].item() == pytest.approx(2.5)
    tiny = torch.zeros(1, 8, 8, dtype=torch.bool)
    tiny[0, 7, 7] = True  # a quarter of one cell: falls back to that cell
    assert pool_mask(fmap, tiny)[0, 0].item() == pytest.approx(15.0)


def test_colour_and_geometry_features():
    img = np.zeros((40, 40, 3), np.uint8)
    img[10:20, 5:25] = (220, 20, 20)
    mask = np.zeros((40, 40), bool)
    mask[10:20, 5:25] = True
    red = colour_stats(img, mask)
    img2 = img.copy()
    img2[10:20, 5:25] = (20, 20, 220)
    blue = colour_stats(img2, mask)
    assert red.shape == (COLOUR_DIM,)
    assert red[1] > blue[1] and red[2] > blue[2]  # Lab a* (red-green) and b* (yellow-blue)
    assert red[6:].sum() == pytest.approx(1.0)
    # the whole image converted to Lab once (as the encoder does) gives the per-region values
    np.testing.assert_array_equal(colour_stats(img, mask, cv2.cvtColor(img, cv2.COLOR_RGB2LAB)), red)
    depth = np.full((40, 40), 2.0, np.float32)
    focal = 20 / math.tan(0.5)
    g = geometry(mask, depth, focal)
    assert g.shape == (GEOM_DIM,)
    np.testing.assert_allclose(g[:4], [5 / 40, 10 / 40, 25 / 40, 20 / 40])
    assert g[6] == pytest.approx(2.0)
    assert g[7] == pytest.approx(20 * 2.0 / focal, rel=1e-5)  # metric width
    assert geometry(mask, np.zeros_like(depth), focal)[9] == 0.0  # depth unknown


def test_region_encoder_shapes_order_and_cap(tmp_path):
    img = np.full((64, 64, 3), 90, np.uint8)
    labels = np.zeros((64, 64), np.int32)
    labels[0:30, 0:30] = 7  # large
    labels[40:48, 40:48] = 3  # small
    labels[60:62, 0:2] = 9  # below min_pixels
    img[40:48, 40:48] = (230, 200, 20)
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), img[..., ::-1])
    cv2.imwrite(str(tmp_path / "a.depth.png"), np.full((64, 64), 1500, np.uint16))
    enc = RegionEncoder(segmenter=_Labels(labels), image_size=64, map_size=2, max_regions=4, min_pixels=10)
    out = enc.features([img], [path])
    assert out["global"].shape == (1, 1280) and out["tokens"].shape == (1, 4, 1280)
    assert out["regions"].shape == (1, 4, REGION_DIM) and out["regions"].dtype == np.float16
    np.testing.assert_array_equal(out["region_mask"][0], [1, 1, 0, 0])
    geom = out["regions"][0, :, -GEOM_DIM:].astype(np.float32)
    assert geom[0, 4] > geom[1, 4]  # largest first
    assert geom[1, 6] == pytest.approx(1.5, abs=0.01)  # median depth read from the .depth.png
    # a cache never mixes segmenters: the version names it
    assert "fixed-v1" in enc.version
    other = _Labels(labels)
    other.version = "other-v1"
    assert enc.with_segmenter(other).version != enc.version
    capped = RegionEncoder(enc.base, _Labels(labels), image_size=64, map_size=2, max_regions=1, min_pixels=10)
    assert capped.features([img], [path])["region_mask"].sum() == 1


def test_gallery_scores_take_the_best_present_region():
    whole = torch.nn.functional.normalize(torch.tensor([[1.0, 0.0], [0.0, 1.0]]), dim=1)
    regions = torch.tensor([[[0.0, 1.0], [1.0, 0.0]], [[0.0, 1.0], [0.0, 1.0]]])
    mask = torch.tensor([[True, False], [True, True]])
    g = Gallery(whole, regions, mask)
    q = torch.tensor([[1.0, 0.0]])
    only_regions = g.scores(q, torch.tensor([0]), torch.tensor([1.0, 0.0]))
    # image 0's matching region is masked out: its best present region scores 0
    torch.testing.assert_close(only_regions, torch.tensor([[0.0, 0.0]]))
    only_whole = g.scores(q, torch.tensor([1]), torch.tensor([1.0, 0.0]))
    torch.testing.assert_close(only_whole, torch.tensor([[1.0, 0.0]]))
    index = GalleryIndex(["a", "b"], g, mix=torch.tensor([0.5, 0.5]))
    scores, idx = index.search(q, 5, torch.tensor([0]))
    assert idx.tolist() == [[0, 1]] and scores.shape == (1, 2)


TINY = dict(clip_image_dim=0, effnet_dim=8, effnet_tokens=0, sog_dim=0, clip_text_dim=0,
            max_noun_phrases=1, d_model=32, n_heads=2, image_layers=1, text_layers=1, embed_dim=16,
            dropout=0.0, region_dim=10, max_regions=3, minilm_dim=10)


def _region_task(n_worlds: int, per_world: int, seed: int) -> SplitData:
    """Each image holds 3 regions: one object code (one of 6, distinct within a world) and two clutter codes;
    the whole-image vector is noise.
    A query names one code (its one-hot text vector); its label image is the one image of its world whose
    regions contain that code — only a model reading regions can find it."""
    g = torch.Generator().manual_seed(seed)
    eye = torch.eye(10)  # codes 0-5 name objects; 6-9 are clutter no query names
    regions, image_ids, world_images = [], [], {}
    text, labels, worlds, keys = [], [], [], []
    for w in range(n_worlds):
        start = len(image_ids)
        codes = torch.randperm(6, generator=g)
        for i in range(per_world):
            own = codes[i % 6]
            others = torch.randint(6, 10, (2,), generator=g).tolist()
            regions.append(torch.stack([eye[own], eye[others[0]], eye[others[1]]]))
            image_ids.append(f"w{w}_i{i}")
        world_images[f"w{w}"] = list(range(start, len(image_ids)))
        for i in range(min(per_world, 6)):
            text.append(eye[codes[i]])
            labels.append(start + i)
            worlds.append(f"w{w}")
            keys.append((f"w{w}_q{i}", "target"))
    n, q = len(image_ids), len(labels)
    image_feats = {"effnet": torch.randn(n, 8, generator=g), "regions": torch.stack(regions),
                   "region_mask": torch.ones(n, 3)}
    t = torch.stack(text)
    text_feats = {"mode": torch.zeros(q, dtype=torch.long), "np_mask": torch.ones(q, 1, dtype=torch.bool)}
    for f in ("instruction", "standardized", "phrase"):
        text_feats[f"minilm/{f}"] = t
    text_feats["minilm/np"] = t.unsqueeze(1)
    rel = [frozenset({lab}) for lab in labels]
    return SplitData(image_ids, image_feats, world_images, text_feats, torch.tensor(labels),
                     [frozenset()] * q, rel, worlds, keys)


def test_a_model_with_regions_finds_what_only_a_region_shows():
    tr, va = _region_task(24, 6, 0), _region_task(6, 6, 1)
    cfg = RelaXFormerConfig(**TINY)
    model, _ = train(cfg, tr, va, TrainConfig(loss="infonce", epochs=30, batch_size=36, lr=3e-3, seed=0,
                                                select_k=1))
    r1 = evaluate_model(model, va, ks=(1,)).recall[1]
    assert r1 > 0.6, r1  # chance: 1/6
    blind = RelaXFormer(RelaXFormerConfig(**{**TINY, "region_dim": 0}))
    blind_model, _ = train(blind.config, tr, va, TrainConfig(loss="infonce", epochs=10, batch_size=36, lr=3e-3))
    assert evaluate_model(blind_model, va, ks=(1,)).recall[1] < 0.45


class _Counting(_Labels):
    """A segmenter double that counts its calls."""

    def __init__(self, labels):
        super().__init__(labels)
        self.calls = 0

    def __call__(self, image, path):
        self.calls += 1
        return self.labels


def test_onnx_runtime_gives_the_torch_features_and_segments_once_per_image(tmp_path):
    """The default runtime (ONNX Runtime) must give torch's features to float16 precision, so a cache
    filled by either serves both; and the cache path (key, then features) segments each image once."""
    from retrieval.cache import FeatureCache, cached_features
    from retrieval.encoders import EfficientNetLite0

    rng = np.random.default_rng(4)
    images = [rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for _ in range(3)]
    labels = np.zeros((64, 64), np.int32)
    labels[10:40, 10:40] = 2
    labels[45:60, 5:20] = 5
    out = {}
    for runtime in ("torch", "onnx"):
        enc = RegionEncoder(EfficientNetLite0(image_size=64, threads=1, runtime=runtime), _Labels(labels),
                            image_size=64, map_size=2, max_regions=4, min_pixels=10)
        out[runtime] = enc.features(images)
    assert out["onnx"].keys() == out["torch"].keys()
    for name in out["torch"]:
        a, b = out["torch"][name].astype(np.float32), out["onnx"][name].astype(np.float32)
        np.testing.assert_allclose(b, a, rtol=2e-3, atol=2e-3, err_msg=name)
    counting = _Counting(labels)
    enc = RegionEncoder(EfficientNetLite0(image_size=64, threads=1), counting, image_size=64, map_size=2,
                        max_regions=4, min_pixels=10)
    cached_features(enc, images, FeatureCache(tmp_path / "cache"))
    assert counting.calls == len(images)
