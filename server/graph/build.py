"""From a water-probability raster to a stochastic lake graph (seed paper Section III-C).

Arrays and a grid in, a PCCTP instance and geotagged paths out; no files here.

1. Water above `deterministic_threshold` is always there; between `stochastic_threshold` and
   it, water may or may not be there.
2. *Pinch points* are the shortest paths through uncertain water between two stretches of
   shore: they join separate water bodies, or they short-cut a long way round (metrically close,
   topologically far). Their blocking probability is one minus the least water probability on
   the path. Candidates closer than `pinch_cluster_m` are one cluster (single linkage, what
   DBSCAN does with one sample per core) and the shortest of each cluster is kept.
3. Water at least `windy_distance_m` from any shore is the windy area; an edge across it is a
   windy edge that may be impassable in wind (a small blocking probability), with the sheltered
   way round kept as a deterministic alternative.
4. Nodes are the start, the targets (snapped onto sure water) and the ends of stochastic edges;
   edges are shortest paths over sure water between every pair (8-connected, in metres),
   smoothed by random shortcutting with line-of-sight checks. Stochastic edges that shorten no
   distance between nodes are dropped.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import rasterio.features
from pydantic import ConfigDict, Field
from rasterio.warp import transform_geom
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import mapping, shape
from shapely.ops import unary_union
from skimage.draw import line as draw_line
from skimage.graph import MCP_Geometric

from server.errors import GraphError
from server.graph.cache import PathCache
from server.imagery.grid import Grid
from shared.inputs import StrictInput

__all__ = ["GraphParameters", "LakeGraph", "build_graph", "snap_points"]

EIGHT = np.ones((3, 3), dtype=bool)
WINDY_PENALTY = 20.0
"""Relative cost of open water when looking for the sheltered way round a windy crossing."""
Pixel = tuple[int, int]


class GraphParameters(StrictInput):
    """Declared, typed graph-building parameters (a stored job carries them as a dict)."""

    model_config = ConfigDict(extra="forbid")

    deterministic_threshold: float = Field(0.9, gt=0, lt=1)
    stochastic_threshold: float = Field(0.5, gt=0, lt=1)
    windy_distance_m: float = Field(200.0, gt=0, description="distance from shore")
    windy_p_block: float = Field(0.1, ge=0, lt=1, description="0 disables windy edges")
    max_windy_edges: int = Field(4, ge=0, strict=True)
    snap_radius_m: float = Field(150.0, gt=0, description="how far a point may be off water")
    shortcut_ratio: float = Field(2.0, gt=1, description="way round / through, at least")
    shortcut_saving_m: float = Field(200.0, ge=0)
    pinch_cluster_m: float = Field(
        60.0, gt=0, description="pinch points closer than this are one (single linkage)"
    )
    min_body_pixels: int = Field(
        9, ge=1, strict=True, description="smaller water bodies are ignored"
    )
    smoothing_iterations: int = Field(60, ge=0, strict=True)
    seed: int = Field(0, strict=True)


@dataclass
class GraphEdge:
    u: int
    v: int
    cost: float
    kind: str  # "deterministic", "pinch" or "windy"
    p_block: float
    pixels: list[Pixel]


@dataclass
class LakeGraph:
    """The stochastic lake graph: nodes (pixels and roles), edges with their paths."""

    grid: Grid
    nodes: list[dict[str, Any]]
    edges: list[GraphEdge]
    start: int
    targets: list[int]
    deterministic: npt.NDArray[np.bool_]
    windy_area: npt.NDArray[np.bool_]
    pinch_candidates: int = 0
    notes: list[str] = field(default_factory=list)

    def instance(self) -> dict[str, Any]:
        """The PCCTP instance (FORMAT.md), with coordinates, kinds and paths as extra keys."""
        return {
            "nodes": [
                {
                    "id": n["id"],
                    "x": n["x"],
                    "y": n["y"],
                    "lon": n["lon"],
                    "lat": n["lat"],
                    "role": n["role"],
                }
                for n in self.nodes
            ],
            "edges": [
                {
                    "u": e.u,
                    "v": e.v,
                    "cost": round(e.cost, 2),
                    "kind": e.kind,
                    **({"p_block": round(e.p_block, 4)} if e.p_block > 0 else {}),
                }
                for e in self.edges
            ],
            "start": self.start,
            "targets": self.targets,
            "crs": self.grid.crs.to_string(),
        }

    def geojson(self) -> dict[str, Any]:
        """Nodes and geotagged edge paths in WGS84."""
        features: list[dict[str, Any]] = []
        for n in self.nodes:
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "Point", "coordinates": [n["lon"], n["lat"]]},
                    "properties": {"id": n["id"], "role": n["role"]},
                }
            )
        for e in self.edges:
            rows = [p[0] for p in e.pixels]
            cols = [p[1] for p in e.pixels]
            lons, lats = self.grid.to_lonlat(rows, cols)
            features.append(
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "LineString",
                        "coordinates": [
                            [round(a, 7), round(b, 7)] for a, b in zip(lons, lats, strict=True)
                        ],
                    },
                    "properties": {
                        "u": e.u,
                        "v": e.v,
                        "cost_m": round(e.cost, 2),
                        "kind": e.kind,
                        "p_block": round(e.p_block, 4),
                    },
                }
            )
        windy = self.windy_geometry()
        if windy is not None:
            features.append(
                {"type": "Feature", "geometry": windy, "properties": {"kind": "windy_area"}}
            )
        return {"type": "FeatureCollection", "features": features}

    def windy_geometry(self) -> dict[str, Any] | None:
        """Open water far from shore (where wind may close a crossing), as WGS84 GeoJSON."""
        if not self.windy_area.any():
            return None
        mask = self.windy_area.astype(np.uint8)
        parts = [
            shape(g)
            for g, value in rasterio.features.shapes(
                mask, mask=mask > 0, transform=self.grid.transform
            )
            if value == 1
        ]
        outline = unary_union(parts).simplify(self.grid.resolution_m)
        geometry: dict[str, Any] = transform_geom(
            self.grid.crs, "EPSG:4326", mapping(outline), precision=7
        )
        return geometry


def _px(q: Any) -> Pixel:
    return int(q[0]), int(q[1])


def _line(a: Pixel, b: Pixel) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Pixels of the segment a-b (Bresenham)."""
    rr, cc = draw_line(a[0], a[1], b[0], b[1])  # type: ignore[no-untyped-call]
    return rr, cc


def _length_m(pixels: list[Pixel], res: float) -> float:
    a = np.asarray(pixels, dtype=float)
    return float(np.hypot(*np.diff(a, axis=0).T).sum() * res) if len(a) > 1 else 0.0


def _visible(passable: npt.NDArray[np.bool_], a: Pixel, b: Pixel) -> bool:
    rr, cc = _line(a, b)
    return bool(passable[rr, cc].all())


def smooth_path(
    pixels: list[Pixel],
    passable: npt.NDArray[np.bool_],
    rng: np.random.Generator,
    iterations: int,
) -> list[Pixel]:
    """Randomised shortcutting: replace stretches by straight segments that stay in water."""
    path = list(pixels)
    if len(path) <= 2:
        return path
    # Greedy pass: from each kept vertex jump to the farthest visible one.
    out = [path[0]]
    i = 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not _visible(passable, path[i], path[j]):
            j = max(i + 1, i + (j - i) // 2) if j - i > 8 else j - 1
        out.append(path[j])
        i = j
    path = out
    for _ in range(iterations):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False))
        if j - i >= 2 and _visible(passable, path[i], path[j]):
            path = path[: i + 1] + path[j:]
    return path


class _Paths:
    """Shortest paths over a passable mask, one Dijkstra per source (skimage's MCP)."""

    def __init__(
        self, passable: npt.NDArray[np.bool_], res: float, cost: npt.NDArray[Any] | None = None
    ) -> None:
        self.passable = passable
        self.res = res
        self.cost = np.where(passable, 1.0, np.inf) if cost is None else cost

    def from_source(
        self, source: list[Pixel], ends: list[Pixel]
    ) -> tuple[dict[Pixel, float], MCP_Geometric]:
        mcp = MCP_Geometric(self.cost, fully_connected=True)
        cum, _ = mcp.find_costs(starts=source, ends=ends or None, find_all_ends=True)
        return {e: float(cum[e]) * self.res for e in ends}, mcp


@dataclass(frozen=True)
class _Landing:
    """Where a point falls on the raster and the nearest sure-water pixel to it."""

    pixel: Pixel | None  # None: off the raster
    snapped: Pixel | None
    off_m: float

    @classmethod
    def of(cls, point: tuple[float, float], grid: Grid, nearest: npt.NDArray[np.int64]) -> _Landing:
        row, col = grid.to_pixel(*point)
        r, c = math.floor(row), math.floor(col)
        if not (0 <= r < nearest.shape[1] and 0 <= c < nearest.shape[2]):
            return cls(None, None, math.inf)
        nr, nc = int(nearest[0, r, c]), int(nearest[1, r, c])
        return cls((r, c), (nr, nc), math.hypot(nr - r, nc - c) * grid.resolution_m)

    def too_far(self, params: GraphParameters) -> str | None:
        """Why the point cannot be snapped, or None."""
        if self.pixel is None:
            return (
                "lies outside the water raster; choose a point inside the area or fetch a "
                "larger area"
            )
        if self.off_m > params.snap_radius_m:
            return (
                f"is {self.off_m:.0f} m from sure water, more than the snap radius of "
                f"{params.snap_radius_m:.0f} m; move it onto the lake"
            )
        return None


def _snap(
    point: tuple[float, float],
    name: str,
    grid: Grid,
    nearest: npt.NDArray[np.int64],
    params: GraphParameters,
) -> Pixel:
    landing = _Landing.of(point, grid, nearest)
    why = landing.too_far(params)
    if why is not None or landing.snapped is None:
        raise GraphError(f"{name} ({point[0]:.6f}, {point[1]:.6f}) {why}")
    return landing.snapped


def _sure_water(p: npt.NDArray[np.float32], params: GraphParameters) -> npt.NDArray[np.bool_]:
    """Water above the deterministic threshold, without specks smaller than min_body_pixels."""
    det = p > params.deterministic_threshold
    bodies, n_bodies = ndimage.label(det, structure=EIGHT)
    sizes = ndimage.sum_labels(det, bodies, index=np.arange(n_bodies + 1))
    det &= sizes[bodies] >= params.min_body_pixels
    if not det.any():
        raise GraphError(
            f"no water is sure (probability > {params.deterministic_threshold}) in this raster; "
            "check the area or lower deterministic_threshold"
        )
    return det


def snap_points(
    prob: npt.NDArray[np.float32],
    grid: Grid,
    points: list[tuple[float, float]],
    parameters: GraphParameters | dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Where each (lon, lat) lands on sure water, as the graph build would put it.

    For each point: `snapped` (lon, lat of the nearest sure-water pixel centre, or None when
    the point is off the raster), `off_m` (how far it moved), `probability` (water probability
    under the point), `ok` (within the snap radius) and `message` (what to do when not).
    """
    params = GraphParameters.model_validate(parameters or {})
    p = np.nan_to_num(prob, nan=0.0)
    det = _sure_water(p, params)
    _, nearest = ndimage.distance_transform_edt(~det, return_indices=True)
    out: list[dict[str, Any]] = []
    for lon, lat in points:
        landing = _Landing.of((lon, lat), grid, nearest)
        why = landing.too_far(params)
        if landing.pixel is None or landing.snapped is None:
            out.append(
                {
                    "point": [lon, lat],
                    "snapped": None,
                    "off_m": None,
                    "probability": None,
                    "ok": False,
                    "message": why,
                }
            )
            continue
        lons, lats = grid.to_lonlat([landing.snapped[0]], [landing.snapped[1]])
        if why is not None:
            message = why.removeprefix("is ")
        elif landing.off_m == 0:
            message = "on sure water"
        else:
            message = f"on land or uncertain water: moved {landing.off_m:.0f} m onto sure water"
        out.append(
            {
                "point": [lon, lat],
                "snapped": [lons[0], lats[0]],
                "off_m": round(landing.off_m, 1),
                "probability": round(float(p[landing.pixel]), 3),
                "ok": why is None,
                "message": message,
            }
        )
    return out


def _pinch_candidates(
    prob: npt.NDArray[np.float32],
    det: npt.NDArray[np.bool_],
    stoch: npt.NDArray[np.bool_],
    bodies: npt.NDArray[np.int32],
    params: GraphParameters,
    res: float,
) -> list[tuple[list[Pixel], float, str]]:
    """Shortest uncertain-water paths between separate stretches of shore: (path, p, kind)."""
    found: list[tuple[list[Pixel], float, str]] = []
    labels, n = ndimage.label(stoch, structure=EIGHT)
    det_paths = _Paths(det, res)
    for region in range(1, n + 1):
        zone = labels == region
        touching = ndimage.binary_dilation(zone, structure=EIGHT) & det
        contacts = np.argwhere(touching)
        if len(contacts) < 2:
            continue
        # Stretches of shore the region touches: contacts close together are one stretch.
        groups = _clusters(contacts, 2.5)
        if groups.max() < 1:
            continue
        stretches = [contacts[groups == g] for g in range(groups.max() + 1)]
        through = _Paths(zone | touching, res)
        for a, b in itertools.combinations(range(len(stretches)), 2):
            sa = [_px(q) for q in stretches[a]]
            sb = [_px(q) for q in stretches[b]]
            costs, mcp = through.from_source(sa, sb)
            end = min(costs, key=costs.__getitem__)
            length = costs[end]
            if not np.isfinite(length):
                continue
            path = [_px(q) for q in mcp.traceback(end)]
            inner = [p for p in path if stoch[p]]
            if not inner:
                continue
            p_block = 1.0 - float(np.nanmin([prob[p] for p in inner]))
            body_a, body_b = bodies[path[0]], bodies[path[-1]]
            if body_a != body_b:
                found.append((path, p_block, "join"))
                continue
            way_round, _ = det_paths.from_source([path[0]], [path[-1]])
            round_m = way_round[path[-1]]
            if round_m > params.shortcut_ratio * length and (
                round_m - length >= params.shortcut_saving_m
            ):
                found.append((path, p_block, "shortcut"))
    return found


@dataclass
class _Nodes:
    """The graph's nodes as they are found: one per pixel, each with its role (start, target,
    pinch, waypoint); asking again for a pixel gives the node already there."""

    pixels: list[Pixel] = field(default_factory=list)
    roles: list[str] = field(default_factory=list)

    def at(self, px: Pixel, role: str) -> int:
        if px in self.pixels:
            i = self.pixels.index(px)
            if self.roles[i] == "waypoint":
                self.roles[i] = role
            return i
        self.pixels.append(px)
        self.roles.append(role)
        return len(self.pixels) - 1

    def split(
        self, u: int, v: int, route: list[Pixel], kind: str, p_block: float, res: float
    ) -> tuple[GraphEdge, GraphEdge]:
        """`route` from u to v as two edges through a new waypoint near its middle, so that
        another edge between u and v can keep the pair (an instance has one edge per pair)."""
        route, mid = self._free_vertex(route)
        w = self.at(route[mid], "waypoint")
        first, second = route[: mid + 1], route[mid:]
        return (
            GraphEdge(u, w, _length_m(first, res), kind, p_block, first),
            GraphEdge(w, v, _length_m(second, res), kind, p_block, second),
        )

    def _free_vertex(self, route: list[Pixel]) -> tuple[list[Pixel], int]:
        """The route and the index of an inner vertex of it that is no node yet, the nearest
        to its middle. A node's pixel would not split the pair: two ways round from one node
        often turn at the same corner, and would give that node and the corner two edges.
        When every inner vertex is taken, a pixel on the longest segment is added."""
        taken = set(self.pixels)
        inner = sorted(range(1, len(route) - 1), key=lambda i: abs(i - len(route) // 2))
        for i in inner:
            if route[i] not in taken:
                return route, i
        segments = sorted(range(len(route) - 1), key=lambda k: -math.dist(route[k], route[k + 1]))
        for k in segments:
            rr, cc = _line(route[k], route[k + 1])
            on = [(int(r), int(c)) for r, c in zip(rr[1:-1], cc[1:-1], strict=True)]
            for j in sorted(range(len(on)), key=lambda j: abs(j - len(on) // 2)):
                if on[j] not in taken:
                    return [*route[: k + 1], on[j], *route[k + 1 :]], k + 1
        raise GraphError(
            f"no pixel is free to split the way between nodes at {route[0]} and {route[-1]}"
        )

    def rows(self, grid: Grid) -> list[dict[str, Any]]:
        """The nodes as the instance and the GeoJSON carry them: pixel, metres, degrees."""
        rows_, cols = [q[0] for q in self.pixels], [q[1] for q in self.pixels]
        xs, ys = grid.to_xy(rows_, cols)
        lons, lats = grid.to_lonlat(rows_, cols)
        return [
            {
                "id": i,
                "row": px[0],
                "col": px[1],
                "x": round(xs[i], 2),
                "y": round(ys[i], 2),
                "lon": round(lons[i], 7),
                "lat": round(lats[i], 7),
                "role": self.roles[i],
            }
            for i, px in enumerate(self.pixels)
        ]


@dataclass
class _Water:
    """The raster read once for every phase: sure water and its bodies, uncertain water, the
    windy area and what is sheltered from it."""

    p: npt.NDArray[Any]
    det: npt.NDArray[np.bool_]
    stoch: npt.NDArray[np.bool_]
    bodies: npt.NDArray[Any]
    windy: npt.NDArray[np.bool_]
    res: float

    @classmethod
    def read(cls, prob: npt.NDArray[np.float32], grid: Grid, params: GraphParameters) -> _Water:
        p = np.nan_to_num(prob, nan=0.0)
        det = _sure_water(p, params)
        bodies, _ = ndimage.label(det, structure=EIGHT)
        res = grid.resolution_m
        dist_to_shore = ndimage.distance_transform_edt(det) * res
        return cls(
            p=p,
            det=det,
            stoch=(p >= params.stochastic_threshold) & ~det,
            bodies=bodies,
            windy=dist_to_shore >= params.windy_distance_m,
            res=res,
        )


def build_graph(
    prob: npt.NDArray[np.float32],
    grid: Grid,
    start: tuple[float, float],
    targets: list[tuple[float, float]],
    parameters: GraphParameters | dict[str, Any] | None = None,
    cache: PathCache | None = None,
) -> LakeGraph:
    """Build the stochastic lake graph for a start and targets given as (lon, lat).

    In phases: the nodes (start, targets, the ends of pinch points), the shortest ways over
    sure water between them, the windy crossings worth a stochastic edge, then the pinch
    points that shorten some way between nodes. `cache` (`PathCache.open` on this raster
    and parameters) holds what an earlier build found; it is updated, not saved."""
    params = GraphParameters.model_validate(parameters or {})
    if params.stochastic_threshold >= params.deterministic_threshold:
        raise GraphError(
            "stochastic_threshold must be below deterministic_threshold (e.g. 0.5 and 0.9)"
        )
    if prob.shape != (grid.height, grid.width):
        raise GraphError(f"water raster is {prob.shape}, grid is {(grid.height, grid.width)}")
    cache = PathCache() if cache is None else cache
    water = _Water.read(prob, grid, params)
    _, nearest = ndimage.distance_transform_edt(~water.det, return_indices=True)
    start_px = _snap(start, "start", grid, nearest, params)
    target_px = [_snap(t, f"target {i + 1}", grid, nearest, params) for i, t in enumerate(targets)]
    if cache.pinches is None:  # they depend on the raster alone
        candidates = _pinch_candidates(
            water.p, water.det, water.stoch, water.bodies, params, water.res
        )
        cache.pinches = (_cluster_pinches(candidates, params, water.res), len(candidates))
    pinches, n_candidates = cache.pinches

    nodes = _Nodes()
    start_id = nodes.at(start_px, "start")
    target_ids: list[int] = []
    for i, px in enumerate(target_px):
        tid = nodes.at(px, "target")
        if tid == start_id:
            raise GraphError(f"target {i + 1} snaps onto the start; move it further away")
        if tid not in target_ids:
            target_ids.append(tid)
    pinch_ends = [(nodes.at(c[0][0], "pinch"), nodes.at(c[0][-1], "pinch")) for c in pinches]

    edges, crossings = _sure_water_edges(nodes, water, params, cache)
    edges += _windy_edges(crossings, nodes, water, params, cache)
    notes = _add_pinch_edges(pinches, pinch_ends, nodes, edges, water, params)

    rows = nodes.rows(grid)
    used = {e.u for e in edges} | {e.v for e in edges} | {start_id, *target_ids}
    if len(used) < len(rows):
        notes.append(f"{len(rows) - len(used)} pinch endpoints left unconnected")
    return LakeGraph(
        grid,
        rows,
        edges,
        start_id,
        target_ids,
        water.det,
        water.windy,
        pinch_candidates=n_candidates,
        notes=notes,
    )


def _clusters(points: npt.NDArray[Any], eps: float) -> npt.NDArray[np.int32]:
    """Labels 0, 1, ... of the groups of points linked by steps of at most `eps`, numbered in
    the order of their first point (the labels of DBSCAN with min_samples=1)."""
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    n = len(points)
    links = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(links, directed=False)
    found: npt.NDArray[np.int32] = np.asarray(labels, dtype=np.int32)
    return found


def _cluster_pinches(
    candidates: list[tuple[list[Pixel], float, str]], params: GraphParameters, res: float
) -> list[tuple[list[Pixel], float, str]]:
    """Pinch candidates clustered by their middles; the shortest of each is kept."""
    if not candidates:
        return []
    mids = np.array([c[0][len(c[0]) // 2] for c in candidates], dtype=float) * res
    clusters = _clusters(mids, params.pinch_cluster_m)
    return [
        min(
            (candidates[i] for i in np.flatnonzero(clusters == k)),
            key=lambda c: _length_m(c[0], res),
        )
        for k in range(clusters.max() + 1)
    ]


def _pair_rng(seed: int, a: Pixel, b: Pixel, salt: int = 0) -> np.random.Generator:
    """The smoothing's random numbers for the path between a and b: its own, so that a path
    is the same whichever other paths a build makes (and a cached one is what it would be)."""
    return np.random.default_rng([seed, salt, *a, *b])


def _sure_water_edges(
    nodes: _Nodes, water: _Water, params: GraphParameters, cache: PathCache
) -> tuple[list[GraphEdge], list[GraphEdge]]:
    """Shortest paths over sure water between every pair of nodes in one water body: the
    deterministic edges, and apart from them the ones that cross the windy area (when windy
    edges are asked for), for `_windy_edges` to weigh. A pair's path is searched from its
    smaller pixel, one search per pixel for the pairs `cache` does not hold."""
    det_paths = _Paths(water.det, water.res)
    px = nodes.pixels
    body = [water.bodies[q] for q in px]
    fresh = 0
    for i, a in enumerate(px):
        ends = [
            b for j, b in enumerate(px) if b > a and body[j] == body[i] and (a, b) not in cache.sure
        ]
        if not ends:
            continue
        fresh += len(ends)
        _, mcp = det_paths.from_source([a], ends)
        for b in ends:
            raw = [_px(q) for q in mcp.traceback(b)]
            cache.sure[(a, b)] = smooth_path(
                raw, water.det, _pair_rng(params.seed, a, b), params.smoothing_iterations
            )
    edges: list[GraphEdge] = []
    crossings: list[GraphEdge] = []
    windy_wanted = params.windy_p_block > 0 and params.max_windy_edges > 0
    for i in range(len(px)):
        for j in range(i + 1, len(px)):
            if body[j] != body[i]:
                continue
            path = PathCache.oriented(cache.sure, px[i], px[j])
            edge = GraphEdge(i, j, _length_m(path, water.res), "deterministic", 0.0, path)
            if windy_wanted and any(water.windy[q] for q in _densify(path)):
                crossings.append(edge)
            else:
                edges.append(edge)
    cache.searched += fresh
    cache.reused += len(edges) + len(crossings) - fresh
    return edges, crossings


def _windy_edges(
    crossings: list[GraphEdge],
    nodes: _Nodes,
    water: _Water,
    params: GraphParameters,
    cache: PathCache,
) -> list[GraphEdge]:
    """The crossings that save most over the sheltered way round become windy edges, each
    with its way round beside it; the rest stay deterministic. The way round avoids open
    water as far as it can (open water costs WINDY_PENALTY times more), so that nodes out in
    the open still have one."""
    if not crossings:
        return []
    res = water.res
    sheltered = water.det & ~water.windy
    shelter = _Paths(
        water.det, res, np.where(water.det, np.where(water.windy, WINDY_PENALTY, 1.0), np.inf)
    )
    # One search per smaller pixel, to all the crossings' other ends that the cache lacks:
    # Dijkstra's tree from a source is the same whichever ends it is asked for.
    pairs = [sorted((nodes.pixels[e.u], nodes.pixels[e.v])) for e in crossings]
    missing = [(a, b) for a, b in pairs if (a, b) not in cache.around]
    for a in dict.fromkeys(a for a, _ in missing):
        ends = [b for x, b in missing if x == a]
        _, tree = shelter.from_source([a], ends)
        for b in ends:
            raw = [_px(q) for q in tree.traceback(b)]
            cache.around[(a, b)] = smooth_path(
                raw,
                sheltered | _near(raw, water.det),
                _pair_rng(params.seed, a, b, salt=1),
                params.smoothing_iterations,
            )
    scored: list[tuple[float, GraphEdge, list[Pixel] | None]] = []
    for edge in crossings:
        around = PathCache.oriented(cache.around, nodes.pixels[edge.u], nodes.pixels[edge.v])
        exposed_direct = _windy_length(edge.pixels, water.windy, res)
        exposed_around = _windy_length(around, water.windy, res)
        if exposed_direct - exposed_around < params.windy_distance_m:
            scored.append((-math.inf, edge, None))  # no real shelter to be had
            continue
        scored.append((_length_m(around, res) - edge.cost, edge, around))
    scored.sort(key=lambda s: -s[0])
    edges: list[GraphEdge] = []
    for rank, (saving, edge, way_round) in enumerate(scored):
        if way_round is None or rank >= params.max_windy_edges or saving <= 0:
            # Not worth a stochastic edge (or no way round): use the crossing as it is.
            edges.append(edge)
            continue
        edge.kind, edge.p_block = "windy", params.windy_p_block
        edges.append(edge)
        edges.extend(nodes.split(edge.u, edge.v, way_round, "deterministic", 0.0, res))
    return edges


def _add_pinch_edges(
    pinches: list[tuple[list[Pixel], float, str]],
    ends: list[tuple[int, int]],
    nodes: _Nodes,
    edges: list[GraphEdge],
    water: _Water,
    params: GraphParameters,
) -> list[str]:
    """Add each pinch point that shortens some way between nodes to `edges` (an edge already
    between its ends goes through a waypoint instead); the notes on those dropped."""
    det_dist = _node_distances(len(nodes.pixels), edges)
    notes = []
    for (u, v), (path, p_block, kind) in zip(ends, pinches, strict=True):
        rng = _pair_rng(params.seed, path[0], path[-1], salt=2)
        smooth = smooth_path(path, water.det | water.stoch, rng, params.smoothing_iterations)
        cost = _length_m(smooth, water.res)
        if u == v or det_dist[u, v] <= cost:
            notes.append(f"dropped a {kind} pinch point ({cost:.0f} m) that shortens nothing")
            continue
        for k, other in enumerate(edges):
            if {other.u, other.v} == {u, v}:
                route = other.pixels if len(other.pixels) >= 3 else _densify(other.pixels)
                first, second = nodes.split(
                    other.u, other.v, route, other.kind, other.p_block, water.res
                )
                edges[k] = first
                edges.append(second)
                break
        edges.append(GraphEdge(u, v, cost, "pinch", min(max(p_block, 1e-3), 0.999), smooth))
    return notes


def _windy_length(path: list[Pixel], windy: npt.NDArray[np.bool_], res: float) -> float:
    """Metres of a polyline that lie over the windy area."""
    dense = _densify(path)
    return (
        sum(bool(windy[q]) for q in dense) * res * _length_m(path, res) / max(1.0, len(dense) * res)
    )


def _near(path: list[Pixel], det: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """The path's own pixels, so that smoothing may keep the stretches it could not avoid."""
    mask = np.zeros_like(det)
    rows, cols = zip(*path, strict=True)
    mask[list(rows), list(cols)] = True
    return mask & det


def _densify(path: list[Pixel]) -> list[Pixel]:
    out: list[Pixel] = []
    for a, b in itertools.pairwise(path):
        rr, cc = _line(a, b)
        out.extend(zip(rr.tolist(), cc.tolist(), strict=True))
    return out or list(path)


def _node_distances(n: int, edges: list[GraphEdge]) -> npt.NDArray[np.float64]:
    from scipy.sparse.csgraph import csgraph_from_dense, shortest_path

    dense = np.full((n, n), np.inf)
    for e in edges:
        if e.p_block == 0:
            dense[e.u, e.v] = dense[e.v, e.u] = min(dense[e.u, e.v], e.cost)
    dist: npt.NDArray[np.float64] = shortest_path(
        csgraph_from_dense(dense, null_value=np.inf), directed=False
    )
    return dist
