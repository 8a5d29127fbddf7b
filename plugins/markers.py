"""pluggy markers for fetchcarry hooks.

Kept in their own module so that hookspec modules and plugin implementations can import them without
importing the manager (which would import every role and make cycles likely).
"""

import pluggy

PROJECT = "fetchcarry"
ENTRY_POINT_GROUP = "fetchcarry.plugins"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)
