"""A real `voyageur server serve` on loopback and Debian's Chromium driven by Playwright.

Screenshots of every page go to artifacts/screenshots/ (kept by CI, looked at by people).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from sqlalchemy.orm import sessionmaker

from server.api.security import create_token
from server.db.engine import make_engine, migrate, session_scope
from tests.fixtures.servers import Server

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SCREENSHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"


@pytest.fixture(scope="session")
def web_server(tmp_path_factory, synthetic_lake):
    data_dir = tmp_path_factory.mktemp("web-data")
    server = Server(data_dir, synthetic_lake.catalog.parent.parent)
    migrate(server.database_url)
    engine = make_engine(server.database_url)
    with session_scope(sessionmaker(engine)) as s:
        roles = ("viewer", "planner", "operator", "admin")
        server.tokens = {r: create_token(s, r, r) for r in roles}
        server.tokens["boat"] = create_token(s, "asv-1", "boat", boat="ASV-1")
    engine.dispose()
    server.start()
    yield server
    server.kill()


@pytest.fixture(scope="session")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail("the web map's tests need Debian's chromium: `make test` installs it")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield browser
        browser.close()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.when == "call":
        item.failed_call = report.failed
    return report


@pytest.fixture
def page(request, browser, web_server):
    context = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    # Failed requests show as console errors too; those are judged by status, here.
    page.on(
        "console",
        lambda m: (
            errors.append(m.text)
            if m.type == "error" and not m.text.startswith("Failed to load resource")
            else None
        ),
    )
    page.on(
        "response",
        lambda r: errors.append(f"{r.status} {r.url}") if r.status >= 500 else None,
    )
    page.errors = errors
    yield page
    if getattr(request.node, "failed_call", False):
        path = screenshot(page, f"FAILED-{request.node.name}")
        print(f"screenshot of the failure: {path}; page errors: {errors}")
    context.close()


def sign_in(page, server, role: str) -> None:
    page.goto(f"{server.url}/map/")
    # The page fills the token field and wires the form once the server's config is in: a
    # token typed before then is overwritten (seen on a loaded machine).
    page.wait_for_selector("body[data-ready=true]")
    page.fill("#token", server.tokens[role])
    page.click("#login button")
    page.wait_for_selector(f"#role:text('{role}')")


def screenshot(page, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=False)
    return path


def click_lonlat(page, lon: float, lat: float) -> None:
    """Click the map where (lon, lat) is, as a person would."""
    point = page.evaluate(
        "([lon, lat]) => { const m = window.voyageur.lakeMap.map;"
        " const p = m.latLngToContainerPoint([lat, lon]);"
        " const r = m.getContainer().getBoundingClientRect();"
        " return [r.left + p.x, r.top + p.y]; }",
        [lon, lat],
    )
    page.mouse.click(point[0], point[1])
