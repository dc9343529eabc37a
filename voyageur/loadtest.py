"""Load test of the API on loopback: a real server process, many concurrent clients.

Bounded in count and time, and only ever aimed at 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Coroutine
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import httpx
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Instance, Policy
from shared.net import free_port
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.solve import solve

__all__ = ["bench_policy_reads"]

T = TypeVar("T")


def _run_apart(work: Coroutine[Any, Any, T]) -> T:
    """`asyncio.run(work)` on a thread of its own: the caller may already run an event loop
    (a notebook, or a test process that drives a browser with Playwright)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, work).result()


def _seed(url: str, instance: PcctpInstance) -> tuple[str, int]:
    migrate(url)
    engine = make_engine(url)
    result = solve(instance)
    assert result.policy is not None and result.statistics is not None
    with session_scope(sessionmaker(engine)) as s:
        token = create_token(s, "load test", "viewer")
        row = Instance(
            name="load test",
            document=instance.model_dump(mode="json"),
            targets=len(instance.targets),
            stochastic_edges=len(instance.stochastic_edges),
        )
        s.add(row)
        s.flush()
        policy = Policy(
            instance_id=row.id,
            status=result.status.value,
            expected_cost=result.expected_cost or 0.0,
            lower_bound=result.lower_bound or 0.0,
            document=result.policy,
            statistics=result.statistics.as_dict(),
        )
        s.add(policy)
        s.flush()
        policy_id = policy.id
    engine.dispose()
    return token, policy_id


async def _clients(
    base: str, path: str, token: str, clients: int, requests_per_client: int
) -> list[float]:
    latencies: list[float] = []
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(
        base_url=base, limits=limits, timeout=30, headers={"Authorization": f"Bearer {token}"}
    ) as client:

        async def one() -> None:
            for _ in range(requests_per_client):
                began = time.perf_counter()
                response = await client.get(path)
                latencies.append(time.perf_counter() - began)
                response.raise_for_status()

        await asyncio.gather(*(one() for _ in range(clients)))
    return latencies


def _wrk(url: str, token: str, clients: int, duration_s: float) -> dict[str, Any]:
    """Drive the load with wrk (C, two threads): the client costs little next to the server."""
    run = subprocess.run(
        [
            "wrk",
            "-t2",
            f"-c{clients}",
            f"-d{duration_s:g}s",
            "--latency",
            "-H",
            f"Authorization: Bearer {token}",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=duration_s + 60,
        check=True,
    )
    units = {"us": 0.001, "ms": 1.0, "s": 1000.0}

    def ms(text: str) -> float:
        for unit in ("us", "ms", "s"):
            if text.endswith(unit):
                return round(float(text[: -len(unit)]) * units[unit], 3)
        return float(text)

    found: dict[str, Any] = {"latency_ms": {}}
    names = {"50%": "median", "90%": "p90", "99%": "p99"}
    for line in run.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in names:
            found["latency_ms"][names[parts[0]]] = ms(parts[1])
        elif parts[:1] == ["Latency"] and len(parts) >= 4:  # avg, stdev, max
            found["latency_ms"]["max"] = ms(parts[3])
        elif line.startswith("Requests/sec:"):
            found["requests_per_s"] = float(parts[1])
        elif "requests in" in line:
            found["requests"] = int(parts[0])
        elif "Non-2xx" in line:
            found["errors"] = int(parts[-1])
    return found


def bench_policy_reads(
    instance: PcctpInstance,
    *,
    clients: int = 50,
    requests_per_client: int = 40,
    server_workers: int = 2,
    use_wrk: bool = True,
    duration_s: float = 10.0,
) -> dict[str, Any]:
    """GET one stored policy from `clients` concurrent clients; latency percentiles.

    The load comes from wrk when it is installed (Debian package `wrk`), otherwise from an
    asyncio httpx client, which on two cores costs more CPU than the server it measures.
    """
    data_dir = Path(tempfile.mkdtemp(prefix="voyageur-load-"))
    url = f"sqlite:///{data_dir / 'voyageur.db'}"
    token, policy_id = _seed(url, instance)
    port = free_port()
    env = {**os.environ, "VOYAGEUR_DATA_DIR": str(data_dir), "VOYAGEUR_WORKERS": "0"}
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "server.app:create_app",
            "--factory",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--workers",
            str(server_workers),
            "--log-level",
            "warning",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        path = f"/v1/policies/{policy_id}"
        _run_apart(_clients(base, path, token, clients, 2))  # warm up
        if use_wrk and shutil.which("wrk"):
            return {
                "tool": "wrk",
                "clients": clients,
                "server_workers": server_workers,
                **_wrk(base + path, token, clients, duration_s),
            }
        began = time.perf_counter()
        latencies = _run_apart(_clients(base, path, token, clients, requests_per_client))
        elapsed = time.perf_counter() - began
    finally:
        server.terminate()
        server.wait(10)
    ordered = sorted(latencies)

    def pct(q: float) -> float:
        return round(1000 * ordered[min(len(ordered) - 1, int(q * len(ordered)))], 2)

    return {
        "requests": len(latencies),
        "clients": clients,
        "server_workers": server_workers,
        "latency_ms": {
            "median": round(1000 * statistics.median(latencies), 2),
            "p90": pct(0.90),
            "p99": pct(0.99),
            "max": pct(1.0),
        },
        "requests_per_s": round(len(latencies) / elapsed, 1),
    }
