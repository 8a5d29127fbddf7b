"""Base navigation: A* on the robot map's floor grid, then velocity control of Fetch's base along the path.

Why a grid planner over the map (not the simulator): the map's floor grid (plugins/roles/mapping.py, built
by the episode's mapper from what the robot saw) is already grown by the base radius, so a path through free
cells keeps the base off what the robot saw standing there. The simulator then executes the path with the
base's velocity controller (forward speed + yaw rate), which is where a real robot would lose accuracy; the
final error is measured from the simulator's base joints and reported.

`drive(world, goal)` is the shared function: the navigators call it for the image pose, and the grasper and
placer call it for their stand-off pose in front of the furniture (see `skills/approach.py`).
"""

from __future__ import annotations

import heapq
import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from plugins.roles.mapping import CELL, FloorGrid, map_of
from plugins.rotations import wrap_angle
from plugins.types import Pose2D, SkillResult
from skills.robot import Robot, robot_for
from worlds.floorplan import BASE_RADIUS

SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class DriveParams:
    """Velocity-control knobs. Speeds are kept gentle because the gripper may hold an object by friction."""

    max_speed: float = 0.8  # m/s
    max_turn: float = 1.6  # rad/s
    accel: float = 1.2  # m/s^2 ramp, so a held object is not jerked out of the fingers
    # rad/s^2 ramp of the turn rate, for the same reason: a turn started at full rate in one 50 ms control
    # step swung the carried hand, half a metre out, at some 15 m/s^2 (jars and plates held by the rim were
    # lost on the way in 6 of 65 carries on the rim benchmark)
    turn_accel: float = 4.0
    pos_tol: float = 0.03  # metres at the goal
    yaw_tol: float = 0.03  # radians at the goal
    waypoint_tol: float = 0.12  # metres: when an intermediate waypoint counts as passed
    max_steps: int = 3000
    clearance_weight: float = 2.0  # A* cost per cell for hugging obstacles (keeps paths mid-corridor)

    @classmethod
    def from_dict(cls, data: dict) -> DriveParams:
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})


# rad/s at most while an object hangs from a pinch on its edge or by a wall (DriveParams.max_turn: 1.6); at 0.8 a book
# pinched off its edge's middle slid 3 cm in the pads on a turn and was lost
HANGING_TURN = 0.5
HANGING_TURN_ACCEL = 1.0  # rad/s^2 ramp then (DriveParams.turn_accel: 4.0): half a metre out, 0.5 m/s^2
STUCK_STEPS = 25  # control steps a turn may make no progress before it goes the other way round
TIGHT_RADIUS = 0.30  # metres the grid is grown by where the default one has no path (Fetch's base: 0.28)


class GridPlanner:
    """A* over `FloorGrid.free` (8-connected), with a small cost for cells near obstacles, and
    line-of-sight shortcutting of the cell path into a few straight segments."""

    def __init__(self, plan: FloorGrid, clearance_weight: float = 2.0):
        self.plan = plan
        self.free = plan.free
        dist = ndimage.distance_transform_edt(self.free) * CELL  # metres to the nearest blocked cell
        self.penalty = clearance_weight * np.clip(0.3 - dist, 0.0, None) / 0.3

    def nearest_free(self, x: float, y: float) -> tuple[int, int] | None:
        idx = np.argwhere(self.free)
        if len(idx) == 0:
            return None
        i, j = self.plan.cell(x, y)
        k = int(np.argmin((idx[:, 0] - i) ** 2 + (idx[:, 1] - j) ** 2))
        return int(idx[k, 0]), int(idx[k, 1])

    def centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        return float(self.plan.cx[cell[1]]), float(self.plan.cy[cell[0]])

    def astar(self, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
        ny, nx = self.free.shape
        g = {start: 0.0}
        came: dict[tuple[int, int], tuple[int, int]] = {}
        heap = [(0.0, start)]
        closed = set()
        steps = ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
                 (1, 1, SQRT2), (1, -1, SQRT2), (-1, 1, SQRT2), (-1, -1, SQRT2))
        gi, gj = goal
        while heap:
            _, cur = heapq.heappop(heap)
            if cur == goal:
                path = [cur]
                while cur in came:
                    cur = came[cur]
                    path.append(cur)
                return path[::-1]
            if cur in closed:
                continue
            closed.add(cur)
            i, j = cur
            for di, dj, c in steps:
                a, b = i + di, j + dj
                if not (0 <= a < ny and 0 <= b < nx) or not self.free[a, b]:
                    continue
                if di and dj and not (self.free[i, b] and self.free[a, j]):
                    continue  # no corner cutting
                cost = g[cur] + c + self.penalty[a, b]
                if cost < g.get((a, b), math.inf):
                    g[(a, b)] = cost
                    came[(a, b)] = cur
                    heapq.heappush(heap, (cost + math.hypot(a - gi, b - gj), (a, b)))
        return None

    def line_free(self, a: tuple[int, int], b: tuple[int, int]) -> bool:
        n = int(max(abs(a[0] - b[0]), abs(a[1] - b[1])) * 2) + 1
        for t in np.linspace(0.0, 1.0, n + 1):
            i = int(round(a[0] + (b[0] - a[0]) * t))
            j = int(round(a[1] + (b[1] - a[1]) * t))
            if not self.free[i, j]:
                return False
        return True

    def shortcut(self, cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
        out = [cells[0]]
        k = 0
        while k < len(cells) - 1:
            far = len(cells) - 1
            while far > k + 1 and not self.line_free(cells[k], cells[far]):
                far -= 1
            out.append(cells[far])
            k = far
        return out

    def plan_path(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]] | None:
        """World-frame waypoints from `start` to `goal` (both included). Start or goal off the free grid
        (the base parked close to furniture for a grasp) are joined to their nearest free cell."""
        s = self.nearest_free(*start)
        e = self.nearest_free(*goal)
        if s is None or e is None:
            return None
        cells = self.astar(s, e)
        if cells is None:
            return None
        pts = [self.centre(c) for c in self.shortcut(cells)]
        return [start, *pts[1:-1], goal] if len(pts) > 1 else [start, goal]


def route(plans: list[FloorGrid], start: tuple[float, float], goal: tuple[float, float],
          clearance_weight: float = 2.0) -> tuple[list[tuple[float, float]] | None, FloorGrid]:
    """The path on the first of `plans` that has one, and that plan (the last one when none has). The
    default grid's margin is for turning in place anywhere; it closes a gap between two beds that the base
    fits through, which a grid grown by less (TIGHT_RADIUS) leaves open."""
    path = None
    for plan in plans:
        path = GridPlanner(plan, clearance_weight).plan_path(start, goal)
        if path is not None:
            return path, plan
    return path, plans[-1]


def path_cells_free(plan: FloorGrid, path: list[tuple[float, float]], skip_ends: float = 0.0) -> bool:
    """True if every point sampled along the path lies on a free cell (optionally ignoring `skip_ends`
    metres at both ends, where the base may stand closer to furniture than the grid's margin)."""
    total = sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))
    walked = 0.0
    for a, b in zip(path, path[1:], strict=False):
        n = max(1, int(math.dist(a, b) / (CELL / 2)))
        for t in np.linspace(0.0, 1.0, n + 1):
            d = walked + t * math.dist(a, b)
            if d < skip_ends or d > total - skip_ends:
                continue
            if not plan.is_free(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t):
                return False
        walked += math.dist(a, b)
    return True


class BaseDriver:
    """Executes a list of waypoints with the base's forward-velocity controller: turn towards the next
    point, drive with heading correction, turn to the final yaw. Reverses instead of turning round when the
    next point is behind (backing away from furniture after a grasp, without sweeping the arm)."""

    def __init__(self, robot: Robot, params: DriveParams):
        self.robot = robot
        held = robot.cache.get("held_geometry", {})
        if held.get("edge") or held.get("off_centre"):
            # an object hanging from a pinch on its edge (a book) or held by one wall (a jar, a tray by its rim)
            # is kept from turning about the pinch by the pads' friction alone: its swing as the base turns
            # levered it out (2 of 17 books lost on the way; jars 3 of 10 carries in the protocol's draw 0)
            params = replace(params, max_turn=min(params.max_turn, HANGING_TURN),
                             turn_accel=min(params.turn_accel, HANGING_TURN_ACCEL))
        self.p = params
        self.v = 0.0
        self.w = 0.0

    def _cmd(self, v: float, w: float) -> None:
        dv = self.p.accel / self.robot.control_freq
        dw = self.p.turn_accel / self.robot.control_freq
        self.v = float(np.clip(v, self.v - dv, self.v + dv))
        self.w = float(np.clip(w, self.w - dw, self.w + dw))
        self.robot.step(base=(self.v, self.w))

    def turn_to(self, yaw: float, budget: int) -> int:
        # The yaw joint is continuous (unbounded): fix the absolute target once, so a half turn does not
        # dither between +pi and -pi.
        target = self.robot.base_pose().yaw + wrap_angle(yaw - self.robot.base_pose().yaw)
        used, other_way = 0, False
        best, best_at = math.inf, 0
        while used < budget:
            err = target - self.robot.base_pose().yaw
            if abs(err) < self.p.yaw_tol:
                break
            if abs(err) < best - 0.02:
                best, best_at = abs(err), used
            elif used - best_at > STUCK_STEPS and not other_way:
                # blocked (the arm against a wall or a shelf): the other way round sweeps the other side
                target -= math.copysign(2 * math.pi, err)
                other_way, best, best_at = True, math.inf, used
                continue
            w = float(np.clip(2.5 * err, -self.p.max_turn, self.p.max_turn))
            if abs(w) < 0.15:
                w = math.copysign(0.15, err)
            self._cmd(0.0, w)
            used += 1
        return used

    def go_to(self, x: float, y: float, final: bool, budget: int, allow_reverse: bool) -> int:
        used = 0
        pose = self.robot.base_pose()
        heading = math.atan2(y - pose.y, x - pose.x)
        reverse = allow_reverse and abs(wrap_angle(heading - pose.yaw)) > math.pi / 2
        if math.hypot(x - pose.x, y - pose.y) > self.p.pos_tol:
            used += self.turn_to(wrap_angle(heading + (math.pi if reverse else 0.0)), budget)
        tol = self.p.pos_tol if final else self.p.waypoint_tol
        while used < budget:
            pose = self.robot.base_pose()
            dx, dy = x - pose.x, y - pose.y
            dist = math.hypot(dx, dy)
            if dist < tol:
                break
            heading = math.atan2(dy, dx)
            sign = -1.0 if reverse else 1.0
            err = wrap_angle(heading + (math.pi if reverse else 0.0) - pose.yaw)
            along = dist * math.cos(err)
            if (along < 0 and dist < 0.1) or (final and dist < 0.08 and abs(err) > 0.5):
                break  # overshot, or beside the point: a base that cannot move sideways would circle it
            speed = min(self.p.max_speed, 1.5 * dist if final else self.p.max_speed, 1.0 * dist + 0.15)
            if abs(err) > 0.6:  # far off heading: turn on the spot first
                speed = 0.0
            w = float(np.clip(3.0 * err, -self.p.max_turn, self.p.max_turn))
            self._cmd(sign * speed, w)
            used += 1
        return used

    def back_out(self, free, max_distance: float = 0.6, speed: float = 0.3) -> float:
        """Reverse in a straight line until `free(pose)` holds (plus a few centimetres) or `max_distance`
        (a negative `speed` drives forward instead)."""
        start = self.robot.base_pose()
        extra = None
        for _ in range(int(max_distance / abs(speed) * self.robot.control_freq) + 40):  # bounded if blocked
            pose = self.robot.base_pose()
            gone = math.hypot(pose.x - start.x, pose.y - start.y)
            if gone >= max_distance or (extra is not None and gone >= extra):
                break
            if extra is None and free(pose):
                extra = gone + 0.05
            self._cmd(-speed, 0.0)
        self.stop()
        pose = self.robot.base_pose()
        return math.hypot(pose.x - start.x, pose.y - start.y)

    def stop(self) -> int:
        used = 0
        while (abs(self.v) > 1e-3 or abs(self.w) > 1e-3) and used < 20:
            self._cmd(0.0, 0.0)
            used += 1
        self.v = self.w = 0.0
        return used + self.robot.settle_base()

    def follow(self, path: list[tuple[float, float]], yaw: float) -> int:
        # A budget in proportion to the path (generous: ~6x the time at full speed, plus turns), so a base
        # that is blocked gives up in seconds instead of spending max_steps.
        length = sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False))
        budget = min(self.p.max_steps, int(200 + 6 * length / self.p.max_speed * self.robot.control_freq))
        used = 0
        for k, (x, y) in enumerate(path[1:], start=1):
            final = k == len(path) - 1
            used += self.go_to(x, y, final, budget - used, allow_reverse=(k == 1 or final))
        used += self.stop()
        used += self.turn_to(yaw, max(budget - used, 60))
        used += self.stop()
        return used


def back_straight(robot: Robot, distance: float, speed: float = 0.1) -> float:
    """Reverse the base `distance` metres straight back, slowly (the driver's ramps; bounded if blocked), away
    from the furniture the arm is working at (a negative `speed`: that far straight ahead, towards it).
    Returns the metres moved."""
    return BaseDriver(robot, DriveParams()).back_out(lambda _: False, distance, speed)


def back_while(robot: Robot, blocked: Callable[[], bool], most: float, speed: float = 0.1) -> float:
    """Reverse the base straight back, slowly, while `blocked()` holds (and a few centimetres more), at most
    `most` metres. Returns the metres moved."""
    return BaseDriver(robot, DriveParams()).back_out(lambda _: not blocked(), most, speed)


def drive(world, goal: Pose2D, params: DriveParams | None = None, plan: FloorGrid | None = None,
          navigator: str = "planar") -> SkillResult:
    """Plan on the floor plan and drive the base to `goal` by velocity control. The detail records the
    path, env steps, planning and wall time, and the final error from the simulator's base joints."""
    params = params or DriveParams()
    t0 = time.perf_counter()
    robot = robot_for(world)
    start = robot.base_pose()
    plans = [plan] if plan is not None else [floor_plan(world), floor_plan(world, TIGHT_RADIUS)]
    path, plan = route(plans, (start.x, start.y), (goal.x, goal.y), params.clearance_weight)
    detail: dict = {"navigator": navigator, "plan_s": round(time.perf_counter() - t0, 4)}
    if path is None:
        return SkillResult(False, "no path on the occupancy grid", detail)
    steps0 = robot.steps
    driver = BaseDriver(robot, params)
    if not plan.is_free(start.x, start.y):
        # Parked at furniture (after a grasp or place): back straight out onto the free grid before turning,
        # so the arm does not sweep over the furniture.
        backed = driver.back_out(lambda p: plan.is_free(p.x, p.y))
        detail["backed_out_m"] = round(backed, 3)
        start = robot.base_pose()
        path = GridPlanner(plan, params.clearance_weight).plan_path((start.x, start.y), (goal.x, goal.y)) or path
    if plan is not plans[0]:
        detail["tight_grid"] = True
    driver.follow(path, goal.yaw)
    end = robot.base_pose()
    err = math.hypot(end.x - goal.x, end.y - goal.y)
    yaw_err = abs(wrap_angle(end.yaw - goal.yaw))
    if err > 3 * params.pos_tol or yaw_err > 3 * params.yaw_tol:
        # stopped short (caught on a corner, the path's step budget spent): once more from where it stands
        # (a few carries in a hundred end 0.10-0.13 m off; a second plan from there reaches the goal)
        again = GridPlanner(plan, params.clearance_weight).plan_path((end.x, end.y), (goal.x, goal.y))
        if again is not None:
            detail["stopped_short"] = [round(err, 3), round(yaw_err, 3)]
            driver.follow(again, goal.yaw)
            end = robot.base_pose()
            err = math.hypot(end.x - goal.x, end.y - goal.y)
            yaw_err = abs(wrap_angle(end.yaw - goal.yaw))
    detail.update(path=[[round(x, 3), round(y, 3)] for x, y in path],
                  path_length=round(sum(math.dist(a, b) for a, b in zip(path, path[1:], strict=False)), 3),
                  env_steps=robot.steps - steps0, wall_s=round(time.perf_counter() - t0, 4),
                  final_error_m=round(err, 4), final_yaw_error=round(yaw_err, 4),
                  final_pose=[round(end.x, 4), round(end.y, 4), round(end.yaw, 4)])
    ok = err <= 3 * params.pos_tol and yaw_err <= 3 * params.yaw_tol
    return SkillResult(ok, "" if ok else f"base stopped {err:.3f} m / {yaw_err:.3f} rad from the goal", detail)


def floor_plan(world, radius: float | None = None) -> FloorGrid:
    """Where the base fits on the robot's map (grown by `radius`, default the base radius with a turning
    margin); the map keeps one grid per radius."""
    return map_of(world).floor_plan(BASE_RADIUS if radius is None else radius)


@dataclass(frozen=True)
class PoseNoise:
    """A localisation error drawn for each navigation, to measure what it costs (`planar`'s config
    `pose_noise`, `pose_noise_yaw`, `pose_noise_seed`; all zero by default: the simulator's base pose).

    Model: each drive to an image pose ends on the goal, and there the robot's estimate of its pose is off by
    an error, x and y each normal with `pose_noise` metres of spread, the heading with `pose_noise_yaw`
    radians (about the robot); it holds until the next navigation (the grasper's and placer's short
    approaches move on the wrong estimate), as after a relocalisation against a map. The robot's own
    readings agree with one another (skills/robot.py `belief`): what it mapped before and the selected
    images' poses do not. The error is drawn from the goal and the seed, so an episode meets the same error
    every time it is run. Oracle skills read true poses and mix the two frames: measure the default skills."""

    xy: float = 0.0  # metres
    yaw: float = 0.0  # radians
    seed: int = 0

    @classmethod
    def from_dict(cls, data: dict) -> PoseNoise:
        try:
            noise = cls(float(data.get("pose_noise", 0.0)), float(data.get("pose_noise_yaw", 0.0)),
                        int(data.get("pose_noise_seed", 0)))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"planar: pose_noise, pose_noise_yaw must be numbers, pose_noise_seed an integer "
                             f"({exc})") from None
        if noise.xy < 0 or noise.yaw < 0 or not math.isfinite(noise.xy + noise.yaw):
            raise ValueError(f"planar: pose_noise and pose_noise_yaw must be finite and >= 0, got {noise.xy}, "
                             f"{noise.yaw}")
        return noise

    def draw(self, goal: Pose2D) -> tuple[float, float, float]:
        if self.xy == 0.0 and self.yaw == 0.0:
            return 0.0, 0.0, 0.0
        key = zlib.crc32(f"{self.seed} {goal.x:.3f} {goal.y:.3f} {goal.yaw:.3f}".encode())
        rng = np.random.default_rng(key)
        dx, dy = rng.normal(0.0, self.xy, 2) if self.xy > 0 else (0.0, 0.0)
        return float(dx), float(dy), float(rng.normal(0.0, self.yaw)) if self.yaw > 0 else 0.0


class PlanarNavigator:
    """`planar`: A* on the occupancy grid + velocity control of the base (the default navigator)."""

    name = "planar"

    def __init__(self, config: dict | None = None):
        self.params = DriveParams.from_dict(config or {})
        self.noise = PoseNoise.from_dict(config or {})

    def navigate(self, world, goal: Pose2D) -> SkillResult:
        robot = robot_for(world)
        robot.approach = self.approach  # the grasper and placer approach the same way
        robot.mislocalise()  # the drive ends on the goal; the error is the robot's estimate of where it ended
        result = drive(world, goal, self.params, navigator=self.name)
        error = self.noise.draw(goal)
        robot.mislocalise(*error)
        if any(error):
            result.detail["pose_error"] = [round(v, 4) for v in error]
        return result

    def approach(self, world, goal: Pose2D) -> SkillResult:
        """Final approach to a stand-off pose (called by the grasper and placer)."""
        return drive(world, goal, self.params, navigator=self.name)
