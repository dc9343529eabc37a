"""What every test may ask for: a synthetic lake written once per session (real GeoTIFFs, a
static STAC catalogue), and a real database (SQLite; both kinds under `databases`)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.imagery.synthetic import SyntheticLake, write_synthetic_lake
from tests.fixtures.databases import DATABASES, database


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "databases: run on SQLite and PostgreSQL (database_url is both)"
    )


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The waits a user would notice, as tests recorded them (`record_property` with a name
    that starts "seconds: "): figures to read, never limits a test asserts."""
    found = [
        (name.removeprefix("seconds: "), float(value), report.nodeid)
        for report in terminalreporter.stats.get("passed", [])
        if report.when == "call"
        for name, value in report.user_properties
        if name.startswith("seconds: ")
    ]
    if found:
        terminalreporter.section("what users wait for")
        for name, value, nodeid in found:
            terminalreporter.write_line(f"{value:7.2f} s  {name}  ({nodeid.split('::')[-1]})")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "database_url" in metafunc.fixturenames:
        kinds = DATABASES if metafunc.definition.get_closest_marker("databases") else ("sqlite",)
        metafunc.parametrize("database_url", kinds, indirect=True, scope="module")


@pytest.fixture(scope="module")
def database_url(request: pytest.FixtureRequest, tmp_path_factory) -> Iterator[str]:
    yield from database(request.param, tmp_path_factory)


@pytest.fixture(scope="session")
def synthetic_lake(tmp_path_factory) -> SyntheticLake:
    return write_synthetic_lake(tmp_path_factory.mktemp("lake"), size=300, scenes=12, seed=3)
