"""Exact 2-D geometry of vehicle boxes: corners, overlap (separating axes) and minimum distance.

A box is given by its centre ``(s, d)``, its heading [rad] and its length and width [m]. Functions
named ``boxes_*`` compare one box against many and are vectorised with numpy; a cheap
bounding-circle prefilter keeps the exact tests to the few boxes that can matter. Any consistent
right-handed planar frame works (the simulator uses Frenet ``(s, d)`` with ``d`` to the left).
"""
from __future__ import annotations

import numpy as np


def box_corners(centre: np.ndarray, heading: np.ndarray | float, length: np.ndarray | float,
                width: np.ndarray | float) -> np.ndarray:
    """Corners of oriented boxes, counter-clockwise from rear-right.

    Parameters
    ----------
    centre : (..., 2) box centres
    heading, length, width : broadcastable to ``centre.shape[:-1]``

    Returns
    -------
    (..., 4, 2) corners
    """
    centre = np.asarray(centre, dtype=float)
    c, s = np.cos(heading), np.sin(heading)
    half_l = np.asarray(length, dtype=float) / 2.0
    half_w = np.asarray(width, dtype=float) / 2.0
    along = np.stack([c * half_l, s * half_l], axis=-1)  # (..., 2): half-length along the heading
    across = np.stack([-s * half_w, c * half_w], axis=-1)  # (..., 2): half-width to the left
    signs_l = np.array([-1.0, 1.0, 1.0, -1.0])[:, None]
    signs_w = np.array([-1.0, -1.0, 1.0, 1.0])[:, None]
    return centre[..., None, :] + signs_l * along[..., None, :] + signs_w * across[..., None, :]


def polygons_overlap(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether two convex polygons (vertices in order, shape (k, 2) and (m, 2)) overlap.

    Separating-axis test over both polygons' edge normals; touching counts as overlap.
    """
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        proj_p = p @ normals.T
        proj_q = q @ normals.T
        if np.any((proj_p.max(axis=0) < proj_q.min(axis=0)) | (proj_q.max(axis=0) < proj_p.min(axis=0))):
            return False
    return True


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances from points (..., P, 1, 2) to segments a->b (..., 1, S, 2); result (..., P, S)."""
    ab = b - a
    ap = points - a
    # the two coordinates' products summed by hand: the values of np.sum / np.linalg.norm over the last axis,
    # whose reductions over an axis of two cost a call of numpy's inner loop per point and segment
    dot = ap[..., 0] * ab[..., 0] + ap[..., 1] * ab[..., 1]
    length2 = ab[..., 0] * ab[..., 0] + ab[..., 1] * ab[..., 1]
    t = np.clip(dot / np.maximum(length2, 1e-12), 0.0, 1.0)
    gap = points - (a + t[..., None] * ab)
    return np.sqrt(gap[..., 0] * gap[..., 0] + gap[..., 1] * gap[..., 1])


def polygon_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Exact minimum distance [m] between two convex polygons; 0 when they overlap.

    For disjoint convex polygons the minimum is reached between a vertex of one and an edge of the
    other, so the vertex-to-edge distances both ways give it exactly.
    """
    if polygons_overlap(p, q):
        return 0.0
    p_next, q_next = np.roll(p, -1, axis=0), np.roll(q, -1, axis=0)
    d_pq = _point_segment_distance(p[:, None, :], q[None, :, :], q_next[None, :, :])
    d_qp = _point_segment_distance(q[:, None, :], p[None, :, :], p_next[None, :, :])
    return float(min(d_pq.min(), d_qp.min()))


def boxes_overlap(box: np.ndarray, boxes: np.ndarray, length: float, width: float,
                  lengths: np.ndarray | float | None = None,
                  widths: np.ndarray | float | None = None) -> np.ndarray:
    """Which of many oriented boxes overlap one box (exact separating-axis test; touching overlaps).

    Parameters
    ----------
    box : (3,) ``[s, d, heading]`` of the box (e.g. the ego) with ``length`` x ``width``
    boxes : (n, 3) ``[s, d, heading]`` of the others, sized ``lengths`` x ``widths`` (default: same)

    Returns
    -------
    (n,) bool
    """
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 3)
    lengths = length if lengths is None else lengths
    widths = width if widths is None else widths
    half_l = np.broadcast_to(np.asarray(lengths, dtype=float) / 2.0, boxes.shape[:1])
    half_w = np.broadcast_to(np.asarray(widths, dtype=float) / 2.0, boxes.shape[:1])
    a_hl, a_hw = length / 2.0, width / 2.0
    offset = boxes[:, :2] - box[:2]
    # Bounding-circle prefilter: farther apart than the half diagonals cannot overlap.
    reach = np.hypot(a_hl, a_hw) + np.hypot(half_l, half_w)
    result = np.zeros(boxes.shape[0], dtype=bool)
    near = np.einsum("ij,ij->i", offset, offset) <= reach * reach
    if not near.any():
        return result
    offset, half_l, half_w = offset[near], half_l[near], half_w[near]
    ca, sa = np.cos(box[2]), np.sin(box[2])
    cb, sb = np.cos(boxes[near, 2]), np.sin(boxes[near, 2])
    # Axes: the box's own two (shared by all) and each other box's two.
    a_axes = np.array([[ca, sa], [-sa, ca]])  # (2, 2)
    b_along = np.stack([cb, sb], axis=1)  # (m, 2)
    b_across = np.stack([-sb, cb], axis=1)  # (m, 2)
    separated = np.zeros(offset.shape[0], dtype=bool)
    for axis_i in range(2):
        u = a_axes[axis_i]
        r_a = a_hl if axis_i == 0 else a_hw
        r_b = half_l * np.abs(b_along @ u) + half_w * np.abs(b_across @ u)
        separated |= np.abs(offset @ u) > r_a + r_b
    for u, own in ((b_along, half_l), (b_across, half_w)):
        r_a = a_hl * np.abs(u @ a_axes[0]) + a_hw * np.abs(u @ a_axes[1])
        separated |= np.abs(np.einsum("ij,ij->i", offset, u)) > r_a + own
    result[near] = ~separated
    return result


def boxes_distance(box: np.ndarray, boxes: np.ndarray, length: float, width: float,
                   lengths: np.ndarray | float | None = None,
                   widths: np.ndarray | float | None = None) -> np.ndarray:
    """Exact minimum distance [m] from one oriented box to each of many (0 where they overlap).

    Same arguments as :func:`boxes_overlap`; returns (n,) distances.
    """
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 3)
    lengths = np.broadcast_to(np.asarray(length if lengths is None else lengths, dtype=float), boxes.shape[:1])
    widths = np.broadcast_to(np.asarray(width if widths is None else widths, dtype=float), boxes.shape[:1])
    if boxes.shape[0] == 0:
        return np.zeros(0)
    one = np.broadcast_to(np.asarray(box, dtype=float)[:3], boxes.shape)
    return paired_box_distance(one, boxes, [length, width], np.stack([lengths, widths], axis=1))


def min_box_distance(box: np.ndarray, boxes: np.ndarray, length: float, width: float,
                     lengths: np.ndarray | float | None = None,
                     widths: np.ndarray | float | None = None) -> float:
    """Exact minimum distance [m] from one box to the nearest of many (``inf`` if there are none).

    Bounding circles bound every distance from below and above, so only the boxes whose lower bound
    is below the smallest upper bound get the exact test.
    """
    boxes = np.asarray(boxes, dtype=float).reshape(-1, 3)
    if boxes.shape[0] == 0:
        return float("inf")
    lengths = np.broadcast_to(np.asarray(length if lengths is None else lengths, dtype=float), boxes.shape[:1])
    widths = np.broadcast_to(np.asarray(width if widths is None else widths, dtype=float), boxes.shape[:1])
    centre_dist = np.hypot(boxes[:, 0] - box[0], boxes[:, 1] - box[1])
    # Each box lies inside its circumscribed circle and contains its inscribed one, so the circles'
    # gaps bound the boxes' distance from below and from above.
    lower = centre_dist - np.hypot(length, width) / 2.0 - np.hypot(lengths, widths) / 2.0
    upper = np.maximum(centre_dist - min(length, width) / 2.0 - np.minimum(lengths, widths) / 2.0, 0.0)
    keep = lower <= upper.min()
    return float(boxes_distance(box, boxes[keep], length, width, lengths[keep], widths[keep]).min())


def paired_box_distance(a: np.ndarray, b: np.ndarray, a_size: np.ndarray, b_size: np.ndarray) -> np.ndarray:
    """Exact distance [m] between boxes ``a[k]`` and ``b[k]`` for every k at once (0 where they overlap).

    ``a``, ``b``: (n, 3) ``[s, d, heading]``; ``a_size``, ``b_size``: ``[length, width]``, (2,) or (n, 2).
    Separating axes, then (for disjoint boxes) vertex-to-edge distances both ways, vectorised over pairs: the
    planner checks a whole horizon against every predicted vehicle in one call, and :func:`boxes_distance` is
    one box against many.
    """
    a, b = np.asarray(a, dtype=float).reshape(-1, 3), np.asarray(b, dtype=float).reshape(-1, 3)
    a_size = np.broadcast_to(np.asarray(a_size, dtype=float), (a.shape[0], 2))
    b_size = np.broadcast_to(np.asarray(b_size, dtype=float), (b.shape[0], 2))
    pa = box_corners(a[:, :2], a[:, 2], a_size[:, 0], a_size[:, 1])  # (n, 4, 2)
    pb = box_corners(b[:, :2], b[:, 2], b_size[:, 0], b_size[:, 1])
    # separating axes: each box's two edge directions (their normals are the other two)
    axes = np.concatenate([np.stack([np.cos(a[:, 2]), np.sin(a[:, 2])], axis=1)[:, None],
                           np.stack([-np.sin(a[:, 2]), np.cos(a[:, 2])], axis=1)[:, None],
                           np.stack([np.cos(b[:, 2]), np.sin(b[:, 2])], axis=1)[:, None],
                           np.stack([-np.sin(b[:, 2]), np.cos(b[:, 2])], axis=1)[:, None]], axis=1)  # (n, 4, 2)
    proj_a = np.einsum("nci,nxi->ncx", pa, axes)  # (n, corners, axes)
    proj_b = np.einsum("nci,nxi->ncx", pb, axes)
    separated = ((_corner_max(proj_a) < _corner_min(proj_b)) | (_corner_max(proj_b) < _corner_min(proj_a))).any(axis=1)
    a_next, b_next = np.roll(pa, -1, axis=1), np.roll(pb, -1, axis=1)
    d_ab = _point_segment_distance(pa[:, :, None, :], pb[:, None, :, :], b_next[:, None, :, :])  # (n, 4, 4)
    d_ba = _point_segment_distance(pb[:, :, None, :], pa[:, None, :, :], a_next[:, None, :, :])
    dist = np.minimum(d_ab.min(axis=(1, 2)), d_ba.min(axis=(1, 2)))
    return np.where(separated, dist, 0.0)


def _corner_max(proj: np.ndarray) -> np.ndarray:
    """``proj.max(axis=1)`` of (n, 4, k) projections of four corners, as three elementwise maxima (the same
    values: a maximum does not round; numpy's reduction over a middle axis of four costs several times more)."""
    return np.maximum(np.maximum(proj[:, 0], proj[:, 1]), np.maximum(proj[:, 2], proj[:, 3]))


def _corner_min(proj: np.ndarray) -> np.ndarray:
    """``proj.min(axis=1)`` of (n, 4, k) projections of four corners (see :func:`_corner_max`)."""
    return np.minimum(np.minimum(proj[:, 0], proj[:, 1]), np.minimum(proj[:, 2], proj[:, 3]))


def corners_outside_band(corners: np.ndarray, low: float, high: float) -> bool:
    """Whether any corner (..., 2) lies outside ``low <= d <= high`` (d = second coordinate)."""
    d = np.asarray(corners)[..., 1]
    return bool(np.any(d < low) or np.any(d > high))
