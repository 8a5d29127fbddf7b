"""Judging a skill after the fact, from the simulator's ground truth: did the robot take the episode's
target, does the target rest on the episode's receptacle?

Why here and not in the skills: a perception skill only believes it held something or put it down (its
`SkillResult.success`); whether that was the right object and the right place is the evaluation's call,
made by whoever knows the episode's ground truth (the world host, the skills benchmark). A look-alike picked
up is the failure "wrong object", the target put on another receptacle "wrong receptacle". An episode
without ids is not judged; `describe_outcome` says what it did instead.
"""

from __future__ import annotations

import math

import numpy as np

from plugins.types import SkillResult
from worlds.shapes import local_points, lowest_point

TAKEN = 0.05  # metres: an object whose bottom is this far above its support was taken off it
OFF_FOOTPRINT = 0.03  # metres beyond its support's footprint: held over the robot's base, not on the furniture
ROOM_CELL = 0.01  # metres: the grid a receptacle's top is judged on for room
REST_TOL = 0.02
SETTLE_STEPS = 20  # 1 s at 20 Hz
STILL_WINDOW = 6  # the last steps of the settle time, over which the object must be still
STILL_SPEED = 0.02  # m/s


def taken(world) -> list[str]:
    """Objects lifted off the furniture they started on: above its top, or off its footprint and off the
    floor (held over the base in the carry pose, which is lower than a tall cabinet's top)."""
    out = []
    for obj in world.spec.objects:
        rec = world.spec.receptacle(obj.on)
        actor = world.actor(obj.id)
        bottom = lowest_point(actor)
        x, y = (float(v) for v in actor.pose.sp.p[:2])
        x0, y0, x1, y1 = rec.footprint
        off = max(x0 - x, x - x1, y0 - y, y - y1) > OFF_FOOTPRINT
        if bottom > rec.top_height + TAKEN or (off and bottom > TAKEN):
            out.append(obj.id)
    return out


def score_grasp(world, result: SkillResult, target_id: str) -> SkillResult:
    """`result` as ground truth judges it: a success only if the target is off its surface."""
    lifted = taken(world)
    scored = {"target_taken": target_id in lifted, "taken": lifted}
    detail = {**result.detail, "scored": scored}
    if not result.success:
        return SkillResult(False, result.reason, detail)
    if target_id in lifted:
        return SkillResult(True, "", detail)
    return SkillResult(False, "wrong object" if lifted else "target not held (ground truth)", detail)


def rests_on(world, entity_id: str, receptacle_id: str, steps_run) -> dict:
    """Measure whether `entity_id` rests on `receptacle_id`: run `steps_run(n)` for the settle time and
    compare the object's pose before and after (simulator state only)."""
    actor = world.actor(entity_id)
    rec = world.spec.receptacle(receptacle_id)
    steps_run(SETTLE_STEPS - STILL_WINDOW)
    before = actor.pose.sp.p.copy()
    steps_run(STILL_WINDOW)
    after = actor.pose.sp
    bottom = lowest_point(actor)
    fx0, fy0, fx1, fy1 = rec.footprint
    inside = fx0 <= after.p[0] <= fx1 and fy0 <= after.p[1] <= fy1
    speed = float(np.linalg.norm(after.p - before)) / (STILL_WINDOW / world.base.control_freq)
    force = world.base.scene.get_pairwise_contact_forces(actor, world.actor(receptacle_id))
    touching = bool(np.linalg.norm(force.cpu().numpy()) > 1e-3)
    height_err = abs(bottom - rec.top_height)
    ok = inside and touching and height_err < REST_TOL and speed < STILL_SPEED
    return {"rests": ok, "inside_footprint": inside, "touching": touching, "height_error_m": round(height_err, 4),
            "settle_speed_mps": round(speed, 4), "final_position": [round(float(v), 4) for v in after.p]}


def score_place(world, result: SkillResult, target_id: str, receptacle_id: str, steps_run) -> SkillResult:
    """`result` as ground truth judges it: a success only if the target rests on the receptacle after a
    settle time (`steps_run(n)` steps the simulator). A placer that let go of the object (`released` in its
    detail) is judged the same way even when its own look afterwards did not confirm it: whether the task is
    done is the world's call, not the robot's belief ("believed" in the detail says when they disagree)."""
    released = bool(result.detail.get("released"))
    if not result.success and not released:
        return result
    check = rests_on(world, target_id, receptacle_id, steps_run)
    detail = {**result.detail, "scored": check, "believed": result.success}
    if check["rests"]:
        return SkillResult(True, "", detail)
    if not result.success:
        return SkillResult(False, result.reason, detail)
    return SkillResult(False, place_failure(world, target_id, receptacle_id), detail)


def place_failure(world, target_id: str, receptacle_id: str) -> str:
    """Why a placement the placer believed done is not the task done: "wrong object" where another object
    than the target came to lie on the receptacle (a look-alike carried), "wrong receptacle" where the
    target lies on another receptacle's top (the placement went to what a wrong image showed), else the
    target is just not resting on the receptacle."""
    if any(o.id != target_id and o.on != receptacle_id and rests_on_quick(world, o.id, receptacle_id)
           for o in world.spec.objects):
        return "wrong object"
    if any(r.id != receptacle_id and rests_on_quick(world, target_id, r.id) for r in world.spec.receptacles):
        return "wrong receptacle"
    return "target does not rest on the receptacle (ground truth)"


def rests_on_quick(world, entity_id: str, receptacle_id: str) -> bool:
    """Whether the entity lies on the receptacle's top inside its footprint now (no settle time)."""
    actor = world.actor(entity_id)
    rec = world.spec.receptacle(receptacle_id)
    p = actor.pose.sp.p
    x0, y0, x1, y1 = rec.footprint
    return x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and abs(lowest_point(actor) - rec.top_height) < 0.02


def footprint_xy(actor) -> np.ndarray:
    """World xy of the object's collision outline as it lies now (round shapes as circles)."""
    m = actor.pose.sp.to_transformation_matrix()
    return (local_points(actor, rings=True) @ m[:3, :3].T + m[:3, 3])[:, :2]


def free_radius(world, target_id: str, receptacle_id: str) -> float:
    """Radius (metres) of the largest disk on the receptacle's top that is clear of the other objects lying
    there now, inside the top, and centred where the generator would put an object (within reach of a free
    base spot, worlds/generator.py `reachable`). Ground truth: whether a task could be done at all."""
    from matplotlib.path import Path as Outline
    from scipy.ndimage import distance_transform_edt
    from scipy.spatial import ConvexHull

    from worlds.generator import reachable

    spec = world.spec
    rec = spec.receptacle(receptacle_id)
    x0, y0, x1, y1 = rec.surface
    lx, ly = np.meshgrid(np.arange(x0 + ROOM_CELL / 2, x1, ROOM_CELL), np.arange(y0 + ROOM_CELL / 2, y1, ROOM_CELL),
                         indexing="ij")
    c, s = math.cos(rec.yaw), math.sin(rec.yaw)
    cells = np.stack([rec.position[0] + c * lx - s * ly, rec.position[1] + s * lx + c * ly], axis=-1)
    free = np.ones(lx.shape, dtype=bool)
    for obj in spec.objects:
        if obj.id == target_id or not rests_on_quick(world, obj.id, receptacle_id):
            continue
        pts = footprint_xy(world.actor(obj.id))
        hull = pts[ConvexHull(pts).vertices]
        free &= ~Outline(hull).contains_points(cells.reshape(-1, 2), radius=1e-9).reshape(free.shape)
    dist = distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1] * ROOM_CELL - ROOM_CELL / 2
    room, others = spec.room(rec.room), list(spec.receptacles)
    for k in np.argsort(-dist, axis=None):  # the widest free cell first
        i, j = np.unravel_index(k, dist.shape)
        if dist[i, j] <= 0.0:
            break
        if reachable(rec, float(lx[i, j]), float(ly[i, j]), room, others):
            return float(dist[i, j])
    return 0.0


def has_room(world, target_id: str, receptacle_id: str) -> bool:
    """Whether the target's footprint could lie on the receptacle's top: a free disk of half its narrowest
    width (`free_radius`; what even the best turn of it needs). A task without is the task's fault (a
    washing machine's top holding a kettle has no room for a 27 cm plate), and the placer should say so."""
    from worlds import catalog

    obj = world.spec.object(target_id)
    need = catalog.OBJECT_CATEGORIES[obj.category].footprint_width * obj.scale / 2
    return free_radius(world, target_id, receptacle_id) >= need


MOVED = 0.05  # metres in the floor plane: an object this far from where the world put it was moved


def describe_outcome(world) -> dict:
    """What the episode did to the world, read from the simulator afterwards (ground truth after the fact):
    the account the report gives of an episode without target and receptacle ids, which nothing scores.

    `moved`: each object away from where the world put it (taken off its support, or shifted more than
    MOVED): its id, what it is, the receptacle it started on (`from`) and where it is now (`onto`: the
    receptacle whose top it lies on, "floor", or None: in the air, held). `held`: the moved object in the air
    (in the hand), or None. `summary`: one line saying so."""
    spec = world.spec
    lifted = set(taken(world))
    moved = []
    for obj in spec.objects:
        actor = world.actor(obj.id)
        x, y = (float(v) for v in actor.pose.sp.p[:2])
        shift = math.hypot(x - obj.position[0], y - obj.position[1])
        if obj.id not in lifted and shift < MOVED:
            continue
        onto = next((r.id for r in spec.receptacles if rests_on_quick(world, obj.id, r.id)), None)
        if onto is None and lowest_point(actor) < TAKEN:
            onto = "floor"
        moved.append({"object": obj.id, "what": " ".join(w for w in (obj.colour, obj.category) if w),
                      "from": obj.on, "onto": onto, "shift_m": round(shift, 3)})
    held = next((m["object"] for m in moved if m["onto"] is None), None)
    return {"held": held, "moved": moved, "summary": outcome_summary(moved)}


def outcome_summary(moved: list[dict]) -> str:
    """One line from `describe_outcome`'s `moved`: "obj_3 (red mug) carried from table_1 onto cabinet_2"."""
    lines = []
    for m in moved:
        name = f"{m['object']} ({m['what']})" if m.get("what") else m["object"]
        if m["onto"] is None:
            lines.append(f"{name} held, taken from {m['from']}")
        elif m["onto"] == m["from"]:
            lines.append(f"{name} moved on {m['from']}")
        else:
            lines.append(f"{name} carried from {m['from']} onto {m['onto']}")
    return "; ".join(lines) or "nothing moved"
