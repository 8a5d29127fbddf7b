"""Render meshes with metric texture coordinates, so that a material's texture has the same scale everywhere.

SAPIEN's own primitives (`add_box_visual`, ...) and the shipped meshes carry UVs that stretch one texture
over each face (a 1.6 m counter and a 7 cm toy block would show the same number of wood rings), and some
meshes have none. Here every visual is a triangle mesh built with numpy/trimesh in the actor's frame, with
box-projected UVs: each triangle takes the two coordinates across its dominant normal axis, in metres divided
by the material's tile size (`textures.TILE_METRES`; objects use `OBJECT_TILE_FACTOR` of it, so a small
object still shows a few periods of its pattern). Geometry is cached per (shape, size, pose, tile) and per
mesh file; only the `RenderShapeTriangleMesh` wrappers are made per build (attached through ManiSkill's
`ActorBuilder._procedural_shapes`, the hook its builder provides for ready-made render shapes).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from plugins.rotations import quat_to_matrix
from worlds import catalog

OBJECT_TILE_FACTOR = 0.5

Arrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # vertices, triangles, normals, uvs


def _key(values) -> tuple[float, ...]:
    return tuple(round(float(v), 6) for v in values)


def _finish(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, tile: float) -> Arrays:
    """Unshare vertices per triangle and give each triangle the box projection of its dominant axis."""
    v = vertices[faces].reshape(-1, 3)
    n = normals[faces].reshape(-1, 3)
    e1 = vertices[faces[:, 1]] - vertices[faces[:, 0]]
    e2 = vertices[faces[:, 2]] - vertices[faces[:, 0]]
    axis = np.repeat(np.abs(np.cross(e1, e2)).argmax(1), 3)
    uv = np.where((axis == 2)[:, None], v[:, [0, 1]], np.where((axis == 1)[:, None], v[:, [0, 2]], v[:, [1, 2]]))
    out = (np.ascontiguousarray(v, dtype=np.float32), np.arange(len(v), dtype=np.uint32).reshape(-1, 3),
           np.ascontiguousarray(n, dtype=np.float32), np.ascontiguousarray(uv / tile, dtype=np.float32))
    for a in out:
        a.flags.writeable = False
    return out


def _transform(mesh, matrix: np.ndarray, smooth: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import trimesh

    moved = trimesh.Trimesh(mesh.vertices @ matrix[:3, :3].T + matrix[:3, 3], mesh.faces, process=False)
    if np.linalg.det(matrix[:3, :3]) < 0:
        moved.invert()
    normals = moved.vertex_normals if smooth else None
    if not smooth:  # flat faces (boxes): per-triangle normals, expanded by the caller's face indexing
        return _flat(moved)
    return np.asarray(moved.vertices), np.asarray(moved.faces), np.asarray(normals)


def _flat(mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    faces = np.asarray(mesh.faces)
    v = np.asarray(mesh.vertices)[faces].reshape(-1, 3)
    n = np.repeat(np.asarray(mesh.face_normals), 3, axis=0)
    return v, np.arange(len(v)).reshape(-1, 3), n


def _pose_matrix(p, q) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(q)
    m[:3, 3] = p
    return m


@cache
def _primitive(kind: str, size: tuple[float, ...], centre: tuple[float, ...], quat: tuple[float, ...],
               tile: float) -> Arrays:
    import trimesh

    if kind == "box":
        mesh, smooth = trimesh.creation.box(extents=[2 * s for s in size]), False
    elif kind == "cylinder":  # axis z, size = (radius, half height)
        mesh, smooth = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=28), True
    elif kind == "sphere":
        mesh, smooth = trimesh.creation.icosphere(subdivisions=3, radius=size[0]), True
    elif kind == "capsule":  # axis x, size = (radius, half length)
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[24, 12])
        mesh.apply_transform(_pose_matrix((0, 0, 0), (0.7071068, 0, 0.7071068, 0)))  # its z axis to x
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        smooth = True
    else:
        raise ValueError(f"unknown primitive {kind!r}")
    if kind == "cylinder":  # split caps from the side so the rims stay sharp
        mesh = mesh.copy()
        mesh.merge_vertices()
        side = np.abs(mesh.face_normals[:, 2]) < 0.5
        parts = [mesh.submesh([np.nonzero(side)[0]], append=True), mesh.submesh([np.nonzero(~side)[0]],
                                                                                 append=True)]
        chunks = [_transform(parts[0], _pose_matrix(centre, quat), True),
                  _transform(parts[1], _pose_matrix(centre, quat), False)]
        offset, vs, fs, ns = 0, [], [], []
        for v, f, n in chunks:
            vs.append(v)
            fs.append(f + offset)
            ns.append(n)
            offset += len(v)
        return _finish(np.concatenate(vs), np.concatenate(fs), np.concatenate(ns), tile)
    return _finish(*_transform(mesh, _pose_matrix(centre, quat), smooth), tile)


@cache
def _mesh_file(asset: catalog.MeshAsset):
    """The file's geometry as one trimesh (all parts, in the file's units and axes), read once."""
    import trimesh

    scene = trimesh.load(str(catalog.mesh_path(asset)), force="scene")
    mesh = scene.to_geometry() if hasattr(scene, "to_geometry") else scene.dump(concatenate=True)
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)


@cache
def _mesh(asset: catalog.MeshAsset, p: tuple[float, ...], q: tuple[float, ...], scale: tuple[float, ...],
          tile: float) -> Arrays:
    m = _pose_matrix(p, q)
    m[:3, :3] = m[:3, :3] @ np.diag(scale)
    return _finish(*_transform(_mesh_file(asset), m, True), tile)


def _shape(arrays: Arrays, material):
    import sapien

    v, f, n, uv = arrays
    return sapien.render.RenderShapeTriangleMesh(v, f, n, uv, material)


def tile_for(material: str, small: bool) -> float:
    from worlds.textures import TILE_METRES

    return TILE_METRES[material] * (OBJECT_TILE_FACTOR if small else 1.0)


def primitive(kind: str, size, centre, material, tile: float, quat=(1.0, 0.0, 0.0, 0.0)):
    """A render shape for a box (size = half extents), cylinder (radius, half height; axis z), sphere
    (radius) or capsule (radius, half length; axis x) centred at `centre` of the actor frame."""
    return _shape(_primitive(kind, _key(size), _key(centre), _key(quat), round(tile, 6)), material)


def mesh(asset: catalog.MeshAsset, pose, scale, material, tile: float):
    """A render shape for a mesh file placed by `pose` (a sapien.Pose) and per-axis `scale`."""
    return _shape(_mesh(asset, _key(pose.p), _key(pose.q), _key(scale), round(tile, 6)), material)
