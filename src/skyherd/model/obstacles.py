"""Static obstacles of the environment: polygons, discs, walls with gaps and the arena's bounding box.

An ``ObstacleMap`` is the blocked part of the plane. Discs are kept exact (centre and radius), every other
obstacle is a shapely polygon (convex or not). The one query every layer asks is the clearance of points,
vectorised over all of them: ``clearance(points)`` is the signed distance from each point to the blocked
set (negative inside an obstacle), so a robot's disc of radius epsilon at reference point q touches an
obstacle when ``clearance(q) < epsilon``.

The worlds count contacts with it, the aerial robot's planner checks predicted robots against it, and
MuJoCo builds static geoms from ``convex_pieces()``. Geometry is shapely 2's (GEOS): ``shapely.distance``
and ``shapely.contains_xy`` on arrays of points, no per-point Python loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import ScenarioError

Array = NDArray[np.float64]

CLEARANCE_CELL = 0.5
"""Cell of the grid (m) on which ``ObstacleMap.nearest`` remembers the polygons' distance."""

HALF_CELL_DIAGONAL = CLEARANCE_CELL / math.sqrt(2.0)
"""The farthest a point is from its cell's centre (m)."""

GRID_CELLS_MAX = 4_000_000
"""Largest such grid (cells); a larger map measures every point."""

DISC_SEGMENTS = 32
"""Vertices per quarter circle when a disc is drawn as a polygon (figures, physics, the planner)."""


def wall_gaps(
    start: Sequence[float], end: Sequence[float], thickness: float, gaps: Sequence[Sequence[float]] = ()
) -> list[tuple[float, float, float, float, float]]:
    """The gaps of a wall as (x, y, width, thickness, normal angle), for ``ObstacleMap.gaps``."""
    p0, p1 = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    u = (p1 - p0) / float(np.hypot(*(p1 - p0)))
    normal = float(np.arctan2(u[0], -u[1]))
    out = []
    for c, w in gaps:
        x, y = p0 + float(c) * u
        out.append((float(x), float(y), float(w), float(thickness), normal))
    return out


def wall_pieces(
    start: Sequence[float], end: Sequence[float], thickness: float, gaps: Sequence[Sequence[float]] = ()
) -> list[Any]:
    """A straight wall from ``start`` to ``end`` of ``thickness``, with openings.

    Each gap is (centre, width), the centre measured along the wall from ``start`` (m). Returns the wall's
    solid pieces as rectangles (shapely polygons).
    """
    p0, p1 = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    length = float(np.hypot(*(p1 - p0)))
    if length <= 0:
        raise ScenarioError("a wall needs start != end")
    if thickness <= 0:
        raise ScenarioError(f"a wall's thickness must be positive, got {thickness}")
    cuts = sorted((float(c) - 0.5 * float(w), float(c) + 0.5 * float(w)) for c, w in gaps)
    for lo, hi in cuts:
        if hi <= lo or lo < 0 or hi > length:
            raise ScenarioError(
                f"a wall's gap ({(lo + hi) / 2:g}, {hi - lo:g}) must have a positive width and lie within "
                f"the wall's length {length:g} m"
            )
    for (_, h0), (l1, _) in pairwise(cuts):
        if l1 < h0:
            raise ScenarioError("a wall's gaps overlap")
    solid, at = [], 0.0
    for lo, hi in [*cuts, (length, length)]:
        if lo > at:
            solid.append((at, lo))
        at = hi
    u = (p1 - p0) / length
    n = np.array([-u[1], u[0]]) * (0.5 * thickness)
    out = []
    for a, b in solid:
        pa, pb = p0 + a * u, p0 + b * u
        out.append(shapely.Polygon([pa - n, pb - n, pb + n, pa + n]))
    return out


def frame(lo: Sequence[float], hi: Sequence[float], thickness: float = 0.5) -> Any:
    """The bounding box as an obstacle: a band of ``thickness`` outside [lo, hi] (a polygon with a hole)."""
    x0, y0 = (float(v) for v in lo)
    x1, y1 = (float(v) for v in hi)
    if not (x1 > x0 and y1 > y0):
        raise ScenarioError(f"a bounding box needs min < max in x and y, got {list(lo)} and {list(hi)}")
    inner = shapely.box(x0, y0, x1, y1)
    return inner.buffer(thickness, join_style="mitre").difference(inner)


@dataclass(frozen=True)
class ObstacleMap:
    """The blocked part of the plane: exact discs (``centers``, ``radii``) and polygons."""

    polygons: tuple[Any, ...] = ()
    """shapely Polygons (convex or not, possibly with holes: the bounding box is one)."""
    centers: Array = field(default_factory=lambda: np.empty((0, 2)))
    radii: Array = field(default_factory=lambda: np.empty(0))
    gaps: tuple[tuple[float, float, float, float, float], ...] = ()
    """Openings of the walls, each (x, y of its centre, its width, the wall's thickness, the angle of the
    wall's normal): what a planner may try to pass."""
    _union: Any = field(default=None, init=False, repr=False, compare=False)
    _near: dict[float, Any] = field(default_factory=dict, init=False, repr=False, compare=False)
    _grid: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = np.asarray(self.centers, dtype=float).reshape(-1, 2)
        r = np.asarray(self.radii, dtype=float).reshape(-1)
        if c.shape[0] != r.shape[0]:
            raise ScenarioError(f"{c.shape[0]} disc centres but {r.shape[0]} radii")
        if np.any(~np.isfinite(c)) or np.any(~np.isfinite(r)) or np.any(r <= 0):
            raise ScenarioError("disc obstacles need finite centres and positive radii")
        for p in self.polygons:
            if not (isinstance(p, shapely.Polygon) and p.is_valid and p.area > 0):
                raise ScenarioError(
                    f"an obstacle polygon is not a valid polygon with area ({shapely.is_valid_reason(p)})"
                )
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "radii", r)
        union = shapely.union_all(list(self.polygons)) if self.polygons else None
        if union is not None:
            shapely.prepare(union)
        object.__setattr__(self, "_union", union)

    @property
    def empty(self) -> bool:
        return not self.polygons and self.radii.size == 0

    def __len__(self) -> int:
        return len(self.polygons) + int(self.radii.size)

    def clearance(self, points: ArrayLike) -> Array:
        """Signed distance (m) from each of the (N, 2) points to the nearest obstacle, negative inside one;
        +inf on an empty map."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        out = self._disc_clearance(p)
        if self._union is not None:
            x, y = p[:, 0], p[:, 1]
            pts = shapely.points(x, y)
            d = shapely.distance(self._union, pts)
            inside = shapely.contains_xy(self._union, x, y)
            if inside.any():
                d[inside] = -shapely.distance(self._union.boundary, pts[inside])
            out = np.minimum(out, d)
        return out

    def _disc_clearance(self, p: Array) -> Array:
        """|p - c| - r to the nearest disc of each point (+inf without discs); (N, D) in blocks to bound the
        memory."""
        out = np.full(p.shape[0], np.inf)
        for s in range(0, p.shape[0], 4096) if self.radii.size else ():
            blk = p[s : s + 4096]
            d = np.sqrt(((blk[:, None, :] - self.centers[None, :, :]) ** 2).sum(axis=2)) - self.radii
            out[s : s + 4096] = d.min(axis=1)
        return out

    def nearest(self, points: ArrayLike, epsilon: float) -> tuple[float, int]:
        """(the smallest ``clearance`` of the points, how many have a clearance below ``epsilon``), the same
        numbers as from ``clearance(points)``; the polygons' distance is measured only for the points that
        can be the nearest or touch. The others are bounded by the distance from the centre of their cell
        of a ``CLEARANCE_CELL`` grid over the map (measured once per cell) less or plus half the cell's
        diagonal."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if p.shape[0] == 0:
            return math.inf, 0
        cell = self._cell_distances(p)
        if cell is None:
            c = self.clearance(p)
            return float(c.min()), int(np.count_nonzero(c < epsilon))
        discs = self._disc_clearance(p)
        half = HALF_CELL_DIAGONAL
        best = float(np.fmin(discs, cell + half).min())  # off the grid (NaN): the discs only
        # a point whose polygons' distance is at least max(epsilon, best) neither touches nor is the nearest
        cand = ~(cell - half >= max(epsilon, best))
        exact = self.clearance(p[cand])
        rest = discs[~cand]
        low = min(
            float(exact.min()) if exact.size else math.inf, float(rest.min()) if rest.size else math.inf
        )
        return low, int(np.count_nonzero(exact < epsilon) + np.count_nonzero(rest < epsilon))

    def _cell_distances(self, p: Array) -> Array | None:
        """The polygons' distance from the centre of each point's grid cell (NaN off the grid, which covers
        the map's bounds and a cell more); None without polygons or for a map too large for a grid."""
        grid = self._cell_grid()
        if grid is None:
            return None
        ij = np.round(p / CLEARANCE_CELL).astype(np.int64) - self._grid["origin"]
        on = (ij[:, 0] >= 0) & (ij[:, 0] < grid.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < grid.shape[1])
        out = np.full(p.shape[0], np.nan)
        i, j = ij[on, 0], ij[on, 1]
        d = grid[i, j]
        new = np.isnan(d)
        if new.any():
            centres = (np.stack([i[new], j[new]], axis=1) + self._grid["origin"]) * CLEARANCE_CELL
            d[new] = shapely.distance(self._union, shapely.points(centres))
            grid[i[new], j[new]] = d[new]
        out[on] = d
        return out

    def _cell_grid(self) -> Array | None:
        """The grid of the polygons' distances from cell centres (NaN: not measured yet), made on first use;
        None without polygons or for a map too large for a grid."""
        if self._union is None:
            return None
        grid: Array | None = self._grid.get("d")
        if grid is None:
            x0, y0, x1, y1 = (float(v) for v in shapely.bounds(self._union))
            i0, j0 = math.floor(x0 / CLEARANCE_CELL) - 1, math.floor(y0 / CLEARANCE_CELL) - 1
            ni, nj = math.ceil(x1 / CLEARANCE_CELL) + 2 - i0, math.ceil(y1 / CLEARANCE_CELL) + 2 - j0
            if ni * nj > GRID_CELLS_MAX:
                return None
            grid = np.full((ni, nj), np.nan)
            self._grid.update(d=grid, origin=(i0, j0))
        return grid

    def polygon_distance_floor(self, point: ArrayLike) -> float:
        """A lower bound on the distance from one point to the polygons, from the same grid as ``nearest``:
        its cell centre's distance less half the cell's diagonal (+inf without polygons, -inf off the
        grid)."""
        x, y = (float(v) for v in np.asarray(point, dtype=float).reshape(2))
        return self.polygon_distance_floor_xy(x, y)

    def polygon_distance_floor_xy(self, x: float, y: float) -> float:
        """``polygon_distance_floor`` of the point (x, y)."""
        if self._union is None:
            return math.inf
        grid = self._cell_grid()
        if grid is None:
            return -math.inf
        i0, j0 = self._grid["origin"]
        i, j = round(x / CLEARANCE_CELL) - i0, round(y / CLEARANCE_CELL) - j0
        if not (0 <= i < grid.shape[0] and 0 <= j < grid.shape[1]):
            return -math.inf
        d = float(grid[i, j])
        if math.isnan(d):
            d = float(
                shapely.distance(
                    self._union, shapely.Point((i + i0) * CLEARANCE_CELL, (j + j0) * CLEARANCE_CELL)
                )
            )
            grid[i, j] = d
        return d - HALF_CELL_DIAGONAL

    def clearance_within(self, points: ArrayLike, within: float) -> Array:
        """``clearance`` of the points nearer than ``within`` (m) to an obstacle, exact; ``within`` for the
        others (their clearance is at least that). Far points cost one prepared containment test each
        instead of a distance: for the many predicted robots of a plan's check."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        out = np.full(p.shape[0], float(within))
        if self.empty:
            return out
        near = np.zeros(p.shape[0], dtype=bool)
        if self.radii.size:
            for s in range(0, p.shape[0], 4096):
                blk = p[s : s + 4096]
                d = np.sqrt(((blk[:, None, :] - self.centers[None, :, :]) ** 2).sum(axis=2)) - self.radii
                near[s : s + 4096] |= d.min(axis=1) < within
        if self._union is not None:
            grown = self._near.get(within)
            if grown is None:
                grown = self._union.buffer(within, quad_segs=4)
                shapely.prepare(grown)
                self._near[within] = grown
            near |= shapely.contains_xy(grown, p[:, 0], p[:, 1])
        if near.any():
            out[near] = np.minimum(self.clearance(p[near]), within)
        return out

    def geometry(self, grow: float = 0.0) -> Any:
        """The whole blocked set as one shapely geometry, discs as polygons that contain the exact disc,
        every obstacle grown by ``grow`` (m) [default none]."""
        parts = list(self.polygons)
        if self.radii.size:
            # a polygon of k vertices around a circle of radius r/cos(pi/k) contains the circle
            k = 4 * DISC_SEGMENTS
            scale = 1.0 / np.cos(np.pi / k)
            parts += list(
                shapely.buffer(shapely.points(self.centers), self.radii * scale, quad_segs=DISC_SEGMENTS)
            )
        if not parts:
            return shapely.GeometryCollection()
        geom = shapely.union_all(parts)
        return geom.buffer(grow, quad_segs=8) if grow > 0 else geom

    def convex_pieces(self) -> list[Array]:
        """Every polygon obstacle as convex pieces (each an (K, 2) array of its vertices, counter-clockwise):
        the polygon itself when convex, else its constrained Delaunay triangles. For static physics geoms."""
        out: list[Array] = []
        for p in self.polygons:
            if p.interiors or not p.equals(p.convex_hull):
                pieces = list(shapely.get_parts(shapely.constrained_delaunay_triangles(p)))
            else:
                pieces = [p]
            for piece in pieces:
                ring = shapely.orient_polygons(piece).exterior.coords
                out.append(np.asarray(ring, dtype=float)[:-1])
        return out

    def bounds(self) -> tuple[float, float, float, float] | None:
        """(xmin, ymin, xmax, ymax) of every obstacle, or None on an empty map."""
        if self.empty:
            return None
        b = shapely.bounds(self.geometry())
        return (float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def random_discs(
    rng: np.random.Generator,
    count: int,
    radius: tuple[float, float],
    region: tuple[float, float, float, float],
    gap: float,
    keep_out: Any = None,
    tries: int = 20000,
    restarts: int = 4,
) -> tuple[Array, Array]:
    """``count`` discs with radii uniform in ``radius``, centres uniform in ``region`` (xmin, ymin, xmax,
    ymax), at least ``gap`` apart (edge to edge) and ``gap`` from ``keep_out`` (a shapely geometry), by
    rejection. Discs placed one by one can leave no room for the last: then the placement starts again,
    from the same stream (up to ``restarts`` times; a map that fits at once is unchanged by them). Raises
    ScenarioError if they do not fit in ``tries`` draws of any attempt."""
    x0, y0, x1, y1 = region
    most = 0
    for _attempt in range(restarts + 1):  # sequential placement can wedge itself: start again, same stream
        centers: list[Array] = []
        radii: list[float] = []
        for _ in range(tries):
            if len(radii) == count:
                break
            c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            r = float(rng.uniform(*radius))
            if centers:
                d = np.hypot(*(np.asarray(centers) - c).T) - np.asarray(radii) - r
                if d.min() < gap:
                    continue
            if keep_out is not None and shapely.distance(keep_out, shapely.Point(c)) < r + gap:
                continue
            centers.append(c)
            radii.append(r)
        if len(radii) == count:
            return np.asarray(centers, dtype=float).reshape(-1, 2), np.asarray(radii, dtype=float)
        most = max(most, len(radii))
    raise ScenarioError(
        f"only {most} of {count} random discs fit in the region {list(region)} with gap {gap} m "
        f"({restarts + 1} attempts of {tries} draws)"
    )
