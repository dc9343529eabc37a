"""Areas, imagery runs and their overlays, and missions planned on them, through the API."""

from __future__ import annotations

import io
import math

import matplotlib.image as mpimg
import pytest

from tests.fixtures.jobs import wait


def _mercator(lon: float, lat: float) -> tuple[float, float]:
    return math.radians(lon), math.log(math.tan(math.pi / 4 + math.radians(lat) / 2))


def overlay_pixel(image, bounds, lon, lat):
    """The overlay pixel under (lon, lat), placed as a web map places it (linear in Mercator)."""
    west, south, east, north = bounds
    x0, y0 = _mercator(west, south)
    x1, y1 = _mercator(east, north)
    x, y = _mercator(lon, lat)
    height, width = image.shape[:2]
    col = int((x - x0) / (x1 - x0) * width)
    row = int((y1 - y) / (y1 - y0) * height)
    return image[row, col]


def test_an_imagery_run_serves_overlays_that_sit_where_the_map_puts_them(
    area_with_run, synthetic_lake
):
    client, headers, area, run = area_with_run
    assert run["area_id"] == area["id"] and run["summary"]["scenes_used"] == 11
    assert set(run["overlays"]) == {"water", "truecolour", "turbidity", "chlorophyll"}
    # The layer switch names what the picture is: the nine clearest of the 11 scenes.
    assert run["overlays"]["truecolour"]["title"] == "true colour, median of 9 clear scenes"
    start = synthetic_lake.truth["start"]
    land = synthetic_lake.lonlat(8, 8)  # a corner of the picture, far from the lake
    for layer, entry in run["overlays"].items():
        png = client.get(entry["url"], headers=headers)
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        image = mpimg.imread(io.BytesIO(png.content), format="png")
        assert image.shape[2] == 4
        on_water = overlay_pixel(image, entry["bounds"], *start)
        on_land = overlay_pixel(image, entry["bounds"], *land)
        if layer == "water":
            assert on_water[3] > 0.7 and on_land[3] == 0.0
        elif layer in ("turbidity", "chlorophyll"):  # drawn over the water only
            assert on_water[3] > 0.8 and on_land[3] == 0.0
        else:
            # Water is darker than vegetated shore, and bluer than it is red.
            assert on_water[3] == 1.0 and on_water[:3].sum() < on_land[:3].sum()
            assert on_water[2] > on_water[0]
    listed = client.get(f"/v1/areas/{area['id']}/imagery-runs", headers=headers).json()
    assert [r["id"] for r in listed] == [run["id"]]
    tif = client.get(f"/v1/imagery-runs/{run['id']}/water_probability.tif", headers=headers)
    assert tif.status_code == 200 and tif.content[:2] in (b"II", b"MM")
    missing = client.get(f"/v1/imagery-runs/{run['id']}/sky.png", headers=headers)
    assert missing.status_code == 404 and "layers are water, truecolour" in missing.text


def test_points_snap_to_sure_water_with_a_warning(area_with_run, synthetic_lake):
    client, headers, _, run = area_with_run
    s = synthetic_lake.truth["size"] / 400
    near_shore = synthetic_lake.lonlat(200 * s, 140 * s - 110 * s - 4)  # just west of the lake
    points = [synthetic_lake.truth["start"], near_shore, synthetic_lake.lonlat(8, 8)]
    snapped = client.post(
        f"/v1/imagery-runs/{run['id']}/snap", json={"points": points}, headers=headers
    )
    assert snapped.status_code == 200, snapped.text
    on_water, shore, far = snapped.json()
    assert on_water["ok"] and on_water["off_m"] == 0 and on_water["message"] == "on sure water"
    assert shore["ok"] and 0 < shore["off_m"] <= 150 and "moved" in shore["message"]
    assert not far["ok"] and "more than the snap radius" in far["message"]


def test_a_mission_is_planned_on_the_newest_run_and_keeps_its_plans(area_with_run, synthetic_lake):
    client, headers, area, run = area_with_run
    truth = synthetic_lake.truth
    body = {"area_id": area["id"], "name": "June survey", "start": truth["start"]}
    made = client.post(
        "/v1/missions", json=body | {"targets": truth["targets"][:2]}, headers=headers
    )
    assert made.status_code == 201, made.text
    mission = made.json()
    moved = client.put(
        f"/v1/missions/{mission['id']}", json=body | {"targets": truth["targets"]}, headers=headers
    )
    assert moved.status_code == 200 and len(moved.json()["targets"]) == 3
    assert moved.json()["updated_at"] >= mission["updated_at"]
    job = client.post(f"/v1/missions/{mission['id']}/plan-jobs", json={}, headers=headers)
    assert job.status_code == 202, job.text
    done = wait(client, headers, job.json()["id"], timeout=120)
    assert done["status"] == "succeeded", done
    result = done["result"]
    assert result["status"] == "exact" and result["graph"]["pinch_edges"] == 1
    plans = client.get(f"/v1/missions/{mission['id']}/plans", headers=headers).json()
    assert [(p["graph_id"], p["policy_id"]) for p in plans] == [
        (result["graph_id"], result["policy_id"])
    ]
    assert plans[0]["imagery_run_id"] == run["id"]
    policy = client.get(f"/v1/policies/{result['policy_id']}", headers=headers).json()
    assert plans[0]["expected_cost"] == pytest.approx(policy["expected_cost"])
    instance = client.get(f"/v1/instances/{result['instance_id']}", headers=headers).json()
    assert len(instance["document"]["targets"]) == 3
    water = client.get(f"/v1/graphs/{result['graph_id']}/water.png", headers=headers)
    assert water.status_code == 200 and water.content[:4] == b"\x89PNG"
    branches = client.get(f"/v1/policies/{result['policy_id']}/branches.geojson", headers=headers)
    assert len(branches.json()["features"]) == result["contingencies"]


def test_mission_and_area_mistakes_are_named(area_with_run, synthetic_lake):
    client, headers, area, _ = area_with_run
    truth = synthetic_lake.truth

    def mission(**changes):
        body = {"area_id": area["id"], "start": truth["start"], "targets": truth["targets"]}
        return client.post("/v1/missions", json=body | changes, headers=headers)

    outside = mission(targets=[[0.0, 0.0]])
    assert (
        outside.status_code == 422 and "target 1 (0.000000, 0.000000) lies outside" in outside.text
    )
    twice = mission(targets=[truth["targets"][0], truth["targets"][0]])
    assert twice.status_code == 422 and "target 2 is at the same place as target 1" in twice.text
    assert mission(area_id=999).status_code == 422
    many = mission(targets=[truth["targets"][0]] * 16)
    assert many.status_code == 422 and "the limit is 15" in many.text

    same = client.post(
        "/v1/areas", json={"name": area["name"], "bbox": [0, 0, 0.1, 0.1]}, headers=headers
    )
    assert same.status_code == 409 and "choose another name" in same.text
    huge = client.post("/v1/areas", json={"name": "Huge", "bbox": [0, 0, 5, 5]}, headers=headers)
    assert huge.status_code == 422 and "more than the limit" in huge.text
    point = client.post(
        "/v1/areas",
        json={"name": "Point", "geometry": {"type": "Point", "coordinates": [7.0, 46.0]}},
        headers=headers,
    )
    assert point.status_code == 422 and "geometry" in point.text
    kept = client.delete(f"/v1/areas/{area['id']}", headers=headers)
    assert kept.status_code == 409

    empty = client.post(
        "/v1/areas", json={"name": "Empty", "bbox": [7, 46, 7.01, 46.01]}, headers=headers
    )
    unplanned = client.post(
        "/v1/missions",
        json={
            "area_id": empty.json()["id"],
            "start": [7.001, 46.001],
            "targets": [[7.005, 46.005]],
        },
        headers=headers,
    )
    no_imagery = client.post(
        f"/v1/missions/{unplanned.json()['id']}/plan-jobs", json={}, headers=headers
    )
    assert no_imagery.status_code == 422 and "has no imagery yet" in no_imagery.text


def test_areas_are_found_by_name_and_by_overlap(lake_client):
    client, headers = lake_client
    with client:
        for name, bbox in [
            ("Lac Léman east", [6.8, 46.3, 6.9, 46.4]),
            ("Loch Ness", [-4.6, 57.2, -4.5, 57.3]),
        ]:
            assert (
                client.post(
                    "/v1/areas", json={"name": name, "bbox": bbox}, headers=headers
                ).status_code
                == 201
            )
        by_name = client.get("/v1/areas", params={"q": "loch"}, headers=headers).json()
        assert [a["name"] for a in by_name] == ["Loch Ness"]
        overlapping = client.get(
            "/v1/areas", params={"bbox": "6.85,46.35,7,47"}, headers=headers
        ).json()
        assert [a["name"] for a in overlapping] == ["Lac Léman east"]
        assert overlapping[0]["bbox"] == pytest.approx([6.8, 46.3, 6.9, 46.4])
        bad = client.get("/v1/areas", params={"bbox": "6,46"}, headers=headers)
        assert bad.status_code == 422 and "west,south,east,north" in bad.text
        empty = client.post(
            "/v1/areas", json={"name": "Spare", "bbox": [1, 1, 1.01, 1.01]}, headers=headers
        )
        assert client.delete(f"/v1/areas/{empty.json()['id']}", headers=headers).status_code == 204
        assert client.get(f"/v1/areas/{empty.json()['id']}", headers=headers).status_code == 404


def test_a_branch_exports_as_a_qgroundcontrol_mission(area_with_run, synthetic_lake):
    client, headers, area, _ = area_with_run
    truth = synthetic_lake.truth
    mission = client.post(
        "/v1/missions",
        json={"area_id": area["id"], "start": truth["start"], "targets": truth["targets"]},
        headers=headers,
    ).json()
    job = client.post(f"/v1/missions/{mission['id']}/plan-jobs", json={}, headers=headers).json()
    policy_id = wait(client, headers, job["id"], timeout=120)["result"]["policy_id"]
    branches = client.get(f"/v1/policies/{policy_id}/branches.geojson", headers=headers).json()
    last = len(branches["features"]) - 1
    got = client.get(
        f"/v1/policies/{policy_id}/branches/{last}/qgc.plan", params={"hold_s": 90}, headers=headers
    )
    assert got.status_code == 200 and "attachment" in got.headers["content-disposition"]
    plan = got.json()
    assert plan["fileType"] == "Plan" and plan["mission"]["vehicleType"] == 11
    items = plan["mission"]["items"]
    home = plan["mission"]["plannedHomePosition"]
    assert home[:2] == pytest.approx([truth["start"][1], truth["start"][0]], abs=2e-4)
    assert items[-1]["params"][4:6] == pytest.approx(home[:2])
    holds = [i for i in items if i["params"][0] == 90]
    route = branches["features"][last]["properties"]["route"]
    assert len(holds) == len(
        {n for n in route if n != route[0]} & set(_targets(client, headers, policy_id))
    )
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    # Simplified, yet never fewer waypoints than legs, never more than the drawn route.
    coordinates = branches["features"][last]["geometry"]["coordinates"]
    assert len(route) - 1 <= len(items) < len(coordinates)
    outside = client.get(f"/v1/policies/{policy_id}/branches/{last + 1}/qgc.plan", headers=headers)
    assert outside.status_code == 404 and f"numbered 0 to {last}" in outside.text


def _targets(client, headers, policy_id):
    policy = client.get(f"/v1/policies/{policy_id}", headers=headers).json()
    instance = client.get(f"/v1/instances/{policy['instance_id']}", headers=headers).json()
    return instance["document"]["targets"]


def _metres(a, b):
    dx = (a[0] - b[0]) * 111_320 * math.cos(math.radians(a[1]))
    return math.hypot(dx, (a[1] - b[1]) * 110_540)


def test_the_imagery_suggests_sampling_sites_spread_over_its_water_quality(
    area_with_run, synthetic_lake
):
    """The synthetic lake has a turbid inflow in its main basin and an algal bloom in its
    second: each index's most extreme suggestion lies in it, every site on sure water."""
    client, headers, _, run = area_with_run
    url = f"/v1/imagery-runs/{run['id']}/sites"
    for index, hot_spot in (("ndti", "turbid_inflow"), ("ndci", "bloom")):
        got = client.get(url, params={"count": 5, "index": index}, headers=headers)
        assert got.status_code == 200, got.text
        body = got.json()
        sites = body["sites"]
        assert len(sites) == 5 and body["index"] == index
        values = [s["value"] for s in sites]
        assert values == sorted(values, reverse=True)  # the most extreme first
        top = (sites[0]["lon"], sites[0]["lat"])
        assert _metres(top, synthetic_lake.truth[hot_spot]) < 300, (top, index)
        # The suggestions span the index: the top above the lake's 95th percentile, the
        # lowest below its median.
        assert values[0] > body["percentiles"]["p95"] and values[-1] < body["percentiles"]["p50"]
        assert sum(s["share"] for s in sites) == pytest.approx(1.0, abs=1e-3)
        snapped = client.post(
            f"/v1/imagery-runs/{run['id']}/snap",
            json={"points": [[s["lon"], s["lat"]] for s in sites]},
            headers=headers,
        ).json()
        assert all(p["ok"] and p["off_m"] == 0 for p in snapped), snapped  # on sure water
        distances = [
            _metres((a["lon"], a["lat"]), (b["lon"], b["lat"]))
            for a in sites
            for b in sites
            if a is not b
        ]
        assert min(distances) > 100  # spread out, not heaped on one spot
    png = client.get(run["overlays"]["turbidity"]["url"], headers=headers)
    assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
    assert "turbidity (NDTI)" in run["overlays"]["turbidity"]["title"]
    too_many = client.get(url, params={"count": 16}, headers=headers)
    assert too_many.status_code == 422 and "count" in too_many.text
    wrong = client.get(url, params={"index": "secchi"}, headers=headers)
    assert wrong.status_code == 422 and "ndti" in wrong.text
