"""`voyageur demo --serve`: server, web map, a planned mission and a simulated boat over Zenoh;
the server ends up holding every state the boat sent, gaps filled from the boat's history, and
every one of them puts the boat on the lake, on the graph's water paths."""

from __future__ import annotations

import json
import socket
import sqlite3

from shared.net import free_port
from tests.fixtures.cli import voyageur, voyageur_process

TABLES = ("areas", "imagery_runs", "missions", "executions")


def _demo(out_dir):
    return voyageur_process(
        *("demo", "--serve", "--out-dir", str(out_dir), "--port", str(free_port())),
        *("--speedup", "400", "--exit-when-done"),
        env={"COLUMNS": "80"},  # not a terminal: Rich's default width
    )


def test_the_live_demo_sails_a_planned_mission_into_the_server(tmp_path):
    result = _demo(tmp_path)
    assert result.returncode == 0, result.stderr
    outcome = json.loads(result.stdout)
    # The printed links are whole on their lines (one was once cut at 80 columns: it did not
    # open), both signed in (the policy's once carried no token).
    assert f"  {outcome['live_page']}\n" in result.stderr
    policy_link = result.stderr.split("The policy:\n  ")[1].splitlines()[0]
    assert "/map/?token=" in policy_link and "/policies/" in policy_link
    # Libraries' narration (every HTTP request, every migration step) is not the demo's output.
    assert "httpx" not in result.stderr and "alembic" not in result.stderr
    assert outcome["status"] == "done" and outcome["findings_correct"]
    assert outcome["targets_visited"] == outcome["targets_reachable"] >= 2
    assert "/map/?token=" in outcome["live_page"] and "#/executions/" in outcome["live_page"]
    with sqlite3.connect(tmp_path / "server" / "voyageur.db") as db:
        seqs = [row[0] for row in db.execute("select seq from execution_states order by seq")]
    # The server connected to the boat after the boat had begun: its history filled the gap.
    assert seqs == list(range(1, seqs[-1] + 1)) and len(seqs) > 10
    with sqlite3.connect(tmp_path / "server" / "voyageur.db") as db:
        states = [json.loads(row[0]) for row in db.execute("select state from execution_states")]
    assert max(states, key=lambda s: s["seq"])["mode"] == "done"
    # Every state places the boat inside the lake's area (it once sent 0, 0 for a whole
    # mission), and the track keeps to the water path of the leg it is on.
    west, south, east, north = outcome["area_bbox"]
    outside = [
        (s["seq"], s["lon"], s["lat"])
        for s in states
        if not (west <= s["lon"] <= east and south <= s["lat"] <= north)
    ]
    assert not outside, outside[:5]
    assert 0 < outcome["max_off_path_m"] <= 15.0, outcome["max_off_path_m"]

    # What the boat found of the passages it attempted is kept, one row per passage, in the
    # states' own terms (an open passage is the one the boat then sailed through).
    with sqlite3.connect(tmp_path / "server" / "voyageur.db") as db:
        observed = dict(db.execute("select edge, outcome from passage_observations"))
    final = max(states, key=lambda s: s["seq"])["edge_states"]
    decided = {e: v for e, v in final.items() if v != "ambiguous"}
    assert observed == decided and observed, (observed, final)

    # Run again on the same folder: the area and its imagery are reused, not copied, and the
    # mission is planned with what the first boat found.
    again = _demo(tmp_path)
    assert again.returncode == 0, again.stderr
    with sqlite3.connect(tmp_path / "server" / "voyageur.db") as db:
        documents = [json.loads(r[0]) for r in db.execute("select document from instances")]
    learnt = [e for e in documents[-1]["edges"] if "p_block_satellite" in e]
    assert len(learnt) == len(observed), learnt
    assert all(e["observations"] == 1 and e["p_block"] != e["p_block_satellite"] for e in learnt)
    with sqlite3.connect(tmp_path / "server" / "voyageur.db") as db:
        count = {t: db.execute(f"select count(*) from {t}").fetchone()[0] for t in TABLES}
    assert count == {"areas": 1, "imagery_runs": 1, "missions": 1, "executions": 2}, count


def test_a_busy_port_is_named_at_once(tmp_path):
    """Another server on the port: one line saying so, before minutes of work (it was a
    traceback once the synthetic lake had been written)."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        run = voyageur("demo", "--serve", "--out-dir", str(tmp_path), "--port", str(port))
    assert run.returncode == 2, run.stderr
    assert f"port {port} on 127.0.0.1 is in use" in run.stderr and "--port" in run.stderr
    assert not (tmp_path / "lake").exists()
