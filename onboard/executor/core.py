"""The policy executor: walks a PCCTP policy on the water (seed paper Sections V-A and VI-B).

Each decision is a path of nodes, then an attempt of an ambiguous edge or the end. The
executor hands the local planner the waterway to the next node (the global path), detects
arrival from GPS, holds at each target to sample, and on an attempt starts a timer whose
limit comes from the edge's length, the nominal speed and a factor: arrival in time means
traversable; a timeout means blocked, and the boat returns to the edge's start. The outcome
picks the next decision.

GPS faults never decide a passage. The timer counts only the time between two consecutive good
fixes (at most `max_fix_gap_s` of it), so an outage or a degraded fix at an edge's end never
turns into a false "blocked"; a fix that implies an impossible jump is rejected (`FixGate`),
so one outlier past the goal never turns into a false "traversable". Where the timer cannot
run at all (no good fix under the trees by a blockage), a watchdog ends the attempt after
`watchdog_s` as *undecided*: the boat goes back to where it began and the policy takes the
blocked branch, the conservative one. When the local stack gives up against an obstacle
(`stuck` after its retries), the attempt ends blocked at once on that evidence.

A leg the policy takes as open can be blocked too (a fallen tree, a boom across a channel):
its own timer (`sure_leg_factor`), the local stack giving up on it, or an operator says so,
and the boat goes back to the node it left and replans there with the shared solver; an
operator's `add_target` replans at the next node (`docs/boat.md`, Replanning on board).

The executor is a pure state machine driven by `update(fix, now)`; it owns no thread and no
link, so the simulator, the Zenoh node and the tests drive the same code.
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import networkx as nx

from onboard.executor.arrival import Arrival, Fix, FixGate, FixVerdict
from onboard.executor.mission import MissionMap, Point, pair, polyline_length
from onboard.executor.state import ExecutionMemory, StateStore
from shared.errors import PolicyError
from shared.messages import ExecutionState, ExecutorParameters, OperatorCommand, ReplanReport
from shared.planning.policy import Decision, Policy, policy_sha256
from shared.planning.solve import SolveStatus, solve

log = logging.getLogger(__name__)

__all__ = ["Executor", "Guidance"]


@dataclass(frozen=True)
class Guidance:
    """What the local planner and controller should do now."""

    mode: Literal["follow", "hold", "stop"]
    path: list[Point]  # the global path to follow (metres, local frame); [here] when holding
    speed_mps: float = 0.0


class Executor:
    def __init__(
        self,
        policy: Policy,
        mission: MissionMap,
        store: StateStore | None = None,
        config: ExecutorParameters | None = None,
    ) -> None:
        self.policy = policy
        self.mission = mission
        self.store = store
        self.config = config or ExecutorParameters()
        self.package_sha256 = policy_sha256(policy)
        self.gate = FixGate(self.config)
        self.last_verdict: FixVerdict = "none"
        self._prev_good = False
        loaded = store.load(self.package_sha256) if store is not None else None
        self.resumed = loaded is not None
        self.memory = loaded or ExecutionMemory(
            policy_sha256=self.package_sha256, node=mission.start
        )
        if self.memory.policy is not None:  # replanned on board before a restart
            self.policy = Policy.model_validate(self.memory.policy)
        self.sha256 = policy_sha256(self.policy)
        if not self.resumed:
            self.memory.edge_states = {k: "ambiguous" for k, p in mission.p_block.items() if p > 0}
            self._visit(mission.start)
        self._last_now: float | None = None
        self._last_fix = Fix(*mission.nodes[self.memory.node or mission.start], quality=0)
        self._since_save = 0.0
        self._arrival: Arrival | None = None
        self._enter_phase()
        self._save()

    # The tree

    def decision(self) -> Decision:
        node = self.policy.root
        for outcome in self.memory.outcomes:
            ok = outcome.endswith(":traversable")
            child = node.if_traversable if ok else node.if_blocked
            if child is None:
                raise PolicyError(f"outcome {outcome} has no branch in the policy")
            node = child
        return node

    @property
    def done(self) -> bool:
        return self.memory.phase == "done"

    def _path(self) -> list[str]:
        return [str(n) for n in self.decision().path]

    # Phases: where the boat is heading, and how to tell it got there

    def _goal(self) -> tuple[str, list[Point]] | None:
        """The node ahead and the waterway to it, or None when holding or done."""
        mem = self.memory
        if mem.phase == "travel":
            path = self._path()
            return path[mem.leg], self.mission.leg(path[mem.leg - 1], path[mem.leg])
        if mem.phase == "attempt":
            a, b = self._attempt()
            return b, self.mission.leg(a, b)
        if mem.phase == "return":
            a, b = self._attempt()
            return a, self.mission.leg(b, a)
        if mem.phase == "homing":
            route = mem.homing_route
            return route[1], self.mission.leg(route[0], route[1])
        if mem.phase == "retreat":
            far, near = mem.retreat
            return near, self.mission.leg(far, near)
        return None

    def current_leg(self) -> list[Point] | None:
        """The whole waterway of the leg being sailed (None when holding or done)."""
        goal = self._goal()
        return None if goal is None or self.memory.paused else goal[1]

    def _attempt(self) -> tuple[str, str]:
        attempt = self.decision().attempt
        assert attempt is not None
        return str(attempt[0]), str(attempt[1])

    def _enter_phase(self) -> None:
        """Settle the phase (skip empty legs, known outcomes) and arm arrival detection."""
        mem = self.memory
        while True:
            if mem.phase == "travel" and mem.leg >= len(self._path()):
                decision = self.decision()
                if decision.attempt is None:
                    mem.phase = "done"
                    continue
                a, b = self._attempt()
                known = mem.edge_states.get(pair(a, b), "ambiguous")
                if known == "blocked":  # marked by an operator: the boat stays at a
                    mem.outcomes.append(f"{a}-{b}:blocked")
                    mem.leg = 1
                    continue
                mem.phase = "attempt"
                length = self.mission.leg_length(a, b)
                c = self.config
                mem.timer_limit_s = (
                    None
                    if known == "traversable"
                    else length / c.nominal_speed_mps * c.timer_factor + c.timer_margin_s
                )
                mem.timer_used_s = mem.timer_stalled_s = 0.0
            if mem.phase == "homing" and len(mem.homing_route) < 2:
                mem.phase = "done"
            break
        goal = self._goal()
        if goal is None:
            self._arrival = None
            return
        _, leg = goal
        c = self.config
        self._arrival = Arrival(
            goal=leg[-1],
            before=leg[-2] if len(leg) > 1 else leg[-1],
            radius_m=c.arrival_radius_m,
            leave_radius_m=c.leave_radius_m,
            confirm=c.confirm_fixes,
        )

    def _visit(self, node: str) -> bool:
        """Mark a node reached; True when it is a target seen for the first time."""
        self.memory.node = node
        if not self.memory.route or self.memory.route[-1] != node:
            self.memory.route.append(node)  # back from a blocked attempt is no new arrival
        if self._is_target(node) and node not in self.memory.visited:
            self.memory.visited.append(node)
            return True
        return False

    def _is_target(self, node: str) -> bool:
        return node in self.mission.targets or node in self.memory.added_targets

    def _arrived(self, node: str) -> None:
        mem = self.memory
        first_target = self._visit(node)
        mem.leg_used_s = 0.0
        if mem.phase == "retreat":
            mem.retreat = []
            if mem.retreat_then == "home":
                self._go_home(from_node=node)
                return
            mem.phase, mem.leg = "travel", 1  # the replan below picks the decision
        elif mem.phase == "travel":
            mem.leg += 1
        elif mem.phase == "attempt":
            a, b = self._attempt()
            mem.edge_states[pair(a, b)] = "traversable"
            mem.outcomes.append(f"{a}-{b}:traversable")
            mem.phase, mem.leg, mem.timer_limit_s = "travel", 1, None
        elif mem.phase == "return":
            a, b = self._attempt()
            mem.outcomes.append(f"{a}-{b}:blocked")
            mem.phase, mem.leg = "travel", 1
        elif mem.phase == "homing":
            mem.homing_route = mem.homing_route[1:]
        replan_due = mem.pending_replan is not None and mem.phase not in ("homing", "done")
        if replan_due and not self._replan(node):  # no policy from here: on the way home
            return
        if first_target and self.config.sample_hold_s > 0 and mem.phase != "homing":
            mem.hold_left_s = self.config.sample_hold_s
            mem.phase = "hold"
            return
        self._enter_phase()

    def _timed_out(self, why: str = "timer") -> None:
        """End the attempt as blocked (`why`: timer, stuck, operator) or, when the watchdog
        ends it, undecided: treated as blocked, reported as undecided."""
        mem = self.memory
        a, b = self._attempt()
        key = pair(a, b)
        mem.edge_states[key] = "blocked"
        mem.edge_evidence[key] = why
        if why == "watchdog" and key not in mem.undecided:
            mem.undecided.append(key)
        mem.phase, mem.timer_limit_s, mem.timer_stalled_s = "return", None, 0.0
        self._enter_phase()

    def local_stack_stuck(self) -> bool:
        """The local stack gave up against an obstacle after its retries: on an attempt that
        is evidence enough, and the passage is blocked now; on a leg taken as open, that leg
        is blocked and the boat goes back and replans. True when it changed the plan."""
        phase = self.memory.phase
        if phase == "attempt" and self.memory.timer_limit_s is not None:
            self._timed_out("stuck")
        elif phase in ("travel", "homing"):
            self._leg_blocked("stuck")
        else:
            return False
        self._save()
        return True

    # Replanning on board

    def _leg_blocked(self, why: str) -> None:
        """The leg being sailed, taken as open, is blocked (`why`: timer, stuck, operator):
        mark it, go back to the node it starts from, and replan there (or, homing, find
        another way home)."""
        mem = self.memory
        if mem.phase == "travel":
            path = self._path()
            near, far = path[mem.leg - 1], path[mem.leg]
        else:
            near, far = mem.homing_route[0], mem.homing_route[1]
        key = pair(near, far)
        mem.retreat_then = "home" if mem.phase == "homing" else "replan"
        then = "to replan" if mem.retreat_then == "replan" else "and home another way"
        log.warning("%s-%s is blocked (%s): back to %s %s", near, far, why, near, then)
        mem.edge_states[key] = "blocked"
        mem.edge_evidence[key] = why
        if mem.retreat_then == "replan":
            mem.pending_replan = f"{near}-{far} found blocked ({why})"
        mem.retreat, mem.phase, mem.leg_used_s = [far, near], "retreat", 0.0
        self._enter_phase()

    def _leg_limit_s(self) -> float | None:
        """How long the leg being sailed may take (good-fix time) before it counts as blocked."""
        c = self.config
        goal = self._goal()
        if c.sure_leg_factor <= 0 or goal is None:
            return None
        length = polyline_length(goal[1])
        return length / c.nominal_speed_mps * c.sure_leg_factor + c.timer_margin_s

    def _replan(self, node: str) -> bool:
        """Solve again from `node` with what the boat knows (the shared solver, time-limited)
        and follow the new policy; with none (no way home over what is known), go home.
        True when it found a policy, False when the boat now goes home."""
        mem, instance = self.memory, self.mission.instance
        reason = mem.pending_replan or "replan"
        mem.pending_replan = None
        began = time.perf_counter()
        if instance is None:
            log.warning("cannot replan (%s): the mission has no instance; going home", reason)
            self._go_home(from_node=node)
            return False
        edges = {pair(e.u, e.v): (e.u, e.v) for e in instance.edges}
        ids = {str(n.id): n.id for n in instance.nodes}
        blocked_sure = {
            k for k, v in mem.edge_states.items() if v == "blocked" and self.mission.p_block[k] == 0
        }
        document = instance.model_dump(mode="json", exclude_none=True)
        document["edges"] = [
            e for e in document["edges"] if pair(e["u"], e["v"]) not in blocked_sure
        ]
        targets = list(instance.targets)
        targets += [ids[t] for t in mem.added_targets if ids[t] not in targets]
        document["targets"] = targets
        known = [
            {"u": edges[k][0], "v": edges[k][1], "state": v}
            for k, v in mem.edge_states.items()
            if v != "ambiguous" and self.mission.p_block[k] > 0
        ]
        start = {
            "current": ids[node],
            "visited": [ids[t] for t in mem.visited],
            "edge_states": known,
        }
        result = solve(document, time_limit_s=self.config.replan_time_limit_s, start_state=start)
        report = ReplanReport(
            number=len(mem.replans) + 1,
            reason=reason[:300],
            node=node,
            status=result.status.value,
            expected_cost_m=result.expected_cost,
            seconds=round(time.perf_counter() - began, 4),
            dropped_targets=[str(t) for t in result.dropped_targets],
        )
        if result.policy is None or result.status is SolveStatus.INVALID_INPUT:
            log.warning("replan from %s found no policy (%s): going home", node, result.message)
            mem.replans.append(report.model_dump(exclude={"policy"}))
            mem.replan_seq = mem.seq + 1
            self._go_home(from_node=node)
            return False
        self.policy = Policy.model_validate(result.policy)
        self.sha256 = policy_sha256(self.policy)
        report = report.model_copy(update={"policy_sha256": self.sha256})
        log.info("replanned from %s (%s): expected %.0f m more", node, reason, result.expected_cost)
        mem.policy = result.policy
        mem.replans.append(report.model_dump(exclude={"policy"}))
        mem.replan_seq = mem.seq + 1
        mem.outcomes, mem.phase, mem.leg, mem.timer_limit_s = [], "travel", 1, None
        return True

    # Driving it

    def update(self, fix: Fix | None, now: float) -> Guidance:
        """Feed a GPS fix (None: none came) at monotonic time `now` (seconds); get what to
        do next."""
        dt = 0.0 if self._last_now is None else max(0.0, now - self._last_now)
        self._last_now = now
        mem, c = self.memory, self.config
        verdict: FixVerdict = "none" if fix is None else self.gate.check(fix, now)
        self.last_verdict = verdict
        if fix is not None:
            mem.distance_m += abs(fix.speed_mps) * dt  # odometry: GPS noise would add metres
            if verdict != "outlier":  # guidance starts where the boat is, not where it jumped
                self._last_fix = fix
        mem.elapsed_s += dt
        # Time counts for the timer only between two consecutive good fixes, at most
        # max_fix_gap_s of it: an outage or a run of poor fixes never decides a passage.
        covered = min(dt, c.max_fix_gap_s) if verdict == "good" and self._prev_good else 0.0
        self._prev_good = verdict == "good"
        before = (mem.phase, len(mem.outcomes), mem.leg, len(mem.visited), mem.paused)
        if not mem.paused:
            if mem.phase == "hold":
                mem.hold_left_s = max(0.0, mem.hold_left_s - dt)
                if mem.hold_left_s == 0:
                    mem.phase = "travel"
                    self._enter_phase()
            elif mem.phase == "attempt" and mem.timer_limit_s is not None:
                mem.timer_used_s += covered
                mem.timer_stalled_s = 0.0 if covered > 0 else mem.timer_stalled_s + dt
            elif mem.phase in ("travel", "homing"):
                mem.leg_used_s += covered
            if self._arrival is not None and fix is not None:
                goal = self._goal()
                if goal is not None and self._arrival.update(fix, verdict):
                    self._arrived(goal[0])
            if mem.phase == "attempt" and mem.timer_limit_s is not None:
                if mem.timer_used_s >= mem.timer_limit_s:
                    self._timed_out("timer")
                elif mem.timer_stalled_s >= c.watchdog_s:
                    self._timed_out("watchdog")
            elif mem.phase in ("travel", "homing") and mem.leg_used_s > 0:
                limit = self._leg_limit_s()
                if limit is not None and mem.leg_used_s > limit:
                    self._leg_blocked("timer")
        self._since_save += dt
        changed = before != (mem.phase, len(mem.outcomes), mem.leg, len(mem.visited), mem.paused)
        if changed or self._since_save >= c.save_every_s:
            self._save()
        return self.guidance(self._last_fix)

    def guidance(self, fix: Fix) -> Guidance:
        mem = self.memory
        if mem.phase == "done":
            return Guidance("stop", [fix.xy])
        if mem.paused or mem.phase == "hold":
            return Guidance("hold", [fix.xy])
        goal = self._goal()
        assert goal is not None
        _, leg = goal
        return Guidance("follow", _from_nearest(leg, fix.xy), self.config.nominal_speed_mps)

    def apply(self, command: OperatorCommand) -> bool:
        """An operator command (already authenticated); False when it was applied before."""
        mem = self.memory
        if command.id <= mem.last_command_id:
            return False
        mem.last_command_id = command.id
        if command.command in ("pause", "estop"):  # the Atom also disarms on estop
            mem.paused = True
        elif command.command == "resume":
            mem.paused = False
        elif command.command == "return_home":
            self._go_home()
        elif command.command == "mark_blocked":
            edge = command.edge
            if edge is None and mem.phase == "attempt":
                edge = pair(*self._attempt())
            if edge is not None:
                u, v = edge.split("-", 1)
                key = pair(u, v)
                if key in mem.edge_states:
                    mem.edge_states[key] = "blocked"
                    mem.edge_evidence[key] = "operator"
                    if mem.phase == "attempt" and pair(*self._attempt()) == key:
                        self._timed_out("operator")
                elif key in self.mission.legs:  # a waterway taken as open: replan without it
                    if self._leg_key() == key:
                        self._leg_blocked("operator")
                    else:
                        mem.edge_states[key] = "blocked"
                        mem.edge_evidence[key] = "operator"
                        mem.pending_replan = f"{key} marked blocked by an operator"
        elif command.command == "add_target" and command.node is not None:
            self._add_target(command.node)
        self._save()
        return True

    def _leg_key(self) -> str | None:
        """The leg being sailed that the plan takes as open (travel or homing), if any."""
        mem = self.memory
        if mem.phase == "travel" and mem.leg < len(self._path()):
            path = self._path()
            return pair(path[mem.leg - 1], path[mem.leg])
        if mem.phase == "homing" and len(mem.homing_route) >= 2:
            return pair(*mem.homing_route[:2])
        return None

    def _add_target(self, node: str) -> None:
        """An operator's new target: the boat replans at the next node it reaches (at once
        when it stands on one, sampling)."""
        mem = self.memory
        if node not in self.mission.nodes or self._is_target(node) or node == self.mission.start:
            log.warning("add_target %s ignored: not a node of the graph, or already a target", node)
            return
        if mem.phase in ("homing", "done"):
            log.warning("add_target %s ignored: the boat is on its way home", node)
            return
        mem.added_targets.append(node)
        mem.pending_replan = f"target {node} added by an operator"
        if mem.phase == "hold" and mem.node is not None:
            hold = mem.hold_left_s
            if self._replan(mem.node):  # a new policy ("travel"), else on the way home
                mem.phase, mem.hold_left_s = "hold", hold  # sample first, then sail on
            self._enter_phase()

    def _home_route(self, from_node: str | None = None) -> list[str]:
        """The way home over edges known open: first finish (or back off) the leg being
        sailed, then the shortest open route; from `from_node` when the boat stands on it."""
        mem = self.memory
        head: list[str]
        if from_node is not None:
            head = [from_node]
        elif mem.phase in ("attempt", "return"):
            a, b = self._attempt()
            head = [b, a]  # back along the unknown edge to where it starts
        elif mem.phase == "retreat":
            head = list(mem.retreat)
        elif mem.phase == "travel":
            path = self._path()
            head = [path[mem.leg - 1], path[mem.leg]]
        elif mem.phase == "homing":
            head = mem.homing_route[:2]
        else:
            head = [mem.node or self.mission.start]
        try:
            route = self.mission.open_route(head[-1], self.mission.start, dict(mem.edge_states))
        except nx.NetworkXNoPath:
            log.error("no way home from %s over what is known open: holding", head[-1])
            return head
        return head[:-1] + route

    def _go_home(self, from_node: str | None = None) -> None:
        mem = self.memory
        mem.homing_route = self._home_route(from_node)
        mem.phase, mem.paused, mem.timer_limit_s = "homing", False, None
        self._enter_phase()

    def way_home_m(self, position: Point) -> float:
        """How far the boat has to sail home from `position` by the way `return_home` takes:
        straight to the first node it heads for, then along the legs."""
        if self.memory.phase == "done":
            return 0.0
        route = self._home_route()
        if len(route) < 2:
            return math.dist(position, self.mission.nodes[self.mission.start])
        under_way = self.memory.phase in ("travel", "attempt", "return", "retreat", "homing")
        first = route[1] if under_way else route[0]  # sailing towards it, or standing on it
        rest = route[route.index(first) :]
        legs = sum(self.mission.leg_length(a, b) for a, b in itertools.pairwise(rest))
        return math.dist(position, self.mission.nodes[first]) + legs

    def battery_low(self, why: str) -> bool:
        """Go home now by the way known open, skipping the targets left; False when the boat
        is already on its way home or done."""
        if self.memory.phase in ("homing", "done"):
            return False
        log.warning("%s: returning home, the targets left are skipped", why)
        self._go_home()
        self._save()
        return True

    def health(self) -> dict[str, str]:
        """What the executor has to say: undecided passages, fixes it refused."""
        mem = self.memory
        parts = [f"{key} undecided (no good fix for the timer)" for key in mem.undecided]
        if self.gate.rejected:
            parts.append(f"{self.gate.rejected} implausible fixes rejected")
        if mem.replans:
            last = mem.replans[-1]
            parts.append(f"replanned {len(mem.replans)}x, last at {last['node']}: {last['reason']}")
        return {"executor": "; ".join(parts) or "ok"}

    def _replan_report(self) -> ReplanReport | None:
        mem = self.memory
        if not mem.replans:
            return None
        report = ReplanReport.model_validate(mem.replans[-1])
        fresh = mem.seq < mem.replan_seq + REPLAN_POLICY_STATES
        if fresh and mem.policy is not None and report.policy_sha256 == self.sha256:
            report = report.model_copy(update={"policy": mem.policy})
        return report

    def _save(self) -> None:
        self._since_save = 0.0
        if self.store is not None:
            self.store.save(self.memory)

    def state(
        self,
        fix: Fix,
        time_utc: Any,
        health: dict[str, str] | None = None,
        time_scale: float = 1.0,
    ) -> ExecutionState:
        """The execution state to stream (the next seq), with the position in WGS84;
        `time_scale` is how much faster than a wall clock the boat's time runs (simulated)."""
        mem = self.memory
        mem.seq += 1
        frame = self.mission.frame
        if frame is None:
            raise PolicyError(
                "the mission's nodes have no place on Earth (x, y only), so a state cannot say "
                "where the boat is: give the package a frame, or the boat --origin LON,LAT"
            )
        lon, lat = frame.to_lonlat(*fix.xy)
        timer_edge = pair(*self._attempt()) if mem.phase == "attempt" else None
        remaining = (
            max(0.0, mem.timer_limit_s - mem.timer_used_s)
            if mem.phase == "attempt" and mem.timer_limit_s is not None
            else None
        )
        state = ExecutionState(
            seq=mem.seq,
            time_utc=time_utc,
            lon=lon,
            lat=lat,
            heading_rad=math.remainder(fix.heading_rad, math.tau),
            speed_mps=max(0.0, fix.speed_mps),
            decision_path=list(mem.outcomes),
            node=mem.node,
            edge_states=dict(mem.edge_states),
            timer_edge=timer_edge,
            timer_remaining_s=remaining,
            visited_targets=list(mem.visited),
            mode="paused" if mem.paused else mem.phase,
            time_scale=time_scale,
            health={**self.health(), **(health or {})},
            undecided_edges=list(mem.undecided),
            policy_sha256=self.sha256,
            replan=self._replan_report(),
            added_targets=list(mem.added_targets),
            last_command_id=mem.last_command_id or None,
        )
        self._save()  # a resumed executor never reuses a seq it has sent
        return state


REPLAN_POLICY_STATES = 10
"""How many states after a replan carry the new policy's tree (the server keeps the first it
hears; a boat's history fills any it missed)."""


def _from_nearest(leg: list[Point], here: Point) -> list[Point]:
    """The leg from the boat's foot on it onwards (the part still to sail): the nearest point
    of its nearest segment, then the vertices after it. (The nearest *vertex* once: midway
    along a long segment, the vertex after the next corner could be nearer, and the boat cut
    the corner, 135 m across the shore of the demo lake.)"""
    if len(leg) < 2:
        return leg
    best, best_d, foot = 0, math.inf, leg[0]
    for i in range(len(leg) - 1):
        (ax, ay), (bx, by) = leg[i], leg[i + 1]
        dx, dy = bx - ax, by - ay
        span = dx * dx + dy * dy
        t = (
            0.0
            if span == 0
            else max(0.0, min(1.0, ((here[0] - ax) * dx + (here[1] - ay) * dy) / span))
        )
        point = (ax + t * dx, ay + t * dy)
        d = math.dist(point, here)
        if d < best_d:
            best, best_d, foot = i, d, point
    rest = [foot, *leg[best + 1 :]]
    return rest if polyline_length(rest) > 0 else leg[-1:]
