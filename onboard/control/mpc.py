"""Model-predictive path tracking for a unicycle boat, as a QP solved by OSQP (Section V-E).

Every 0.1 s the controller samples a reference along the local path at the nominal speed
(positions, path headings, speeds and turn rates), linearises the unicycle about it, and
solves for 40 steps of speed and turn-rate corrections that keep the boat on the reference,
within speed, turn-rate and acceleration limits. The first command is applied; the next
solve starts from the previous solution, shifted by a step (warm start).

The QP's sparsity never changes (only the linearisation's values and the bounds do), so
OSQP is set up once and each step updates its vectors and the values of A in place: no
factorisation pattern, no allocation of the solver per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import osqp
from scipy import sparse

__all__ = ["MPC", "MPCParameters", "speed_profile"]

Point = tuple[float, float]


@dataclass(frozen=True)
class MPCParameters:
    dt_s: float = 0.1
    horizon: int = 40
    v_max_mps: float = 1.2
    v_min_mps: float = 0.0
    w_max_rps: float = 0.6
    a_max_mps2: float = 0.5
    q_position: float = 10.0
    q_heading: float = 2.0
    r_speed: float = 1.0
    r_turn: float = 0.5
    r_rate: float = 5.0  # on the change of commands from step to step
    turn_within_m: float = 1.0  # a bend's heading change is made within this much path
    turn_first_rad: float = math.pi / 2  # a path starting further off the bow: turn first


def speed_profile(
    s_nodes: npt.NDArray[np.float64],
    headings: npt.NDArray[np.float64],
    speed: float,
    params: MPCParameters,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The fastest speed at each point of the path (sampled every 0.25 m) that the boat can
    make its bends at: a bend's heading change, over `turn_within_m`, at no more than the
    turn-rate limit; and slowing into each bend at no more than the acceleration limit.

    At a constant speed the reference asks for a bend's whole turn at once; the limit on
    the turn rate then cuts its corner, and the corner of a path round an obstacle is the
    side the obstacle is on."""
    step = 0.25
    s = np.arange(0.0, s_nodes[-1] + step, step)
    idx = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(headings) - 1)
    psi = np.unwrap(headings[idx])
    ahead = max(1, round(params.turn_within_m / step))
    # The heading `ahead` samples on (the last one's, past the path's end; a path may be
    # shorter than the look-ahead).
    later = psi[np.minimum(np.arange(len(psi)) + ahead, len(psi) - 1)]
    turn = np.abs(later - psi)
    with np.errstate(divide="ignore"):
        limit = np.minimum(speed, params.w_max_rps * params.turn_within_m / turn)
    # Slow down in time: v(s)^2 <= v(s')^2 + 2 a (s' - s) for every s' ahead, which is a
    # running minimum from the end of v^2 + 2 a s.
    reach = limit**2 + 2 * params.a_max_mps2 * s
    ahead_min = np.minimum.accumulate(reach[::-1])[::-1]
    return s, np.sqrt(np.maximum(ahead_min - 2 * params.a_max_mps2 * s, 0.0))


def _reference(
    path: list[Point],
    start: Point,
    speed: float,
    n: int,
    dt: float,
    params: MPCParameters | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """n + 1 reference states (x, y, heading) along the path from the point nearest `start`,
    and n reference inputs (speed, turn rate); with `params`, at speeds the bends allow."""
    pts = np.asarray(path, dtype=float)
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 1e-9
    pts = np.vstack([pts[:1], pts[1:][keep]])
    seg, lengths = seg[keep], lengths[keep]
    if len(pts) < 2:
        states = np.tile([pts[0, 0], pts[0, 1], 0.0], (n + 1, 1))
        return states, np.zeros((n, 2))
    s_nodes = np.concatenate([[0.0], np.cumsum(lengths)])
    # Arc length of the point nearest the boat.
    d = pts[:-1] - np.asarray(start)
    t = np.clip(-(d * seg).sum(axis=1) / lengths**2, 0, 1)
    nearest = pts[:-1] + seg * t[:, None]
    k = int(np.argmin(np.hypot(*(nearest - np.asarray(start)).T)))
    s0 = s_nodes[k] + t[k] * lengths[k]
    headings = np.arctan2(seg[:, 1], seg[:, 0])
    if params is None:
        s = np.minimum(s0 + speed * dt * np.arange(n + 1), s_nodes[-1])
    else:
        along, allowed = speed_profile(s_nodes, headings, speed, params)
        s = np.empty(n + 1)
        s[0] = s0
        for i in range(n):
            v = max(float(np.interp(s[i], along, allowed)), 0.05)
            s[i + 1] = min(s[i] + v * dt, s_nodes[-1])
    x = np.interp(s, s_nodes, pts[:, 0])
    y = np.interp(s, s_nodes, pts[:, 1])
    idx = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(seg) - 1)
    psi = np.unwrap(headings[idx])
    v = np.diff(s) / dt
    w = np.diff(psi) / dt
    return np.column_stack([x, y, psi]), np.column_stack([v, w])


class MPC:
    def __init__(self, params: MPCParameters | None = None) -> None:
        self.p = params or MPCParameters()
        self.last_u = np.zeros(2)
        self._previous: npt.NDArray[np.float64] | None = None
        self.iterations = 0
        self._build()

    def _build(self) -> None:
        """The QP's fixed parts: the cost, the sparsity of the constraints, the solver."""
        p, n = self.p, self.p.horizon
        nz, nu = 3 * (n + 1), 2 * n
        self._nz, self._nu = nz, nu
        # Cost: 1/2 x' P x + q' x over x = [dz_0..dz_n, du_0..du_{n-1}].
        qz = np.tile([p.q_position, p.q_position, p.q_heading], n + 1)
        ru = np.tile([p.r_speed, p.r_turn], n)
        rate = sparse.diags([1.0], [0], shape=(nu, nu)) - sparse.diags([1.0], [-2], shape=(nu, nu))
        big_p = sparse.block_diag([sparse.diags(qz), sparse.diags(ru) + p.r_rate * (rate.T @ rate)])

        # Constraint rows: dynamics dz_{k+1} = A_k dz_k + B_k du_k with dz_0 given, the
        # command bounds (v = ur + du), and the acceleration between steps.
        k = np.arange(n)
        base, nxt, u = 3 * k, 3 * (k + 1), nz + 2 * k
        rows = [np.arange(3), *(nxt + i for i in range(3)), *(nxt + i for i in range(3))]
        cols = [np.arange(3), *(nxt + i for i in range(3)), *(base + i for i in range(3))]
        # The four entries that follow the reference: filled in by `_values` each step.
        rows += [nxt, nxt + 1, nxt, nxt + 1, nxt + 2]
        cols += [base + 2, base + 2, u, u, u + 1]
        rows += [nz + np.arange(nu)]
        cols += [nz + np.arange(nu)]
        rows += [nz + nu + k, nz + nu + k[1:]]
        cols += [nz + 2 * k, nz + 2 * k[1:] - 2]
        r, c = np.concatenate(rows), np.concatenate(cols)
        ids = np.arange(1, len(r) + 1, dtype=float)
        big_a = sparse.csc_matrix((ids, (r, c)), shape=(nz + nu + n, nz + nu))
        self._order = big_a.data.astype(np.intp) - 1  # CSC slot -> entry above
        self._fixed = np.concatenate(
            [np.ones(3), -np.ones(3 * n), np.ones(3 * n)]
        )  # identity at dz_0, then -I and +I of each step
        self._tail = np.concatenate([np.ones(nu), np.ones(n), -np.ones(n - 1)])
        self._solver = osqp.OSQP()
        self._solver.setup(
            sparse.triu(big_p, format="csc"),
            np.zeros(nz + nu),
            big_a,
            -np.ones(nz + nu + n),
            np.ones(nz + nu + n),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=4000,
        )

    def _values(
        self, zr: npt.NDArray[np.float64], ur: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """A's values (CSC order) linearised about the reference."""
        dt, n = self.p.dt_s, self.p.horizon
        psi, v = zr[:n, 2], ur[:, 0]
        s, c = np.sin(psi), np.cos(psi)
        entries = np.concatenate(
            [self._fixed, -dt * v * s, dt * v * c, dt * c, dt * s, np.full(n, dt), self._tail]
        )
        out: npt.NDArray[np.float64] = entries[self._order]
        return out

    def command(
        self,
        path: list[Point],
        pose: tuple[float, float, float],
        speed_mps: float,
        drift_mps: Point = (0.0, 0.0),
        clear_side: float = 0.0,
    ) -> tuple[float, float]:
        """Speed and turn rate for now, given the path, the pose (x, y, heading) and the
        water's drift over the ground (a current, m/s): the boat is predicted to be set by
        it at every step of the horizon, so the solution heads up into it. `clear_side`
        (+1 left, -1 right, 0 either) is the way to turn when the path starts behind the
        beam and either way round will do."""
        p, n = self.p, self.p.horizon
        if len(path) < 2 or speed_mps <= 0:
            self.last_u = np.zeros(2)
            self._previous = None
            return 0.0, 0.0
        speed = min(speed_mps, p.v_max_mps)
        zr, ur = _reference(path, pose[:2], speed, n, p.dt_s, p)
        # A path that starts away from the bow (a new one doubling back) is a bend at the
        # boat itself. Linearised about a reference heading that far off, the model moves
        # the boat along the path whatever its bow: it asked for full speed and swung the
        # hull wide, into the wall a path doubling back runs beside (rock_field, seed
        # 5010). So the boat slows to the speed such a bend allows and turns, then tracks.
        error = math.remainder(zr[0, 2] - pose[2], 2 * math.pi)
        if abs(error) > p.turn_first_rad:
            corner = p.w_max_rps * p.turn_within_m / abs(error)
            v_last = float(self.last_u[0])
            step = p.a_max_mps2 * p.dt_s
            v = min(max(corner, v_last - step), v_last + step, speed)
            # The short way round, unless the other side is the clear one and the turn is
            # nearly a reversal (within 45 degrees of it).
            side = math.copysign(1.0, error)
            if clear_side and clear_side != side and abs(error) > 0.75 * math.pi:
                side = clear_side
            self.last_u = np.array([max(v, p.v_min_mps), side * p.w_max_rps])
            self._previous = None
            return float(self.last_u[0]), float(self.last_u[1])
        # Heading of the reference, unwrapped to be near the boat's.
        zr[:, 2] += 2 * math.pi * round((pose[2] - zr[0, 2]) / (2 * math.pi))
        nz, nu = self._nz, self._nu

        q = np.zeros(nz + nu)
        # The first change is measured against the last command applied.
        q[nz : nz + 2] = -p.r_rate * (self.last_u - ur[0])
        eq = np.zeros(nz)
        eq[:3] = np.array(pose) - zr[0]
        # dz_{k+1} = A dz_k + B du_k + dt (drift, 0): the rows hold -dz_{k+1} + A dz_k + B du_k.
        eq[3::3] = -p.dt_s * drift_mps[0]
        eq[4::3] = -p.dt_s * drift_mps[1]
        lo_u = np.column_stack([p.v_min_mps - ur[:, 0], -p.w_max_rps - ur[:, 1]]).ravel()
        hi_u = np.column_stack([p.v_max_mps - ur[:, 0], p.w_max_rps - ur[:, 1]]).ravel()
        dv_ref = np.concatenate([[ur[0, 0] - self.last_u[0]], np.diff(ur[:, 0])])
        limit = p.a_max_mps2 * p.dt_s
        lower = np.concatenate([eq, lo_u, -limit - dv_ref])
        upper = np.concatenate([eq, hi_u, limit - dv_ref])

        solver = self._solver
        solver.update(q=q, l=lower, u=upper, Ax=self._values(zr, ur))
        if self._previous is not None:
            shifted = self._previous.copy()
            shifted[: nz - 3] = self._previous[3:nz]
            shifted[nz : nz + nu - 2] = self._previous[nz + 2 :]
            solver.warm_start(x=shifted)
        result = solver.solve(raise_error=False)
        self.iterations = int(result.info.iter)
        if result.x is None or not np.all(np.isfinite(result.x)):
            self._previous = None
            return 0.0, 0.0  # no solution: stop rather than guess
        self._previous = result.x
        du = result.x[nz : nz + 2]
        u = ur[0] + du
        u[0] = float(np.clip(u[0], p.v_min_mps, p.v_max_mps))
        u[1] = float(np.clip(u[1], -p.w_max_rps, p.w_max_rps))
        self.last_u = u
        return float(u[0]), float(u[1])
