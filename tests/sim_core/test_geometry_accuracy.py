"""Proximity queries against brute force: exact distances, signs, normals, capsules.

Reference distances are the exact minimum over every triangle (O(n·m)); reference signs are the
generalised winding number of the closed (capped) surface. One central tolerance: 0.02 mm.
"""
from __future__ import annotations

import numpy as np
import pytest
from test_geometry_helpers import (
    GENERATED,
    brute_force_unsigned,
    capped_triangles,
    surface_samples,
    vessel,
    winding_number,
)

TOL = 0.02e-3  # m
BAND = 3.0e-3  # m


def _band_points(tri: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Points scattered within +-3.2 mm of random surface points, along the face normal plus jitter."""
    rng = np.random.default_rng(seed)
    x, nrm = surface_samples(tri, n, rng)
    jitter = rng.normal(scale=0.3e-3, size=(n, 3))
    return x + nrm * rng.uniform(-3.2e-3, 3.2e-3, (n, 1)) + jitter


def _away_from_openings(v, p: np.ndarray, margin: float = 4e-3) -> np.ndarray:
    """Mask of points that are not near an opening disc (where "inside" is a matter of convention)."""
    ok = np.ones(len(p), bool)
    for op in v.metadata.openings():
        rel = p - op.centre
        axial = rel @ op.normal
        radial = np.linalg.norm(rel - np.outer(axial, op.normal), axis=1)
        ok &= ~((axial > -margin) & (radial < op.radius + margin))
    return ok


@pytest.mark.parametrize("name", GENERATED + ("phantom",))
def test_distance_exact_in_band(name: str) -> None:
    """|signed distance| equals the brute-force distance to every triangle within 3 mm of the wall."""
    v = vessel(name)
    tri = np.ascontiguousarray(v.vertices[v.faces])
    p = _band_points(tri, 3000, seed=1)
    q = v.query_points(p)
    ref = brute_force_unsigned(p, tri)
    band = ref <= BAND
    assert band.sum() > 2000
    err = np.abs(np.abs(q.signed_distance) - ref)[band]
    assert err.max() <= TOL, f"{name}: max error {err.max() * 1e3:.4f} mm"
    # The closest point is a wall point at exactly that distance.
    assert np.allclose(np.linalg.norm(p - q.closest, axis=1)[band], ref[band], atol=TOL)


@pytest.mark.parametrize("name", GENERATED)
def test_sign_matches_winding_number(name: str) -> None:
    """Positive exactly where the capped lumen's winding number is 1, in the lumen and in the wall."""
    v = vessel(name)
    closed = capped_triangles(v)
    p = _band_points(v.surface.tri, 3000, seed=2)
    p = p[_away_from_openings(v, p)]
    w = winding_number(p, closed)
    q = v.query_points(p)
    decided = np.abs(q.signed_distance) > 1e-7
    inside = w > 0.5
    assert np.all(np.abs(w - np.round(w)) < 1e-3)  # the capped reference surface is closed
    assert np.array_equal((q.signed_distance > 0)[decided], inside[decided])
    assert inside.sum() > 500 and (~inside).sum() > 500


@pytest.mark.parametrize("name", ("curved", "carotid_bifurcation", "aortic_arch_III"))
def test_whole_lumen_is_positive(name: str) -> None:
    """Points on the centrelines (well inside the lumen, including far from the wall) are positive."""
    v = vessel(name)
    for b in v.metadata.branches:
        q = v.query_points(b.points)
        assert np.all(q.signed_distance > 0.5 * b.radii.min()), b.name


def test_phantom_sign_matches_winding_number() -> None:
    """External phantom: sign against the winding number of its own (consistently wound) surface.

    The phantom's walls overlap near its branches (winding number 2 there) and a few of its
    surfaces cross; where the winding number is a clean 0 (free) or 1 (wall material), at least
    99 % of the signs agree and the lumen near the inlet agrees everywhere.
    """
    v = vessel("phantom")
    tri = np.ascontiguousarray(v.vertices[v.faces])
    p = _band_points(tri, 3000, seed=3)
    w = winding_number(p, tri)
    clean = (np.abs(w - np.round(w)) < 0.05) & (w < 1.5)
    q = v.query_points(p)
    agree = (q.signed_distance < 0) == (w > 0.5)
    assert clean.sum() > 2500
    assert agree[clean].mean() >= 0.99
    near_inlet = clean & (np.linalg.norm(p - v.insertion_point, axis=1) < 60e-3)
    assert agree[near_inlet & (np.abs(q.signed_distance) > 0.05e-3)].mean() >= 0.99


def test_phantom_inlet_axis_is_lumen() -> None:
    """Along the phantom's insertion axis the first 40 mm are in the lumen (the aorta then curves
    away from the straight axis): positive, and more than 10 mm from the wall at the inlet."""
    v = vessel("phantom")
    s = np.linspace(1e-3, 40e-3, 40)
    q = v.query_points(v.insertion_point + s[:, None] * v.insertion_direction)
    assert np.all(q.signed_distance > 2e-3)
    assert q.signed_distance[0] > 10e-3


@pytest.mark.parametrize("name", ("curved", "aortic_arch_I", "phantom"))
def test_normal_is_gradient_into_lumen(name: str) -> None:
    """The normal is the gradient of the signed distance: p + e n moves e further from the wall."""
    v = vessel(name)
    p = _band_points(v.surface.tri, 2000, seed=4)
    q = v.query_points(p)
    sel = (np.abs(q.signed_distance) > 0.2e-3) & (np.abs(q.signed_distance) < 2.5e-3)
    e = 0.05e-3
    q2 = v.query_points(p[sel] + e * q.normal[sel])
    gain = q2.signed_distance - q.signed_distance[sel]
    # 1-Lipschitz everywhere; exactly e except where the step crosses a ridge between facets.
    assert np.all(gain <= e + 1e-12)
    assert np.mean(np.abs(gain - e) < 1e-3 * e) > 0.95
    # closest = p - sd * n
    assert np.allclose(q.closest[sel], p[sel] - q.signed_distance[sel, None] * q.normal[sel], atol=1e-9)


def _dense_capsule_reference(v, a: np.ndarray, b: np.ndarray, r: float, n: int = 401) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    sd = v.query_points(pts.reshape(-1, 3)).signed_distance.reshape(len(a), n)
    return sd.min(axis=1) - r


@pytest.mark.parametrize("length", (0.5e-3, 2e-3, 4e-3))
@pytest.mark.parametrize("name", ("curved", "tortuous_vein", "carotid_bifurcation", "aortic_arch_I"))
def test_capsules_match_dense_sampling(name: str, length: float) -> None:
    """Catheter-like segments (0.5–4 mm, radius 1 mm, random directions) near the wall, away from
    the openings: clearance within 0.02 mm of the minimum over 401 exact samples, and the
    reported t reproduces it."""
    v = vessel(name)
    rng = np.random.default_rng(5)
    x, _ = surface_samples(v.surface.tri, 600, rng)
    q = v.query_points(x)  # wall points; move them inwards (or slightly out) along the normal
    a = x + q.normal * rng.uniform(-0.3e-3, 2.5e-3, (len(x), 1))
    d = rng.normal(size=a.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    b = a + length * d
    c = v.query_capsules(a, b, 1e-3)
    ref = _dense_capsule_reference(v, a, b, 1e-3)
    # Near an opening the signed distance jumps by convention (free space beyond the opening plane).
    relevant = (ref < 1.5e-3) & _away_from_openings(v, a, 6e-3) & _away_from_openings(v, b, 6e-3)
    err = (c.clearance - ref)[relevant]
    assert err.max() <= TOL, f"{name}: capsule clearance off by {err.max() * 1e3:.4f} mm"
    assert err.min() >= -1e-5  # the dense reference is itself an upper bound of the minimum
    at_t = v.query_points(a + c.t[:, None] * (b - a)).signed_distance - 1e-3
    assert np.allclose(at_t, c.clearance, atol=1e-12)
    assert np.all((c.t >= 0) & (c.t <= 1))


def test_catheter_behind_inlet_is_free() -> None:
    """The start pose: a 200 mm catheter on the insertion axis behind the inlet touches nothing."""
    v = vessel("curved")
    s = np.linspace(-200e-3, 0.0, 101)
    nodes = v.insertion_point + s[:, None] * v.insertion_direction
    c = v.query_capsules(nodes[:-1], nodes[1:], 1e-3)
    assert np.all(c.clearance > 1.5e-3)


def test_transformed_vessel_queries_are_posed() -> None:
    """Querying X p on the posed vessel equals querying p on the original, with rotated normals."""
    v = vessel("curved")
    ang = np.radians(30.0)
    X = np.eye(4)
    X[:3, :3] = [[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]]
    X[:3, 3] = [0.01, -0.02, 0.03]
    w = v.transformed(X)
    p = _band_points(v.surface.tri, 500, seed=6)
    q0 = v.query_points(p)
    q1 = w.query_points(p @ X[:3, :3].T + X[:3, 3])
    assert np.allclose(q0.signed_distance, q1.signed_distance, atol=1e-12)
    assert np.allclose(q0.normal @ X[:3, :3].T, q1.normal, atol=1e-9)
    assert np.allclose(q0.closest @ X[:3, :3].T + X[:3, 3], q1.closest, atol=1e-12)
    assert np.allclose(w.insertion_point, X[:3, 3])
    assert np.allclose(w.insertion_direction, X[:3, :3] @ v.insertion_direction)
    assert np.allclose(w.vertices, v.vertices @ X[:3, :3].T + X[:3, 3])


def test_chained_capsules_equal_one_by_one() -> None:
    """Reusing the previous segment's end sample changes nothing: a chain queried at once equals
    its segments queried one at a time."""
    v = vessel("curved")
    c = v.metadata.branches[0]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c.points, axis=0), axis=1))])
    si = np.linspace(0.0, 0.15, 76)
    nodes = np.stack([np.interp(si, s, c.points[:, k]) for k in range(3)], axis=1) + [0.0, 0.0, 1.5e-3]
    chain = v.query_capsules(nodes[:-1], nodes[1:], 1e-3)
    for i in range(0, len(nodes) - 1, 7):
        one = v.query_capsules(nodes[i:i + 1], nodes[i + 1:i + 2], 1e-3)
        assert one.clearance[0] == pytest.approx(chain.clearance[i], abs=1e-12)
    assert chain.clearance.min() < 0.6e-3  # the chain runs 0.5 mm from the wall, radius 1 mm


def test_point_capsule_is_a_point_query() -> None:
    """A zero-length capsule (the detection's rows at sub-capsule boundaries) answers exactly as a
    point query less its radius, mixed in a batch with real capsules."""
    v = vessel("curved")
    rng = np.random.default_rng(11)
    x, _ = surface_samples(v.surface.tri, 200, rng)
    q = v.query_points(x)
    p = x + q.normal * rng.uniform(0.2e-3, 2.5e-3, (len(x), 1))
    b = p.copy()
    b[::2] += 1e-3 * rng.normal(size=(100, 3))  # every other row a real capsule
    c = v.query_capsules(p, b, 1e-3)
    pts = v.query_points(p[1::2])
    np.testing.assert_array_equal(c.clearance[1::2], pts.signed_distance - 1e-3)
    np.testing.assert_array_equal(c.point[1::2], pts.closest)
    np.testing.assert_array_equal(c.normal[1::2], pts.normal)
    assert np.all(c.t[1::2] == 0.0)


def test_capsule_start_samples_are_the_point_rows() -> None:
    """`query_capsules(start=)` reports each capsule's sample at its start point: within the band it
    is bit for bit what the point capsule (a, a) gives, for a chain (whose starts are the previous
    segments' end samples) and for capsules queried one at a time alike."""
    from sim_core.vessel import PointQuery

    v = vessel("curved")
    c = v.metadata.branches[0]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c.points, axis=0), axis=1))])
    si = np.linspace(0.0, 0.15, 301)
    nodes = np.stack([np.interp(si, s, c.points[:, k]) for k in range(3)], axis=1)
    nodes[:, 2] += np.linspace(0.0, 1.6e-3, len(si))  # from the centreline towards the wall
    a, b = nodes[:-1], nodes[1:]
    start = PointQuery.empty(len(a))
    chain = v.query_capsules(a, b, 1e-3, start=start)
    points = v.query_capsules(a, a, 1e-3)
    near = points.clearance < 1e-3
    assert near.sum() > 100 and (~near).sum() > 0  # the chain runs in and out of the band
    np.testing.assert_array_equal(start.signed_distance[near] - 1e-3, points.clearance[near])
    np.testing.assert_array_equal(start.closest[near], points.point[near])
    np.testing.assert_array_equal(start.normal[near], points.normal[near])
    # the queried clearances are unchanged by asking for the starts
    np.testing.assert_array_equal(chain.clearance, v.query_capsules(a, b, 1e-3).clearance)
    for i in range(0, len(a), 37):  # a capsule alone samples its start itself: the same bits
        one = PointQuery.empty(1)
        v.query_capsules(a[i:i + 1], b[i:i + 1], 1e-3, start=one)
        if near[i]:
            assert one.signed_distance[0] == start.signed_distance[i]


def test_derived_boundary_points_equal_queried_ones() -> None:
    """The simulation answers a boundary-point row from its sub-capsule's start sample: the
    detection rows come out the same as with every point queried, within the band bit for bit."""
    from sim_core import Simulation
    from sim_core import _kernels_detect as DK

    sim = Simulation.from_scene(None)
    sim.set_auto_insertion(0.05)
    sim.step(1500)  # 75 mm in: the catheter lies on the wall past the first bend
    m, p = sim.subdivisions, sim.state.p
    elems = np.arange(sim.model.n - 1, dtype=np.int64)
    n = 2 * elems.size * m + 1
    a, b = np.empty((n, 3)), np.empty((n, 3))
    row_e, row_sa, row_slot = np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64)
    DK.capsule_rows(p, elems, m, a, b, row_e, row_sa, row_slot)
    derived = sim._query_rows(a, b, row_e, full=False)
    sim._capsule_starts = False
    queried = sim._query_rows(a, b, row_e, full=False)
    near = queried[0] < 1e-3
    assert near[elems.size * m:].sum() > 20  # boundary points in the band
    for x, y in zip(derived, queried):
        np.testing.assert_array_equal(x[near], y[near])
