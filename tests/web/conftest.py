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
from tests.fixtures.browser import screenshot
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
