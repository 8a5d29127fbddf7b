"""The paper protocol's batch: setups spread over worlds, each repeated in other words that still refer to
the same objects; rewordings that cannot match their world are errors; the CLI's bad input is one line."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from orchestrator.cli import app
from orchestrator.episode import SpecError
from orchestrator.protocol import choose_setups, paper_batch
from plugins.types import Exploration, ImageRecord, Pose2D
from tests.factories import write_dataset
from worlds.generator import generate
from worlds.instructions import make_instructions, receptacle_clauses, rephrase
from worlds.spec import WorldSpec


def _visible(spec) -> Exploration:
    ids = spec.entity_ids()
    return Exploration(spec.world_id, tuple(ImageRecord(f"im{i}", f"images/im{i}.png", Pose2D(0, 0, 0),
                                                        visible={e: 600 for e in ids}) for i in range(3)))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("protocol") / "ds"
    spec = generate(21, "wp")
    items = make_instructions(spec, _visible(spec), 21)["instructions"]
    write_dataset(root, spec.to_dict(), items)
    return root, spec, items


def test_rewordings_keep_the_referring_expressions(dataset):
    _, spec, items = dataset
    for item in items[:8]:
        seen = {item["instruction"]}
        for seed in range(4):
            text = rephrase(spec, item, seed)
            seen.add(text)
            # the canonical words of each clause survive as some variant: the noun and attribute values
            for slot, value, _ in item["target_clauses"] + item["receptacle_clauses"]:
                if slot == "colour" and value not in ("grey", "beige"):
                    assert value in text.lower(), (value, text)
        assert len(seen) >= 4  # the rewordings differ from the instruction and mostly from each other
    assert rephrase(spec, items[0], 3) == rephrase(spec, items[0], 3)  # seeded


def test_a_rewording_that_does_not_fit_its_world_is_an_error(dataset):
    _, spec, items = dataset
    other = WorldSpec.from_dict({**generate(22, "wq").to_dict(), "world_id": spec.world_id})
    with pytest.raises(ValueError, match="do not match|not in world"):
        for item in items:
            rephrase(other, item, 0)


def test_setups_spread_over_worlds_and_are_distinct():
    episodes = [{"id": f"{w}-{i}", "world_id": w, "target": f"o{i % 3}", "receptacle": f"r{i % 2}"}
                for w in ("a", "b", "c") for i in range(6)]
    chosen = choose_setups(episodes, 7, seed=0)
    assert len(chosen) == 7
    worlds = [e["world_id"] for e in chosen]
    assert all(worlds.count(w) in (2, 3) for w in "abc")  # round-robin, not 6 from the first world
    assert len({(e["world_id"], e["target"], e["receptacle"]) for e in chosen}) == 7
    assert len(choose_setups(episodes, 100, seed=0)) == 18  # 3 worlds x 6 distinct (target, receptacle)


def test_paper_batch_repeats_each_setup_in_other_words(dataset):
    root, _, items = dataset
    data = paper_batch(root, "test", setups=3, repeats=5, seed=1)
    assert data["k"] == 10 and data["setups"] == 3 and len(data["episodes"]) == 15
    by_setup: dict[int, list[dict]] = {}
    for ep in data["episodes"]:
        by_setup.setdefault(ep["setup"], []).append(ep)
    originals = {i["instruction"] for i in items}
    for eps in by_setup.values():
        assert len({(e["target"], e["receptacle"]) for e in eps}) == 1
        assert eps[0]["instruction"] in originals and len({e["instruction"] for e in eps}) >= 4
        assert len({e["id"] for e in eps}) == 5
    with pytest.raises(SpecError, match="has no split"):
        paper_batch(root, "dev")


@pytest.mark.parametrize(("args", "message"), [
    (["--protocol", "mine"], "unknown --protocol 'mine'"),
    (["--setups", "0"], "--setups must be a positive"),
    (["--split", "dev"], "has no split 'dev'"),
])
def test_cli_bad_input(dataset, tmp_path, args, message):
    root, _, _ = dataset
    res = CliRunner().invoke(app, ["eval", "episodes", "--dataset", str(root), "--run-dir", str(tmp_path), *args])
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert not json.dumps(res.output).count("\\n  File")


def test_a_clause_the_world_gives_twice_is_reworded():
    """Two neighbours of one kind give a receptacle the same clause ("next to the washing machine") twice;
    its instruction stores it once, and rewording must still find it (it raised before)."""
    spec = generate(0, "wd")
    rec = spec.receptacle("rec2")
    keys = [(c.slot, c.value, c.words) for c in receptacle_clauses(spec, rec)]
    twice = next(k for k in keys if keys.count(k) > 1)
    obj = spec.objects[0]
    item = {"id": "i0", "target_id": obj.id, "receptacle_id": rec.id, "shape": 0,
            "target_clauses": [], "receptacle_clauses": [list(twice)]}
    text = rephrase(spec, item, 1)
    assert "next to" in text.lower() or "beside" in text.lower() or "by the" in text.lower(), text
