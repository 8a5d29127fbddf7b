"""Dataset build: layout, resume, atomicity, splits, statistics and the oracle hardness check."""

from __future__ import annotations

import json
import os
import shutil

import pytest
import typer
from typer.testing import CliRunner

from worlds.dataset import (
    COMPLETE,
    BuildConfig,
    DatasetError,
    build_dataset,
    build_world,
    is_complete,
    iter_complete,
)
from worlds.explore import ExploreConfig
from worlds.oracles import macro


def test_layout_matches_the_retrieval_contract(small_dataset):
    out, manifest, _ = small_dataset
    assert manifest["schema"] == 1 and manifest["kind"] == "fetchcarry-dataset"
    split = manifest["splits"]
    ids = [w for members in split.values() for w in members]
    assert len(ids) == len(set(ids)) == 5, "no environment in two splits"
    assert split["test"] and split["val"] and split["train"]
    for wid in ids:
        d = out / "worlds" / wid
        assert is_complete(d)
        ex = json.loads((d / "exploration.json").read_text())
        ins = json.loads((d / "instructions.json").read_text())
        assert json.loads((d / "world.json").read_text())["world_id"] == wid
        assert ex["seg_ids"] and ex["depth"] == {"format": "png16", "unit": "mm"}
        image_ids = {im["image_id"] for im in ex["images"]}
        for im in ex["images"][:3]:
            assert (d / im["path"]).is_file() and not os.path.isabs(im["path"])
            assert (d / im["meta"]["seg"]).is_file() and (d / im["meta"]["depth"]).is_file()
        for i in ins["instructions"]:
            for key in ("id", "instruction", "target_id", "receptacle_id", "target_phrase",
                        "receptacle_phrase", "target_label_image", "receptacle_label_image", "target_images",
                        "receptacle_images"):
                assert key in i
            assert set(i["target_images"]) <= image_ids and i["target_label_image"] in i["target_images"]
    stats = manifest["stats"]
    assert stats["environments"] == 5 and stats["images"] > 300 and stats["instructions"] >= 30
    assert stats["vocabulary"] > 40 and stats["mean_instruction_length"] > 6


def test_label_images_show_targets_large_and_train_worlds_explore_lighter(small_dataset):
    out, manifest, summaries = small_dataset
    pixels = manifest["stats"]["label_pixels"]
    assert pixels["target"]["n"] == pixels["receptacle"]["n"] == manifest["stats"]["instructions"]
    # The goals. Room sweeps alone (dataset seed 1, 8 worlds) gave a target median of 130 px at 256x256
    # and 215 px at 320x320; with close views 904 px.
    assert pixels["target"]["median"] >= 400 and pixels["target"]["p10"] >= 150, pixels
    assert pixels["receptacle"]["median"] >= 2000, pixels
    config = BuildConfig.from_dict(manifest["config"])
    for name, members in manifest["splits"].items():
        for wid in members:
            ex = json.loads((out / "worlds" / wid / "exploration.json").read_text())
            assert ex["config"] == {**ExploreConfig().to_dict(), **config.explore_for(name)}
            assert any(im["meta"]["view"] == "close" for im in ex["images"])
            headings = {im["meta"]["heading"] for im in ex["images"] if im["meta"]["view"] == "sweep"}
            assert len(headings) == (6 if name == "train" else 10)
    for s in summaries:  # what was measured for the issue: disk and seconds per world
        assert s["disk_bytes"] > 0 and s["seconds"]["explore"] > 0


def test_oracles_ignoring_part_of_the_expression_stay_below_half(small_dataset):
    _, manifest, summaries = small_dataset
    # All five worlds: steadier than the one-world test split of so small a set.
    overall = macro([s["oracles"] for s in summaries])
    assert set(overall) == {"target_mode_receptacle_only", "receptacle_mode_kind_only"}
    for name, value in overall.items():
        assert value <= 0.5, f"{name} R@10 = {value:.3f}"
    assert set(manifest["oracles"]["recall"]) == set(overall)


def test_rebuild_skips_complete_worlds_and_redoes_incomplete_ones(small_dataset, tmp_path):
    out, manifest, _ = small_dataset
    stamps = {p.name: (p / COMPLETE).stat().st_mtime_ns for p in iter_complete(out)}
    again = build_dataset(5, out, BuildConfig(seed=7))
    assert {p.name: (p / COMPLETE).stat().st_mtime_ns for p in iter_complete(out)} == stamps
    assert again["stats"] == manifest["stats"]

    # An interrupted build: a world dir without its marker (half-written files) and a stray temp dir.
    victim = sorted(stamps)[0]
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "worlds" / victim / COMPLETE).unlink()
    (copy / "worlds" / victim / "instructions.json").write_text("{half")
    (copy / "worlds" / f".tmp-{victim}-999").mkdir()
    assert victim not in {p.name for p in iter_complete(copy)}
    rebuilt = build_dataset(5, copy, BuildConfig(seed=7))
    assert is_complete(copy / "worlds" / victim)
    assert json.loads((copy / "worlds" / victim / "instructions.json").read_text()) == \
        json.loads((out / "worlds" / victim / "instructions.json").read_text())
    assert rebuilt["stats"] == manifest["stats"]


def test_interrupted_world_build_leaves_no_complete_world(world_loader, tmp_path, monkeypatch):
    import worlds.instructions

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(worlds.instructions, "make_instructions", boom)
    with pytest.raises(KeyboardInterrupt):
        build_world(700001, "w700001", tmp_path, {"seed": 7, "explore": {"waypoints_per_room": 1,
                                                                          "headings": 2, "tilts": [0.3]}})
    worlds_dir = tmp_path / "worlds"
    assert not (worlds_dir / "w700001").exists()
    assert list(worlds_dir.iterdir()) == []  # the temp dir is gone too


def test_a_world_whose_split_changes_is_rebuilt_with_that_splits_exploration(world_loader, tmp_path):
    config = BuildConfig(seed=7, explore={"waypoints_per_room": 1, "headings": 2, "tilts": [0.3]},
                         train_explore={"headings": 1}).to_dict()
    first = build_world(700002, "w700002", tmp_path, {**config, "split": "train"})
    again = build_world(700002, "w700002", tmp_path, {**config, "split": "train"})
    assert again["seconds"] == first["seconds"], "same split: skipped"
    moved = build_world(700002, "w700002", tmp_path, {**config, "split": "test"})
    assert moved["explore"]["headings"] == 2 and first["explore"]["headings"] == 1
    ex = json.loads((tmp_path / "worlds" / "w700002" / "exploration.json").read_text())
    assert ex["config"]["headings"] == 2 and moved["images"] > first["images"]


@pytest.mark.slow
def test_a_dataset_can_be_explored_by_the_spec_free_explorer(world_loader, tmp_path):
    """`dataset build --explorer frontier`: the world's pictures come from the explorer that reads no spec;
    the choice is part of the config, so a world explored otherwise is rebuilt, and the default stays out of
    the stored config (datasets built before the field still match)."""
    assert "explorer" not in BuildConfig().to_dict()
    explore = {"headings": 4, "tilts": [0.3], "max_sweeps": 1, "close_views": 1, "max_images": 40,
               "close_reserve": 10}
    config = BuildConfig(seed=7, explore=explore, explorer="frontier").to_dict()
    built = build_world(700003, "w700003", tmp_path, {**config, "split": "test"})
    ex = json.loads((tmp_path / "worlds" / "w700003" / "exploration.json").read_text())
    assert ex["config"]["max_sweeps"] == 1, "explored by frontier (waypoints has no max_sweeps)"
    assert built["config"]["explorer"] == "frontier" and 0 < built["images"] <= 40


def test_other_dataset_in_out_dir_is_refused(small_dataset):
    out, _, _ = small_dataset
    with pytest.raises(DatasetError, match="another dataset"):
        build_dataset(5, out, BuildConfig(seed=8))


def test_split_sizes_can_be_fixed_and_stay_disjoint():
    """The paper's scale: 700 environments with 42 for val and 42 for test leave 616 for training (the
    default 15 % each would leave 490)."""
    from worlds.dataset import splits, world_ids

    ids = world_ids(3, 700)
    fixed = splits(ids, 3, {"val": 42, "test": 42})
    assert [len(fixed[k]) for k in ("train", "val", "test")] == [616, 42, 42]
    assert sorted(w for members in fixed.values() for w in members) == sorted(ids)
    assert [len(v) for v in splits(ids, 3).values()] == [490, 105, 105]
    assert BuildConfig(split_envs={"val": 42, "test": 42}).to_dict()["split_envs"] == {"val": 42, "test": 42}
    assert "split_envs" not in BuildConfig().to_dict(), "datasets built before the field still match"


def _cli():
    from orchestrator.cli_worlds import dataset_app, worlds_app

    app = typer.Typer()
    app.add_typer(worlds_app, name="worlds")
    app.add_typer(dataset_app, name="dataset")
    return app


@pytest.mark.parametrize("args, message", [
    (["dataset", "build", "--envs", "0", "--out", "x"], "--envs must be >= 1"),
    (["dataset", "build", "--envs", "2", "--out", "x", "--workers", "-1"], "--workers must be >= 0"),
    (["worlds", "show", "--seed", "-3", "--out", "x"], "--seed must be >= 0"),
    (["dataset", "build", "--envs", "100001", "--out", "x"], "at most 100000 environments per dataset seed"),
    (["worlds", "show", "--seed", "1", "--out", "afile/x"], "cannot create --out afile/x: Not a directory"),
    (["dataset", "build", "--envs", "10", "--out", "x", "--val-envs", "5", "--test-envs", "5"],
     "--val-envs + --test-envs (10) must leave training environments out of --envs 10"),
    (["dataset", "build", "--envs", "10", "--out", "x", "--test-envs", "0"],
     "split sizes must name val and/or test, each >= 1 (got {'test': 0})"),
])
def test_cli_user_errors_are_one_line(args, message, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("not a folder")
    result = CliRunner().invoke(_cli(), args)
    assert result.exit_code == 2
    assert result.output.strip() == f"error: {message}"


def test_cli_refuses_an_out_dir_with_another_dataset_in_one_line(small_dataset):
    out, _, _ = small_dataset
    result = CliRunner().invoke(_cli(), ["dataset", "build", "--envs", "5", "--seed", "8", "--out", str(out)])
    assert result.exit_code == 2
    assert result.output.strip() == \
        f"error: {out} holds another dataset (built with seed 7 or other settings); choose another --out"


def test_cli_build_reports_statistics_and_oracles(small_dataset):
    out, _, _ = small_dataset
    result = CliRunner().invoke(_cli(), ["dataset", "build", "--envs", "5", "--seed", "7", "--out", str(out),
                                         "--workers", "0"])
    assert result.exit_code == 0, result.output
    for words in ("environments: 5", "vocabulary size", "mean instruction length", "oracle R@10 (test)",
                  "target pixels in its label image: median"):
        assert words in result.output


def test_world_loader_reads_dataset_worlds(small_dataset):
    from worlds.env import WorldLoader
    from worlds.spec import WorldSpec

    out, manifest, _ = small_dataset
    wid = manifest["splits"]["test"][0]
    loader = WorldLoader({"dataset": str(out)})  # no env is built until load()
    assert loader.spec(wid) == WorldSpec.from_json((out / "worlds" / wid / "world.json").read_text())


def test_cli_show_writes_overview_and_montage(world_loader, tmp_path):
    import cv2

    result = CliRunner().invoke(_cli(), ["worlds", "show", "--seed", "31", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "w000031:" in result.output
    overview = cv2.imread(str(tmp_path / "overview.png"))
    sheet = cv2.imread(str(tmp_path / "montage.png"))
    assert overview.shape[0] > 200 and overview.shape[1] > 200 and overview.std() > 10
    assert sheet.shape[1] == 8 * 160 and sheet.std() > 10
    assert (tmp_path / "w000031" / "exploration.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left behind


class CrashOnceBuilder:
    """A dataset worker whose process dies on its first world (the marker file makes it happen once)."""

    def __init__(self, render_threads: int = 0):
        from orchestrator.dataset_build import _Builder

        self.inner = _Builder(render_threads)

    def build(self, seed, world_id, out_dir, config):
        marker = os.path.join(out_dir, "crashed-once")
        try:  # exclusive create: two workers starting at once must not both die
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            pass
        else:
            os._exit(1)
        return self.inner.build(seed, world_id, out_dir, config)


@pytest.mark.slow
def test_dataset_build_over_two_ray_workers_survives_a_dead_worker(tmp_path):
    """Two Ray workers build three worlds; the first world kills its worker process, which is replaced and
    the world rebuilt (one Ray session for both checks: Ray and simulator start-up dominate the time)."""
    from orchestrator.dataset_build import ray_runner

    config = BuildConfig(seed=9, explore={"waypoints_per_room": 1, "headings": 2, "tilts": [0.3]},
                         generator={"rooms": [1, 1], "receptacles_per_room": [3, 3]})
    seen = []
    manifest = build_dataset(3, tmp_path, config, runner=ray_runner(2, actor_class=CrashOnceBuilder),
                             progress=seen.append)
    ids = ["w900000", "w900001", "w900002"]
    assert (tmp_path / "crashed-once").exists()
    assert sorted(s["world_id"] for s in seen) == ids
    assert all(is_complete(tmp_path / "worlds" / w) for w in ids)
    assert manifest["stats"]["environments"] == 3


def test_reinstruct_limits_the_words_keeps_the_images_and_resumes(small_dataset, tmp_path):
    """`dataset reinstruct`: instructions rewritten under per-kind slots; images, splits and explorations
    untouched; a second run skips every world; a later `build` with the new config has nothing to do."""
    from orchestrator.cli import app
    from worlds.catalog import COLOURS
    from worlds.dataset import reinstruct_dataset

    out, manifest, _ = small_dataset
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    images = {p.name: p.stat().st_mtime_ns for p in (copy / "worlds").rglob("*.png")}
    slots = {"receptacle.colour": ["white", "black", "brown", "grey", "beige"], "relation": None}
    new = reinstruct_dataset(copy, slots)
    assert new["splits"] == manifest["splits"] and new["config"]["slots"] == slots
    assert new["stats"]["instructions"] > 0.8 * manifest["stats"]["instructions"]
    for world in iter_complete(copy):
        for ins in json.loads((world / "instructions.json").read_text())["instructions"]:
            assert all(slot == "relation" for slot, _, _ in ins["target_clauses"])  # no object attribute
            assert all(slot in ("colour", "relation") for slot, _, _ in ins["receptacle_clauses"])
            # "next to the red cup" needs object.colour: never said
            assert not any(value in ("neighbour", "side") for _, value, _ in ins["target_clauses"])
            assert not any(c in ins["target_canonical"].split() for c in COLOURS if c not in slots["receptacle.colour"])
    assert {p.name: p.stat().st_mtime_ns for p in (copy / "worlds").rglob("*.png")} == images
    stamps = {p.name: (p / COMPLETE).stat().st_mtime_ns for p in iter_complete(copy)}
    assert reinstruct_dataset(copy, slots)["stats"] == new["stats"]
    assert {p.name: (p / COMPLETE).stat().st_mtime_ns for p in iter_complete(copy)} == stamps  # skipped
    rebuilt = build_dataset(5, copy, BuildConfig.from_dict(new["config"]))
    assert rebuilt["stats"] == new["stats"]
    assert {p.name: (p / COMPLETE).stat().st_mtime_ns for p in iter_complete(copy)} == stamps

    runner = CliRunner()
    bad = runner.invoke(app, ["dataset", "reinstruct", str(tmp_path / "nothing"), "--slots-from", "x.json"])
    assert bad.exit_code != 0 and bad.output.strip().endswith("(no manifest.json)")
    junk = tmp_path / "junk.json"
    junk.write_text("[1, 2")
    bad = runner.invoke(app, ["dataset", "reinstruct", str(copy), "--slots-from", str(junk)])
    assert bad.exit_code != 0 and "not a readable `dataset check` JSON" in bad.output
