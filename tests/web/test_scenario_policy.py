"""A policy for correlated passages, in the browser: the page says the passages are
correlated, and the comparison shows what planning as if they were independent costs and
where that plan decides differently."""

from __future__ import annotations

import httpx

from tests.fixtures.browser import screenshot, sign_in, wait_job
from tests.fixtures.instances import two_straits


def test_a_scenario_policy_shows_what_ignoring_the_correlation_costs(
    page, web_server, synthetic_lake
):
    lon, lat = synthetic_lake.truth["start"]
    headers = {"Authorization": f"Bearer {web_server.tokens['planner']}"}
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        made = c.post("/v1/instances", json=two_straits((lon, lat)))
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
    # Side by side: after 0-1 is found blocked, low water is likely, so this policy goes
    # round to 2 at once; planned as independent, the boat still tries 0-2.
    page.wait_for_selector("#plan-contrast")
    verdict = page.inner_text("#plan-contrast-verdict")
    assert verdict == (
        "The plans part at the start, 0–1 blocked: this policy will sail 240 m, sampling 1 and"
        " 2 and finish at the start; planned as independent, the boat would try 0–2 (marked"
        " below)."
    ), verdict
    mine = page.locator("#contrast-mine .node.differs").all_inner_texts()
    theirs = page.locator("#contrast-independent .node.differs").all_inner_texts()
    assert mine == ["sail 240 m, sampling 1 and 2 and finish at the start"], mine
    assert theirs == ["try 0–2"], theirs
    assert len(page.locator("#contrast-mine .node").all()) == 5
    assert len(page.locator("#contrast-independent .node").all()) == 7
    page.locator("#plan-contrast").scroll_into_view_if_needed()
    screenshot(page, "scenario-comparison")
