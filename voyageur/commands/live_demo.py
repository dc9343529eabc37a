"""`voyageur demo --serve`: the whole product on the embedded default, live.

The server (SQLite, local job workers, the web map) on loopback; a synthetic lake's scenes in
a local STAC catalogue; an area, an imagery run, a mission and its plan made through the
REST API as a scientist's clicks would; a boat registered and its execution package
downloaded with a boat token; then the simulated boat sails the policy, publishing over
Zenoh to the server, which stores the states and streams them to the live page. Operator
commands from the page reach the boat signed.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import uvicorn

from shared.errors import VoyageurError
from shared.net import free_port
from voyageur.console import err, progress_bar

__all__ = ["live_demo"]


def _wait_job(client: httpx.Client, job_id: int, what: str) -> dict[str, Any]:

    with progress_bar() as bar:
        task = bar.add_task(what, total=1.0)
        while True:
            job = client.get(f"/v1/jobs/{job_id}").json()
            bar.update(task, completed=job["progress"], description=f"{what}: {job['message']}")
            if job["status"] in {"succeeded", "failed", "cancelled"}:
                break
            time.sleep(0.3)
    if job["status"] != "succeeded":
        raise VoyageurError(f"the demo's {what} job {job['status']}: {job['error']}")
    return dict(job["result"])


@dataclass(frozen=True)
class _Planned:
    """What the scientist's clicks made: a mission, its policy, an execution for the boat."""

    mission_id: int
    policy_id: int
    execution_id: int
    command_key: str


def live_demo(
    out_dir: Path, port: int = 8000, speedup: float = 20.0, exit_when_done: bool = False
) -> dict[str, Any]:
    from onboard.comms.link import LinkOptions
    from onboard.comms.package import fetch_package
    from onboard.nodes.simulated import BoatRuntime, RuntimeOptions
    from server.imagery.synthetic import write_synthetic_lake
    from server.settings import Settings

    _check_port_free(port)  # before minutes of work, not after
    out_dir.mkdir(parents=True, exist_ok=True)
    lake = write_synthetic_lake(out_dir / "lake", size=300, scenes=12, seed=3, canal=True)
    boat_endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = Settings(
        data_dir=out_dir / "server",
        catalog_roots=[lake.catalog.parent.parent],
        zenoh_connect=[boat_endpoint],
        workers=1,
        job_poll_s=0.2,
    )
    stamp = time.strftime("%Y%m%d-%H%M%S")
    tokens = _tokens(settings, stamp)
    server, thread, url = _serve(settings, port)
    planned = _plan(url, tokens, lake.catalog, lake.truth)
    package_file = out_dir / "boat" / "package.json"
    package = fetch_package(url, tokens["boat"], planned.execution_id, package_file)

    live = f"{url}/map/?token={tokens['operator']}#/executions/{planned.execution_id}"
    # One line each, whatever the terminal's width: a link cut in two does not open.
    err.print(
        "\n[bold]The boat is sailing.[/] Open the live page (the link signs you in as an operator):"
    )
    err.print(f"  {live}", soft_wrap=True, highlight=False)
    policy_page = (
        f"{url}/map/?token={tokens['operator']}"
        f"#/missions/{planned.mission_id}/policies/{planned.policy_id}"
    )
    err.print(f"The policy:\n  {policy_page}", soft_wrap=True, highlight=False)
    err.print(f"Simulated time runs {speedup:g}x faster than yours. Ctrl-C stops the demo.\n")
    options = RuntimeOptions(
        LinkOptions(
            state_dir=out_dir / "boat" / f"execution-{planned.execution_id}",
            listen=(boat_endpoint,),
            mode="router",
            command_key=planned.command_key,
        ),
        seed=planned.execution_id,
        speedup=speedup,
    )
    outcome = BoatRuntime(package, options).run()
    err.print(
        f"[bold]Mission over[/]: {outcome['targets_visited']} of {outcome['targets_reachable']} "
        f"reachable targets, {outcome['distance_m'] / 1000:.2f} km; the boat kept within "
        f"{outcome['max_off_path_m']:.1f} m of the graph's water paths."
    )
    if not exit_when_done:
        err.print(f"The server keeps running at {url}/map/ — Ctrl-C to stop.")
        try:
            while thread.is_alive():
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
    server.should_exit = True
    thread.join(timeout=10)
    return {
        "execution_id": planned.execution_id,
        "live_page": live,
        "area_bbox": lake.truth["bbox"],
        **outcome,
    }


def _check_port_free(port: int) -> None:
    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            raise VoyageurError(
                f"port {port} on 127.0.0.1 is in use (another server?); choose one with --port"
            ) from None


def _tokens(settings: Any, stamp: str) -> dict[str, str]:
    """An operator's, an admin's and the boat's tokens, on the demo's migrated database."""
    from server.api.security import TokenSpec, issue_tokens

    return issue_tokens(
        settings.resolved_database_url,
        {
            "operator": TokenSpec(f"demo operator {stamp}", "operator"),
            "admin": TokenSpec(f"demo admin {stamp}", "admin"),
            "boat": TokenSpec(f"demo boat {stamp}", "boat", "demo-boat"),
        },
    )


def _serve(settings: Any, port: int) -> tuple[uvicorn.Server, threading.Thread, str]:
    """The server on loopback in a thread of this process, once it answers."""
    from server.app import create_app

    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, name="voyageur-serve", daemon=True)
    thread.start()
    while not server.started:
        if not thread.is_alive():
            raise VoyageurError(f"the server could not start on port {port}; try --port")
        time.sleep(0.1)
    return server, thread, f"http://127.0.0.1:{port}"


AREA = "Demo lake (synthetic)"


def _plan(url: str, tokens: dict[str, str], catalog: Path, truth: dict[str, Any]) -> _Planned:
    """Through the REST API, as a scientist's clicks would: an area, its imagery, a mission
    planned on it; then, as an admin and an operator, the boat and its execution. A demo run
    again on the same folder reuses its area and imagery instead of adding copies."""
    operator = {"Authorization": f"Bearer {tokens['operator']}"}
    with httpx.Client(base_url=url, headers=operator, timeout=30) as c:
        known = [a for a in c.get("/v1/areas", params={"q": AREA}).json() if a["name"] == AREA]
        if known:
            area_id = known[0]["id"]
        else:
            area = c.post("/v1/areas", json={"name": AREA, "bbox": truth["bbox"]})
            area_id = area.json()["id"]
        if not c.get(f"/v1/areas/{area_id}/imagery-runs").json():
            imagery = c.post(
                f"/v1/areas/{area_id}/imagery-jobs",
                json={
                    "years": [2019, 2020, 2021, 2022],
                    "max_cloud_cover": 90,
                    "catalog": str(catalog),
                },
            ).json()
            _wait_job(c, imagery["id"], "imagery")
        missions = c.get("/v1/missions", params={"area_id": area_id}).json()
        mission = (
            next((m for m in missions if m["name"] == "Demo survey"), None)
            or c.post(
                "/v1/missions",
                json={
                    "area_id": area_id,
                    "name": "Demo survey",
                    "start": truth["start"],
                    "targets": truth["targets"],
                },
            ).json()
        )
        plan = c.post(f"/v1/missions/{mission['id']}/plan-jobs", json={}).json()
        planned = _wait_job(c, plan["id"], "planning")
        admin = {"Authorization": f"Bearer {tokens['admin']}"}
        c.post("/v1/boats", json={"name": "demo-boat"}, headers=admin)
        execution = c.post(
            "/v1/executions", json={"boat": "demo-boat", "policy_id": planned["policy_id"]}
        ).json()
        return _Planned(
            mission_id=mission["id"],
            policy_id=planned["policy_id"],
            execution_id=int(execution["id"]),
            command_key=c.get("/v1/command-key").json()["public_key"],
        )
