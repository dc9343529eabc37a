"""The compose file parses, and every setting it passes is one the server really reads."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from server.settings import Settings

COMPOSE = Path(__file__).parents[1] / "docker-compose.yml"


def test_compose_names_real_settings_services_and_ports(monkeypatch):
    compose = yaml.safe_load(COMPOSE.read_text())
    services = compose["services"]
    server = services["server"]
    fields = {f"VOYAGEUR_{name.upper()}" for name in Settings.model_fields}
    for key, value in server["environment"].items():
        assert key in fields, f"{key} is not a server setting"
        monkeypatch.setenv(key, value)
    read = Settings()  # as the server reads them: from the environment
    assert read.zenoh_connect == ["tcp/zenoh:7447"] and read.workers == 4
    assert server["command"][0] == "serve"
    assert server["ports"] == ["127.0.0.1:8000:8000"]
    env = server["environment"]
    assert env["VOYAGEUR_DATABASE_URL"].startswith("postgresql+psycopg://")
    assert "@postgres:5432/" in env["VOYAGEUR_DATABASE_URL"]
    assert services["postgres"]["image"].startswith("postgis/postgis:")
    # The Dask address is the scheduler service, on the port it is started with.
    assert env["VOYAGEUR_DASK_SCHEDULER"] == "tcp://dask-scheduler:8786"
    assert services["dask-scheduler"]["entrypoint"][-1] == "8786"
    assert "tcp://dask-scheduler:8786" in services["dask-worker"]["entrypoint"]
    # The server joins the Zenoh router the compose file starts, on the port it listens on.
    assert json.loads(env["VOYAGEUR_ZENOH_CONNECT"]) == ["tcp/zenoh:7447"]
    assert services["zenoh"]["image"].startswith("eclipse/zenoh:")
    assert "tcp/0.0.0.0:7447" in services["zenoh"]["command"]
    for name in ("dask-scheduler", "dask-worker"):
        assert services[name]["image"] == server["image"]  # workers run the project's code
