"""A policy's passages in the browser: what the satellite said, what this plan used, and what
the boats' attempts since have made of it, with the dates and the executions."""

from __future__ import annotations

import datetime as dt

from tests.fixtures.browser import api_client, planned_execution, screenshot, sign_in
from tests.fixtures.instances import two_straits


def test_the_policy_page_shows_each_passages_evidence(page, web_server, synthetic_lake):
    lon, lat = synthetic_lake.truth["start"]
    lake = two_straits((lon, lat))
    del lake["scenarios"]  # independent straits, blocked half the time each
    lake["name"] = "two straits, learnt"

    policy_id, execution = planned_execution(web_server, lake)

    sign_in(page, web_server, "planner")
    page.goto(f"{web_server.url}/map/#/policies/{policy_id}")
    page.wait_for_selector("#passage-list")
    assert "No boat has attempted these passages yet" in page.inner_text("#passages")

    # The boat finds 0-1 blocked on 2 July.
    at = dt.datetime(2026, 7, 2, 9, 30, tzinfo=dt.UTC).isoformat()
    state = {"seq": 1, "time_utc": at, "lon": lon, "lat": lat}
    with api_client(web_server, "boat") as c:
        posted = c.post(
            f"/v1/executions/{execution}/states",
            json={"states": [{**state, "edge_states": {"0-1": "blocked", "0-2": "ambiguous"}}]},
        )
        assert posted.status_code == 200, posted.text
    page.reload()
    page.wait_for_selector("#passage-list")
    rows = page.locator("#passage-list > li").all_inner_texts()
    first = next(r for r in rows if r.startswith("0–1"))
    # Beta(2, 2) from the satellite's 50 % worth 4 observations, then one blocked: 3/5.
    assert "satellite 50.0% · planned 50.0% · now 60.0%" in first, first
    assert "1 blocked, 0 open; moved 50.0% → 60.0%" in first, first
    assert "summer" in first and f"execution {execution}" in first, first
    second = next(r for r in rows if r.startswith("0–2"))
    assert "now 50.0%" in second and "blocked," not in second, second
    page.locator("#passages").scroll_into_view_if_needed()
    page.wait_for_timeout(500)  # the map's zoom to the lake, finished
    screenshot(page, "passage-evidence")
