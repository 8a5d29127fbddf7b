"""Turning a batch spec file (or CLI choices) into validated episode specs and a batch in the store."""

from __future__ import annotations

import json
import secrets
import time
from pathlib import Path
from typing import Any

from orchestrator.episode import EpisodeSpec, PluginChoice, SpecError, new_record, validate_spec
from orchestrator.store import Store
from plugins import Registry, config_hash
from plugins.roles import ROLES

SPEC_SCHEMA = 1

# Names of the built-in plugins used when neither the spec file nor a CLI flag chooses one.
DEFAULT_PLUGINS: dict[str, str] = {
    "world": "procedural",
    "explorer": "waypoints",
    "mapper": "rgbd",
    "retriever": "relaxformer",
    "selector": "oracle",
    "navigator": "planar",
    "grasper": "perception",
    "placer": "perception",
}


def new_batch_id() -> str:
    return time.strftime("b%Y%m%d-%H%M%S-") + secrets.token_hex(3)


def read_spec_file(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SpecError(f"spec file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read spec file {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise SpecError(f"spec file {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise SpecError(f"spec file {path} must be an object with an 'episodes' list")
    if data.get("schema", SPEC_SCHEMA) != SPEC_SCHEMA:
        raise SpecError(f"spec file {path} has schema {data.get('schema')!r}; this version reads {SPEC_SCHEMA}")
    return data


def plugin_choices(from_file: dict[str, Any], overrides: dict[str, str | None],
                   configs: dict[str, dict[str, Any]] | None = None) -> dict[str, PluginChoice]:
    """One choice per role: CLI flag, else the spec file, else the built-in default."""
    if not isinstance(from_file, dict):
        raise SpecError(f"plugins must be an object of role: choice, got {from_file!r:.80}")
    choices: dict[str, PluginChoice] = {}
    for role in ROLES:
        given = from_file.get(role) or {}
        if isinstance(given, str):
            given = {"name": given}
        if not isinstance(given, dict):
            raise SpecError(f"plugins.{role} must be a name or {{'name': ..., 'config': {{...}}}}")
        if not isinstance(given.get("config") or {}, dict):
            raise SpecError(f"plugins.{role}.config must be an object")
        name = overrides.get(role) or given.get("name") or DEFAULT_PLUGINS[role]
        config = {**(given.get("config") or {}), **((configs or {}).get(role) or {})}
        choices[role] = PluginChoice(name, config)
    return choices


def check_choices(registry: Registry, choices: dict[str, PluginChoice]) -> None:
    """Raise PluginError (naming what is available) for a plugin that is not installed, SpecError for a
    required config key that is missing."""
    for role, choice in choices.items():
        entry = registry.get(role, choice.name)
        missing = [k for k in entry.provided.required if choice.config.get(k) in (None, "")]
        if missing:
            raise SpecError(f"{role} {choice.name!r} needs config {', '.join(missing)} "
                            f"(e.g. --config {role}.{missing[0]}=VALUE)")


def episodes_from_spec(data: dict[str, Any], choices: dict[str, PluginChoice], k: int | None) -> list[EpisodeSpec]:
    specs = []
    default_k = k if k is not None else data.get("k", 10)
    for i, ep in enumerate(data["episodes"]):
        if not isinstance(ep, dict):
            raise SpecError(f"episodes[{i}] must be an object")
        try:
            spec = EpisodeSpec(
                episode_id=str(ep.get("id", f"e{i:04d}")), world_id=ep["world_id"],
                instruction=ep["instruction"], target=ep.get("target"), receptacle=ep.get("receptacle"),
                plugins=choices, k=ep.get("k", default_k), target_phrase=ep.get("target_phrase", ""),
                receptacle_phrase=ep.get("receptacle_phrase", ""),
                min_visible_pixels=ep.get("min_visible_pixels", data.get("min_visible_pixels", 1)))
        except KeyError as exc:
            raise SpecError(f"episodes[{i}] lacks {exc.args[0]!r}") from None
        specs.append(validate_spec(spec))
    if not specs:
        raise SpecError("the batch has no episodes")
    first: dict[str, int] = {}
    for i, spec in enumerate(specs):
        if spec.episode_id in first:
            raise SpecError(f"episode id {spec.episode_id!r} is used twice (episodes[{first[spec.episode_id]}] "
                            f"and episodes[{i}]); ids must be unique in a batch")
        first[spec.episode_id] = i
    return specs


def check_entities(registry: Registry, specs: list[EpisodeSpec]) -> None:
    """Raise SpecError naming the episode and the id when an episode's world is unknown, or its target is
    not an object or its receptacle not a receptacle of that world: now, before Ray starts, rather than
    after minutes of exploring. Worlds whose plugin cannot list its entities (`entities` is optional in the
    role's contract) are not checked."""
    loaders: dict[tuple[str, str], object] = {}
    known: dict[tuple[str, str, str], dict[str, list[str]] | None] = {}
    for spec in specs:
        choice = spec.plugins["world"]
        key = (choice.name, config_hash(choice.config))
        if key not in loaders:
            loaders[key] = registry.create("world", choice.name, choice.config)
        loader = loaders[key]
        if (*key, spec.world_id) not in known:
            try:
                known[(*key, spec.world_id)] = loader.entities(spec.world_id) if hasattr(loader, "entities") \
                    else None
            except ValueError as exc:  # WorldError, WorldSpecError: unknown or unreadable world
                raise SpecError(f"episode {spec.episode_id!r}: {exc}") from None
        entities = known[(*key, spec.world_id)]
        if entities is None:
            continue
        for field, kind in (("target", "objects"), ("receptacle", "receptacles")):
            value = getattr(spec, field)
            if value is not None and value not in entities[kind]:
                some = ", ".join(entities[kind][:8]) + (", ..." if len(entities[kind]) > 8 else "")
                raise SpecError(f"episode {spec.episode_id!r}: {field} {value!r} is not one of the {kind} of "
                                f"world {spec.world_id!r} ({some})")


def check_ground_truth(registry: Registry, specs: list[EpisodeSpec]) -> None:
    """Raise SpecError for an episode without target and receptacle ids whose selector reads ground truth
    (`Provided.ground_truth`, e.g. `oracle`): a simulated user who knows the truth has none to know."""
    for spec in specs:
        choice = spec.plugins["selector"]
        if spec.scored or not registry.get("selector", choice.name).provided.ground_truth:
            continue
        others = [n for n in registry.names("selector") if not registry.get("selector", n).provided.ground_truth]
        raise SpecError(f"episode {spec.episode_id!r} has no target and receptacle ids, and selector "
                        f"{choice.name!r} chooses from them (ground truth); choose another selector "
                        f"({', '.join(others) or 'none installed'}), or give the ids")


def create_batch(store: Store, registry: Registry, specs: list[EpisodeSpec], meta: dict[str, Any]) -> str:
    """Store a new batch; its provenance (plugin names, versions, config hashes) goes into its meta."""
    check_ground_truth(registry, specs)
    batch_id = new_batch_id()
    first = specs[0].plugins
    provenance = {role: registry.provenance(role, c.name, c.config) for role, c in first.items()}
    store.create_batch(batch_id, specs, {**meta, "provenance": provenance}, [new_record(s) for s in specs])
    return batch_id


def read_dataset_episodes(dataset: Path, split: str, limit: int | None,
                          max_target_width: float | None = None) -> dict[str, Any]:
    """A batch spec (same shape as a spec file) from a dataset's instructions of one split.

    Only the instruction and the ground-truth ids go into episodes: the mode phrases are left for the
    retriever to extract (the dataset's own phrases are ground truth and would make retrieval easier
    than a user's free-form instruction allows).

    With `max_target_width`, instructions whose target no grasp of a gripper that opens that wide fits
    (`WorldObject.fits`: wider than that everywhere and no vessel's wall to pinch: a book lying flat, a
    large ball) are left out: Fetch cannot lift them, so as episodes they measure only the gripper's size.
    The dataset itself keeps them: retrieval is evaluated over all.
    The result's "skipped" counts them.
    """
    from worlds.spec import WorldSpec, WorldSpecError

    dataset = Path(dataset)
    try:
        manifest = json.loads((dataset / "manifest.json").read_text())
    except FileNotFoundError:
        raise SpecError(f"{dataset} is not a dataset: no manifest.json") from None
    except (OSError, ValueError) as exc:
        raise SpecError(f"{dataset}/manifest.json is unreadable: {exc}") from None
    splits = manifest.get("splits") if isinstance(manifest, dict) else None
    if not isinstance(splits, dict) or split not in splits:
        known = ", ".join(sorted(splits)) if isinstance(splits, dict) else "none"
        raise SpecError(f"dataset {dataset} has no split {split!r} (splits: {known})")
    episodes: list[dict[str, Any]] = []
    skipped = 0
    for world_id in splits[split]:
        if limit is not None and len(episodes) >= limit:
            break
        world_dir = dataset / "worlds" / world_id
        if not (world_dir / ".complete").is_file():
            raise SpecError(f"dataset world {world_id} is incomplete (rerun `fetchcarry dataset build`)")
        try:
            json.loads((world_dir / "exploration.json").read_text())
        except (OSError, ValueError) as exc:
            raise SpecError(f"dataset world {world_id}: exploration.json is unreadable: {exc}") from None
        try:
            spec = WorldSpec.from_json((world_dir / "world.json").read_text())
        except (OSError, WorldSpecError) as exc:
            raise SpecError(f"dataset world {world_id}: world.json is unreadable: {exc}") from None
        path = world_dir / "instructions.json"
        try:
            items = json.loads(path.read_text())["instructions"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SpecError(f"dataset world {world_id}: cannot read {path.name}: {exc}") from None
        fits = {o.id: o.fits(max_target_width) for o in spec.objects} if max_target_width is not None else {}
        for item in items:
            if limit is not None and len(episodes) >= limit:
                break
            if not fits.get(item["target_id"], True):
                skipped += 1
                continue
            episodes.append({"id": f"{world_id}-{item['id']}", "world_id": world_id,
                             "instruction": item["instruction"], "target": item["target_id"],
                             "receptacle": item["receptacle_id"]})
    return {"schema": SPEC_SCHEMA, "episodes": episodes, "skipped": skipped}
