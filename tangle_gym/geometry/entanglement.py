"""Entanglement criteria between grain corners (paper section 2.1.1, Fig. 1G).

Every corner of a grain, with its two adjacent segments, spans an imaginary
right triangle.  Two corners of *different* grains are entangled when all of

(i)   their triangles intersect (closed triangles in 3-D; touching counts),
(ii)  the bisectors of their right angles have a negative dot product (they
      face each other),
(iii) the distance between the two corner points is less than half the
      hypotenuse.  For corners of different sizes the *smaller* hypotenuse is
      used, i.e. each corner must lie within half of its own hypotenuse of
      the other (the strict reading, symmetric in the two corners).

Polylines are world-frame vertex arrays in metres, one ``(V_i, 3)`` array per
grain (``(V_i, 2)`` arrays are taken as lying in the plane z = 0).

The triangles span the grains' centre lines, so (i) read strictly needs two
grains' triangles to cross, which grains of finite thickness lying on each
other (centre lines one thickness apart, triangles in parallel planes) never
do.  ``tolerance`` (m) counts triangles closer than that as intersecting:
the grain's thickness is the reading "touching grains' triangles intersect"
(docs/reproduction.md, section 2, measures both).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["Corners", "corner_triangles", "triangles_intersect", "triangle_distances", "Entanglement",
           "count_entanglements"]


@dataclass(frozen=True)
class Corners:
    """All corners of a cluster, flattened.

    Attributes:
        grain: (K,) grain index of each corner.
        index: (K,) corner number along its polyline (0 = first interior vertex).
        tri: (K, 3, 3) triangle vertices (previous vertex, corner, next vertex).
        bisector: (K, 3) unit bisector of the corner angle.
        hypotenuse: (K,) hypotenuse length (m).
    """

    grain: np.ndarray
    index: np.ndarray
    tri: np.ndarray
    bisector: np.ndarray
    hypotenuse: np.ndarray

    @property
    def point(self) -> np.ndarray:
        """(K, 3) corner points."""
        return self.tri[:, 1]


def _as_polylines(polylines) -> list[np.ndarray]:
    out = []
    for g, p in enumerate(polylines):
        a = np.asarray(p, dtype=float)
        if a.ndim != 2 or a.shape[1] not in (2, 3) or a.shape[0] < 2:
            raise ValueError(f"polyline {g} must have shape (V, 3) or (V, 2) with V >= 2, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"polyline {g} contains NaN or inf")
        if a.shape[1] == 2:
            a = np.column_stack([a, np.zeros(len(a))])
        out.append(a)
    return out


def corner_triangles(polylines) -> Corners:
    """Corner triangles of every grain (see :class:`Corners`)."""
    polys = _as_polylines(polylines)
    tris, grains, idx = [], [], []
    for g, p in enumerate(polys):
        k = len(p) - 2
        if k <= 0:
            continue
        tris.append(np.stack([p[:-2], p[1:-1], p[2:]], axis=1))
        grains.append(np.full(k, g))
        idx.append(np.arange(k))
    if not tris:
        e = np.zeros(0, dtype=int)
        return Corners(e, e, np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0))
    tri = np.concatenate(tris)
    u = tri[:, 0] - tri[:, 1]
    v = tri[:, 2] - tri[:, 1]
    nu = np.linalg.norm(u, axis=1, keepdims=True)
    nv = np.linalg.norm(v, axis=1, keepdims=True)
    if np.any(nu == 0) or np.any(nv == 0):
        raise ValueError("polylines must not have repeated consecutive vertices")
    b = u / nu + v / nv
    nb = np.linalg.norm(b, axis=1, keepdims=True)
    bis = np.divide(b, nb, out=np.zeros_like(b), where=nb > 0)
    hyp = np.linalg.norm(tri[:, 2] - tri[:, 0], axis=1)
    return Corners(np.concatenate(grains), np.concatenate(idx), tri, bis, hyp)


def _unit(a):
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return np.divide(a, n, out=np.zeros_like(a), where=n > 1e-300)


def triangles_intersect(A: np.ndarray, B: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """Whether closed triangles intersect, pairwise (separating-axis test).

    Two convex sets are disjoint iff some axis separates their projections.
    For triangles it suffices to try both normals, the nine cross products of
    their edges and, for the coplanar case, the six in-plane edge normals.
    Degenerate (zero) axes never separate, so coplanar, collinear and
    touching configurations are handled without special cases; touching
    (within ``rel_tol`` times the triangles' size) counts as intersecting.

    Args:
        A, B: arrays of shape ``(P, 3, 3)`` (P triangle pairs, 3 vertices, xyz).
        rel_tol: separation tolerance relative to the triangles' extent.

    Returns:
        bool array of shape ``(P,)``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape != B.shape or A.ndim != 3 or A.shape[1:] != (3, 3):
        raise ValueError(f"A and B must both have shape (P, 3, 3), got {A.shape} and {B.shape}")
    if len(A) == 0:
        return np.zeros(0, dtype=bool)
    ea = np.roll(A, -1, axis=1) - A  # (P, 3, 3) edges
    eb = np.roll(B, -1, axis=1) - B
    na = np.cross(ea[:, 0], ea[:, 1])
    nb = np.cross(eb[:, 0], eb[:, 1])
    cross = np.cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(len(A), 9, 3)
    in_a = np.cross(na[:, None, :], ea)
    in_b = np.cross(nb[:, None, :], eb)
    axes = _unit(np.concatenate([na[:, None], nb[:, None], cross, in_a, in_b], axis=1))  # (P, 17, 3)
    pa = np.einsum("pkx,pvx->pkv", axes, A)
    pb = np.einsum("pkx,pvx->pkv", axes, B)
    scale = np.maximum(np.abs(A).max(axis=(1, 2)), np.abs(B).max(axis=(1, 2)))
    scale = np.maximum(scale, np.linalg.norm(ea, axis=2).max(axis=1))
    tol = (rel_tol * np.maximum(scale, 1e-300))[:, None]
    separated = (pa.max(axis=2) < pb.min(axis=2) - tol) | (pb.max(axis=2) < pa.min(axis=2) - tol)
    return ~separated.any(axis=1)


def _segment_distances(p0, p1, q0, q1) -> np.ndarray:
    """Distances between segments p0-p1 and q0-q1, pairwise ((P, 3) arrays; Ericson's clamped
    closest points, degenerate segments allowed)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("px,px->p", d1, d1)
    e = np.einsum("px,px->p", d2, d2)
    f = np.einsum("px,px->p", d2, r)
    c = np.einsum("px,px->p", d1, r)
    b = np.einsum("px,px->p", d1, d2)
    den = a * e - b * b
    tiny = 1e-300
    s = np.where(den > 1e-12 * np.maximum(a * e, tiny), np.clip((b * f - c * e) / np.maximum(den, tiny), 0, 1), 0.0)
    t = np.where(e > tiny, (b * s + f) / np.maximum(e, tiny), 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t
    s = np.where(t < 0, np.where(a > tiny, np.clip(-c / np.maximum(a, tiny), 0, 1), 0.0), s)
    s = np.where(t > 1, np.where(a > tiny, np.clip((b - c) / np.maximum(a, tiny), 0, 1), 0.0), s)
    t = np.clip(t, 0, 1)
    return np.linalg.norm(p0 + d1 * s[:, None] - (q0 + d2 * t[:, None]), axis=1)


def _vertex_face_distances(V: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(P, 3): distance from each vertex of ``V`` (P, 3, 3) to the plane of triangle ``T`` (P, 3, 3)
    where its projection falls inside ``T``, else inf (the edges cover the rest)."""
    e0, e1 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    n = _unit(np.cross(e0, e1))
    w = V - T[:, None, 0]
    h = np.einsum("pvx,px->pv", w, n)
    q = w - h[..., None] * n[:, None]
    d00, d01, d11 = (np.einsum("px,px->p", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    q0, q1 = np.einsum("pvx,px->pv", q, e0), np.einsum("pvx,px->pv", q, e1)
    den = (d00 * d11 - d01 * d01)[:, None]
    ok = den > 0
    u = np.divide(d11[:, None] * q0 - d01[:, None] * q1, den, out=np.full_like(q0, -1.0), where=ok)
    v = np.divide(d00[:, None] * q1 - d01[:, None] * q0, den, out=np.full_like(q0, -1.0), where=ok)
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)
    return np.where(inside, np.abs(h), np.inf)


def triangle_distances(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Euclidean distances between closed triangles, pairwise (0 where they intersect).

    Two disjoint triangles' closest points lie on an edge of each, or are a vertex of one and
    its projection inside the other: the least of the 9 edge-edge and 6 vertex-face distances.

    Args:
        A, B: arrays of shape ``(P, 3, 3)``.

    Returns:
        float array of shape ``(P,)`` (m).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    hit = triangles_intersect(A, B)
    out = np.zeros(len(A))
    m = ~hit
    if m.any():
        a, b = A[m], B[m]
        ia, ib = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        ia, ib = ia.ravel(), ib.ravel()
        ee = _segment_distances(a[:, ia].reshape(-1, 3), a[:, (ia + 1) % 3].reshape(-1, 3),
                                b[:, ib].reshape(-1, 3), b[:, (ib + 1) % 3].reshape(-1, 3)).reshape(-1, 9)
        vf = np.concatenate([_vertex_face_distances(a, b), _vertex_face_distances(b, a)], axis=1)
        out[m] = np.minimum(ee.min(axis=1), vf.min(axis=1))
    return out


@dataclass(frozen=True)
class Entanglement:
    """Result of :func:`count_entanglements`.

    Attributes:
        per_corner: one int array per grain, of length ``V_i - 2``: the number
            of external corners entangled with each of its corners.
        per_grain: (G,) int array: number of distinct other grains entangled
            with each grain.
        E_c: mean of ``per_corner`` over all corners (0 when there are none).
        E_g: mean of ``per_grain`` over all grains, corner-less grains
            included (they count 0).
        pairs: list of ``(grain_a, corner_a, grain_b, corner_b)`` with
            ``grain_a < grain_b``, sorted.
    """

    per_corner: list
    per_grain: np.ndarray
    E_c: float
    E_g: float
    pairs: list = field(default_factory=list)


def candidate_corner_pairs(c: Corners) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Corner pairs (i < j) of different grains that criteria (iii) and (ii) judge.

    Returns ``(i, j, near, facing)``: flattened corner indices of every pair of different
    grains within half the largest hypotenuse, whether the pair passes (iii) (closer than half
    the smaller hypotenuse), and whether it passes (iii) and (ii) (bisectors facing).
    """
    e = np.zeros(0, dtype=int)
    if len(c.grain) < 2:
        return e, e, e.astype(bool), e.astype(bool)
    # Criterion (iii) bounds the distance by half the largest hypotenuse, so a
    # k-d tree over corner points yields every candidate.
    cand = cKDTree(c.point).query_pairs(0.5 * float(c.hypotenuse.max()), output_type="ndarray").reshape(-1, 2)
    i, j = cand[:, 0], cand[:, 1]
    other = c.grain[i] != c.grain[j]
    i, j = i[other], j[other]
    dist = np.linalg.norm(c.point[i] - c.point[j], axis=1)
    near = dist < 0.5 * np.minimum(c.hypotenuse[i], c.hypotenuse[j])  # (iii)
    facing = near & (np.einsum("px,px->p", c.bisector[i], c.bisector[j]) < 0)  # (ii)
    return i, j, near, facing


def entangled_corner_pairs(c: Corners, tolerance: float = 0.0) -> np.ndarray:
    """Indices ``(P, 2)`` into the flattened corners of all entangled pairs (i < j); triangles
    closer than ``tolerance`` (m) count as intersecting."""
    i, j, _, facing = candidate_corner_pairs(c)
    i, j = i[facing], j[facing]
    if tolerance > 0:
        hit = triangle_distances(c.tri[i], c.tri[j]) <= tolerance  # (i), within the tolerance
    else:
        hit = triangles_intersect(c.tri[i], c.tri[j])  # (i)
    out = np.column_stack([i[hit], j[hit]])
    return out[np.lexsort((out[:, 1], out[:, 0]))] if len(out) else out


def count_entanglements(polylines, tolerance: float = 0.0) -> Entanglement:
    """Count entangled corners and grains in a cluster (paper Fig. 1H, I).

    Args:
        polylines: sequence of world-frame vertex arrays (metres), one
            ``(V_i, 3)`` (or planar ``(V_i, 2)``) array per grain; the grain
            has ``V_i - 2`` corners.
        tolerance: criterion (i) holds for triangles closer than this (m); 0:
            they must intersect (the strict reading; see the module docstring).

    Returns:
        :class:`Entanglement`.  Corners of the same grain never count.
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative distance (m), got {tolerance!r}")
    polys = _as_polylines(polylines)
    n = len(polys)
    c = corner_triangles(polys)
    pairs = entangled_corner_pairs(c, float(tolerance))
    K = len(c.grain)
    counts = np.bincount(pairs.ravel(), minlength=K) if K else np.zeros(0, dtype=int)
    per_corner = []
    start = 0
    for p in polys:
        k = max(len(p) - 2, 0)
        per_corner.append(counts[start:start + k].astype(int))
        start += k
    if len(pairs):
        gp = np.unique(np.sort(c.grain[pairs], axis=1), axis=0)
        per_grain = np.bincount(gp.ravel(), minlength=n).astype(int)
    else:
        per_grain = np.zeros(n, dtype=int)
    E_c = float(counts.mean()) if K else 0.0
    E_g = float(per_grain.mean()) if n else 0.0
    plist = []
    for a, b in pairs:
        ga, gb = int(c.grain[a]), int(c.grain[b])
        ca, cb = int(c.index[a]), int(c.index[b])
        if ga > gb:
            ga, ca, gb, cb = gb, cb, ga, ca
        plist.append((ga, ca, gb, cb))
    plist.sort()
    return Entanglement(per_corner, per_grain, E_c, E_g, plist)
