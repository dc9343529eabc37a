"""The boat's executor node and a laptop monitor as separate processes over Zenoh on loopback:
a whole mission, a forged command, a kill -9 mid-edge and a resume, a Wi-Fi drop and the
history catching up."""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from onboard.executor.mission import MissionMap
from onboard.nodes.laptop import Monitor
from onboard.sim.world import World
from shared.messages import ExecutionState, OperatorCommand, command_key
from shared.net import free_port
from shared.planning.instance import Instance
from shared.signing import CommandSigner
from shared.zenoh_link import zenoh_config
from tests.fixtures import FIXTURES
from tests.fixtures.waiting import matching, wait_until

LAKE = FIXTURES / "pcctp" / "lake_3.json"
SEED = 4


def _now(monitor: Monitor) -> ExecutionState:
    state = monitor.latest()
    assert state is not None
    return state


def _command(signer, number, name):
    command = OperatorCommand(
        id=number, execution_id=1, command=name, issued_at=dt.datetime.now(dt.UTC)
    )
    return signer.sign(command).model_dump_json().encode()


def test_a_mission_over_zenoh_survives_a_kill_a_forgery_and_a_wifi_drop(tmp_path, package):
    path, instance = package
    server_key = CommandSigner.load_or_create(tmp_path / "server.pem")
    impostor = CommandSigner.load_or_create(tmp_path / "impostor.pem")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    command = [
        str(Path(sys.executable).parent / "voyageur"),
        *("onboard", "sim", "--package", str(path)),
        *("--state-dir", str(tmp_path / "boat"), "--listen", endpoint),
        *("--command-key", server_key.public_key, "--seed", str(SEED)),
        *("--speedup", "100", "--hold-s", "10", "--start-paused"),
    ]
    log = open(tmp_path / "boat.log", "ab")  # noqa: SIM115
    boat = subprocess.Popen(command, stdout=log, stderr=log)
    monitor = Monitor("ASV-1", 1, [endpoint])
    operator = None
    try:
        monitor.open()
        first = wait_until(monitor.latest, 30, "the first state")
        assert first.mode == "paused", "the boat must wait for the operator's go"
        operator = zenoh.open(zenoh_config([], [endpoint]))
        key = command_key("ASV-1", 1)
        commands = operator.declare_publisher(key)  # the boat's subscriber is reached
        wait_until(lambda: matching(commands), 10, "the boat's command key")
        commands.put(_command(impostor, 1, "resume"))
        wait_until(lambda: "1 rejected" in _now(monitor).health["commands"], 10, "the refusal")
        time.sleep(1.0)
        assert _now(monitor).mode == "paused", "a forged resume moved the boat"
        commands.put(_command(server_key, 1, "resume"))
        wait_until(lambda: _now(monitor).mode != "paused", 10, "the go")

        # kill -9 halfway along an uncertain passage.
        attempt = wait_until(
            lambda: (s := _now(monitor)).mode == "attempt" and s.timer_remaining_s and s,
            60,
            "an attempt",
        )
        time.sleep(0.3)
        os.kill(boat.pid, signal.SIGKILL)
        boat.wait()
        before = _now(monitor)
        assert before.mode == "attempt" and before.decision_path == attempt.decision_path

        boat = subprocess.Popen(command, stdout=log, stderr=log)
        resumed = wait_until(
            lambda: [s for s in monitor.states.values() if s.seq > before.seq], 30, "the resume"
        )[0]
        assert resumed.decision_path[: len(before.decision_path)] == before.decision_path
        if resumed.mode == "attempt":
            assert resumed.timer_edge == before.timer_edge
            assert resumed.timer_remaining_s is not None and before.timer_remaining_s is not None
            assert resumed.timer_remaining_s <= before.timer_remaining_s + 1e-6

        # A second laptop joining now gets the states sent before the restart too.
        late = Monitor("ASV-1", 1, [endpoint])
        late.open()
        try:
            caught_up = set(range(1, before.seq + 1))
            wait_until(lambda: late.states.keys() >= caught_up, 10, "the history")
        finally:
            late.close()

        commands.put(_command(server_key, 2, "pause"))
        wait_until(lambda: _now(monitor).mode == "paused", 10, "the pause")
        commands.put(_command(server_key, 1, "resume"))  # a replay: ignored
        time.sleep(1.0)
        assert _now(monitor).mode == "paused", "a replayed command was applied twice"
        commands.put(_command(server_key, 3, "resume"))
        wait_until(lambda: _now(monitor).mode != "paused", 10, "the resume")

        # The laptop loses Wi-Fi for a while; on its return the history fills the gap.
        monitor.close()
        time.sleep(1.5)
        monitor.open()
        final = wait_until(lambda: (s := _now(monitor)).mode == "done" and s, 120, "the end")
        assert boat.wait(timeout=30) == 0
    finally:
        if operator is not None:
            operator.close()
        monitor.close()
        if boat.poll() is None:
            boat.kill()
    seqs = sorted(monitor.states)
    assert seqs == list(range(1, seqs[-1] + 1)), "a gap in the states the laptop holds"
    times = [monitor.states[s].time_utc for s in seqs]
    assert times == sorted(times)
    mission = MissionMap.build(Instance.parse(instance))
    world = World.sample(mission, SEED)
    for edge, state in final.edge_states.items():
        if state != "ambiguous":
            assert state == ("traversable" if world.open_edges[edge] else "blocked"), edge
    outcome = json.loads((tmp_path / "boat.log").read_text().strip().splitlines()[-1])
    assert outcome["status"] == "done" and outcome["findings_correct"]
    assert outcome["targets_visited"] == outcome["targets_reachable"]
    assert sorted(final.visited_targets) == sorted(
        t for t in mission.targets if t in final.visited_targets
    )
    assert len(final.visited_targets) == outcome["targets_reachable"]
