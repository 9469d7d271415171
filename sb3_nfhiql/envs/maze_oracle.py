"""Shortest-path oracle for grid mazes (OGBench locomaze and gymnasium-robotics), with precomputed BFS tables.

OGBench's ``get_oracle_subgoal`` runs a BFS in Python on every call; the data generator calls it once per
transition, so the next-cell table is computed once per goal cell here instead (same tie-breaking as OGBench).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

# OGBench's neighbour order; it decides ties between equally short paths.
_NEIGHBOURS = ((-1, 0), (0, -1), (1, 0), (0, 1))


def bfs_distances(grid: np.ndarray, goal: tuple[int, int]) -> np.ndarray:
    """Shortest-path lengths (in cells) from every cell to ``goal``; -1 for walls and unreachable cells.

    :param grid: int array, 1 = wall, 0 = free
    :param goal: goal cell ``(i, j)``
    """
    dist = np.full(grid.shape, -1, dtype=np.int64)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        i, j = queue.popleft()
        for di, dj in _NEIGHBOURS:
            ni, nj = i + di, j + dj
            if 0 <= ni < grid.shape[0] and 0 <= nj < grid.shape[1] and grid[ni, nj] == 0 and dist[ni, nj] == -1:
                dist[ni, nj] = dist[i, j] + 1
                queue.append((ni, nj))
    return dist


class MazeOracle:
    """Next cell on the BFS shortest path to a goal cell, for any start cell, as one table lookup.

    Cell ``(i, j)`` has its centre at ``x = x0 + sx * unit * j``, ``y = y0 + sy * unit * i``, which covers both
    OGBench (``sx = sy = 1``) and gymnasium-robotics (``sy = -1``, row 0 at the top).

    :param maze_map: 2-D map, 1 = wall, anything else free
    :param unit: cell size
    :param x0: x of the centre of column 0
    :param y0: y of the centre of row 0
    :param sx: +1 or -1, direction of growing column index along x
    :param sy: +1 or -1, direction of growing row index along y
    """

    def __init__(
        self,
        maze_map: Any,
        unit: float,
        x0: float,
        y0: float,
        sx: float = 1.0,
        sy: float = 1.0,
    ) -> None:
        self.grid = np.array([[1 if c == 1 else 0 for c in row] for row in maze_map], dtype=np.int64)
        self.unit, self.x0, self.y0, self.sx, self.sy = float(unit), float(x0), float(y0), float(sx), float(sy)
        h, w = self.grid.shape
        self.free_cells = [tuple(int(v) for v in c) for c in np.argwhere(self.grid == 0)]
        # next_cell[gi, gj, i, j] = (ni, nj); distance[gi, gj, i, j] = path length in cells (-1: none).
        self.next_cell = np.zeros((h, w, h, w, 2), dtype=np.int64)
        self.distance = np.full((h, w, h, w), -1, dtype=np.int64)
        for goal in self.free_cells:
            dist = bfs_distances(self.grid, goal)
            self.distance[goal] = dist
            for i in range(h):
                for j in range(w):
                    self.next_cell[goal][i, j] = self._next_from(dist, (i, j))

    def _next_from(self, dist: np.ndarray, start: tuple[int, int]) -> tuple[int, int]:
        h, w = self.grid.shape
        best = start
        # A start inside a wall (possible only at a wall's rim) has no distance: step to the best free neighbour.
        best_d = dist[start] if dist[start] >= 0 else np.iinfo(np.int64).max
        for di, dj in _NEIGHBOURS:
            ni, nj = start[0] + di, start[1] + dj
            if 0 <= ni < h and 0 <= nj < w and self.grid[ni, nj] == 0 and 0 <= dist[ni, nj] < best_d:
                best, best_d = (ni, nj), dist[ni, nj]
        return best

    @classmethod
    def from_ogbench_env(cls, env: Any) -> MazeOracle:
        """Oracle for an OGBench locomaze env (``env.unwrapped`` has ``maze_map`` and the cell geometry)."""
        u = env.unwrapped
        return cls(u.maze_map, u._maze_unit, -u._offset_x, -u._offset_y, 1.0, 1.0)

    @classmethod
    def from_robotics_env(cls, env: Any) -> MazeOracle:
        """Oracle for a gymnasium-robotics maze env (``env.unwrapped.maze``)."""
        maze = env.unwrapped.maze
        s = maze.maze_size_scaling
        return cls(maze.maze_map, s, 0.5 * s - maze.x_map_center, maze.y_map_center - 0.5 * s, 1.0, -1.0)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Cells ``(i, j)`` (int array ``[..., 2]``) containing positions ``xy`` ``[..., 2]``."""
        xy = np.asarray(xy, dtype=np.float64)
        j = np.floor((xy[..., 0] - self.x0) / (self.sx * self.unit) + 0.5).astype(np.int64)
        i = np.floor((xy[..., 1] - self.y0) / (self.sy * self.unit) + 0.5).astype(np.int64)
        h, w = self.grid.shape
        return np.stack([np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)], axis=-1)

    def cell_center(self, ij: np.ndarray) -> np.ndarray:
        """Centre positions ``[..., 2]`` of cells ``ij`` ``[..., 2]``."""
        ij = np.asarray(ij)
        x = self.x0 + self.sx * self.unit * ij[..., 1]
        y = self.y0 + self.sy * self.unit * ij[..., 0]
        return np.stack([x, y], axis=-1).astype(np.float64)

    def subgoal(self, xy: np.ndarray, goal_xy: np.ndarray, direct_in_goal_cell: bool = False) -> np.ndarray:
        """Waypoints ``[..., 2]``: centre of the next cell on the shortest path (OGBench's oracle subgoal).

        :param xy: positions ``[..., 2]``
        :param goal_xy: goal positions ``[..., 2]``
        :param direct_in_goal_cell: in the goal's own cell, return the goal itself instead of the cell centre
        """
        xy, goal_xy = np.asarray(xy, dtype=np.float64), np.asarray(goal_xy, dtype=np.float64)
        start, goal = self.cell_of(xy), self.cell_of(goal_xy)
        nxt = self.next_cell[goal[..., 0], goal[..., 1], start[..., 0], start[..., 1]]
        waypoint = self.cell_center(nxt)
        if direct_in_goal_cell:
            same = (start == goal).all(axis=-1)
            waypoint = np.where(same[..., None], goal_xy, waypoint)
        return waypoint

    def direction(self, xy: np.ndarray, goal_xy: np.ndarray, direct_in_goal_cell: bool = False) -> np.ndarray:
        """Unit vectors ``[..., 2]`` toward :meth:`subgoal` (the OGBench point-maze data-collection action)."""
        delta = self.subgoal(xy, goal_xy, direct_in_goal_cell) - np.asarray(xy, dtype=np.float64)
        return delta / (np.linalg.norm(delta, axis=-1, keepdims=True) + 1e-6)

    def path_length(self, xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """Shortest-path distance in cells between the cells of ``xy`` and ``goal_xy`` (-1: unreachable)."""
        start, goal = self.cell_of(xy), self.cell_of(goal_xy)
        return self.distance[goal[..., 0], goal[..., 1], start[..., 0], start[..., 1]]


class MazeOraclePolicy:
    """A scripted "model" with SB3's ``predict`` that solves point mazes from observations alone.

    It reads the agent position from ``observation[:, :2]`` and the goal position from ``desired_goal[:, :2]``
    (OGBench point-maze observations are the position; gymnasium-robotics adds the velocity).

    - ``controller="velocity"`` (OGBench ``pointmaze``, actions are displacements): the unit vector to the waypoint;
    - ``controller="pd"`` (gymnasium-robotics ``PointMaze``, actions are forces): ``kp * (waypoint - pos) - kd * vel``
      as in D4RL's waypoint controller.

    :param oracle: the maze's :class:`MazeOracle`
    :param noise: std of the Gaussian action noise added when ``deterministic=False``
    :param controller: ``"velocity"`` or ``"pd"``
    :param direct_in_goal_cell: head for the goal itself once in its cell (OGBench's goals are jittered up to one
        quarter-cell off the centre, farther than the success radius)
    :param kp: proportional gain (``"pd"``)
    :param kd: damping gain (``"pd"``)
    :param seed: seed of the action noise
    """

    def __init__(
        self,
        oracle: MazeOracle,
        noise: float = 0.0,
        controller: str = "velocity",
        direct_in_goal_cell: bool = True,
        kp: float = 10.0,
        kd: float = 1.0,
        seed: int | None = 0,
    ) -> None:
        if controller not in ("velocity", "pd"):
            raise ValueError(f"controller: expected 'velocity' or 'pd', found {controller!r}")
        self.oracle = oracle
        self.noise = noise
        self.controller = controller
        self.direct_in_goal_cell = direct_in_goal_cell
        self.kp, self.kd = kp, kd
        self.rng = np.random.default_rng(seed)

    def action(self, pos: np.ndarray, goal: np.ndarray, vel: np.ndarray | None = None) -> np.ndarray:
        """Noise-free actions for positions ``pos`` ``[N, 2]``, goals ``[N, 2]`` (and velocities, for ``"pd"``)."""
        if self.controller == "velocity":
            return self.oracle.direction(pos, goal, self.direct_in_goal_cell)
        waypoint = self.oracle.subgoal(pos, goal, self.direct_in_goal_cell)
        vel = np.zeros_like(pos) if vel is None else vel
        return self.kp * (waypoint - pos) - self.kd * vel

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any | None]:
        """SB3's ``predict`` on a batch of Dict observations."""
        obs = np.atleast_2d(np.asarray(observation["observation"], dtype=np.float64))
        goal = np.atleast_2d(np.asarray(observation["desired_goal"], dtype=np.float64))[:, :2]
        vel = obs[:, 2:4] if obs.shape[1] >= 4 else None
        action = self.action(obs[:, :2], goal, vel)
        if not deterministic and self.noise > 0:
            action = action + self.rng.normal(0.0, self.noise, action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32), state


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]`` with SB3's ``predict`` (a baseline for evaluation tests).

    :param action_dim: action dimension
    :param seed: seed
    """

    def __init__(self, action_dim: int, seed: int | None = 0) -> None:
        self.action_dim = action_dim
        self.rng = np.random.default_rng(seed)

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: Any | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any | None]:
        n = len(np.atleast_2d(observation["observation"]))
        return self.rng.uniform(-1.0, 1.0, (n, self.action_dim)).astype(np.float32), state
