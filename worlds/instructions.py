"""Fetch-and-carry instructions with referring expressions, and their ground truth from exploration.

Why referring expressions: worlds hold look-alikes on purpose (several mugs, several tables); an
instruction is only useful if its target phrase picks out exactly one object and its receptacle phrase
exactly one receptacle. Phrases are built from ground-truth attributes (category, colour, material, size),
relations (on X, next to Y, left/right of Z as seen facing the furniture, in the R room) and checked for
uniqueness: each attribute or relation is a predicate over the world's entities, and a phrase is kept only
when its predicates match the one intended entity.

Ground truth per instruction and mode, from exploration visibility:
- `*_images`: every image that truly shows the entity (>= OBJECT_MIN_PIXELS / RECEPTACLE_MIN_PIXELS visible
  pixels in segmentation), sorted by image id;
- `*_label_image`: the single best view (most visible pixels; ties: smallest image id), as the paper's
  dataset labels one image per instruction and mode.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from plugins.types import Exploration
from worlds.spec import Receptacle, WorldObject, WorldSpec

SCHEMA = 1
OBJECT_MIN_PIXELS = 30  # at 256x256: a recognisable object (about 6x6 pixels)
RECEPTACLE_MIN_PIXELS = 120  # about 11x11 pixels of furniture
NEAR = 0.6  # metres: "next to" for objects on the same surface
NEAR_FURNITURE = 1.6  # metres between furniture footprints for "next to the <furniture>"
SIDE_MARGIN = 0.08  # metres along the furniture's width before "left of" / "right of" applies

TEMPLATES = (
    "Bring {t} to {r}.",
    "Take {t} and put it on {r}.",
    "Could you move {t} onto {r}?",
    "Please put {t} on {r}.",
    "Move {t} to {r}.",
    "Carry {t} over to {r}.",
    "Pick up {t} and place it on {r}.",
    "I need {t} on {r}, please.",
    "Would you take {t} to {r}?",
    "Put {t} onto {r}.",
    "Go get {t} and leave it on {r}.",
    "Can you bring {t} over to {r}?",
)


def min_pixels(spec: WorldSpec, entity_id: str) -> int:
    return RECEPTACLE_MIN_PIXELS if entity_id.startswith("rec") else OBJECT_MIN_PIXELS


@dataclass(frozen=True)
class Clause:
    """One part of a referring expression: where it goes, its words and which entities it admits."""

    slot: str  # "size" | "colour" | "material" | "relation"
    words: str
    admits: Callable[[object], bool]


def _article_room(name: str) -> str:
    return f"in the {name}"


def object_clauses(spec: WorldSpec, obj: WorldObject) -> list[Clause]:
    recs = {r.id: r for r in spec.receptacles}
    rooms = {r.id: r for r in spec.rooms}
    rec = recs[obj.on]
    out = [
        Clause("colour", obj.colour, lambda o, c=obj.colour: o.colour == c),
        Clause("material", obj.material, lambda o, m=obj.material: o.material == m),
        Clause("size", obj.size, lambda o, s=obj.size: o.size == s),
        Clause("relation", f"on the {rec.colour} {rec.kind}",
               lambda o, k=rec.kind, c=rec.colour: recs[o.on].kind == k and recs[o.on].colour == c),
        Clause("relation", f"on the {rec.kind}", lambda o, k=rec.kind: recs[o.on].kind == k),
        Clause("relation", _article_room(rooms[obj.room].name), lambda o, r=obj.room: o.room == r),
    ]
    # Relations to a look-alike ("the mug next to the mug") are legal but read badly: other categories only.
    neighbours = [o for o in spec.objects if o.on == obj.on and o.id != obj.id and o.category != obj.category]
    for n in neighbours:
        d = math.dist(obj.position[:2], n.position[:2])
        if d <= NEAR:
            out.append(Clause("relation", f"next to the {n.colour} {n.category}",
                              lambda o, c=n.colour, k=n.category: _has_neighbour(spec, o, k, c, None)))
        lx_obj, _ = rec.to_local(*obj.position[:2])
        lx_n, _ = rec.to_local(*n.position[:2])
        # Facing the furniture from the room (looking along its local -y), the viewer's left is local +x.
        if lx_obj > lx_n + SIDE_MARGIN:
            out.append(Clause("relation", f"to the left of the {n.colour} {n.category}",
                              lambda o, c=n.colour, k=n.category: _has_neighbour(spec, o, k, c, "left")))
        elif lx_obj < lx_n - SIDE_MARGIN:
            out.append(Clause("relation", f"to the right of the {n.colour} {n.category}",
                              lambda o, c=n.colour, k=n.category: _has_neighbour(spec, o, k, c, "right")))
    return out


def _has_neighbour(spec: WorldSpec, o: WorldObject, category: str, colour: str, side: str | None) -> bool:
    rec = spec.receptacle(o.on)
    for n in spec.objects:
        if n.id == o.id or n.on != o.on or n.category != category or n.colour != colour:
            continue
        if side is None:
            if math.dist(o.position[:2], n.position[:2]) <= NEAR:
                return True
            continue
        lx_o, _ = rec.to_local(*o.position[:2])
        lx_n, _ = rec.to_local(*n.position[:2])
        if (side == "left" and lx_o > lx_n + SIDE_MARGIN) or (side == "right" and lx_o < lx_n - SIDE_MARGIN):
            return True
    return False


def receptacle_clauses(spec: WorldSpec, rec: Receptacle) -> list[Clause]:
    rooms = {r.id: r for r in spec.rooms}
    out = [
        Clause("colour", rec.colour, lambda r, c=rec.colour: r.colour == c),
        Clause("material", rec.material, lambda r, m=rec.material: r.material == m),
        Clause("size", rec.size, lambda r, s=rec.size: r.size == s),
        Clause("relation", _article_room(rooms[rec.room].name), lambda r, ro=rec.room: r.room == ro),
    ]
    for other in spec.receptacles:
        if other.id != rec.id and other.kind != rec.kind and _gap(rec, other) <= NEAR_FURNITURE:
            out.append(Clause("relation", f"next to the {other.kind}",
                              lambda r, k=other.kind: any(x.kind == k and x.id != r.id
                                                          and _gap(r, x) <= NEAR_FURNITURE
                                                          for x in spec.receptacles)))
    return out


def _gap(a: Receptacle, b: Receptacle) -> float:
    fa, fb = a.footprint, b.footprint
    dx = max(fb[0] - fa[2], fa[0] - fb[2], 0.0)
    dy = max(fb[1] - fa[3], fa[1] - fb[3], 0.0)
    return math.hypot(dx, dy)


def _group(clause: Clause) -> str:
    """Clauses of one group exclude each other: one colour, one size, one material, one relation per kind."""
    return clause.slot if clause.slot != "relation" else clause.words.split()[0]


def render_phrase(noun: str, clauses: list[Clause]) -> str:
    """'the' + size + colour + material + noun + relations, in that order."""
    order = {"size": 0, "colour": 1, "material": 2}
    adjectives = sorted((c for c in clauses if c.slot in order), key=lambda c: order[c.slot])
    relations = [c.words for c in clauses if c.slot == "relation"]
    words = ["the", *(c.words for c in adjectives), noun]
    phrase = " ".join(words)
    if relations:
        phrase += " " + " and ".join(relations)
    return phrase


def refer(rng: np.random.Generator, noun: str, target, candidates: list, clauses: list[Clause],
          max_clauses: int = 3) -> tuple[str, list[Clause]] | None:
    """The shortest (then randomly chosen) clause set that admits `target` and no other candidate.

    Candidates are the entities sharing the noun (same category or kind). Sometimes one redundant
    attribute is added, as people do ("the red ceramic mug" where "the red mug" would do)."""
    others = [c for c in candidates if c.id != target.id]
    if not others:
        base: list[Clause] = []
        extra = [c for c in clauses if c.slot != "relation"]
        if extra and rng.random() < 0.5:
            base = [extra[int(rng.integers(len(extra)))]]
        return render_phrase(noun, base), base
    order = list(rng.permutation(len(clauses)))
    shuffled = [clauses[i] for i in order]
    for size in range(1, max_clauses + 1):
        for combo in map(list, itertools.combinations(shuffled, size)):
            groups = [_group(c) for c in combo]
            if len(set(groups)) < len(groups):  # "the red blue mug", "on the table and on the white table"
                continue
            if not all(c.admits(target) for c in combo):
                continue
            if any(all(c.admits(o) for c in combo) for o in others):
                continue
            unused = [c for c in clauses if c.slot != "relation" and _group(c) not in groups]
            if unused and rng.random() < 0.25:
                combo = combo + [unused[int(rng.integers(len(unused)))]]
            return render_phrase(noun, combo), combo
    return None


def ground_truth(exploration: Exploration, entity_id: str, threshold: int) -> tuple[list[str], str | None]:
    """Images that truly show the entity (sorted ids) and the best one (most pixels, then smallest id)."""
    shown = [(im.visible.get(entity_id, 0), im.image_id) for im in exploration.images
             if im.visible.get(entity_id, 0) >= threshold]
    if not shown:
        return [], None
    best = min(shown, key=lambda t: (-t[0], t[1]))[1]
    return sorted(i for _, i in shown), best


def make_instructions(spec: WorldSpec, exploration: Exploration, seed: int, count: int = 10,
                      lookalike_bias: float = 0.85) -> dict:
    """Up to `count` instructions for the world: distinct targets, each with a receptacle it is not on.

    Targets and receptacles with look-alikes (another entity of the same category / kind) are preferred
    with probability `lookalike_bias`, since those are the cases the benchmark is about."""
    rng = np.random.default_rng(seed)
    objects = list(spec.objects)
    visible_objects = [o for o in objects if ground_truth(exploration, o.id, OBJECT_MIN_PIXELS)[0]]
    visible_recs = [r for r in spec.receptacles if ground_truth(exploration, r.id, RECEPTACLE_MIN_PIXELS)[0]]
    rng.shuffle(visible_objects)

    def has_twin(e, key) -> bool:
        pool = objects if key == "category" else spec.receptacles
        return sum(getattr(x, key) == getattr(e, key) for x in pool) > 1

    twins = [o for o in visible_objects if has_twin(o, "category")]
    singles = [o for o in visible_objects if not has_twin(o, "category")]
    out = []
    used: set[str] = set()
    while len(out) < count and (twins or singles):
        pool = twins if twins and (not singles or rng.random() < lookalike_bias) else singles
        obj = pool.pop(0)
        if obj.id in used:
            continue
        used.add(obj.id)
        same_cat = [o for o in objects if o.category == obj.category]
        t = refer(rng, obj.category, obj, same_cat, object_clauses(spec, obj))
        if t is None:
            continue
        targets = [r for r in visible_recs if r.id != obj.on]
        if not targets:
            continue
        rec_twins = [r for r in targets if has_twin(r, "kind")]
        rec_pool = rec_twins if rec_twins and rng.random() < lookalike_bias else targets
        rec = rec_pool[int(rng.integers(len(rec_pool)))]
        same_kind = [r for r in spec.receptacles if r.kind == rec.kind]
        r = refer(rng, rec.kind, rec, same_kind, receptacle_clauses(spec, rec))
        if r is None:
            continue
        t_imgs, t_best = ground_truth(exploration, obj.id, OBJECT_MIN_PIXELS)
        r_imgs, r_best = ground_truth(exploration, rec.id, RECEPTACLE_MIN_PIXELS)
        # "Put the mug on the table on the shelf" reads as nonsense: a target phrase that already says
        # "on the ..." takes a template that names the destination with "to" / "onto".
        shapes = [x for x in TEMPLATES if " on {r}" not in x] if " on the " in t[0] else list(TEMPLATES)
        template = shapes[int(rng.integers(len(shapes)))]
        n = len(out)
        out.append({
            "id": f"{spec.world_id}_i{n:02d}",
            "instruction": template.format(t=t[0], r=r[0]),
            "target_id": obj.id, "receptacle_id": rec.id,
            "target_phrase": t[0], "receptacle_phrase": r[0],
            "target_label_image": t_best, "receptacle_label_image": r_best,
            "target_images": t_imgs, "receptacle_images": r_imgs,
        })
    return {"schema": SCHEMA, "world_id": spec.world_id,
            "thresholds": {"object_min_pixels": OBJECT_MIN_PIXELS,
                           "receptacle_min_pixels": RECEPTACLE_MIN_PIXELS},
            "instructions": out}
