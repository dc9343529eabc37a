"""Sampling sites the imagery suggests, in the mission editor: asked for, shown apart from the
targets over the turbidity layer, one moved and accepted, one dropped, the rest accepted."""

from __future__ import annotations

import math

import httpx

from tests.fixtures.browser import screenshot, sign_in, wait_job


def test_a_scientist_takes_the_suggested_sites_as_targets(page, web_server, synthetic_lake):
    truth = synthetic_lake.truth
    headers = {"Authorization": f"Bearer {web_server.tokens['planner']}"}
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        area = c.post("/v1/areas", json={"name": "Suggested sites", "bbox": truth["bbox"]}).json()
        body = {"years": [2019, 2020, 2021, 2022], "max_cloud_cover": 90}
        body["catalog"] = str(synthetic_lake.catalog)
        wait_job(c, c.post(f"/v1/areas/{area['id']}/imagery-jobs", json=body).json()["id"])
    try:
        sign_in(page, web_server, "planner")
        page.goto(f"{web_server.url}/map/#/areas/{area['id']}/new-mission")
        page.wait_for_selector("#counts:text('click the map to place the start')")
        page.fill("#typed-point input", f"{truth['start'][0]}, {truth['start'][1]}")
        page.press("#typed-point input", "Enter")
        page.wait_for_selector("#counts:text('start placed · 0 targets')")
        page.fill("#suggest input[name=count]", "4")
        page.click("#suggest button")
        page.wait_for_selector("#suggestions li")
        assert page.locator("#suggestions li").count() == 4
        assert page.locator(".marker[data-kind=suggestion]").count() == 4
        assert page.locator(".marker[data-kind=target]").count() == 0  # not targets yet
        assert page.locator("img.overlay-turbidity").count() == 1  # the index, on the map
        first = page.inner_text("#suggestions li >> nth=0")
        assert first.startswith("s1: NDTI") and "% of the water" in first, first
        assert "5th to 95th percentile" in page.inner_text("#suggestions")
        screenshot(page, "suggested-sites")

        # Move s1 a little, then accept it from its popup; drop s2; accept the rest.
        box = page.locator(".marker[data-kind=suggestion] >> nth=0").bounding_box()
        x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 6, y + 4, steps=4)
        page.mouse.up()
        assert "moved" in page.inner_text("#suggestions li >> nth=0")
        page.click(".marker[data-kind=suggestion] >> nth=0")
        page.click(".leaflet-popup button:text('Accept')")
        page.wait_for_selector("#counts:text('start placed · 1 targets')")
        page.click("#suggestions li >> nth=0 >> button:text('Drop')")
        assert page.locator("#suggestions li").count() == 2
        page.click("#accept-all")
        page.wait_for_selector("#counts:text('start placed · 3 targets')")
        assert page.locator(".marker[data-kind=suggestion]").count() == 0
        assert page.locator(".marker.refused").count() == 0  # every one on water
        page.fill("input[name=name]", "Suggested")
        page.click("#save")
        page.wait_for_selector("#toast:text('mission saved')")
        saved = httpx.get(f"{web_server.url}/v1/missions?area_id={area['id']}", headers=headers)
        targets = saved.json()[0]["targets"]
        inflow = truth["turbid_inflow"]
        nearest = min(
            math.hypot((t[0] - inflow[0]) * 77_000, (t[1] - inflow[1]) * 111_000) for t in targets
        )
        assert len(targets) == 3 and nearest < 300, (targets, nearest)  # s1: the inflow
        assert page.errors == [], page.errors
    finally:
        httpx.delete(f"{web_server.url}/v1/areas/{area['id']}", headers=headers)


def test_a_battery_budget_set_in_the_editor_bounds_every_branch(page, web_server, synthetic_lake):
    """Planned without a limit first; then with a budget under its longest branch, typed in
    the mission editor: the policy page says every branch keeps within it, and what share of
    the targets that leaves."""
    from tests.web.test_web_map import _policy

    headers = {"Authorization": f"Bearer {web_server.tokens['planner']}"}
    free_id, _ = _policy(web_server, synthetic_lake, "Budget lake")
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        free = c.get(f"/v1/policies/{free_id}").json()
        longest = max(b["cost"] for b in free["statistics"]["branches"])
        area = next(a for a in c.get("/v1/areas").json() if a["name"] == "Budget lake")
        [mission] = c.get("/v1/missions", params={"area_id": area["id"]}).json()
    budget_km = round(0.8 * longest / 1000, 2)
    sign_in(page, web_server, "planner")
    page.goto(f"{web_server.url}/map/#/missions/{mission['id']}")
    page.wait_for_selector("input[name=budget_km]")
    page.fill("input[name=budget_km]", str(budget_km))
    page.click("#plan")
    page.wait_for_selector("#budget", timeout=120_000)
    text = page.inner_text("#budget")
    assert text.startswith(f"every branch within {budget_km:.2f} km"), text
    policy_id = int(page.evaluate("location.hash").rsplit("/", 1)[1])
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        planned = c.get(f"/v1/policies/{policy_id}").json()
        saved = c.get(f"/v1/missions/{mission['id']}").json()
    assert saved["solver"]["budget_m"] == budget_km * 1000
    assert max(b["cost"] for b in planned["statistics"]["branches"]) <= budget_km * 1000 + 1e-6
    coverage = planned["statistics"]["coverage"]
    assert (coverage < 1) == ("of the reachable targets" in text), (coverage, text)
    screenshot(page, "budget-policy")
    assert page.errors == [], page.errors
