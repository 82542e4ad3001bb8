"""DistanceCells: threshold tests on the distance to a point set equal the exact k-d tree answer, point for point."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.motion.distance_cells import DistanceCells
from sim.phantoms import sphere_phantom


@pytest.fixture(scope="module")
def tree():
    return cKDTree(np.asarray(sphere_phantom(0.05, subdivisions=3).mesh.vertices, float))


def _exact(tree, P, limit):
    return tree.query(P)[0] <= limit


@pytest.mark.parametrize("cell, max_cells", [(0.004, 2_000_000), (0.001, 2_000_000), (0.004, 5_000)])
def test_answers_equal_the_exact_query(tree, cell, max_cells):
    """Points on paths through and around a sphere (inside the grid, beyond it, on the limit within 1e-9 m), limits
    below and above the grid's reach, in calls of mixed sizes: the same answers as an exact query of every point."""
    rng = np.random.default_rng(3)
    cells = DistanceCells(tree, cell=cell, max_cells=max_cells)
    assert np.prod(cells.shape) <= max_cells and cells.cell >= cell
    centre = tree.data.mean(axis=0)
    seen = 0
    for k in range(60):
        n = int(rng.integers(1, 400))
        a, b = centre + rng.normal(scale=0.12, size=3), centre + rng.normal(scale=0.12, size=3)
        P = a + np.linspace(0, 1, n)[:, None] * (b - a) + rng.normal(scale=1e-4, size=(n, 3))
        limit = rng.choice([0.005, 0.0316, 0.0634, 0.15], size=n)
        if k % 3 == 0:  # on the limit: the exact distance, nudged by less than the slack
            limit = tree.query(P)[0] + rng.choice([-1e-9, 0.0, 1e-9], size=n)
        got = cells.within(P, limit)
        np.testing.assert_array_equal(got, _exact(tree, P, limit))
        seen += got.sum()
    assert 0 < seen and cells.filled > 0
    assert cells.queried < 0.5 * 60 * 200  # most points decided by the cells


def test_a_point_off_the_grid_or_not_finite(tree):
    cells = DistanceCells(tree, reach=0.02)
    far = tree.data.max(axis=0) + [0.03, 0, 0]
    np.testing.assert_array_equal(cells.within(np.array([far, far]), np.array([0.019, 0.5])), [False, True])
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match=r"position 1 = \[.*\] is not finite"):
            cells.within(np.array([far, [bad, 0, 0]]), np.array([0.01, 0.01]))
    np.testing.assert_array_equal(cells.within(np.zeros((0, 3)), np.zeros(0)), np.zeros(0, bool))


def test_a_wrong_cell_value_would_be_seen(tree):
    """The cells hold the exact distance at their centres: corrupting one changes answers (the test can fail)."""
    cells = DistanceCells(tree)
    P = tree.data[:50] + [0, 0, 0.02]
    limit = tree.query(P)[0] + 0.0005
    assert cells.within(P, limit).all()
    cells._dist[~np.isnan(cells._dist)] += 0.01
    assert not cells.within(P, limit).all()


def test_grid_of_positions_with_a_bounding_sphere(tree):
    """(N, K, 3) positions (strided, as the collision world passes shape centres), per-column limits and sphere
    bounds: (N, K) answers = inside the sphere and the exact test, also exactly on the sphere's boundary."""
    rng = np.random.default_rng(8)
    N, K = 150, 5
    C = (tree.data.mean(axis=0) + rng.normal(scale=0.08, size=(N, K, 4, 4)).transpose(0, 1, 3, 2)[..., :3])[:, :, 3]
    limit, bound = rng.uniform(0.005, 0.12, K), rng.uniform(0.02, 0.15, K)
    centre = tree.data.mean(axis=0) + 0.01
    sphere = np.sqrt(np.sum((C - centre) ** 2, axis=-1))
    bound[0] = sphere[0, 0]  # on the boundary: inside
    cells = DistanceCells(tree)
    got = cells.within(C, limit, centre, bound)
    expect = (sphere <= bound) & (tree.query(C.reshape(-1, 3))[0].reshape(N, K) <= limit)
    assert got.shape == (N, K) and 0.05 < expect.mean() < 0.95 and got[0, 0] == expect[0, 0]
    np.testing.assert_array_equal(got, expect)
