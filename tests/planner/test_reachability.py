"""The compiled TOPP-RA of planner.motion.reachability against toppra itself (seidel solver), same constraints."""
import numpy as np
import pytest

import robots
from planner.motion import timing
from planner.motion.reachability import parametrize


@pytest.fixture(scope="module")
def cell():
    return robots.default_cell()


def _cases(cell):
    """(waypoints, limits, jac, near) of straight and multi-waypoint segments, with and without a probe speed
    limit near a plane the probe crosses."""
    r = cell.robot
    rng = np.random.default_rng(3)
    jac = timing.probe_jacobian(r, cell.tool.H_og)
    qa = np.array([0.0, 0.3, 0.2, 0.0, 0.8, 0.0])
    z0 = float(jac.points(qa[None])[0, 2])
    for k in range(8):
        n = 2 if k % 2 == 0 else 2 + k
        W = qa + np.cumsum(rng.uniform(-0.15, 0.15, (n, 6)) * (np.arange(n) > 0)[:, None], axis=0)
        if k < 4:
            yield W, timing.make_limits(r.v_max, r.a_max, 1.0 - 0.1 * k), None, None
        else:
            def near(Q, z0=z0):
                return jac.points(np.atleast_2d(Q))[:, 2] < z0 + 0.005
            yield W, timing.make_limits(r.v_max, r.a_max, 1.0, cartesian_speed=0.05), jac, near


def test_parametrisation_equals_toppra(cell, monkeypatch):
    """Each segment's timing with the compiled parametrisation and with toppra: the same path speeds at every
    grid point (to rounding) and the same duration after the dense check."""
    speeds = {}

    def recorded(name, f):
        def g(*a):
            out = f(*a)
            speeds.setdefault(name, []).append(out if name == "fast" else out[1])
            return out
        return g

    for W, lim, jac, near in _cases(cell):
        speeds.clear()
        monkeypatch.setattr(timing, "parametrize", recorded("fast", parametrize))
        fast, _ = timing.time_path(W, lim, jac, near=near)
        monkeypatch.setattr(timing, "parametrize", lambda *a: None)  # toppra fallback
        monkeypatch.setattr(timing, "_toppra", recorded("toppra", timing._toppra))
        slow, _ = timing.time_path(W, lim, jac, near=near)
        monkeypatch.undo()
        (sd_fast,), (sd_toppra,) = speeds["fast"], speeds["toppra"]
        assert np.max(np.abs(sd_fast - sd_toppra)) <= 1e-10 * np.max(sd_toppra)
        assert abs(fast.duration - slow.duration) <= 1e-9 * slow.duration


def test_infeasible_stage_falls_back_to_toppra():
    """A squared-speed bound that excludes rest (the start is not controllable) is reported as None, not
    answered: the caller then runs toppra, with its own failure report."""
    grid = np.linspace(0, 1, 5)
    ps, pss = np.ones((5, 6)), np.zeros((5, 6))
    ok = parametrize(ps, pss, np.ones(6), np.column_stack([np.zeros(5), np.ones(5)]), grid)
    assert ok is not None and ok[0] == 0 and ok[-1] == 0 and np.all(ok[1:-1] > 0)
    assert parametrize(ps, pss, np.ones(6), np.column_stack([np.full(5, 0.5), np.ones(5)]), grid) is None
