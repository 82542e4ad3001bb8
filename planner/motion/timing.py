"""Time-optimal, rest-to-rest timing of joint-space paths with toppra, checked densely.

Limits: joint velocity ``speed_scale * v_max`` and acceleration ``speed_scale**2 * a_max``
(a speed scale slows the motion down uniformly in time, so accelerations scale with its square),
optionally a Cartesian speed limit (m/s) on the probe point (the OCT frame origin) wherever the probe
is near the tissue (``near``; plan_coverage: the nearest point covering the mesh within ``near_tissue`` = 30 mm
plus the cover radius, <= 2 mm), imposed on the grid intervals that touch the near zone (:func:`near_grid`),
with a grid point inserted where the path enters or leaves the zone (:func:`zone_edges`).

TOPP-RA (:mod:`planner.motion.reachability`, compiled; toppra itself where a stage problem is infeasible)
solves on a grid of path points; we then interpolate the grid (t_i, q(s_i)) with a cubic
spline that is at rest at both ends. Between grid points toppra's solution, and more so the spline,
can exceed the limits, so every timed segment is checked — joint velocity and acceleration exactly
(the peaks of each cubic piece), the probe speed sampled every ``check_dt`` (1 ms) — and, when any
limit is exceeded, the segment is slowed by the smallest uniform time scaling that brings it inside
(velocity / ratio, acceleration / ratio**2), with 0.1 % headroom, and checked again. The probe speed is
also taken where the motion crosses the near zone's edge (located by bisection between samples): the
speed often peaks there, and a sampled maximum alone would jump with the samples' phase, so that inputs
moved by nanometres would time differently.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PlanError, PlanInputError, bad_input
from .kinematics import ProbeKinematics
from .reachability import parametrize
from .trajectory import JointTrajectory, cubic_spline, peak_abs, rest_to_rest_spline

if TYPE_CHECKING:
    from robots.robot import Robot
    from robots.typing import ArrayLike

CHECK_DT = 0.001
#: bisections locating where a timed segment enters or leaves the near-tissue zone between two check samples
EDGE_BISECTIONS = 24
#: a zone edge closer than this fraction of the grid spacing to a grid point adds no grid point (that one bounds
#: the speed there; a near-duplicate grid time would make the interpolating spline ill-conditioned)
EDGE_MIN_GAP = 0.01
HEADROOM = 1.001
#: Default probe speed limit near tissue (m/s) and the distance (m) from the mesh within which it applies:
#: the OCT origin moves at most 50 mm/s within 30 mm of the tissue (surgical-robot practice).
DEFAULT_TISSUE_SPEED = 0.05
DEFAULT_NEAR_TISSUE = 0.03


@dataclass(frozen=True)
class Limits:
    """Joint limits used for timing: v (rad/s), a (rad/s^2), cartesian speed (m/s) or None."""

    v: np.ndarray
    a: np.ndarray
    cartesian_speed: float | None = None


def make_limits(v_max: ArrayLike, a_max: ArrayLike, speed_scale: float = 1.0, cartesian_speed: float | None = None) -> Limits:
    """Validated :class:`Limits` from robot limits and a user speed scale in (0, 1]."""
    if not (np.isfinite(speed_scale) and 0 < speed_scale <= 1):
        raise bad_input(PlanInputError, "speed_scale", speed_scale,
                        "give a fraction of the robot's speed in (0, 1], e.g. 0.5 for half speed")
    v = np.asarray(v_max, float)
    a = np.asarray(a_max, float)
    for name, x in (("v_max", v), ("a_max", a)):
        if x.shape != (6,) or not np.all(np.isfinite(x)) or np.any(x <= 0):
            raise bad_input(PlanInputError, name, x.tolist(), "six finite limits > 0 are needed (rad/s, rad/s^2)")
    if cartesian_speed is not None and not (np.isfinite(cartesian_speed) and cartesian_speed > 0):
        raise bad_input(PlanInputError, "cartesian_speed", cartesian_speed,
                        "a probe speed limit is > 0 m/s (or None for no limit)")
    return Limits(v * speed_scale, a * speed_scale ** 2, cartesian_speed)


def probe_jacobian(robot: Robot, H_og: ArrayLike) -> ProbeKinematics:
    """Linear Jacobian (m/rad) of the OCT frame origin in RW: q (6,) -> (3, 6), Q (N, 6) -> (N, 3, 6)."""
    return ProbeKinematics(robot, H_og)


def probe_speeds(jac: ProbeKinematics, Q: ArrayLike, dQ: ArrayLike) -> np.ndarray:
    """(N,) speed |J(q) dq| (m/s) at joint positions Q (N, 6) and rates dQ (N, 6); ``jac`` is a
    :class:`ProbeKinematics` (see :func:`probe_jacobian`)."""
    return jac.speeds(Q, dQ)


class NearTissue:
    """Q (n, 6) -> bool (n,): the probe point of ``probe`` (a :class:`ProbeKinematics`) may be within ``distance``
    (m) of the world's object surface (conservative, see CollisionWorld.near_object). :func:`probe_speeds_near`
    takes the probe's positions and speeds from one kinematics pass when ``probe`` is the speed's kinematics."""

    def __init__(self, world, probe: ProbeKinematics, distance: float):
        self.world, self.probe, self.distance = world, probe, float(distance)

    def shares(self, jac: object) -> bool:
        """True when ``jac`` is this mask's own :class:`ProbeKinematics`: one pass gives positions and speeds."""
        return self.probe is jac and isinstance(jac, ProbeKinematics)

    def points_near(self, P: np.ndarray) -> np.ndarray:
        """(n,) bool for probe positions P (n, 3) m in RW."""
        return self.world.near_object(P, self.distance)

    def __call__(self, Q: ArrayLike) -> np.ndarray:
        return self.points_near(self.probe.points(Q))


def probe_speeds_near(jac: ProbeKinematics, near: Callable[[np.ndarray], np.ndarray] | None, Q: np.ndarray,
                      dQ: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """(``near(Q)`` or None without ``near``, the probe speeds (m/s) at the rows of Q (N, 6), dQ (N, 6) it keeps):
    ``probe_speeds(jac, Q[keep], dQ[keep])``, with one kinematics pass for positions and speeds when ``near``
    is a :class:`NearTissue` of ``jac`` itself."""
    if near is None:
        return None, probe_speeds(jac, Q, dQ)
    if isinstance(near, NearTissue) and near.shares(jac) and len(Q):
        P, speeds = jac.points_speeds(Q, dQ)
        keep = near.points_near(P)
        return keep, speeds[keep]
    keep = near(Q)
    return keep, probe_speeds(jac, Q[keep], dQ[keep])


@dataclass
class TimingInfo:
    """duration (s), grid points used, slow-down factor applied after the dense check (1 = none)."""

    duration: float
    n_grid: int
    slowdown: float


@lru_cache(maxsize=16)
def _box_constraint(kind: str, limits: tuple[float, ...]):
    """toppra's constant joint acceleration or velocity constraint (kind "a" / "v") for symmetric limits: built
    once per limits (its construction formats text and costs more than a short segment's other set-up)."""
    import toppra.constraint as constraint

    bounds = np.column_stack([-np.asarray(limits), np.asarray(limits)])
    if kind == "a":
        return constraint.JointAccelerationConstraint(bounds)
    return constraint.JointVelocityConstraint(bounds)


def _path(waypoints) -> tuple[JointTrajectory | None, np.ndarray, np.ndarray]:
    """(natural cubic spline through the distinct waypoints in chord-length parameter s in [0, 1], or None for
    fewer than two; s at the waypoints; the waypoints)."""
    W = np.asarray(waypoints, float)
    seg = np.max(np.abs(np.diff(W, axis=0)), axis=1)
    keep = np.concatenate([[True], seg > 1e-12])
    W = W[keep]
    if len(W) < 2:
        return None, np.zeros(len(W)), W
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
    ss /= ss[-1]
    if len(W) == 2:
        W = np.vstack([W[0], 0.5 * (W[0] + W[1]), W[1]])
        ss = np.array([0.0, 0.5, 1.0])
    return cubic_spline(ss, W, natural=True), ss, W


def _crossings(inside: Callable[[np.ndarray], np.ndarray], x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Where the zone test ``inside`` (over increasing parameters ``x``, values ``m`` there) changes between two
    neighbours, located by bisection to within 2**-EDGE_BISECTIONS of their spacing, taken on the inside end."""
    k = np.flatnonzero(m[:-1] != m[1:])
    if not k.size:
        return np.zeros(0)
    lo, hi, lo_in = x[k].copy(), x[k + 1].copy(), m[k]
    for _ in range(EDGE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        same = inside(mid) == lo_in
        lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
    return np.where(lo_in, lo, hi)


def _edge_speeds(traj: JointTrajectory, jac, near, t: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Probe speeds (m/s) where the trajectory crosses the near zone's edge between two samples ``t`` (``inside``:
    the zone test there), each crossing located by :func:`_crossings`."""
    at = _crossings(lambda u: near(traj(u)), t, inside)
    return probe_speeds(jac, traj(at), traj(at, 1)) if len(at) else np.zeros(0)


def _dense_ratio(traj: JointTrajectory, lim: Limits, jac, dt: float, near=None) -> float:
    t = np.arange(0.0, traj.duration + dt, dt)
    t[-1] = min(t[-1], traj.duration)
    # joint limits: exact peaks of the cubic pieces (at least as strict as any sampling)
    r = max(np.max(peak_abs(traj, 1) / lim.v), np.sqrt(np.max(peak_abs(traj, 2) / lim.a)))
    if lim.cartesian_speed is not None and jac is not None:
        keep, speeds = probe_speeds_near(jac, near, traj(t), traj(t, 1))
        edge = np.zeros(0) if keep is None else _edge_speeds(traj, jac, near, t, keep)
        speed = float(max(np.max(speeds, initial=0.0), np.max(edge, initial=0.0)))
        r = max(r, speed / lim.cartesian_speed)
    return float(r)


def zone_edges(inside: Callable[[np.ndarray], np.ndarray], grid: np.ndarray) -> np.ndarray:
    """Path parameters where the path enters or leaves the near zone between grid points (:func:`_crossings`): a
    grid point there bounds the probe speed where the zone begins, instead of a spline between a free and a
    limited grid point overshooting into it (the dense check then slowed the whole segment, by a factor that
    moved with the edge)."""
    return _crossings(inside, grid, inside(grid))


def near_grid(mask: np.ndarray) -> np.ndarray:
    """The grid points where the probe speed limit applies: those near the tissue and their neighbours.

    toppra bounds the speed at grid points only; between a free point and a limited one the speed would
    run between the two bounds, so the probe could enter the near zone (anywhere in that interval) above
    the limit, by an amount that depends on where the zone's edge falls between samples: the dense check
    then slows the whole segment by a factor that jumps with nanometre changes of the input. Limiting
    the whole interval keeps the speed inside the zone at the limit, and the timing continuous."""
    m = np.asarray(mask, bool)
    out = m.copy()
    out[1:] |= m[:-1]
    out[:-1] |= m[1:]
    return out


def _squared_speed_bounds(dqs: np.ndarray, lim: Limits, bounds: np.ndarray | None) -> np.ndarray:
    """(N+1, 2) bounds on the squared path speed at the grid points from the path derivative ``dqs`` (N+1, dof)
    and the joint velocity bounds ``bounds`` (N+1, dof, 2), or ``lim.v`` everywhere if None, as toppra's joint
    velocity constraints compute them."""
    from toppra._CythonUtils import _create_velocity_constraint, _create_velocity_constraint_varying

    dqs = np.ascontiguousarray(dqs, float)
    if bounds is None:
        xb = _create_velocity_constraint(dqs, np.column_stack([-lim.v, lim.v]))[2]
    else:
        xb = _create_velocity_constraint_varying(dqs, np.ascontiguousarray(bounds, float))[2]
    xb = np.asarray(xb)
    return np.column_stack([xb[:, 1], -xb[:, 0]])


def _toppra(path, grid: np.ndarray, lim: Limits, bounds: np.ndarray | None, n_waypoints: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """(grid points, path speeds) by toppra (seidel solver) with the constraints of :func:`parametrize`
    (``bounds`` as in :func:`_squared_speed_bounds`); raises PlanError when it finds no parametrisation."""
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    cons = [_box_constraint("a", tuple(map(float, lim.a)))]
    if bounds is None:
        cons.append(_box_constraint("v", tuple(map(float, lim.v))))
    else:
        at = {float(x): i for i, x in enumerate(grid)}
        vgrid = bounds[:, :, 1]

        def vlim(s):  # the bounds at a grid point (toppra asks there), piecewise linear in s between
            i = at.get(float(s))
            if i is not None:
                return bounds[i]
            v = np.array([np.interp(s, grid, vgrid[:, j]) for j in range(vgrid.shape[1])])
            return np.column_stack([-v, v])

        cons.append(constraint.JointVelocityConstraintVarying(vlim))
    inst = algo.TOPPRA(cons, path, gridpoints=grid, solver_wrapper="seidel")
    inst.compute_parameterization(0.0, 0.0)
    pd = inst.problem_data
    if pd.sd_vec is None or not np.all(np.isfinite(pd.sd_vec)):
        raise PlanError(f"toppra found no time parametrisation (return code {pd.return_code}) for a path of "
                        f"{n_waypoints} waypoints; check that the limits are consistent")
    return np.asarray(pd.gridpoints), np.maximum(np.asarray(pd.sd_vec), 0.0)


def time_path(waypoints: ArrayLike, lim: Limits, jac: ProbeKinematics | None = None, check_dt: float = CHECK_DT, max_rescale: int = 8, near: Callable[[np.ndarray], np.ndarray] | None = None
              ) -> tuple[JointTrajectory, TimingInfo]:
    """Rest-to-rest time-optimal trajectory along the joint-space path through ``waypoints`` (k, 6).

    Two waypoints give a straight segment; more give a natural cubic spline through them (in
    chord-length parameter). ``jac`` (Q (N, 6) -> (N, 3, 6), e.g. :func:`probe_jacobian`) enables ``lim.cartesian_speed``; ``near`` (Q (n, 6) ->
    bool (n,)) restricts it to configurations with the probe near the tissue (default: everywhere).
    Returns (JointTrajectory, TimingInfo). Raises PlanError when toppra finds no parametrisation.
    """
    path, ss, W = _path(waypoints)
    if path is None:
        raise bad_input(PlanInputError, "waypoints", np.asarray(waypoints).tolist()[:3],
                        "a path needs two distinct configurations; skip zero-length moves")
    n_grid = int(min(400, 60 + 20 * (len(W) - 1)))
    grid = np.linspace(0.0, 1.0, n_grid)
    if lim.cartesian_speed is not None and jac is not None and near is not None:
        edges = zone_edges(lambda u: near(path(u)), grid)
        gap = np.abs(edges * (n_grid - 1) - np.round(edges * (n_grid - 1)))  # to the nearest grid point, in spacings
        grid = np.union1d(grid, edges[gap > EDGE_MIN_GAP])
    dqs = path(grid, 1)
    if lim.cartesian_speed is not None and jac is not None:
        qs = path(grid)
        if isinstance(near, NearTissue) and near.shares(jac):  # positions and speeds in one pass
            P, rate = jac.points_speeds(qs, dqs)  # m per unit s
            near_qs: np.ndarray | None = near.points_near(P)
        else:
            rate = probe_speeds(jac, qs, dqs)
            near_qs = None if near is None else near(qs)
        sd_cart = lim.cartesian_speed / np.maximum(rate, 1e-9)
        if near_qs is not None:
            sd_cart = np.where(near_grid(near_qs), sd_cart, np.inf)
        with np.errstate(invalid="ignore"):
            vgrid = np.minimum(lim.v[None, :], np.nan_to_num(np.abs(dqs) * sd_cart[:, None], nan=np.inf) + 1e-9)
        bounds: np.ndarray | None = np.stack([-vgrid, vgrid], axis=2)  # (grid, 6, 2)
    else:
        bounds = None
    sd = parametrize(dqs, path(grid, 2), lim.a, _squared_speed_bounds(dqs, lim, bounds), grid)
    gs = grid
    if sd is None:  # a stage problem infeasible: toppra itself, with its retries and failure report
        import toppra as ta

        gs, sd = _toppra(ta.SplineInterpolator(ss, W, bc_type="natural"), grid, lim, bounds, len(W))
    dt = np.diff(gs) / np.maximum(0.5 * (sd[:-1] + sd[1:]), 1e-9)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    q = path(gs)
    slow = 1.0
    traj = rest_to_rest_spline(t, q)
    for _ in range(max_rescale):
        r = _dense_ratio(traj, lim, jac, check_dt, near)
        if r <= 1.0:
            return traj, TimingInfo(traj.duration, len(gs), slow)
        slow *= r * HEADROOM
        traj = rest_to_rest_spline(t * slow, q)
    raise PlanError(f"timed segment still exceeds its limits after {max_rescale} slow-downs (factor {slow:.3f})")
