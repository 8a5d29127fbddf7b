"""The dataset reader on a synthetic dataset, and its errors on broken ones."""

import json

import numpy as np
import pytest

from retrieval.data import Dataset, DatasetError
from retrieval.synth import make_dataset


def test_reads_synthetic_dataset(tmp_path):
    ds = Dataset(make_dataset(tmp_path / "ds", n_worlds=2, images_per_world=4))
    assert ds.split("train") == ["w00"] and ds.split("val") == ["w01"]
    w = ds.world("w00")
    assert len(w.images) == 4 and w.images[0].image_id == "w00_i00"
    rgb, seg = w.load_rgb(w.images[0]), w.load_seg(w.images[0])
    assert rgb.shape == (64, 64, 3) and rgb.dtype == np.uint8
    assert seg.shape == (64, 64) and seg.dtype == np.int32
    fid = next(iter(w.images[0].visible))
    assert (seg == w.seg_ids[fid]).sum() == w.images[0].visible[fid]
    ins = w.instructions[0]
    assert ins.phrase("target").startswith("the ") and ins.images("target")
    assert ins.label_image("receptacle") in ins.images("receptacle")


def test_clear_errors(tmp_path):
    with pytest.raises(DatasetError, match="manifest.json: missing"):
        Dataset(tmp_path)
    root = make_dataset(tmp_path / "ds", n_worlds=2, images_per_world=2)
    ds = Dataset(root)
    with pytest.raises(DatasetError, match="no split 'dev'"):
        ds.split("dev")
    with pytest.raises(DatasetError, match="world directory missing"):
        ds.world("nope")
    (root / "worlds" / "w00" / "instructions.json").write_text("{not json")
    with pytest.raises(DatasetError, match="instructions.json: not readable JSON"):
        _ = ds.world("w00").instructions
    (root / "worlds" / "w01" / "images" / "w01_i00.png").write_bytes(b"garbage")
    w1 = ds.world("w01")
    with pytest.raises(DatasetError, match="not a readable image"):
        w1.load_rgb(w1.images[0])
    (root / "manifest.json").write_text(json.dumps({"schema": 9, "kind": "fetchcarry-dataset", "splits": {}}))
    with pytest.raises(DatasetError, match="schema 9 not supported"):
        Dataset(root)
