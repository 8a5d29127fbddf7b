"""`fetchcarry train relaxformer` with the endpoint plugins, against the local fake server: the `vlm` Dense
Labeler verifier (`--labeler-verifier vlm`) and the `captions` stream (`--streams ...,captions`). Tiny
everything, as in tests/test_retrieval_cli.py."""

from __future__ import annotations

import json

import pytest

from retrieval.encoders.base import torch_threads
from retrieval.synth import make_dataset
from tests.fake_openai import FakeOpenAI
from tests.test_endpoints import KEY
from tests.test_retrieval_cli import TINY, _error, _ok
from tests.test_retrieval_encoders import TINY_CLIP

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def fake():
    server = FakeOpenAI().start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ecli") / "ds", n_worlds=3, images_per_world=8, seed=2,
                        splits={"train": [0, 1], "val": [2], "test": [2]})


def _endpoint(fake, tmp_path, **kw) -> str:
    return json.dumps({"base_url": fake.base_url, "model": "good", "cache_dir": str(tmp_path / "answers"), **kw})


def test_train_with_the_vlm_verifier(fake, ds, tmp_path, monkeypatch):
    from retrieval.data import Dataset

    shows: dict[bytes, set[str]] = {}  # a perfect fake VLM
    for world in Dataset(ds).worlds("train"):
        by_id = {r.image_id: r for r in world.images}
        for ins in world.instructions:
            for mode in ("target", "receptacle"):
                for image_id in ins.images(mode):
                    shows.setdefault(world.load_rgb(by_id[image_id]).tobytes(), set()).add(ins.phrase(mode))
    fake.judge = lambda phrase, pixels: phrase in shows.get(pixels.tobytes(), set())
    monkeypatch.setenv("FETCHCARRY_VLM_API_KEY", KEY)
    labeler = ("--unlabeled", "labeler", "--labeler", "clip", "--labeler-config",
               json.dumps({"arch": None, "model_cfg": TINY_CLIP}), "--labeler-verifier", "vlm")
    args = ("train", "relaxformer", "--dataset", str(ds), "--epochs", "1", *TINY, *labeler,
            "--labeler-verifier-config", _endpoint(fake, tmp_path))
    result = _ok(*args, "--out", str(tmp_path / "a"))
    line = next(x for x in result.stdout.splitlines() if x.startswith("dense labeler"))
    # recall is the candidates' (all 8 images of a world are candidates); precision is below 1 where two
    # entities of a world share a phrase ("the red mug"): the fake VLM, like a real one, accepts both
    assert "verifier vlm): precision " in line and "recall 1.000" in line and "unjudged" not in line, line
    assert float(line.split("precision ")[1].split(",")[0]) > 0.8, line
    assert KEY not in result.output and {r["authorization"] for r in fake.requests} == {f"Bearer {KEY}"}
    assert KEY not in (tmp_path / "a" / "config.json").read_text()
    sent = fake.count()
    _ok(*args, "--out", str(tmp_path / "b"))
    assert fake.count() == sent  # the rerun asked nothing
    down = _ok("train", "relaxformer", "--dataset", str(ds), "--epochs", "1", *TINY, *labeler,
               "--labeler-verifier-config", _endpoint(fake, tmp_path, model="500", retries=0),
               "--out", str(tmp_path / "c"))
    assert "candidates unjudged (verifier errors" in down.stdout  # the run still trains
    monkeypatch.delenv("FETCHCARRY_VLM_BASE_URL", raising=False)
    assert "no endpoint: set config base_url or FETCHCARRY_VLM_BASE_URL" in _error(
        "train", "relaxformer", "--dataset", str(ds), "--epochs", "1", *TINY, *labeler, "--out", str(tmp_path / "d"))


def test_train_and_eval_with_the_caption_stream(fake, ds, tmp_path):
    out = tmp_path / "cap"
    before = fake.count()  # the server is shared by this module's tests
    caps = ("--streams", "effnet,captions", "--captioner-config", _endpoint(fake, tmp_path))
    _ok("train", "relaxformer", "--dataset", str(ds), "--out", str(out), "--epochs", "1", *TINY, *caps,
        "--cache", str(tmp_path / "features"))
    meta = json.loads((out / "config.json").read_text())
    assert meta["config"]["caption_dim"] == 384 and meta["config"]["region_dim"] == 0
    assert meta["extra"]["features"]["captions"]["captioner"]["name"] == "vlm-captions"
    sent = fake.count() - before
    assert sent == 24 and all("numbered marks" in json.dumps(r["body"]) for r in fake.requests[before:])
    _ok("eval", "retrieval", "--dataset", str(ds), "--model", str(out), "--seeds", "1", "--cache",
        str(tmp_path / "features"))
    assert fake.count() - before == sent  # one request per image (train + val), then the feature cache
    assert "API key in the" in _error("train", "relaxformer", "--dataset", str(ds), "--out", str(tmp_path / "x"),
                                      *TINY, "--streams", "effnet,captions", "--captioner-config",
                                      json.dumps({"api_key": KEY}))
    assert "unknown captioner 'nope'" in _error("train", "relaxformer", "--dataset", str(ds), "--out",
                                                str(tmp_path / "y"), *TINY, "--streams", "effnet,captions",
                                                "--captioner", "nope")
