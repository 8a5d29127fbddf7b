"""fetchcarry's plugin contracts and manager. Implementations import the markers from here; this package
imports none of them (they arrive through the `fetchcarry.plugins` entry-point group)."""

from plugins.manager import Entry, PluginError, Registry, config_hash
from plugins.markers import ENTRY_POINT_GROUP, hookimpl, hookspec
from plugins.provided import Provided

__all__ = ["ENTRY_POINT_GROUP", "Entry", "PluginError", "Provided", "Registry", "config_hash",
           "hookimpl", "hookspec"]
