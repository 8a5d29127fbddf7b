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
    """World z of the object's lowest collision point as it lies now (upright or toppled)."""
    pose = actor.pose.sp
    m = pose.to_transformation_matrix()
    return float((local_points(actor) @ m[:3, :3].T + m[:3, 3])[:, 2].min())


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
            h = shape.get_half_size()
            corners = np.array([[sx * h[0], sy * h[1], sz * h[2]]
                                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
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
