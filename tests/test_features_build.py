"""`dataset features`: fills the feature cache that training and evaluation read, in-process or over Ray
workers (the session's shared cluster), and resumes without recomputing."""

import pytest
from typer.testing import CliRunner

from orchestrator.cli import app
from orchestrator.features_build import run
from retrieval.runs import feature_spec
from retrieval.synth import make_dataset

runner = CliRunner()
STREAMS = ("effnet", "effnet_tokens", "regions")


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("feat") / "ds", n_worlds=3, images_per_world=4, size=64)


def test_in_process_then_resumed(ds, tmp_path):
    spec = feature_spec(STREAMS, None, 64).to_dict()
    first = run(ds, ["w00", "w01"], spec, tmp_path / "cache", workers=0)
    assert first["images"] == 8 and first["computed"] == 8 and first["cached"] == 0
    again = run(ds, ["w00", "w01", "w02"], spec, tmp_path / "cache", workers=0)
    assert again["computed"] == 4 and again["cached"] == 8  # only the new world is computed


def test_over_ray_workers(ds, tmp_path, ray_cluster):
    spec = feature_spec(STREAMS, None, 64).to_dict()
    seen = []
    totals = run(ds, ["w00", "w01", "w02"], spec, tmp_path / "cache", workers=2, progress=seen.append)
    assert totals["computed"] == 12 and sorted(s["world_id"] for s in seen) == ["w00", "w01", "w02"]
    # what the workers cached is what a trainer's featurizer finds
    from retrieval.data import Dataset
    from retrieval.features import FeatureSpec, Featurizer

    fz = Featurizer(FeatureSpec.from_dict(spec), cache=tmp_path / "cache")
    world = Dataset(ds).world("w01")
    recs = list(world.images)
    fz.image_features([world.load_rgb(r) for r in recs], [world.image_path(r) for r in recs])
    assert fz.cache.misses == 0 and fz.cache.hits == len(recs)


def test_cli_and_bad_input(ds, tmp_path):
    cache = tmp_path / "c"
    ok = runner.invoke(app, ["dataset", "features", str(ds), "--workers", "0", "--effnet-size", "64",
                             "--split", "test", "--cache", str(cache)])
    assert ok.exit_code == 0, ok.output
    assert "4 images (4 computed, 0 cached)" in ok.output
    for args, message in ((["--segmenter", "psychic"], "unknown --segmenter 'psychic'"),
                          (["--split", "nope"], "unknown split(s) nope"),
                          (["--workers", "-1"], "--workers must be >= 0"),
                          (["--streams", "vit"], "unknown stream(s) vit")):
        bad = runner.invoke(app, ["dataset", "features", str(ds), *args])
        assert bad.exit_code == 2 and message in bad.output, bad.output
    missing = runner.invoke(app, ["dataset", "features", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and missing.output.startswith("error:")
