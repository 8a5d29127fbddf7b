"""The roles a plugin can fill. Each role's contract (hookspec + the interface it returns) is one module.

A role is a registration hook: a plugin answers it with `Provided` entries (name + factory). The
orchestrator then picks one entry per role by name — a dictionary lookup, never a branch on names.
"""

from plugins.roles import explore, retrieval, selection, skills, worlds

# role name -> (hookspec module, hook name). The CLI flag for a role is --<role>.
ROLES: dict[str, str] = {
    "world": "fetchcarry_worlds",
    "explorer": "fetchcarry_explorers",
    "retriever": "fetchcarry_retrievers",
    "selector": "fetchcarry_selectors",
    "navigator": "fetchcarry_navigators",
    "grasper": "fetchcarry_graspers",
    "placer": "fetchcarry_placers",
}

SPEC_MODULES = (worlds, explore, retrieval, selection, skills)
