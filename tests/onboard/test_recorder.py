"""MCAP logs of a mission: compressed, rotated, readable, small; replayed into the executor."""

from __future__ import annotations

import datetime as dt
import json

from onboard.recorder import Recorder, read_log
from onboard.runtime import BoatRuntime, RuntimeOptions
from server.loadtest import free_port
from shared.messages import ExecutionState, GpsFix
from tests.onboard.test_runtime_zenoh import package  # noqa: F401  (fixture)
from tests.voyageur.test_cli import voyageur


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
    messages = read_log(recorder.files)
    assert len(messages) == 3000 + 600
    times = [t for _, t, _ in messages]
    assert times == sorted(times)
    assert [m.x_m for topic, _, m in messages if topic == "gps"] == list(range(3000))


def test_a_recorded_mission_replays_to_the_same_decisions_and_logs_little(tmp_path, package):  # noqa: F811
    path, _ = package
    options = RuntimeOptions(
        state_dir=tmp_path / "boat",
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        speedup=2000,
        sample_hold_s=10,
        log_dir=tmp_path / "logs",
        linger_s=0,
    )
    runtime = BoatRuntime(json.loads(path.read_text()), options)
    outcome = runtime.run()
    assert outcome["status"] == "done"
    logs = sorted((tmp_path / "logs").glob("*.mcap"))
    recorder = runtime.link.recorder
    assert recorder is not None
    megabytes_per_minute = recorder.bytes_written / 1e6 / (outcome["sim_time_s"] / 60)
    assert megabytes_per_minute <= 20  # the seed system logged about 1 GB a minute
    replayed = voyageur(
        "onboard", "replay", *map(str, logs), "--package", str(path), "--hold", "10"
    )
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    result = json.loads(replayed.stdout)
    assert result["matches_log"] and result["fixes"] > 100
    assert result["replayed"]["mode"] == "done"
