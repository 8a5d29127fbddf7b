"""The shipped `relaxformer` checkpoint: `fetchcarry run` needs no training step, so the default must load,
say where it came from, and rank a freshly built world (never seen in training) well above chance."""

import dataclasses
import json

import pytest

from plugins import Registry
from plugins.types import Query
from retrieval.data import Dataset
from retrieval.metrics import Sample, evaluate
from retrieval.plugin import DEFAULT_CHECKPOINT

pytestmark = pytest.mark.slow


def test_shipped_checkpoint_is_small_safetensors_with_provenance():
    files = {p.name for p in DEFAULT_CHECKPOINT.iterdir()}
    assert {"config.json", "model.safetensors", "provenance.json"} <= files
    assert (DEFAULT_CHECKPOINT / "model.safetensors").stat().st_size <= 25 * 2**20
    prov = json.loads((DEFAULT_CHECKPOINT / "provenance.json").read_text())
    assert prov["command"][:3] == ["fetchcarry", "train", "relaxformer"]
    assert prov["dataset_seed"] is not None and prov["commit"]
    import hashlib

    assert prov["config_sha256"] == hashlib.sha256((DEFAULT_CHECKPOINT / "config.json").read_bytes()).hexdigest()


def test_default_retriever_ranks_an_unseen_world_above_chance(small_dataset, tmp_path):
    out, _, _ = small_dataset
    ds = Dataset(out)
    retriever = Registry().create("retriever", "relaxformer", {"cache_dir": str(tmp_path / "cache"),
                                                               "threads": 1})
    samples, labelled, chance = [], [], []
    for world_id in ds.split("test"):
        world = ds.world(world_id)
        images = [dataclasses.replace(im.without_ground_truth(), path=str(world.image_path(im)))
                  for im in world.images]
        queries = [(ins, m) for ins in world.instructions for m in ("target", "receptacle") if ins.images(m)]
        rankings = retriever.rank([Query(ins.instruction, m) for ins, m in queries], images, 10)
        for (ins, m), ranking in zip(queries, rankings, strict=True):
            samples.append(Sample(world_id, ranking.image_ids(), set(ins.images(m))))
            labelled.append(Sample(world_id, ranking.image_ids(), {ins.label_image(m)}))
            chance.append(min(10, len(images)) / len(images))
    random = sum(chance) / len(chance)  # a random top 10 holds this share of any set of true images
    label = evaluate(labelled, ks=(10,)).recall[10]  # the paper's protocol: the one labelled best view
    visible = evaluate(samples, ks=(10,)).recall[10]  # every view that shows the entity (capped by their number)
    assert label > random + 0.2, (label, random)
    assert visible > 2 * random, (visible, random)
