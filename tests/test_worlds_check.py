"""`dataset check` on a hand-made dataset: painted colours and drawn sizes must be found, a slot with
random labels must not; the JSON has its documented shape; --out is written whole."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from orchestrator.cli import app
from tests.check_synth import make_check_dataset
from worlds.check import CheckConfig, colour_features, run_check, size_features, square_crop

runner = CliRunner()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return make_check_dataset(tmp_path_factory.mktemp("check") / "ds")


@pytest.fixture(scope="module")
def result(dataset):
    """Colour and size features only (no encoder): the probes and the plumbing, in a few seconds."""
    return run_check(dataset, CheckConfig(groups=("objects",)), encoder=None)


def test_visible_attributes_are_found(result):
    attrs = result["attributes"]
    assert attrs["colour"]["balanced_accuracy"] >= 0.95 and attrs["colour"]["usable"]
    assert attrs["colour"]["by_features"]["colour"] >= 0.95
    assert set(attrs["colour"]["usable_values"]) == {"red", "green", "blue", "yellow", "purple"}
    assert attrs["size"]["balanced_accuracy"] >= 0.9  # drawn extent at one depth
    assert attrs["size"]["by_features"]["size"] >= 0.9
    assert attrs["category"]["balanced_accuracy"] >= 0.9  # mug square, bottle tall


def test_random_labels_stay_near_chance(result):
    material = result["attributes"]["material"]
    assert material["chance"] == pytest.approx(1 / 3, abs=1e-3)
    assert abs(material["balanced_accuracy"] - material["chance"]) < 0.2, material
    assert not material["usable"]


def test_each_feature_group_is_reported(result):
    """Each group alone and all together; the size slot also gets size-given-category. (Colour alone is
    not asserted low for size: in 6 small worlds colours and sizes co-occur by chance.)"""
    by = result["attributes"]["size"]["by_features"]
    assert set(by) == {"colour", "size", "all", "size_given_category"}
    assert set(result["attributes"]["colour"]["by_features"]) == {"colour", "size", "all"}


def test_counts_and_text_figures(result):
    assert result["crops"]["train"] > 100 and result["crops"]["test"] > 30
    ins = result["instructions"]
    assert ins["train"] + ins["val"] + ins["test"] > 0 and ins["per_world_mean"] > 0
    # "bring the <colour> <category> to the table": 5 colours + 2 categories + bring/the/to/table
    assert result["vocabulary"] == 11
    assert result["mean_length"] == 7.0
    assert result["label_pixels"]["target"]["median"] >= 30
    assert result["oracles"]["recall"] == {"target_mode_receptacle_only": 0.3}


def test_crop_and_features_by_hand():
    rgb = np.zeros((20, 20, 3), np.uint8)
    rgb[5:9, 2:12] = (200, 30, 30)
    mask = np.zeros((20, 20), bool)
    mask[5:9, 2:12] = True
    crop = square_crop(rgb, mask, pad=0.1, masked=True)
    assert crop.shape[0] == crop.shape[1] == 14  # 10 wide + 2 px each side
    assert (crop[crop.shape[0] // 2, 7] == (200, 30, 30)).all()
    f = colour_features(rgb[mask])
    assert f[0] > 40 and f[1] > 50  # Lab: mid lightness, strongly red (a* > 0)
    assert f[-64:].sum() == pytest.approx(1.0)
    depth = np.full((20, 20), 2.0, np.float32)
    s = size_features(mask, depth, fx=100.0, fy=100.0)
    assert np.exp(s[0]) == pytest.approx(10 * 2.0 / 100) and np.exp(s[1]) == pytest.approx(4 * 2.0 / 100)
    assert np.exp(s[4]) == pytest.approx(40)


def test_cli_json_shape_and_out(dataset, tmp_path):
    out = tmp_path / "check.json"
    r = runner.invoke(app, ["dataset", "check", str(dataset), "--json", "--out", str(out),
                            "--max-crops-per-split", "120", "--crop-size", "32"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert json.loads(out.read_text()) == data
    assert list(tmp_path.iterdir()) == [out]  # no temp file left
    assert {"attributes", "label_pixels", "instructions", "vocabulary", "mean_length", "oracles", "crops",
            "seconds"} <= set(data)
    assert set(data["attributes"]) == {"category", "colour", "material", "size"}
    for slot in data["attributes"].values():
        assert {"balanced_accuracy", "chance", "values", "by_features", "usable"} <= set(slot)
        assert set(slot["by_features"]) >= {"appearance", "colour", "size", "all"}
    assert set(data["receptacle_attributes"]) == {"kind", "colour", "material", "size"}
    assert set(data["label_pixels"]) == {"target", "receptacle"}
    assert {"median", "p10"} <= set(data["label_pixels"]["target"])
    assert set(data["instructions"]) == {"train", "val", "test", "per_world_mean"}
    assert data["crops"]["train"] == 120 and data["seconds"] > 0


def test_cli_table(dataset):
    r = runner.invoke(app, ["dataset", "check", str(dataset), "--max-crops-per-split", "60",
                            "--crop-size", "32"])
    assert r.exit_code == 0, r.output
    assert "balanced accuracy" in r.stdout and "colour" in r.stdout and "checked in" in r.stdout


def test_usable_slots_from_a_check_result():
    from worlds.check import usable_slots

    result = {"attributes": {"colour": {"usable_values": ["red", "blue"]}, "material": {"usable_values": ["glass"]},
                             "size": {"usable_values": []}},
              "receptacle_attributes": {"material": {"usable_values": ["metal"]}, "size": {"usable_values": []}}}
    slots = usable_slots(result)
    assert slots == {"object.colour": ["blue", "red"], "object.material": ["glass"],
                     "receptacle.material": ["metal"], "relation": None}  # no size, no receptacle colour
