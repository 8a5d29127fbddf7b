"""The Fetch URDF prepared for mplib, built once and cached on disk.

Why a prepared copy (measured pitfalls, /work/shared/NOTES.md): mplib 0.1.1 plans over every movable joint of
the URDF and loads collision meshes as given. ManiSkill's fetch.urdf has the base as three virtual joints
(x, y, yaw) and a prismatic torso, which must not be planned; continuous joints, which mplib's sampler
mishandles; and concave collision STLs. So the copy:
- freezes the base joints, the torso (at `robot.TORSO_UP`, or another height asked for: a low table's edge is
  pinched with the torso down) and the head joints as `fixed`; the planner's base pose is set from
  `base_link` before each plan instead;
- turns continuous joints into revolute ones with limits of +-pi (callers unwrap angles, see
  `robot.unwrap_like`);
- replaces each collision mesh with its convex hull (trimesh), written next to the URDF (relative paths,
  so the folder can be renamed into place);
- drops visuals (the planner never renders);
- copies ManiSkill's fetch.srdf (its disabled collision pairs), so mplib does not sample them for minutes.

Cache: `<cache_dir>/fetch-<key>/` where key hashes the source URDF, SRDF, meshes' sizes and
`PREPARATION_VERSION`; the folder is written under a temporary name and renamed into place (atomic), so a
crash or a second process never sees half a folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from plugins.files import cache_root
from skills.robot import TORSO_UP
from worlds.fetch_urdf import source_urdf

PREPARATION_VERSION = 2
FROZEN = {"root_x_axis_joint": 0.0, "root_y_axis_joint": 0.0, "root_z_rotation_joint": 0.0,
          "torso_lift_joint": TORSO_UP, "head_pan_joint": 0.0, "head_tilt_joint": 0.0}
URDF_NAME = "fetch_planning.urdf"


def frozen(torso: float = TORSO_UP) -> dict[str, float]:
    """The joints the planning URDF fixes, with the torso at `torso` metres."""
    return {**FROZEN, "torso_lift_joint": float(torso)}


def default_cache_dir() -> Path:
    return cache_root() / "mplib"


def cache_key(urdf: Path, torso: float = TORSO_UP) -> str:
    h = hashlib.sha256()
    h.update(f"v{PREPARATION_VERSION} {sorted(frozen(torso).items())}".encode())
    h.update(urdf.read_bytes())
    srdf = urdf.with_suffix(".srdf")
    if srdf.is_file():
        h.update(srdf.read_bytes())
    return h.hexdigest()[:16]


def prepared_urdf(cache_dir: str | Path | None = None, urdf: Path | None = None, torso: float = TORSO_UP) -> Path:
    """Path of the prepared URDF (its SRDF lies beside it) with the torso frozen at `torso`, building it if
    the cache lacks it."""
    urdf = urdf or source_urdf()
    root = Path(cache_dir) if cache_dir else default_cache_dir()
    final = root / f"fetch-{cache_key(urdf, torso)}"
    if (final / URDF_NAME).is_file():
        return final / URDF_NAME
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".fetch-", dir=root))
    try:
        _prepare(urdf, tmp, frozen(torso))
        try:
            os.rename(tmp, final)
        except OSError:  # another process won the race: its folder is as good as ours
            if not (final / URDF_NAME).is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final / URDF_NAME


def _prepare(urdf: Path, out: Path, fixed: dict[str, float]) -> None:
    import trimesh

    tree = ET.parse(urdf)
    robot = tree.getroot()
    meshes = out / "meshes"
    meshes.mkdir()
    for link in robot.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for k, coll in enumerate(link.findall("collision")):
            mesh = coll.find("geometry/mesh")
            if mesh is None:
                continue
            src = (urdf.parent / mesh.get("filename")).resolve()
            hull = trimesh.load(str(src), force="mesh").convex_hull
            scale = mesh.get("scale")
            if scale:
                hull.apply_scale([float(s) for s in scale.split()])
                del mesh.attrib["scale"]
            dst = meshes / f"{link.get('name')}_{k}.stl"
            hull.export(str(dst))
            # mplib (convex=True) opens `<file>.convex.stl` next to the named file: the hull serves as both.
            shutil.copyfile(dst, dst.with_name(dst.name + ".convex.stl"))
            mesh.set("filename", f"meshes/{dst.name}")
    for joint in robot.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        if name in fixed:
            value = fixed[name]
            if kind == "prismatic" and value:
                origin = joint.find("origin")
                axis = [float(v) for v in joint.find("axis").get("xyz").split()]
                xyz = [float(v) for v in origin.get("xyz").split()]
                origin.set("xyz", " ".join(f"{p + a * value:.6f}" for p, a in zip(xyz, axis, strict=True)))
            joint.set("type", "fixed")
        elif kind == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="10", velocity="1")
            limit.set("lower", "-3.14159")
            limit.set("upper", "3.14159")
    tree.write(out / URDF_NAME)
    srdf = urdf.with_suffix(".srdf")
    if srdf.is_file():
        shutil.copyfile(srdf, out / URDF_NAME.replace(".urdf", ".srdf"))
