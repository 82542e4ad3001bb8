"""Reported 1-sigma (Gauss-Newton covariance, wild bootstrap) against each other and against the
spread of the errors over seeds, on small simulated datasets: H_og as calibrate_oct solves it (3-D
corners, board orientations, per-pose robot errors, their noise levels estimated from the residuals)
and the joint arm identification (kinematic parameters, H_cg, H_og). Few seeds and re-solves, so
the agreement is pooled over the quantities (RMS of the variance ratios); one quantity's spread over
8 seeds has ~25 % sampling error. Per quantity within 1.5x at 20 seeds: benchmarks/calib.py --only sigma."""
import numpy as np

from calib.noise import choose_sigma

from .sigma_runs import SigmaRuns, arm_runs, hand_eye_runs, units, world

#: Largest pooled disagreement (as a sigma ratio); the per-group noise estimate and the per-view
#: leverage correction of the bootstrap each moved a pooled ratio by more (23x and 1.5x).
POOLED = 1.3


def _pooled(r: SigmaRuns) -> np.ndarray:
    """(3,) RMS over the quantities of cov / spread, bootstrap / spread, cov / bootstrap."""
    return np.sqrt(np.mean(r.ratios() ** 2, axis=0))


def _check(r: SigmaRuns, columns: list) -> None:
    p = _pooled(r)
    msg = "\n".join(r.table(*units(r.names))) + f"\npooled cov/spread, boot/spread, cov/boot {np.round(p, 2)}"
    assert np.all((p[columns] <= POOLED) & (p[columns] >= 1 / POOLED)), msg


def test_oct_hand_eye_covariance_agrees_with_the_spread_and_with_the_bootstrap():
    _check(hand_eye_runs(world("calibrated"), "oct", 8, 6, 0), [0])
    _check(hand_eye_runs(world("calibrated"), "oct", 1, 12, 10), [2])  # the bootstrap needs poses >> 12 unknowns


def test_kinematic_parameters_covariance_agrees_with_the_spread_and_with_the_bootstrap():
    _check(arm_runs(world("rigid"), 6, 16, 6, 8, boot_seeds=1), [0, 2])


def test_the_report_uses_the_covariance_when_the_bootstrap_agrees_and_the_larger_when_not():
    cov = np.array([1.0, 2.0, 3.0])
    use, sigma, why = choose_sigma(cov, cov * [1.2, 0.8, 1.4])
    assert use == "covariance" and np.array_equal(sigma, cov) and "agree" in why
    use, sigma, why = choose_sigma(cov, cov * [1.2, 0.5, 1.0])
    assert use == "larger" and np.allclose(sigma, [1.2, 2.0, 3.0]) and "2.00x" in why
    use, sigma, _ = choose_sigma(cov, np.full(3, np.nan))
    assert use == "covariance" and np.array_equal(sigma, cov)
