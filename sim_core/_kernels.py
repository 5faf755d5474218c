"""Compiled numeric kernels of the beam: SO(3) maps, element strains/forces/tangents, band algebra.

All kernels are numba `njit(cache=True)` module-level functions writing into arrays they are
given (no allocation in the hot loop beyond small fixed-size temporaries). Conventions:

* Rotations are 3x3 matrices R (material -> world). A rotational DOF is a *right* (body-frame)
  perturbation, R <- R exp(hat(dtheta)).
* The local beam axis is the material e1 = x axis.
* Global DOFs are node-major, 6 per node: (dx, dy, dz) world translation, then (dth1..3) body rotation.
* Symmetric banded matrices are stored lower: band[i, k] = A[i, i - k], k = 0..BW with BW = 11
  (block-tridiagonal 6x6 blocks).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

BW = 11  # half bandwidth of the block-tridiagonal 6-DOF system

# the Newton loop's factor and solve, unrolled over 6x6 node blocks (generated: tools/gen_node_kernels.py)
from sim_core._kernels_node import node_cholesky, node_solve  # noqa: E402, F401

# ---------------------------------------------------------------------------------- SO(3)


@njit(cache=True, error_model="numpy", inline="always")
def hat(v: np.ndarray, out: np.ndarray) -> None:
    """out = [v]_x (3x3 skew matrix)."""
    out[0, 0] = 0.0
    out[0, 1] = -v[2]
    out[0, 2] = v[1]
    out[1, 0] = v[2]
    out[1, 1] = 0.0
    out[1, 2] = -v[0]
    out[2, 0] = -v[1]
    out[2, 1] = v[0]
    out[2, 2] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def so3_exp(v: np.ndarray, out: np.ndarray) -> None:
    """Rodrigues: out = exp([v]_x), exact for any angle |v| (rad)."""
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if th2 < 1e-12:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    x, y, z = v[0], v[1], v[2]
    out[0, 0] = 1.0 - b * (y * y + z * z)
    out[1, 1] = 1.0 - b * (x * x + z * z)
    out[2, 2] = 1.0 - b * (x * x + y * y)
    out[0, 1] = -a * z + b * x * y
    out[1, 0] = a * z + b * x * y
    out[0, 2] = a * y + b * x * z
    out[2, 0] = -a * y + b * x * z
    out[1, 2] = -a * x + b * y * z
    out[2, 1] = a * x + b * y * z


@njit(cache=True, error_model="numpy", inline="always")
def _quat_of(R):
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method), as a tuple."""
    return _quat_of9(R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2])


@njit(cache=True, error_model="numpy", inline="always")
def _quat_of9(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """`_quat_of` of the matrix given by its nine entries (row-major)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    nrm = math.sqrt(w * w + x * x + y * y + z * z)
    return x / nrm, y / nrm, z / nrm, w / nrm


@njit(cache=True, error_model="numpy", inline="always")
def _mtm_entries(A, B):
    """The nine entries (row-major) of A^T B (3x3), summed as `mtm3` sums them."""
    return (A[0, 0] * B[0, 0] + A[1, 0] * B[1, 0] + A[2, 0] * B[2, 0],
            A[0, 0] * B[0, 1] + A[1, 0] * B[1, 1] + A[2, 0] * B[2, 1],
            A[0, 0] * B[0, 2] + A[1, 0] * B[1, 2] + A[2, 0] * B[2, 2],
            A[0, 1] * B[0, 0] + A[1, 1] * B[1, 0] + A[2, 1] * B[2, 0],
            A[0, 1] * B[0, 1] + A[1, 1] * B[1, 1] + A[2, 1] * B[2, 1],
            A[0, 1] * B[0, 2] + A[1, 1] * B[1, 2] + A[2, 1] * B[2, 2],
            A[0, 2] * B[0, 0] + A[1, 2] * B[1, 0] + A[2, 2] * B[2, 0],
            A[0, 2] * B[0, 1] + A[1, 2] * B[1, 1] + A[2, 2] * B[2, 1],
            A[0, 2] * B[0, 2] + A[1, 2] * B[1, 2] + A[2, 2] * B[2, 2])


@njit(cache=True, error_model="numpy")
def mat_to_quat(R: np.ndarray, q: np.ndarray) -> None:
    """Rotation matrix -> unit quaternion q = (x, y, z, w) with w >= 0."""
    q[0], q[1], q[2], q[3] = _quat_of(R)


@njit(cache=True, error_model="numpy")
def quat_to_mat(q: np.ndarray, R: np.ndarray) -> None:
    """Unit quaternion (x, y, z, w) -> rotation matrix (normalises q first)."""
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    x, y, z, w = q[0] / n, q[1] / n, q[2] / n, q[3] / n
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - z * w)
    R[0, 2] = 2.0 * (x * z + y * w)
    R[1, 0] = 2.0 * (x * y + z * w)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - x * w)
    R[2, 0] = 2.0 * (x * z - y * w)
    R[2, 1] = 2.0 * (y * z + x * w)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True, error_model="numpy", inline="always")
def _quat_log(x, y, z, w):
    """log of a unit quaternion with w >= 0: (f, s2, s, th) with log = f (x, y, z), s2 = s^2,
    s = |(x, y, z)| = sin th and th = atan2(s, w) = |log| / 2 (so cos th = w)."""
    s2 = x * x + y * y + z * z
    s = math.sqrt(s2)
    th = math.atan2(s, w)
    if s < 1e-9:
        f = 2.0 / w * (1.0 - s2 / (3.0 * w * w))
    else:
        f = 2.0 * th / s
    return f, s2, s, th


@njit(cache=True, error_model="numpy", inline="always")
def so3_log(R: np.ndarray, out: np.ndarray) -> None:
    """out = log(R) as a rotation vector (rad), |out| <= pi; robust near 0 and pi via the quaternion."""
    x, y, z, w = _quat_of(R)
    f = _quat_log(x, y, z, w)[0]
    out[0] = f * x
    out[1] = f * y
    out[2] = f * z


@njit(cache=True, error_model="numpy", inline="always")
def so3_jr(v: np.ndarray, out: np.ndarray) -> None:
    """Right Jacobian of SO(3): exp(v + d) ~ exp(v) exp(Jr(v) d);
    Jr = I - (1 - cos t)/t^2 [v]x + (t - sin t)/t^3 [v]x^2, [v]x^2 = v v^T - t^2 I."""
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if th2 < 1e-8:
        a = 0.5 - th2 / 24.0
        b = 1.0 / 6.0 - th2 / 120.0
    else:
        th = math.sqrt(th2)
        a = (1.0 - math.cos(th)) / th2
        b = (th - math.sin(th)) / (th2 * th)
    _i_hat_hat2(v, th2, -a, b, out)


@njit(cache=True, error_model="numpy", inline="always")
def so3_jr_inv(v: np.ndarray, out: np.ndarray) -> None:
    """Inverse right Jacobian: log(exp(v) exp(d)) ~ v + Jr^-1(v) d (valid for |v| < 2 pi);
    Jr^-1 = I + [v]x / 2 + (1/t^2 - (1 + cos t)/(2 t sin t)) [v]x^2."""
    th2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if th2 < 1e-6:
        c = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        c = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    _i_hat_hat2(v, th2, 0.5, c, out)


@njit(cache=True, error_model="numpy", inline="always")
def _i_hat_hat2(v, th2, a, b, out):
    """out = I + a [v]x + b (v v^T - th2 I)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = b * v[r] * v[c]
        out[r, r] += 1.0 - b * th2
    out[0, 1] -= a * v[2]
    out[1, 0] += a * v[2]
    out[0, 2] += a * v[1]
    out[2, 0] -= a * v[1]
    out[1, 2] -= a * v[0]
    out[2, 1] += a * v[0]


@njit(cache=True, error_model="numpy", inline="always")
def mm3(A, B, out):
    """out = A B (3x3); out must not alias A or B."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]


@njit(cache=True, error_model="numpy", inline="always")
def mtm3(A, B, out):
    """out = A^T B (3x3); out must not alias A or B."""
    for r in range(3):
        for c in range(3):
            out[r, c] = A[0, r] * B[0, c] + A[1, r] * B[1, c] + A[2, r] * B[2, c]


# ------------------------------------------------------------------------- beam element


@njit(cache=True, error_model="numpy", inline="always")
def _strain_angles(Ri, Rj):
    """psi = log(Ri^T Rj) of an element and the coefficients that need a branch near zero angle:
    (psi0..2, half0..2 = psi / 2, th2 = |psi / 2|^2, ea, eb of H = exp(psi / 2), t2 = |psi|^2, c of
    Jr^-1(psi), ja, jb of Jr(psi / 2)). Through the unit quaternion (x, y, z, w), w >= 0, of Ri^T
    Rj: with th = |psi| / 2, sin th = s = |(x, y, z)| and cos th = w, so those need no further
    trigonometric call (the half-angle identities of so3_exp / so3_jr / so3_jr_inv)."""
    q = _mtm_entries(Ri, Rj)  # summed as mtm3 sums them
    x, y, z, w = _quat_of9(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8])
    f, s2, s, th = _quat_log(x, y, z, w)
    psi0, psi1, psi2 = f * x, f * y, f * z
    half0, half1, half2 = 0.5 * psi0, 0.5 * psi1, 0.5 * psi2
    th2 = half0 * half0 + half1 * half1 + half2 * half2
    # H = exp(psi / 2) = I + ea [h]x + eb [h]x^2: ea = sin th / th, eb = (1 - cos th) / th^2 = s^2 / ((1 + w) th^2)
    if th2 < 1e-12:
        ea = 1.0 - th2 / 6.0
        eb = 0.5 - th2 / 24.0
    else:
        ea = s / th
        eb = s2 / ((1.0 + w) * th2)
    # Jr^-1(psi), angle t = 2 th: 1 + cos t = 2 w^2, sin t = 2 s w
    t2 = 4.0 * th2
    if t2 < 1e-6:
        c = 1.0 / 12.0 + t2 / 720.0
    else:
        c = 1.0 / t2 - w / (4.0 * th * s)
    # Jr(psi / 2): (1 - cos th) / th^2 = eb, (th - sin th) / th^3
    if th2 < 1e-8:
        ja = 0.5 - th2 / 24.0
        jb = 1.0 / 6.0 - th2 / 120.0
    else:
        ja = eb
        jb = (th - s) / (th2 * th)
    return psi0, psi1, psi2, half0, half1, half2, th2, ea, eb, t2, c, ja, jb


@njit(cache=True, error_model="numpy", inline="always")
def element_strains(pi, Ri, pj, Rj, l0, gam, kap, Re, S, V):
    """Discrete Cosserat strains of one element and the pieces of their Jacobians w.r.t.
    (dx_i, dth_i, dx_j, dth_j) (Simo-Reissner rod, one-point quadrature):

    psi = log(Ri^T Rj), kappa = psi / l0, Re = Ri exp(psi / 2), gamma = Re^T (pj - pi) / l0 - e1;
    d psi = Jr^-1(psi) dth_j - Jr^-1(psi)^T dth_i;  d phi_e = exp(-psi/2) dth_i + Jr(psi/2) d psi / 2;
    d gamma = [Re^T (dx_j - dx_i) + [u]_x d phi_e] / l0 with u = Re^T (pj - pi).

    So d gamma = [-Re^T, Bi, Re^T, Bj] / l0 and d kappa = [0, -Jri^T, 0, Jri] / l0 with
    Bi = [u]x Ji, Bj = [u]x Jj, Ji = d phi_e / d th_i = H^T - Jrh Jri^T / 2, Jj = Jrh Jri / 2.
    Leaves in the scratch S (10,3,3): S[2] = Jri, S[5] = Ji, S[6] = Jj, S[8] = Bi, S[9] = Bj (S[1],
    S[3], S[4], S[7] are work space); V (4,3): V[0] = psi, V[2] = u.
    """
    psi, half = V[0], V[1]
    (psi[0], psi[1], psi[2], half[0], half[1], half[2], th2, ea, eb, t2, c, ja,
     jb) = _strain_angles(Ri, Rj)
    _strains_from_angles(pi, Ri, pj, l0, psi, half, th2, ea, eb, t2, c, ja, jb, gam, kap, Re, S, V[2])


@njit(cache=True, error_model="numpy", inline="always")
def _strains_from_angles(pi, Ri, pj, l0, psi, half, th2, ea, eb, t2, c, ja, jb, gam, kap, Re, S, u):
    """`element_strains` after `_strain_angles`: the branch-free rest (which
    tools/gen_beam_tangent.py also runs on symbolic arrays)."""
    H, Jri, Jrh, U, Ji, Jj = S[1], S[2], S[3], S[4], S[5], S[6]
    _i_hat_hat2(half, th2, ea, eb, H)
    mm3(Ri, H, Re)
    d0, d1, d2 = pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]
    for a in range(3):
        u[a] = Re[0, a] * d0 + Re[1, a] * d1 + Re[2, a] * d2
    gam[0] = u[0] / l0 - 1.0
    gam[1] = u[1] / l0
    gam[2] = u[2] / l0
    for a in range(3):
        kap[a] = psi[a] / l0
    _i_hat_hat2(psi, t2, 0.5, c, Jri)
    _i_hat_hat2(half, th2, -ja, jb, Jrh)
    hat(u, U)
    for r in range(3):
        for cc in range(3):
            sij = 0.0
            sjj = 0.0
            for k in range(3):
                sij += Jrh[r, k] * Jri[cc, k]
                sjj += Jrh[r, k] * Jri[k, cc]
            Ji[r, cc] = H[cc, r] - 0.5 * sij
            Jj[r, cc] = 0.5 * sjj
    mm3(U, Ji, S[8])
    mm3(U, Jj, S[9])


@njit(cache=True, error_model="numpy", inline="always")
def _resultants_and_gradient(l0, Cg, Ck, gam0, kap0, gam, kap, Re, Jri, Ji, Jj, u, g, nm, mm):
    """`element_terms` without the tangent, from the strains and Jacobian blocks: the stress
    resultants nm, mm, the gradient g (12,) and the energy (returned). Branch-free
    (tools/gen_beam_tangent.py also runs it on symbolic arrays)."""
    energy = 0.0
    for k in range(3):
        nm[k] = Cg[k] * (gam[k] - gam0[k])
        mm[k] = Ck[k] * (kap[k] - kap0[k])
        energy += 0.5 * l0 * (nm[k] * (gam[k] - gam0[k]) + mm[k] * (kap[k] - kap0[k]))
    w0 = nm[1] * u[2] - nm[2] * u[1]
    w1 = nm[2] * u[0] - nm[0] * u[2]
    w2 = nm[0] * u[1] - nm[1] * u[0]
    for a in range(3):
        f = Re[a, 0] * nm[0] + Re[a, 1] * nm[1] + Re[a, 2] * nm[2]
        g[a] = -f
        g[6 + a] = f
        g[3 + a] = (Ji[0, a] * w0 + Ji[1, a] * w1 + Ji[2, a] * w2
                    - (Jri[a, 0] * mm[0] + Jri[a, 1] * mm[1] + Jri[a, 2] * mm[2]))
        g[9 + a] = (Jj[0, a] * w0 + Jj[1, a] * w1 + Jj[2, a] * w2
                    + Jri[0, a] * mm[0] + Jri[1, a] * mm[1] + Jri[2, a] * mm[2])
    return energy


@njit(cache=True, error_model="numpy", inline="always")
def element_terms(pi, Ri, pj, Rj, l0, Cg, Ck, gam0, kap0, g, He, nm, mm, want_h, gam, kap, Re, S, V):
    """Elastic energy (J) of one element, gradient g (12,) (N, N m) and, if want_h, the tangent
    He (12x12, symmetric): the material (Gauss-Newton) part l0 (Jg^T Cg Jg + Jk^T Ck Jk) plus the
    geometric part of `_add_geometric_stiffness`.

    E_e = l0/2 [(gamma - gamma0)^T Cg (gamma - gamma0) + (kappa - kappa0)^T Ck (kappa - kappa0)];
    nm = Cg (gamma - gamma0) (axial, shear forces, N), mm = Ck (kappa - kappa0) (torsion, bending
    moments, N m), both in the mid-element material frame. With the Jacobian blocks of
    `element_strains` (Cg, Ck diagonal), g = (-Re nm, Ji^T w - Jri mm, Re nm, Jj^T w + Jri^T mm),
    w = nm x u, and the material tangent is assembled block by block (3x3 products, no zero columns).

    The 12x12 He (``want_h``) is the reference form of the tangent: `assemble_beam` adds the same
    entries straight into the band (`_band_element_tangent`, tested against this bit for bit),
    as `band_cholesky` is the reference of `node_cholesky`.
    """
    element_strains(pi, Ri, pj, Rj, l0, gam, kap, Re, S, V)
    Jri, Ji, Jj, Bi, Bj, u = S[2], S[5], S[6], S[8], S[9], V[2]
    energy = _resultants_and_gradient(l0, Cg, Ck, gam0, kap0, gam, kap, Re, Jri, Ji, Jj, u, g, nm, mm)
    if want_h:
        inv = 1.0 / l0
        for r in range(3):
            for c in range(3):
                # G = Re Cg Re^T / l0; Pi = Re Cg Bi / l0; Pj = Re Cg Bj / l0
                gv = inv * (Re[r, 0] * Cg[0] * Re[c, 0] + Re[r, 1] * Cg[1] * Re[c, 1] + Re[r, 2] * Cg[2] * Re[c, 2])
                pv = inv * (Re[r, 0] * Cg[0] * Bi[0, c] + Re[r, 1] * Cg[1] * Bi[1, c] + Re[r, 2] * Cg[2] * Bi[2, c])
                qv = inv * (Re[r, 0] * Cg[0] * Bj[0, c] + Re[r, 1] * Cg[1] * Bj[1, c] + Re[r, 2] * Cg[2] * Bj[2, c])
                He[r, c] = gv
                He[6 + r, 6 + c] = gv
                He[6 + r, c] = -gv
                He[r, 6 + c] = -gv
                He[r, 3 + c] = -pv
                He[3 + c, r] = -pv
                He[6 + r, 3 + c] = pv
                He[3 + c, 6 + r] = pv
                He[r, 9 + c] = -qv
                He[9 + c, r] = -qv
                He[6 + r, 9 + c] = qv
                He[9 + c, 6 + r] = qv
                # rotation blocks: (Bi^T Cg Bi + Jri Ck Jri^T) / l0, (Bj^T Cg Bj + Jri^T Ck Jri) / l0,
                # (tj, ti): (Bj^T Cg Bi - Jri^T Ck Jri^T) / l0
                sii = 0.0
                sjj = 0.0
                sji = 0.0
                for k in range(3):
                    sii += Bi[k, r] * Cg[k] * Bi[k, c] + Jri[r, k] * Ck[k] * Jri[c, k]
                    sjj += Bj[k, r] * Cg[k] * Bj[k, c] + Jri[k, r] * Ck[k] * Jri[k, c]
                    sji += Bj[k, r] * Cg[k] * Bi[k, c] - Jri[k, r] * Ck[k] * Jri[c, k]
                He[3 + r, 3 + c] = inv * sii
                He[9 + r, 9 + c] = inv * sjj
                He[9 + r, 3 + c] = inv * sji
                He[3 + c, 9 + r] = inv * sji
        _add_geometric_stiffness(nm, Re, Ji, Jj, u, He, S[7], S[4])
    return energy


@njit(cache=True, error_model="numpy", inline="always")
def _element_gradient_into(p, R, e, l0, Cg, Ck, gam0, kap0, grad, nm_out, mm_out):
    """`element_terms` without the tangent, on scalars: the energy (J) of element e (nodes e, e + 1),
    its gradient added into grad[6 e : 6 e + 12] and its stress resultants written to nm_out[e],
    mm_out[e].

    The rotation rows come as vector products instead of through the Jacobian blocks Ji, Jj (which
    only the tangent needs): with w = nm x u and v = Jr(psi / 2)^T w,
    Ji^T w - Jri mm = H w - Jri (v / 2 + mm) and Jj^T w + Jri^T mm = Jri^T (v / 2 + mm), since
    Ji = H^T - Jrh Jri^T / 2 and Jj = Jrh Jri / 2. The same quantities as `element_terms`, summed in
    another order (agreement to rounding, see tests/sim_core/test_beam_element.py); no scratch
    arrays, so the compiler keeps them in registers (the line search's assembly, 39 -> ~15 us).
    """
    j = e + 1
    # psi, psi / 2 and the branch coefficients of exp(psi / 2), Jr(psi / 2), Jr^-1(psi)
    px, py, pz, hx, hy, hz, th2, ea, eb, t2, c, ja, jb = _strain_angles(R[e], R[j])
    # H = exp(psi / 2) = I + ea [h]x + eb (h h^T - th2 I)
    d = 1.0 - eb * th2
    h00, h11, h22 = d + eb * hx * hx, d + eb * hy * hy, d + eb * hz * hz
    h01, h10 = eb * hx * hy - ea * hz, eb * hx * hy + ea * hz
    h02, h20 = eb * hx * hz + ea * hy, eb * hx * hz - ea * hy
    h12, h21 = eb * hy * hz - ea * hx, eb * hy * hz + ea * hx
    # Re = Ri H (row r of Ri times column c of H)
    r00 = R[e, 0, 0] * h00 + R[e, 0, 1] * h10 + R[e, 0, 2] * h20
    r01 = R[e, 0, 0] * h01 + R[e, 0, 1] * h11 + R[e, 0, 2] * h21
    r02 = R[e, 0, 0] * h02 + R[e, 0, 1] * h12 + R[e, 0, 2] * h22
    r10 = R[e, 1, 0] * h00 + R[e, 1, 1] * h10 + R[e, 1, 2] * h20
    r11 = R[e, 1, 0] * h01 + R[e, 1, 1] * h11 + R[e, 1, 2] * h21
    r12 = R[e, 1, 0] * h02 + R[e, 1, 1] * h12 + R[e, 1, 2] * h22
    r20 = R[e, 2, 0] * h00 + R[e, 2, 1] * h10 + R[e, 2, 2] * h20
    r21 = R[e, 2, 0] * h01 + R[e, 2, 1] * h11 + R[e, 2, 2] * h21
    r22 = R[e, 2, 0] * h02 + R[e, 2, 1] * h12 + R[e, 2, 2] * h22
    d0, d1, d2 = p[j, 0] - p[e, 0], p[j, 1] - p[e, 1], p[j, 2] - p[e, 2]
    u0 = r00 * d0 + r10 * d1 + r20 * d2
    u1 = r01 * d0 + r11 * d1 + r21 * d2
    u2 = r02 * d0 + r12 * d1 + r22 * d2
    g0, g1, g2 = u0 / l0 - 1.0 - gam0[e, 0], u1 / l0 - gam0[e, 1], u2 / l0 - gam0[e, 2]
    k0, k1, k2 = px / l0 - kap0[e, 0], py / l0 - kap0[e, 1], pz / l0 - kap0[e, 2]
    n0, n1, n2 = Cg[0] * g0, Cg[1] * g1, Cg[2] * g2
    m0, m1, m2 = Ck[0] * k0, Ck[1] * k1, Ck[2] * k2
    energy = 0.5 * l0 * (n0 * g0 + m0 * k0) + 0.5 * l0 * (n1 * g1 + m1 * k1) + 0.5 * l0 * (n2 * g2 + m2 * k2)
    nm_out[e, 0], nm_out[e, 1], nm_out[e, 2] = n0, n1, n2
    mm_out[e, 0], mm_out[e, 1], mm_out[e, 2] = m0, m1, m2
    # translations: -Re nm at node i, +Re nm at node j
    f0 = r00 * n0 + r01 * n1 + r02 * n2
    f1 = r10 * n0 + r11 * n1 + r12 * n2
    f2 = r20 * n0 + r21 * n1 + r22 * n2
    # w = nm x u
    w0 = n1 * u2 - n2 * u1
    w1 = n2 * u0 - n0 * u2
    w2 = n0 * u1 - n1 * u0
    # v = Jr(h)^T w = w + ja h x w + jb (h (h . w) - th2 w)
    hw = hx * w0 + hy * w1 + hz * w2
    v0 = w0 + ja * (hy * w2 - hz * w1) + jb * (hx * hw - th2 * w0)
    v1 = w1 + ja * (hz * w0 - hx * w2) + jb * (hy * hw - th2 * w1)
    v2 = w2 + ja * (hx * w1 - hy * w0) + jb * (hz * hw - th2 * w2)
    # z = v / 2 + mm; Jri z = z + psi x z / 2 + c (psi (psi . z) - t2 z), Jri^T z with - psi x z / 2
    z0, z1, z2 = 0.5 * v0 + m0, 0.5 * v1 + m1, 0.5 * v2 + m2
    pzd = px * z0 + py * z1 + pz * z2
    a0 = z0 + c * (px * pzd - t2 * z0)
    a1 = z1 + c * (py * pzd - t2 * z1)
    a2 = z2 + c * (pz * pzd - t2 * z2)
    x0, x1, x2 = 0.5 * (py * z2 - pz * z1), 0.5 * (pz * z0 - px * z2), 0.5 * (px * z1 - py * z0)
    # H w
    b0 = h00 * w0 + h01 * w1 + h02 * w2
    b1 = h10 * w0 + h11 * w1 + h12 * w2
    b2 = h20 * w0 + h21 * w1 + h22 * w2
    o = 6 * e
    grad[o] -= f0
    grad[o + 1] -= f1
    grad[o + 2] -= f2
    grad[o + 3] += b0 - (a0 + x0)
    grad[o + 4] += b1 - (a1 + x1)
    grad[o + 5] += b2 - (a2 + x2)
    grad[o + 6] += f0
    grad[o + 7] += f1
    grad[o + 8] += f2
    grad[o + 9] += a0 - x0
    grad[o + 10] += a1 - x1
    grad[o + 11] += a2 - x2
    return energy


@njit(cache=True, error_model="numpy", inline="always")
def _add_geometric_stiffness(nm, Re, Ji, Jj, u, He, G, Sm):
    """Stress (geometric) part of the tangent, from the variation of the frames under the force nm:
    K_geo = -D^T B A + A^T B D + A^T sym(B [u]x) A, with B = [nm]x, A = d phi_e / dq (3x12, rotation
    columns Ji, Jj), D = d u / dq|_translations = [-Re^T, 0, Re^T, 0]; the curvature-rate terms
    (second derivatives of log/exp, O(|psi|)) are left out. Symmetric; G, Sm are 3x3 scratch.
    Part of `element_terms`' reference tangent; `_band_element_tangent` sums the same terms."""
    # G = Re B  -> G[r, c] = sum_k Re[r, k] B[k, c]
    b0, b1, b2 = nm[0], nm[1], nm[2]
    for r in range(3):
        G[r, 0] = Re[r, 1] * b2 - Re[r, 2] * b1
        G[r, 1] = -Re[r, 0] * b2 + Re[r, 2] * b0
        G[r, 2] = Re[r, 0] * b1 - Re[r, 1] * b0
    nu = b0 * u[0] + b1 * u[1] + b2 * u[2]
    for r in range(3):
        for c in range(3):
            Sm[r, c] = 0.5 * (nm[r] * u[c] + u[r] * nm[c])
        Sm[r, r] -= nu
    for r in range(3):
        for c in range(3):
            gi = G[r, 0] * Ji[0, c] + G[r, 1] * Ji[1, c] + G[r, 2] * Ji[2, c]
            gj = G[r, 0] * Jj[0, c] + G[r, 1] * Jj[1, c] + G[r, 2] * Jj[2, c]
            # rows x_i: +G A, rows x_j: -G A (and the transposed blocks)
            He[r, 3 + c] += gi
            He[3 + c, r] += gi
            He[r, 9 + c] += gj
            He[9 + c, r] += gj
            He[6 + r, 3 + c] -= gi
            He[3 + c, 6 + r] -= gi
            He[6 + r, 9 + c] -= gj
            He[9 + c, 6 + r] -= gj
    # rotation blocks A^T sym(B [u]x) A: Ji^T Sm Ji, Ji^T Sm Jj, Jj^T Sm Jj, with G = Sm Ji
    # (G is free again: the translation-rotation blocks are done) and Sm Jj a column at a time
    for k in range(3):
        for b in range(3):
            G[k, b] = Sm[k, 0] * Ji[0, b] + Sm[k, 1] * Ji[1, b] + Sm[k, 2] * Ji[2, b]
    for a in range(3):
        for b in range(3):
            sii = Ji[0, a] * G[0, b] + Ji[1, a] * G[1, b] + Ji[2, a] * G[2, b]
            sij = G[0, a] * Jj[0, b] + G[1, a] * Jj[1, b] + G[2, a] * Jj[2, b]  # (Sm Ji)^T = Ji^T Sm
            He[3 + a, 3 + b] += sii
            He[3 + a, 9 + b] += sij
            He[9 + b, 3 + a] += sij
    for b in range(3):
        t0 = Sm[0, 0] * Jj[0, b] + Sm[0, 1] * Jj[1, b] + Sm[0, 2] * Jj[2, b]
        t1 = Sm[1, 0] * Jj[0, b] + Sm[1, 1] * Jj[1, b] + Sm[1, 2] * Jj[2, b]
        t2 = Sm[2, 0] * Jj[0, b] + Sm[2, 1] * Jj[1, b] + Sm[2, 2] * Jj[2, b]
        for a in range(3):
            He[9 + a, 9 + b] += Jj[0, a] * t0 + Jj[1, a] * t1 + Jj[2, a] * t2


@njit(cache=True, error_model="numpy", inline="always")
def _band_element_tangent(band, o, Cg, Ck, l0, nm, Re, Jri, Ji, Jj, Bi, Bj, u, G, Sm, Ti, Tj):
    """Add the tangent of `element_terms` (material plus `_add_geometric_stiffness`) of the element
    whose first DOF is ``o`` straight into the lower band: each entry on or below the diagonal
    computed once, as material + geometric in the order element_terms sums them (the same bits as
    through the full 12x12 He, without its upper triangle and copy). G, Sm, Ti, Tj: 3x3 scratch."""
    inv = 1.0 / l0
    b0, b1, b2 = nm[0], nm[1], nm[2]
    for r in range(3):  # G = Re [nm]x
        G[r, 0] = Re[r, 1] * b2 - Re[r, 2] * b1
        G[r, 1] = -Re[r, 0] * b2 + Re[r, 2] * b0
        G[r, 2] = Re[r, 0] * b1 - Re[r, 1] * b0
    nu = b0 * u[0] + b1 * u[1] + b2 * u[2]
    for r in range(3):
        for c in range(3):
            Sm[r, c] = 0.5 * (nm[r] * u[c] + u[r] * nm[c])
        Sm[r, r] -= nu
    for k in range(3):  # Ti = Sm Ji, Tj = Sm Jj
        for b in range(3):
            Ti[k, b] = Sm[k, 0] * Ji[0, b] + Sm[k, 1] * Ji[1, b] + Sm[k, 2] * Ji[2, b]
            Tj[k, b] = Sm[k, 0] * Jj[0, b] + Sm[k, 1] * Jj[1, b] + Sm[k, 2] * Jj[2, b]
    for r in range(3):
        for c in range(3):
            gv = inv * (Re[r, 0] * Cg[0] * Re[c, 0] + Re[r, 1] * Cg[1] * Re[c, 1] + Re[r, 2] * Cg[2] * Re[c, 2])
            pv = inv * (Re[r, 0] * Cg[0] * Bi[0, c] + Re[r, 1] * Cg[1] * Bi[1, c] + Re[r, 2] * Cg[2] * Bi[2, c])
            qv = inv * (Re[r, 0] * Cg[0] * Bj[0, c] + Re[r, 1] * Cg[1] * Bj[1, c] + Re[r, 2] * Cg[2] * Bj[2, c])
            gi = G[r, 0] * Ji[0, c] + G[r, 1] * Ji[1, c] + G[r, 2] * Ji[2, c]
            gj = G[r, 0] * Jj[0, c] + G[r, 1] * Jj[1, c] + G[r, 2] * Jj[2, c]
            sii = 0.0
            sjj = 0.0
            sji = 0.0
            for k in range(3):
                sii += Bi[k, r] * Cg[k] * Bi[k, c] + Jri[r, k] * Ck[k] * Jri[c, k]
                sjj += Bj[k, r] * Cg[k] * Bj[k, c] + Jri[k, r] * Ck[k] * Jri[k, c]
                sji += Bj[k, r] * Cg[k] * Bi[k, c] - Jri[k, r] * Ck[k] * Jri[c, k]
            # band[o + a, a - b] += He[a, b] for the lower entries (a, b) of each block
            band[o + 6 + r, 6 + r - c] += -gv  # (xj, xi)
            band[o + 3 + c, 3 + c - r] += -pv + gi  # (ti, xi)
            band[o + 6 + r, 3 + r - c] += pv - gi  # (xj, ti)
            band[o + 9 + c, 9 + c - r] += -qv + gj  # (tj, xi)
            band[o + 9 + c, 3 + c - r] += qv - gj  # (tj, xj)
            band[o + 9 + r, 6 + r - c] += inv * sji + (Ti[0, c] * Jj[0, r] + Ti[1, c] * Jj[1, r]
                                                       + Ti[2, c] * Jj[2, r])  # (tj, ti)
            if c <= r:  # the diagonal blocks' lower triangles
                band[o + r, r - c] += gv  # (xi, xi)
                band[o + 6 + r, r - c] += gv  # (xj, xj)
                band[o + 3 + r, r - c] += inv * sii + (Ji[0, r] * Ti[0, c] + Ji[1, r] * Ti[1, c]
                                                       + Ji[2, r] * Ti[2, c])  # (ti, ti)
                band[o + 9 + r, r - c] += inv * sjj + (Jj[0, r] * Tj[0, c] + Jj[1, r] * Tj[1, c]
                                                       + Jj[2, r] * Tj[2, c])  # (tj, tj)


@njit(cache=True, error_model="numpy")
def _scratch():
    """Scratch arrays of element_terms: gam, kap, Re, S, V."""
    return np.empty(3), np.empty(3), np.empty((3, 3)), np.empty((10, 3, 3)), np.empty((4, 3))


@njit(cache=True, error_model="numpy")
def _perturbed(pi, Ri, pj, Rj, a, h, qi, Si, qj, Sj):
    qi[:] = pi
    qj[:] = pj
    Si[:, :] = Ri
    Sj[:, :] = Rj
    v = np.zeros(3)
    E = np.empty((3, 3))
    if a < 3:
        qi[a] += h
    elif a < 6:
        v[a - 3] = h
        so3_exp(v, E)
        mm3(Ri, E, Si)
    elif a < 9:
        qj[a - 6] += h
    else:
        v[a - 9] = h
        so3_exp(v, E)
        mm3(Rj, E, Sj)


@njit(cache=True, error_model="numpy")
def element_fd_hessian(pi, Ri, pj, Rj, l0, Cg, Ck, gam0, kap0, He):
    """Full consistent tangent (material + geometric) by central differences of the exact gradient
    along the exponential retraction, symmetrised. Steps 1e-6 l0 and 1e-6 rad (relative error ~1e-9)."""
    gp = np.empty(12)
    gm = np.empty(12)
    nm = np.empty(3)
    mm = np.empty(3)
    gam, kap, Re, S, V = _scratch()
    qi = np.empty(3)
    qj = np.empty(3)
    Si = np.empty((3, 3))
    Sj = np.empty((3, 3))
    for b in range(12):
        h = 1e-6 * l0 if (b < 3 or 6 <= b < 9) else 1e-6
        _perturbed(pi, Ri, pj, Rj, b, h, qi, Si, qj, Sj)
        element_terms(qi, Si, qj, Sj, l0, Cg, Ck, gam0, kap0, gp, He, nm, mm, False, gam, kap, Re, S, V)
        _perturbed(pi, Ri, pj, Rj, b, -h, qi, Si, qj, Sj)
        element_terms(qi, Si, qj, Sj, l0, Cg, Ck, gam0, kap0, gm, He, nm, mm, False, gam, kap, Re, S, V)
        for a in range(12):
            He[a, b] = (gp[a] - gm[a]) / (2.0 * h)
    for a in range(12):
        for b in range(a):
            s = 0.5 * (He[a, b] + He[b, a])
            He[a, b] = s
            He[b, a] = s


@njit(cache=True, error_model="numpy")
def assemble_beam(p, R, l0, Cg, Ck, gam0, kap0, grad, band, nm_out, mm_out, mode):
    """Assemble the elastic energy, gradient (6n,) and, for mode 1 (Gauss-Newton) or mode 2 (full FD
    tangent), the lower band of the stiffness. grad and band are zeroed here. Returns the energy (J).

    p (n,3) world positions, R (n,3,3) frames, gam0/kap0 (n-1,3) rest strains, nm_out/mm_out (n-1,3)
    element stress resultants.
    """
    n = p.shape[0]
    grad[:] = 0.0
    if mode == 0:
        energy = 0.0
        for e in range(n - 1):
            energy += _element_gradient_into(p, R, e, l0, Cg, Ck, gam0, kap0, grad, nm_out, mm_out)
        return energy
    band[:, :] = 0.0
    if mode == 1:
        # element_terms + _band_element_tangent as generated straight-line code on scalars
        # (sim_core/_kernels_tangent.py, tools/gen_beam_tangent.py): the same numbers, bit for bit
        energy = 0.0
        for e in range(n - 1):
            energy += element_tangent_into(p, R, e, l0, Cg, Ck, gam0, kap0, grad, band, nm_out, mm_out)
        return energy
    g = np.empty(12)
    He = np.empty((12, 12))
    nm = np.empty(3)
    mm = np.empty(3)
    gam, kap, Re, S, V = _scratch()
    Ti = np.empty((3, 3))
    Tj = np.empty((3, 3))
    energy = 0.0
    for e in range(n - 1):
        # the strains and their Jacobian blocks (in S, V) and the gradient; mode 1 then adds the
        # element's tangent straight into the band (`_band_element_tangent`)
        energy += element_terms(p[e], R[e], p[e + 1], R[e + 1], l0, Cg, Ck, gam0[e], kap0[e], g, He, nm, mm,
                                False, gam, kap, Re, S, V)
        o = 6 * e
        for a in range(12):
            grad[o + a] += g[a]
        for k in range(3):
            nm_out[e, k] = nm[k]
            mm_out[e, k] = mm[k]
        if mode == 1:
            _band_element_tangent(band, o, Cg, Ck, l0, nm, Re, S[2], S[5], S[6], S[8], S[9], V[2], S[7], S[4],
                                  Ti, Tj)
            continue
        element_fd_hessian(p[e], R[e], p[e + 1], R[e + 1], l0, Cg, Ck, gam0[e], kap0[e], He)
        for a in range(12):
            for b in range(a + 1):
                band[o + a, a - b] += He[a, b]
    return energy


# ------------------------------------------------------------------------------ band algebra


@njit(cache=True, error_model="numpy")
def band_cholesky(band, start, block=0):
    """In-place lower Cholesky of the symmetric band matrix restricted to rows/cols >= start
    (the general kernel and the reference of `node_cholesky`, which the Newton loop uses).

    Right-looking: each column is scaled, then its outer product is subtracted from the trailing
    band. The updates are independent multiply-adds (no dot-product chain, whose add latency bound
    the left-looking form: 51 -> 34 us for the 600-row system of the default catheter).
    ``block`` > 0 declares the matrix block tridiagonal with blocks of that size (the beam: 6 DOF
    per node, coupled to its neighbours only): the entries beyond the neighbouring block are zero
    and stay zero in the factor, so they are skipped (the same factor, ~40 % fewer operations).
    Returns True on success, False if a pivot is not positive (matrix not positive definite).
    """
    N = band.shape[0]
    bw = band.shape[1] - 1
    col = np.empty(bw + 1)
    for j in range(start, N):
        d = band[j, 0]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        band[j, 0] = d
        inv = 1.0 / d  # one division per column (a multiply per entry below it)
        m = min(bw, N - 1 - j)
        if block > 0:
            m = min(m, 2 * block - 1 - j % block)
        for t in range(1, m + 1):
            v = band[j + t, t] * inv
            band[j + t, t] = v
            col[t] = v
        for t in range(1, m + 1):
            lij = col[t]
            i = j + t
            for u in range(1, t + 1):
                band[i, t - u] -= lij * col[u]
    return True


@njit(cache=True, error_model="numpy")
def band_solve(L, start, b, block=0):
    """Solve (L L^T) x = b in place on b[start:], L from band_cholesky (column-oriented sweeps;
    ``block`` as there; each pivot applied as a multiplication by its reciprocal). The reference
    of `node_solve`, which the Newton loop uses."""
    N = L.shape[0]
    bw = L.shape[1] - 1
    for i in range(start, N):
        x = b[i] * (1.0 / L[i, 0])
        b[i] = x
        m = min(bw, N - 1 - i)
        if block > 0:
            m = min(m, 2 * block - 1 - i % block)
        for t in range(1, m + 1):
            b[i + t] -= L[i + t, t] * x
    for i in range(N - 1, start - 1, -1):
        x = b[i] * (1.0 / L[i, 0])
        b[i] = x
        m = min(bw, i - start)
        if block > 0:
            m = min(m, block + i % block)
        for t in range(1, m + 1):
            b[i - t] -= L[i, t] * x


@njit(cache=True, error_model="numpy")
def band_matvec(band, x, out):
    """out = A x for the symmetric band matrix A (all rows); the reference of `node_matvec`."""
    N = band.shape[0]
    bw = band.shape[1] - 1
    out[:] = 0.0
    for i in range(N):
        out[i] += band[i, 0] * x[i]
        for k in range(1, min(bw, i) + 1):
            out[i] += band[i, k] * x[i - k]
            out[i - k] += band[i, k] * x[i]


@njit(cache=True, error_model="numpy", inline="always")
def _node_block_product(band, x, i, n):
    """Rows 6 i .. 6 i + 5 of A x (`node_matvec`): D_i x_i + B_i x_{i-1} + B_{i+1}^T x_{i+1}, six
    independent sums."""
    r0 = 6 * i
    x0 = x[r0 + 0]
    x1 = x[r0 + 1]
    x2 = x[r0 + 2]
    x3 = x[r0 + 3]
    x4 = x[r0 + 4]
    x5 = x[r0 + 5]
    a0 = band[r0 + 0, 0] * x0 + band[r0 + 1, 1] * x1 + band[r0 + 2, 2] * x2
    a0 += band[r0 + 3, 3] * x3 + band[r0 + 4, 4] * x4 + band[r0 + 5, 5] * x5
    a1 = band[r0 + 1, 1] * x0 + band[r0 + 1, 0] * x1 + band[r0 + 2, 1] * x2
    a1 += band[r0 + 3, 2] * x3 + band[r0 + 4, 3] * x4 + band[r0 + 5, 4] * x5
    a2 = band[r0 + 2, 2] * x0 + band[r0 + 2, 1] * x1 + band[r0 + 2, 0] * x2
    a2 += band[r0 + 3, 1] * x3 + band[r0 + 4, 2] * x4 + band[r0 + 5, 3] * x5
    a3 = band[r0 + 3, 3] * x0 + band[r0 + 3, 2] * x1 + band[r0 + 3, 1] * x2
    a3 += band[r0 + 3, 0] * x3 + band[r0 + 4, 1] * x4 + band[r0 + 5, 2] * x5
    a4 = band[r0 + 4, 4] * x0 + band[r0 + 4, 3] * x1 + band[r0 + 4, 2] * x2
    a4 += band[r0 + 4, 1] * x3 + band[r0 + 4, 0] * x4 + band[r0 + 5, 1] * x5
    a5 = band[r0 + 5, 5] * x0 + band[r0 + 5, 4] * x1 + band[r0 + 5, 3] * x2
    a5 += band[r0 + 5, 2] * x3 + band[r0 + 5, 1] * x4 + band[r0 + 5, 0] * x5
    if i > 0:  # the coupling to the previous node, B_i x_{i-1}
        q = r0 - 6
        y0 = x[q + 0]
        y1 = x[q + 1]
        y2 = x[q + 2]
        y3 = x[q + 3]
        y4 = x[q + 4]
        y5 = x[q + 5]
        a0 += band[r0 + 0, 6] * y0 + band[r0 + 0, 5] * y1 + band[r0 + 0, 4] * y2
        a0 += band[r0 + 0, 3] * y3 + band[r0 + 0, 2] * y4 + band[r0 + 0, 1] * y5
        a1 += band[r0 + 1, 7] * y0 + band[r0 + 1, 6] * y1 + band[r0 + 1, 5] * y2
        a1 += band[r0 + 1, 4] * y3 + band[r0 + 1, 3] * y4 + band[r0 + 1, 2] * y5
        a2 += band[r0 + 2, 8] * y0 + band[r0 + 2, 7] * y1 + band[r0 + 2, 6] * y2
        a2 += band[r0 + 2, 5] * y3 + band[r0 + 2, 4] * y4 + band[r0 + 2, 3] * y5
        a3 += band[r0 + 3, 9] * y0 + band[r0 + 3, 8] * y1 + band[r0 + 3, 7] * y2
        a3 += band[r0 + 3, 6] * y3 + band[r0 + 3, 5] * y4 + band[r0 + 3, 4] * y5
        a4 += band[r0 + 4, 10] * y0 + band[r0 + 4, 9] * y1 + band[r0 + 4, 8] * y2
        a4 += band[r0 + 4, 7] * y3 + band[r0 + 4, 6] * y4 + band[r0 + 4, 5] * y5
        a5 += band[r0 + 5, 11] * y0 + band[r0 + 5, 10] * y1 + band[r0 + 5, 9] * y2
        a5 += band[r0 + 5, 8] * y3 + band[r0 + 5, 7] * y4 + band[r0 + 5, 6] * y5
    if i < n - 1:  # and to the next one, B_{i+1}^T x_{i+1}
        q = r0 + 6
        y0 = x[q + 0]
        y1 = x[q + 1]
        y2 = x[q + 2]
        y3 = x[q + 3]
        y4 = x[q + 4]
        y5 = x[q + 5]
        a0 += band[q + 0, 6] * y0 + band[q + 1, 7] * y1 + band[q + 2, 8] * y2
        a0 += band[q + 3, 9] * y3 + band[q + 4, 10] * y4 + band[q + 5, 11] * y5
        a1 += band[q + 0, 5] * y0 + band[q + 1, 6] * y1 + band[q + 2, 7] * y2
        a1 += band[q + 3, 8] * y3 + band[q + 4, 9] * y4 + band[q + 5, 10] * y5
        a2 += band[q + 0, 4] * y0 + band[q + 1, 5] * y1 + band[q + 2, 6] * y2
        a2 += band[q + 3, 7] * y3 + band[q + 4, 8] * y4 + band[q + 5, 9] * y5
        a3 += band[q + 0, 3] * y0 + band[q + 1, 4] * y1 + band[q + 2, 5] * y2
        a3 += band[q + 3, 6] * y3 + band[q + 4, 7] * y4 + band[q + 5, 8] * y5
        a4 += band[q + 0, 2] * y0 + band[q + 1, 3] * y1 + band[q + 2, 4] * y2
        a4 += band[q + 3, 5] * y3 + band[q + 4, 6] * y4 + band[q + 5, 7] * y5
        a5 += band[q + 0, 1] * y0 + band[q + 1, 2] * y1 + band[q + 2, 3] * y2
        a5 += band[q + 3, 4] * y3 + band[q + 4, 5] * y4 + band[q + 5, 6] * y5
    return a0, a1, a2, a3, a4, a5


@njit(cache=True, error_model="numpy")
def node_matvec(band, x, out):
    """out = A x for a symmetric matrix with the beam's 6x6 node-block tridiagonal structure
    (lower band storage): per node i, out_i = D_i x_i + B_i x_{i-1} + B_{i+1}^T x_{i+1} with six
    independent accumulators (one per row of the node), so the multiply-adds overlap instead of
    waiting on one sum per row (the `band_matvec` of such a matrix, summed in another order:
    equal to rounding). ~10 -> ~3 us for 100 nodes."""
    n = band.shape[0] // 6
    for i in range(n):
        r0 = 6 * i
        (out[r0], out[r0 + 1], out[r0 + 2], out[r0 + 3], out[r0 + 4],
         out[r0 + 5]) = _node_block_product(band, x, i, n)


@njit(cache=True, error_model="numpy")
def update_configuration(p, R, dx, start_node):
    """Apply a DOF increment: p_i += dx_t, R_i <- R_i exp(dx_r) for nodes >= start_node.

    The arithmetic of `so3_exp` and `mm3`, on scalars (no scratch arrays: 3.6 -> ~1.5 us for
    100 nodes, the same bits)."""
    n = p.shape[0]
    for i in range(start_node, n):
        o = 6 * i
        p[i, 0] += dx[o]
        p[i, 1] += dx[o + 1]
        p[i, 2] += dx[o + 2]
        x, y, z = dx[o + 3], dx[o + 4], dx[o + 5]
        th2 = x * x + y * y + z * z
        if th2 < 1e-12:
            a = 1.0 - th2 / 6.0
            b = 0.5 - th2 / 24.0
        else:
            th = math.sqrt(th2)
            a = math.sin(th) / th
            b = (1.0 - math.cos(th)) / th2
        e00 = 1.0 - b * (y * y + z * z)
        e11 = 1.0 - b * (x * x + z * z)
        e22 = 1.0 - b * (x * x + y * y)
        e01 = -a * z + b * x * y
        e10 = a * z + b * x * y
        e02 = a * y + b * x * z
        e20 = -a * y + b * x * z
        e12 = -a * x + b * y * z
        e21 = a * x + b * y * z
        for r in range(3):
            r0, r1, r2 = R[i, r, 0], R[i, r, 1], R[i, r, 2]
            R[i, r, 0] = r0 * e00 + r1 * e10 + r2 * e20
            R[i, r, 1] = r0 * e01 + r1 * e11 + r2 * e21
            R[i, r, 2] = r0 * e02 + r1 * e12 + r2 * e22


@njit(cache=True, error_model="numpy", inline="always")
def _log9(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """log of the rotation matrix given by its nine entries (row-major), as a rotation vector.

    Through Shepperd's quaternion q = (v, w), w >= 0, left unnormalised: log = 2 atan2(|v|, w) v / |v|
    does not change when q is scaled, so the normalisation of `_quat_of9` (a square root and four
    divisions) is not needed, and each component takes a multiplication by 1 / s instead of a
    division. For the small rotations of a step's increments (|v| / w = t < 0.01) the factor
    2 atan(t) / (t w) is its series, 1 - t^2/3 + t^4/5 - t^6/7 (the next term is below 1.2e-17
    relative), instead of atan2: against `so3_log` within 4e-16 relative, from 1e-9 rad to pi
    (tests/sim_core/test_beam_element.py)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        inv = 1.0 / s
        w, x, y, z = 0.25 * s, (r21 - r12) * inv, (r02 - r20) * inv, (r10 - r01) * inv
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        inv = 1.0 / s
        w, x, y, z = (r21 - r12) * inv, 0.25 * s, (r01 + r10) * inv, (r02 + r20) * inv
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        inv = 1.0 / s
        w, x, y, z = (r02 - r20) * inv, (r01 + r10) * inv, 0.25 * s, (r12 + r21) * inv
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        inv = 1.0 / s
        w, x, y, z = (r10 - r01) * inv, (r02 + r20) * inv, (r12 + r21) * inv, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s2 = x * x + y * y + z * z
    w2 = w * w
    if s2 < 1e-4 * w2:
        t2 = s2 / w2
        f = (2.0 / w) * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0))))
    else:
        sn = math.sqrt(s2)
        f = 2.0 * math.atan2(sn, w) / sn
    return f * x, f * y, f * z


@njit(cache=True, error_model="numpy")
def rotation_increments(R0, R, out_body, out_world):
    """Per node: body increment log(R0^T R) (rad) and world increment log(R R0^T) (rad).

    The product of `mtm3` on scalars, then `_log9` (no scratch arrays)."""
    for i in range(R.shape[0]):
        q = _mtm_entries(R0[i], R[i])
        v0, v1, v2 = _log9(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8])
        out_body[i, 0], out_body[i, 1], out_body[i, 2] = v0, v1, v2
        for a in range(3):
            out_world[i, a] = R0[i, a, 0] * v0 + R0[i, a, 1] * v1 + R0[i, a, 2] * v2


@njit(cache=True, error_model="numpy")
def orthonormalize(R):
    """Re-project every frame onto SO(3) through its quaternion (removes round-off drift)."""
    q = np.empty(4)
    for i in range(R.shape[0]):
        mat_to_quat(R[i], q)
        quat_to_mat(q, R[i])


@njit(cache=True, error_model="numpy")
def sym_to_general(band, gb):
    """Copy the symmetric lower band into a general band gb[i, BW + j - i] = A[i, j] (|i - j| <= BW)."""
    N = band.shape[0]
    bw = band.shape[1] - 1
    gb[:, :] = 0.0
    for i in range(N):
        for k in range(min(bw, i) + 1):
            v = band[i, k]
            gb[i, bw - k] = v
            gb[i - k, bw + k] = v


@njit(cache=True, error_model="numpy")
def band_lu(gb, start):
    """In-place LU (no pivoting) of a general band matrix (rows/cols >= start); False on a bad pivot.

    Used for the non-symmetric Coulomb tangent, which is a small perturbation of an SPD matrix.
    """
    N = gb.shape[0]
    bw = (gb.shape[1] - 1) // 2
    for j in range(start, N):
        piv = gb[j, bw]
        if not abs(piv) > 1e-300:
            return False
        for i in range(j + 1, min(N, j + bw + 1)):
            l = gb[i, bw + j - i] / piv
            gb[i, bw + j - i] = l
            if l != 0.0:
                for k in range(j + 1, min(N, j + bw + 1)):
                    gb[i, bw + k - i] -= l * gb[j, bw + k - j]
    return True


@njit(cache=True, error_model="numpy")
def band_lu_solve(gb, start, b):
    """Solve A x = b in place on b[start:] with the factors of band_lu."""
    N = gb.shape[0]
    bw = (gb.shape[1] - 1) // 2
    for i in range(start, N):
        s = b[i]
        for k in range(max(start, i - bw), i):
            s -= gb[i, bw + k - i] * b[k]
        b[i] = s
    for i in range(N - 1, start - 1, -1):
        s = b[i]
        for k in range(i + 1, min(N, i + bw + 1)):
            s -= gb[i, bw + k - i] * b[k]
        b[i] = s / gb[i, bw]


# one element's gradient and band tangent on scalars (generated; it imports helpers defined above)
from sim_core._kernels_tangent import element_tangent_into  # noqa: E402
