"""One registered ManiSkill env that builds any WorldSpec and the `World` handle skills drive (its loader,
`WorldLoader`, lives in worlds/loader.py and is re-exported here).

Why one env for all worlds: the renderer (lavapipe here) costs seconds to start and shaders compile on first
use; a world switch is `env.reset(options={"reconfigure": True, "world": spec})`, which rebuilds only the
physics/render scene (about 0.3-0.6 s here) on the render device the env already holds.

The robot is ManiSkill's Fetch with a single head camera (`fetch_headcam`: the hand camera is dropped, since
only the head camera is used and each camera costs render time). CPU simulation only.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plugins.rotations import yaw_quat
from worlds.vulkan import ensure_vulkan_env

ensure_vulkan_env()

import numpy as np  # noqa: E402
import sapien  # noqa: E402
import torch  # noqa: E402
from mani_skill.agents.registration import register_agent  # noqa: E402
from mani_skill.agents.robots.fetch.fetch import Fetch  # noqa: E402
from mani_skill.envs.sapien_env import BaseEnv  # noqa: E402
from mani_skill.sensors.camera import CameraConfig  # noqa: E402
from mani_skill.utils.registration import register_env  # noqa: E402
from mani_skill.utils.structs.pose import Pose  # noqa: E402

from plugins.roles.worlds import WorldError  # noqa: E402
from plugins.types import Pose2D  # noqa: E402
from worlds import catalog, fetch_urdf, hulls, textures, visuals  # noqa: E402
from worlds.fetch import ARM_JOINTS, BASE_JOINTS, FINGER_TARGETS, TUCKED  # noqa: E402
from worlds.loader import CAMERA_SIZE, WORLD_ID, WorldLoader  # noqa: E402, F401 (re-exported)
from worlds.spec import Receptacle, WorldObject, WorldSpec  # noqa: E402

ENV_ID = "FetchCarryHome-v1"
AGENT_UID = "fetch_headcam"
HEAD_CAMERA = "fetch_head"
HEAD_FOV = 1.3  # radians, vertical; wide enough that a view shows several pieces of furniture
CEILING_HEIGHT = 2.4
# Household objects are mostly hollow (a mug, a bottle, a cereal box): their solid collision hulls at water's
# density would make a cereal box 3.6 kg. This puts them near their real weights (0.5 kg for that box).
OBJECT_DENSITY = 200.0  # kg per cubic metre
FINGER_FRICTION = 2.7
AMBIENT = 0.22  # plus the environment map's diffuse light (worlds.textures.environment_map)

# Fetch's standard "tucked" arm: folded beside the torso, out of the head camera's view.
TUCKED_ARM = {**dict(zip(ARM_JOINTS, TUCKED, strict=True)), "l_gripper_finger_joint": 0.04,
              "r_gripper_finger_joint": 0.04}


@register_agent()
class FetchHeadCam(Fetch):
    """ManiSkill's Fetch with only its head camera (CAMERA_SIZE square by default, FOV HEAD_FOV)."""

    uid = AGENT_UID
    # The finger pads' friction: PhysX averages two materials' coefficients, so ManiSkill's 2.0 against the
    # objects' 0.3 held with 1.15, and objects pinched by a rim pivoted between the fingers and fell on the way
    # (a jar by its wall, a plate by its rim).
    # FINGER_FRICTION against 0.3 holds with 1.5, about a rubber pad's on plastic or ceramic.
    urdf_config = {**Fetch.urdf_config, "_materials": {"gripper": {
        "static_friction": FINGER_FRICTION, "dynamic_friction": FINGER_FRICTION, "restitution": 0.0}}}

    @property
    def urdf_path(self):
        # the arm's roll joints unwrapped (worlds/fetch_urdf.py): PhysX wraps a continuous joint at 2*pi
        return str(fetch_urdf.sim_urdf())

    @property
    def _controller_configs(self):
        # The fingers may be aimed further past closed than ManiSkill's 1 cm (worlds/fetch.py
        # FINGER_TARGETS): aimed 1 cm past, ManiSkill's 1000 N/m drive squeezed an 8 mm wall with 14 N, and a
        # plate held by its rim pivoted down between the fingers. A stiffer drive held it but flicked a 1 cm
        # phone out from between the closing fingers; the drive is ManiSkill's, only the range is wider.
        configs = super()._controller_configs
        for mode in configs.values():
            if isinstance(mode, dict) and "gripper" in mode:
                mode["gripper"] = dataclasses.replace(mode["gripper"], lower=FINGER_TARGETS[0],
                                                      upper=FINGER_TARGETS[1])
        return configs

    @property
    def _sensor_configs(self):
        return [CameraConfig(uid=HEAD_CAMERA, pose=Pose.create_from_pq([0, 0, 0], [1, 0, 0, 0]),
                             width=CAMERA_SIZE, height=CAMERA_SIZE, fov=HEAD_FOV, near=0.05, far=30,
                             entity_uid="head_camera_link")]


def _colour(name: str, material: str, scale: float = 1.0, glow: float = 0.0) -> sapien.render.RenderMaterial:
    """Flat (untextured) material: accents and the ceiling. Surfaces take `textures.render_material`."""
    return textures.flat_material(name, material, scale, glow)


def _surface(name: str, material: str) -> sapien.render.RenderMaterial:
    """The textured material of a surface (`worlds.textures`): pattern of `material` tinted by colour `name`."""
    return textures.render_material(material, name)


def _placeholder_spec() -> WorldSpec:
    from worlds.generator import GeneratorParams, generate

    return generate(0, "w_placeholder", GeneratorParams(rooms=(1, 1), receptacles_per_room=(1, 1),
                                                        objects_per_receptacle=(1, 1)))


@register_env(ENV_ID, max_episode_steps=100_000)
class HomeEnv(BaseEnv):
    """A WorldSpec home with Fetch. Pass `world=<WorldSpec>` to gym.make, or in reset options together
    with `reconfigure=True` to switch worlds without restarting the renderer."""

    SUPPORTED_ROBOTS = [AGENT_UID]
    SUPPORTED_REWARD_MODES = ["none"]

    def __init__(self, *args, world: WorldSpec | None = None, robot_uids: str = AGENT_UID, **kwargs):
        self.world_spec = world or _placeholder_spec()
        self.entity_actors: dict[str, Any] = {}
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def _default_sensor_configs(self):
        return []

    @property
    def _default_human_render_camera_configs(self):
        return []

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())  # root at the origin: base joints are world x, y, yaw

    def _load_lighting(self, options: dict):
        # Less flat ambient than before: the environment map (`textures.environment_map`) adds image-based
        # light from a bright ceiling and pale walls, and is what glossy materials reflect.
        self.scene.set_ambient_light([AMBIENT] * 3)
        self.scene.add_directional_light([0.3, 0.6, -1.0], [1.0, 0.97, 0.9], shadow=False)
        self.scene.add_directional_light([-0.4, -0.3, -1.0], [0.35, 0.35, 0.4], shadow=False)
        for sub in self.scene.sub_scenes:
            sub.render_system.cubemap = textures.environment_map()

    def _load_scene(self, options: dict):
        if options.get("world") is not None:
            self.world_spec = options["world"]
        spec = self.world_spec
        self._build_ground(spec)
        for wall in spec.walls:
            self._build_wall(wall)
        self.entity_actors = {}
        # Translucent (glass) entities last: the minimal shader has no separate transparent pass, so glass
        # blends over whatever was drawn before it.
        for rec in sorted(spec.receptacles, key=lambda r: textures.is_translucent(r.material)):
            self.entity_actors[rec.id] = self._build_receptacle(rec)
        for obj in sorted(spec.objects, key=lambda o: textures.is_translucent(o.material)):
            self.entity_actors[obj.id] = self._build_object(obj)
        self.entity_actors = {e.id: self.entity_actors[e.id] for e in (*spec.receptacles, *spec.objects)}

    def _build_ground(self, spec: WorldSpec):
        builder = self.scene.create_actor_builder()
        builder.add_plane_collision(sapien.Pose(p=[0, 0, 0], q=[0.7071068, 0, -0.7071068, 0]))
        for room in spec.rooms:
            half = [(room.x1 - room.x0) / 2 + 0.05, (room.y1 - room.y0) / 2 + 0.05, 0.005]
            centre = [(room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, -0.005]
            builder._procedural_shapes.append(visuals.primitive(
                "box", half, centre, _surface(room.floor_colour, room.floor_material),
                visuals.tile_for(room.floor_material, small=False)))
        # A ceiling (visual only, lights cast no shadows) so upward views are not black sky.
        for room in spec.rooms:
            half = [(room.x1 - room.x0) / 2 + 0.1, (room.y1 - room.y0) / 2 + 0.1, 0.01]
            centre = [(room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2, CEILING_HEIGHT]
            builder.add_box_visual(sapien.Pose(centre), half, _colour("white", "plastic", 0.9, glow=0.45))
        builder.initial_pose = sapien.Pose()
        ground = builder.build_static(name="ground")
        # Fetch's wheels ignore a ground without this bit (as ManiSkill's own scenes set it).
        ground.set_collision_group_bit(group=2, bit_idx=30, bit=1)

    def _build_wall(self, wall):
        builder = self.scene.create_actor_builder()
        length = math.hypot(wall.x1 - wall.x0, wall.y1 - wall.y0) + wall.thickness
        along_x = wall.y0 == wall.y1
        half = [length / 2, wall.thickness / 2, wall.height / 2] if along_x else \
            [wall.thickness / 2, length / 2, wall.height / 2]
        centre = [(wall.x0 + wall.x1) / 2, (wall.y0 + wall.y1) / 2, wall.height / 2]
        builder.add_box_collision(sapien.Pose(centre), half)
        # Shapes placed in the world frame (actor at the origin): UVs are world coordinates, so the paint's
        # stipple lines up across walls.
        builder._procedural_shapes.append(visuals.primitive(
            "box", half, centre, _surface(wall.colour, textures.WALL_FINISH),
            visuals.tile_for(textures.WALL_FINISH, small=False)))
        builder.initial_pose = sapien.Pose()
        builder.build_static(name=wall.id)

    def _build_receptacle(self, rec: Receptacle):
        kind = catalog.RECEPTACLE_KINDS[rec.kind]
        w, d, h = rec.dims
        body = _surface(rec.colour, rec.material)
        accent = _colour(kind.accent, "plastic")
        tile = visuals.tile_for(rec.material, small=False)
        builder = self.scene.create_actor_builder()
        if kind.mesh is not None:
            pose, scale = _mesh_box_placement(kind.mesh, rec.dims)
            builder._procedural_shapes.append(visuals.mesh(kind.mesh, pose, scale, body, tile))
        for part in kind.parts:
            centre = [part.centre[0] * w, part.centre[1] * d, part.centre[2] * h]
            half = [max(part.half[0] * w, 0.005), max(part.half[1] * d, 0.005), max(part.half[2] * h, 0.005)]
            builder.add_box_collision(sapien.Pose(centre), half)
            if kind.mesh is None:
                builder._procedural_shapes.append(
                    visuals.primitive("box", half, centre, accent if part.accent else body, tile))
        builder.initial_pose = sapien.Pose([rec.position[0], rec.position[1], 0.0], yaw_quat(rec.yaw))
        return builder.build_static(name=rec.id)

    def _build_object(self, obj: WorldObject):
        cat = catalog.OBJECT_CATEGORIES[obj.category]
        s = obj.scale
        body = _surface(obj.colour, obj.material)
        accent = _colour("black" if obj.colour != "black" else "white", "plastic")
        tile = visuals.tile_for(obj.material, small=True)
        builder = self.scene.create_actor_builder()
        if cat.mesh is not None:
            pose, scale = _mesh_placement(cat.mesh, s)
            builder._procedural_shapes.append(visuals.mesh(cat.mesh, pose, scale, body, tile))
            if cat.mesh.parts or cat.mesh.hollow:
                path = hulls.pieces_file(cat.mesh) if cat.mesh.hollow else catalog.mesh_path(cat.mesh)
                builder.add_multiple_convex_collisions_from_file(str(path), pose, scale, density=OBJECT_DENSITY)
            else:
                builder.add_convex_collision_from_file(str(catalog.mesh_path(cat.mesh)), pose, scale,
                                                       density=OBJECT_DENSITY)
            if cat.mesh.seat:
                lo, hi = _placed_bounds(cat.mesh, s)
                half = [(hi[a] - lo[a]) * cat.mesh.seat / 2 for a in range(2)] + [0.005]
                builder.add_box_collision(sapien.Pose([(hi[0] + lo[0]) / 2, (hi[1] + lo[1]) / 2, 0.005]), half,
                                          density=OBJECT_DENSITY)
        for shape in cat.shapes:
            mat = accent if shape.accent else body
            centre = [c * s for c in shape.centre]
            quat = yaw_quat(shape.yaw)
            if shape.kind == "box":
                half = [v * s for v in shape.size]
                builder.add_box_collision(sapien.Pose(centre, quat), half, density=OBJECT_DENSITY)
            elif shape.kind == "cylinder":  # SAPIEN cylinders lie along x: stand them up
                pose = sapien.Pose(centre, [0.7071068, 0, -0.7071068, 0])
                builder.add_cylinder_collision(pose, shape.size[0] * s, shape.size[1] * s, density=OBJECT_DENSITY)
            elif shape.kind == "sphere":
                builder.add_sphere_collision(sapien.Pose(centre), shape.size[0] * s, density=OBJECT_DENSITY)
            else:  # capsule along x
                builder.add_capsule_collision(sapien.Pose(centre), shape.size[0] * s, shape.size[1] * s,
                                              density=OBJECT_DENSITY)
            builder._procedural_shapes.append(
                visuals.primitive(shape.kind, [v * s for v in shape.size], centre, mat, tile,
                                  quat if shape.kind == "box" else (1.0, 0.0, 0.0, 0.0)))
        if cat.seat:
            builder.add_box_collision(sapien.Pose([0.0, 0.0, 0.005 * s]), [cat.seat[0] * s, cat.seat[1] * s, 0.005 * s],
                                      density=OBJECT_DENSITY)
        builder.initial_pose = sapien.Pose(list(obj.position), yaw_quat(obj.yaw))
        return builder.build(name=obj.id)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        robot = self.agent.robot
        names = [j.name for j in robot.get_active_joints()]
        qpos = np.zeros(len(names), dtype=np.float32)
        x, y, yaw = self.world_spec.robot_start
        values = {**TUCKED_ARM, BASE_JOINTS[0]: x, BASE_JOINTS[1]: y, BASE_JOINTS[2]: yaw}
        for i, n in enumerate(names):
            qpos[i] = values.get(n, 0.0)
        robot.set_qpos(torch.from_numpy(qpos)[None])
        robot.set_qvel(torch.zeros((1, len(names))))
        self.agent.controller.reset()

    def evaluate(self):
        return {}

    def _get_obs_extra(self, info: dict):
        return {}


def _mesh_placement(mesh: catalog.MeshAsset, scale: float) -> tuple[sapien.Pose, list[float]]:
    """Pose and scale that stand the mesh z-up with its bottom centre at the actor origin, `height` tall."""
    lo, hi = catalog.mesh_bounds(mesh)
    up = "xyz".index(mesh.up)
    s = mesh.height * scale / (hi[up] - lo[up])
    c = [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
    if mesh.up == "y":  # rotate +90 deg about x: file (x, y, z) -> (x, -z, y)
        q = [0.7071068, 0.7071068, 0, 0]
        p = [-c[0] * s, c[2] * s, -lo[1] * s]
    else:
        q = [1, 0, 0, 0]
        p = [-c[0] * s, -c[1] * s, -lo[2] * s]
    return sapien.Pose(p, q), [s, s, s]


def _placed_bounds(mesh: catalog.MeshAsset, scale: float) -> tuple[list[float], list[float]]:
    """Bounds (lo, hi) of the mesh in the object frame once placed by `_mesh_placement`."""
    pose, s = _mesh_placement(mesh, scale)
    lo, hi = (np.array(v) for v in catalog.mesh_bounds(mesh))
    corners = np.array([[(lo, hi)[b >> k & 1][k] for k in range(3)] for b in range(8)]) * s
    placed = corners @ pose.to_transformation_matrix()[:3, :3].T + pose.p
    return placed.min(0).tolist(), placed.max(0).tolist()


def _mesh_box_placement(mesh: catalog.MeshAsset, dims) -> tuple[sapien.Pose, list[float]]:
    """Pose and per-axis scale that fit a furniture mesh into the box `dims` (width, depth, height) of the
    receptacle frame: up axis to z, longest horizontal side along x, bottom on the floor, centred."""
    lo, hi = (np.array(v) for v in catalog.mesh_bounds(mesh))
    corners = np.array([[(lo, hi)[b >> k & 1][k] for k in range(3)] for b in range(8)])
    rot = sapien.Pose(q=[0.7071068, 0.7071068, 0, 0]) if mesh.up == "y" else sapien.Pose()
    turned = corners @ rot.to_transformation_matrix()[:3, :3].T
    extent = turned.max(0) - turned.min(0)
    if extent[0] < extent[1]:  # longest horizontal side along the wall (local x)
        rot = sapien.Pose(q=[0.7071068, 0, 0, 0.7071068]) * rot
    r = rot.to_transformation_matrix()[:3, :3]
    local_axis = np.argmax(np.abs(r), axis=0)  # file axis f lands on local axis local_axis[f]
    scale = np.array([dims[local_axis[f]] / (hi[f] - lo[f]) for f in range(3)])
    placed = (corners * scale) @ r.T
    shift = -(placed.max(0) + placed.min(0)) / 2
    shift[2] = -placed[:, 2].min()
    return sapien.Pose(shift.tolist(), rot.q.tolist()), scale.tolist()


@dataclass(frozen=True)
class Surface:
    """Where things can be put on a receptacle: the top height and the usable rectangle's world corners."""

    top: float
    corners: tuple[tuple[float, float], ...]
    footprint: tuple[float, float, float, float]


class World:
    """A loaded world: what the explorer and the skills drive.

    - `env`: the ManiSkill env (gymnasium wrapper); `base` = `env.unwrapped` (a `HomeEnv`).
    - `spec`: the WorldSpec (ground truth: rooms, furniture, objects and their attributes).
    - `actor(entity_id)`: the ManiSkill Actor of an object or receptacle (`.pose`, `._objs[0]` is the
      sapien Entity).
    - `surface(receptacle_id)`: top height, usable rectangle and floor footprint.
    - `base_pose()` / `set_base_pose(Pose2D)`: read or teleport the robot base (virtual x, y, yaw joints).
    - `seg_ids`: entity id -> segmentation label used in the exploration files (0 = background).
    - `floorplan`: where the base can stand (worlds.floorplan.FloorPlan: `is_free(x, y)`, `reachable()`).
    - `head_camera()`: the ManiSkill Camera on Fetch's head; `set_joints({name: value})` teleports joints.
    """

    def __init__(self, env, spec: WorldSpec):
        self.env = env
        self.spec = spec
        self.base: HomeEnv = env.unwrapped
        self.seg_ids = spec.seg_ids()
        # Called after every simulator step a skill makes (e.g. a Recorder sampling frames).
        self.step_observers: list = []
        # Steps the simulator n times with the robot holding its last commands (arm, gripper and torso
        # targets, a kinematically attached object): set by the skills' Robot when one takes this world's
        # body (skills/robot.py `robot_for`), so the judge's settle time (`score_place`) steps the body the
        # way the skills left it without this package importing them.
        self.hold_step = None
        self._floorplan = None
        self._joint_index = {j.name: i for i, j in enumerate(self.base.agent.robot.get_active_joints())}

    @property
    def world_id(self) -> str:
        return self.spec.world_id

    @property
    def floorplan(self):
        """Occupancy grid of this world for the base (walls and furniture grown by the base radius)."""
        if self._floorplan is None:
            from worlds.floorplan import FloorPlan

            self._floorplan = FloorPlan(self.spec)
        return self._floorplan

    def actor(self, entity_id: str):
        try:
            return self.base.entity_actors[entity_id]
        except KeyError:
            raise WorldError(f"world {self.world_id}: no entity {entity_id!r}") from None

    def surface(self, receptacle_id: str) -> Surface:
        rec = self.spec.receptacle(receptacle_id)
        return Surface(rec.top_height, tuple(rec.surface_corners()), rec.footprint)

    def qpos(self) -> np.ndarray:
        return self.base.agent.robot.get_qpos()[0].cpu().numpy().copy()

    def set_joints(self, values: dict[str, float]) -> None:
        """Teleport named robot joints (no physics step): used for camera placement during exploration."""
        qpos = self.qpos()
        for name, v in values.items():
            qpos[self._joint_index[name]] = v
        robot = self.base.agent.robot
        robot.set_qpos(torch.from_numpy(qpos)[None])
        robot.set_qvel(torch.zeros_like(robot.get_qvel()))

    def base_pose(self) -> Pose2D:
        q = self.qpos()
        return Pose2D(*(float(q[self._joint_index[j]]) for j in BASE_JOINTS))

    def set_base_pose(self, pose: Pose2D) -> None:
        self.set_joints({BASE_JOINTS[0]: pose.x, BASE_JOINTS[1]: pose.y, BASE_JOINTS[2]: pose.yaw})

    def start_recording(self, out: str):
        """Start an overview video of what the skills do; the returned recorder's `close()` writes it."""
        from worlds.recording import Recorder

        return Recorder(self, Path(out))

    def score_grasp(self, result, target_id: str):
        """The grasp's SkillResult judged from ground truth (worlds/scoring.py)."""
        from worlds.scoring import score_grasp

        return score_grasp(self, result, target_id)

    def score_place(self, result, target_id: str, receptacle_id: str):
        """The placement's SkillResult judged from ground truth, after a settle time (worlds/scoring.py)."""
        from worlds.scoring import score_place

        def steps_run(n: int) -> None:
            if self.hold_step is None:
                raise RuntimeError(f"world {self.world_id}: no robot was driven here (skills/robot.py "
                                   "`robot_for` sets World.hold_step), so there is nothing to settle")
            self.hold_step(n)

        return score_place(self, result, target_id, receptacle_id, steps_run)

    def describe_outcome(self) -> dict:
        """What the episode did to this world so far, from the simulator (worlds/scoring.py)."""
        from worlds.scoring import describe_outcome

        return describe_outcome(self)

    def head_camera(self):
        """The ManiSkill Camera on Fetch's head."""
        return self.base._sensors[HEAD_CAMERA]

    def per_scene_labels(self) -> dict[int, str]:
        """Renderer segmentation id -> entity id (robot, walls and floor are absent: background)."""
        return {int(a.per_scene_id[0]): eid for eid, a in self.base.entity_actors.items()}
