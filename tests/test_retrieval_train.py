"""Training end to end on a tiny synthetic dataset (real frozen encoders at tiny sizes)."""

import json

import pytest
import torch

from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import FeatureSpec, Featurizer
from retrieval.model import RelaXFormer
from retrieval.synth import make_dataset
from retrieval.train import TrainConfig, build_split, evaluate_model, train, unlabeled_mask
from tests.test_retrieval_encoders import TINY_CLIP

SPEC = FeatureSpec(clip={"arch": None, "model_cfg": TINY_CLIP, "seed": 0}, effnet={"image_size": 64},
                   effnet_map=2, sog=True, minilm=False, max_noun_phrases=3, threads=1)
SMALL = dict(d_model=32, n_heads=2, image_layers=1, text_layers=1, embed_dim=16, dropout=0.0)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):  # tiny models on a shared 2-core machine: 1 thread is much faster
        yield


@pytest.fixture(scope="module")
def splits(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    ds = Dataset(make_dataset(root / "ds", n_worlds=4, images_per_world=10, seed=1))
    fz = Featurizer(SPEC, cache=root / "cache")
    return fz, build_split(ds, "train", fz), build_split(ds, "val", fz)


def test_split_tensors(splits):
    fz, tr, va = splits
    assert len(tr.image_ids) == 30 and set(tr.world_images) == {"w00", "w01", "w02"}
    assert tr.image_feats["effnet_tokens"].shape == (30, 4, 1280)
    assert len(tr) == tr.text_feats["mode"].shape[0] == len(tr.positives)
    for i in range(len(tr)):
        assert int(tr.label[i]) in tr.relevant[i]
    mask = unlabeled_mask(tr, torch.arange(len(tr)))
    assert not mask.diagonal().any()
    a, b = next((a, b) for a in range(len(tr)) for b in range(len(tr)) if mask[a, b])
    assert int(tr.label[b]) in tr.positives[a] or int(tr.label[b]) == int(tr.label[a])


def test_train_two_epochs_deterministic_with_checkpoint(splits, tmp_path):
    fz, tr, va = splits
    cfg = fz.model_config(**SMALL)
    tc = TrainConfig(epochs=2, batch_size=8, lr=1e-3, seed=7)
    extra = {"features": SPEC.to_dict()}
    model, result = train(cfg, tr, va, tc, out_dir=tmp_path / "ck", extra=extra)
    hist = result.history
    assert [h["epoch"] for h in hist] == [1, 2]
    n = len(tr)
    assert all(h["batches"] == n // 8 + (n % 8 > 1) for h in hist)  # a last batch of 1 has no negative
    assert hist[1]["loss"] < hist[0]["loss"]
    assert "val_R@10" in hist[0] and 0.0 <= hist[0]["val_R@10"] <= 1.0
    assert result.best_epoch in (1, 2)
    saved = json.loads((tmp_path / "ck" / "config.json").read_text())
    assert saved["extra"]["train"]["epoch"] == result.best_epoch and saved["extra"]["features"]["sog"]
    assert json.loads((tmp_path / "ck" / "history.json").read_text()) == hist
    loaded, _ = RelaXFormer.load(tmp_path / "ck")
    rep = evaluate_model(loaded, va)
    assert rep.recall[10] == pytest.approx(result.best_metric)
    # same seed, same data -> same losses
    _, again = train(cfg, tr, va, tc)
    assert [h["loss"] for h in again.history] == [h["loss"] for h in hist]


def test_training_learns_on_train_split(splits):
    fz, tr, _ = splits
    cfg = fz.model_config(**SMALL)
    torch.manual_seed(0)
    before = evaluate_model(RelaXFormer(cfg), tr).mrr
    model, result = train(cfg, tr, None, TrainConfig(epochs=30, batch_size=16, lr=3e-3, seed=0))
    assert result.history[-1]["loss"] < result.history[0]["loss"]
    assert evaluate_model(model, tr).mrr > before + 0.1
