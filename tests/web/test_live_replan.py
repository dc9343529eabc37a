"""The live page when the boat replans on board: it says why and where, and the branch it
draws is the new plan's, which sails round the blocked waterway."""

from __future__ import annotations

from onboard.executor.mission import MissionMap
from onboard.sim.run import Simulation
from onboard.sim.world import World
from shared.geo import LocalFrame
from shared.messages import ExecutionPackage
from tests.fixtures.browser import api_client, planned_execution, screenshot, sign_in
from tests.fixtures.instances import placed, small_lake


def _halo_second_point(page):
    """The second vertex of the branch the page draws (lon, lat), or None."""
    return page.evaluate(
        "() => { const g = window.voyageur.lakeMap.groups.halo; if (!g) return null;"
        " const lines = [];"
        " g.eachLayer(l => l.eachLayer ? l.eachLayer(x => lines.push(x)) : lines.push(l));"
        " if (!lines.length) return null; const ll = lines[0].getLatLngs();"
        " return [ll[1].lng, ll[1].lat]; }"
    )


def test_the_live_page_draws_the_plan_the_boat_made_on_board(page, web_server, synthetic_lake):
    lon, lat = synthetic_lake.truth["start"]
    lake = placed(small_lake(0.25), LocalFrame(lon, lat))
    lake["name"] = "replanned on board"
    where = {n["id"]: (n["lon"], n["lat"]) for n in lake["nodes"]}

    _, execution = planned_execution(web_server, lake)
    with api_client(web_server, "boat") as c:
        package = ExecutionPackage.model_validate(
            c.get(f"/v1/executions/{execution}/package").json()
        )
    mission = MissionMap.from_package(package)
    sim = Simulation(
        package.policy,
        mission,
        World.sample(mission, 0, states={"0-8": False, "7-8": True}),
        config=package.executor.overridden({"sample_hold_s": 5.0}),
    )
    states = []
    while not sim.executor.memory.replans:
        sim.step()
        if sim.steps % 50 == 0:
            states.append(sim.state())
    for _ in range(400):  # under way on the new plan
        sim.step()
    states.append(sim.state())
    before = [s for s in states if s.replan is None]

    def post(batch):
        with api_client(web_server, "boat") as c:
            body = {"states": [s.model_dump(mode="json") for s in batch]}
            assert c.post(f"/v1/executions/{execution}/states", json=body).status_code == 200

    post(before)
    sign_in(page, web_server, "operator")
    page.goto(f"{web_server.url}/map/#/executions/{execution}")
    page.wait_for_selector(f"#seq:text('{before[-1].seq}')")
    assert page.inner_text("#replan") == ""
    assert _halo_second_point(page) == list(where[8])  # the package's plan: 0 to 8 first
    post(states[len(before) :])
    page.wait_for_selector(f"#seq:text('{states[-1].seq}')")
    page.wait_for_selector("#replan .warn")
    # Said at once from the state; the new plan is drawn once the page has fetched it.
    page.wait_for_selector("#replan:has-text('The branch drawn is the new plan')")
    text = page.inner_text("#replan")
    assert text.startswith("Replanned on board: at node 0, 0-8 found blocked (timer); expected")
    assert "The branch drawn is the new plan's." in text
    page.wait_for_function(
        "() => document.getElementById('panel').dataset.branch.startsWith('r1:')"
    )
    assert _halo_second_point(page) == list(where[9])  # round by 9 instead
    edges = page.inner_text("#edges")
    assert "blocked 0-8 · a waterway the plan took as open" in edges.replace("\n", " "), edges
    assert page.locator("path.edge-sure-blocked").count() == 1  # drawn red on the map
    assert "replanned 1x, last at 0" in page.inner_text("#health")
    assert page.locator("#add-target button").is_enabled()
    screenshot(page, "live-replanned")
    # An operator picks node 10 on the map for Add target, and sends it signed.
    page.click(".marker[data-node='10']")
    assert page.input_value("#add-target-node") == "10"
    page.click("#add-target button")
    page.wait_for_selector("#commands .command:has-text('add_target (#')")
    with api_client(web_server, "operator") as c:
        sent = c.get(f"/v1/executions/{execution}/commands?after_id=0").json()
    assert [(s["command"], s["node"]) for s in sent] == [("add_target", "10")]
    assert page.errors == [], page.errors
