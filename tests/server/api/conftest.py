"""Fixtures of the API's tests."""

from __future__ import annotations

import pytest

from tests.fixtures.jobs import planner_client, wait

IMAGERY = {"years": [2019, 2020, 2021, 2022], "max_cloud_cover": 90}


@pytest.fixture
def lake_client(tmp_path, synthetic_lake):
    root = synthetic_lake.catalog.parent.parent
    client, headers = planner_client(
        tmp_path, workers=1, data_dir=tmp_path / "data", catalog_roots=[root]
    )
    return client, headers


@pytest.fixture
def area_with_run(lake_client, synthetic_lake):
    client, headers = lake_client
    with client:
        area = client.post(
            "/v1/areas",
            json={"name": "Synthetic lake", "bbox": synthetic_lake.truth["bbox"]},
            headers=headers,
        )
        assert area.status_code == 201, area.text
        body = IMAGERY | {"catalog": str(synthetic_lake.catalog)}
        job = client.post(f"/v1/areas/{area.json()['id']}/imagery-jobs", json=body, headers=headers)
        assert job.status_code == 202, job.text
        done = wait(client, headers, job.json()["id"], timeout=120)
        assert done["status"] == "succeeded", done
        run = client.get(f"/v1/imagery-runs/{done['result']['imagery_run_id']}", headers=headers)
        yield client, headers, area.json(), run.json()
