"""How long a scientist waits between clicking *Plan* and seeing the policy.

A real `voyageur server serve` (embedded SQLite, local job workers) in a child process on
loopback, the demo's synthetic lake fetched into an imagery run, and a mission planned as the
web map does it: save the mission, start the plan job, poll it every 100 ms, then fetch what
the policy page draws (policy, instance, graph, branches). The first plan of new points is
reported apart. The timed ones follow a scientist editing: `think_s` (2 s by default) after
each answer, one target dragged about 15 m and *Plan* again, so no plan repeats the last.
Each plan's time is split by the job's own timestamps into waiting for a worker, the work
(graph, solve), and getting the answer back.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from shared.errors import VoyageurError
from shared.net import free_port

__all__ = ["bench_plan_latency", "spread_targets"]

POLL_S = 0.1
"""How often the web map polls a job in its first seconds (`web/src/api.js`)."""


def spread_targets(water: Path, start: Sequence[float], n: int) -> list[list[float]]:
    """`n` points on sure water (probability >= 0.95), each as far as it can be from the
    start and the points before it: a survey that covers the lake."""
    from server.imagery.rasters import read_probability

    probability, grid = read_probability(water)
    rows, cols = np.nonzero(np.nan_to_num(probability) >= 0.95)
    points = np.column_stack([rows, cols]).astype(float)
    if len(points) < n:
        raise VoyageurError(f"{water} has {len(points)} sure-water pixels, fewer than {n}")
    nearest = np.hypot(*(points - np.array(grid.to_pixel(*start))).T)
    picks = []
    for _ in range(n):
        i = int(np.argmax(nearest))
        picks.append(i)
        nearest = np.minimum(nearest, np.hypot(*(points - points[i]).T))
    lons, lats = grid.to_lonlat(points[picks, 0] + 0.5, points[picks, 1] + 0.5)
    return [[round(a, 7), round(b, 7)] for a, b in zip(lons, lats, strict=True)]


def _seconds(a: str, b: str) -> float:
    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def _spread(values: list[float]) -> dict[str, float]:
    return {
        "median_s": round(statistics.median(values), 3),
        "p95_s": round(float(np.percentile(values, 95, method="nearest")), 3),
        "min_s": round(min(values), 3),
        "max_s": round(max(values), 3),
    }


class _Site:
    """The server and the lake the plans are made on."""

    def __init__(self, folder: Path, warm_job_process: bool) -> None:
        from server.api.security import TokenSpec, issue_tokens
        from server.imagery.synthetic import write_synthetic_lake

        self.lake = write_synthetic_lake(folder / "lake", size=300, scenes=12, seed=3, canal=True)
        data = folder / "server"
        data.mkdir()
        self.data = data
        url = f"sqlite:///{data / 'voyageur.db'}"
        token = issue_tokens(url, {"planner": TokenSpec("plan latency", "planner")})["planner"]
        port = free_port()
        env = {
            **os.environ,
            "VOYAGEUR_DATA_DIR": str(data),
            "VOYAGEUR_CATALOG_ROOTS": json.dumps([str(folder / "lake")]),
            "VOYAGEUR_WARM_JOB_PROCESS": "1" if warm_job_process else "0",
        }
        self.log = open(folder / "server.log", "ab")  # noqa: SIM115 (the child writes it)
        self.process = subprocess.Popen(
            [sys.executable, "-m", "voyageur", "server", "serve", "--port", str(port)],
            env=env,
            stdout=self.log,
            stderr=self.log,
        )
        self.client = httpx.Client(
            base_url=f"http://127.0.0.1:{port}",
            headers={"Authorization": f"Bearer {token}"},
            timeout=60,
        )
        deadline = time.monotonic() + 90
        while True:
            try:
                if self.client.get("/healthz").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise VoyageurError(f"the server did not start; see {folder / 'server.log'}")
            time.sleep(0.2)

    def close(self) -> None:
        self.client.close()
        self.process.terminate()
        self.process.wait(30)
        self.log.close()

    def wait(self, job_id: int, poll_s: float | None = None) -> dict[str, Any]:
        while True:
            job: dict[str, Any] = self.client.get(f"/v1/jobs/{job_id}").json()
            if job["status"] in {"succeeded", "failed", "cancelled"}:
                if job["status"] != "succeeded":
                    raise VoyageurError(f"job {job_id} {job['status']}: {job['error']}")
                return job
            time.sleep(POLL_S if poll_s is None else poll_s)

    def imagery(self) -> tuple[int, int, Path]:
        """An area over the lake and its imagery run: (area, run, water probability file)."""
        c = self.client
        area = c.post("/v1/areas", json={"name": "Plan latency", "bbox": self.lake.truth["bbox"]})
        area.raise_for_status()
        area_id = area.json()["id"]
        job = c.post(
            f"/v1/areas/{area_id}/imagery-jobs",
            json={
                "years": [2019, 2020, 2021, 2022],
                "max_cloud_cover": 90,
                "catalog": str(self.lake.catalog),
            },
        ).json()
        run_id = int(self.wait(job["id"], 0.3)["result"]["imagery_run_id"])
        (water,) = self.data.rglob("water_probability.tif")
        return area_id, run_id, water


def _plan_once(site: _Site, mission: dict[str, Any], run_id: int) -> dict[str, float]:
    """One click: save, plan, poll, fetch the page's data; seconds, whole and in parts."""
    c = site.client
    mission_id = mission["id"]
    body = {k: v for k, v in mission.items() if k != "id"}
    began = time.perf_counter()
    c.put(f"/v1/missions/{mission_id}", json=body).raise_for_status()
    job = c.post(f"/v1/missions/{mission_id}/plan-jobs", json={"imagery_run_id": run_id})
    job.raise_for_status()
    done = site.wait(job.json()["id"])
    answered = time.perf_counter()
    policy_id = done["result"]["policy_id"]
    policy = c.get(f"/v1/policies/{policy_id}").json()
    paths = [
        f"/v1/instances/{policy['instance_id']}",
        f"/v1/graphs/{policy['graph_id']}",
        f"/v1/policies/{policy_id}/branches.geojson",
    ]
    with ThreadPoolExecutor(len(paths)) as pool:  # the page asks for these together
        for response in pool.map(c.get, paths):
            response.raise_for_status()
    ended = time.perf_counter()
    return {
        "total": ended - began,
        "queued": _seconds(done["created_at"], done["started_at"]),
        "work": _seconds(done["started_at"], done["finished_at"]),
        "fetch": ended - answered,
        "graph": float(done["result"]["graph"]["seconds"]),
        "solve": float(done["result"]["seconds"]),
    }


def bench_plan_latency(
    target_counts: Sequence[int] = (3, 12),
    runs: int = 10,
    *,
    think_s: float = 2.0,
    warm_job_process: bool = True,
    progress: Callable[[str], None] = lambda message: None,
) -> dict[str, Any]:
    """Seconds from *Plan* to the policy's data in hand, per number of targets; `think_s`
    between an answer and the next click (a scientist dragging a marker)."""
    folder = Path(tempfile.mkdtemp(prefix="voyageur-plan-latency-"))
    progress("starting the server and fetching the lake's imagery")
    site = _Site(folder, warm_job_process)
    out: dict[str, Any] = {
        "runs": runs,
        "think_s": think_s,
        "warm_job_process": warm_job_process,
        "targets": {},
    }
    try:
        area_id, run_id, water = site.imagery()
        truth = site.lake.truth
        rng = np.random.default_rng(0)
        for n in target_counts:
            targets = truth["targets"][:n] if n <= 3 else spread_targets(water, truth["start"], n)
            mission = {
                "area_id": area_id,
                "name": f"{n} targets",
                "start": truth["start"],
                "targets": targets,
            }
            made = site.client.post("/v1/missions", json=mission)
            made.raise_for_status()
            mission["id"] = made.json()["id"]
            first = _plan_once(site, mission, run_id)  # new points: no path is known yet
            progress(f"{n} targets: first plan {first['total']:.2f} s")
            samples = []
            for i in range(runs):  # then as a scientist edits: one target dragged ~15 m
                time.sleep(think_s)
                moved = [list(t) for t in targets]
                k = i % n
                moved[k] = [moved[k][0] + rng.uniform(-2e-4, 2e-4), moved[k][1]]
                plan = _plan_once(site, {**mission, "targets": moved}, run_id)
                samples.append(plan)
                progress(f"{n} targets: plan {i + 1} of {runs}, {plan['total']:.2f} s")
            out["targets"][str(n)] = {
                "first_plan_s": round(first["total"], 3),
                **_spread([s["total"] for s in samples]),
                "parts_median_s": {
                    part: round(statistics.median(s[part] for s in samples), 3)
                    for part in ("queued", "work", "graph", "solve", "fetch")
                },
            }
    finally:
        site.close()
    return out
