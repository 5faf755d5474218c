"""The contact potential kernel (`contact_terms`) and the feasible-step bound against references.

A contact set mixes constraints inside the barrier, beyond it, with and without friction, and
constraints that the iterate's motion carries from beyond the barrier into it. The compiled
kernel takes a short path for frictionless constraints clearly past the barrier's end and counts
identical constraints (twins) once with their multiplicity; these tests check that the potential
equals an independent numpy evaluation, that the residual and band are its derivatives, that the
constraints it skips contribute exactly nothing, that twins give what the separate constraints
give, and that the step bound keeps every gap positive.
"""
from __future__ import annotations

import numpy as np
import pytest

from sim_core import _kernels as K
from sim_core._kernels_detect import twin_constraints
from sim_core.contact import contact_terms, max_feasible_step, tangent_basis

N_NODES = 8
RADIUS = 1e-3
GHAT = 1e-4
MU = 0.3
EPS = 1e-6


def _frames(rng: np.random.Generator) -> np.ndarray:
    R = np.empty((N_NODES, 3, 3))
    for i in range(N_NODES):
        K.so3_exp(rng.normal(size=3), R[i])
    return R


def _contact_set(rng: np.random.Generator, k: int = 60) -> dict[str, np.ndarray]:
    """k constraints: gaps from inside the barrier to four times past it, a third frictionless,
    a few with a barrier origin below zero (a detected penetration)."""
    elem = rng.integers(0, N_NODES - 1, size=k).astype(np.int64)
    s = rng.uniform(0.0, 1.0, size=k)
    s[:4] = (0.0, 1.0, 0.5, 0.25)
    n = rng.normal(size=(k, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    axis = rng.normal(size=(k, 3))
    t1, t2 = tangent_basis(n, axis)
    gap0 = rng.uniform(0.05 * GHAT, 4.0 * GHAT, size=k)
    off = np.where(rng.uniform(size=k) < 0.1, -0.3 * GHAT, 0.0)
    lag = np.where(rng.uniform(size=k) < 0.33, 0.0, rng.uniform(0.01, 2.0, size=k))
    kap = 2.0 * lag / GHAT
    return {"elem": elem, "s": s, "n": n, "t1": np.ascontiguousarray(t1), "t2": np.ascontiguousarray(t2),
            "gap0": gap0, "off": off, "lag": lag, "kap": kap}


def _call(c: dict, R: np.ndarray, dxw: np.ndarray, dthw: np.ndarray, assemble: bool = True, kappa: float = 50.0,
          ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    resid, band = np.zeros(6 * N_NODES), np.zeros((6 * N_NODES, 12))
    force = np.full((c["elem"].size, 3), np.nan)
    twin = c.get("twin", np.full(c["elem"].size, -1, np.int64))
    phi = contact_terms(c["elem"], c["s"], c["n"], c["t1"], c["t2"], c["gap0"], c["off"], c["lag"], c["kap"], twin,
                        RADIUS, MU, kappa, GHAT, EPS, R, dxw, dthw, resid, band, assemble, force)
    return phi, resid, band, force


def _reference_potential(c: dict, dxw: np.ndarray, dthw: np.ndarray, kappa: float = 50.0) -> float:
    """The potential of the kernel's docstring, in numpy: barrier on the linearised gap, smoothed
    Coulomb friction on the surface point's tangential slip."""
    i, j, s = c["elem"], c["elem"] + 1, c["s"][:, None]
    rot = (1.0 - s) * dthw[i] + s * dthw[j]
    dp = (1.0 - s) * dxw[i] + s * dxw[j] - RADIUS * np.cross(rot, c["n"])
    g = c["gap0"] + np.einsum("ka,ka->k", c["n"], dp) - c["off"]
    assert np.all(g > 0.0)
    gh = GHAT - c["off"]
    inside = g < gh
    d = g - gh
    b = np.where(inside, -d * d * np.log(np.where(inside, g / gh, 1.0)), 0.0)
    kc = np.maximum(kappa, c["kap"])
    u = np.stack([np.einsum("ka,ka->k", c["t1"], dp), np.einsum("ka,ka->k", c["t2"], dp)], axis=1)
    y = np.linalg.norm(u, axis=1)
    f0 = np.where(y >= EPS, y, y * y / EPS - y ** 3 / (3 * EPS * EPS) + EPS / 3.0)
    return float(np.sum(kc * b) + np.sum(MU * c["lag"] * f0))


def _motion(rng: np.random.Generator, scale: float) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=(N_NODES, 3)) * scale, rng.normal(size=(N_NODES, 3)) * 1e-3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_potential_equals_the_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = _motion(rng, 2e-6)
    phi, _, _, force = _call(c, R, dxw, dthw)
    ref = _reference_potential(c, dxw, dthw)
    assert ref > 0.0
    assert phi == pytest.approx(ref, rel=1e-11)
    assert np.all(np.isfinite(force))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_residual_is_the_derivative_of_the_potential(seed: int) -> None:
    """Central differences along each node translation (the motion carries some constraints from
    beyond the barrier into it, so both paths of the kernel are exercised)."""
    rng = np.random.default_rng(seed)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = _motion(rng, 3e-5)
    _, resid, _, _ = _call(c, R, dxw, dthw)
    h = 1e-10
    for i in range(N_NODES):
        for a in range(3):
            xp, xm = dxw.copy(), dxw.copy()
            xp[i, a] += h
            xm[i, a] -= h
            fd = (_call(c, R, xp, dthw)[0] - _call(c, R, xm, dthw)[0]) / (2 * h)
            assert resid[6 * i + a] == pytest.approx(fd, rel=1e-5, abs=1e-6 * np.abs(resid).max())


def _dense(band: np.ndarray) -> np.ndarray:
    """The symmetric matrix of a lower band (band[r, t] = A[r, r - t])."""
    N = band.shape[0]
    A = np.zeros((N, N))
    for r in range(N):
        for t in range(min(band.shape[1], r + 1)):
            A[r, r - t] = A[r - t, r] = band[r, t]
    return A


@pytest.mark.parametrize("seed", [0, 3])
def test_the_band_is_the_derivative_of_the_residual(seed: int) -> None:
    """The translation block of the Hessian against central differences of the residual's
    translation rows (the gap and slip are linear in the translations, so the Hessian there is
    exact), over constraints with and without friction, inside the barrier and moved into it."""
    rng = np.random.default_rng(seed)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = _motion(rng, 3e-5)
    _, resid, band, _ = _call(c, R, dxw, dthw)
    H = _dense(band)
    tr = [6 * i + a for i in range(N_NODES) for a in range(3)]
    h = 1e-11
    fd = np.empty((len(tr), len(tr)))
    for col, q in enumerate(tr):
        xp, xm = dxw.copy(), dxw.copy()
        xp[q // 6, q % 6] += h
        xm[q // 6, q % 6] -= h
        fd[:, col] = (_call(c, R, xp, dthw)[1][tr] - _call(c, R, xm, dthw)[1][tr]) / (2 * h)
    np.testing.assert_allclose(H[np.ix_(tr, tr)], fd, rtol=1e-4, atol=1e-6 * np.abs(fd).max())


def test_constraints_past_the_barrier_without_friction_add_nothing() -> None:
    """Removing the frictionless constraints beyond the barrier leaves the potential, residual
    and band bit for bit as they were; their forces are zero."""
    rng = np.random.default_rng(5)
    c, R = _contact_set(rng, 80), _frames(rng)
    dxw, dthw = _motion(rng, 1e-6)
    phi, resid, band, force = _call(c, R, dxw, dthw)
    far = (c["lag"] == 0.0) & (c["gap0"] - c["off"] > 1.5 * (GHAT - c["off"]))
    assert 10 < far.sum() < far.size
    kept = {key: np.ascontiguousarray(v[~far]) for key, v in c.items()}
    phi_k, resid_k, band_k, _ = _call(kept, R, dxw, dthw)
    assert phi == phi_k
    assert np.array_equal(resid, resid_k)
    assert np.array_equal(band, band_k)
    assert np.all(force[far] == 0.0)


def test_the_residual_only_call_matches_the_assembling_one() -> None:
    rng = np.random.default_rng(7)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = _motion(rng, 2e-5)
    phi1, resid1, band1, force1 = _call(c, R, dxw, dthw, assemble=True)
    phi0, resid0, band0, force0 = _call(c, R, dxw, dthw, assemble=False)
    assert phi0 == phi1
    assert np.array_equal(resid0, resid1) and np.array_equal(force0, force1)
    assert not band0.any() and band1.any()


def test_an_infeasible_iterate_gives_an_infinite_potential() -> None:
    rng = np.random.default_rng(9)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = np.zeros((N_NODES, 3)), np.zeros((N_NODES, 3))
    far = int(np.argmax(c["gap0"] * (c["lag"] == 0.0)))  # a frictionless constraint past the barrier
    dxw[c["elem"][far]] = -c["n"][far] * 10.0 * GHAT
    dxw[c["elem"][far] + 1] = -c["n"][far] * 10.0 * GHAT
    assert _call(c, R, dxw, dthw)[0] == np.inf


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_feasible_step_keeps_every_gap_positive(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c, R = _contact_set(rng), _frames(rng)
    dxw, dthw = _motion(rng, 1e-6)
    dq = rng.normal(size=6 * N_NODES) * 1e-3
    alpha = max_feasible_step(c["elem"], c["s"], c["n"], c["gap0"], c["off"], RADIUS, dxw, dthw, dq)
    i, j, s = c["elem"], c["elem"] + 1, c["s"]
    rot = (1.0 - s)[:, None] * dthw[i] + s[:, None] * dthw[j]
    dp = (1.0 - s)[:, None] * dxw[i] + s[:, None] * dxw[j] - RADIUS * np.cross(rot, c["n"])
    g = c["gap0"] + np.einsum("ka,ka->k", c["n"], dp) - c["off"]
    dx = dq.reshape(N_NODES, 6)[:, :3]
    dg = np.einsum("ka,ka->k", c["n"], (1.0 - s)[:, None] * dx[i] + s[:, None] * dx[j])
    closing = dg < 0.0
    assert closing.any() and 0.0 < alpha < 1.0
    assert alpha == pytest.approx(min(1.0, float(np.min(0.9 * g[closing] / -dg[closing]))), rel=1e-12)
    assert np.all(g + alpha * dg > 0.0)


def _with_twins(c: dict, rng: np.random.Generator, m: int = 4) -> tuple[dict, np.ndarray]:
    """The set with a copy of some constraints appended (on sub-capsule boundaries, where
    `twin_constraints` looks), and which originals the copies repeat."""
    c = dict(c)
    c["s"] = np.round(c["s"] * m) / m  # every parameter on a sub-capsule boundary
    pick = rng.choice(c["elem"].size, size=c["elem"].size // 3, replace=False)
    pick[:3] = (0, 1, 2)
    out = {key: np.ascontiguousarray(np.concatenate([v, v[pick]])) for key, v in c.items()}
    # a near-twin: one bit of its gap differs, so it stays a constraint of its own
    out["gap0"][-1] = np.nextafter(out["gap0"][-1], 1.0)
    return out, pick


def test_twin_constraints_finds_exactly_the_identical_constraints() -> None:
    rng = np.random.default_rng(11)
    c, pick = _with_twins(_contact_set(rng), rng)
    k0 = c["elem"].size - pick.size
    twin = twin_constraints(c["elem"], c["s"], c["n"], c["t1"], c["gap0"], c["off"], c["lag"], c["kap"], 4)
    expected = np.full(c["elem"].size, -1, np.int64)
    for copy, orig in enumerate(pick[:-1]):
        expected[k0 + copy] = orig
        expected[orig] -= 1
    assert np.array_equal(twin, expected)
    # off a sub-capsule boundary no constraint is a twin, even when identical
    c["s"] = np.full_like(c["s"], 0.3)
    assert np.all(twin_constraints(c["elem"], c["s"], c["n"], c["t1"], c["gap0"], c["off"], c["lag"], c["kap"],
                                   4) == -1)


@pytest.mark.parametrize("seed", [0, 1])
def test_twins_count_as_the_separate_constraints(seed: int) -> None:
    """A set with duplicated constraints: evaluated with the twins found, the potential,
    residual, band and every constraint's forces equal those of the same set with each
    constraint on its own (to rounding: w x instead of x + x)."""
    rng = np.random.default_rng(seed)
    c, _ = _with_twins(_contact_set(rng), rng)
    R = _frames(rng)
    dxw, dthw = _motion(rng, 2e-6)
    phi1, resid1, band1, force1 = _call(c, R, dxw, dthw)
    assert np.isfinite(phi1) and np.all(force1[:, 0] >= 0.0) and np.any(force1[:, 0] > 0.0)
    c["twin"] = twin_constraints(c["elem"], c["s"], c["n"], c["t1"], c["gap0"], c["off"], c["lag"], c["kap"], 4)
    assert (c["twin"] >= 0).sum() > 10
    phi2, resid2, band2, force2 = _call(c, R, dxw, dthw)
    assert phi2 == pytest.approx(phi1, rel=1e-13)
    np.testing.assert_allclose(resid2, resid1, rtol=0, atol=1e-13 * np.abs(resid1).max())
    np.testing.assert_allclose(band2, band1, rtol=0, atol=1e-13 * np.abs(band1).max())
    assert np.array_equal(force2, force1)
