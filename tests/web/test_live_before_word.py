"""The live page before the boat's first state: its lake and nodes, and a line saying no word
has come yet. It drew nothing until then: an operator saw an empty map."""

from __future__ import annotations

from tests.fixtures.browser import planned_execution, screenshot, sign_in


def test_the_live_page_shows_the_lake_before_the_boat_reports(page, web_server, synthetic_lake):
    lon, lat = synthetic_lake.truth["start"]
    ids = ["home", "north", "east"]
    document = {
        "name": "before the first word",
        "nodes": [
            {"id": node, "lon": lon + 0.001 * i, "lat": lat + 0.0005 * i}
            for i, node in enumerate(ids)
        ],
        "edges": [
            {"u": "home", "v": "north", "cost": 100},
            {"u": "north", "v": "east", "cost": 100, "p_block": 0.3},
            {"u": "home", "v": "east", "cost": 250},
        ],
        "start": "home",
        "targets": ["north", "east"],
    }
    _policy_id, execution_id = planned_execution(web_server, document)
    sign_in(page, web_server, "operator")
    page.goto(f"{web_server.url}/map/#/executions/{execution_id}")
    page.wait_for_selector(".marker[data-node]")
    assert sorted(page.locator(".marker[data-node]").all_inner_texts()) == sorted(ids)
    assert page.inner_text("#mode") == "no word from the boat yet"
    assert page.locator(".boat-icon").count() == 0
    screenshot(page, "live-before-the-first-state")
