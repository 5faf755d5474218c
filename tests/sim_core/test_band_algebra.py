"""The banded kernels of the Newton loop against dense numpy linear algebra."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sim_core import _kernels as K


def random_spd_band(n_rows: int, bw: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A random symmetric positive definite band matrix: (lower band storage, dense)."""
    rng = np.random.default_rng(seed)
    dense = np.zeros((n_rows, n_rows))
    for k in range(bw + 1):
        v = rng.normal(size=n_rows - k)
        dense += np.diag(v, -k) + (np.diag(v, k) if k else 0.0)
    dense += np.eye(n_rows) * (np.abs(dense).sum(axis=1).max() + 1.0)  # diagonally dominant
    band = np.zeros((n_rows, bw + 1))
    for i in range(n_rows):
        for k in range(min(bw, i) + 1):
            band[i, k] = dense[i, i - k]
    return band, dense


def random_block_tridiagonal(n_rows: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`random_spd_band` with the beam's structure: node i (6 rows) couples to nodes i-1..i+1 only
    (the entries beyond the neighbouring node's block are zero, in band and dense form)."""
    band, dense = random_spd_band(n_rows, K.BW, seed)
    for i in range(n_rows):
        for k in range(min(K.BW, i) + 1):  # k <= i: a negative column would wrap around
            if (i - k) // 6 < i // 6 - 1:
                band[i, k] = 0.0
                dense[i, i - k] = dense[i - k, i] = 0.0
    return band, dense


@pytest.mark.parametrize("start", [0, 6])
def test_band_cholesky_and_solve_match_dense(start: int) -> None:
    band, dense = random_spd_band(120, K.BW, seed=3 + start)
    b = np.random.default_rng(1).normal(size=120)
    chol = band.copy()
    assert K.band_cholesky(chol, start)
    L = np.linalg.cholesky(dense[start:, start:])
    for i in range(start, 120):
        for k in range(min(K.BW, i - start) + 1):
            assert chol[i, k] == pytest.approx(L[i - start, i - start - k], rel=1e-12, abs=1e-12)
    x = b.copy()
    K.band_solve(chol, start, x)
    np.testing.assert_allclose(x[start:], np.linalg.solve(dense[start:, start:], b[start:]), rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(x[:start], b[:start])  # rows before start untouched


def test_band_cholesky_rejects_an_indefinite_matrix() -> None:
    band, _ = random_spd_band(60, K.BW, seed=5)
    band[30, 0] = -1.0
    assert not K.band_cholesky(band.copy(), 0)


def test_band_matvec_matches_dense() -> None:
    band, dense = random_spd_band(90, K.BW, seed=7)
    x = np.random.default_rng(2).normal(size=90)
    out = np.empty(90)
    K.band_matvec(band, x, out)
    np.testing.assert_allclose(out, dense @ x, rtol=1e-13, atol=1e-12)


def test_block_tridiagonal_factor_and_solve_equal_the_general_ones() -> None:
    """With block=6 the kernels skip the entries beyond the neighbouring node's block, which are
    zero in a block-tridiagonal matrix and in its factor: the same numbers, bit for bit."""
    band, _ = random_block_tridiagonal(120, seed=9)
    general, blocked = band.copy(), band.copy()
    assert K.band_cholesky(general, 6) and K.band_cholesky(blocked, 6, 6)
    np.testing.assert_array_equal(general, blocked)
    b = np.random.default_rng(4).normal(size=120)
    x1, x2 = b.copy(), b.copy()
    K.band_solve(general, 6, x1)
    K.band_solve(blocked, 6, x2, 6)
    np.testing.assert_array_equal(x1, x2)


def test_node_block_factor_and_solve_equal_the_band_ones_bit_for_bit() -> None:
    """`node_cholesky` / `node_solve` (the Newton loop's kernels, 6x6 node blocks) give the numbers
    of `band_cholesky` / `band_solve` with block=6, bit for bit, and match dense numpy."""
    band, dense = random_block_tridiagonal(120, seed=11)
    by_band, by_node = band.copy(), band.copy()
    assert K.band_cholesky(by_band, 6, 6) and K.node_cholesky(by_node, 1, by_node)
    np.testing.assert_array_equal(by_band, by_node)  # rows of node 0 untouched by both
    out = np.zeros_like(band)  # out of place: the same factor, the source left as it was
    source = band.copy()
    assert K.node_cholesky(source, 1, out)
    np.testing.assert_array_equal(out[12:], by_node[12:])
    for a in range(6):  # node 1: its diagonal block (band[6 + a, k <= a]), not its coupling to node 0
        np.testing.assert_array_equal(out[6 + a, :a + 1], by_node[6 + a, :a + 1])
    np.testing.assert_array_equal(source, band)
    b = np.random.default_rng(6).normal(size=120)
    x1, x2 = b.copy(), b.copy()
    K.band_solve(by_band, 6, x1, 6)
    K.node_solve(by_node, 1, x2)
    np.testing.assert_array_equal(x1, x2)
    np.testing.assert_array_equal(x2[:6], b[:6])
    np.testing.assert_allclose(x2[6:], np.linalg.solve(dense[6:, 6:], b[6:]), rtol=1e-12, atol=1e-14)


def test_the_generated_node_kernels_are_current() -> None:
    """sim_core/_kernels_node.py is exactly what tools/gen_node_kernels.py writes (edit the generator,
    then run it: the file is not edited by hand)."""
    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_node_kernels", root / "tools" / "gen_node_kernels.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert (root / "sim_core" / "_kernels_node.py").read_text(encoding="utf-8") == gen.source()


def test_node_cholesky_and_solve_on_the_start_node_alone() -> None:
    """One node past start_node (no coupling block read): the factor and solve of its 6x6 block."""
    band, dense = random_block_tridiagonal(12, seed=13)
    L = band.copy()
    assert K.node_cholesky(L, 1, L)
    x = np.arange(12.0)
    K.node_solve(L, 1, x)
    np.testing.assert_array_equal(x[:6], np.arange(6.0))
    np.testing.assert_allclose(x[6:], np.linalg.solve(dense[6:, 6:], np.arange(6.0, 12.0)), rtol=1e-12)


def test_node_cholesky_rejects_an_indefinite_matrix() -> None:
    band, _ = random_block_tridiagonal(60, seed=12)
    band[40, 0] = -1.0
    assert not K.node_cholesky(band.copy(), 1, band.copy())


def test_node_matvec_equals_band_matvec_to_rounding() -> None:
    # node_matvec sums each node's six rows side by side (another order than band_matvec's)
    band, dense = random_block_tridiagonal(120, seed=13)
    x = np.random.default_rng(8).normal(size=120)
    by_band, by_node = np.empty(120), np.empty(120)
    K.band_matvec(band, x, by_band)
    K.node_matvec(band, x, by_node)
    scale = np.abs(band).max() * np.abs(x).max()
    np.testing.assert_allclose(by_node, by_band, rtol=0.0, atol=1e-14 * scale)
    np.testing.assert_allclose(by_node, dense @ x, rtol=1e-13, atol=1e-12)


def test_node_block_product_is_a_row_block_of_node_matvec() -> None:
    band, _ = random_block_tridiagonal(36, seed=5)
    x = np.random.default_rng(2).normal(size=36)
    full = np.empty(36)
    K.node_matvec(band, x, full)
    for i in (0, 2, 5):
        np.testing.assert_array_equal(np.array(K._node_block_product(band, x, i, 6)), full[6 * i:6 * i + 6])
