"""Exact box geometry: corners, separating-axis overlap, polygon distance, prefilters."""
from __future__ import annotations

import numpy as np
import pytest
from highway_env import utils as he_utils

from tendency.geometry import VehicleGeometry
from tendency.collision import (
    box_corners,
    boxes_distance,
    boxes_overlap,
    corners_outside_band,
    min_box_distance,
    polygon_distance,
    polygons_overlap,
)

GEO = VehicleGeometry()
L, W = GEO.length, GEO.width


def _brute_distance(p: np.ndarray, q: np.ndarray, n: int = 200) -> float:
    """Distance between two polygon boundaries by dense sampling (an independent, approximate answer)."""

    def sample(poly: np.ndarray) -> np.ndarray:
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        nxt = np.roll(poly, -1, axis=0)
        return np.concatenate([a + t * (b - a) for a, b in zip(poly, nxt)])

    sp, sq = sample(p), sample(q)
    return float(np.min(np.linalg.norm(sp[:, None, :] - sq[None, :, :], axis=-1)))


def test_box_corners__axis_aligned_and_counter_clockwise():
    corners = box_corners(np.array([10.0, 2.0]), 0.0, L, W)
    np.testing.assert_allclose(corners, [[7.5, 1.0], [12.5, 1.0], [12.5, 3.0], [7.5, 3.0]])
    x, y = corners[:, 0], corners[:, 1]
    signed_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert signed_area == pytest.approx(L * W)


def test_box_corners__vectorised_matches_single():
    centres = np.array([[0.0, 0.0], [3.0, -1.0]])
    headings = np.array([0.3, -1.2])
    many = box_corners(centres, headings, L, W)
    for i in range(2):
        np.testing.assert_allclose(many[i], box_corners(centres[i], headings[i], L, W))


def test_overlap__same_lane_4m_apart_is_a_collision_although_beyond_two_radii():
    # Centre distance 4 m > 2R = 3.2 m of the two-circle model, yet 5 m boxes overlap by 1 m.
    assert 4.0 > 2 * GEO.circle_radius
    assert boxes_overlap(np.array([0.0, 0.0, 0.0]), np.array([[4.0, 0.0, 0.0]]), L, W)[0]
    assert boxes_distance(np.array([0.0, 0.0, 0.0]), np.array([[4.0, 0.0, 0.0]]), L, W)[0] == 0.0


def test_overlap__bumper_gap_and_side_by_side():
    ego = np.array([0.0, 0.0, 0.0])
    others = np.array([[5.5, 0.0, 0.0],  # 0.5 m bumper gap ahead
                       [0.0, 3.5, 0.0],  # next lane, alongside
                       [-7.0, 0.0, 0.0]])  # 2 m behind
    assert not boxes_overlap(ego, others, L, W).any()
    np.testing.assert_allclose(boxes_distance(ego, others, L, W), [0.5, 3.5 - W, 2.0], atol=1e-12)


def test_overlap__rotated_boxes():
    ego = np.array([0.0, 0.0, 0.0])
    # A box turned 90 degrees, centred 3.4 m ahead: its half-width (1 m) reaches x = 2.4 < 2.5 -> overlap.
    assert boxes_overlap(ego, np.array([[3.4, 0.0, np.pi / 2]]), L, W)[0]
    # Centred 3.6 m ahead it clears by 0.1 m.
    assert not boxes_overlap(ego, np.array([[3.6, 0.0, np.pi / 2]]), L, W)[0]
    assert boxes_distance(ego, np.array([[3.6, 0.0, np.pi / 2]]), L, W)[0] == pytest.approx(0.1)
    # 45 degrees, corner towards the ego's front-left corner: axis-aligned bounds overlap, boxes do not.
    other = np.array([[2.5 + 1.9, 1.0 + 1.9, np.pi / 4]])
    assert not boxes_overlap(ego, other, L, W)[0]
    p = box_corners(ego[:2], ego[2], L, W)
    q = box_corners(other[0, :2], other[0, 2], L, W)
    assert boxes_distance(ego, other, L, W)[0] == pytest.approx(_brute_distance(p, q), abs=5e-3)


def test_overlap__agrees_with_general_sat_and_highway_env_on_random_boxes():
    rng = np.random.default_rng(0)
    ego = np.array([0.0, 0.0, 0.2])
    boxes = np.column_stack([rng.uniform(-8, 8, 400), rng.uniform(-5, 5, 400), rng.uniform(-np.pi, np.pi, 400)])
    ours = boxes_overlap(ego, boxes, L, W)
    p = box_corners(ego[:2], ego[2], L, W)
    for i, b in enumerate(boxes):
        q = box_corners(b[:2], b[2], L, W)
        assert ours[i] == polygons_overlap(p, q)
        he, _, _ = he_utils.are_polygons_intersecting(np.vstack([p, p[:1]]), np.vstack([q, q[:1]]),
                                                      np.zeros(2), np.zeros(2))
        assert ours[i] == bool(he)
    assert 20 < ours.sum() < 380  # the sample has both cases


def test_distance__matches_brute_force_on_random_disjoint_boxes():
    rng = np.random.default_rng(1)
    ego = np.array([1.0, -0.5, -0.4])
    boxes = np.column_stack([rng.uniform(-12, 12, 30), rng.uniform(-8, 8, 30), rng.uniform(-np.pi, np.pi, 30)])
    dist = boxes_distance(ego, boxes, L, W)
    p = box_corners(ego[:2], ego[2], L, W)
    for i, b in enumerate(boxes):
        q = box_corners(b[:2], b[2], L, W)
        expected = 0.0 if polygons_overlap(p, q) else _brute_distance(p, q)
        assert dist[i] == pytest.approx(expected, abs=1e-2)  # sampling spacing 2.5 cm
        assert polygon_distance(p, q) == pytest.approx(dist[i], abs=1e-9)


def test_min_box_distance__prefilter_keeps_the_true_minimum():
    rng = np.random.default_rng(2)
    for _ in range(50):
        ego = np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)])
        boxes = np.column_stack([rng.uniform(-60, 60, 25), rng.uniform(-6, 6, 25), rng.uniform(-0.5, 0.5, 25)])
        assert min_box_distance(ego, boxes, L, W) == pytest.approx(boxes_distance(ego, boxes, L, W).min())
    assert min_box_distance(np.zeros(3), np.zeros((0, 3)), L, W) == float("inf")


def test_distance__different_box_sizes():
    ego = np.array([0.0, 0.0, 0.0])
    small = np.array([[5.0, 0.0, 0.0]])  # a 2 m x 2 m object, front face at x = 4
    assert boxes_distance(ego, small, L, W, lengths=2.0, widths=2.0)[0] == pytest.approx(1.5)
    assert not boxes_overlap(ego, small, L, W, lengths=2.0, widths=2.0)[0]


def test_corners_outside_band():
    inside = box_corners(np.array([0.0, 0.0]), 0.0, L, W)
    assert not corners_outside_band(inside, -1.75, 8.75)
    # Centre on the right lane's centre line: yawed 0.30 rad the corners stay on the road (d >= -1.69),
    # yawed 0.35 rad the rear-right corner reaches d = -1.80 < -1.75.
    assert not corners_outside_band(box_corners(np.array([0.0, 0.0]), 0.30, L, W), -1.75, 8.75)
    assert corners_outside_band(box_corners(np.array([0.0, 0.0]), 0.35, L, W), -1.75, 8.75)
    assert corners_outside_band(box_corners(np.array([0.0, 8.0]), 0.0, L, W), -1.75, 8.75)
