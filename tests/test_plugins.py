"""The plugin system: entry-point discovery, choosing by name, clear errors, documented hooks."""

from __future__ import annotations

import importlib.metadata
import os
import sys
import textwrap
from pathlib import Path

import pytest

from plugins import PluginError, Provided, Registry, hookimpl
from plugins.roles import ALL_ROLES, COMPONENT_ROLES, ROLES, SPEC_MODULES

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def installed_third_party(tmp_path, monkeypatch):
    """A third-party distribution installed the way pip lays one out: a module plus a dist-info folder
    whose entry_points.txt names it in the `fetchcarry.plugins` group."""
    (tmp_path / "fc_acme_grasp.py").write_text(textwrap.dedent('''
        from plugins import Provided, hookimpl
        from plugins.types import SkillResult

        class SuctionGrasper:
            def __init__(self, config):
                self.force = config["force"]

            def grasp(self, world, target_id):
                return SkillResult(True, detail={"force": self.force})

        @hookimpl
        def fetchcarry_graspers():
            return [Provided("acme-suction", SuctionGrasper, "suction cup", defaults={"force": 3.0})]
    '''))
    dist = tmp_path / "fc_acme_grasp-2.1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fc-acme-grasp\nVersion: 2.1.0\n")
    (dist / "entry_points.txt").write_text("[fetchcarry.plugins]\nacme = fc_acme_grasp\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield
    sys.modules.pop("fc_acme_grasp", None)


def test_third_party_plugin_is_found_by_entry_point_and_picked_by_name(installed_third_party):
    registry = Registry(extra_modules=())
    entry = registry.get("grasper", "acme-suction")
    assert entry.version == "2.1.0" and entry.source == "fc-acme-grasp (entry point acme)"
    grasper = registry.create("grasper", "acme-suction", {"force": 5.0})
    assert grasper.grasp(None, "mug").detail == {"force": 5.0}
    assert registry.create("grasper", "acme-suction").force == 3.0  # defaults apply
    assert registry.provenance("grasper", "acme-suction")["version"] == "2.1.0"


def test_builtins_come_from_the_same_entry_point_group():
    registry = Registry(extra_modules=())
    sources = {e.source for e in registry.entries()}
    assert sources and all("(entry point " in s for s in sources)
    group = {ep.value for ep in importlib.metadata.entry_points(group="fetchcarry.plugins")}
    assert "orchestrator.selectors.automatic" in group


def test_unknown_name_lists_what_is_available():
    with pytest.raises(PluginError, match=r"unknown selector 'nope'; available: .*oracle.*top1"):
        Registry().get("selector", "nope")
    with pytest.raises(PluginError, match="unknown role 'flyer'"):
        Registry().get("flyer", "x")


def test_duplicate_names_are_refused():
    class Dup:
        @hookimpl
        def fetchcarry_selectors(self):
            return [Provided("oracle", dict)]

    registry = Registry()
    registry.pm.register(Dup(), name="dup")
    with pytest.raises(PluginError, match="two plugins provide selector 'oracle'"):
        registry._collect()


def test_misspelled_hook_is_caught():
    bad = type(sys)("fc_bad_plugin")
    bad.fetchcarry_retreivers = hookimpl(lambda: [])
    sys.modules["fc_bad_plugin"] = bad
    try:
        with pytest.raises(Exception, match="fetchcarry_retreivers"):
            Registry(extra_modules=("fc_bad_plugin",))
    finally:
        del sys.modules["fc_bad_plugin"]


def test_unimportable_plugin_module_is_a_clear_error():
    with pytest.raises(PluginError, match="cannot import plugin module 'no.such.module'"):
        Registry(extra_modules=("no.such.module",))


def test_every_hook_is_documented_in_the_readme():
    """Like datasette's test_docs: a hook that is not in the README's plugin section does not exist for users."""
    readme = (ROOT / "README.md").read_text()
    hooks = {name for module in SPEC_MODULES for name in dir(module) if name.startswith("fetchcarry_")}
    assert hooks == set(ALL_ROLES.values())
    for hook in hooks:
        assert f"`{hook}()`" in readme, f"{hook} is not documented in README.md"
    for module in SPEC_MODULES:
        for name in dir(module):
            obj = getattr(module, name)
            if name.startswith("fetchcarry_"):
                assert obj.__doc__ and obj.__doc__.strip(), f"{name} has no docstring"


def test_component_roles_are_listed_but_not_chosen_per_episode():
    """A segmenter or phraser is named in a retriever's config, a captioner in a feature spec, a verifier by a
    training run, so episodes and `--config` never need one."""
    from orchestrator.batch import DEFAULT_PLUGINS, plugin_choices

    assert set(COMPONENT_ROLES) == {"segmenter", "phraser", "verifier", "captioner"}
    assert not set(COMPONENT_ROLES) & set(ROLES)
    assert set(plugin_choices({}, {})) == set(ROLES) == set(DEFAULT_PLUGINS)
    registry = Registry()
    assert {e.role for e in registry.entries()} >= {"segmenter", "retriever", "phraser", "verifier", "captioner"}
    assert registry.names("verifier") == ["oracle-visibility", "score", "vlm"]  # offline default: score
    assert registry.names("phraser") == ["llm", "rules"]
    assert registry.create("segmenter", "oracle-masks").min_pixels == 8  # defaults apply as for any role


def test_local_cluster_binds_loopback_even_if_ray_was_imported_first():
    """A process that imports Ray before fetchcarry still gets a cluster on 127.0.0.1 only."""
    import subprocess

    code = ("import ray\nfrom orchestrator.cluster import ray_session\n"
            "with ray_session(num_cpus=1) as s:\n    print({n['NodeManagerAddress'] for n in ray.nodes()}, s.address)")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env,
                         cwd=str(ROOT))
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().startswith("{'127.0.0.1'} 127.0.0.1:"), out.stdout


def test_trace_hooks_prints_every_hook_call_on_stderr(monkeypatch, capsys):
    monkeypatch.setenv("FETCHCARRY_TRACE_HOOKS", "1")
    Registry(extra_modules=()).create("selector", "oracle")
    err = capsys.readouterr().err
    for hook in ALL_ROLES.values():
        assert f"{hook} [hook]" in err and f"finish {hook} -->" in err, err[-2000:]
    assert f"[hooks {os.getpid()}] selector oracle" in err and "[create]" in err


def test_trace_hooks_to_a_file(monkeypatch, capsys, tmp_path):
    trace = tmp_path / "trace.log"
    monkeypatch.setenv("FETCHCARRY_TRACE_HOOKS", str(trace))
    Registry(extra_modules=())
    assert capsys.readouterr().err == ""
    lines = trace.read_text().splitlines()
    assert any(f"[hooks {os.getpid()}]   fetchcarry_graspers [hook]" == line for line in lines), lines[:5]


@pytest.mark.usefixtures("ray_cluster")
def test_trace_hooks_of_the_hosts_reach_a_file_the_user_is_told(monkeypatch, capsys, embedded_redis_url,
                                                                 store_factory, work_dir):
    """The hosts are Ray actors, whose stderr nobody sees (log_to_driver=False): the runner gives them a
    trace file and names it."""
    from orchestrator.batch import create_batch
    from orchestrator.fakes import fake_specs
    from orchestrator.runner import HOST_TRACE, BatchRunner, RunConfig

    store = store_factory(embedded_redis_url)
    batch = create_batch(store, Registry(), fake_specs(1), {})
    monkeypatch.setenv("FETCHCARRY_TRACE_HOOKS", "1")
    assert BatchRunner(store, batch, RunConfig(work_dir=work_dir)).run() == {"done": 1}
    trace = Path(work_dir) / HOST_TRACE
    assert f"hook calls of the hosts: {trace}" in capsys.readouterr().err
    text = trace.read_text()
    pids = {line.split("]")[0] for line in text.splitlines() if line.startswith("[hooks ")}
    assert len(pids) >= 3 and f"[hooks {os.getpid()}" not in pids  # world, retrieval and selection hosts
    for built in ("world fake", "explorer fake", "retriever phrase", "selector oracle", "grasper fake"):
        assert f"] {built} " in text, built
