"""The web map in a real browser against a real server: plan a mission by clicking, inspect the
policy, export it; follow a boat live through a server crash."""

from __future__ import annotations

import datetime as dt
import json
import re
import time

import httpx
import pytest
from sqlalchemy.orm import sessionmaker

from server.db.engine import make_engine
from server.live.service import store_states
from shared.messages import ExecutionState
from tests.fixtures.browser import (
    api_client,
    click_lonlat,
    colour_name,
    passage_pixels,
    screenshot,
    sign_in,
    wait_job,
)


def _answers_or_shows_progress(page, answer: str) -> None:
    """Within a second of a click the page shows the answer or a progress bar."""
    page.wait_for_selector(f"{answer}, .progress", timeout=1000)


def test_plan_a_mission_by_clicking_and_inspect_every_branch(
    page, web_server, synthetic_lake, record_property
):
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
    _answers_or_shows_progress(page, "#runs li")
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
    clicked = time.perf_counter()
    page.click("#plan")
    _answers_or_shows_progress(page, "#stats")
    page.wait_for_selector("#stats", timeout=120_000)
    page.wait_for_selector(".route-arrow")  # the most probable branch, drawn
    # What a scientist waits for, in the suite's timings (a figure, not a pass/fail limit).
    waited = time.perf_counter() - clicked
    record_property("seconds: Plan click to policy drawn (3 targets)", waited)
    assert "/policies/" in page.url
    stats = page.inner_text("#stats")
    assert "exact" in stats
    worlds = page.locator("#worlds li")
    contingencies = int(stats.split("Contingencies")[1].split()[0])
    assert worlds.count() == contingencies >= 2
    # The most probable branch is drawn as a route; a leaf of the tree draws its own branch,
    # with arrows for its direction and its targets numbered in the order it samples them.
    layers = "window.voyageur.lakeMap.groups.{}?.getLayers().length || 0"
    page.locator("#tree .node").last.click()
    assert page.locator("#worlds li.selected").count() == 1
    assert page.evaluate(layers.format("halo")) == 0
    page.wait_for_selector(".route-arrow")
    assert page.locator(".route-arrow").count() >= 3
    order = page.locator(".order").all_inner_texts()
    assert order == [f"#{i}" for i in range(1, len(order) + 1)] and order
    page.locator("#tree .node").first.click()  # the root: every branch, as a halo
    assert page.evaluate(layers.format("halo")) == contingencies
    assert page.locator(".route-arrow").count() == 0
    tooltip_edges = page.evaluate(
        "window.voyageur.lakeMap.groups.passages.getLayers()"
        ".filter(g => g.getLayers && g.getLayers()[0].options.edgeKey).length"
    )
    assert tooltip_edges >= 2  # the strait's pinch point and a windy crossing
    # Every node the decisions name is labelled on the map with that id.
    tree = page.inner_text("#tree")
    named = set(re.findall(r"try (\w+)–(\w+)", tree))
    labels = set(page.locator(".marker[data-node]").all_inner_texts())
    assert named and {n for pair in named for n in pair} <= labels
    assert "sampling" in tree  # a decision says which targets it samples on the way
    legend = page.inner_text("#legend")
    for what in ("windy", "selected branch", "water probability", "start", "target"):
        assert what in legend, what
    assert "clairvoyant" in page.inner_text("#regret-help")
    assert "No boat has run this policy yet" in page.inner_text("#executions")
    screenshot(page, "policy")

    page.click("#compare-button")
    _answers_or_shows_progress(page, "#comparison")
    page.wait_for_selector("#comparison tbody tr", timeout=120_000)
    rows = page.locator("#comparison tbody tr")
    assert rows.count() == 5 and "PCCTP" in rows.first.inner_text()
    verdict = page.inner_text("#verdict")
    assert "less than the best baseline" in verdict or "Every method ties" in verdict
    page.wait_for_selector("#comparison-chart")
    screenshot(page, "comparison")

    page.locator("#worlds li").first.click()
    files = {}
    for button in ("Policy JSON", "GeoJSON", "QGC .plan (selected branch)"):
        with page.expect_download() as download:
            page.click(f"#exports button:text('{button}')")
        files[download.value.suggested_filename] = json.loads(download.value.path().read_text())
    policy = next(v for k, v in files.items() if k.endswith(".json") and "branches" not in k)
    branches = next(v for k, v in files.items() if k.endswith("-branches.geojson"))
    plan = next(v for k, v in files.items() if k.endswith("-branch-0.plan"))
    assert policy["expected_cost"] > 0 and "root" in policy["document"]
    assert len(branches["features"]) == contingencies
    # The .plan by QGroundControl's rules: home at the start, numbered waypoint items, and a
    # sampling hold exactly at the targets this branch reaches, once each, in its order.
    mission = plan["mission"]
    assert plan["fileType"] == "Plan" and mission["version"] == 2
    assert mission["plannedHomePosition"][:2] == pytest.approx(truth["start"][::-1], abs=2e-3)
    items = mission["items"]
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    holds = [c for i in items if i["params"][0] > 0 for c in (i["params"][5], i["params"][4])]
    instance = page.evaluate(f"window.voyageur.api.get('/v1/instances/{policy['instance_id']}')")
    document = instance["document"]
    feature = branches["features"][0]["properties"]
    reached = [n for n in dict.fromkeys(feature["route"]) if n in document["targets"]]
    where = {n["id"]: (n["lon"], n["lat"]) for n in document["nodes"]}
    assert holds == pytest.approx([c for n in reached for c in where[n]], abs=1e-5)

    # An operator starts the policy on a boat from the page.
    sign_in(page, web_server, "operator")
    httpx.post(
        f"{web_server.url}/v1/boats",
        json={"name": "ASV-1"},
        headers={"Authorization": f"Bearer {web_server.tokens['admin']}"},
    )  # 409 when another test registered it first
    page.goto(f"{web_server.url}/map/#/policies/{policy['id']}")
    page.fill("input[name=boat]", "ASV-1")
    page.click("button:text('Start execution')")
    page.wait_for_selector("#link[data-state=up]")
    assert "/executions/" in page.url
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
    with api_client(server, "admin") as c:
        c.post("/v1/boats", json={"name": "ASV-1"})  # 409: known
    with api_client(server, "operator") as c:
        started = c.post("/v1/executions", json={"boat": "ASV-1", "policy_id": policy_id})
    assert started.status_code == 201, started.text
    return int(started.json()["id"])


def _states(branch, first, count, known, time_scale=1.0):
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
                time_scale=time_scale,
            )
        )
    return out


def _seen(page, branch) -> list[str]:
    """What a person sees along the branch's first uncertain passage: a colour name at each of
    five points of its stroke, whatever is drawn over it."""
    u, v = branch["properties"]["outcomes"][0]["edge"]
    key = "-".join(sorted([str(u), str(v)]))
    return [colour_name(p) for p in passage_pixels(page, key)]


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
    # Not yet known: the passage's own yellow shows, not the purple of the branch drawn with it
    # (once every matching branch was stacked over the passages in solid purple).
    assert page.get_attribute("#panel", "data-branch") != ""
    assert _seen(page, branch) == ["yellow"] * 5
    assert page.is_hidden("#time-scale")  # a real boat's clock is the operator's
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
    assert _seen(page, branch) == ["green"] * 5  # the passage found open
    screenshot(page, "live-after-reconnect")

    page.click("#operator button:text('Pause')")
    page.wait_for_selector("#commands .command:has-text('pause (#')")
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
    assert _seen(page, branch) == ["red"] * 5  # taken as blocked
    assert page.errors == [] or all("WebSocket" in e for e in page.errors)

    # A simulated boat at 20x: the timer says whose clock it counts on.
    trying = _states(branch, 41, 1, "ambiguous", time_scale=20.0)[0]
    httpx.post(
        f"{web_server.url}/v1/executions/{execution}/states",
        json={"states": [trying.model_dump(mode="json")]},
        headers=boat,
    )
    page.wait_for_selector("#seq:text('41')")
    assert "20× faster than real time" in page.inner_text("#time-scale")
    assert "20× real time" in page.inner_text("#timer-note")

    # The mission ends: a summary, no speed, no operator buttons to press.
    done = trying.model_copy(
        update={
            "seq": 42,
            "mode": "done",
            "timer_edge": None,
            "timer_remaining_s": None,
            "visited_targets": ["1"],
            "speed_mps": 0.0,
        }
    )
    httpx.post(
        f"{web_server.url}/v1/executions/{execution}/states",
        json={"states": [done.model_dump(mode="json")]},
        headers=boat,
    )
    page.wait_for_selector("#summary:has-text('Mission over')")
    summary = page.inner_text("#summary")
    assert "Targets sampled" in summary and "1 of " in summary and "Sailed" in summary
    assert page.is_hidden("#speed")
    assert all(b.is_disabled() for b in page.locator("#operator button").all())
    assert page.get_attribute("#panel", "data-branch") == ""
    screenshot(page, "live-done")

    # The policy's page lists the boats that ran it: the way to this page without a link.
    page.goto(f"{web_server.url}/map/#/policies/{policy_id}")
    page.wait_for_selector(f"#executions a:text('Execution {execution}')")
    assert "ASV-1" in page.inner_text("#executions") and "done" in page.inner_text("#executions")

    sign_in(page, web_server, "viewer")
    page.goto(f"{web_server.url}/map/#/executions/{execution}")
    page.wait_for_selector("#seq:text('42')")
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


def test_an_area_drawn_over_another_and_points_typed_as_coordinates(
    page, web_server, synthetic_lake
):
    """Drawing a new area where one exists places corners (a click once opened the old area);
    a search that finds nothing says so; points can be typed as lon, lat."""
    truth = synthetic_lake.truth
    headers = {"Authorization": f"Bearer {web_server.tokens['planner']}"}
    with httpx.Client(base_url=web_server.url, headers=headers, timeout=30) as c:
        area = c.post("/v1/areas", json={"name": "Under the pen", "bbox": truth["bbox"]}).json()
        body = {
            "years": [2019, 2020],
            "max_cloud_cover": 90,
            "catalog": str(synthetic_lake.catalog),
        }
        wait_job(c, c.post(f"/v1/areas/{area['id']}/imagery-jobs", json=body).json()["id"])
    try:
        sign_in(page, web_server, "planner")
        page.wait_for_selector("#areas li a:text('Under the pen')")
        west, south, east, north = truth["bbox"]
        inner = [west + (east - west) * 0.3, south + (north - south) * 0.3]
        outer = [west + (east - west) * 0.6, south + (north - south) * 0.7]
        page.click("text=Draw on map")
        click_lonlat(page, *inner)
        click_lonlat(page, *outer)
        assert page.evaluate("location.hash") in ("", "#/")  # still drawing here
        drawn = [float(v) for v in page.input_value("#new-area input[name=bbox]").split(",")]
        assert drawn == pytest.approx([inner[0], inner[1], outer[0], outer[1]], abs=5e-4)
        page.fill("input[type=search]", "no such lake")
        page.wait_for_selector("#areas li:has-text('No area')")
        assert "no such lake" in page.inner_text("#areas")

        page.goto(f"{web_server.url}/map/#/areas/{area['id']}/new-mission")
        page.wait_for_selector("#counts:text('click the map to place the start')")
        page.fill("#typed-point input", f"{truth['start'][0]}, {truth['start'][1]}")
        page.press("#typed-point input", "Enter")
        page.wait_for_selector("#counts:text('start placed · 0 targets')")
        target = truth["targets"][0]
        page.fill("#typed-point input", f"{target[0]} {target[1]}")
        page.click("#typed-point button")
        page.wait_for_selector("#counts:text('start placed · 1 targets')")
        # Drag the target a little east, as a person would; saved, the mission has it there.
        marker = page.locator(".marker[data-kind=target]").bounding_box()
        x, y = marker["x"] + marker["width"] / 2, marker["y"] + marker["height"] / 2
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 15, y, steps=5)
        page.mouse.move(x + 30, y, steps=5)
        page.mouse.up()
        page.fill("input[name=name]", "Dragged")
        page.click("#save")
        page.wait_for_selector("#toast:text('mission saved')")
        saved = httpx.get(f"{web_server.url}/v1/missions?area_id={area['id']}", headers=headers)
        moved = saved.json()[0]["targets"][0]
        assert moved[0] > target[0] + 1e-4 and moved[1] == pytest.approx(target[1], abs=1e-4)
        page.fill("#typed-point input", "north of the island")
        page.click("#typed-point button")
        page.wait_for_selector("#panel .error:has-text('lon, lat in degrees')")
        assert page.errors == [], page.errors
    finally:
        httpx.delete(f"{web_server.url}/v1/areas/{area['id']}", headers=headers)
