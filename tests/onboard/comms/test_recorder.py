"""MCAP logs of a mission: compressed, rotated, readable, small; replayed into the executor."""

from __future__ import annotations

import datetime as dt
import json

from onboard.comms.link import LinkOptions
from onboard.comms.package import load_package
from onboard.comms.recorder import Recorder, read_log
from onboard.nodes.simulated import BoatRuntime, RuntimeOptions
from shared.messages import ExecutionState, GpsFix
from shared.net import free_port
from tests.fixtures.cli import voyageur


def test_logs_rotate_and_read_back_in_order(tmp_path):
    recorder = Recorder(tmp_path, max_bytes=20_000)
    for i in range(3000):
        recorder.write(
            "gps",
            GpsFix(time_s=i * 0.2, x_m=i, y_m=0, quality=1, hdop=1, heading_rad=0, speed_mps=1),
            i * 0.2,
        )
        if i % 5 == 0:
            state = ExecutionState(seq=i, time_utc=dt.datetime.now(dt.UTC), lon=7, lat=46)
            recorder.write("state", state, i * 0.2)
    recorder.close()
    assert len(recorder.files) > 1
    log = read_log(recorder.files)
    assert not log.truncated and not log.notes
    messages = log.messages
    assert len(messages) == 3000 + 600
    times = [t for _, t, _ in messages]
    assert times == sorted(times)
    assert [m.x_m for topic, _, m in messages if topic == "gps"] == list(range(3000))


def test_a_recorded_mission_replays_to_the_same_decisions_and_logs_little(tmp_path, package):
    path, _ = package
    link = LinkOptions(
        state_dir=tmp_path / "boat",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        log_dir=tmp_path / "logs",
    )
    options = RuntimeOptions(link, speedup=2000, executor={"sample_hold_s": 10}, linger_s=0)
    runtime = BoatRuntime(load_package(path), options)
    outcome = runtime.run()
    assert outcome["status"] == "done"
    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    recorder = runtime.link.recorder
    assert recorder is not None
    megabytes_per_minute = recorder.bytes_written / 1e6 / (outcome["sim_time_s"] / 60)
    assert megabytes_per_minute <= 20  # the seed system logged about 1 GB a minute
    replayed = voyageur(
        "onboard", "replay", *map(str, logs), "--package", str(path), "--hold-s", "10"
    )
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    result = json.loads(replayed.stdout)
    assert result["matches_log"] and result["fixes"] > 100
    assert result["replayed"]["mode"] == "done"


def test_a_kill_9_loses_at_most_the_last_second_of_log_and_replay_says_so(tmp_path, package):
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from tests.fixtures.waiting import wait_until

    path, _ = package
    logs, state_dir = tmp_path / "logs", tmp_path / "boat"
    command = [
        str(Path(sys.executable).parent / "voyageur"),
        *("onboard", "sim", "--package", str(path), "--speedup", "5"),
        *("--state-dir", str(state_dir), "--log-dir", str(logs)),
        *("--listen", f"tcp/127.0.0.1:{free_port()}"),
    ]
    boat = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        saved = state_dir / "execution.json"
        wait_until(
            lambda: saved.exists() and json.loads(saved.read_text())["seq"] >= 10, 60, "states"
        )
        os.kill(boat.pid, signal.SIGKILL)
        boat.wait(timeout=10)
    finally:
        if boat.poll() is None:
            boat.kill()
    sent = json.loads(saved.read_text())["seq"]  # the last state the boat had sent
    files = sorted(logs.glob("*.mcap"))
    assert files and files[-1].stat().st_size > 0
    log = read_log(files)
    assert list(log.truncated) == [files[-1].name], "the file being written is cut short"
    logged = [m.seq for topic, _, m in log.messages if topic == "state"]
    # States go out twice a second: a second lost is at most about two of them.
    assert logged and logged[-1] >= sent - 3, (logged[-1:], sent)
    replayed = voyageur("onboard", "replay", *map(str, files), "--package", str(path))
    assert "Traceback" not in replayed.stderr, replayed.stderr
    result = json.loads(replayed.stdout)
    assert result["fixes"] > 10 and result["logged"] is not None
    assert "recovered" in result["notes"][0] and "recovered" in replayed.stderr
    assert result["matches_log"], result  # the same decisions up to the last logged state


def test_log_lines_are_recorded_beside_the_messages_they_explain(tmp_path):
    """What a process logs while recording lands on the `log` topic, at the boat's time of
    the message before it, with its exception."""
    import logging

    from shared.logs import LineHandler

    recorder = Recorder(tmp_path)
    handler = LineHandler(recorder.write_line)
    logger = logging.getLogger("onboard.test")
    logger.addHandler(handler)
    try:
        fix = GpsFix(time_s=12.5, x_m=1, y_m=0, quality=1, hdop=1, heading_rad=0, speed_mps=1)
        recorder.write("gps", fix, 12.5)
        logger.warning("the GPS went quiet for %d s", 3)
        try:
            raise TimeoutError("no fix")
        except TimeoutError:
            logger.exception("gave up waiting")
    finally:
        logger.removeHandler(handler)
        recorder.close()
    lines = [(t, m) for topic, t, m in read_log(recorder.files).messages if topic == "log"]
    assert [(t, m.level, m.message) for t, m in lines] == [
        (12.5, "WARNING", "the GPS went quiet for 3 s"),
        (12.5, "ERROR", "gave up waiting"),
    ]
    assert lines[0][1].logger == "onboard.test" and "TimeoutError: no fix" in lines[1][1].error
