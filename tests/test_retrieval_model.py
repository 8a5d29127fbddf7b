"""RelaX-Former-like model on tiny configs: shapes, stream ablations, checkpoints, gallery ranking, and the
featurizer feeding it."""

import hashlib
import json

import numpy as np
import pytest
import torch

from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import FeatureSpec, Featurizer, to_torch
from retrieval.model import CheckpointError, GalleryIndex, RelaXFormer, RelaXFormerConfig
from retrieval.synth import make_dataset

TINY = dict(clip_image_dim=16, effnet_dim=24, effnet_tokens=4, sog_dim=24, sog_tokens=0, minilm_dim=12,
            clip_text_dim=16, max_noun_phrases=3, d_model=32, n_heads=2, image_layers=1, text_layers=1,
            embed_dim=8, dropout=0.0)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):  # small models on a shared 2-core machine: 1 thread is much faster
        yield


def _feats(cfg: RelaXFormerConfig, b=5, q=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = {"clip": torch.randn(b, cfg.clip_image_dim, generator=g),
           "effnet": torch.randn(b, cfg.effnet_dim, generator=g),
           "effnet_tokens": torch.randn(b, max(cfg.effnet_tokens, 1), cfg.effnet_dim, generator=g),
           "sog": torch.randn(b, cfg.sog_dim, generator=g)}
    txt = {"mode": torch.tensor([0, 1] * (q // 2)),
           "np_mask": torch.tensor([[True, True, False]] * q)}
    for enc, d in (("minilm", cfg.minilm_dim), ("clip", cfg.clip_text_dim)):
        for f in ("instruction", "standardized", "phrase"):
            txt[f"{enc}/{f}"] = torch.randn(q, d, generator=g)
        txt[f"{enc}/np"] = torch.randn(q, 3, d, generator=g)
    return img, txt


def test_forward_shapes_and_unit_norm():
    cfg = RelaXFormerConfig(**TINY)
    model = RelaXFormer(cfg).eval()
    img, txt = _feats(cfg)
    sim = model(txt, img)
    assert sim.shape == (4, 5)
    assert sim.abs().max() <= 1.0 + 1e-5
    e = model.embed_images(img)
    torch.testing.assert_close(e.norm(dim=1), torch.ones(5))
    # mode matters: same text, other mode -> other embedding
    flipped = dict(txt, mode=1 - txt["mode"])
    assert not torch.allclose(model.embed_queries(txt), model.embed_queries(flipped))
    # padded noun phrases are ignored
    noisy = dict(txt)
    noisy["minilm/np"] = txt["minilm/np"].clone()
    noisy["minilm/np"][:, 2] = 1e3
    torch.testing.assert_close(model.embed_queries(txt), model.embed_queries(noisy))


@pytest.mark.parametrize("disabled", [dict(clip_image_dim=0), dict(effnet_dim=0, effnet_tokens=0),
                                      dict(sog_dim=0), dict(effnet_tokens=0), dict(clip_text_dim=0),
                                      dict(minilm_dim=0)])
def test_each_stream_can_be_disabled(disabled):
    cfg = RelaXFormerConfig(**{**TINY, **disabled})
    model = RelaXFormer(cfg).eval()
    img, txt = _feats(RelaXFormerConfig(**TINY))
    for k in list(img):
        if k not in cfg.image_streams():
            del img[k]
    assert model(txt, img).shape == (4, 5)
    with pytest.raises(ValueError, match="every image stream"):
        RelaXFormerConfig(**{**TINY, "clip_image_dim": 0, "effnet_dim": 0, "sog_dim": 0}).validate()


def test_save_load_roundtrip_and_errors(tmp_path):
    cfg = RelaXFormerConfig(**TINY)
    model = RelaXFormer(cfg).eval()
    img, txt = _feats(cfg)
    model.save(tmp_path / "ck", extra={"spec": {"a": 1}})
    assert sorted(p.name for p in (tmp_path / "ck").iterdir()) == ["config.json", "model.safetensors"]
    loaded, extra = RelaXFormer.load(tmp_path / "ck")
    assert extra == {"spec": {"a": 1}} and loaded.config == cfg
    torch.testing.assert_close(loaded(txt, img), model(txt, img))

    with pytest.raises(CheckpointError, match="directory missing"):
        RelaXFormer.load(tmp_path / "nope")
    (tmp_path / "ck" / "model.safetensors").write_bytes(b"\x00" * 20)
    with pytest.raises(CheckpointError, match="corrupt"):
        RelaXFormer.load(tmp_path / "ck")
    (tmp_path / "ck" / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="model.safetensors: missing"):
        RelaXFormer.load(tmp_path / "ck")
    RelaXFormer(RelaXFormerConfig(**{**TINY, "d_model": 64})).save(tmp_path / "other")
    meta = json.loads((tmp_path / "other" / "config.json").read_text())
    meta["config"]["d_model"] = 32
    (tmp_path / "other" / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="does not fit"):
        RelaXFormer.load(tmp_path / "other")
    (tmp_path / "other" / "config.json").write_text("{")
    with pytest.raises(CheckpointError, match="corrupt"):
        RelaXFormer.load(tmp_path / "other")


def test_gallery_index_topk():
    emb = torch.nn.functional.normalize(torch.randn(10, 8), dim=1)
    index = GalleryIndex([f"i{n}" for n in range(10)], emb)
    scores, idx = index.search(emb[[3, 7]], k=4)
    assert idx[:, 0].tolist() == [3, 7]
    assert (scores[:, :-1] >= scores[:, 1:]).all()
    assert index.search(emb[:1], k=50)[1].shape == (1, 10)
    with pytest.raises(ValueError):
        GalleryIndex(["a"], emb)


class HashText:
    """Test double for a sentence encoder: a deterministic random unit vector per text."""

    dim = 12
    version = "hash-text-v1"

    def __init__(self):
        self.seen = 0

    def encode_texts(self, texts):
        self.seen += len(texts)
        out = []
        for t in texts:
            seed = int(hashlib.sha256(t.encode()).hexdigest()[:8], 16)
            v = np.random.default_rng(seed).standard_normal(self.dim).astype(np.float32)
            out.append(v / np.linalg.norm(v))
        return np.array(out, np.float32).reshape(-1, self.dim)


def test_featurizer_feeds_model(tmp_path):
    from tests.test_retrieval_encoders import TINY_CLIP

    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=1, images_per_world=3, splits={"train": [0]}))
    w = ds.world("w00")
    spec = FeatureSpec(clip={"arch": None, "model_cfg": TINY_CLIP, "seed": 0}, effnet={"image_size": 64},
                       effnet_map=2, sog=True, minilm=True, max_noun_phrases=3, threads=1)
    text = HashText()
    fz = Featurizer(spec, cache=tmp_path / "cache", encoders={"minilm": text})
    imgs = [w.load_rgb(r) for r in w.images]
    feats = fz.image_features(imgs, [w.image_path(r) for r in w.images])
    assert feats["clip"].shape == (3, 32) and feats["effnet_tokens"].shape == (3, 4, 1280)
    assert feats["sog"].shape == (3, 1280) and "sog_tokens" not in feats
    ins = w.instructions[0]
    t = fz.text_features([(ins.instruction, "target", ""), (ins.instruction, "receptacle", "")])
    assert t["minilm/phrase"].shape == (2, 12) and t["clip/np"].shape == (2, 3, 32)
    assert t["np_mask"].tolist() == [[True, True, False]] * 2
    assert not np.allclose(t["minilm/phrase"][0], t["minilm/phrase"][1])  # target vs receptacle phrase
    seen = text.seen
    fz.text_features([(ins.instruction, "target", "")])
    assert text.seen == seen  # memoised
    model = RelaXFormer(fz.model_config(d_model=32, n_heads=2, image_layers=1, text_layers=1, embed_dim=8))
    assert model.eval()(to_torch(t), to_torch(feats)).shape == (2, 3)
