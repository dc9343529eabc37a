"""A lake study's results: one row per solved target set, the Fig. 8 table, the files people
download (CSV, Parquet) and the figure."""

from __future__ import annotations

import csv
import io
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from shared.planning.baselines import BASELINES
from shared.planning.evaluate import METHODS

__all__ = [
    "ROW_FIELDS",
    "lake_gain_m",
    "lakes_geojson",
    "study_csv",
    "study_figure",
    "study_parquet",
    "study_rows",
    "study_summary",
]

ROW_FIELDS = (
    "lake_index",
    "lake",
    "set",
    "targets",
    "pinch_edges",
    "windy_edges",
    "solver_status",
    "instance_id",
    "policy_id",
    "privileged_cost_m",
    *(f"{m}_{what}" for m in METHODS for what in ("cost_m", "regret_m", "relative_regret")),
    *(f"{m}_seconds" for m in METHODS),
    "graph_seconds",
)
"""The columns of the study's table, in order (costs and regrets in metres of travel)."""

LABELS = {"pcctp": "PCCTP-AO*", "greedy": "greedy", "tsp": "optimistic TSP", "cr": "cyclic routing"}


def study_rows(lakes: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The flat table: one row per solved target set, lakes in their study order."""
    rows = []
    for lake in sorted(lakes, key=lambda lk: int(lk["index"])):
        for entry in lake.get("sets", []):
            if entry.get("status") != "ok":
                continue
            row = {"lake_index": lake["index"], "lake": lake["name"], **entry}
            rows.append({name: row.get(name) for name in ROW_FIELDS})
    return rows


def lake_gain_m(lake: dict[str, Any]) -> float | None:
    """How much less PCCTP sails than the best baseline on each of the lake's target sets,
    on average (m): the colour of the lake on the study's map."""
    gains = [
        min(entry[f"{b}_cost_m"] for b in BASELINES) - entry["pcctp_cost_m"]
        for entry in lake.get("sets", [])
        if entry.get("status") == "ok"
    ]
    return round(statistics.fmean(gains), 1) if gains else None


def study_summary(lakes: list[dict[str, Any]], total: int) -> dict[str, Any]:
    """The seed paper's Fig. 8 as numbers: average expected regret (m) per method and number
    of targets, whether PCCTP is lowest at each, and its largest gain over the next-best."""
    rows = study_rows(lakes)
    by_targets: dict[int, list[dict[str, Any]]] = {}
    for row in rows:
        by_targets.setdefault(int(row["targets"]), []).append(row)
    table: list[dict[str, Any]] = []
    for targets, group in sorted(by_targets.items()):
        mean = {m: statistics.fmean(r[f"{m}_regret_m"] for r in group) for m in METHODS}
        next_best = min(BASELINES, key=lambda b: mean[b])
        next_cost = statistics.fmean(r[f"{next_best}_cost_m"] for r in group)
        gain = mean[next_best] - mean["pcctp"]
        table.append(
            {
                "targets": targets,
                "instances": len(group),
                **{f"{m}_mean_regret_m": round(mean[m], 1) for m in METHODS},
                "next_best": next_best,
                "gain_m": round(gain, 1),
                "gain_percent": round(100 * gain / next_cost, 2) if next_cost > 0 else 0.0,
                "pcctp_lowest": all(mean["pcctp"] <= mean[b] + 1e-6 for b in BASELINES),
            }
        )
    failed = [lk for lk in lakes if lk.get("status") == "failed"]
    seconds = [float(r["pcctp_seconds"]) for r in rows]
    best = max(table, key=lambda t: float(t["gain_m"]), default=None)
    return {
        "lakes": total,
        "lakes_done": len(lakes) - len(failed),
        "lakes_failed": len(failed),
        "instances": len(rows),
        "exact": sum(r["solver_status"] == "exact" for r in rows),
        "by_targets": table,
        "pcctp_lowest_everywhere": bool(table) and all(t["pcctp_lowest"] for t in table),
        "largest_gain": (
            None
            if best is None
            else {k: best[k] for k in ("targets", "next_best", "gain_m", "gain_percent")}
        ),
        "pcctp_seconds": (
            {
                "median": round(statistics.median(seconds), 4),
                "max": round(max(seconds), 4),
            }
            if seconds
            else None
        ),
        "failures": [
            {"lake_index": lk["index"], "lake": lk["name"], "reason": lk.get("reason", "")}
            for lk in failed
        ],
    }


def study_csv(rows: list[dict[str, Any]]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(ROW_FIELDS))
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def study_parquet(rows: list[dict[str, Any]], out: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {name: [row[name] for row in rows] for name in ROW_FIELDS}
    pq.write_table(pa.table(columns), out)
    return out


def study_figure(rows: list[dict[str, Any]], out: Path, title: str = "") -> Path:
    """Fig. 8 of the seed paper: average expected regret (m) by number of targets for every
    method (with its standard error), beside the distribution of PCCTP-AO*'s solve times."""
    import matplotlib.pyplot as plt
    import numpy as np

    from server.graph.figure import save_figure

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    for method in METHODS:
        by_t: dict[int, list[float]] = {}
        for row in rows:
            by_t.setdefault(int(row["targets"]), []).append(float(row[f"{method}_regret_m"]))
        ts = sorted(by_t)
        means = [statistics.fmean(by_t[t]) for t in ts]
        errors = [
            statistics.stdev(by_t[t]) / len(by_t[t]) ** 0.5 if len(by_t[t]) > 1 else 0.0 for t in ts
        ]
        label = LABELS.get(method, method)
        left.errorbar(ts, means, yerr=errors, marker="o", capsize=3, label=label)
    left.set_xlabel("targets per set")
    left.set_ylabel("average expected regret (m)")
    left.set_title("regret against the privileged planner")
    left.grid(alpha=0.3)
    left.legend(title="method")
    seconds = [max(float(r["pcctp_seconds"]), 1e-4) for r in rows]
    if seconds:
        bins = np.logspace(np.log10(min(seconds)), np.log10(max(seconds)) + 1e-9, 20)
        right.hist(seconds, bins=bins, color="#1f77b4", label=f"{len(seconds)} target sets")
        right.set_xscale("log")
        right.legend()
    right.set_xlabel("PCCTP-AO* solve time (s)")
    right.set_ylabel("target sets")
    right.set_title("solve time")
    right.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out)


def lakes_geojson(lakes: list[dict[str, Any]]) -> dict[str, Any]:
    """The lakes as a FeatureCollection, each with its status and regret gain (m)."""
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": lake["outline"],
                "properties": {
                    "index": lake["index"],
                    "name": lake["name"],
                    "status": lake["status"],
                    "reason": lake.get("reason"),
                    "gain_m": lake_gain_m(lake),
                },
            }
            for lake in sorted(lakes, key=lambda lk: int(lk["index"]))
        ],
    }
