import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tangle_gym.geometry import (
    STEEL,
    GrainSpec,
    count_entanglements,
    grain_diameter,
    grain_vertices,
    packing_fraction,
    pile_height,
    smallest_enclosing_circle,
    triangles_intersect,
)

L = 0.01


def canonical(v):
    """Vertices up to rigid motion: sorted set of pairwise distances."""
    d = np.linalg.norm(v[:, None] - v[None], axis=2)
    return np.round(np.sort(d[np.triu_indices(len(v), 1)]) / L, 9)


@pytest.mark.parametrize(
    "n, bbox, diam",
    [(0, (1, 0), 1), (1, (1, 1), np.sqrt(2)), (2, (1, 1), np.sqrt(2)), (3, (1, 2), np.sqrt(5)), (4, (1, 2), np.sqrt(5))],
)
def test_paper_types_bbox_and_diameter(n, bbox, diam):
    v = grain_vertices(n, L)
    assert v.shape == (n + 2, 2)
    ext = np.sort(v.max(0) - v.min(0)) / L
    np.testing.assert_allclose(ext, sorted(bbox), atol=1e-12)
    assert grain_diameter(n, L) == pytest.approx(diam * L, rel=1e-12)
    assert grain_diameter(n, L, thickness=0.001) == pytest.approx(diam * L + 0.001, rel=1e-12)
    seg = np.linalg.norm(np.diff(v, axis=0), axis=1)
    np.testing.assert_allclose(seg, L)


def test_paper_shapes_up_to_rigid_motion():
    u, hook, s = [[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 0], [1, 0], [1, 1], [0, 1], [0, 2]], None
    s = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 2], [1, 2]]
    expected = {0: [[0, 0], [1, 0]], 1: [[0, 0], [1, 0], [1, 1]], 2: u, 3: hook, 4: s}
    for n, pts in expected.items():
        np.testing.assert_allclose(canonical(grain_vertices(n, L)), canonical(np.array(pts, float) * L))
    # the U is not the Z, the S-meander is not the spiral
    z = np.array([[0, 0], [1, 0], [1, 1], [2, 1]], float) * L
    assert not np.allclose(canonical(grain_vertices(2, L)), canonical(z))


def _segments_touch(a0, a1, b0, b1):
    lo_a, hi_a = np.minimum(a0, a1), np.maximum(a0, a1)
    lo_b, hi_b = np.minimum(b0, b1), np.maximum(b0, b1)
    return np.all(lo_a <= hi_b + 1e-12) and np.all(lo_b <= hi_a + 1e-12)


@pytest.mark.parametrize("n", range(0, 9))
def test_rules_hold_up_to_8(n):
    v = grain_vertices(n, L)
    d = np.diff(v, axis=0)
    # perpendicular consecutive segments, equal lengths
    assert np.allclose(np.einsum("ij,ij->i", d[:-1], d[1:]), 0)
    # no contact between non-adjacent segments (no enclosed shapes)
    for i in range(len(d)):
        for j in range(i + 2, len(d)):
            assert not _segments_touch(v[i], v[i + 1], v[j], v[j + 1]), (n, i, j)
    # vertices distinct
    assert len(np.unique(np.round(v / L).astype(int), axis=0)) == len(v)


def test_bbox_minimal_choice():
    """Rule 4: each step's bounding box is no larger than the alternative valid one."""
    v = grain_vertices(6, 1.0)
    for k in range(2, len(v)):
        prev = v[:k]
        d = prev[-1] - prev[-2]
        alt = prev[-1] - np.array([-d[1], d[0]]) if np.allclose(v[k] - prev[-1], [-d[1], d[0]]) else prev[-1] + np.array([-d[1], d[0]])
        area = lambda p: np.prod(p.max(0) - p.min(0))  # noqa: E731
        chosen = area(np.vstack([prev, v[k]]))
        touches = any(_segments_touch(prev[-1], alt, prev[i], prev[i + 1]) for i in range(len(prev) - 2))
        if not touches:
            assert chosen <= area(np.vstack([prev, alt])) + 1e-12


@pytest.mark.parametrize("bad", [-1, 65, 2.5, "4", None, True])
def test_unknown_grain_type_rejected(bad):
    with pytest.raises(ValueError):
        grain_vertices(bad, L)
    with pytest.raises(ValueError):
        GrainSpec(bad)


def test_bad_lengths_rejected():
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError):
            grain_vertices(2, bad)
    with pytest.raises(ValueError):
        grain_diameter(2, L, thickness=-1)
    with pytest.raises(ValueError):
        GrainSpec(2, material="gold")
    with pytest.raises(ValueError):
        GrainSpec(2, thickness=0.02)


def test_welzl_against_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(20):
        p = rng.normal(size=(rng.integers(1, 30), 2))
        c, r = smallest_enclosing_circle(p)
        assert np.all(np.linalg.norm(p - c, axis=1) <= r + 1e-9)
        # brute force over pairs and triples
        best = np.inf
        n = len(p)
        cands = [(p[i], 0.0) for i in range(n)]
        for i in range(n):
            for j in range(i + 1, n):
                cands.append(((p[i] + p[j]) / 2, np.linalg.norm(p[i] - p[j]) / 2))
        for cc, rr in cands:
            if np.all(np.linalg.norm(p - cc, axis=1) <= rr + 1e-9):
                best = min(best, rr)
        assert r <= best + 1e-9


def test_spec_mass_and_volume():
    s = GrainSpec(4, segment_length=0.01, thickness=0.0015, material=STEEL)
    vol = 5 * np.pi * 0.00075**2 * 0.01
    assert s.volume == pytest.approx(vol)
    assert s.mass == pytest.approx(vol * 7500)
    assert GrainSpec(4, material="wood").mass < GrainSpec(4, material="acrylic").mass < s.mass
    sq = GrainSpec(1, cross_section="square")
    assert sq.volume == pytest.approx(2 * 0.0015**2 * 0.01)


# ---------------------------------------------------------------- entanglement
def L_grain(corner, a, b):
    """An L (one corner) with its corner at `corner` and arms along a and b (length L)."""
    corner = np.asarray(corner, float)
    return np.array([corner + L * np.asarray(a, float), corner, corner + L * np.asarray(b, float)])


def interlocked_pair():
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])  # bisector (+1,+1,0)/sqrt2
    # second L rotated 180 degrees about z, corner slightly inside, tilted out of plane
    g2 = L_grain([0.002, 0.002, 0.0], [-1, 0, 0.2], [0, -1, -0.2])
    return [g1, g2]


def test_interlocked_Ls_entangled():
    e = count_entanglements(interlocked_pair())
    assert e.pairs == [(0, 0, 1, 0)]
    assert [list(x) for x in e.per_corner] == [[1], [1]]
    assert list(e.per_grain) == [1, 1]
    assert e.E_c == 1.0 and e.E_g == 1.0


def test_facing_away_not_entangled():
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    g2 = L_grain([0.002, 0.002, 0.0], [1, 0, 0.2], [0, 1, -0.2])  # same orientation: bisectors parallel
    assert count_entanglements([g1, g2]).pairs == []


def test_too_far_not_entangled():
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    hyp = np.sqrt(2) * L
    # corners farther apart than half the hypotenuse but the triangles still overlap
    off = 0.55 * hyp / np.sqrt(2)
    g2 = L_grain([off, off, 0.0], [-1, 0, 0.0], [0, -1, 0.0])
    assert count_entanglements([g1, g2]).pairs == []
    off = 0.45 * hyp / np.sqrt(2)
    g2 = L_grain([off, off, 0.0], [-1, 0, 0.0], [0, -1, 0.0])
    assert count_entanglements([g1, g2]).pairs == [(0, 0, 1, 0)]


def test_parallel_planes_not_entangled():
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    g2 = L_grain([0.002, 0.002, 0.001], [-1, 0, 0], [0, -1, 0])  # 1 mm above, parallel plane
    e = count_entanglements([g1, g2])
    assert e.pairs == []


def test_stacked_grains_entangle_within_a_thickness_tolerance():
    """Two facing Ls lying on each other (centre lines 1.5 mm apart, one grain thickness): the
    strict criterion (i) never holds for parallel planes; within a tolerance of 1.5 mm it does,
    at 1.0 mm it does not."""
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    g2 = L_grain([0.002, 0.002, 0.0015], [-1, 0, 0], [0, -1, 0])
    assert count_entanglements([g1, g2]).pairs == []
    assert count_entanglements([g1, g2], tolerance=0.0015).pairs == [(0, 0, 1, 0)]
    assert count_entanglements([g1, g2], tolerance=0.001).pairs == []
    # intersecting pairs stay entangled at any tolerance; facing away stays apart
    assert count_entanglements(interlocked_pair(), tolerance=0.0015).pairs == [(0, 0, 1, 0)]
    g3 = L_grain([0.002, 0.002, 0.0015], [1, 0, 0], [0, 1, 0])
    assert count_entanglements([g1, g3], tolerance=0.0015).pairs == []
    for bad in (-1e-3, float("nan")):
        with pytest.raises(ValueError, match="tolerance"):
            count_entanglements([g1, g2], tolerance=bad)


def test_triangle_distances_match_a_constrained_minimisation():
    from scipy.optimize import minimize

    from tangle_gym.geometry import triangle_distances

    rng = np.random.default_rng(3)

    def qp(A, B):  # min |a - b| over points of both triangles (barycentric coordinates)
        def pt(T, u, v):
            return T[0] + u * (T[1] - T[0]) + v * (T[2] - T[0])

        def f(x):
            return np.sum((pt(A, x[0], x[1]) - pt(B, x[2], x[3])) ** 2)

        cons = [{"type": "ineq", "fun": lambda x: 1 - x[0] - x[1]}, {"type": "ineq", "fun": lambda x: 1 - x[2] - x[3]}]
        return min(np.sqrt(max(minimize(f, x0, bounds=[(0, 1)] * 4, constraints=cons, method="SLSQP",
                                        options={"ftol": 1e-14, "maxiter": 500}).fun, 0.0))
                   for x0 in rng.random((6, 4)) * 0.5)

    A, B = [], []
    for k in range(40):
        a = rng.normal(size=(3, 3))
        b = rng.normal(size=(3, 3)) + rng.normal(size=3) * (0.3, 1.0, 3.0)[k % 3]
        if k % 4 == 0:  # parallel planes: the closest points are a vertex and a face
            b = a + [0.2, -0.1, 0.0] + rng.normal(size=(3, 3)) * 0.2
            b[:, 2] = a[:, 2] + 0.4
        A.append(a)
        B.append(b)
    d = triangle_distances(np.array(A), np.array(B))
    assert d == pytest.approx([qp(a, b) for a, b in zip(A, B)], abs=1e-5)
    assert (d == 0).sum() >= 3 and (d > 0.1).sum() >= 10  # both kinds of pairs were drawn
    flat = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]])
    assert triangle_distances(flat, flat + [0.1, 0.1, 0.0015])[0] == pytest.approx(0.0015)


def test_coplanar_overlapping_triangles_entangled():
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    g2 = L_grain([0.003, 0.003, 0.0], [-1, 0, 0], [0, -1, 0])
    assert count_entanglements([g1, g2]).pairs == [(0, 0, 1, 0)]


def test_corner_touching_triangle_edge():
    # triangles touch exactly: corner of g2 on the hypotenuse of g1
    g1 = L_grain([0, 0, 0], [1, 0, 0], [0, 1, 0])
    A = np.array([g1])
    g2_on = L_grain([L / 2, L / 2, 0.0], [1, 0, 0.0], [0, 1, 0.0])  # corner on g1's hypotenuse, pointing out
    assert triangles_intersect(A, np.array([g2_on]))[0]
    g2_off = L_grain([L / 2 + 1e-5, L / 2 + 1e-5, 0.0], [1, 0, 0.0], [0, 1, 0.0])
    assert not triangles_intersect(A, np.array([g2_off]))[0]
    # a corner touching the edge, facing in and close enough: entangled (touching counts)
    g3 = L_grain([L / 2, -0.0, 0.0], [-1, 0, 1], [1, 0, 1])  # vertical V whose corner sits on g1's x-edge
    e = count_entanglements([g1, g3])
    assert triangles_intersect(A, g3[None])[0]
    assert len(e.pairs) in (0, 1)  # bisector test decides; the triangle test must not crash


def test_triangle_intersection_cases():
    t = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    pierce = np.array([[0.2, 0.2, -1], [0.2, 0.2, 1], [0.3, 0.25, 1]], float)
    miss = pierce + [2, 0, 0]
    colinear_degenerate = np.array([[0.1, 0.1, 0], [0.2, 0.2, 0], [0.3, 0.3, 0]], float)
    far_degenerate = colinear_degenerate + [5, 5, 0]
    A = np.stack([t, t, t, t])
    B = np.stack([pierce, miss, colinear_degenerate, far_degenerate])
    assert triangles_intersect(A, B).tolist() == [True, False, True, False]
    assert triangles_intersect(B, A).tolist() == [True, False, True, False]


def test_same_grain_never_counts_and_bars_zero():
    g = np.array(grain_vertices(4, L))
    g3 = np.column_stack([g, np.zeros(len(g))])
    bar = np.array([[0, 0, 0], [L, 0, 0]], float)
    e = count_entanglements([g3, bar, bar + 0.001])
    assert e.pairs == [] and list(e.per_grain) == [0, 0, 0]
    assert [len(x) for x in e.per_corner] == [4, 0, 0]
    e = count_entanglements(interlocked_pair() + [bar])
    assert e.E_g == pytest.approx(2 / 3)


def test_bad_polylines_rejected():
    with pytest.raises(ValueError):
        count_entanglements([np.zeros((3, 4))])
    with pytest.raises(ValueError):
        count_entanglements([np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 1]])])


def random_cluster(rng, n=60, box=0.03):
    polys = []
    for _ in range(n):
        k = int(rng.integers(0, 5))
        v = grain_vertices(k, L)
        v3 = np.column_stack([v - v.mean(0), np.zeros(len(v))])
        R = Rotation.random(random_state=rng).as_matrix()
        polys.append(v3 @ R.T + rng.uniform(0, box, 3))
    return polys


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_invariances_and_symmetry(seed):
    rng = np.random.default_rng(seed)
    polys = random_cluster(rng)
    e = count_entanglements(polys)
    # counts sum to twice the pairs; symmetric pair list; per_grain consistent
    assert sum(int(x.sum()) for x in e.per_corner) == 2 * len(e.pairs)
    assert all(a < b for a, _, b, _ in e.pairs)
    # rigid motion
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(size=3)
    e2 = count_entanglements([p @ R.T + t for p in polys])
    assert e2.pairs == e.pairs
    # re-ordering grains
    perm = rng.permutation(len(polys))
    e3 = count_entanglements([polys[i] for i in perm])
    inv = np.argsort(perm)
    remapped = sorted(
        tuple(x) if inv[x[0]] < inv[x[2]] else (x[2], x[3], x[0], x[1])
        for x in [(int(perm[a]), ca, int(perm[b]), cb) for a, ca, b, cb in e3.pairs]
    )
    assert sorted((a, ca, b, cb) if a < b else (b, cb, a, ca) for a, ca, b, cb in remapped) == e.pairs
    np.testing.assert_array_equal(e3.per_grain[inv], e.per_grain)


def test_random_cluster_has_entanglements():
    """Guards against a criterion that never fires: a dense random cluster entangles."""
    e = count_entanglements(random_cluster(np.random.default_rng(0), n=300, box=0.03))
    assert len(e.pairs) > 10 and e.E_g > 0


def test_packing_helpers():
    assert pile_height([0.01, 0.03]) == pytest.approx(0.04)
    assert pile_height([0.01, 0.03], masses=[1, 0]) == pytest.approx(0.02)
    pf = packing_fraction(1e-6, 0.05, 0.01)
    assert pf == pytest.approx(1e-6 / (np.pi * 0.025**2 * 0.01))
    with pytest.raises(ValueError):
        packing_fraction(1e-6, 0.0, 0.01)
    with pytest.raises(ValueError):
        pile_height([])
