"""The roles a plugin can fill. Each role's contract (hookspec + the interface it returns) is one module.

A role is a registration hook: a plugin answers it with `Provided` entries (name + factory). The
orchestrator then picks one entry per role by name — a dictionary lookup, never a branch on names.
"""

from plugins.roles import (
    captioning,
    explore,
    mapping,
    phrases,
    retrieval,
    segmentation,
    selection,
    skills,
    verification,
    worlds,
)

# Episode roles: role name -> hook name. Every episode chooses one of each; the CLI flag is --<role>.
ROLES: dict[str, str] = {
    "world": "fetchcarry_worlds",
    "explorer": "fetchcarry_explorers",
    "mapper": "fetchcarry_mappers",
    "retriever": "fetchcarry_retrievers",
    "selector": "fetchcarry_selectors",
    "navigator": "fetchcarry_navigators",
    "grasper": "fetchcarry_graspers",
    "placer": "fetchcarry_placers",
}

# Component roles: role name -> hook name. Not chosen per episode: another plugin names one in its config
# (a retriever names the segmenter its features were computed with, and its phraser; a feature spec its
# captioner; a training run its Dense Labeler verifier) and builds it with `Registry.create`.
COMPONENT_ROLES: dict[str, str] = {
    "segmenter": "fetchcarry_segmenters",
    "phraser": "fetchcarry_phrasers",
    "verifier": "fetchcarry_verifiers",
    "captioner": "fetchcarry_captioners",
}

ALL_ROLES: dict[str, str] = {**ROLES, **COMPONENT_ROLES}

SPEC_MODULES = (worlds, explore, mapping, retrieval, selection, skills, segmentation, phrases, verification, captioning)
