"""The retrievers through the plugin registry: contract, ranking, errors."""

import math

import pytest
import torch

from plugins import PluginError, Registry
from plugins.roles.retrieval import RetrievalError
from plugins.types import ImageRecord, Pose2D, Query
from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import Featurizer
from retrieval.model import RelaXFormer
from retrieval.synth import make_dataset
from tests.test_retrieval_train import SMALL, SPEC

CLIP_CFG = {"arch": None, "model_cfg": SPEC.clip["model_cfg"], "seed": 0, "threads": 1}


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    ds = Dataset(make_dataset(tmp_path_factory.mktemp("plug") / "ds", n_worlds=1, images_per_world=6,
                              splits={"test": [0]}))
    return ds.world("w00")


@pytest.fixture(scope="module")
def registry():
    return Registry(extra_modules=("retrieval.plugin",), entry_points=False)


def _check_contract(rankings, queries, images, k):
    assert len(rankings) == len(queries)
    ids = {im.image_id for im in images}
    for r, q in zip(rankings, queries, strict=True):
        assert r.mode == q.mode
        assert len(r.items) == min(k, len(images))
        assert set(r.image_ids()) <= ids and len(set(r.image_ids())) == len(r.items)
        scores = [it.score for it in r.items]
        assert all(math.isfinite(s) for s in scores) and scores == sorted(scores, reverse=True)


def test_registry_lists_both(registry, monkeypatch, tmp_path):
    assert {"clip", "relaxformer"} <= set(registry.names("retriever"))
    with pytest.raises(PluginError, match="unknown config keys"):
        registry.create("retriever", "clip", {**CLIP_CFG, "bogus": 1})
    import retrieval.plugin

    monkeypatch.setattr(retrieval.plugin, "DEFAULT_CHECKPOINT", tmp_path / "nowhere")
    with pytest.raises(PluginError, match="shipped default .* is missing"):
        registry.create("retriever", "relaxformer", {})


def test_clip_retriever(registry, world, tmp_path):
    r = registry.create("retriever", "clip", {**CLIP_CFG, "image_root": str(world.root),
                                              "cache_dir": str(tmp_path / "cache")})
    ins = world.instructions[0]
    queries = [Query(ins.instruction, "target"), Query(ins.instruction, "receptacle", ins.receptacle_phrase)]
    rankings = r.rank(queries, world.images, k=4)
    _check_contract(rankings, queries, world.images, 4)
    # target and receptacle phrases differ, so do their scores
    assert [i.score for i in rankings[0].items] != [i.score for i in rankings[1].items]
    assert len(r.rank(queries[:1], world.images, k=100)[0].items) == len(world.images)
    assert list((tmp_path / "cache").rglob("*.safetensors"))  # features went through the cache


def _checkpoint(world, path, poison=False):
    fz = Featurizer(SPEC)
    model = RelaXFormer(fz.model_config(**SMALL))
    if poison:
        with torch.no_grad():
            model.image_head[1].weight.fill_(float("nan"))
    return model.save(path, extra={"features": SPEC.to_dict()})


def test_relaxformer_retriever(registry, world, tmp_path):
    ck = _checkpoint(world, tmp_path / "ck")
    r = registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "image_root": str(world.root),
                                                     "threads": 1})
    queries = [Query(i.instruction, m) for i in world.instructions for m in ("target", "receptacle")]
    rankings = r.rank(queries, world.images, k=3)
    _check_contract(rankings, queries, world.images, 3)
    # absolute paths work without image_root
    absolute = [ImageRecord(im.image_id, str(world.image_path(im)), Pose2D(0, 0, 0)) for im in world.images]
    again = registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "threads": 1}).rank(
        queries, absolute, k=3)
    assert [a.image_ids() for a in again] == [b.image_ids() for b in rankings]


def test_relaxformer_serves_segments_that_read_no_ground_truth_unless_asked(registry, world, tmp_path):
    """A checkpoint trained on the simulator's masks (`oracle-masks`, as the shipped one) is served with the
    RGB-D-only `rgbd` segmenter by default; `segmenter: null` serves the checkpoint's own; an unknown name is
    a clear error when the retriever is made, not at the first ranking."""
    from retrieval.oracle_masks import OracleMasks
    from retrieval.segmenters import RGBDSegmenter

    ck = _checkpoint(world, tmp_path / "ck")
    assert SPEC.segmenter["name"] == "oracle-masks"

    def segmenter_of(retriever):
        seg = retriever.featurizer.sog.segmenter
        return getattr(seg, "segmenter", seg)  # the overlay's path-memoising wrapper, if any

    default = registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "image_root": str(world.root),
                                                           "threads": 1})
    assert isinstance(segmenter_of(default), RGBDSegmenter)
    queries = [Query(i.instruction, "target") for i in world.instructions]
    _check_contract(default.rank(queries, world.images, k=3), queries, world.images, 3)
    own = registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "segmenter": None, "threads": 1})
    assert isinstance(segmenter_of(own), OracleMasks)
    with pytest.raises(RetrievalError, match="segmenter"):
        registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "segmenter": "nope"})
    with pytest.raises(RetrievalError, match="segmenter"):
        registry.create("retriever", "relaxformer", {"checkpoint": str(ck), "segmenter": {"config": {}}})


def test_errors(registry, world, tmp_path):
    r = registry.create("retriever", "relaxformer", {"checkpoint": str(_checkpoint(world, tmp_path / "ck")),
                                                     "image_root": str(world.root), "threads": 1})
    with pytest.raises(RetrievalError, match="empty instruction"):
        r.rank([Query("  ", "target")], world.images, k=3)
    with pytest.raises(RetrievalError, match="no images"):
        r.rank([Query("bring the mug to the table", "target")], [], k=3)
    with pytest.raises(RetrievalError, match="k must be"):
        r.rank([Query("bring the mug to the table", "target")], world.images, k=0)
    missing = [ImageRecord("x", "images/nope.png", Pose2D(0, 0, 0))]
    with pytest.raises(RetrievalError, match="missing"):
        r.rank([Query("bring the mug to the table", "target")], missing, k=3)
    bad = registry.create("retriever", "relaxformer", {
        "checkpoint": str(_checkpoint(world, tmp_path / "nan", poison=True)), "image_root": str(world.root)})
    with pytest.raises(RetrievalError, match="non-finite"):
        bad.rank([Query("bring the mug to the table", "target")], world.images, k=3)
    with pytest.raises(RetrievalError, match="checkpoint directory missing"):
        registry.create("retriever", "relaxformer", {"checkpoint": str(tmp_path / "none")})


def test_plugin_import_is_light():
    import subprocess
    import sys

    code = "import sys, retrieval.plugin; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
