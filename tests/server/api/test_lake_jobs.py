"""A lake job through the API: scenes from a catalogue to a stored graph, overlay and instance."""

from __future__ import annotations

import pytest

from server.settings import Settings
from tests.fixtures.jobs import wait


def lake_body(lake, **changes):
    truth = lake.truth
    body = {
        "bbox": truth["bbox"],
        "years": [2019, 2020, 2021, 2022],
        "max_cloud_cover": 90,
        "catalog": str(lake.catalog),
        "start": truth["start"],
        "targets": truth["targets"],
    }
    return body | changes


def test_lake_job_builds_a_graph_with_overlay_and_instance(lake_client, synthetic_lake):
    client, headers = lake_client
    with client:
        job = client.post("/v1/lake-jobs", json=lake_body(synthetic_lake), headers=headers)
        assert job.status_code == 202, job.text
        done = wait(client, headers, job.json()["id"], timeout=120)
        assert done["status"] == "succeeded", done
        assert done["result"]["pinch_edges"] == 1 and done["result"]["scenes_used"] == 11
        graph = client.get(f"/v1/graphs/{done['result']['graph_id']}", headers=headers).json()
        west, south, east, north = graph["bounds"]
        assert west < synthetic_lake.truth["start"][0] < east
        assert south < synthetic_lake.truth["start"][1] < north
        kinds = {f["properties"].get("kind") for f in graph["geojson"]["features"]}
        assert {"pinch", "windy", "deterministic", "windy_area"} <= kinds
        png = client.get(f"/v1/graphs/{graph['id']}/water.png", headers=headers)
        assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
        instance = client.get(f"/v1/instances/{graph['instance_id']}", headers=headers).json()
        plan = client.post(
            "/v1/plan-jobs", json={"instance_id": instance["id"]}, headers=headers
        ).json()
        assert wait(client, headers, plan["id"])["status"] == "succeeded"


def test_catalogues_outside_the_allowed_roots_are_refused(lake_client, synthetic_lake):
    client, headers = lake_client
    with client:
        refused = client.post(
            "/v1/lake-jobs", headers=headers, json=lake_body(synthetic_lake, catalog="/etc")
        )
        assert refused.status_code == 422 and "catalogues must lie under" in refused.text
        both = client.post(
            "/v1/lake-jobs",
            headers=headers,
            json=lake_body(synthetic_lake, area={"type": "Point", "coordinates": [0, 0]}),
        )
        assert both.status_code == 422 and "bbox or as area" in both.text


def test_settings_always_allow_the_data_directory(tmp_path):
    settings = Settings(data_dir=tmp_path)
    assert settings.allowed_catalog_roots[0] == tmp_path / "catalogs"


def test_policy_branches_follow_the_waterways(lake_client, synthetic_lake):
    client, headers = lake_client
    with client:
        done = wait(
            client,
            headers,
            client.post("/v1/lake-jobs", json=lake_body(synthetic_lake), headers=headers).json()[
                "id"
            ],
            timeout=120,
        )
        instance_id = done["result"]["instance_id"]
        plan = client.post("/v1/plan-jobs", json={"instance_id": instance_id}, headers=headers)
        planned = wait(client, headers, plan.json()["id"])
        policy_id = planned["result"]["policy_id"]
        geojson = client.get(f"/v1/policies/{policy_id}/branches.geojson", headers=headers).json()
    features = geojson["features"]
    assert len(features) == planned["result"]["contingencies"]
    assert sum(f["properties"]["probability"] for f in features) == pytest.approx(1.0)
    start = synthetic_lake.truth["start"]
    for f in features:
        line = f["geometry"]["coordinates"]
        assert line[0] == pytest.approx(start, abs=2e-4) and line[-1] == pytest.approx(
            start, abs=2e-4
        )
        # Following the smoothed waterway paths gives more points than nodes on the route.
        assert len(line) >= 3
