"""Dense Labeler with a scripted retriever and an oracle verifier (test doubles), then training on its
accepted images as unlabeled positives."""

import pytest

from plugins.types import Ranked, Ranking
from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import Featurizer
from retrieval.labeler import LabelerResult, dense_label
from retrieval.train import build_split
from tests.retrieval_synth import make_dataset
from tests.test_retrieval_train import SPEC


class ReverseRetriever:
    """Test double: ranks the gallery in reverse order, whatever the query."""

    def __init__(self):
        self.ks = []

    def rank(self, queries, images, k):
        self.ks.append(k)
        ids = [im.image_id for im in images][::-1][:k]
        return [Ranking(q.mode, tuple(Ranked(i, -n) for n, i in enumerate(ids))) for q in queries]


def oracle(instruction, mode, image):
    """Test double for a human verifier: reads the simulator's visibility (only a test may)."""
    entity = instruction.target_id if mode == "target" else instruction.receptacle_id
    return image.shows(entity)


def _truth(world):
    return {(i.id, m): i.images(m) for i in world.instructions for m in ("target", "receptacle")}


def test_dense_labeler_precision_recall(tmp_path):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=1, images_per_world=8, splits={"train": [0]}))
    w = ds.world("w00")
    retriever = ReverseRetriever()
    full = dense_label(retriever, w.images, w.instructions, oracle, top_k=20)
    assert retriever.ks == [20]
    q = full.quality(_truth(w))
    assert q["precision"] == 1.0 and q["recall"] == 1.0 and q["candidate_recall"] == 1.0  # 8 images < 20
    # a short cut loses recall, never precision (oracle verifier)
    cut = dense_label(ReverseRetriever(), w.images, w.instructions, oracle, top_k=2)
    qc = cut.quality(_truth(w))
    assert qc["precision"] == 1.0 and qc["recall"] < 1.0 and qc["recall"] == qc["candidate_recall"]
    # a verifier that accepts everything: precision = share of true images among candidates
    everything = dense_label(ReverseRetriever(), w.images, w.instructions, lambda *a: True, top_k=20)
    yes = everything.quality(_truth(w))
    assert yes["recall"] == 1.0 and yes["precision"] == pytest.approx(yes["true"] / yes["accepted"])

    path = tmp_path / "labels.json"
    cut.save(path)
    back = LabelerResult.load(path, top_k=2)
    assert back.accepted == cut.accepted and back.candidates == cut.candidates
    with pytest.raises(ValueError, match="written with top_k=2"):
        LabelerResult.load(path, top_k=40)  # the seed's top40-vs-top20 defect is caught


def test_labeler_positives_feed_training(tmp_path):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=1, images_per_world=6, splits={"train": [0]}))
    w = ds.world("w00")
    res = dense_label(ReverseRetriever(), w.images, w.instructions, oracle, top_k=3)
    with torch_threads(1):
        split = build_split(ds, "train", Featurizer(SPEC), positives="labeler",
                            labeler_positives=res.accepted)
    for n, key in enumerate(split.keys):
        assert {split.image_ids[i] for i in split.positives[n]} == set(res.accepted[key])
