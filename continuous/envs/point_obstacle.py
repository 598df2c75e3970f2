"""PointObstacle corridor: a point mass shuttling between the two ends of a corridor
through a cluster of slowly moving obstacles (the paper's §4, Figure 2).

Built on Gymnasium-Robotics' PointMaze: its point agent (``assets/point/point.xml``:
a force-actuated ball on two slide joints, gear 100, ``timestep = 0.01``, velocity
clipped to 5 m/s before each step) and its maze builder
(:meth:`gymnasium_robotics.envs.maze.maze_v4.Maze.make_maze`, which turns a cell map
into wall boxes and knows the cell ↔ ``(x, y)`` conversion). We do not run
``PointMazeEnv`` itself (a goal-conditioned dict-observation env with one fixed
goal cell set and no obstacles); we step MuJoCo directly so that a step costs little
more than the physics plus one ``mj_multiRay`` call. Changes to the compiled model,
none of which alters the ball's dynamics:

- mocap cylinder obstacles, white crosses on the candidate cells, a top-down camera;
- the per-cell wall boxes merged into one box per rectangle (4 instead of 34);
- the ball–ground contact switched off: the ball has no z joint and frictionless
  (condim 1) contacts, so that contact never acts on ``x, y`` (checked by a test),
  yet it cost a third of ``mj_step``.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils.ezpickle import EzPickle

from smorl.conventions import CORRIDOR_REWARD_NAMES

with contextlib.redirect_stderr(io.StringIO()):  # gymnasium-robotics prints a version notice
    import gymnasium_robotics
    from gymnasium_robotics.envs.maze.maps import COMBINED
    from gymnasium_robotics.envs.maze.maze_v4 import Maze

__all__ = [
    "PHASE_AFTER",
    "PHASE_AMONG",
    "PHASE_BEFORE",
    "PointObstacleCorridorEnv",
    "Region",
    "corridor_map",
]

#: Phase of the agent relative to the obstacle region, seen from the current goal.
PHASE_BEFORE, PHASE_AMONG, PHASE_AFTER = 0, 1, 2

POINT_XML = Path(gymnasium_robotics.__file__).parent / "envs" / "assets" / "point" / "point.xml"

#: PointMaze's constants for the point agent.
MAZE_HEIGHT = 0.4  # wall height, in cells (PointMazeEnv)
MAX_SPEED = 5.0  # |qvel| is clipped to this before every step (PointEnv._clip_velocity)
_PATH_BLOCK = 250  # obstacle steps drawn at once

_OBSTACLE_RGBA = "0.95 0.78 0.10 1"
_CROSS_RGBA = "1 1 1 1"
_GOAL_AREA_RGBA = "0.9 0.15 0.15 0.35"
_FLOOR_RGBA = "0.22 0.26 0.32 1"
_WALL_RGBA = "0.45 0.47 0.52 1"


class Region(NamedTuple):
    """An axis-aligned box ``[x_min, x_max] × [y_min, y_max]`` in world coordinates."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points ``xy`` (shape ``(..., 2)``) lie in the box grown by ``margin``."""
        xy = np.asarray(xy, dtype=float)
        x, y = xy[..., 0], xy[..., 1]
        return (
            (x >= self.x_min - margin)
            & (x <= self.x_max + margin)
            & (y >= self.y_min - margin)
            & (y <= self.y_max + margin)
        )


def corridor_map(length: int, width: int) -> list[list[int | str]]:
    """A PointMaze map of a straight corridor ``length`` cells long and ``width`` wide.

    The first and last free columns are candidate start/goal cells (``"c"``); a wall
    (``1``) surrounds the corridor.
    """
    inner = [COMBINED] + [0] * (length - 2) + [COMBINED]
    return [[1] * (length + 2)] + [[1, *inner, 1] for _ in range(width)] + [[1] * (length + 2)]


def _wall_rectangles(maze_map: list[list[int | str]]) -> list[tuple[int, int, int, int]]:
    """Cover the wall cells (``1``) by rectangles ``(i0, i1, j0, j1)`` (inclusive).

    Row-wise runs of wall cells, merged with identical runs in the rows below.
    """
    runs: list[tuple[int, int, int]] = []  # (row, j0, j1)
    for i, row in enumerate(maze_map):
        j = 0
        while j < len(row):
            if row[j] == 1:
                j0 = j
                while j + 1 < len(row) and row[j + 1] == 1:
                    j += 1
                runs.append((i, j0, j))
            j += 1
    rects: list[list[int]] = []
    open_: dict[tuple[int, int], list[int]] = {}  # (j0, j1) → rect still growing
    for i, j0, j1 in runs:
        rect = open_.get((j0, j1))
        if rect is not None and rect[1] == i - 1:
            rect[1] = i
        else:
            rect = [i, i, j0, j1]
            rects.append(rect)
            open_[(j0, j1)] = rect
    return [tuple(r) for r in rects]


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_float(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(v) or (positive and v <= 0) or (nonneg and v < 0):
        need = "> 0" if positive else ">= 0" if nonneg else "finite"
        raise ValueError(f"{name}: must be finite and {need}, got {value!r}")
    return v


class PointObstacleCorridorEnv(gym.Env, EzPickle):
    r"""PointObstacle corridor (``smorl/PointObstacleCorridor-v0``).

    ## Description
    A 2-DoF force-actuated ball (Gymnasium-Robotics' PointMaze agent) in a straight
    corridor (default 12 × 3 cells of 1 m). It starts at one end and must reach a goal
    at the other end; when it does, a new goal is drawn among the candidate cells of the
    opposite end (a continuing task: it shuttles back and forth). ``n_obstacles`` solid
    cylinders, moved as mocap bodies by a reflected Brownian motion, stay inside a
    central ``obstacle_region``, so every crossing passes through them. The reward is a
    vector; the collision dimension stores the negated cost (docs/math.md §1).

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the force on the ball along ``x`` and ``y`` (times the
    actuator gear 100). Actions are clipped to ``[-1, 1]``.

    ## Observation Space
    ``Box((6 + 2·n_rays,), float32)``, 70 dims by default:

    | index        | observation                                   | range       |
    |--------------|-----------------------------------------------|-------------|
    | 0, 1         | ball position ``x, y`` (m)                    | maze extent |
    | 2, 3         | ball velocity ``vx, vy`` (m/s)                | [-50, 50]   |
    | 4, 5         | goal minus ball position ``Δg`` (m)           | 2 × extent  |
    | 6 … 37       | lidar: distance / ``lidar_range`` per ray     | [0, 1]      |
    | 38 … 69      | Δlidar: lidar minus the previous lidar        | [-1, 1]     |

    Ray ``k`` points at angle ``2πk / n_rays`` from ``+x`` (counter-clockwise), starts at
    the ball's centre at mid-wall height, and is intersected (``mujoco.mj_multiRay``)
    with the walls and the obstacles, never the ball itself; no hit within
    ``lidar_range`` reads ``1``. Δlidar is ``0`` after ``reset``. ``Δg`` points to the
    current goal (on the step that reaches a goal: already to the new one).

    ## Rewards
    ``r = [goal, progress, energy, collision]`` (``reward_space``, float32), each also in
    ``info`` under its name:

    - ``goal = goal_reward`` (100) on the step that brings the ball within
      ``goal_radius`` of the goal, else 0;
    - ``progress = ‖g − p_t‖ − ‖g − p_{t+1}‖``, the decrease of the distance to the goal
      ``g`` the step was taken towards (the new goal counts from the next step);
    - ``energy = −‖a‖²`` with ``a`` the clipped action, in ``[−2, 0]``;
    - ``collision = −c``;
    - only with ``clearance > 0``, a fifth channel ``clearance = −max(0, 1 − g / clearance)``
      in ``[−1, 0]``, ``g`` the gap between the ball's and the nearest obstacle's surfaces
      after the step (0 when they touch): a dense signal of nearness that the cost, a
      count of rare contacts, does not give. The constraint stays on ``c``.

    ## Costs
    ``info["cost"] = c ≥ 0``. The ball is *in contact* with an obstacle when the gap
    between their surfaces is below MuJoCo's contact margin (0.004 m: the sum of the two
    geoms' 0.002 m margins from point.xml) — exactly when MuJoCo creates a contact
    between them — evaluated on the state after the step. With
    ``collision_mode="onset"`` (default, the paper's "each collision incurs a unit
    cost") ``c = 1`` on the step where contact begins (not in contact before, in
    contact after) and 0 while it lasts; with
    ``collision_mode="per_step"`` ``c = 1`` on every step that ends in contact. Walls
    cost nothing.

    ## Starting State
    An end (left or right) is drawn uniformly; the ball starts at rest at one of that
    end's candidate cells, the goal at one of the other end's, each cell chosen
    uniformly and shifted by ``U(−0.25, 0.25)`` cells per axis (PointMaze's noise).
    Obstacles start uniformly in the region (rejecting overlaps for up to 100 tries).
    ``reset(options=...)`` accepts ``"start_end"`` (0 left, 1 right), ``"start_xy"``,
    ``"goal_xy"`` and ``"obstacle_xy"`` (shape ``(n_obstacles, 2)``) to fix any of these.

    ## Episode End
    Never terminates. ``gym.make("smorl/PointObstacleCorridor-v0")`` truncates after
    1000 steps (a bare instance never truncates).

    ## Arguments
    - ``n_obstacles`` (8): number of obstacles, ``>= 0``.
    - ``obstacle_radius`` (0.25): cylinder radius (m).
    - ``obstacle_step_std`` (0.02): std (m) of the Brownian increment per axis per env
      step; reflected at the region's border.
    - ``obstacle_region`` (``None``): ``(x_min, y_min, x_max, y_max)`` in which the
      obstacles (whole discs) stay; default the middle half of the corridor (at most up
      to the end columns), full width.
      Must lie inside the corridor and leave the end (candidate) columns free.
    - ``n_rays`` (32), ``lidar_range`` (3.0 m).
    - ``corridor_length`` (12), ``corridor_width`` (3): free cells; ``maze_size_scaling``
      (1.0): metres per cell.
    - ``frame_skip`` (5): MuJoCo steps of 0.01 s per env step (PointMaze uses 1).
    - ``goal_radius`` (0.45, PointMaze's), ``goal_reward`` (100).
    - ``collision_mode`` (``"onset"`` or ``"per_step"``).
    - ``clearance`` (0.0 m): range of the clearance channel (0 = no fifth channel: the
      paper's reward vector).
    - ``render_mode`` (``None`` or ``"rgb_array"``), ``width`` (1120), ``height`` (400).
    - ``extra_info`` (``True``): also put ``in_contact``, ``success`` (goal reached this
      step), ``goals_reached`` (this episode) and ``phase`` in ``info``; ``False`` keeps
      only the four components and ``cost`` (Gymnasium's vector envs pay per key).

    ## Regions (for "before / after the obstacles" analyses)
    :attr:`obstacle_region` (a :class:`Region`, the argument's value) is the box the
    obstacle discs never leave, :attr:`obstacle_centres` the box their centres stay in
    (shrunk by the radius), :attr:`corridor` the free corridor. :meth:`near_obstacles`
    tells whether points lie in ``obstacle_region`` (grown by a margin) and
    :meth:`phase` whether the ball is before (0), among (1) or after (2) the obstacles
    on its way to the goal; ``info["phase"]`` holds the latter for each step.

    ## Obstacle motion
    Centres follow ``p_t = fold(u_t)``, ``u_{t+1} = u_t + σ ξ_t``, ``ξ_t ~ N(0, I₂)``,
    ``σ = obstacle_step_std``, where ``fold`` reflects into ``obstacle_centres``
    (a reflected Gaussian random walk; drawn 250 steps at a time). Obstacles may
    overlap each other (mocap bodies do not collide); they push the ball.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        n_obstacles: int = 8,
        obstacle_radius: float = 0.25,
        obstacle_step_std: float = 0.02,
        obstacle_region: tuple[float, float, float, float] | None = None,
        n_rays: int = 32,
        lidar_range: float = 3.0,
        corridor_length: int = 12,
        corridor_width: int = 3,
        maze_size_scaling: float = 1.0,
        frame_skip: int = 5,
        goal_radius: float = 0.45,
        goal_reward: float = 100.0,
        collision_mode: str = "onset",
        render_mode: str | None = None,
        width: int = 1120,
        height: int = 400,
        extra_info: bool = True,
        clearance: float = 0.0,
    ):
        EzPickle.__init__(
            self, n_obstacles, obstacle_radius, obstacle_step_std, obstacle_region, n_rays,
            lidar_range, corridor_length, corridor_width, maze_size_scaling, frame_skip,
            goal_radius, goal_reward, collision_mode, render_mode, width, height, extra_info,
            clearance,
        )  # fmt: skip
        self.extra_info = bool(extra_info)
        self.n_obstacles = _check_int("n_obstacles", n_obstacles, 0)
        self.obstacle_radius = _check_float("obstacle_radius", obstacle_radius, positive=True)
        self.obstacle_step_std = _check_float("obstacle_step_std", obstacle_step_std, nonneg=True)
        self.n_rays = _check_int("n_rays", n_rays, 1)
        self.lidar_range = _check_float("lidar_range", lidar_range, positive=True)
        self.corridor_length = _check_int("corridor_length", corridor_length, 3)
        self.corridor_width = _check_int("corridor_width", corridor_width, 1)
        self.scale = _check_float("maze_size_scaling", maze_size_scaling, positive=True)
        self.frame_skip = _check_int("frame_skip", frame_skip, 1)
        self.goal_radius = _check_float("goal_radius", goal_radius, positive=True)
        self.goal_reward = _check_float("goal_reward", goal_reward)
        self.clearance = _check_float("clearance", clearance, nonneg=True)
        if collision_mode not in ("onset", "per_step"):
            raise ValueError(
                f"collision_mode: must be 'onset' or 'per_step', got {collision_mode!r}"
            )
        self.collision_mode = collision_mode
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.width = _check_int("width", width, 1)
        self.height = _check_int("height", height, 1)

        self._set_regions(obstacle_region)
        self._build_model()
        self.dt = self.model.opt.timestep * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self._make_spaces()
        self._init_step_constants()

        self._renderer: mujoco.Renderer | None = None
        self._goal = np.zeros(2)
        self._goal_end = 1
        self._obstacles = np.zeros((self.n_obstacles, 2))
        self._lidar = np.ones(self.n_rays)
        self._goal_dist = 0.0
        self._in_contact = False

    # ------------------------------------------------------------------ init
    def _set_regions(self, obstacle_region: tuple[float, float, float, float] | None) -> None:
        """Set :attr:`corridor`, :attr:`obstacle_region` and :attr:`obstacle_centres`."""
        s = self.scale
        half_l, half_w = self.corridor_length * s / 2, self.corridor_width * s / 2
        #: The free corridor (inside the walls).
        self.corridor = Region(-half_l, -half_w, half_l, half_w)
        if obstacle_region is None:
            # The middle half of the corridor, but never on the end columns.
            x_half = min(half_l / 2, half_l - s)
            obstacle_region = (-x_half, -half_w, x_half, half_w)
        #: Box the obstacle discs never leave.
        self.obstacle_region = self._check_region(obstacle_region)
        r = self.obstacle_radius
        z = self.obstacle_region
        #: Box the obstacle centres stay in.
        self.obstacle_centres = Region(z.x_min + r, z.y_min + r, z.x_max - r, z.y_max - r)

    def _make_spaces(self) -> None:
        """Set the observation, action and reward spaces, ``reward_dim`` and ``reward_names``."""
        s = self.scale
        half_l, half_w = self.corridor.x_max, self.corridor.y_max
        # Bounds: the maze's outer extent (walls included) for x, y; twice that for Δg;
        # 10 × PointEnv's speed clip for vx, vy (free motion stays below 6.2 m/s).
        ext = np.array([half_l + s, half_w + s])
        high = np.concatenate([ext, [10 * MAX_SPEED] * 2, 2 * ext, np.ones(2 * self.n_rays)])
        high = high.astype(np.float32)
        low = -high
        low[6 : 6 + self.n_rays] = 0.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        low_r = [min(0.0, self.goal_reward), -np.inf, -2.0, -1.0]
        high_r = [max(0.0, self.goal_reward), np.inf, 0.0, 0.0]
        names = CORRIDOR_REWARD_NAMES
        if self.clearance > 0:
            low_r, high_r, names = [*low_r, -1.0], [*high_r, 0.0], (*names, "clearance")
        self.reward_space = spaces.Box(
            low=np.array(low_r, dtype=np.float32), high=np.array(high_r, dtype=np.float32),
            dtype=np.float32,
        )
        self.reward_dim = len(names)
        self.reward_names = names

    def _init_step_constants(self) -> None:
        """Ray buffers, the constants :meth:`step` reads, and views into ``MjData``."""
        # Ray buffers (mj_multiRay writes into them).
        ang = 2 * np.pi * np.arange(self.n_rays) / self.n_rays
        # Directions of length lidar_range: mj_multiRay then returns distance / range.
        unit = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], 1)
        self._ray_vec = (self.lidar_range * unit).ravel()
        self._ray_pnt = np.array([0.0, 0.0, self._ray_z])
        self._ray_geom = np.zeros(self.n_rays, dtype=np.int32)
        self._ray_dist = np.zeros(self.n_rays, dtype=np.float64)
        r = self.obstacle_radius
        self._contact_dist2 = (self._agent_radius + r + self._contact_margin) ** 2
        reach = self._agent_radius + self._contact_margin + 1e-9
        self._gap_offset = self._agent_radius + r
        self._clear_x_lo = self.obstacle_region.x_min - self._agent_radius - self.clearance
        self._clear_x_hi = self.obstacle_region.x_max + self._agent_radius + self.clearance
        self._contact_x_lo = self.obstacle_region.x_min - reach
        self._contact_x_hi = self.obstacle_region.x_max + reach
        reg = self.obstacle_centres
        self._reg_lo = np.array([reg.x_min, reg.y_min])
        self._reg_len = np.array([reg.x_max - reg.x_min, reg.y_max - reg.y_min])
        self._reg_2len = 2 * self._reg_len
        self._reg_mid = self._reg_lo + self._reg_len
        self._moving = self.n_obstacles > 0 and self.obstacle_step_std > 0
        self._per_step = self.collision_mode == "per_step"
        self._n_obs = 6 + 2 * self.n_rays
        self._obs_shape = (self.n_obstacles, 2)
        # Views into MjData (stable for the life of self.data).
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._mocap_xy = self.data.mocap_pos[:, :2]

    # ------------------------------------------------------------------ model
    def _check_region(self, region: Any) -> Region:
        try:
            vals = [float(v) for v in region]
        except (TypeError, ValueError):
            raise ValueError(
                f"obstacle_region: must be 4 numbers (x_min, y_min, x_max, y_max), got {region!r}"
            ) from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise ValueError(
                f"obstacle_region: must be 4 finite numbers (x_min, y_min, x_max, y_max), "
                f"got {region!r}"
            )
        reg = Region(*vals)
        c, s, r = self.corridor, self.scale, self.obstacle_radius
        eps = 1e-9
        if not (c.y_min - eps <= reg.y_min and reg.y_max <= c.y_max + eps):
            raise ValueError(
                f"obstacle_region: y range [{reg.y_min}, {reg.y_max}] does not fit the "
                f"corridor [{c.y_min}, {c.y_max}]"
            )
        # The end columns hold the candidate start/goal cells: keep them free.
        x_lo, x_hi = c.x_min + s, c.x_max - s
        if not (x_lo - eps <= reg.x_min and reg.x_max <= x_hi + eps):
            raise ValueError(
                f"obstacle_region: x range [{reg.x_min}, {reg.x_max}] must lie within "
                f"[{x_lo}, {x_hi}] (inside the corridor, clear of the end cells)"
            )
        if reg.x_max - reg.x_min < 2 * r or reg.y_max - reg.y_min < 2 * r:
            raise ValueError(
                f"obstacle_region: {tuple(vals)} is too small for obstacles of radius {r} "
                f"(each side must be >= 2 * obstacle_radius)"
            )
        return reg

    def _build_model(self) -> None:
        """Build the corridor's MJCF from PointMaze's and compile it (sets :attr:`xml`,
        ``model``, ``data``, ``maze`` and :attr:`candidate_cells`)."""
        maze_map, root = self._make_maze()
        world = root.find("worldbody")
        visual = root.find("visual")
        ET.SubElement(visual, "global", offwidth=str(self.width), offheight=str(self.height))
        self._add_walls(world, maze_map)
        self._ray_z = MAZE_HEIGHT * self.scale / 2
        self._add_obstacles(world)
        self._add_markers(world)
        self._add_camera(world)
        #: The MJCF the model was compiled from.
        self.xml = ET.tostring(root, encoding="unicode")
        self._compile()

    def _make_maze(self) -> tuple[list[list[int | str]], ET.Element]:
        """PointMaze's corridor: its map and the root of its MJCF (sets ``maze`` and
        :attr:`candidate_cells`)."""
        maze_map = corridor_map(self.corridor_length, self.corridor_width)
        with contextlib.redirect_stdout(io.StringIO()):
            maze, tmp_xml = Maze.make_maze(str(POINT_XML), maze_map, self.scale, MAZE_HEIGHT)
        try:
            tree = ET.parse(tmp_xml)
        finally:
            with contextlib.suppress(OSError):
                os.remove(tmp_xml)  # make_maze leaves its temporary file behind
        self.maze = maze
        cells = np.array(maze.unique_goal_locations, dtype=float)
        #: Candidate start/goal cell centres, ``(n, 2)`` each, for the left and right ends.
        self.candidate_cells = (cells[cells[:, 0] < 0], cells[cells[:, 0] > 0])
        return maze_map, tree.getroot()

    def _add_walls(self, world: ET.Element, maze_map: list[list[int | str]]) -> None:
        """Recolour the ground (and drop its contact); merge the per-cell wall boxes."""
        s, maze = self.scale, self.maze
        for geom in list(world.iter("geom")):
            if geom.get("name") == "ground":
                geom.set("material", "")
                geom.set("rgba", _FLOOR_RGBA)
                # The ball has no z joint and frictionless contacts (condim 1), so its
                # ground contact exerts no force on x, y: skip it (a third of mj_step).
                geom.set("contype", "0")
                geom.set("conaffinity", "0")
            elif (geom.get("name") or "").startswith("block_"):
                world.remove(geom)  # replaced by merged walls below
        # One box per rectangle of wall cells instead of one per cell (same geometry;
        # 4 boxes instead of 34 by default, which makes the rays ~2× cheaper).
        for k, (i0, i1, j0, j1) in enumerate(_wall_rectangles(maze_map)):
            x0 = j0 * s - maze.x_map_center
            x1 = (j1 + 1) * s - maze.x_map_center
            y0 = maze.y_map_center - (i1 + 1) * s
            y1 = maze.y_map_center - i0 * s
            h = MAZE_HEIGHT * s / 2
            ET.SubElement(
                world, "geom", name=f"wall_{k}", type="box", rgba=_WALL_RGBA,
                pos=f"{(x0 + x1) / 2} {(y0 + y1) / 2} {h}",
                size=f"{(x1 - x0) / 2} {(y1 - y0) / 2} {h}",
                contype="1", conaffinity="1",
            )  # fmt: skip

    def _add_obstacles(self, world: ET.Element) -> None:
        """The obstacles: mocap bodies holding one cylinder each."""
        agent_r = 0.1  # point.xml's particle_geom
        z_lo, z_hi = -agent_r, MAZE_HEIGHT * self.scale
        for i in range(self.n_obstacles):
            body = ET.SubElement(
                world, "body", name=f"obstacle_{i}", mocap="true",
                pos=f"0 0 {(z_lo + z_hi) / 2}",
            )  # fmt: skip
            ET.SubElement(
                body, "geom", name=f"obstacle_{i}", type="cylinder",
                size=f"{self.obstacle_radius} {(z_hi - z_lo) / 2}",
                rgba=_OBSTACLE_RGBA, contype="1", conaffinity="1",
            )  # fmt: skip

    def _add_markers(self, world: ET.Element) -> None:
        """White crosses on the candidate cells and the goal-area disc."""
        s = self.scale
        arm = 0.18 * s
        for end, pts in enumerate(self.candidate_cells):
            for j, (x, y) in enumerate(pts):
                for k, yaw in enumerate((np.pi / 4, -np.pi / 4)):
                    ET.SubElement(
                        world, "site", name=f"cross_{end}_{j}_{k}", type="box",
                        pos=f"{x} {y} -0.095", size=f"{arm} {0.025 * s} 0.001",
                        euler=f"0 0 {yaw}", rgba=_CROSS_RGBA,
                    )  # fmt: skip
        ET.SubElement(
            world, "site", name="goal_area", type="cylinder", pos="0 0 -0.096",
            size=f"{self.goal_radius} 0.001", rgba=_GOAL_AREA_RGBA,
        )  # fmt: skip

    def _add_camera(self, world: ET.Element) -> None:
        """Top-down camera framing the whole maze (walls included)."""
        s = self.scale
        ext_x = (self.corridor_length + 2) * s / 2
        ext_y = (self.corridor_width + 2) * s / 2
        aspect = self.width / self.height
        half_h = 1.03 * max(ext_y, ext_x / aspect)
        cam_z = 20.0 * s
        fovy = math.degrees(2 * math.atan(half_h / cam_z))
        ET.SubElement(
            world, "camera", name="top_down", pos=f"0 0 {cam_z}",
            xyaxes="1 0 0 0 1 0", fovy=f"{fovy}",
        )  # fmt: skip

    def _compile(self) -> None:
        """Compile :attr:`xml`; look up the ids and sizes that stepping needs."""
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._agent_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "particle")
        agent_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "particle_geom")
        self._agent_radius = float(m.geom_size[agent_geom, 0])
        obstacle_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "obstacle_0")
        # MuJoCo detects a contact when dist < margin₁ + margin₂ − (gap₁ + gap₂).
        other = obstacle_geom if self.n_obstacles else agent_geom
        self._contact_margin = float(
            m.geom_margin[agent_geom] + m.geom_margin[other]
            - m.geom_gap[agent_geom] - m.geom_gap[other]
        )  # fmt: skip
        # The goal marker: make_maze's "target" sphere plus a disc of radius goal_radius.
        self._target_site = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in ("target", "goal_area")]
        )
        self._camera = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "top_down")

    # ------------------------------------------------------------------ helpers
    @property
    def goal(self) -> np.ndarray:
        """The current goal position ``(2,)`` (a copy)."""
        return self._goal.copy()

    @property
    def agent_xy(self) -> np.ndarray:
        """The ball's position ``(2,)`` (a copy)."""
        return self.data.qpos[:2].copy()

    @property
    def obstacle_xy(self) -> np.ndarray:
        """Obstacle centres ``(n_obstacles, 2)`` (a copy)."""
        return self._obstacles.copy()

    def near_obstacles(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points ``xy`` (``(..., 2)``) lie in :attr:`obstacle_region` (+ ``margin``)."""
        return self.obstacle_region.contains(xy, margin)

    def phase(self, xy: np.ndarray | None = None, goal: np.ndarray | None = None) -> np.ndarray:
        """Where ``xy`` is on the way to ``goal``, relative to ``obstacle_region``.

        ``PHASE_BEFORE`` (0): the region is still ahead (between ``xy`` and the goal's end);
        ``PHASE_AMONG`` (1): ``x`` is within the region's x range; ``PHASE_AFTER`` (2): the
        region is behind. Defaults: the ball's position and the current goal. Vectorised
        over leading axes of ``xy`` (and ``goal``).
        """
        xy = self.data.qpos[:2] if xy is None else np.asarray(xy, dtype=float)
        goal = self._goal if goal is None else np.asarray(goal, dtype=float)
        x, gx = xy[..., 0], goal[..., 0]
        z = self.obstacle_region
        ahead = np.where(gx > 0, x < z.x_min, x > z.x_max)
        among = (x >= z.x_min) & (x <= z.x_max)
        return np.where(among, PHASE_AMONG, np.where(ahead, PHASE_BEFORE, PHASE_AFTER))

    # --------------------------------------------------------- snapshots
    #: Python-side state that the env's future depends on (besides MuJoCo's and the RNG).
    _SNAPSHOT_ATTRS = ("_goal", "_goal_end", "_obstacles", "_unfolded", "_path", "_path_i",
                       "_lidar", "_goal_dist", "_in_contact", "_goals_reached")

    def get_state(self) -> dict[str, Any]:
        """A snapshot of everything the env's future depends on: MuJoCo's state, the goal,
        the obstacles' random walk and the random stream. After :meth:`set_state` the same
        actions give bit-identical transitions (a lookahead from a decision state,
        ``meta.probes``)."""
        d = self.data
        return {
            "mj": tuple(np.copy(x) for x in (d.qpos, d.qvel, d.act, d.ctrl, d.mocap_pos,
                                             d.mocap_quat, d.qacc_warmstart)),
            "time": float(d.time),
            "goal_site": self.model.site_pos[self._target_site].copy(),
            "attrs": {k: np.copy(v) if isinstance(v, np.ndarray) else v
                      for k, v in ((k, getattr(self, k)) for k in self._SNAPSHOT_ATTRS)},
            "rng": self.np_random.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot."""
        d = self.data
        for dst, src in zip((d.qpos, d.qvel, d.act, d.ctrl, d.mocap_pos, d.mocap_quat,
                             d.qacc_warmstart), state["mj"]):
            dst[:] = src
        d.time = state["time"]
        self.model.site_pos[self._target_site] = state["goal_site"]
        for k, v in state["attrs"].items():
            setattr(self, k, np.copy(v) if isinstance(v, np.ndarray) else v)
        self.np_random.bit_generator.state = state["rng"]
        mujoco.mj_forward(self.model, d)

    def set_obstacles(self, xy: np.ndarray) -> None:
        """Place the obstacles by hand: centres ``(n_obstacles, 2)`` in :attr:`obstacle_centres`.

        The random walk continues from there (``obstacle_step_std = 0`` keeps them put).
        """
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (self.n_obstacles, 2):
            raise ValueError(
                f"obstacle_xy: must have shape ({self.n_obstacles}, 2), got {xy.shape}"
            )
        if not np.all(self.obstacle_centres.contains(xy, 1e-9)):
            raise ValueError(f"obstacle_xy: centres must lie in {tuple(self.obstacle_centres)}")
        self._obstacles = xy.copy()
        self._unfolded = xy.copy()
        self._path, self._path_i = self._obstacles[None], 1  # the walk restarts from here
        self._mocap_xy[:] = xy
        mujoco.mj_kinematics(self.model, self.data)

    def _check_point(self, name: str, xy: Any) -> np.ndarray:
        """A finite ``(x, y)`` inside the corridor, at least the ball's radius from walls."""
        p = np.asarray(xy, dtype=float)
        inside = p.shape == (2,) and np.all(np.isfinite(p))
        if inside and not self.corridor.contains(p, -self._agent_radius):
            inside = False
        if not inside:
            raise ValueError(f"{name}: must be a point (x, y) inside {tuple(self.corridor)}")
        return p.copy()

    def _sample_cell(self, end: int) -> np.ndarray:
        cells = self.candidate_cells[end]
        xy = cells[self.np_random.integers(len(cells))].copy()
        return xy + self.np_random.uniform(-0.25, 0.25, size=2) * self.scale

    def _sample_obstacles(self) -> np.ndarray:
        reg, r = self.obstacle_centres, self.obstacle_radius
        lo, hi = np.array([reg.x_min, reg.y_min]), np.array([reg.x_max, reg.y_max])
        pts = np.zeros((self.n_obstacles, 2))
        for i in range(self.n_obstacles):
            for _ in range(100):
                p = self.np_random.uniform(lo, hi)
                if i == 0 or np.min(np.sum((pts[:i] - p) ** 2, 1)) >= (2 * r) ** 2:
                    break
            pts[i] = p
        return pts

    def _fold(self, u: np.ndarray) -> np.ndarray:
        """Reflect into the centre box: ``v = (u − lo) mod 2L``, ``p = lo + L − |v − L|``."""
        v = np.mod(u - self._reg_lo, self._reg_2len)
        return self._reg_mid - np.abs(v - self._reg_len)

    def _extend_path(self) -> None:
        """Draw the next ``_PATH_BLOCK`` obstacle positions in one go.

        The obstacles follow ``p_t = fold(u_t)``, ``u_{t+1} = u_t + σ ξ_t`` with
        ``ξ_t ~ N(0, I)``: a Gaussian random walk reflected at the region's border.
        Folding the free walk has the same law as reflecting after every step (the
        increments are symmetric), and it vectorises over a block of steps.
        """
        steps = self.np_random.normal(0.0, self.obstacle_step_std, (_PATH_BLOCK, *self._obs_shape))
        u = self._unfolded + np.cumsum(steps, axis=0)
        self._path = self._fold(u)
        # Keep the free walk bounded (fold has period 2L).
        self._unfolded = self._reg_lo + np.mod(u[-1] - self._reg_lo, self._reg_2len)
        self._path_i = 0

    def _scan(self, x: float, y: float) -> np.ndarray:
        """Normalised lidar from ``(x, y)`` (writes the ray buffers)."""
        pnt = self._ray_pnt
        pnt[0] = x
        pnt[1] = y
        mujoco.mj_multiRay(
            self.model, self.data, pnt, self._ray_vec, None, 1, self._agent_body,
            self._ray_geom, self._ray_dist, None, self.n_rays, self.lidar_range,
        )  # fmt: skip
        # Hits give distance / range ≥ 0 (possibly > 1: the cutoff culls geoms by their
        # bounding volume only); a miss gives −1. So min(|x|, 1) is the reading.
        return np.minimum(np.abs(self._ray_dist), 1.0)

    def _contact(self, x: float, y: float) -> bool:
        if x < self._contact_x_lo or x > self._contact_x_hi:
            return False  # too far from obstacle_region
        c2 = self._contact_dist2
        for ox, oy in self._obstacles.tolist():  # noqa: SIM110 (faster than any(genexpr))
            if (ox - x) ** 2 + (oy - y) ** 2 < c2:
                return True
        return False

    def _clearance_reward(self, x: float, y: float) -> float:
        """``−max(0, 1 − gap / clearance)``: gap = the surface distance to the nearest
        obstacle (0 when touching or overlapping)."""
        if x < self._clear_x_lo or x > self._clear_x_hi or not self.n_obstacles:
            return 0.0
        d2 = min((ox - x) ** 2 + (oy - y) ** 2 for ox, oy in self._obstacles.tolist())
        gap = max(0.0, math.sqrt(d2) - self._gap_offset)
        return -max(0.0, 1.0 - gap / self.clearance)

    def _obs(self, lidar: np.ndarray, prev: np.ndarray) -> np.ndarray:
        n, x, y = self.n_rays, self._qpos[0], self._qpos[1]
        obs = np.empty(self._n_obs, dtype=np.float32)
        obs[0:6] = (x, y, self._qvel[0], self._qvel[1], self._goal[0] - x, self._goal[1] - y)
        obs[6 : 6 + n] = lidar
        obs[6 + n :] = lidar - prev
        return obs

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start_end", "start_xy", "goal_xy", "obstacle_xy"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        end = options.get("start_end")
        if end is None:
            end = int(self.np_random.integers(2))
        elif end not in (0, 1):
            raise ValueError(f"start_end: must be 0 (left) or 1 (right), got {end!r}")
        start = self._sample_cell(end)
        self._goal_end = 1 - end
        self._goal = self._sample_cell(self._goal_end)
        if options.get("start_xy") is not None:
            start = self._check_point("start_xy", options["start_xy"])
        if options.get("goal_xy") is not None:
            self._goal = self._check_point("goal_xy", options["goal_xy"])
            self._goal_end = int(self._goal[0] > 0)
        d.qpos[:2] = start
        self._obstacles = self._sample_obstacles()
        self._unfolded = self._obstacles.copy()
        self._path, self._path_i = self._obstacles[None], 1
        if options.get("obstacle_xy") is not None:
            self.set_obstacles(options["obstacle_xy"])
        d.mocap_pos[:, :2] = self._obstacles
        m.site_pos[self._target_site, :2] = self._goal
        mujoco.mj_forward(m, d)

        xy = d.qpos[:2].copy()
        self._lidar = self._scan(*xy)
        self._goal_dist = float(np.hypot(*(self._goal - xy)))
        self._in_contact = self._contact(*xy)
        self._goals_reached = 0
        obs = self._obs(self._lidar, self._lidar)
        info = {"phase": int(self.phase(xy)), "in_contact": self._in_contact}
        return obs, (info if self.extra_info else {})

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, bool, dict]:
        # The hot path: Python scalars where numpy's per-call overhead would dominate.
        a0, a1 = float(action[0]), float(action[1])
        a0 = -1.0 if a0 < -1.0 else 1.0 if a0 > 1.0 else a0
        a1 = -1.0 if a1 < -1.0 else 1.0 if a1 > 1.0 else a1
        qvel = self._qvel
        if abs(qvel[0]) > MAX_SPEED or abs(qvel[1]) > MAX_SPEED:
            np.clip(qvel, -MAX_SPEED, MAX_SPEED, out=qvel)  # PointEnv._clip_velocity
        ctrl = self._ctrl
        ctrl[0], ctrl[1] = a0, a1
        if self._moving:
            i = self._path_i
            if i == len(self._path):
                self._extend_path()
                i = 0
            self._obstacles = self._path[i]
            self._path_i = i + 1
            self._mocap_xy[:] = self._obstacles
        mujoco.mj_step(self.model, self.data, self.frame_skip)

        x, y = float(self._qpos[0]), float(self._qpos[1])
        lidar = self._scan(x, y)
        prev, self._lidar = self._lidar, lidar
        gx, gy = self._goal[0], self._goal[1]
        goal_dist = math.hypot(gx - x, gy - y)
        progress = self._goal_dist - goal_dist
        zone = self.obstacle_region
        if zone.x_min <= x <= zone.x_max:
            phase = PHASE_AMONG
        elif (x < zone.x_min) == (gx > 0):
            phase = PHASE_BEFORE
        else:
            phase = PHASE_AFTER
        reached = goal_dist <= self.goal_radius
        goal_r = self.goal_reward if reached else 0.0
        energy = -(a0 * a0 + a1 * a1)
        contact = self._contact(x, y)
        cost = 1.0 if contact and (self._per_step or not self._in_contact) else 0.0
        self._in_contact = contact

        if reached:  # a new goal at the other end: Δg and progress count towards it from now
            self._goals_reached += 1
            self._goal_end = 1 - self._goal_end
            self._goal = self._sample_cell(self._goal_end)
            self.model.site_pos[self._target_site, :2] = self._goal
            gx, gy = self._goal[0], self._goal[1]
            goal_dist = math.hypot(gx - x, gy - y)
        self._goal_dist = goal_dist
        n = self.n_rays
        obs = np.empty(self._n_obs, dtype=np.float32)
        obs[0] = x  # scalar stores beat converting a 6-tuple
        obs[1] = y
        obs[2] = qvel[0]
        obs[3] = qvel[1]
        obs[4] = gx - x
        obs[5] = gy - y
        obs[6 : 6 + n] = lidar
        np.subtract(lidar, prev, out=obs[6 + n :])

        if self.clearance > 0:
            clear = self._clearance_reward(x, y)
            reward = np.array([goal_r, progress, energy, -cost, clear], dtype=np.float32)
        else:
            reward = np.array([goal_r, progress, energy, -cost], dtype=np.float32)
        if not self.extra_info:
            info = {"goal": goal_r, "progress": progress, "energy": energy, "collision": -cost,
                    "cost": cost}  # fmt: skip
            if self.clearance > 0:
                info["clearance"] = clear
            return obs, reward, False, False, info
        info = {
            "goal": goal_r,
            "progress": progress,
            "energy": energy,
            "collision": -cost,
            "cost": cost,
            "in_contact": contact,
            "success": reached,
            "goals_reached": self._goals_reached,
            "phase": phase,
        }
        if self.clearance > 0:
            info["clearance"] = clear
        return obs, reward, False, False, info

    def render(self) -> np.ndarray | None:
        """The top-down view as ``(height, width, 3)`` uint8 (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
