"""The beam element's assembly paths against each other and against the energy they derive from.

`assemble_beam` mode 0 (the line search's: gradient only, on scalars) and mode 1 (gradient and
tangent, through the Jacobian blocks, the tangent added straight into the band) must give the
same gradient, the gradient must be the derivative of the energy, and the band of mode 1 must be
the lower triangle of `element_terms`' 12x12 tangent.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sim_core import CatheterParams, Simulation
from sim_core import _kernels as K


def _configuration(kind: str, n: int = 12, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Node positions (n,3) and frames (n,3,3): near rest, strongly bent and twisted, or with
    relative rotations close to pi between neighbours."""
    rng = np.random.default_rng(seed)
    p = np.zeros((n, 3))
    R = np.empty((n, 3, 3))
    scale = {"rest": 1e-9, "bent": 0.4, "near_pi": 3.0}[kind]
    acc = np.eye(3)
    for i in range(n):
        E = np.empty((3, 3))
        K.so3_exp(rng.normal(size=3) * scale if i else np.zeros(3), E)
        acc = acc @ E
        R[i] = acc
        p[i] = (p[i - 1] + 0.002 * R[i - 1][:, 0] + rng.normal(size=3) * 1e-4) if i else 0.0
    return p, R


def _model() -> object:
    return Simulation(CatheterParams(length=0.022, n_nodes=12), gravity=(0.0, 0.0, 0.0)).model


def _assemble(m: object, p: np.ndarray, R: np.ndarray, mode: int) -> tuple[float, np.ndarray, np.ndarray]:
    n = p.shape[0]
    grad, band = np.zeros(6 * n), np.zeros((6 * n, 12))
    nm, mm = np.zeros((n - 1, 3)), np.zeros((n - 1, 3))
    e = K.assemble_beam(p, R, m.l0, m.Cg, m.Ck, m.gam0, m.kap0, grad, band, nm, mm, mode)
    return e, grad, band


@pytest.mark.parametrize("kind", ["rest", "bent", "near_pi"])
def test_the_gradient_only_assembly_equals_the_full_one(kind: str) -> None:
    m = _model()
    p, R = _configuration(kind)
    e0, g0, _ = _assemble(m, p, R, 0)
    e1, g1, _ = _assemble(m, p, R, 1)
    assert e0 == pytest.approx(e1, rel=1e-13, abs=1e-300)
    np.testing.assert_allclose(g0, g1, rtol=0.0, atol=1e-12 * max(np.abs(g1).max(), 1e-300))


@pytest.mark.parametrize("kind", ["bent", "near_pi"])
def test_the_gradient_is_the_derivative_of_the_energy(kind: str) -> None:
    """Central differences of the energy along each DOF (translation, or rotation R exp(h e_a))."""
    m = _model()
    p, R = _configuration(kind)
    _, g, _ = _assemble(m, p, R, 0)
    n = p.shape[0]
    rng = np.random.default_rng(11)
    for r in rng.choice(6 * n, size=24, replace=False):
        i, a = divmod(int(r), 6)
        h = 1e-7 if a < 3 else 1e-6
        vals = []
        for sgn in (1.0, -1.0):
            pp, RR = p.copy(), R.copy()
            dx = np.zeros(6 * n)
            dx[r] = sgn * h
            K.update_configuration(pp, RR, dx, 0)
            vals.append(_assemble(m, pp, RR, 0)[0])
        fd = (vals[0] - vals[1]) / (2 * h)
        assert fd == pytest.approx(g[r], rel=1e-5, abs=1e-7 * np.abs(g).max())


@pytest.mark.parametrize("kind", ["rest", "bent", "near_pi"])
def test_the_band_tangent_is_the_lower_triangle_of_the_element_tangents(kind: str) -> None:
    m = _model()
    p, R = _configuration(kind)
    _, _, band = _assemble(m, p, R, 1)
    n = p.shape[0]
    ref = np.zeros_like(band)
    for e in range(n - 1):
        He, g = np.empty((12, 12)), np.empty(12)
        K.element_terms(p[e], R[e], p[e + 1], R[e + 1], m.l0, m.Cg, m.Ck, m.gam0[e], m.kap0[e], g, He,
                        np.empty(3), np.empty(3), True, *K._scratch())
        for a in range(12):
            for b in range(a + 1):
                ref[6 * e + a, a - b] += He[a, b]
    np.testing.assert_array_equal(band, ref)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 1e-3, 9.9e-3, 1.01e-2, 0.3, 2.0, 3.1])
def test_rotation_increments_are_the_logs_of_the_relative_rotations(angle: float) -> None:
    """`rotation_increments` (an unnormalised quaternion, the series of atan below t = 0.01)
    equals `so3_log` of R0^T R to rounding, on both sides of the series' threshold and near pi;
    the world increment is R0 times the body one."""
    rng = np.random.default_rng(int(angle * 1e6) % 1000)
    n = 40
    R0 = np.empty((n, 3, 3))
    R = np.empty((n, 3, 3))
    E = np.empty((3, 3))
    want = np.empty((n, 3))
    for i in range(n):
        K.so3_exp(rng.normal(size=3) * 2.0, R0[i])
        axis = rng.normal(size=3)
        want[i] = angle * axis / np.linalg.norm(axis)
        K.so3_exp(want[i], E)
        R[i] = R0[i] @ E
    body, world = np.empty((n, 3)), np.empty((n, 3))
    K.rotation_increments(R0, R, body, world)
    ref = np.empty((n, 3))
    for i in range(n):
        K.so3_log(np.ascontiguousarray(R0[i].T @ R[i]), ref[i])
    # R0^T R carries the frames' rounding (~1e-16 absolute), which both logs see differently
    np.testing.assert_allclose(body, ref, rtol=4e-15, atol=5e-16)
    np.testing.assert_allclose(body, want, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(world, np.einsum("nij,nj->ni", R0, body), rtol=1e-14, atol=1e-16)


def test_the_generated_element_tangent_is_current() -> None:
    """sim_core/_kernels_tangent.py is what tools/gen_beam_tangent.py writes from the kernels it
    traces (edit those or the generator, then run it); the band test above checks its numbers."""
    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_beam_tangent", root / "tools" / "gen_beam_tangent.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert (root / "sim_core" / "_kernels_tangent.py").read_text(encoding="utf-8") == gen.source()
