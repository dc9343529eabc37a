"""Load tests of the API on loopback: a real server process, many concurrent clients.

`bench_api` seeds a database (SQLite, or a throwaway PostgreSQL database) through the
server's own routes, starts `uvicorn` on 127.0.0.1 and loads one route family at a time:

- `policy`: GET of a stored policy;
- `states`: GET of an execution's state history (the seeded states, one page);
- `areas`: GET of the area list;
- `live`: WebSocket watchers of one execution while a boat posts a state a second; each
  watcher's delay from the post to its receipt.

HTTP load comes from wrk (Debian package `wrk`), a closed loop: each of the `clients`
connections sends its next request when the last is answered, so the throughput and the
client count fix the latency. While it runs a probe asks another route every 0.2 s, to show
that one route's crowd starves no other; when it ends the first request's latency is taken.

Bounded in count and time, and only ever aimed at 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Coroutine, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import httpx
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from server.db.models import Instance, Policy
from shared.errors import ConfigError
from shared.net import free_port
from shared.planning.instance import Instance as PcctpInstance
from shared.planning.solve import solve

__all__ = [
    "FAMILIES",
    "Seeded",
    "api_server",
    "bench_api",
    "bench_database",
    "bench_policy_reads",
    "seed_policy",
    "seed_routes",
]

T = TypeVar("T")
FAMILIES = ("policy", "states", "areas", "live")
PROBE_EVERY_S = 0.2


def _run_apart(work: Coroutine[Any, Any, T]) -> T:
    """`asyncio.run(work)` on a thread of its own: the caller may already run an event loop
    (a notebook, or a test process that drives a browser with Playwright)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, work).result()


def _percentiles(seconds: list[float]) -> dict[str, float]:
    """Median, p90, p99 and max of latencies in seconds, as milliseconds."""
    if not seconds:
        return {}
    ordered = sorted(seconds)

    def pct(q: float) -> float:
        return round(1000 * ordered[min(len(ordered) - 1, int(q * len(ordered)))], 2)

    return {
        "median": round(1000 * statistics.median(ordered), 2),
        "p90": pct(0.90),
        "p99": pct(0.99),
        "max": round(1000 * ordered[-1], 2),
    }


# --- the database --------------------------------------------------------------------------


@contextmanager
def bench_database(url: str | None) -> Iterator[tuple[str, Path]]:
    """A fresh database and data directory for one bench run, removed afterwards.

    SQLite (`url` None) lives in the data directory; for a PostgreSQL URL a database of its
    own is created beside the one named, and dropped at the end."""
    data_dir = Path(tempfile.mkdtemp(prefix="voyageur-load-"))
    if url is None or url.startswith("sqlite"):
        try:
            yield f"sqlite:///{data_dir / 'voyageur.db'}", data_dir
        finally:
            shutil.rmtree(data_dir, ignore_errors=True)
        return
    base = make_url(url)
    if not base.drivername.startswith("postgresql"):
        raise ConfigError(f"--database-url: {base.drivername} is not SQLite or PostgreSQL")
    name = f"voyageur_bench_{uuid.uuid4().hex[:8]}"
    admin = create_engine(base, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as exc:
        raise ConfigError(f"--database-url: cannot create a database there ({exc})") from None
    try:
        yield base.set(database=name).render_as_string(hide_password=False), data_dir
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()
        shutil.rmtree(data_dir, ignore_errors=True)


@dataclass(frozen=True)
class Seeded:
    """What a bench run loads: its tokens and the rows its routes read."""

    tokens: dict[str, str]
    policy_id: int
    execution_id: int = 0

    def header(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}


def seed_policy(url: str, instance: PcctpInstance) -> Seeded:
    """Tokens and a solved policy, written as a plan job writes them."""
    migrate(url)
    engine = make_engine(url)
    result = solve(instance)
    assert result.policy is not None and result.statistics is not None
    with session_scope(sessionmaker(engine)) as s:
        tokens = {role: create_token(s, f"load {role}", role) for role in ("viewer", "admin")}
        tokens["operator"] = create_token(s, "load operator", "operator")
        tokens["boat"] = create_token(s, "load boat", "boat", boat="LOAD-1")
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
    return Seeded(tokens, policy_id)


def _state(seq: int, now: dt.datetime) -> dict[str, Any]:
    """A state as a boat sailing the example lake sends it."""
    return {
        "seq": seq,
        "time_utc": (now + dt.timedelta(seconds=seq)).isoformat(),
        "lon": 7.05 + 1e-5 * (seq % 500),
        "lat": 46.2 + 1e-5 * (seq % 700),
        "heading_rad": 0.5,
        "speed_mps": 1.2,
        "node": "1",
        "edge_states": {"1-2": "ambiguous"},
        "timer_edge": "1-2",
        "timer_remaining_s": 100.0,
        "mode": "running",
    }


def seed_routes(client: httpx.Client, seeded: Seeded, states: int, areas: int) -> Seeded:
    """A boat, its execution with `states` states, and `areas` areas, through the API."""
    admin, operator = seeded.header("admin"), seeded.header("operator")
    client.post("/v1/boats", json={"name": "LOAD-1"}, headers=admin).raise_for_status()
    made = client.post(
        "/v1/executions", json={"boat": "LOAD-1", "policy_id": seeded.policy_id}, headers=operator
    )
    made.raise_for_status()
    execution_id = int(made.json()["id"])
    now = dt.datetime.now(dt.UTC)
    for first in range(0, states, 500):
        batch = [_state(seq, now) for seq in range(first, min(states, first + 500))]
        client.post(
            f"/v1/executions/{execution_id}/states",
            json={"states": batch},
            headers=seeded.header("boat"),
        ).raise_for_status()
    for i in range(areas):
        west = 7.0 + 0.01 * i
        client.post(
            "/v1/areas",
            json={"name": f"load area {i}", "bbox": [west, 46.1, west + 0.01, 46.2]},
            headers=admin,
        ).raise_for_status()
    return Seeded(seeded.tokens, seeded.policy_id, execution_id)


# --- the server ----------------------------------------------------------------------------


def _rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (uvicorn's workers), in MB."""
    total_kb, todo = 0, [pid]
    while todo:
        current = todo.pop()
        try:
            status = Path(f"/proc/{current}/status").read_text()
            children = Path(f"/proc/{current}/task/{current}/children").read_text().split()
        except OSError:
            continue
        for line in status.splitlines():
            if line.startswith("VmRSS:"):
                total_kb += int(line.split()[1])
        todo.extend(int(c) for c in children)
    return round(total_kb / 1024, 1)


@contextmanager
def api_server(
    url: str, data_dir: Path, processes: int = 1, settings: dict[str, str] | None = None
) -> Iterator[tuple[str, int]]:
    """`uvicorn server.app:create_app` on a free loopback port: (base URL, pid). `settings`:
    more `VOYAGEUR_` variables for it."""
    port = free_port()
    env = {
        **os.environ,
        "VOYAGEUR_DATA_DIR": str(data_dir),
        "VOYAGEUR_DATABASE_URL": url,
        "VOYAGEUR_WORKERS": "0",
        **(settings or {}),
    }
    server = subprocess.Popen(
        [
            *(sys.executable, "-m", "uvicorn", "server.app:create_app", "--factory"),
            *("--host", "127.0.0.1", "--port", str(port), "--workers", str(processes)),
            *("--log-level", "warning"),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise RuntimeError("the server did not start within 60 s")
            time.sleep(0.2)
        yield base, server.pid
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:  # stuck in its shutdown: requests still waiting
            server.kill()
            server.wait(10)


# --- HTTP load -----------------------------------------------------------------------------


def _wrk(url: str, token: str, clients: int, duration_s: float) -> dict[str, Any]:
    """Drive the load with wrk (C, two threads): the client costs little next to the server."""
    run = subprocess.run(
        [
            *("wrk", "-t2", f"-c{clients}", f"-d{duration_s:g}s", "--latency", "--timeout", "10s"),
            *("-H", f"Authorization: Bearer {token}", url),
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

    found: dict[str, Any] = {"latency_ms": {}, "errors": 0, "timeouts": 0}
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
            found["errors"] += int(parts[-1])
        elif "Socket errors" in line:  # connect N, read N, write N, timeout N
            counts = [int(p.rstrip(",")) for p in parts if p.rstrip(",").isdigit()]
            found["errors"] += sum(counts[:3])
            found["timeouts"] = counts[3] if len(counts) > 3 else 0
    return found


class _Probe:
    """Asks one route every `PROBE_EVERY_S` while another is loaded: its slowest answer."""

    def __init__(self, url: str, headers: dict[str, str]) -> None:
        self.url, self.headers = url, headers
        self.latencies: list[float] = []
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with httpx.Client(timeout=30, headers=self.headers) as client:
            while not self._stop.is_set():
                began = time.perf_counter()
                try:
                    ok = client.get(self.url).status_code == 200
                except httpx.HTTPError:
                    ok = False
                self.latencies.append(time.perf_counter() - began)
                self.failures += not ok
                self._stop.wait(PROBE_EVERY_S)

    def __enter__(self) -> _Probe:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(60)

    def summary(self) -> dict[str, Any]:
        return {"requests": len(self.latencies), "failures": self.failures} | {
            "latency_ms": _percentiles(self.latencies)
        }


def _first_after(url: str, headers: dict[str, str], timeout_s: float = 30) -> float | None:
    """Milliseconds of the first request after a load, on a fresh connection; None when it
    had no answer within `timeout_s` (a server locked up)."""
    began = time.perf_counter()
    try:
        httpx.get(url, headers=headers, timeout=timeout_s).raise_for_status()
    except httpx.HTTPError:
        return None
    return round(1000 * (time.perf_counter() - began), 1)


# --- WebSocket watchers --------------------------------------------------------------------


async def _watchers(
    base: str, seeded: Seeded, watchers: int, posts: int, first_seq: int
) -> dict[str, Any]:
    """`watchers` streams of one execution; a state posted a second `posts` times; each
    watcher's delay from a post's answer to its receipt of that state."""
    import websockets

    url = base.replace("http://", "ws://") + f"/v1/executions/{seeded.execution_id}/live"
    posted: dict[int, float] = {}
    delays: list[float] = []
    received = [0] * watchers
    ready = asyncio.Event()
    connected = 0

    async def watch(i: int) -> None:
        nonlocal connected
        async with websockets.connect(
            f"{url}?after_seq={first_seq - 1}", open_timeout=60, max_size=2**24
        ) as socket:
            await socket.send(json.dumps({"token": seeded.tokens["viewer"]}))
            connected += 1
            if connected == watchers:
                ready.set()
            while received[i] < posts:
                state = json.loads(await asyncio.wait_for(socket.recv(), timeout=30))
                seq = int(state["seq"])
                if seq in posted:
                    delays.append(time.perf_counter() - posted[seq])
                received[i] += 1

    async def post() -> None:
        await asyncio.wait_for(ready.wait(), timeout=120)
        await asyncio.sleep(1.0)  # every watcher past its history
        now = dt.datetime.now(dt.UTC)
        async with httpx.AsyncClient(base_url=base, timeout=30) as client:
            for k in range(posts):
                seq = first_seq + k
                answer = await client.post(
                    f"/v1/executions/{seeded.execution_id}/states",
                    json={"states": [_state(seq, now)]},
                    headers=seeded.header("boat"),
                )
                answer.raise_for_status()
                posted[seq] = time.perf_counter()
                await asyncio.sleep(1.0)

    tasks = [asyncio.create_task(watch(i)) for i in range(watchers)]
    results = await asyncio.gather(post(), *tasks, return_exceptions=True)
    failed = [r for r in results if isinstance(r, BaseException)]
    return {
        "watchers": watchers,
        "posts": posts,
        "deliveries": len(delays),
        "missed": watchers * posts - sum(min(r, posts) for r in received),
        "failed_watchers": len(failed),
        "first_failure": repr(failed[0])[:200] if failed else None,
        "delay_ms": _percentiles(delays),
    }


# --- the bench -----------------------------------------------------------------------------


def bench_api(
    instance: PcctpInstance,
    *,
    families: tuple[str, ...] = FAMILIES,
    clients: tuple[int, ...] = (16, 200),
    database_url: str | None = None,
    server_processes: int = 1,
    duration_s: float = 10.0,
    states: int = 300,
    posts: int = 10,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Each route family at each client count against one server: latency, errors, the
    probe on another route, the first request after, and the server's memory."""
    if shutil.which("wrk") is None:
        raise ConfigError("the HTTP load comes from wrk: apt-get install wrk")
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        raise ConfigError(f"unknown route families {unknown}; choose from {list(FAMILIES)}")
    runs: list[dict[str, Any]] = []
    with bench_database(database_url) as (url, data_dir):
        seeded = seed_policy(url, instance)
        with api_server(url, data_dir, server_processes) as (base, pid):
            with httpx.Client(base_url=base, timeout=60) as client:
                seeded = seed_routes(client, seeded, states, areas=20)
            viewer = seeded.header("viewer")
            paths = {
                "policy": f"/v1/policies/{seeded.policy_id}",
                "states": f"/v1/executions/{seeded.execution_id}/states",
                "areas": "/v1/areas",
            }
            next_seq = states
            for family in families:
                for count in clients:
                    if family == "live":
                        result = _run_apart(_watchers(base, seeded, count, posts, next_seq))
                        next_seq += posts
                    else:
                        probe_path = paths["policy" if family == "areas" else "areas"]
                        with _Probe(base + probe_path, viewer) as probe:
                            result = _wrk(
                                base + paths[family], seeded.tokens["viewer"], count, duration_s
                            )
                        result["probe"] = {"route": probe_path} | probe.summary()
                        result["first_after_ms"] = _first_after(base + probe_path, viewer)
                    result = {"family": family, "clients": count} | result
                    result["server_rss_mb"] = _rss_mb(pid)
                    runs.append(result)
                    if on_result is not None:
                        on_result(result)
    return {
        "database": make_url(url).get_backend_name(),
        "server_processes": server_processes,
        "states_stored": states,
        "duration_s": duration_s,
        "runs": runs,
    }


def bench_policy_reads(
    instance: PcctpInstance, *, clients: int = 50, server_workers: int = 2, duration_s: float = 10
) -> dict[str, Any]:
    """GET one stored policy from `clients` concurrent clients (`voyageur bench api` with
    the policy family alone)."""
    result = bench_api(
        instance,
        families=("policy",),
        clients=(clients,),
        server_processes=server_workers,
        duration_s=duration_s,
        states=0,
    )
    run: dict[str, Any] = result["runs"][0]
    return run | {"server_workers": server_workers}
