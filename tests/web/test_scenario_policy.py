"""A policy for correlated passages, in the browser: the page says the passages are
correlated, and the comparison shows what planning as if they were independent costs."""

from __future__ import annotations

import httpx

from tests.fixtures.browser import screenshot, sign_in, wait_job


def _straits(lon: float, lat: float) -> dict:
    """Two straits to two targets that dry together at low water (the planner tests' lake:
    166.65 m planned for the scenarios, 180.0 m planned as independent)."""
    nodes = [
        {"id": i, "lon": lon + dx, "lat": lat + dy}
        for i, (dx, dy) in enumerate(
            [(0, 0), (0.0009, 0.0), (-0.0009, 0.0), (0.0006, 0.0006), (-0.0006, 0.0006)]
        )
    ]
    low = [{"u": 0, "v": 1, "p_block": 0.95}, {"u": 0, "v": 2, "p_block": 0.95}]
    high = [{"u": 0, "v": 1, "p_block": 0.05}, {"u": 0, "v": 2, "p_block": 0.05}]
    return {
        "name": "two straits",
        "nodes": nodes,
        "edges": [
            {"u": 0, "v": 1, "cost": 10, "p_block": 0.5, "blocked_cost": 40},
            {"u": 0, "v": 2, "cost": 10, "p_block": 0.5, "blocked_cost": 40},
            {"u": 0, "v": 3, "cost": 30},
            {"u": 3, "v": 1, "cost": 30},
            {"u": 0, "v": 4, "cost": 30},
            {"u": 4, "v": 2, "cost": 30},
        ],
        "start": 0,
        "targets": [1, 2],
        "scenarios": [
            {"name": "low water", "weight": 0.5, "p_block": low},
            {"name": "high water", "weight": 0.5, "p_block": high},
        ],
    }


def test_a_scenario_policy_shows_what_ignoring_the_correlation_costs(
    page, web_server, synthetic_lake
):
    lon, lat = synthetic_lake.truth["start"]
    headers = {"Authorization": f"Bearer {web_server.tokens['planner']}"}
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        made = c.post("/v1/instances", json=_straits(lon, lat))
        assert made.status_code == 201, made.text
        stored = c.get(f"/v1/instances/{made.json()['id']}").json()
        assert [s["name"] for s in stored["document"]["scenarios"]] == ["low water", "high water"]
        job = c.post("/v1/plan-jobs", json={"instance_id": made.json()["id"]}).json()
        policy_id = wait_job(c, job["id"])["result"]["policy_id"]

    sign_in(page, web_server, "planner")
    page.goto(f"{web_server.url}/map/#/policies/{policy_id}")
    page.wait_for_selector("#blocking")
    assert page.inner_text("#blocking") == (
        "correlated by 2 scenarios: low water (50.0%), high water (50.0%)"
    )
    assert "167 m" in page.inner_text("#stats")
    # Each attempt's odds are conditioned on what came before: after 0-1 is found open,
    # high water is likely and 0-2 is blocked 9.5 % of the time, not its marginal 50 %.
    tree = page.inner_text("#tree")
    assert "try 0–1 blocked 50.0%" in tree.replace("\n", " "), tree
    assert "then try 0–2 blocked 9.5%" in tree.replace("\n", " "), tree
    worlds = page.locator("#worlds li").all_inner_texts()
    assert [w.split(" ·")[0] for w in worlds] == ["45.2%", "4.8%", "50.0%"], worlds  # 45.25 %
    page.click("#compare-button")
    page.wait_for_selector("#scenario-verdict", timeout=120_000)
    verdict = page.inner_text("#scenario-verdict")
    assert "would sail 13 m more" in verdict, verdict
    assert "(180 m against 167 m)" in verdict
    rows = page.locator("#comparison tbody tr").all_inner_texts()
    assert any(r.startswith("PCCTP, passages taken as independent") for r in rows), rows
    screenshot(page, "scenario-comparison")
