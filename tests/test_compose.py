"""The compose file parses, and every setting it passes is one the server really reads."""

from __future__ import annotations

from pathlib import Path

import yaml

from server.settings import Settings

COMPOSE = Path(__file__).parents[1] / "docker-compose.yml"


def test_compose_names_real_settings_and_commands():
    compose = yaml.safe_load(COMPOSE.read_text())
    server = compose["services"]["server"]
    fields = {f"VOYAGEUR_{name.upper()}" for name in Settings.model_fields}
    for key, value in server["environment"].items():
        assert key in fields, f"{key} is not a server setting"
        Settings.model_validate({key.removeprefix("VOYAGEUR_").lower(): value})
    assert server["command"][0] == "serve"
    assert server["ports"] == ["127.0.0.1:8000:8000"]
    url = server["environment"]["VOYAGEUR_DATABASE_URL"]
    assert url.startswith("postgresql+psycopg://") and "@postgres:" in url
    assert compose["services"]["postgres"]["image"].startswith("postgis/postgis:")
