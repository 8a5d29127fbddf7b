"""Collision for hollow meshes (a bowl): convex pieces of the surface that leave the inside empty.

Why: a mesh's convex hull fills a bowl to its rim, so fingers meant to pinch its wall meet a solid lid.
Cut into SECTORS turns about the up axis and BANDS heights, each piece of the surface is a thin curved
slab, and its hull stays close to the wall (at 10 cm, a sixteenth of a turn's chord is 2 mm off the arc).
The pieces are written once per process to a file the simulator loads as one convex shape per object in it
(`o` groups), in the mesh file's own axes and units, so the visual's pose and scale place them too.
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from functools import cache
from pathlib import Path

import numpy as np

from plugins.files import atomic_write_text
from worlds import catalog

SECTORS = 16
BANDS = 4
SAMPLES = 20000  # points spread over the surface (its vertices alone leave long faces unsplit)
OVERLAP = 0.03  # radians (and a quarter of that in height fractions) each bucket reaches past its bounds
FLAT = 0.004  # fraction of the mesh's height a flat piece (the floor's slice) is thickened to


def pieces(asset: catalog.MeshAsset) -> list[np.ndarray]:
    """Point arrays, one per convex piece, in the file's axes and units: the surface's vertices and SAMPLES
    points spread over it, bucketed by sector and band, each bucket a little over its bounds so that
    neighbouring hulls meet."""
    import trimesh

    mesh = trimesh.load(str(catalog.mesh_path(asset)), force="mesh")
    up = "xyz".index(asset.up)
    a1, a2 = (a for a in range(3) if a != up)
    lo, hi = mesh.bounds
    centre = (lo + hi) / 2
    height = float(hi[up] - lo[up])
    sampled, _ = trimesh.sample.sample_surface(mesh, SAMPLES, seed=0)
    pts = np.concatenate([np.asarray(mesh.vertices), np.asarray(sampled)])
    turn = np.mod(np.arctan2(pts[:, a2] - centre[a2], pts[:, a1] - centre[a1]), 2 * math.pi)
    level = (pts[:, up] - lo[up]) / height
    step, over = 2 * math.pi / SECTORS, OVERLAP
    out = []
    for k in range(SECTORS):
        off = np.mod(turn - k * step + over, 2 * math.pi)  # 0 .. step + 2 over inside the sector
        in_sector = off <= step + 2 * over
        for b in range(BANDS):
            in_band = (level >= b / BANDS - over / 4) & (level <= (b + 1) / BANDS + over / 4)
            verts = pts[in_sector & in_band]
            if len(verts) >= 4:
                out.append(_solid(verts, FLAT * height))
    return out


def _solid(verts: np.ndarray, thickness: float) -> np.ndarray:
    """The vertices, thickened along their flattest direction when they lie in a plane (a hull needs volume)."""
    centred = verts - verts.mean(0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    if len(sv) < 3 or sv[-1] < thickness * math.sqrt(len(verts)) / 4:
        normal = vt[-1] if len(vt) == 3 else np.cross(vt[0], vt[1])
        verts = np.concatenate([verts - normal * thickness / 2, verts + normal * thickness / 2])
    return verts


@cache
def pieces_file(asset: catalog.MeshAsset) -> Path:
    """An .obj of the hulls of `pieces(asset)`, one `o` group each, in a per-user temporary folder (written
    whole, then renamed: a reader never sees half a file)."""
    import trimesh

    source = catalog.mesh_path(asset)
    recipe = f"{source}:{source.stat().st_size}:{SECTORS}:{BANDS}:{FLAT}:{SAMPLES}:{OVERLAP}"
    key = hashlib.sha1(recipe.encode()).hexdigest()[:12]
    folder = Path(tempfile.gettempdir()) / f"fetchcarry-hulls-{os.getuid()}"
    path = folder / f"{source.stem}-{key}.obj"
    if path.is_file():
        return path
    lines, offset = [], 0
    for i, verts in enumerate(pieces(asset)):
        hull = trimesh.convex.convex_hull(verts)
        lines.append(f"o piece{i}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in hull.vertices]
        lines += [f"f {a + 1 + offset} {b + 1 + offset} {c + 1 + offset}" for a, b, c in hull.faces]
        offset += len(hull.vertices)
    return atomic_write_text(path, "\n".join(lines) + "\n")
