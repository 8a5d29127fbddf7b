"""The packages' layering, read from the source (no simulator, no Ray): the benchmarks import nothing from the
test suite, the worlds nothing from the skills, and no module holds both an `oracle-*` plugin and a plugin
that reads no ground truth (a default, or any other that could be one)."""

from __future__ import annotations

import ast
import importlib
import inspect
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The built-in plugin modules, as pyproject.toml's `fetchcarry.plugins` entry points name them.
BUILT_IN = ("orchestrator.selectors.automatic", "orchestrator.selectors.people", "worlds.plugin",
            "retrieval.plugin", "skills.plugin")


def imported(path: Path) -> set[str]:
    """Every module `path` imports, at its top or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
    return out


def upward(package: str, forbidden: str) -> dict[str, set[str]]:
    found = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = {m for m in imported(path) if m == forbidden or m.startswith(forbidden + ".")}
        rel = path.relative_to(ROOT).as_posix()
        if bad:
            found[rel] = bad
    return found


@pytest.mark.parametrize(("package", "forbidden"), [("bench", "tests"), ("worlds", "skills")])
def test_no_package_imports_from_the_layer_above(package, forbidden):
    assert upward(package, forbidden) == {}


def implementation_module(factory) -> str:
    """Where a plugin's implementation lives: a class's module, or what a factory function imports it from."""
    if inspect.isclass(factory):
        return factory.__module__
    tree = ast.parse(inspect.getsource(factory).strip())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    return ",".join(sorted(modules)) if modules else factory.__module__


def test_no_module_holds_an_oracle_and_a_plugin_without_ground_truth():
    """A plugin that reads ground truth (`ground_truth=True`, whether or not it is named `oracle-*`: the
    `oracle` selector, `teleport`, `kinematic-attach`) never shares a module with one that does not."""
    kinds: dict[str, set[str]] = defaultdict(set)
    for name in BUILT_IN:
        module = importlib.import_module(name)
        for hook_name, hook in vars(module).items():
            if not hook_name.startswith("fetchcarry_"):
                continue
            for provided in hook():
                where = implementation_module(provided.factory)
                if provided.ground_truth or provided.name.startswith("oracle-"):
                    kinds[where].add("oracle")
                else:
                    kinds[where].add("no ground truth")
    assert [where for where, k in kinds.items() if k == {"oracle", "no ground truth"}] == []
    # nor does a plugin without ground truth import the code it shares with one from an oracle's module
    oracles = {where for where, k in kinds.items() if "oracle" in k}
    for where, k in kinds.items():
        if "no ground truth" in k and "," not in where:
            path = ROOT / (where.replace(".", "/") + ".py")
            assert not imported(path) & oracles, f"{where} imports from an oracle's module"
