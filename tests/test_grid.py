"""elasticgl.core.grid: the even-odd point-in-polygon test the face modules share."""

from __future__ import annotations

import numpy as np

from elasticgl.core.grid import inside_polygon


def test_a_convex_polygon_is_the_intersection_of_its_half_planes(rng):
    """Against an independent statement: a point is inside a convex counter-clockwise
    polygon when it lies left of every edge."""
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    polygon = np.stack([20 + 15 * np.cos(angles), 20 + 12 * np.sin(angles)], axis=1)
    points = rng.uniform(0, 40, (4000, 2))
    edges = np.roll(polygon, -1, axis=0) - polygon
    rel = points[:, None, :] - polygon[None, :, :]
    cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
    expected = np.all(cross > 0, axis=1)
    got = inside_polygon(points, polygon)
    assert got.shape == (4000,)
    assert np.array_equal(got, expected)
    assert 0 < got.sum() < len(points)


def test_a_hole_and_horizontal_edges_and_any_leading_shape():
    """An L shape (concave, horizontal edges, no division by zero: np.seterr raises in
    tests) and points given as an (H, W, 2) grid keep their shape."""
    polygon = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], float)
    grid = np.stack(np.meshgrid(np.arange(5) + 0.5, np.arange(4) + 0.5), axis=-1)
    got = inside_polygon(grid, polygon)
    expected = np.zeros((4, 5), bool)
    expected[0, :4] = True  # the foot
    expected[:3, 0] = True  # the upright
    assert np.array_equal(got, expected)
    assert bool(inside_polygon(np.array([0.5, 2.5]), polygon))
    assert not bool(inside_polygon(np.array([2.5, 2.5]), polygon))
