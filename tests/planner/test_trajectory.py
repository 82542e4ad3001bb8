"""JointTrajectory evaluation and splines against scipy (PPoly values bit for bit, CubicSpline to rounding); the
batched IK conditioning against the single one."""
import numpy as np
from scipy.interpolate import CubicSpline, PPoly

from planner.motion.trajectory import JointTrajectory, concatenate, cubic_spline, dwell


def test_evaluation_equals_scipy_ppoly_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in (2, 3, 17, 240):
        x = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 0.5, n - 1))])
        cs = CubicSpline(x, rng.normal(size=(n, 6)), bc_type="clamped")
        for traj in (JointTrajectory(cs.x, cs.c), concatenate([dwell(cs(0.0), 0.4), JointTrajectory(cs.x, cs.c)]),
                     JointTrajectory(cs.x, cs.c[1:])):  # a quadratic too
            pp = PPoly(traj.coefficients, traj.breakpoints, extrapolate=False)
            d = traj.duration
            for t in (rng.uniform(-0.1, d + 0.1, 500), np.arange(0.0, d + 1e-3, 1e-3), traj.breakpoints,
                      np.array(0.3 * d), np.array([[np.nan, 0.0], [d, 2 * d]])):
                for order in (0, 1, 2, 3):
                    ref = (pp if order == 0 else pp.derivative(order))(np.clip(t, 0.0, d))
                    got = traj(t, order)
                    assert got.shape == ref.shape
                    assert np.array_equal(got, ref, equal_nan=True)


def test_cubic_spline_equals_scipy_to_rounding():
    rng = np.random.default_rng(1)
    for n in (2, 3, 4, 60, 400):
        dt = rng.uniform(1e-3, 0.05, n - 1)
        dt[0] *= 30  # toppra-like: long first and last intervals (slow at rest)
        dt[-1] *= 50
        x = np.concatenate([[0.0], np.cumsum(dt)])
        y = np.cumsum(rng.normal(size=(n, 6)) * 0.1, axis=0)
        t = np.linspace(0.0, x[-1], 2000)
        for natural in (False, True):
            ours = cubic_spline(x, y, natural)
            ref = CubicSpline(x, y, bc_type="natural" if natural else "clamped")
            for order in (0, 1, 2):
                r = ref(t, order)
                assert np.max(np.abs(ours(t, order) - r)) <= 1e-11 * max(np.max(np.abs(r)), 1.0)


def test_batched_inverse_conditions_equal_single():
    import robots
    from planner.motion.reach import inverse_condition, inverse_conditions

    r = robots.default_cell().robot
    Q = np.random.default_rng(2).uniform(r.q_min, r.q_max, (200, 6))
    assert np.array_equal(inverse_conditions(r, Q), [inverse_condition(r, q) for q in Q])


def test_dense_samples_equal_the_separate_evaluations():
    from planner.motion.validate import dense_samples

    rng = np.random.default_rng(2)
    for n in (2, 3, 40):
        x = np.concatenate([[0.0], np.cumsum(rng.uniform(1e-3, 0.5, n - 1))])
        cs = CubicSpline(x, rng.normal(size=(n, 6)), bc_type="clamped")
        for traj in (JointTrajectory(cs.x, cs.c), concatenate([dwell(cs(0.0), 0.4), JointTrajectory(cs.x, cs.c),
                                                               dwell(cs(x[-1]), 0.3)])):
            d = traj.duration
            for t in (np.arange(0.0, d + 1e-3, 1e-3), np.append(rng.uniform(-0.1, d + 0.1, 300), d)):
                lo, hi = rng.uniform(-1.5, -0.5, 6), rng.uniform(0.5, 1.5, 6)
                v, a = rng.uniform(0.5, 3.0, 6), rng.uniform(1.0, 20.0, 6)
                Q, V, moving, bad, vr, ar = dense_samples(traj, t, lo, hi, v, a)
                Qr, Vr, Ar = traj(t), traj(t, 1), traj(t, 2)
                assert np.array_equal(Q, Qr) and np.array_equal(V, Vr)
                assert np.array_equal(moving, np.any(np.abs(Vr) > 1e-12, axis=1))
                assert np.array_equal(bad, np.flatnonzero(np.any((Qr < lo) | (Qr > hi), axis=1)))
                assert vr == np.max(np.abs(Vr) / v) and ar == np.max(np.abs(Ar) / a)
                wide = dense_samples(traj, t, lo - 1e6, hi + 1e6, v, a)[3]  # none, and one outside
                assert wide.size == 0
                one = np.array([0.0])
                assert np.array_equal(dense_samples(traj, one, Qr[:1][0] + 1, hi + 1e6, v, a)[3], [0])
