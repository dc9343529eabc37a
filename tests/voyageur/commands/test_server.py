"""`voyageur server token` and `voyageur server serve` as an operator uses them."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import time

import httpx
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from shared.net import free_port
from tests.fixtures.cli import PROGRAM, voyageur


def run(tmp_path, *args):
    return voyageur(*args, env={"VOYAGEUR_DATA_DIR": str(tmp_path)})


def test_tokens_are_created_listed_and_revoked(tmp_path):
    made = run(tmp_path, "server", "token", "create", "--name", "field-laptop", "--role", "viewer")
    assert made.returncode == 0, made.stderr
    token = json.loads(made.stdout)["token"]
    listed = json.loads(run(tmp_path, "server", "token", "list").stdout)
    assert [t["name"] for t in listed] == ["field-laptop"] and "token" not in listed[0]
    settings = Settings(data_dir=tmp_path, workers=0)
    with TestClient(create_app(settings)) as client:
        ok = client.get("/v1/jobs", headers={"Authorization": f"Bearer {token}"})
        assert ok.status_code == 200
    revoked = run(tmp_path, "server", "token", "revoke", "--name", "field-laptop")
    assert json.loads(revoked.stdout) == {"revoked": 1, "name": "field-laptop"}
    with TestClient(create_app(settings)) as client:
        refused = client.get("/v1/jobs", headers={"Authorization": f"Bearer {token}"})
        assert refused.status_code == 401
    again = run(tmp_path, "server", "token", "revoke", "--name", "field-laptop")
    assert again.returncode == 2 and "no live token named" in again.stderr
    bad = run(tmp_path, "server", "token", "create", "--name", "x", "--role", "boat")
    assert bad.returncode == 2 and "needs --boat" in bad.stderr


def test_tokens_are_created_with_a_lifetime(tmp_path):
    made = run(
        tmp_path,
        "server",
        "token",
        "create",
        "--name",
        "intern",
        "--role",
        "viewer",
        "--expires",
        "30d",
    )
    assert made.returncode == 0, made.stderr
    expires = dt.datetime.fromisoformat(json.loads(made.stdout)["expires_at"])
    assert abs(expires - dt.datetime.now(dt.UTC) - dt.timedelta(days=30)) < dt.timedelta(minutes=5)
    (listed,) = json.loads(run(tmp_path, "server", "token", "list").stdout)
    assert dt.datetime.fromisoformat(listed["expires_at"]) == expires
    bad = run(
        tmp_path,
        "server",
        "token",
        "create",
        "--name",
        "x",
        "--role",
        "viewer",
        "--expires",
        "soon",
    )
    assert bad.returncode == 2 and "--expires 'soon'" in bad.stderr and "30d" in bad.stderr


def test_serve_with_several_processes(tmp_path):
    port = free_port()
    env = {**os.environ, "VOYAGEUR_DATA_DIR": str(tmp_path)}
    server = subprocess.Popen(
        [PROGRAM, "server", "serve", "--port", str(port), "--api-processes", "2", "--jobs", "0"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                health = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1)
                if health.status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.3)
        assert health.json() == {"status": "ok", "database": "sqlite", "live_streams": 0}
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(30)
