"""Training a tiny open_clip from scratch, saving it as a local weights file, loading it as an encoder."""

import numpy as np
import pytest

from retrieval.clip_train import ClipTrainConfig, clip_pairs, clip_spec, save_clip, train_clip
from retrieval.data import Dataset
from retrieval.encoders import OpenCLIP
from retrieval.encoders.base import torch_threads
from retrieval.synth import make_dataset
from tests.test_retrieval_encoders import TINY_CLIP


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):
        yield


def test_train_save_load(tmp_path):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=2, images_per_world=8, splits={"train": [0, 1]}))
    images, pairs = clip_pairs(ds, "train")
    assert len(images) == 16 and all(0 <= i < 16 and t.startswith("the ") for i, t in pairs)
    enc = OpenCLIP(arch=None, model_cfg=TINY_CLIP, seed=0)
    before = enc.encode_images(images[:3])
    hist = train_clip(enc, images, pairs, ClipTrainConfig(epochs=6, batch_size=16, lr=3e-3, seed=0))
    assert len(hist) == 6 and hist[-1]["loss"] < hist[0]["loss"]
    after = enc.encode_images(images[:3])
    assert not np.allclose(before, after)

    weights = save_clip(enc, tmp_path / "clip" / "tiny", TINY_CLIP)
    assert weights.name == "tiny.safetensors" and weights.with_suffix(".json").is_file()
    loaded = OpenCLIP(**clip_spec(weights))
    np.testing.assert_allclose(loaded.encode_images(images[:3]), after, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(loaded.encode_texts(["the red mug"]), enc.encode_texts(["the red mug"]),
                               rtol=1e-4, atol=1e-5)
    assert "file-" in loaded.version and loaded.version != OpenCLIP(arch=None, model_cfg=TINY_CLIP).version
    with pytest.raises(ValueError, match="open_clip config"):
        clip_spec(tmp_path / "nope.safetensors")
