"""The compose file parses, and every setting it passes is one the server really reads."""

from __future__ import annotations

from pathlib import Path

import yaml

from server.settings import Settings

COMPOSE = Path(__file__).parents[1] / "docker-compose.yml"


def test_compose_names_real_settings_services_and_ports():
    compose = yaml.safe_load(COMPOSE.read_text())
    services = compose["services"]
    server = services["server"]
    fields = {f"VOYAGEUR_{name.upper()}" for name in Settings.model_fields}
    for key, value in server["environment"].items():
        assert key in fields, f"{key} is not a server setting"
        Settings.model_validate({key.removeprefix("VOYAGEUR_").lower(): value})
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
    for name in ("dask-scheduler", "dask-worker"):
        assert services[name]["image"] == server["image"]  # workers run the project's code
