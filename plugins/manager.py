"""The plugin manager: loads every plugin (built-in or not) from the entry-point group and picks one
implementation per role by name.

Built-in plugins are listed in fetchcarry's own `pyproject.toml` under the same entry-point group a third
party would use, so nothing here knows their names. Extra plugin modules can be named in the environment
variable FETCHCARRY_PLUGINS (comma-separated import paths), which is how tests and local experiments add
plugins without packaging them.

FETCHCARRY_TRACE_HOOKS traces, through pluggy's hook tracing, every hook call and every implementation
built (`create`), each line tagged with the process id: `1` writes to this process's stderr, any other
value is a file that every process appends to. Ray actors' stderr ends in Ray's log files, where nobody
looks, so the batch runner hands its hosts a file instead (see orchestrator/runner.py).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pluggy

from plugins.markers import ENTRY_POINT_GROUP, PROJECT
from plugins.provided import Provided
from plugins.roles import ALL_ROLES, SPEC_MODULES


class PluginError(ValueError):
    """A plugin choice cannot be honoured: unknown name, duplicate name, bad config, broken plugin."""


@dataclass(frozen=True)
class Entry:
    """One implementation available for a role, with where it came from."""

    role: str
    name: str
    version: str
    source: str  # "<distribution> (entry point <ep>)" or "module <import path>"
    provided: Provided

    def describe(self) -> dict[str, str]:
        return {"role": self.role, "name": self.name, "version": self.version, "source": self.source,
                "description": self.provided.description}


def config_hash(config: dict[str, Any]) -> str:
    """Stable short hash of a plugin config, recorded with every result for provenance."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _trace_writer(value: str) -> Callable[[str], None]:
    """Where the hook trace goes: "1" is this process's stderr; anything else a file, opened per line in
    append mode so that several processes (driver and hosts) can share it."""
    tag = f"[hooks {os.getpid()}] "
    if value == "1":
        return lambda msg: print(tag + msg, end="", file=sys.stderr, flush=True)

    def append(msg: str) -> None:
        with open(value, "a", encoding="utf-8") as out:
            out.write(tag + msg)

    return append


class Registry:
    """All plugins of this process, indexed by role and name. Build one per process (they don't pickle)."""

    def __init__(self, extra_modules: tuple[str, ...] | None = None, entry_points: bool = True):
        self.pm = pluggy.PluginManager(PROJECT)
        for module in SPEC_MODULES:
            self.pm.add_hookspecs(module)
        trace = os.environ.get("FETCHCARRY_TRACE_HOOKS", "")
        if trace not in ("", "0"):
            self.pm.trace.root.setwriter(_trace_writer(trace))
            self.pm.enable_tracing()
        self._trace_create = self.pm.trace.root.get("create")
        self._sources: dict[str, tuple[str, str]] = {}  # plugin name -> (source text, version)
        if entry_points:
            self._load_entry_points()
        if extra_modules is None:
            extra_modules = tuple(m for m in os.environ.get("FETCHCARRY_PLUGINS", "").split(",") if m.strip())
        for module_name in extra_modules:
            self.register_module(module_name.strip())
        self.pm.check_pending()
        self._entries = self._collect()

    def _load_entry_points(self) -> None:
        self.pm.load_setuptools_entrypoints(ENTRY_POINT_GROUP)
        for plugin, dist in self.pm.list_plugin_distinfo():
            name = self.pm.get_name(plugin)
            self._sources[name] = (f"{dist.metadata['name']} (entry point {name})", dist.version)

    def register_module(self, module_name: str) -> None:
        """Register a plugin module by import path (FETCHCARRY_PLUGINS, tests)."""
        if self.pm.has_plugin(module_name):
            return
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            raise PluginError(f"cannot import plugin module {module_name!r}: {exc}") from None
        self.pm.register(module, name=module_name)
        self._sources[module_name] = (f"module {module_name}", getattr(module, "__version__", "0"))
        if hasattr(self, "_entries"):
            self._entries = self._collect()

    def _collect(self) -> dict[str, dict[str, Entry]]:
        entries: dict[str, dict[str, Entry]] = {role: {} for role in ALL_ROLES}
        for role, hook_name in ALL_ROLES.items():
            impls = getattr(self.pm.hook, hook_name).get_hookimpls()
            for impl in impls:
                # Through pluggy (so hook tracing sees the call), one plugin at a time (so each answer
                # keeps its source).
                others = [other.plugin for other in impls if other.plugin is not impl.plugin]
                answers = self.pm.subset_hook_caller(hook_name, others)()
                provided_list = (answers[0] if answers else None) or []
                source, version = self._sources.get(impl.plugin_name, (f"plugin {impl.plugin_name}", "0"))
                for provided in provided_list:
                    if not isinstance(provided, Provided):
                        raise PluginError(f"plugin {impl.plugin_name!r} returned {provided!r} from {hook_name};"
                                          " expected Provided(name, factory)")
                    if provided.name in entries[role]:
                        other = entries[role][provided.name].source
                        raise PluginError(f"two plugins provide {role} {provided.name!r}: {other} and {source}")
                    entries[role][provided.name] = Entry(
                        role, provided.name, provided.version or version, source, provided)
        return entries

    def entries(self) -> list[Entry]:
        return [e for role in ALL_ROLES for e in sorted(self._entries[role].values(), key=lambda e: e.name)]

    def names(self, role: str) -> list[str]:
        return sorted(self._entries[self._check_role(role)])

    def _check_role(self, role: str) -> str:
        if role not in ALL_ROLES:
            raise PluginError(f"unknown role {role!r}; roles: {', '.join(ALL_ROLES)}")
        return role

    def get(self, role: str, name: str) -> Entry:
        entries = self._entries[self._check_role(role)]
        try:
            return entries[name]
        except KeyError:
            available = ", ".join(sorted(entries)) or "none installed"
            raise PluginError(f"unknown {role} {name!r}; available: {available}") from None

    def create(self, role: str, name: str, config: dict[str, Any] | None = None) -> Any:
        """Build the implementation `name` of `role` with `config` merged over its defaults."""
        entry = self.get(role, name)
        merged = {**entry.provided.defaults, **(config or {})}
        self._trace_create(role, name, merged)
        return entry.provided.factory(merged)

    def provenance(self, role: str, name: str, config: dict[str, Any] | None = None) -> dict[str, str]:
        entry = self.get(role, name)
        merged = {**entry.provided.defaults, **(config or {})}
        return {"name": name, "version": entry.version, "source": entry.source, "config_hash": config_hash(merged)}
