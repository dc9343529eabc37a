"""The local stack: perception into the occupancy grid, Lateral BIT*, the MPC, evasion.

`LocalAutonomy` runs on the boat between the executor (which says which global path to
follow, and at what speed) and the thrusters. Every control step (0.1 s) it

1. scrolls and decays the grid and folds in the camera's waterline points and the sonar's
   confirmed detections (`observe_camera`, `observe_sonar`);
2. keeps a Lateral BIT* tree rooted at a goal on the global path some 30 m ahead, moving
   the goal on as the boat nears it, and keeping off the obstacles' margins where there is
   room (a path along a margin's edge has no clearance to lose to a current or to the
   pose estimate's error); replans when the current local path is cut by an
   obstacle, and once a second to improve it. A search the computer cannot finish within
   the planner's deadline goes on over the next steps, the boat following its old path as
   far as that is still clear. With no solution for a second (from searches that ended) it
   holds station, and when the way ahead stays shut it explores sideways (a wall of rocks
   with an opening off the path, seed paper Fig. 20): it moves the boat itself 10 m along
   the obstacle, first towards the side with fewer obstacles, tries the way forward again
   from there, and so on up to 40 m off the path (a move that fails is tried once more,
   half as far), then sweeps the other side; past the place it was shut by a horizon's
   length it comes back to the global path, and near the leg's end it makes for the end;
3. tracks the local path with the MPC;
4. watches progress: commanded forward but not moving (a log under the hull, weeds in the
   propeller) means back off, mark the spot ahead as an obstacle and try again; after
   `max_evasions` it gives up and says so (`mode == "stuck"`); on an uncertain passage the
   executor takes that as the passage blocked.

The hull is a rectangle (`AutonomyParameters.hull`): the grid's obstacles are inflated by its
half-diagonal plus `clearance_m`, and the bow check sweeps its width.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from onboard.control.mpc import MPC, MPCParameters
from onboard.local.hull import Hull
from onboard.mapping.grid import GridParameters, OccupancyGrid
from onboard.perception.sonar import SonarTracker
from onboard.planning.lateral_bit import (
    LateralBIT,
    LateralBITParameters,
    PlanResult,
    PlanStatus,
    Window,
)

__all__ = ["AutonomyParameters", "Command", "LocalAutonomy", "Mode"]

Array = npt.NDArray[np.float64]
Point = tuple[float, float]


@dataclass(frozen=True)
class AutonomyParameters:
    horizon_m: float = 30.0  # the local goal lies this far along the global path
    advance_within_m: float = 15.0  # ... and moves on when the boat is this close to it
    behind_m: float = 5.0
    half_width_m: float = 15.0  # the window is at most 40 m along by 30 m across
    replan_s: float = 1.0  # reconnect the boat to the tree this often
    improve_s: float = 3.0  # ... and grow the tree for a better path this often
    hold_after_s: float = 1.0  # no valid local path for this long (searches ended): explore
    lateral_step_m: float = 10.0  # how far the boat moves along an obstacle per try
    max_lateral_m: float = 40.0  # ... up to this far off the global path
    lateral_reached_m: float = 3.0
    approach_m: float = 7.0  # sideways moves run this far short of what shut the way
    sweep_overlap_m: float = 3.0  # forward tries keep this much of the side swept from
    rejoin_step_m: float = 10.0  # back to the path at most this far across per new goal
    keep_short_m: float = 4.0  # while a search goes on, the old path up to this far short
    keep_min_m: float = 3.0  # ... of what cut it, if as much as this is left of it
    brake_lookahead_s: float = 1.5  # brake when the bow would reach an obstacle this soon
    stall_s: float = 20.0  # a path but no metre gained towards its goal for this long
    max_sweeps: int = 3  # both sides tried this often in vain: stuck
    stuck_after_s: float = 5.0
    stuck_progress_m: float = 0.4
    backup_s: float = 6.0
    backup_mps: float = -0.4
    max_evasions: int = 3
    arrive_m: float = 2.0
    hull: Hull = field(default_factory=Hull)
    clearance_m: float = 0.5  # kept between the hull and what the sensors saw
    hold_deadband_m: float = 0.3  # holding: set this far off the spot, make back for it
    hold_speed_mps: float = 0.3  # ... at most this fast
    drift_time_constant_s: float = 5.0  # the current's estimate follows this slowly


class Mode(StrEnum):
    """What the local stack is doing this step."""

    TRACK = "track"  # following its local path
    HOLD = "hold"  # stopped: no clear way yet, or a search still going on
    EVADE = "evade"  # backing away from something it ran into
    STUCK = "stuck"  # gave up on this leg (after `max_evasions`, or walled off)
    ARRIVED = "arrived"  # at the end of the leg
    STOP = "stop"  # the mission is over (the Atom's node, with nothing left to steer)


@dataclass(frozen=True)
class Command:
    speed_mps: float
    turn_rps: float
    mode: Mode


@dataclass
class LocalAutonomy:
    global_path: list[Point]
    params: AutonomyParameters = field(default_factory=AutonomyParameters)
    grid_params: GridParameters = field(default_factory=GridParameters)
    planner_params: LateralBITParameters = field(default_factory=LateralBITParameters)
    mpc_params: MPCParameters = field(default_factory=MPCParameters)
    seed: int = 0

    def __post_init__(self) -> None:
        # The planner steers the hull's centre: obstacles grow by the hull's half-diagonal
        # and the clearance, so that the whole hull keeps its distance.
        inflate = self.params.hull.radius_m + self.params.clearance_m
        self.grid_params = replace(self.grid_params, inflate_m=inflate)
        self.grid = OccupancyGrid(self.grid_params, sensors=("camera", "sonar", "contact"))
        self.planner = LateralBIT(self.global_path, self.planner_params, self.seed)
        self.frame = self.planner.frame
        self.mpc = MPC(self.mpc_params)
        self.sonar = SonarTracker()
        self.depth_m: float | None = None
        self.path: list[Point] = []
        self.plan_result: PlanResult | None = None
        self.q_centre = 0.0  # the window's centre across the path
        self.side = 0.0  # exploring: +1 to the left, -1 to the right; 0 on the path
        self.lateral_goal: tuple[float, float] | None = None  # (p, q) of a sideways move
        self.sweeps = 0
        self._lateral_retried = False  # a failed sideways move was tried again
        self._goal_p = -math.inf
        self._slid_at_p = -math.inf
        self._last_slide_t = -math.inf
        self._last_plan_t = -math.inf
        self._last_improve_t = -math.inf
        self._last_valid_t = -math.inf
        self._last_t: float | None = None
        self._progress: deque[tuple[float, float, float]] = deque()  # (t, x, y)
        self._backup_until = -math.inf
        self.evasions = 0
        self.brakes = 0
        self.stalls = 0
        self._best_to_goal, self._best_t = math.inf, 0.0
        self._speed_estimate = 0.0
        self.drift_mps: Point = (0.0, 0.0)
        """The current setting the boat sideways, as its track over the ground shows it."""
        self._pull_since_step = (0.0, 0.0)
        self._last_xy: Point | None = None
        self.replans = 0
        self.holds = 0
        self._obstacles: npt.NDArray[np.bool_] | None = None
        self._room: Array | None = None  # metres to the obstacles' margin, per cell
        self._step_began = time.perf_counter()  # the planning deadline is per control step
        self._hold_xy: Point | None = None  # where the boat keeps station while holding

    @property
    def position(self) -> Point | None:
        """The pose estimate's position at the last step (None before the first)."""
        return self._last_xy

    # Perception in

    def observe_camera(self, origin: Point, hits: npt.ArrayLike, misses: npt.ArrayLike) -> None:
        self.grid.integrate("camera", origin, hits, misses)
        self._obstacles = None

    def observe_sonar(
        self,
        origin: Point,
        heading: float,
        angle_rad: float,
        profile: npt.ArrayLike,
        max_range_m: float,
    ) -> None:
        """One Ping360 beam (`angle_rad` from the bow): a confirmed detection marks its
        point; a beam with nothing in it clears up to where anything unconfirmed began."""
        obstacle_range_m, clear_to_m = self.sonar.beam(profile, max_range_m, angle_rad)
        self.observe_sonar_return(origin, heading, angle_rad, obstacle_range_m, clear_to_m)

    def observe_sonar_return(
        self,
        origin: Point,
        heading: float,
        angle_rad: float,
        obstacle_range_m: float | None,
        clear_to_m: float,
    ) -> None:
        """A beam already through the detector (the Jetson's `SonarReturn`)."""
        bearing = heading + angle_rad
        c, s = math.cos(bearing), math.sin(bearing)
        if obstacle_range_m is not None:
            hit = (origin[0] + obstacle_range_m * c, origin[1] + obstacle_range_m * s)
            self.grid.integrate("sonar", origin, hits=[hit])
        elif clear_to_m > 0:
            end = (origin[0] + clear_to_m * c, origin[1] + clear_to_m * s)
            self.grid.integrate("sonar", origin, misses=[end])
        self._obstacles = None

    def estimate_pulled(self, dx: float, dy: float) -> None:
        """The pose filter pulled the estimate (dx, dy) towards GPS fixes. What the sensors
        mapped was placed from the estimate before the pull, so it moves with it: the grid
        stays in the boat's odometry frame, obstacles keep their place relative to the boat,
        and only the global path (in the lake's frame) sees the GPS's noise. Call it with
        `PoseFilter.take_pull()` before each step."""
        self._pull_since_step = (self._pull_since_step[0] + dx, self._pull_since_step[1] + dy)
        if dx or dy:
            self.grid.shift(dx, dy)
            self._obstacles = None
            if self._hold_xy is not None:  # a spot in the grid's frame moves with it
                self._hold_xy = (self._hold_xy[0] + dx, self._hold_xy[1] + dy)

    def observe_depth(self, depth_m: float) -> None:
        self.depth_m = depth_m
        self._obstacles = None

    # The obstacle map the planner checks against

    def _obstacle_map(self) -> npt.NDArray[np.bool_]:
        if self._obstacles is None:
            self._obstacles = self.grid.obstacles(self.depth_m)
            self._room = None
        return self._obstacles

    def blocked(self, xy: Array) -> npt.NDArray[np.bool_]:
        """Whether world points lie in an obstacle's margin (the hull's centre keeps out)."""
        return self.grid.lookup(self._obstacle_map(), xy)

    def room_m(self, xy: Array) -> Array:
        """Metres from world points to the nearest obstacle's margin (<= 0: in it; inf: off
        the grid or nothing sensed): what Lateral BIT* keeps paths off where it can."""
        mask = self._obstacle_map()
        if self._room is None:
            if mask.any():
                cells = ndimage.distance_transform_edt(~mask)
                self._room = (cells - 0.5) * self.grid.params.cell_m
            else:
                self._room = np.full(mask.shape, math.inf)
        return self.grid.lookup(self._room, xy, outside=math.inf)

    # Planning

    def _window(self, p_boat: float) -> Window:
        a = self.params
        return Window(
            p_min=p_boat - a.behind_m,
            p_max=min(p_boat - a.behind_m + 40.0, self._goal_p + 5.0),
            q_min=self.q_centre - a.half_width_m,
            q_max=self.q_centre + a.half_width_m,
        )

    def _free_goal(self, p: float, q: float) -> tuple[float, float]:
        """The goal, moved off any obstacle it landed on: sideways for a goal on the way
        forward, backwards for a sideways move (which must stay in front of the obstacle)."""
        if self.lateral_goal is None:
            moves = [(0.0, s * k) for k in np.arange(1.0, 16.0, 1.0) for s in (1.0, -1.0)]
        else:
            moves = [(-k, 0.0) for k in np.arange(1.0, 6.0, 1.0)]
        for dp, dq in ((0.0, 0.0), *moves):
            xy = self.frame.to_xy([p + dp], [q + dq])
            if not self.blocked(xy)[0]:
                return p + dp, q + dq
        return p, q

    def _reset_tree(self, p_boat: float, q_boat: float) -> None:
        a = self.params
        self._last_improve_t = -math.inf  # a new tree: search it in full
        if self.lateral_goal is not None:
            self._goal_p = self.lateral_goal[0]
            goal = self._free_goal(*self.lateral_goal)
            self.lateral_goal = goal
        else:
            self._goal_p = min(p_boat + a.horizon_m, self.frame.length)
            q_goal = self.q_centre
            if self._goal_p >= self.frame.length:
                # The leg's end is where the executor waits for the boat, not a point beside
                # it: go there, through a window that holds both the boat and the end.
                q_goal, self.q_centre = 0.0, 0.5 * q_boat
            goal = self._free_goal(self._goal_p, q_goal)
        self.planner.reset(goal, self._window(p_boat))
        self._best_to_goal, self._best_t = math.inf, self._last_t or 0.0

    def _side_with_room(self, p_boat: float, q_boat: float) -> float:
        """+1 (left) or -1 (right): the side with fewer obstacles ahead of the boat."""
        p = np.linspace(p_boat, p_boat + 20.0, 21)
        counts = []
        for sign in (1.0, -1.0):
            q = q_boat + sign * np.linspace(2.0, 18.0, 9)
            pp, qq = np.meshgrid(p, q)
            counts.append(int(self.blocked(self.frame.to_xy(pp.ravel(), qq.ravel())).sum()))
        return 1.0 if counts[0] <= counts[1] else -1.0

    def _explore(self, p_boat: float, q_boat: float) -> None:
        """The way ahead stays shut: move the boat a step along whatever shuts it.

        A sideways move that itself fails is tried once more, half as far (one empty search
        is no proof: the tree may just have missed the gap); failing again (the obstacle bends
        towards the boat), or one that would take the boat past `max_lateral_m`, turns the
        search to the other side."""
        a = self.params
        if a.max_lateral_m <= 0.0:  # a strait: nowhere to go but ahead; search it again
            self._reset_tree(p_boat, q_boat)
            return
        self._slid_at_p = p_boat
        step = a.lateral_step_m
        if self.side == 0.0:
            self.side = self._side_with_room(p_boat, q_boat)
        elif self.lateral_goal is not None and not self._lateral_retried:
            self._lateral_retried = True
            step = 0.5 * a.lateral_step_m
        elif self.lateral_goal is not None or abs(q_boat + self.side * step) > (
            a.max_lateral_m + 1e-9
        ):
            self.side = -self.side
            self.sweeps += 1
            self._lateral_retried = False
        q_goal = float(np.clip(q_boat + self.side * step, -a.max_lateral_m, a.max_lateral_m))
        self.lateral_goal = (self._near_obstacle_ahead(p_boat, q_boat), q_goal)
        self.q_centre = 0.5 * (q_boat + q_goal)
        self._reset_tree(p_boat, q_boat)

    def _near_obstacle_ahead(self, p_boat: float, q_boat: float) -> float:
        """Where a sideways move should run: `approach_m` short of the first obstacle ahead,
        close enough for the camera to see along it, or where the boat is if that is nearer."""
        a = self.params
        p = np.arange(p_boat, p_boat + a.horizon_m, self.grid.params.cell_m)
        q = q_boat + np.array([-2.0, 0.0, 2.0])
        pp, qq = np.meshgrid(p, q)
        hit = self.blocked(self.frame.to_xy(pp.ravel(), qq.ravel())).reshape(pp.shape).any(axis=0)
        if not hit.any():
            return p_boat
        return max(p_boat, float(p[int(np.argmax(hit))]) - a.approach_m)

    def _forward_from_here(self, p_boat: float, q_boat: float) -> None:
        """After a sideways move: try the way forward again, ahead and on towards the side
        being swept. The window keeps only `sweep_overlap_m` of the side the boat came from,
        which was tried and found shut: else the search finds the same way again (round the
        end of a wall past `max_lateral_m`, say), the boat stalls in it, and the sweep never
        gets further than one step."""
        a = self.params
        self.lateral_goal = None
        self._lateral_retried = False
        q = q_boat + self.side * (a.half_width_m - a.sweep_overlap_m)
        self.q_centre = float(np.clip(q, -a.max_lateral_m, a.max_lateral_m))
        self._reset_tree(p_boat, q_boat)

    def _toward_path(self, q_boat: float) -> float:
        """Where the window's centre goes on the way back to the global path: at most
        `rejoin_step_m` nearer the path than the boat, so the window still holds the boat."""
        return math.copysign(max(0.0, abs(q_boat) - self.params.rejoin_step_m), q_boat)

    def _along_path(self) -> tuple[float, float]:
        """How far along the local path the first obstacle on it lies (inf: none), and
        how far along it the boat is now."""
        if len(self.path) < 2:
            return 0.0, 0.0
        pts = np.asarray(self.path)
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(*seg.T)
        n = max(2, math.ceil(float(lengths.max()) / 0.25) + 1)
        t = np.linspace(0.0, 1.0, n)
        samples = (pts[:-1, None, :] + seg[:, None, :] * t[None, :, None]).reshape(-1, 2)
        along = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])[:, None] + lengths[:, None] * t
        along = along.ravel()
        hit = self.blocked(samples)
        hit &= np.hypot(*(samples - pts[0]).T) > self.planner_params.start_clearance_m
        boat = 0.0
        if self._last_xy is not None:
            boat = float(along[np.argmin(np.hypot(*(samples - self._last_xy).T))])
        return (float(along[hit].min()) if hit.any() else math.inf), boat

    def _path_blocked(self) -> bool:
        return self._along_path()[0] < math.inf

    def _clear_part(self) -> list[Point]:
        """The local path up to `keep_short_m` before the first obstacle on it, if that
        leaves the boat at least `keep_min_m` to follow; else nothing."""
        a = self.params
        obstacle, boat = self._along_path()
        keep = obstacle - a.keep_short_m
        if not math.isfinite(keep):
            return self.path
        if keep - boat < a.keep_min_m:
            return []
        out, walked = [self.path[0]], 0.0
        for p, q in itertools.pairwise(self.path):
            d = math.dist(p, q)
            if walked + d >= keep:
                f = (keep - walked) / d
                out.append((p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])))
                break
            out.append(q)
            walked += d
        return out

    def _plan(self, here: Point, t: float) -> None:
        improve = t - self._last_improve_t >= self.params.improve_s
        # One deadline per control step: a step that plans twice (a sideways move begun
        # after its replan) gives the second search only what the first left.
        budget = max(0.0, self.planner_params.deadline_s - (time.perf_counter() - self._step_began))
        result = self.planner.plan(
            here, self.blocked, improve=improve, room=self.room_m, deadline_s=budget
        )
        self.replans += 1
        self._last_plan_t = t
        if improve:
            self._last_improve_t = t
        if not result.solved:
            # A search still going on (cut by its deadline) says nothing yet: follow the old
            # path where it is still clear, rather than stop the boat for every replan.
            self.path = self._clear_part() if result.status is PlanStatus.SEARCHING else []
            if not self.path:
                self.plan_result = None
            return
        self.plan_result = result
        self.path = result.path_xy
        self._last_valid_t = t

    # The control step

    def step(self, pose: tuple[float, float, float], t: float, speed_mps: float) -> Command:
        """The command for now, from the pose (x, y, heading) at time t (seconds)."""
        a = self.params
        self._step_began = time.perf_counter()
        x, y, heading = pose
        if self._last_t is None:
            self._last_valid_t = t  # the one-second grace starts now
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        if self._last_xy is not None and dt > 0:
            self._speed_estimate = math.dist(self._last_xy, (x, y)) / dt
            self._estimate_drift(x, y, heading, dt)
        self._last_xy = (x, y)
        self._pull_since_step = (0.0, 0.0)
        self.grid.follow(x, y)
        if dt > 0:
            self.grid.decay(dt)
        self._obstacles = None
        p_boat, q_boat = self.frame.to_pq(x, y)
        end = self.global_path[-1]
        if math.dist((x, y), end) < a.arrive_m:
            return Command(0.0, 0.0, Mode.ARRIVED)

        if t < self._backup_until:
            return Command(a.backup_mps, 0.0, Mode.EVADE)
        if self.evasions > a.max_evasions:
            return Command(0.0, 0.0, Mode.STUCK)

        if self.sweeps >= a.max_sweeps:
            return Command(0.0, 0.0, Mode.STUCK)

        self._replan_when_due(x, y, p_boat, q_boat, t)
        if not self.path:
            since = t - max(self._last_valid_t, self._last_slide_t)
            # A search cut short by its deadline proves nothing: hold while it goes on (it
            # resumes every step), and take the way as shut only once one has ended empty.
            if since >= a.hold_after_s and not self.planner.searching:
                self._last_slide_t = t
                self._explore(p_boat, q_boat)
                self._plan((x, y), t)
            if not self.path:
                self.holds += 1
                return self._hold(x, y, heading)

        if self._stalled(x, y, t):
            # Circling in front of something the path keeps finding a way through: take
            # it as shut and explore on.
            self.stalls += 1
            self._explore(p_boat, q_boat)
            self._plan((x, y), t)
            if not self.path:
                return self._hold(x, y, heading)
        self._hold_xy = None
        speed, turn = self.mpc.command(
            self.path, pose, speed_mps, self.drift_mps, self._clear_side(x, y, heading)
        )
        if speed > 0.0 and not self._bow_clear(x, y, heading, max(speed, self._speed_estimate)):
            speed = 0.0  # turn where it is rather than run into what is ahead
            self.brakes += 1
        if self._no_progress(t, x, y, speed):
            self.evasions += 1
            self._mark_ahead(x, y, heading)
            self._backup_until = t + a.backup_s
            self._progress.clear()
            self.path = []
            self._last_plan_t = -math.inf
            return Command(a.backup_mps, 0.0, Mode.EVADE)
        return Command(speed, turn, Mode.TRACK)

    def _estimate_drift(self, x: float, y: float, heading: float, dt: float) -> None:
        """Follow the current from the track: the boat moves through the water along its
        heading, so what its ground velocity has across the heading is the water's set
        (along the heading, the current cannot be told from the boat's own speed). The
        pulls towards GPS fixes are not motion and are taken out."""
        assert self._last_xy is not None
        vx = (x - self._last_xy[0] - self._pull_since_step[0]) / dt
        vy = (y - self._last_xy[1] - self._pull_since_step[1]) / dt
        nx, ny = -math.sin(heading), math.cos(heading)
        across = float(vx * nx + vy * ny)
        k = min(1.0, dt / self.params.drift_time_constant_s)
        self.drift_mps = (
            self.drift_mps[0] + k * (across * nx - self.drift_mps[0]),
            self.drift_mps[1] + k * (across * ny - self.drift_mps[1]),
        )

    def _hold(self, x: float, y: float, heading: float) -> Command:
        """Keep station where the hold began: a current sets a boat with no thrust onto
        whatever it stopped short of. Once `hold_deadband_m` off, it turns towards the
        spot and makes for it slowly (astern when the spot is behind), the bow and stern
        checked first."""
        a = self.params
        self.mpc.last_u = np.zeros(2)
        if self._hold_xy is None:
            self._hold_xy = (x, y)
        dx, dy = self._hold_xy[0] - x, self._hold_xy[1] - y
        off = math.hypot(dx, dy)
        if off < a.hold_deadband_m:
            return Command(0.0, 0.0, Mode.HOLD)
        error = math.remainder(math.atan2(dy, dx) - heading, math.tau)
        astern = abs(error) > math.pi / 2
        if astern:
            error = math.remainder(error + math.pi, math.tau)
        turn = float(np.clip(2.0 * error, -self.mpc.p.w_max_rps, self.mpc.p.w_max_rps))
        speed = min(a.hold_speed_mps, 0.5 * off) if abs(error) < 0.6 else 0.0
        facing = heading + math.pi if astern else heading
        if speed > 0.0 and not self._bow_clear(x, y, facing, speed):
            speed = 0.0
        return Command(-speed if astern else speed, turn, Mode.HOLD)

    def _replan_when_due(self, x: float, y: float, p_boat: float, q_boat: float, t: float) -> None:
        """Plan again when the leg calls for it: past what shut the way (back to the global
        path), at a lateral goal (forward from there), near the goal ahead (the next stretch),
        or when the path is cut, a search is unfinished or a replan is due."""
        a = self.params
        if (
            self.side != 0.0
            and self.lateral_goal is None
            and p_boat > self._slid_at_p + a.horizon_m
        ):
            # Past whatever shut the way: back to the global path, a step at a time.
            self.q_centre, self.side, self.sweeps = self._toward_path(q_boat), 0.0, 0
            self._reset_tree(p_boat, q_boat)
            self._plan((x, y), t)
        elif (
            self.lateral_goal is not None
            and math.dist(
                (x, y), tuple(self.frame.to_xy([self.lateral_goal[0]], [self.lateral_goal[1]])[0])
            )
            < a.lateral_reached_m
        ):
            self._forward_from_here(p_boat, q_boat)
            self._plan((x, y), t)
        elif (
            self.lateral_goal is None
            and p_boat + a.advance_within_m > self._goal_p
            and self._goal_p < self.frame.length
        ):
            if self.side == 0.0:
                self.q_centre = self._toward_path(q_boat)
            self._reset_tree(p_boat, q_boat)
            self._plan((x, y), t)
        elif (
            (self.path and self._path_blocked())
            or self.planner.searching
            or t - self._last_plan_t >= a.replan_s
        ):
            self._plan((x, y), t)  # cut, unfinished, or due; a failed search is retried when due

    def _stalled(self, x: float, y: float, t: float) -> bool:
        """No metre gained towards the planner's goal for `stall_s` while tracking a path:
        the "drunken sailor" the seed paper saw, caught rather than sailed forever."""
        goal = self.planner.goal
        if goal is None:
            return False
        gx, gy = self.frame.to_xy([goal[0]], [goal[1]])[0]
        d = math.hypot(gx - x, gy - y)
        if d < self._best_to_goal - 1.0:
            self._best_to_goal, self._best_t = d, t
            return False
        return t - self._best_t > self.params.stall_s

    def _clear_side(self, x: float, y: float, heading: float) -> float:
        """+1 when less was sensed (before inflation) within 3 m on the left than on the
        right, -1 the other way, 0 when alike: where a boat turning round should swing."""
        reach = 3.0
        offsets = np.arange(-reach, reach + 1e-9, self.grid.params.cell_m)
        ox, oy = np.meshgrid(offsets, offsets)
        inside = ox**2 + oy**2 <= reach**2
        pts = np.column_stack([x + ox[inside], y + oy[inside]])
        occupied = self.grid.occupied_at(pts)
        if not occupied.any():
            return 0.0
        left = (-math.sin(heading) * ox[inside] + math.cos(heading) * oy[inside]) > 0
        on_left, on_right = int((occupied & left).sum()), int((occupied & ~left).sum())
        return 0.0 if on_left == on_right else (1.0 if on_left < on_right else -1.0)

    def _bow_clear(self, x: float, y: float, heading: float, speed: float) -> bool:
        """No sensed obstacle (before inflation) in the strip the bow sweeps in the next
        `brake_lookahead_s` at this speed: the MPC knows the path, not the grid, and a path
        that turns back near an obstacle would otherwise carry the boat into it."""
        hull = self.params.hull
        bow = hull.length_m / 2
        reach = bow + 0.5 + speed * self.params.brake_lookahead_s
        along = np.arange(bow, reach + 1e-9, self.grid.params.cell_m)
        half = hull.width_m / 2 + 0.15
        across = np.array([-half, 0.0, half])
        aa, cc = np.meshgrid(along, across)
        c, s = math.cos(heading), math.sin(heading)
        pts = np.column_stack(
            [x + aa.ravel() * c - cc.ravel() * s, y + aa.ravel() * s + cc.ravel() * c]
        )
        return not self.grid.occupied_at(pts).any()

    def _no_progress(self, t: float, x: float, y: float, speed_cmd: float) -> bool:
        a = self.params
        if speed_cmd < 0.2:
            self._progress.clear()
            return False
        self._progress.append((t, x, y))
        while self._progress and t - self._progress[0][0] > a.stuck_after_s:
            self._progress.popleft()
        t0, x0, y0 = self._progress[0]
        return t - t0 >= a.stuck_after_s - 0.2 and math.dist((x, y), (x0, y0)) < a.stuck_progress_m

    def _mark_ahead(self, x: float, y: float, heading: float) -> None:
        """What stopped the boat is just ahead of it: remember it as an obstacle."""
        ahead = [
            (x + r * math.cos(heading + da), y + r * math.sin(heading + da))
            for r in (0.8, 1.6, 2.4)
            for da in np.linspace(-0.6, 0.6, 7)
        ]
        for _ in range(4):
            self.grid.integrate("contact", (x, y), hits=ahead)
        self._obstacles = None
