"""The web map in a real browser against a real server: plan a mission by clicking, inspect the
policy, export it; follow a boat live through a server crash."""

from __future__ import annotations

import datetime as dt
import json

import httpx
import pytest
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine
from server.live.service import store_states
from shared.messages import ExecutionState
from tests.fixtures.browser import click_lonlat, screenshot, sign_in, wait_job


def test_plan_a_mission_by_clicking_and_inspect_every_branch(page, web_server, synthetic_lake):
    truth = synthetic_lake.truth
    sign_in(page, web_server, "planner")
    page.wait_for_selector("#new-area")
    west, south, east, north = truth["bbox"]
    page.click("text=Draw on map")
    click_lonlat(page, west, south)
    click_lonlat(page, east, north)
    drawn = [float(v) for v in page.input_value("#new-area input[name=bbox]").split(",")]
    assert drawn == pytest.approx([west, south, east, north], abs=5e-4)
    page.fill("#new-area input[name=name]", "Synthetic lake (browser)")
    page.click("#new-area button[type=submit]")

    page.wait_for_selector("text=Fetch imagery")
    page.click("summary:text('Fetch imagery')")
    page.fill("#imagery input[name=years]", "2019, 2020, 2021, 2022")
    page.fill("#imagery input[name=max_cloud_cover]", "90")
    page.fill("#imagery input[name=catalog]", str(synthetic_lake.catalog))
    page.click("#imagery button[type=submit]")
    page.wait_for_selector("#runs li", timeout=120_000)
    assert "11 of" in page.inner_text("#runs li")
    page.wait_for_selector("img.overlay-water")
    screenshot(page, "area")

    page.click("#new-mission")
    page.wait_for_selector("#counts:text('click the map to place the start')")
    click_lonlat(page, *truth["start"])
    for target in truth["targets"]:
        click_lonlat(page, *target)
    s = truth["size"] / 400
    click_lonlat(page, *synthetic_lake.lonlat(200 * s, 140 * s - 110 * s - 4))  # on the shore
    page.wait_for_selector("#warnings .warn:has-text('moved')")
    assert "target 4" in page.inner_text("#warnings")
    screenshot(page, "mission-editor")
    page.click(".marker[data-kind=target]:text('4')")
    page.click(".leaflet-popup button:text('Delete')")
    page.wait_for_selector("#counts:text('3 targets')")
    assert page.inner_text("#warnings") == ""

    page.fill("input[name=name]", "June survey")
    page.click("#plan")
    page.wait_for_selector("#stats", timeout=120_000)
    assert "/policies/" in page.url
    stats = page.inner_text("#stats")
    assert "exact" in stats
    worlds = page.locator("#worlds li")
    contingencies = int(stats.split("Contingencies")[1].split()[0])
    assert worlds.count() == contingencies >= 2
    # The most probable branch is drawn; a leaf of the tree draws exactly its own branch.
    page.locator("#tree .node").last.click()
    assert page.evaluate("window.voyageur.lakeMap.groups.branches.getLayers().length") == 1
    assert page.locator("#worlds li.selected").count() == 1
    page.locator("#tree .node").first.click()  # the root: every branch
    assert page.evaluate("window.voyageur.lakeMap.groups.branches.getLayers().length") == (
        contingencies
    )
    tooltip_edges = page.evaluate(
        "window.voyageur.lakeMap.groups.graph.getLayers()[0].getLayers()"
        ".filter(l => l.feature.properties.p_block > 0).length"
    )
    assert tooltip_edges >= 2  # the strait's pinch point and a windy crossing
    screenshot(page, "policy")

    page.click("#compare-button")
    page.wait_for_selector("#comparison tbody tr", timeout=120_000)
    rows = page.locator("#comparison tbody tr")
    assert rows.count() == 5 and "PCCTP" in rows.first.inner_text()
    page.wait_for_selector("#comparison-chart")
    screenshot(page, "comparison")

    page.locator("#worlds li").first.click()
    with page.expect_download() as download:
        page.click("#export-qgc")
    plan = json.loads(download.value.path().read_text())
    assert plan["fileType"] == "Plan" and plan["mission"]["items"]
    assert download.value.suggested_filename.endswith("-branch-0.plan")
    assert page.errors == []


def _policy(server, synthetic_lake, name="Live lake"):
    """A planned mission through the API, as a script would make one."""
    headers = {"Authorization": f"Bearer {server.tokens['planner']}"}
    truth = synthetic_lake.truth
    with httpx.Client(base_url=server.url, headers=headers, timeout=30) as c:
        area = c.post("/v1/areas", json={"name": name, "bbox": truth["bbox"]}).json()
        body = {"years": [2019, 2020, 2021, 2022], "max_cloud_cover": 90}
        job = c.post(
            f"/v1/areas/{area['id']}/imagery-jobs",
            json=body | {"catalog": str(synthetic_lake.catalog)},
        )
        assert job.status_code == 202, job.text
        wait_job(c, job.json()["id"])
        mission = c.post(
            "/v1/missions",
            json={"area_id": area["id"], "start": truth["start"], "targets": truth["targets"]},
        ).json()
        job = c.post(f"/v1/missions/{mission['id']}/plan-jobs", json={}).json()
        policy_id = wait_job(c, job["id"])["result"]["policy_id"]
        branches = c.get(f"/v1/policies/{policy_id}/branches.geojson").json()
    return policy_id, branches


def _execution(server, policy_id: int) -> int:
    """ASV-1 (registered once) set to run the policy, as an operator starts it."""
    admin = {"Authorization": f"Bearer {server.tokens['admin']}"}
    httpx.post(f"{server.url}/v1/boats", json={"name": "ASV-1"}, headers=admin)  # 409: known
    started = httpx.post(
        f"{server.url}/v1/executions",
        json={"boat": "ASV-1", "policy_id": policy_id},
        headers={"Authorization": f"Bearer {server.tokens['operator']}"},
    )
    assert started.status_code == 201, started.text
    return int(started.json()["id"])


def _states(branch, first, count, known):
    """States along a branch: position, heading, the edge being tried with its timer."""
    line = branch["geometry"]["coordinates"]
    outcome = branch["properties"]["outcomes"][0]
    edge = f"{outcome['edge'][0]}-{outcome['edge'][1]}"
    out = []
    for seq in range(first, first + count):
        lon, lat = line[min(seq * 3, len(line) - 1)]
        out.append(
            ExecutionState(
                seq=seq,
                time_utc=dt.datetime(2026, 6, 1, 10, 0, tzinfo=dt.UTC) + dt.timedelta(seconds=seq),
                lon=lon,
                lat=lat,
                heading_rad=0.3,
                speed_mps=1.1,
                edge_states={edge: known},
                decision_path=[] if known == "ambiguous" else [f"{edge}:{known}"],
                timer_edge=edge if known == "ambiguous" else None,
                timer_remaining_s=300.0 if known == "ambiguous" else None,
                visited_targets=[],
                health={"executor": "ok", "gps": "fix"},
            )
        )
    return out


def _edge_colours(page, branch):
    """The colours the map draws the branch's first uncertain passage in."""
    u, v = branch["properties"]["outcomes"][0]["edge"]
    return page.evaluate(
        "([u, v]) => window.voyageur.lakeMap.groups.graph.getLayers()[0].getLayers()"
        ".filter(l => [l.feature.properties.u, l.feature.properties.v].sort().join() =="
        " [u, v].sort().join()).map(l => l.options.color)",
        [u, v],
    )


def test_the_live_page_follows_a_boat_and_catches_up_after_the_link_drops(
    page, web_server, synthetic_lake
):
    policy_id, branches = _policy(web_server, synthetic_lake)
    branch = next(f for f in branches["features"] if f["properties"]["outcomes"])
    execution = _execution(web_server, policy_id)
    boat = {"Authorization": f"Bearer {web_server.tokens['boat']}"}

    sign_in(page, web_server, "operator")
    page.goto(f"{web_server.url}/map/#/executions/{execution}")
    page.wait_for_selector("#link[data-state=up]")
    for state in _states(branch, 0, 20, "ambiguous"):
        posted = httpx.post(
            f"{web_server.url}/v1/executions/{execution}/states",
            json={"states": [state.model_dump(mode="json")]},
            headers=boat,
        )
        assert posted.status_code == 200, posted.text
    page.wait_for_selector("#seq:text('19')")
    assert page.get_attribute("#panel", "data-trail-points") == "20"
    assert "left" in page.inner_text("#timer")
    assert page.locator("#edges .tag.ambiguous").count() == 1
    assert _edge_colours(page, branch) == ["#e6a700"]  # not yet known: yellow
    screenshot(page, "live")

    # The server dies; while the laptop is cut off the boat's states reach the history.
    web_server.kill()
    page.wait_for_selector("#link[data-state=down]")
    engine = make_engine(web_server.database_url)
    store_states(sessionmaker(engine), execution, "ASV-1", _states(branch, 20, 20, "traversable"))
    engine.dispose()
    web_server.start()
    page.wait_for_selector("#seq:text('39')", timeout=30_000)
    assert page.get_attribute("#panel", "data-trail-points") == "40"
    assert page.locator("#edges .tag.traversable").count() == 1
    assert page.inner_text("#timer") == "no timer running"
    assert _edge_colours(page, branch) == ["#1a9c4a"]  # the passage found open: green
    screenshot(page, "live-after-reconnect")

    page.click("#operator button:text('Pause')")
    page.wait_for_selector("#commands:has-text('sent pause')")
    commands = httpx.get(
        f"{web_server.url}/v1/executions/{execution}/commands", headers=boat
    ).json()
    assert [c["command"] for c in commands] == ["pause"]

    # No fix to time the next try: the boat's watchdog took the passage as blocked, undecided.
    state = _states(branch, 40, 1, "blocked")[0]
    edge = next(iter(state.edge_states))
    state = state.model_copy(update={"undecided_edges": [edge]})
    httpx.post(
        f"{web_server.url}/v1/executions/{execution}/states",
        json={"states": [state.model_dump(mode="json")]},
        headers=boat,
    )
    page.wait_for_selector("#seq:text('40')")
    assert page.locator("#edges .tag.blocked").count() == 1
    assert page.locator("#edges .tag.undecided").count() == 1
    assert _edge_colours(page, branch) == ["#d33a2c"]  # taken as blocked: red
    assert page.errors == [] or all("WebSocket" in e for e in page.errors)

    sign_in(page, web_server, "viewer")
    page.goto(f"{web_server.url}/map/#/executions/{execution}")
    page.wait_for_selector("#seq:text('40')")
    assert page.locator("#operator").count() == 0


def _boat_on_screen(page) -> dict:
    """Where the live page draws the boat: its marker's lon, lat, and whether its icon lies
    inside the map as the browser renders it."""
    return page.evaluate(
        "() => { const m = window.voyageur.lakeMap; if (!m.groups.boat) return null;"
        " const marker = m.groups.boat.getLayers().find(l => l.getLatLng && !l.getLatLngs);"
        " if (!marker) return null;"
        " const at = marker.getLatLng();"
        " const icon = marker.getElement().getBoundingClientRect();"
        " const box = m.map.getContainer().getBoundingClientRect();"
        " const x = icon.left + icon.width / 2, y = icon.top + icon.height / 2;"
        " return {lon: at.lng, lat: at.lat, visible: icon.width > 0"
        "   && x >= box.left && x <= box.right && y >= box.top && y <= box.bottom}; }"
    )


def test_a_boat_sailing_the_servers_package_is_drawn_on_the_lake(
    page, web_server, synthetic_lake, tmp_path
):
    """The seam end to end: the boat fetches the package the server wrote, the simulated
    boat sails it and posts its states, and the page draws the boat on the lake (once it
    sent 0, 0 for a whole mission and the page never showed it)."""
    import subprocess
    import sys
    from pathlib import Path

    from shared.net import free_port
    from tests.fixtures.waiting import wait_until

    policy_id, _ = _policy(web_server, synthetic_lake, "Sailed lake")
    execution = _execution(web_server, policy_id)
    voyageur = [str(Path(sys.executable).parent / "voyageur"), "onboard"]
    token = ["--token", web_server.tokens["boat"]]
    package = tmp_path / "package.json"
    server = ["--server", web_server.url, *token]
    fetched = subprocess.run(
        [*voyageur, "fetch", *server, "--execution", str(execution), "--out", str(package)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert fetched.returncode == 0, fetched.stderr
    run = [*voyageur, "sim", "--package", str(package), *server]
    sail = ["--speedup", "40", "--hold-s", "5", "--state-dir", str(tmp_path / "boat")]
    boat = subprocess.Popen(
        [*run, *sail, "--listen", f"tcp/127.0.0.1:{free_port()}"],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp_path / "boat.log", "wb"),  # noqa: SIM115 (the child's)
    )
    west, south, east, north = synthetic_lake.truth["bbox"]
    try:
        sign_in(page, web_server, "operator")
        page.goto(f"{web_server.url}/map/#/executions/{execution}")
        first = wait_until(lambda: _boat_on_screen(page), 60, "the boat on the live page")
        later = wait_until(
            lambda: (
                (b := _boat_on_screen(page))
                and abs(b["lon"] - first["lon"]) + abs(b["lat"] - first["lat"]) > 2e-4
                and b
            ),
            90,
            "the boat under way",
            poll_s=0.5,
        )
        screenshot(page, "live-sailing-boat")
    finally:
        boat.kill()
        boat.wait(timeout=30)
    for where in (first, later):
        assert west <= where["lon"] <= east and south <= where["lat"] <= north, where
        assert where["visible"], "the boat's icon is off the map"
    assert page.errors == [], page.errors
