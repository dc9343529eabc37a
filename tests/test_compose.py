"""The deployment files, read as Docker would (no Docker on these machines): every setting is
one the server reads, every service is health-checked and restarts, nothing runs as root,
no password is written down, Zenoh is TLS only, and the image carries the web map."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from server.settings import Settings
from shared.errors import ConfigError

ROOT = Path(__file__).parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]
DOCKERFILE = (ROOT / "Dockerfile").read_text()
OURS = ("server", "dask-scheduler", "dask-worker")


def test_every_setting_is_one_the_server_reads(monkeypatch, tmp_path):
    server = SERVICES["server"]
    fields = {f"VOYAGEUR_{name.upper()}" for name in Settings.model_fields}
    for key, value in server["environment"].items():
        assert key in fields, f"{key} is not a server setting"
        monkeypatch.setenv(key, value)
    secret = tmp_path / "db_password"
    secret.write_text("s3cret-from-a-file\n")
    monkeypatch.setenv("VOYAGEUR_DATABASE_PASSWORD_FILE", str(secret))
    read = Settings()  # as the server reads them: from the environment
    assert read.workers == 4 and read.zenoh_listen == ["tls/0.0.0.0:7447"]
    assert read.resolved_database_url == (
        "postgresql+psycopg://voyageur:s3cret-from-a-file@postgres:5432/voyageur"
    )
    secret.unlink()
    with pytest.raises(ConfigError, match="VOYAGEUR_DATABASE_PASSWORD_FILE"):
        _ = Settings().resolved_database_url


def test_addresses_point_at_services_defined_here():
    env = SERVICES["server"]["environment"]
    assert "@postgres:5432/" in env["VOYAGEUR_DATABASE_URL"]
    assert SERVICES["postgres"]["image"].startswith("postgis/postgis:")
    assert env["VOYAGEUR_DASK_SCHEDULER"] == "tcp://dask-scheduler:8786"
    assert "8786" in SERVICES["dask-scheduler"]["entrypoint"]
    assert "tcp://dask-scheduler:8786" in SERVICES["dask-worker"]["entrypoint"]


def test_services_are_health_checked_restarted_and_started_in_order():
    for name, service in SERVICES.items():
        assert service.get("restart") in {"unless-stopped", "always", "on-failure"}, name
        assert service.get("healthcheck", {}).get("test"), f"{name} has no health check"
    for name, service in SERVICES.items():
        for needed, how in (service.get("depends_on") or {}).items():
            assert needed in SERVICES and how == {"condition": "service_healthy"}, (name, needed)
    assert set(SERVICES["server"]["depends_on"]) == {"postgres", "dask-scheduler"}
    # The health checks probe what the services really serve.
    probes = {n: " ".join(SERVICES[n]["healthcheck"]["test"]) for n in SERVICES}
    assert "/healthz" in probes["server"] and "8000" in probes["server"]
    assert ":8787" in " ".join(SERVICES["dask-scheduler"]["entrypoint"])
    assert "8787/health" in probes["dask-scheduler"]
    assert ":8789" in " ".join(SERVICES["dask-worker"]["entrypoint"])
    assert "8789/health" in probes["dask-worker"]
    assert "pg_isready" in probes["postgres"]


def _stages() -> dict[str, str]:
    """The Dockerfile's build stages by name: their text."""
    parts = re.split(r"^FROM \S+ AS (\S+)$", DOCKERFILE, flags=re.MULTILINE)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def _extra(name: str) -> set[str]:
    """The distributions an extra of pyproject.toml names, with those of the extras it names."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    found = set()
    for requirement in project["optional-dependencies"][name]:
        distribution = re.split(r"[\[<>=~ ]", requirement, maxsplit=1)[0]
        if distribution == "voyageur":
            for inner in re.findall(r"\[(.*)\]", requirement)[0].split(","):
                found |= _extra(inner.strip())
        else:
            found.add(distribution.lower())
    return found


def test_our_services_build_the_server_image_that_runs_as_a_user_with_the_web_map():
    images = {SERVICES[n]["image"] for n in OURS}
    assert len(images) == 1 and images != {"voyageur:latest"}  # built here, never pulled
    assert all(SERVICES[n]["build"] == {"context": ".", "target": "server"} for n in OURS)
    stages = _stages()
    for stage in ("server", "boat"):
        users = re.findall(r"^USER\s+(\S+)", stages[stage], re.MULTILINE)
        assert users and users[-1] not in {"root", "0"}, stage
    assert "npm --prefix web ci" in stages["server"]  # /map/ needs web/node_modules


def test_both_images_can_compile_the_search_core_they_install():
    """`pip install -e .` builds `shared/planning/_core.pyx`; python:3.11-slim has no compiler."""
    stages = _stages()
    assert re.search(r"apt-get install[^\n]*\bg\+\+", stages["base"])
    for stage in ("server", "boat"):
        assert "pip install" in stages[stage], stage


def test_the_server_image_carries_no_torch_and_the_boat_image_no_fastapi():
    stages = _stages()
    assert "pip install --no-cache-dir -e '.[server]'" in stages["server"]
    assert "pip install --no-cache-dir -e '.[boat]'" in stages["boat"]
    assert "torch" not in stages["server"] and "torch" not in stages["boat"]
    server, boat = _extra("server"), _extra("boat")
    assert not {"torch", "opencv-python-headless", "onnxruntime", "osqp"} & server
    assert not {"fastapi", "uvicorn", "sqlalchemy", "distributed", "torch"} & boat
    assert "torch" in _extra("train") and server | boat | _extra("train") <= _extra("dev")
    import tomllib

    core = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert not {"torch", "fastapi", "sqlalchemy", "opencv-python-headless"} & {
        re.split(r"[\[<>=~ ]", r, maxsplit=1)[0] for r in core
    }


def test_no_password_is_written_in_the_compose_file():
    text = (ROOT / "docker-compose.yml").read_text()
    assert "POSTGRES_PASSWORD:" not in text
    url = SERVICES["server"]["environment"]["VOYAGEUR_DATABASE_URL"]
    assert re.match(r"^postgresql\+psycopg://[^:@/]+@", url), "the URL carries no password"
    assert SERVICES["postgres"]["environment"]["POSTGRES_PASSWORD_FILE"] == (
        "/run/secrets/db_password"
    )
    assert "file" in COMPOSE["secrets"]["db_password"]
    for name in ("server", "postgres"):
        assert "db_password" in SERVICES[name]["secrets"]


def test_zenoh_is_published_on_the_hosts_interface_over_tls_only():
    server = SERVICES["server"]
    env = server["environment"]
    endpoints = json.loads(env["VOYAGEUR_ZENOH_LISTEN"])
    assert endpoints and all(e.startswith("tls/") for e in endpoints)
    assert env["VOYAGEUR_ZENOH_TLS_DIR"] == "/keys"
    assert "./boat-keys:/keys:ro" in server["volumes"]
    port = endpoints[0].rsplit(":", 1)[1]
    assert f"{port}:{port}" in server["ports"]  # every interface: the boats are on Wi-Fi
    assert "127.0.0.1:8000:8000" in server["ports"]  # the API stays behind the host's proxy


def test_the_server_service_runs_a_command_the_cli_has():
    """The image's entry point is `voyageur`: the service's command must be one of its
    commands with options it takes (`serve` moved under `server` once)."""
    from tests.fixtures.cli import voyageur

    command = SERVICES["server"]["command"]
    assert DOCKERFILE.count('ENTRYPOINT ["voyageur"]') == 1
    shown = voyageur(*command, "--help")
    assert shown.returncode == 0, shown.stderr
