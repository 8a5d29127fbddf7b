"""Per-world feature packs: same features as the per-image cache, served without decoding images, and
never stale (a rewritten image or another encoder version misses the pack)."""

import os

import numpy as np
import pytest

from retrieval.data import Dataset
from retrieval.features import FeatureSpec, Featurizer
from retrieval.packs import pack_path, world_features
from retrieval.runs import feature_spec
from retrieval.synth import make_dataset

STREAMS = ("effnet", "effnet_tokens", "regions")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("packs") / "ds", n_worlds=2, images_per_world=3, size=64)


def featurizer(cache, size=64):
    return Featurizer(FeatureSpec.from_dict(feature_spec(STREAMS, None, size).to_dict()), cache=cache)


def test_pack_equals_per_image_features_and_skips_decoding(ds, tmp_path, monkeypatch):
    world = Dataset(ds).world("w00")
    records = list(world.images)
    plain = featurizer(tmp_path / "c").image_features([world.load_rgb(r) for r in records],
                                                      [world.image_path(r) for r in records])
    fz = featurizer(tmp_path / "c")
    first = world_features(fz, world)  # from the per-image cache; writes the pack
    assert pack_path(fz, world).is_file() and fz.cache.pack_hits == 0
    fz2 = featurizer(tmp_path / "c")
    world2 = Dataset(ds).world("w00")
    monkeypatch.setattr(type(world2), "load_rgb", lambda *a: pytest.fail("a pack hit decoded an image"))
    second = world_features(fz2, world2)
    assert fz2.cache.pack_hits == 1 and fz2.cache.hits == fz2.cache.misses == 0
    assert sorted(first) == sorted(second) == sorted(plain)
    for k in plain:
        np.testing.assert_array_equal(second[k], plain[k])
        assert second[k].dtype == plain[k].dtype == np.float32  # as cached_features returns
    from safetensors import safe_open

    with safe_open(str(pack_path(fz, world)), framework="numpy") as f:  # stored at the cache's precision
        assert {f.get_tensor(k).dtype for k in f.keys()} == {np.dtype(np.float16)}


def test_changed_image_or_encoder_misses_the_pack(ds, tmp_path):
    world = Dataset(ds).world("w01")
    world_features(featurizer(tmp_path / "c"), world)
    image = world.image_path(world.images[0])
    st = image.stat()
    os.utime(image, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # the world was rebuilt
    fz = featurizer(tmp_path / "c")
    world_features(fz, Dataset(ds).world("w01"))
    assert fz.cache.pack_hits == 0 and fz.cache.hits == 3  # served from the per-image cache again
    other = featurizer(tmp_path / "c", size=96)  # another encoder version: its own pack
    assert pack_path(other, world) != pack_path(fz, world)
    world_features(other, Dataset(ds).world("w01"))
    assert other.cache.pack_hits == 0 and other.cache.misses == 3


def test_unreadable_pack_is_rewritten(ds, tmp_path):
    world = Dataset(ds).world("w00")
    fz = featurizer(tmp_path / "c")
    world_features(fz, world)
    pack_path(fz, world).write_bytes(b"not a safetensors file")
    again = featurizer(tmp_path / "c")
    feats = world_features(again, Dataset(ds).world("w00"))
    assert again.cache.pack_hits == 0 and len(feats["effnet"]) == 3
    third = featurizer(tmp_path / "c")
    world_features(third, Dataset(ds).world("w00"))
    assert third.cache.pack_hits == 1
