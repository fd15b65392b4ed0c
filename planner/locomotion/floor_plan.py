"""A 2D floor-plan guide for long walks (paper Fig. 2): the walking distance to the action's reach around obstacles.

A grid over the floor marks the cells where the standing body collides (at two headings:
a cell is blocked only when both collide, so narrow passages stay open to the search);
Dijkstra from the free cells within reach of the target gives, for every cell, the
distance walked to get there. The A* of :mod:`planner.locomotion` uses it as cost-to-go,
which keeps it from expanding into the dead end behind a wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..collision.collision import CollisionChecker
from ..errors import PlannerError
from ..model.transforms import planar_poses
from .astar import ReachRegion

__all__ = ["FloorGuide", "build_floor_guide"]

DEFAULT_CELL_M = 0.06
MAX_CELLS = 1_000_000  # about 60 m x 60 m at 6 cm: a walk beyond that is not one the planner should attempt
_HEADINGS = (0.0, math.pi / 2)


@dataclass(frozen=True)
class FloorGuide:
    origin_xy_m: np.ndarray  # (2,) the centre of cell (0, 0)
    cell_m: float
    distance_m: np.ndarray  # (nx, ny): walking distance to the reach region; inf where blocked or cut off
    blocked: np.ndarray  # (nx, ny) bool

    def __call__(self, x: float, y: float) -> float:
        i = int(round((x - self.origin_xy_m[0]) / self.cell_m))
        j = int(round((y - self.origin_xy_m[1]) / self.cell_m))
        nx, ny = self.distance_m.shape
        i_c, j_c = min(max(i, 0), nx - 1), min(max(j, 0), ny - 1)
        cx = self.origin_xy_m[0] + i_c * self.cell_m
        cy = self.origin_xy_m[1] + j_c * self.cell_m
        d = float(self.distance_m[i_c, j_c])
        if not math.isfinite(d):
            d = 1e3  # walked into a blocked cell or a pocket the region cannot be reached from
        return d + math.hypot(x - cx, y - cy)


def build_floor_guide(body_checker: CollisionChecker, q_stand: np.ndarray, base_height_m: float, region: ReachRegion,
                      start_xy_m: tuple[float, float], margin_m: float = 1.0, cell_m: float = DEFAULT_CELL_M,
                      ) -> FloorGuide:
    """The guide over the box around the start and the target (plus ``margin_m``)."""
    tx, ty = region.target_xy_m
    lo = np.minimum(start_xy_m, (tx, ty)) - margin_m
    hi = np.maximum(start_xy_m, (tx, ty)) + margin_m
    nx = int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1
    ny = int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1
    if nx * ny > MAX_CELLS:
        away_m = math.hypot(tx - start_xy_m[0], ty - start_xy_m[1])
        raise PlannerError(f"the start {tuple(round(v, 2) for v in start_xy_m)} is {away_m:.1f} m from the target: "
                           f"the floor's grid would need {nx * ny:,} cells (at most {MAX_CELLS:,}); "
                           "start the robot nearer the target")
    xs = lo[0] + np.arange(nx) * cell_m
    ys = lo[1] + np.arange(ny) * cell_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    blocked = np.ones((nx, ny), dtype=bool)
    for yaw in _HEADINGS:
        hit = body_checker.collides_at_each(q_stand, planar_poses(X.ravel(), Y.ravel(), base_height_m, yaw))
        blocked &= hit.reshape(nx, ny)
    free = ~blocked
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, weights = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):  # 8-connected, each pair once
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        a = idx[i0:i1, j0:j1].ravel()
        b = idx[i0 + di:i1 + di, j0 + dj:j1 + dj].ravel()
        ok = free.ravel()[a] & free.ravel()[b]
        rows.append(a[ok])
        cols.append(b[ok])
        weights.append(np.full(int(ok.sum()), cell_m * math.hypot(di, dj)))
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(nx * ny, nx * ny)).tocsr()
    cells = np.column_stack([X.ravel(), Y.ravel()])
    goal = free & ((region.distances_to(cells) == 0.0) & region.approachable(cells)).reshape(nx, ny)
    distance = np.full((nx, ny), np.inf)
    if goal.any():
        dist = dijkstra(graph, directed=False, indices=idx[goal], min_only=True)
        distance = dist.reshape(nx, ny)
    distance[blocked] = np.inf
    return FloorGuide(np.array([xs[0], ys[0]]), cell_m, distance, blocked)
