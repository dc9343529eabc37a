"""What the boats found of the uncertain passages, and the probabilities learnt from it.

Every state a boat sends carries its passages' states. When one turns traversable or blocked
(an attempt decided it, or an operator marked it), the server stores one observation for that
execution and passage, with its date, its season and the middle of its waterway. A watchdog's
*undecided* end is not stored: the boat saw nothing.

A passage is found again on a later lake graph of the same lake, whose node ids differ, by
place: an observation belongs to a stochastic edge when it lies within `match_m` of the
middle of the edge's waterway. Instances without coordinates match by their own id and edge
only. Plans then take each passage's Beta posterior (`shared.planning.learning`).
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Iterable, Mapping
from typing import Any

from shapely.geometry import LineString
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.branches import edge_paths
from server.db.models import (
    Execution,
    Instance,
    LakeGraphRecord,
    PassageObservation,
    Policy,
)
from shared.geo import LocalFrame
from shared.messages import ExecutionState
from shared.planning.learning import Observation, Posterior, season_of

__all__ = [
    "evidence_for",
    "passage_midpoints",
    "passages_report",
    "record_observations",
]

Key = tuple[str, str]
LonLat = tuple[float, float]


def _uncertain(document: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """The instance's stochastic edges (a learnt one by its satellite estimate)."""
    return [
        e
        for e in document["edges"]
        if float(e.get("p_block_satellite", e.get("p_block", 0)) or 0) > 0
    ]


def passage_midpoints(
    document: Mapping[str, Any], geojson: Mapping[str, Any] | None
) -> dict[Key, LonLat]:
    """The middle of each stochastic edge's waterway (WGS84): halfway along its path in the
    lake graph's GeoJSON, else between its endpoints; edges without coordinates are left out."""
    nodes = {str(n["id"]): n for n in document["nodes"]}
    paths = edge_paths(geojson)
    out: dict[Key, LonLat] = {}
    for edge in _uncertain(document):
        key = (str(edge["u"]), str(edge["v"]))
        path = paths.get(frozenset((edge["u"], edge["v"])))
        if path and len(path) >= 2:
            frame = LocalFrame(*path[0])
            line = LineString([frame.to_xy(lon, lat) for lon, lat in path])
            middle = line.interpolate(0.5, normalized=True)
            out[key] = frame.to_lonlat(middle.x, middle.y)
            continue
        a, b = nodes.get(key[0], {}), nodes.get(key[1], {})
        if all(n.get("lon") is not None and n.get("lat") is not None for n in (a, b)):
            out[key] = ((a["lon"] + b["lon"]) / 2, (a["lat"] + b["lat"]) / 2)
    return out


def _graph_geojson(session: Session, instance_id: int) -> dict[str, Any] | None:
    geojson: dict[str, Any] | None = session.scalar(
        select(LakeGraphRecord.geojson).where(LakeGraphRecord.instance_id == instance_id)
    )
    return geojson


def record_observations(
    session: Session, execution: Execution, states: Iterable[ExecutionState]
) -> int:
    """Store what these states decided of the execution's passages (those not stored yet);
    the number stored."""
    decided: dict[str, ExecutionState] = {}
    for state in sorted(states, key=lambda s: s.seq):
        for edge, value in state.edge_states.items():
            if value in ("traversable", "blocked") and edge not in state.undecided_edges:
                decided.setdefault(edge, state)
    if not decided:
        return 0
    known = set(
        session.scalars(
            select(PassageObservation.edge).where(PassageObservation.execution_id == execution.id)
        )
    )
    fresh = {e: s for e, s in decided.items() if e not in known}
    if not fresh:
        return 0
    policy = session.get(Policy, execution.policy_id)
    assert policy is not None
    instance = session.get(Instance, policy.instance_id)
    assert instance is not None
    middles = passage_midpoints(instance.document, _graph_geojson(session, instance.id))
    for edge, state in fresh.items():
        u, _, v = edge.partition("-")
        lon, lat = middles.get((u, v)) or middles.get((v, u)) or (None, None)
        when = state.time_utc if state.time_utc.tzinfo else state.time_utc.replace(tzinfo=dt.UTC)
        session.add(
            PassageObservation(
                execution_id=execution.id,
                instance_id=instance.id,
                edge=edge,
                outcome=state.edge_states[edge],
                lon=lon,
                lat=lat,
                observed_at=when,
                season=season_of(when, lat if lat is not None else state.lat),
            )
        )
    return len(fresh)


def _matching(
    session: Session,
    instance_id: int,
    middles: Mapping[Key, LonLat],
    keys: Iterable[Key],
    match_m: float,
) -> dict[Key, list[PassageObservation]]:
    """Each passage's observations: by place within `match_m` where it has one, by its own
    instance and edge name otherwise."""
    out: dict[Key, list[PassageObservation]] = {k: [] for k in keys}
    placed = {k: middles[k] for k in out if k in middles}
    if placed:
        lons = [p[0] for p in placed.values()]
        lats = [p[1] for p in placed.values()]
        pad_lat = match_m / 111_000.0
        pad_lon = pad_lat / max(0.05, math.cos(math.radians(sum(lats) / len(lats))))
        near = session.scalars(
            select(PassageObservation).where(
                PassageObservation.lon.between(min(lons) - pad_lon, max(lons) + pad_lon),
                PassageObservation.lat.between(min(lats) - pad_lat, max(lats) + pad_lat),
            )
        ).all()
        for row in near:
            assert row.lon is not None and row.lat is not None
            # The nearest passage within reach takes it (two passages never share one).
            best, best_d = None, match_m
            for key, (lon, lat) in placed.items():
                x, y = LocalFrame(lon, lat).to_xy(row.lon, row.lat)
                d = math.hypot(x, y)
                if d <= best_d:
                    best, best_d = key, d
            if best is not None:
                out[best].append(row)
    unplaced = [k for k in out if k not in placed]
    if unplaced:
        rows = session.scalars(
            select(PassageObservation).where(PassageObservation.instance_id == instance_id)
        ).all()
        names = {f"{u}-{v}": (u, v) for u, v in unplaced} | {
            f"{v}-{u}": (u, v) for u, v in unplaced
        }
        for row in rows:
            if row.edge in names:
                out[names[row.edge]].append(row)
    for rows_of in out.values():
        rows_of.sort(key=lambda r: r.observed_at)
    return out


def _observation(row: PassageObservation) -> Observation:
    if row.outcome == "blocked":
        return Observation("blocked", row.observed_at, row.season, row.execution_id)
    return Observation("traversable", row.observed_at, row.season, row.execution_id)


def evidence_for(
    session: Session,
    document: Mapping[str, Any],
    geojson: Mapping[str, Any] | None,
    match_m: float,
    instance_id: int = 0,
) -> dict[Key, list[Observation]]:
    """The observations of each stochastic edge of an instance document (for
    `learned_document`)."""
    keys = [(str(e["u"]), str(e["v"])) for e in _uncertain(document)]
    middles = passage_midpoints(document, geojson)
    found = _matching(session, instance_id, middles, keys, match_m)
    return {k: [_observation(r) for r in rows] for k, rows in found.items() if rows}


def passages_report(
    session: Session, instance: Instance, strength: float, match_m: float
) -> list[dict[str, Any]]:
    """Per uncertain passage of a stored instance: the satellite's estimate, what this
    instance was planned with, every observation, and the posterior now and after each
    observation."""
    document = instance.document
    geojson = _graph_geojson(session, instance.id)
    middles = passage_midpoints(document, geojson)
    edges = _uncertain(document)
    keys = [(str(e["u"]), str(e["v"])) for e in edges]
    found = _matching(session, instance.id, middles, keys, match_m)
    report = []
    for edge, key in zip(edges, keys, strict=True):
        satellite = float(edge.get("p_block_satellite", edge["p_block"]))
        observations = [_observation(r) for r in found[key]]
        prior = Posterior(satellite, strength)
        now = prior.after(observations)
        lo, hi = now.interval(0.9)
        report.append(
            {
                "u": edge["u"],
                "v": edge["v"],
                "kind": edge.get("kind"),
                "middle": list(middles[key]) if key in middles else None,
                "p_block_satellite": satellite,
                "p_block_planned": float(edge["p_block"]),
                "p_block_now": now.mean,
                "interval_90": [lo, hi],
                "blocked": now.blocked,
                "open": now.open,
                "history": prior.history(observations),
                "observations": [
                    {**o.as_dict(), "edge": r.edge, "instance_id": r.instance_id}
                    for o, r in zip(observations, found[key], strict=True)
                ],
            }
        )
    return report
