"""An object's collision shapes as points, read from the simulator: its corners in its own frame, its bounds,
its lowest point as it lies now. Shared by the world's judge (worlds/scoring.py: does it rest on the top, was
it taken) and by the skills that plan around what they hold (skills/approach.py, skills/motion.py).
"""

from __future__ import annotations

import math

import numpy as np
import sapien


def local_extents(actor) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo, hi) of an object's collision shapes in its own frame, read from the simulator."""
    pts = local_points(actor)
    return pts.min(0), pts.max(0)


def lowest_point(actor) -> float:
    """World z of the object's lowest collision point as it lies now (upright, toppled or rolled). Round
    shapes exactly, not by their bounding boxes: a ball that had rolled on the top it rests on had a box
    corner 2.4 cm below it, and the judge took it for not resting there."""
    body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    m = actor.pose.sp.to_transformation_matrix()
    lows = []
    for shape in body.get_collision_shapes():
        world = m @ shape.get_local_pose().to_transformation_matrix()
        if isinstance(shape, sapien.physx.PhysxCollisionShapeBox):
            lows.append(lowest_z("points", world, points=_box_corners(shape.get_half_size())))
        elif isinstance(shape, sapien.physx.PhysxCollisionShapeSphere):
            lows.append(lowest_z("sphere", world, shape.get_radius()))
        elif isinstance(shape, sapien.physx.PhysxCollisionShapeCapsule | sapien.physx.PhysxCollisionShapeCylinder):
            kind = "capsule" if isinstance(shape, sapien.physx.PhysxCollisionShapeCapsule) else "cylinder"
            lows.append(lowest_z(kind, world, shape.get_radius(), shape.get_half_length()))
        else:  # convex mesh
            lows.append(lowest_z("points", world,
                                 points=np.asarray(shape.get_vertices()) * np.asarray(shape.get_scale())))
    return float(min(lows))


def lowest_z(kind: str, world: np.ndarray, radius: float = 0.0, half_length: float = 0.0,
             points: np.ndarray | None = None) -> float:
    """World z of the lowest point of one collision shape whose frame is the 4x4 `world`: "points" (box
    corners, mesh vertices, given in the shape's frame), "sphere", or "capsule" / "cylinder" (axis x, PhysX's
    convention) of `radius` and `half_length`."""
    centre_z = float(world[2, 3])
    if kind == "points":
        return float((np.asarray(points) @ world[:3, :3].T)[:, 2].min() + centre_z)
    axis_z = abs(float(world[2, 0]))  # the axis's vertical component: the end that dips lowest
    if kind == "sphere":
        return centre_z - radius
    if kind == "capsule":
        return centre_z - half_length * axis_z - radius
    if kind == "cylinder":  # an end disk's rim: its lowest point lies sqrt(1 - axis_z^2) of the radius down
        return centre_z - half_length * axis_z - radius * math.sqrt(max(0.0, 1.0 - axis_z * axis_z))
    raise ValueError(f"unknown shape kind {kind!r}")


def _box_corners(half) -> np.ndarray:
    return np.array([[sx * half[0], sy * half[1], sz * half[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


_A = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
_RING = np.stack([np.zeros_like(_A), np.cos(_A), np.sin(_A)], axis=1)  # a unit circle around the x axis


def local_points(actor, rings: bool = False) -> np.ndarray:
    """Corner points of the object's collision shapes (box corners, mesh vertices) in its own frame; round
    shapes by their bounding boxes, or with `rings` by circles of their radius (a sphere's in three planes; a
    cylinder's and a capsule's axis is x), where a box would take a quarter more room than they do."""
    body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    pts = []
    for shape in body.get_collision_shapes():
        lp = shape.get_local_pose()
        m = lp.to_transformation_matrix()
        if isinstance(shape, sapien.physx.PhysxCollisionShapeBox):
            corners = _box_corners(shape.get_half_size())
        elif isinstance(shape, sapien.physx.PhysxCollisionShapeSphere | sapien.physx.PhysxCollisionShapeCylinder
                        | sapien.physx.PhysxCollisionShapeCapsule):
            r = shape.get_radius()
            hl = 0.0 if isinstance(shape, sapien.physx.PhysxCollisionShapeSphere) else shape.get_half_length()
            cap = 0.0 if isinstance(shape, sapien.physx.PhysxCollisionShapeCylinder) else r  # round ends
            if not rings:
                corners = np.array([[sx * (hl + cap), sy * r, sz * r]
                                    for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            else:
                ring = _RING * r
                if cap:  # a sphere at each end of the axis (one, for a sphere)
                    ring = np.concatenate([ring, ring[:, [1, 0, 2]], ring[:, [1, 2, 0]]])
                corners = np.concatenate([ring + [hl, 0.0, 0.0], ring - [hl, 0.0, 0.0]])
        else:  # convex mesh
            corners = np.asarray(shape.get_vertices()) * np.asarray(shape.get_scale())
        pts.append(corners @ m[:3, :3].T + m[:3, 3])
    return np.concatenate(pts)
