"""Grain design (paper section 2.1, Fig. 1A) and grain diameter (Fig. 1E).

A grain is a planar polyline of ``n_corners + 1`` straight segments of equal
length with right-angle corners.  All lengths are in metres.
"""
from __future__ import annotations

import numpy as np

__all__ = ["grain_vertices", "grain_diameter", "smallest_enclosing_circle", "MAX_CORNERS"]

#: Largest number of corners :func:`grain_vertices` accepts.  The greedy rules
#: keep working well beyond this; the bound only guards against typos such as
#: ``grain_vertices(400, ...)``.
MAX_CORNERS = 64


def _segments_touch(p0, p1, q0, q1, tol):
    """True when the closed axis-aligned segments p0-p1 and q0-q1 share a point."""
    # All segments of a grain are axis aligned, so the test reduces to a
    # box overlap of the two (degenerate) rectangles.
    plo, phi = np.minimum(p0, p1), np.maximum(p0, p1)
    qlo, qhi = np.minimum(q0, q1), np.maximum(q0, q1)
    return bool(np.all(plo <= qhi + tol) and np.all(qlo <= phi + tol))


def _bbox_key(pts):
    ext = pts.max(axis=0) - pts.min(axis=0)
    return float(ext[0] * ext[1]), float(ext[0] + ext[1])


def grain_vertices(n_corners: int, segment_length: float = 0.01) -> np.ndarray:
    """Planar vertices of the grain with ``n_corners`` right-angle corners.

    Built with the paper's five rules: (1) the building block is a segment;
    (2) each new segment starts at the free end of the previous one; (3) it is
    perpendicular to the previous one and in the same plane; (4) of the two
    possible directions, the one giving the smaller bounding-box area is
    taken; (5) no enclosed shapes: a new segment may not end on, cross or touch
    any earlier segment (other than sharing its start point with the previous
    segment).

    Tie-break (rule 4 leaves ties, e.g. the first corner): smaller bounding-box
    area, then smaller bounding-box perimeter, then the counter-clockwise
    (left) turn.  The first segment runs from the origin along +x.  With these
    choices types 0..4 are the bar, L, U, hook and S-meander of the paper and
    their bounding boxes are L x 0, L x L, L x L, L x 2L and L x 2L.

    Args:
        n_corners: number of corners N_c, 0 <= N_c <= ``MAX_CORNERS``.
        segment_length: segment length L in metres (> 0).

    Returns:
        float array of shape ``(n_corners + 2, 2)``: the polyline vertices in
        metres, in the grain's own plane.

    Raises:
        ValueError: bad arguments, or (never seen for N_c <= 64) no direction
            satisfies rule 5.
    """
    if isinstance(n_corners, bool) or not isinstance(n_corners, (int, np.integer)):
        raise ValueError(f"n_corners must be an integer, got {n_corners!r}")
    n_corners = int(n_corners)
    if not 0 <= n_corners <= MAX_CORNERS:
        raise ValueError(f"n_corners must be in [0, {MAX_CORNERS}], got {n_corners}")
    L = float(segment_length)
    if not np.isfinite(L) or L <= 0:
        raise ValueError(f"segment_length must be a positive finite number, got {segment_length!r}")

    pts = [np.array([0.0, 0.0]), np.array([L, 0.0])]
    tol = 1e-9 * L
    for _ in range(n_corners):
        d = pts[-1] - pts[-2]
        left = np.array([-d[1], d[0]])  # counter-clockwise perpendicular
        best = None
        for rank, direction in enumerate((left, -left)):
            new = pts[-1] + direction
            # Rule 5: the new segment may touch only the previous segment, and
            # only at their shared point.  Earlier segments: no contact at all.
            ok = all(not _segments_touch(pts[-1], new, pts[i], pts[i + 1], tol)
                     for i in range(len(pts) - 2))
            if not ok:
                continue
            key = _bbox_key(np.vstack(pts + [new])) + (rank,)
            if best is None or key < best[0]:
                best = (key, new)
        if best is None:  # pragma: no cover - not reachable for the meander family
            raise ValueError(f"no valid direction for corner {len(pts) - 1} (rule 5)")
        pts.append(best[1])
    out = np.vstack(pts)
    # Exact multiples of L: remove rounding noise from the additions.
    return np.round(out / L) * L


def smallest_enclosing_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Exact smallest enclosing circle of 2-D points (Welzl's algorithm, iterative).

    Args:
        points: array of shape ``(n, 2)``, n >= 1.

    Returns:
        ``(centre, radius)``: centre shape ``(2,)``, radius a float (same units).
    """
    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) == 0:
        raise ValueError(f"points must have shape (n, 2) with n >= 1, got {P.shape}")
    # Deterministic shuffle keeps the expected linear time without global RNG.
    P = P[np.random.default_rng(0).permutation(len(P))]
    eps = 1e-12 * max(1.0, float(np.abs(P).max()))

    def inside(c, r, p):
        return np.hypot(*(p - c)) <= r + eps

    def circle2(a, b):
        c = (a + b) / 2
        return c, float(np.hypot(*(a - c)))

    def circle3(a, b, c):
        ax, ay = a
        bx, by = b
        cx, cy = c
        d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        if abs(d) < eps * eps:  # collinear: the widest pair spans the circle
            pairs = [circle2(a, b), circle2(a, c), circle2(b, c)]
            return max(pairs, key=lambda t: t[1])
        ux = ((ax**2 + ay**2) * (by - cy) + (bx**2 + by**2) * (cy - ay) + (cx**2 + cy**2) * (ay - by)) / d
        uy = ((ax**2 + ay**2) * (cx - bx) + (bx**2 + by**2) * (ax - cx) + (cx**2 + cy**2) * (bx - ax)) / d
        ctr = np.array([ux, uy])
        return ctr, float(np.hypot(*(a - ctr)))

    c, r = P[0].copy(), 0.0
    for i in range(1, len(P)):
        if inside(c, r, P[i]):
            continue
        c, r = P[i].copy(), 0.0
        for j in range(i):
            if inside(c, r, P[j]):
                continue
            c, r = circle2(P[i], P[j])
            for k in range(j):
                if not inside(c, r, P[k]):
                    c, r = circle3(P[i], P[j], P[k])
    return c, r


def grain_diameter(n_corners: int, segment_length: float = 0.01, thickness: float = 0.0) -> float:
    """Grain diameter d_g: diameter of the smallest circle containing the grain (m).

    The grain's centre line is a polyline, so its smallest enclosing circle is
    that of its vertices (a circle is convex).  A segment of round cross-section
    of diameter ``thickness`` inflates that circle by ``thickness / 2``, which
    is exact for a capsule-swept polyline and an upper bound within
    ``thickness / 2`` for square ends.

    Args:
        n_corners: number of corners N_c.
        segment_length: segment length L (m).
        thickness: segment thickness (m), 0 for the centre line.

    Returns:
        d_g in metres.  Types 0..4 give L, sqrt2 L, sqrt2 L, sqrt5 L, sqrt5 L (+ thickness).
    """
    t = float(thickness)
    if not np.isfinite(t) or t < 0:
        raise ValueError(f"thickness must be a non-negative finite number, got {thickness!r}")
    _, r = smallest_enclosing_circle(grain_vertices(n_corners, segment_length))
    return 2.0 * r + t
