"""What boats find of the passages is kept and learnt: a mission planned again after a boat
found its strait blocked plans with the posterior, and the evidence is there to read."""

from __future__ import annotations

import datetime as dt

import pytest

from server.api.security import TokenSpec, issue_tokens
from tests.fixtures.jobs import wait

STRENGTH = 4.0  # the server's default prior strength


def _plan(client, headers, mission_id, **body):
    job = client.post(f"/v1/missions/{mission_id}/plan-jobs", json=body, headers=headers)
    assert job.status_code == 202, job.text
    done = wait(client, headers, job.json()["id"], timeout=120)
    assert done["status"] == "succeeded", done
    return done["result"]


def _state(seq, edges, **extra):
    return {
        "seq": seq,
        "time_utc": dt.datetime(2026, 7, 2, 9, 0, seq, tzinfo=dt.UTC).isoformat(),
        "lon": 7.05,
        "lat": 46.2,
        "edge_states": edges,
        **extra,
    }


def test_a_passage_found_blocked_moves_the_next_plan(area_with_run, synthetic_lake, tmp_path):
    client, headers, area, _ = area_with_run
    truth = synthetic_lake.truth
    mission = client.post(
        "/v1/missions",
        json={"area_id": area["id"], "start": truth["start"], "targets": truth["targets"]},
        headers=headers,
    ).json()
    first = _plan(client, headers, mission["id"])
    document = client.get(f"/v1/instances/{first['instance_id']}", headers=headers).json()[
        "document"
    ]
    passages = [e for e in document["edges"] if e.get("p_block")]
    assert passages and not any("p_block_satellite" in e for e in passages)  # nothing seen yet
    pinch = next(e for e in passages if e["kind"] == "pinch")
    key = f"{pinch['u']}-{pinch['v']}"
    others = {f"{e['u']}-{e['v']}": "ambiguous" for e in passages if e is not pinch}

    tokens = issue_tokens(
        f"sqlite:///{tmp_path / 'voyageur.db'}",
        {
            "admin": TokenSpec("a", "admin"),
            "operator": TokenSpec("o", "operator"),
            "boat": TokenSpec("b", "boat", boat="ASV-1"),
        },
    )
    as_ = {k: {"Authorization": f"Bearer {t}"} for k, t in tokens.items()}
    assert client.post("/v1/boats", json={"name": "ASV-1"}, headers=as_["admin"]).status_code == 201
    runs = [
        client.post(
            "/v1/executions",
            json={"boat": "ASV-1", "policy_id": first["policy_id"]},
            headers=as_["operator"],
        ).json()["id"]
        for _ in range(2)
    ]
    # The first mission finds the strait blocked (and resends the state after a link drop).
    states = [
        _state(1, {key: "ambiguous", **others}),
        _state(2, {key: "blocked", **others}),
        _state(3, {key: "blocked", **others}),
    ]
    url = f"/v1/executions/{runs[0]}/states"
    assert client.post(url, json={"states": states[:2]}, headers=as_["boat"]).status_code == 200
    assert client.post(url, json={"states": states[1:]}, headers=as_["boat"]).status_code == 200
    # The second never timed its attempt (no good fix): undecided is no evidence.
    undecided = _state(4, {key: "blocked", **others}, undecided_edges=[key])
    url = f"/v1/executions/{runs[1]}/states"
    assert client.post(url, json={"states": [undecided]}, headers=as_["boat"]).status_code == 200

    p = pinch["p_block"]
    learnt = (STRENGTH * p + 1) / (STRENGTH + 1)
    report = client.get(f"/v1/instances/{first['instance_id']}/passages", headers=headers)
    assert report.status_code == 200, report.text
    evidence = next(r for r in report.json() if f"{r['u']}-{r['v']}" == key)
    assert evidence["p_block_satellite"] == evidence["p_block_planned"] == p
    assert evidence["kind"] == "pinch"
    assert evidence["p_block_now"] == pytest.approx(learnt)
    assert (evidence["blocked"], evidence["open"]) == (1, 0)
    assert evidence["history"] == pytest.approx([p, learnt])
    assert [(o["outcome"], o["season"], o["execution_id"]) for o in evidence["observations"]] == [
        ("blocked", "summer", runs[0])
    ]
    lo, hi = evidence["interval_90"]
    assert lo < learnt < hi

    # Planned again: the new lake graph (its own instance) finds the observation by place.
    second = _plan(client, headers, mission["id"])
    assert second["graph"]["passages_learnt"] == 1
    again = client.get(f"/v1/instances/{second['instance_id']}", headers=headers).json()
    edge = next(e for e in again["document"]["edges"] if e.get("kind") == "pinch")
    assert edge["p_block"] == round(learnt, 4)
    assert (edge["p_block_satellite"], edge["observations"]) == (p, 1)
    graph = client.get(f"/v1/graphs/{second['graph_id']}", headers=headers).json()
    drawn = next(
        f["properties"]
        for f in graph["geojson"]["features"]
        if f["properties"].get("kind") == "pinch"
    )
    assert drawn["p_block"] == edge["p_block"] and drawn["p_block_satellite"] == p
    evidence = client.get(f"/v1/instances/{second['instance_id']}/passages", headers=headers)
    row = next(r for r in evidence.json() if r["p_block_satellite"] == p)
    assert row["p_block_planned"] == round(learnt, 4)
    assert [o["instance_id"] for o in row["observations"]] == [first["instance_id"]]

    # A scientist may plan with the imagery alone.
    plain = _plan(client, headers, mission["id"], learn=False)
    unlearnt = client.get(f"/v1/instances/{plain['instance_id']}", headers=headers).json()
    edge = next(e for e in unlearnt["document"]["edges"] if e.get("kind") == "pinch")
    assert edge["p_block"] == p and "p_block_satellite" not in edge
