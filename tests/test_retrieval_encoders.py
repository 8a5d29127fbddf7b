"""Frozen encoders (real weights where the packages ship them), the overlay stream and the feature cache."""

import numpy as np
import pytest

from retrieval.cache import FeatureCache, cached_features
from retrieval.data import Dataset
from retrieval.encoders import EfficientNetLite0, OpenCLIP, SegOverlay, content_hash, overlay_masks
from retrieval.encoders.base import torch_threads
from retrieval.synth import make_dataset

TINY_CLIP = {"embed_dim": 32,
             "vision_cfg": {"layers": 1, "width": 32, "patch_size": 16, "image_size": 32, "head_width": 16},
             "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1}}


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):  # small models on a shared 2-core machine: 1 thread is much faster
        yield


def _images(n, size=64, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for _ in range(n)]


@pytest.fixture(scope="module")
def effnet():
    return EfficientNetLite0(image_size=96, with_map=True, map_size=3, batch_size=2, threads=1)


def test_efficientnet_imagenet_features(effnet):
    ims = _images(3)
    f = effnet.features(ims)
    assert f["global"].shape == (3, 1280) and f["global"].dtype == np.float32
    assert f["tokens"].shape == (3, 9, 1280)
    np.testing.assert_allclose(f["tokens"].mean(1), f["global"], rtol=1e-4, atol=1e-5)
    # batched == one by one; different images differ
    np.testing.assert_allclose(effnet.encode_images(ims[:1])[0], f["global"][0], rtol=1e-4, atol=1e-4)
    assert not np.allclose(f["global"][0], f["global"][1])
    assert "57934424" in effnet.version and "96px" in effnet.version
    with pytest.raises(ValueError, match="uint8"):
        effnet.features([np.zeros((8, 8), np.uint8)])


def test_openclip_tiny_random_is_deterministic():
    a = OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=3)
    b = OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=3)
    ims = _images(2)
    ea, eb = a.encode_images(ims), b.encode_images(ims)
    assert ea.shape == (2, 32)
    np.testing.assert_allclose(ea, eb, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(ea, axis=1), 1.0, rtol=1e-5)
    t = a.encode_texts(["the red mug", "the white cabinet"])
    assert t.shape == (2, 32) and np.isfinite(t).all()
    assert a.version == b.version and "random-seed3" in a.version
    assert OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=4).version != a.version
    with pytest.raises(ValueError, match="local weights file"):
        OpenCLIP(arch="ViT-B-32", pretrained="openai")


def test_openclip_local_weights_file(tmp_path):
    from safetensors.torch import save_file

    a = OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=1)
    path = tmp_path / "tiny.safetensors"  # a local weights file; no pickle
    save_file({k: v.contiguous() for k, v in a.model.state_dict().items()}, str(path))
    b = OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=2, pretrained=str(path))
    ims = _images(2)
    np.testing.assert_allclose(a.encode_images(ims), b.encode_images(ims), rtol=1e-5)
    assert "file-" in b.version


def test_minilm_sentence_encoder():
    pytest.importorskip("sentence_transformers")
    from retrieval.encoders import MiniLM

    enc = MiniLM(threads=1)
    e = enc.encode_texts(["the red mug", "a red cup", "the white cabinet by the window"])
    assert e.shape == (3, 384)
    sim = e @ e.T
    assert sim[0, 1] > sim[0, 2]  # real pretrained weights: mug ≈ cup, not cabinet


def test_overlay_stream_reads_seg_files(tmp_path, effnet):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=1, images_per_world=2, splits={"train": [0]}))
    w = ds.world("w00")
    rgb = [w.load_rgb(r) for r in w.images]
    paths = [w.image_path(r) for r in w.images]
    sog = SegOverlay(effnet)
    painted = overlay_masks(rgb[0], w.load_seg(w.images[0]))
    assert painted.shape == rgb[0].shape and not np.array_equal(painted, rgb[0])
    f = sog.features(rgb, paths)
    assert f["global"].shape == (2, 1280)
    assert not np.allclose(f["global"], effnet.features(rgb)["global"])
    assert sog.version.startswith("sog2(oracle-masks-v1") and effnet.version in sog.version
    assert sog.content_key(rgb[0], paths[0]) != content_hash(rgb[0])
    with pytest.raises(ValueError, match="needs the image's path"):
        sog.features(rgb)


class CountingEncoder:
    """Test double: features = mean colour, counts how many images it really encoded."""

    dim = 3

    def __init__(self, version="count-v1"):
        self.version = version
        self.calls = 0

    def content_key(self, image, path=None):
        return content_hash(image)

    def features(self, images, paths=None):
        self.calls += len(images)
        return {"global": np.array([im.reshape(-1, 3).mean(0) for im in images], np.float32).reshape(-1, 3)}


def test_cache_hits_and_invalidation(tmp_path):
    cache = FeatureCache(tmp_path / "cache")
    enc = CountingEncoder()
    ims = _images(3, size=8)
    first = cached_features(enc, ims, cache)
    assert enc.calls == 3
    again = cached_features(enc, ims, cache)
    assert enc.calls == 3 and cache.hits == 3
    np.testing.assert_array_equal(first["global"], again["global"])
    # a changed image recomputes only that image
    changed = [ims[0], ims[1].copy(), ims[2]]
    changed[1][0, 0, 0] ^= 1
    cached_features(enc, changed, cache)
    assert enc.calls == 4
    # a changed encoder version recomputes everything, never reusing the old entries
    enc2 = CountingEncoder("count-v2")
    cached_features(enc2, ims, cache)
    assert enc2.calls == 3
    # no temp files left behind, one file per (image, version)
    files = list((tmp_path / "cache").rglob("*"))
    assert not [f for f in files if f.name.startswith(".")]
    assert len([f for f in files if f.suffix == ".safetensors"]) == 3 + 1 + 3


def test_cache_treats_corrupt_entry_as_miss(tmp_path):
    cache = FeatureCache(tmp_path)
    enc = CountingEncoder()
    ims = _images(1, size=8)
    cached_features(enc, ims, cache)
    path = cache.path(content_hash(ims[0]), enc.version)
    path.write_bytes(b"\x00garbage")
    out = cached_features(enc, ims, cache)
    assert enc.calls == 2 and out["global"].shape == (1, 3)
    assert cache.get(content_hash(ims[0]), enc.version) is not None
    with pytest.raises(ValueError, match="hex digest"):
        cache.path("../etc", "v")
