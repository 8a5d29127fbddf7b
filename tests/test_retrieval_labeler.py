"""Dense Labeler with a scripted retriever and an oracle verifier (test doubles), then training on its
accepted images as unlabeled positives."""

import pytest

from plugins.types import Ranked, Ranking
from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import Featurizer
from retrieval.labeler import LabelerResult, dense_label, label_split, score_verifier
from retrieval.synth import make_dataset
from retrieval.train import build_split
from tests.test_retrieval_train import SPEC


class ReverseRetriever:
    """Test double: ranks the gallery in reverse order, whatever the query."""

    def __init__(self):
        self.ks = []

    def rank(self, queries, images, k):
        self.ks.append(k)
        ids = [im.image_id for im in images][::-1][:k]
        return [Ranking(q.mode, tuple(Ranked(i, -n) for n, i in enumerate(ids))) for q in queries]


def oracle(instruction, mode, image, score=0.0):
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


class ScriptedRetriever:
    """Test double: scores an image 1 when the query's mode entity is in it, else 0 (it stands for a good
    retriever; the score verifier under test never reads visibility itself)."""

    def __init__(self, world_instructions):
        self.by_text = {}  # the same sentence may occur in two worlds: image ids never clash
        for i in world_instructions:
            for m in ("target", "receptacle"):
                self.by_text.setdefault((i.instruction, m), set()).update(i.images(m))

    def rank(self, queries, images, k):
        out = []
        for q in queries:
            shows = self.by_text[(q.instruction, q.mode)]
            ranked = sorted(images, key=lambda im: (im.image_id not in shows, im.image_id))[:k]
            out.append(Ranking(q.mode, tuple(Ranked(im.image_id, float(im.image_id in shows)) for im in ranked)))
        return out


def test_score_verifier_reads_scores_not_visibility(tmp_path):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=2, images_per_world=8, splits={"train": [0, 1]}))
    instructions = [i for w in ds.worlds("train") for i in w.instructions]
    retriever = ScriptedRetriever(instructions)
    verifier = score_verifier(retriever, ds, "train")
    assert verifier.thresholds == {"target": 1.0, "receptacle": 1.0}  # labelled images all score 1
    result, quality = label_split(ds, "train", retriever, top_k=20)  # default verifier: score
    assert quality["precision"] == 1.0 and quality["recall"] == 1.0
    # the galleries handed to the retriever carry no visibility
    seen = []
    retriever.rank = lambda queries, images, k, _r=retriever.rank: seen.extend(images) or _r(queries, images, k)
    label_split(ds, "train", retriever, top_k=5)
    assert seen and all(not im.visible and not im.bbox for im in seen)
    with pytest.raises(ValueError, match="unknown verifier"):
        label_split(ds, "train", retriever, verifier="psychic")
