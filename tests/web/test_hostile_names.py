"""Names are shown as text: a hostile string in any name the map shows never runs.

The page keeps the bearer token in localStorage, so a script smuggled in through an area's
name could take an admin's token. Every server-provided string must reach the DOM as text;
the page's Content-Security-Policy is defence in depth, and is checked on its own.
"""

from __future__ import annotations

import httpx
import pytest
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine, session_scope
from server.db.models import Instance
from tests.fixtures.browser import api_client, screenshot, sign_in, wait_job

# Each payload, were it parsed as HTML, would leave a `.hostile` element and set window.__xss.
HOSTILE = '<img class=hostile src=x onerror="window.__xss=(window.__xss||0)+1">'


def _hostile_policy(server, synthetic_lake) -> tuple[int, int, int]:
    """An area with a hostile name, and a solved instance whose node ids are hostile: refused
    by the API today, so stored straight into the database as an older server stored it, and
    sailed by ASV-1: (area id, policy id, execution id)."""
    truth = synthetic_lake.truth
    lon, lat = truth["start"]
    headers = {"Authorization": f"Bearer {server.tokens['planner']}"}
    with httpx.Client(base_url=server.url, headers=headers, timeout=30) as c:
        area = c.post(
            "/v1/areas",
            json={"name": f"Lake {HOSTILE}", "description": HOSTILE, "bbox": truth["bbox"]},
        )
        assert area.status_code == 201, area.text
        ids = [f"start{HOSTILE}", f"a{HOSTILE}", f"b{HOSTILE}"]
        instance = {
            "name": f"instance {HOSTILE}",
            "nodes": [
                {"id": node, "lon": lon + 0.001 * i, "lat": lat + 0.0005 * i}
                for i, node in enumerate(ids)
            ],
            "edges": [
                {"u": ids[0], "v": ids[1], "cost": 100},
                {"u": ids[1], "v": ids[2], "cost": 100, "p_block": 0.3},
                {"u": ids[0], "v": ids[2], "cost": 250},
            ],
            "start": ids[0],
            "targets": ids[1:],
        }
        refused = c.post("/v1/instances", json=instance)
        assert refused.status_code == 422, refused.text
        assert "is not a name" in refused.text
        instance_id = _store_as_before(server, instance)
        job = c.post("/v1/plan-jobs", json={"instance_id": instance_id}).json()
        policy_id = wait_job(c, job["id"])["result"]["policy_id"]
    with api_client(server, "admin") as c:
        c.post("/v1/boats", json={"name": "ASV-1"})  # 409 once another test made it: fine
    with api_client(server, "operator") as c:
        run = c.post("/v1/executions", json={"boat": "ASV-1", "policy_id": policy_id})
        assert run.status_code == 201, run.text
    execution_id = int(run.json()["id"])
    with api_client(server, "boat") as c:  # the live page draws the lake once the boat reports
        state = {"seq": 0, "time_utc": "2026-06-01T10:00:00Z", "lon": lon, "lat": lat}
        posted = c.post(f"/v1/executions/{execution_id}/states", json={"states": [state]})
        assert posted.status_code == 200, posted.text
    return area.json()["id"], policy_id, execution_id


def _store_as_before(server, document) -> int:
    """An instance row written as the server wrote one before node ids had a pattern."""
    engine = make_engine(server.database_url)
    try:
        with session_scope(sessionmaker(engine)) as s:
            row = Instance(name=document["name"], document=document, targets=2, stochastic_edges=1)
            s.add(row)
            s.flush()
            return int(row.id)
    finally:
        engine.dispose()


def _tooltips(page, group: str) -> list[str]:
    """The text of every tooltip of a layer group, each opened as on hover."""
    page.evaluate(
        """group => { const g = window.voyageur.lakeMap.groups[group]; if (!g) return;
        const open = l => l.getTooltip && l.getTooltip()
          ? l.openTooltip() : l.eachLayer && l.eachLayer(open);
        g.eachLayer(open); }""",
        group,
    )
    return page.locator(".leaflet-tooltip").all_inner_texts()


def _ran(page) -> dict:
    return page.evaluate(
        "() => ({ran: window.__xss || 0, elements: document.querySelectorAll('.hostile').length})"
    )


@pytest.fixture
def hostile(web_server, synthetic_lake):
    """The hostile area and policy, the area deleted afterwards: its outline lies over the
    synthetic lake, where the next tests click the map to draw theirs."""
    area_id, policy_id, execution_id = _hostile_policy(web_server, synthetic_lake)
    yield area_id, policy_id, execution_id
    deleted = httpx.delete(
        f"{web_server.url}/v1/areas/{area_id}",
        headers={"Authorization": f"Bearer {web_server.tokens['planner']}"},
    )
    assert deleted.status_code == 204, deleted.text


def test_hostile_names_are_shown_as_text_and_never_run(page, web_server, hostile):
    area_id, policy_id, execution_id = hostile
    sign_in(page, web_server, "planner")

    # The areas list: names in the list and in every outline's tooltip (opened, as on hover).
    page.wait_for_selector("#areas li a")
    page.evaluate(
        "() => window.voyageur.lakeMap.groups.areas.eachLayer(l => l.openTooltip && "
        "l.openTooltip())"
    )
    tooltips = page.locator(".leaflet-tooltip").all_inner_texts()
    assert any(HOSTILE in t for t in tooltips), tooltips
    assert _ran(page) == {"ran": 0, "elements": 0}

    # The area's page: its name and description as written.
    page.goto(f"{web_server.url}/map/#/areas/{area_id}")
    page.wait_for_selector(f"#panel h2:text('Lake {HOSTILE}')")
    assert HOSTILE in page.inner_text("#panel")
    assert _ran(page) == {"ran": 0, "elements": 0}

    # The policy's page: node ids on the markers, in the decisions and the worlds.
    page.goto(f"{web_server.url}/map/#/policies/{policy_id}")
    page.wait_for_selector("#tree .node")
    markers = page.locator(".marker[data-node]").all_inner_texts()
    assert sorted(markers) == sorted([f"start{HOSTILE}", f"a{HOSTILE}", f"b{HOSTILE}"])
    assert HOSTILE in page.inner_text("#tree")
    passage = f"a{HOSTILE}–b{HOSTILE}"
    assert any(passage in t for t in _tooltips(page, "passages")), passage
    screenshot(page, "hostile-names-policy")
    assert _ran(page) == {"ran": 0, "elements": 0}

    # The live page of an execution of that policy: the same names, as text.
    page.goto(f"{web_server.url}/map/#/executions/{execution_id}")
    page.wait_for_selector(".marker[data-node]")
    markers = page.locator(".marker[data-node]").all_inner_texts()
    assert sorted(set(markers)) == sorted([f"start{HOSTILE}", f"a{HOSTILE}", f"b{HOSTILE}"])
    assert any(passage in t for t in _tooltips(page, "passages")), passage
    screenshot(page, "hostile-names-live")
    assert _ran(page) == {"ran": 0, "elements": 0}


def test_the_map_page_forbids_inline_script(page, web_server):
    """Defence in depth: were a name to reach the DOM as HTML, its handler would not run."""
    response = httpx.get(f"{web_server.url}/map/")
    policy = response.headers["content-security-policy"]
    assert "script-src 'self'" in policy and "object-src 'none'" in policy
    assert "unsafe-inline" not in policy.split("script-src")[1].split(";")[0]
    assert response.headers["referrer-policy"] == "no-referrer"

    sign_in(page, web_server, "viewer")
    page.evaluate(
        "html => { const d = document.createElement('div'); d.innerHTML = html;"
        " document.body.append(d); }",
        HOSTILE,
    )
    page.wait_for_timeout(300)  # the image's error would have fired by now
    assert page.evaluate("window.__xss || 0") == 0
    assert any("Content Security Policy" in e for e in page.errors), page.errors
