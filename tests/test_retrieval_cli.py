"""`fetchcarry train ...` / `eval ...` through typer's CliRunner on a tiny synthetic dataset.

Tiny everywhere: 64² images, EfficientNet at 64², a 32-wide one-layer model, one or two epochs, one torch
thread (on a shared 2-core machine more threads made small models far slower).
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file
from typer.testing import CliRunner

from orchestrator.cli import app
from retrieval.encoders.base import torch_threads
from retrieval.synth import make_dataset

runner = CliRunner()
TINY = ("--unlabeled", "none", "--effnet-size", "64", "--d-model", "32", "--layers", "1", "--batch-size", "8",
        "--threads", "1")


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):
        yield


def _ok(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


def _error(*args: str) -> str:
    """Invoke, expect exit 2 with one `error: ...` line (after any encoder-loading noise), no traceback."""
    result = runner.invoke(app, list(args))
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    lines = [line for line in result.stderr.strip().splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("rcli")
    return make_dataset(root / "ds", n_worlds=4, images_per_world=10, seed=1,
                        splits={"train": [0, 1], "val": [2], "test": [3]})


@pytest.fixture(scope="module")
def checkpoint(ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("ck") / "drc"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "2", *TINY)
    return out


def test_train_writes_checkpoint_and_log(checkpoint):
    assert {p.name for p in checkpoint.iterdir()} == {"config.json", "model.safetensors", "history.json",
                                                      "run.json", "provenance.json"}
    history = json.loads((checkpoint / "history.json").read_text())
    assert [h["epoch"] for h in history] == [1, 2]
    prov = json.loads((checkpoint / "provenance.json").read_text())
    import hashlib

    assert prov["config_sha256"] == hashlib.sha256((checkpoint / "config.json").read_bytes()).hexdigest()
    assert prov["dataset_splits"]["train"] >= 1 and "commit" in prov
    assert all("loss" in h and 0.0 <= h["val_R@10"] <= 1.0 for h in history)
    meta = json.loads((checkpoint / "config.json").read_text())
    run = meta["extra"]["run"]
    assert run["train"]["loss"] == "drc" and run["train"]["betas"] == [0.9, 0.98]
    assert run["train"]["eps"] == 1e-6 and run["train"]["weight_decay"] == 0.2 and run["train"]["seed"] == 46
    assert meta["extra"]["features"]["effnet"] == {"image_size": 64}
    assert not list(checkpoint.parent.glob(".tmp-*"))  # the temp dir was renamed into place


def test_same_seed_same_weights(ds, checkpoint, tmp_path):
    again = tmp_path / "again"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(again), "--epochs", "2", *TINY)
    a, b = load_file(str(checkpoint / "model.safetensors")), load_file(str(again / "model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    other = tmp_path / "other"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(other), "--epochs", "2", "--seed", "3", *TINY)
    c = load_file(str(other / "model.safetensors"))
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_eval_checkpoint_json_and_figures(ds, checkpoint, tmp_path):
    out = tmp_path / "ev"
    result = _ok("eval", "retrieval", "--dataset", str(ds), "--model", str(checkpoint), "--json",
                 "--out", str(out), "--examples", "2")
    data = json.loads(result.stdout)
    assert data["seeds"] == 1 and data["environments"] == 1
    for mode in ("target", "receptacle"):
        for protocol in ("label", "visible"):
            cells = data["metrics"][mode][protocol]
            assert set(cells) == {"R@5", "R@10", "R@20", "MRR"}
            assert all(0.0 <= c["mean"] <= 1.0 and c["n"] == 1 for c in cells.values())
    assert (out / "recall_at_k.png").stat().st_size > 1000 and (out / "top5.png").stat().st_size > 1000
    assert json.loads((out / "results.json").read_text())["metrics"] == data["metrics"]


def test_seeds_train_and_average(ds, tmp_path):
    out = tmp_path / "seeds"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "1", "--seeds", "2", *TINY)
    assert sorted(p.name for p in out.iterdir()) == ["seed-46", "seed-47"]
    table = _ok("eval", "retrieval", "--dataset", str(ds), "--model", str(out), "--seeds", "5").stdout
    assert "2 seed(s)" in table and "±" in table and "| target | label |" in table


def test_random_baseline_and_markdown(ds):
    result = _ok("eval", "retrieval", "--dataset", str(ds), "--model", "random", "--seeds", "3", "--json")
    data = json.loads(result.stdout)
    assert data["seeds"] == 3 and data["metrics"]["target"]["visible"]["R@10"]["n"] == 3


def test_train_clip_then_use_it(ds, tmp_path):
    clip = tmp_path / "clip"
    _ok("train", "clip", "--dataset", str(ds), "--out", str(clip), "--epochs", "1", "--image-size", "32",
        "--batch-size", "16")
    assert (clip / "clip.safetensors").is_file() and (clip / "clip.json").is_file()
    data = json.loads(_ok("eval", "retrieval", "--dataset", str(ds), "--model", "clip", "--clip-weights",
                          str(clip), "--json").stdout)
    assert data["seeds"] == 1  # trained weights: nothing random to average over
    from plugins import Registry
    from plugins.types import Query
    from retrieval.data import Dataset

    model_cfg = json.loads((clip / "clip.json").read_text())["model_cfg"]
    world = Dataset(ds).world("w03")
    retriever = Registry().create("retriever", "clip", {"arch": None, "model_cfg": model_cfg, "threads": 1,
                                                        "pretrained": str(clip / "clip.safetensors"),
                                                        "image_root": str(world.root)})
    ranking = retriever.rank([Query("bring the red mug to the blue table", "target", "")], list(world.images), 3)
    assert len(ranking[0].items) == 3
    ck = tmp_path / "with-clip"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(ck), "--epochs", "1", "--clip-weights",
        str(clip), *TINY)
    meta = json.loads((ck / "config.json").read_text())
    assert meta["config"]["clip_image_dim"] == 256 and "clip" in meta["extra"]["run"]["streams"]


def test_streams_and_unlabeled_none(ds, tmp_path):
    out = tmp_path / "nosog"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "1", "--streams",
        "effnet,sog", "--unlabeled", "none", *TINY)
    cfg = json.loads((out / "config.json").read_text())["config"]
    assert cfg["effnet_tokens"] == 0 and cfg["sog_dim"] == 1280 and cfg["clip_image_dim"] == 0


def test_labeler_pipeline(ds, checkpoint, tmp_path):
    out = tmp_path / "labeled"
    result = _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "1",
                 *TINY, "--unlabeled", "labeler", "--labeler", str(checkpoint), "--labeler-verifier",
                 "oracle-visibility")
    assert "dense labeler (top 20" in result.stdout and "precision 1.000" in result.stdout


def test_ablation_table(ds, tmp_path):
    md = tmp_path / "ablation.md"
    result = _ok("eval", "ablation", "--dataset", str(ds), "--epochs", "1", *TINY, "--out", str(md))
    text = result.stdout
    for row in ("drc (α=γ=λ=0.7)", "infonce", "reco", "up-as-positive", "α=0.999999", "− effnet map",
                "− regions", "random ranking"):
        assert row in text
    assert "− clip" not in text  # no clip stream without clip weights
    assert "labelled image (paper protocol)" in text and "true visible set" in text
    assert "no oracles" in text and md.read_text().count("| drc (") == 2


def test_ablation_prints_manifest_oracles(ds, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(ds, copy, ignore=shutil.ignore_patterns(".features-cache"))
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["oracles"] = {"k": 10, "split": "test", "threshold": 0.5,
                           "recall": {"receptacle_mode_kind_only": 0.25, "target_mode_receptacle_only": 0.5}}
    (copy / "manifest.json").write_text(json.dumps(manifest))
    text = _ok("eval", "ablation", "--dataset", str(copy), "--epochs", "1", *TINY,
               "--cache", str(ds / ".features-cache")).stdout
    assert "oracle: receptacle only" in text and "0.500" in text and "0.250" in text


# -- user mistakes: one line, exit 2 -------------------------------------------------------------------------
def test_missing_and_corrupt_dataset(tmp_path):
    assert "manifest.json: missing" in _error("train", "relaxformer", "--dataset", str(tmp_path / "nope"),
                                              "--out", str(tmp_path / "o"))
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text("{not json")
    assert "not readable JSON" in _error("eval", "retrieval", "--dataset", str(bad), "--model", "random")


def test_bad_numbers_loss_streams(ds, tmp_path):
    out = str(tmp_path / "o")
    base = ("train", "relaxformer", "--dataset", str(ds), "--out", out)
    assert "unknown loss 'triplet'" in _error(*base, "--loss", "triplet")
    assert "--epochs must be > 0" in _error(*base, "--epochs", "0")
    assert "--epochs must be > 0" in _error("eval", "ablation", "--dataset", str(ds), "--epochs", "-1")
    assert "--lr must be > 0" in _error(*base, "--lr", "0")
    assert "unknown stream(s) vit" in _error(*base, "--streams", "effnet,vit")
    assert "needs --clip-weights" in _error(*base, "--streams", "clip")
    assert "--unlabeled must be one of" in _error(*base, "--unlabeled", "maybe")
    assert "unknown --labeler-verifier 'psychic'" in _error(*base, "--labeler-verifier", "psychic")
    assert "no clip weights" in _error(*base, "--clip-weights", str(tmp_path))


def test_empty_split(ds, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(ds, copy, ignore=shutil.ignore_patterns(".features-cache"))
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["splits"]["test"] = []
    manifest["splits"]["train"] = []
    (copy / "manifest.json").write_text(json.dumps(manifest))
    assert "split 'test' is empty" in _error("eval", "retrieval", "--dataset", str(copy), "--model", "random")
    assert "split 'train' is empty" in _error("train", "relaxformer", "--dataset", str(copy), "--out",
                                              str(tmp_path / "o"))
    assert "no split 'dev'" in _error("eval", "retrieval", "--dataset", str(copy), "--model", "random",
                                      "--split", "dev")


def test_missing_corrupt_checkpoint_and_busy_out(ds, checkpoint, tmp_path):
    assert "checkpoint directory missing" in _error("eval", "retrieval", "--dataset", str(ds), "--model",
                                                    str(tmp_path / "none"))
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no checkpoint" in _error("eval", "retrieval", "--dataset", str(ds), "--model", str(empty))
    broken = tmp_path / "broken"
    shutil.copytree(checkpoint, broken)
    (broken / "model.safetensors").write_bytes(b"garbage")
    assert "corrupt" in _error("eval", "retrieval", "--dataset", str(ds), "--model", str(broken))
    (broken / "config.json").write_text("{")
    assert "config.json: corrupt" in _error("eval", "retrieval", "--dataset", str(ds), "--model", str(broken))
    assert "exists and is not empty" in _error("train", "relaxformer", "--dataset", str(ds), "--out",
                                               str(checkpoint), "--epochs", "1", *TINY)
    assert "exists and is not empty" in _error("train", "clip", "--dataset", str(ds), "--out", str(checkpoint))


def test_held_out_categories(ds, tmp_path):
    out = tmp_path / "held"
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "1", *TINY,
        "--hold-out-categories", "mug")
    result = json.loads(_ok("eval", "retrieval", "--dataset", str(ds), "--model", str(out), "--json",
                            "--held-out-categories", "mug", "--threads", "1").stdout)
    assert result["held_out_categories"] == ["mug"]
    assert result["n_samples"] > 0 and set(result["metrics"]) == {"target"}  # only unseen targets
    assert "unknown object category teapotx" in _error("eval", "retrieval", "--dataset", str(ds), "--model",
                                                        str(out), "--held-out-categories", "teapotx")
