"""GPS faults never decide a passage: an outage does not run the timer out, one outlier past
the goal does not arrive, dead reckoning is no fix, and where no good fix can time an attempt a
watchdog ends it undecided and the mission goes on by the blocked branch. Driven through the
real Atom node (NMEA over UDP) and through the simulator."""

from __future__ import annotations

import datetime as dt
import socket
import time

import pytest

from onboard.comms.link import LinkOptions
from onboard.comms.package import load_package
from onboard.executor.arrival import Fix
from onboard.executor.mission import MissionMap
from onboard.nodes.atom import AtomNode, AtomOptions
from onboard.sim.hardware import nmea_epoch
from onboard.sim.run import Simulation
from onboard.sim.world import DegradedZone, World
from shared.geo import LocalFrame
from shared.messages import ExecutorParameters
from shared.net import free_port
from shared.planning.instance import Instance
from shared.planning.policy import Policy
from shared.planning.solve import solve
from tests.fixtures.packages import ORIGIN, write_package

STRAIT_M = 30.0
# A strait (0-1) straight to the target, and a long sheltered way round by 2.
INSTANCE = {
    "nodes": [{"id": 0, "x": 0.0, "y": 0.0}, {"id": 1, "x": STRAIT_M, "y": 0.0},
              {"id": 2, "x": 15.0, "y": -150.0}],
    "edges": [{"u": 0, "v": 1, "cost": STRAIT_M, "p_block": 0.3},
              {"u": 0, "v": 2, "cost": 151.0}, {"u": 2, "v": 1, "cost": 151.0}],
    "start": 0,
    "targets": [1],
}  # fmt: skip


class _Atom:
    """The real Atom node, its GPS fed NMEA over loopback UDP, stepped on a test clock."""

    def __init__(self, tmp_path, **executor) -> None:
        package = write_package(INSTANCE, tmp_path / "package.json")
        port = free_port()
        link = LinkOptions(state_dir=tmp_path / "atom", listen=(f"tcp/127.0.0.1:{free_port()}",))
        options = AtomOptions(gps=f"udp:127.0.0.1:{port}", link=link, executor=executor)
        self.node = AtomNode(load_package(package), options)
        self.port, self.t = port, 0.0
        self.frame = LocalFrame(*ORIGIN)
        self.gps = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def fix(self, x: float, quality: int = 1, speed: float = 1.0) -> None:
        """0.2 s: one receiver epoch at (x, 0), then two control steps."""
        epoch = nmea_epoch(
            Fix(x, 0.0, quality, 1.0, 0.0, speed), self.frame, dt.datetime.now(dt.UTC)
        )
        self.gps.sendto(("\r\n".join(epoch) + "\r\n").encode(), ("127.0.0.1", self.port))
        time.sleep(0.01)  # loopback delivery
        self.silence(0.2)

    def silence(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.1)):
            self.t += 0.1
            self.node.step(self.t, 0.1)

    def sail(self, x0: float, x1: float) -> None:
        x = x0
        while x < x1:
            self.fix(x)
            x += 0.2

    def close(self) -> None:
        self.gps.close()
        self.node.close()


@pytest.fixture
def atom(tmp_path):
    boat = _Atom(tmp_path, sample_hold_s=0.0)
    yield boat
    boat.close()


def test_an_outage_mid_attempt_does_not_run_the_timer_out(atom):
    memory = atom.node.executor.memory
    assert memory.phase == "attempt" and memory.timer_limit_s == pytest.approx(90.0)
    atom.sail(0.0, 3.0)
    before = memory.timer_used_s
    atom.silence(240.0)  # no sentence at all for four minutes: longer than the whole timer
    atom.fix(3.2)
    assert memory.phase == "attempt", "an outage decided the passage"
    assert memory.timer_used_s == pytest.approx(before, abs=0.5)
    assert atom.node.health(atom.t)["gps"].startswith("quality 1")
    atom.sail(3.4, STRAIT_M + 1)
    assert memory.edge_states["0-1"] == "traversable" and memory.edge_evidence == {}


def test_one_outlier_past_the_goal_is_rejected_not_an_arrival(atom):
    memory = atom.node.executor.memory
    atom.sail(0.0, 5.0)
    atom.fix(STRAIT_M + 3.0)  # one good-quality fix 3 m past the goal, the boat 25 m short
    atom.fix(5.2)
    assert memory.phase == "attempt" and memory.edge_states["0-1"] == "ambiguous"
    assert atom.node.executor.gate.rejected == 1
    assert "1 outliers rejected" in atom.node.health(atom.t)["gps"]
    assert "1 implausible fixes rejected" in atom.node.health(atom.t)["executor"]


def test_dead_reckoning_is_not_a_fix(atom):
    memory = atom.node.executor.memory
    atom.sail(0.0, 2.0)
    used = memory.timer_used_s
    for _ in range(50):  # the receiver's own guess at the goal (GGA quality 6), for 10 s
        atom.fix(STRAIT_M, quality=6)
    assert memory.phase == "attempt" and memory.timer_used_s == pytest.approx(used, abs=0.3)
    assert atom.node.command.mode == "hold", "no measured position: the boat holds"


def _mission(**params):
    document = solve(INSTANCE).policy
    assert document is not None
    policy = Policy.parse(document)
    mission = MissionMap.build(Instance.parse(INSTANCE), frame=LocalFrame(*ORIGIN))
    config = ExecutorParameters(sample_hold_s=0.0, **params)
    return policy, mission, config


def test_the_timer_never_counts_a_gap_between_fixes():
    """The executor alone, fed nothing for four minutes (a node that does not tick it in
    silence): the fix after the gap does not bring the gap's time with it."""
    policy, mission, config = _mission()
    sim = Simulation(policy, mission, World.sample(mission, 0), config=config)
    executor, t = sim.executor, 0.0
    for i in range(15):
        t = i * 0.2
        executor.update(Fix(i * 0.2, 0.0, 1, 1.0, 0.0, 1.0), t)
    before = executor.memory.timer_used_s
    executor.update(Fix(3.2, 0.0, 1, 1.0, 0.0, 1.0), t + 240.0)
    assert executor.memory.phase == "attempt", "a gap in the fixes decided the passage"
    assert executor.memory.timer_used_s <= before + config.max_fix_gap_s


def test_no_fix_where_the_timer_must_run_ends_the_attempt_undecided_and_goes_on():
    policy, mission, config = _mission(watchdog_s=300.0)
    # The strait is blocked, and under the trees by the blockage there is no fix at all.
    trees = DegradedZone(STRAIT_M / 2, 0.0, radius_m=12.0, quality=0)
    world = World.sample(mission, 0, states={"0-1": False}, degraded=[trees])
    sim = Simulation(policy, mission, world, seed=2, config=config)
    out = sim.run(max_sim_s=3 * 3600)
    assert out.status == "done", "the boat waited against the obstacle"
    assert out.sim_time_s < 1800
    assert out.edges["0-1"] == {"truth": "blocked", "found": "blocked", "by": "watchdog"}
    assert out.targets_visited == 1 and out.route[-1] == "0"  # by the way round
    state = sim.executor.state(sim.last_fix, "2026-06-01T10:00:00Z")
    assert state.undecided_edges == ["0-1"]
    assert "0-1 undecided" in state.health["executor"]


def test_an_outage_in_the_simulator_delays_the_attempt_but_does_not_decide_it():
    policy, mission, config = _mission()
    world = World.sample(mission, 0, states={"0-1": True})
    world.gps_outages.append((5.0, 245.0))
    sim = Simulation(policy, mission, world, seed=1, config=config)
    out = sim.run(max_sim_s=3600)
    assert out.edges["0-1"]["found"] == "traversable", out.as_dict()
    assert out.status == "done" and out.route == ["0", "1", "0"]


def test_when_the_local_stack_gives_up_on_an_attempt_the_passage_is_blocked_at_once():
    """Weeds across the strait that no sensor sees: the boat is stopped, backs off and tries
    again, and after its retries the stack says it is stuck; the executor takes that as the
    passage's answer instead of waiting out its timer."""
    from dataclasses import replace

    policy, mission, config = _mission(timer_margin_s=600.0)  # a timer that would wait long
    world = World.sample(mission, 0, states={"0-1": False}, walls=True)
    world.obstacles = [replace(o, kind="snag") for o in world.obstacles]
    sim = Simulation(policy, mission, world, seed=4, config=config, local_stack=True)
    out = sim.run(max_sim_s=1800)
    assert out.edges["0-1"] == {"truth": "blocked", "found": "blocked", "by": "stuck"}
    assert out.status == "done" and out.targets_visited == 1
