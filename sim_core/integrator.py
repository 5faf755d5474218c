"""Implicit (backward Euler) step and static solve of the beam with contact, as one compiled Newton loop.

Unknowns are the increments dq = (dx_i world, dth_i body) of nodes 1..n-1 over the step; node 0 is
prescribed (the gripper). With v+ = dx / dt and w+ = dth / dt, backward Euler with Rayleigh damping
D = alpha M + beta K_n (SOFA's EulerImplicit convention) reads, per node,

    M (dq/dt - v_n)/dt + alpha M dq/dt + beta K_n dq/dt + grad E(q_n (+) dq) - f_ext - G^T lambda+ = 0

(the gyroscopic term w x J w is dropped: the section's rotary inertia is ~1e-12 kg m^2). Newton on
this residual uses the tangent  A = (1/dt^2 + alpha/dt) M + (beta/dt) K_n + K(q) + contact tangent,
all block-tridiagonal, factorised by a banded Cholesky (O(n) per iteration), with a feasible
backtracking line search on the step's incremental potential (the contact barrier of
`sim_core.contact` included). The loop stops when an increment is below tolerance, or at max_iter
(a step never hangs). The static solve drops the inertia and damping terms and uses the full
(material + geometric, finite-difference) tangent.

Two economies of the dynamic step, which change where it ends by far less than its tolerance
(single steps of the insertion bench against full Newton: <= 0.006 um, <= 0.03 mN in the base force):

* K_n is the beam tangent at the step's first iterate (the predicted state). While the iterate stays
  within ``freeze_distance`` of it, later iterations take K(q) = K_n too, and the line search's trial
  points assemble the gradient only (35 instead of 59 us for the default catheter). With the
  study's Rayleigh coefficient beta = 0.1 s at dt = 1 ms the beam part of A is (1 + beta/dt) K, so
  K_n for K(q) changes A by a hundredth of K's change over a few micrometres: Newton takes as many
  iterations (insertion bench: the same histogram within a few steps) and ends within 1e-10 um of
  where it did. A snap, which moves the iterate farther, assembles the tangent at every trial.
* In a calm step (the iterate within ``freeze_distance`` of the first one), after a full step whose
  increment was below ``chord_below`` tolerances, Newton is one increment from done (the next one is
  typically ~1/50 of it): the next increment is first solved with the last iteration's factor (a
  chord step: the contact forces at the new iterate, no contact tangent, no factorisation). Below a
  tenth of the tolerance it ends the solve; otherwise the iteration goes on as a full one. (A chord
  step below the tolerance itself was not enough: where a contact's barrier stiffness had changed,
  the last factor underestimated the remaining correction and steps ended 0.55 um from where full
  Newton ends them, against <= 0.006 um with the tenth. Chord steps in the hard steps of a snap
  also made sub-stepped steps more frequent, 30 instead of 24 in seven perturbed insertions.)
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_core import _kernels as K
from sim_core.contact import contact_terms, max_feasible_step

__all__ = ["solve_newton", "Workspace"]



class Workspace:
    """Preallocated arrays of the Newton loop for a chain of n nodes."""

    def __init__(self, n: int) -> None:
        N = 6 * n
        self.grad = np.zeros(N)
        self.resid = np.zeros(N)
        self.band = np.zeros((N, K.BW + 1))
        self.kn = np.zeros((N, K.BW + 1))
        self.chol = np.zeros((N, K.BW + 1))
        self.gband = np.zeros((N, 2 * K.BW + 1))
        self.dq = np.zeros(N)
        self.tmp = np.zeros(N)
        self.nm = np.zeros((n - 1, 3))
        self.mm = np.zeros((n - 1, 3))
        self.dxw = np.zeros((n, 3))
        self.dthb = np.zeros((n, 3))
        self.dthw = np.zeros((n, 3))
        self.info = np.zeros(4)  # iterations, converged, max |free residual|, penalty rho


@njit(cache=True, error_model="numpy")
def _residual(p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
              dt, alpha, beta, static, hmode, ws_grad, ws_band, ws_kn, ws_dq, ws_tmp,
              ws_nm, ws_mm, dxw, dthb, dthw, resid, first, fresh, fresh_energy, kdq, use_kdq, use_kn):
    """Residual (6n,) and beam tangent (band) at the current iterate; on `first`, store K_n.
    With `fresh`, ws_grad/ws_band/ws_nm/ws_mm already hold the beam terms at (p, R) (assembled by
    the line search's accepted trial) and `fresh_energy` their energy. With `use_kdq`, kdq holds
    the accepted trial's K_n dq and dxw/dthb/dthw its increments, which are those at (p, R). With
    `use_kn` the beam tangent is K_n: only the gradient is assembled (if not `fresh`) and the band
    is left for `_add_inertia_damping`, which writes K_n there."""
    n = p.shape[0]
    if fresh:
        energy = fresh_energy
    else:
        energy = K.assemble_beam(p, R, l0, Cg, Ck, gam0, kap0, ws_grad, ws_band, ws_nm, ws_mm,
                                 0 if use_kn else hmode)
    if not use_kdq:
        K.rotation_increments(R_n, R, dthb, dthw)
        for i in range(n):
            for a in range(3):
                dxw[i, a] = p[i, a] - p_n[i, a]
    for i in range(n):
        for a in range(3):
            resid[6 * i + a] = ws_grad[6 * i + a] - f_ext[i, a]
            resid[6 * i + 3 + a] = ws_grad[6 * i + 3 + a] - f_ext[i, 3 + a]
    if static:
        return energy
    if first and hmode > 0:
        ws_kn[:, :] = ws_band
    if not use_kdq:
        for i in range(n):
            for a in range(3):
                ws_dq[6 * i + a] = dxw[i, a]
                ws_dq[6 * i + 3 + a] = dthb[i, a]
        K.node_matvec(ws_kn, ws_dq, ws_tmp)
    else:
        ws_tmp[:] = kdq
    for i in range(n):
        for a in range(3):
            vx = dxw[i, a] / dt
            resid[6 * i + a] += mass[i] * ((vx - v_n[i, a]) / dt + alpha * vx) + beta / dt * ws_tmp[6 * i + a]
            vr = dthb[i, a] / dt
            resid[6 * i + 3 + a] += (inertia[i, a] * ((vr - w_n[i, a]) / dt + alpha * vr)
                                     + beta / dt * ws_tmp[6 * i + 3 + a])
    return energy


@njit(cache=True, error_model="numpy")
def _merit_rest(dxw, dthb, v_n, w_n, mass, inertia, f_ext, dt, alpha, beta, static, kn, work_dq, work_out):
    """Non-elastic part of the step potential whose gradient is the residual (J):
    inertia + Rayleigh damping (1/dt^2 + alpha/dt) |dq|_M^2 / 2 - v_n^T M dq / dt + beta/(2 dt) dq^T K_n dq,
    minus the work of the dead loads."""
    n = dxw.shape[0]
    phi = 0.0
    for i in range(n):
        for a in range(3):
            phi -= f_ext[i, a] * dxw[i, a] + f_ext[i, 3 + a] * dthb[i, a]
    if static:
        return phi
    cm = 1.0 / (dt * dt) + alpha / dt
    for i in range(n):
        for a in range(3):
            phi += mass[i] * (0.5 * cm * dxw[i, a] ** 2 - v_n[i, a] * dxw[i, a] / dt)
            phi += inertia[i, a] * (0.5 * cm * dthb[i, a] ** 2 - w_n[i, a] * dthb[i, a] / dt)
            work_dq[6 * i + a] = dxw[i, a]
            work_dq[6 * i + 3 + a] = dthb[i, a]
    K.node_matvec(kn, work_dq, work_out)
    s = 0.0
    for r in range(6 * n):
        s += work_dq[r] * work_out[r]
    return phi + 0.5 * beta / dt * s


@njit(cache=True, error_model="numpy")
def _base_rows(p, R, p_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0, dt, alpha, beta, kn,
               dxw, dthb, out):
    """Rows 0..5 of the dynamic residual (node 0: the gripper wrench, body moment) at (p, R) with
    the increments dxw/dthb already there, into out[0:6]: the terms of `_residual` (element 0 is
    the only one touching node 0), its gradient as the gradient-only assembly sums it and K_n dq
    as `node_matvec` does."""
    g = np.zeros(12)
    nm = np.empty((1, 3))
    mm = np.empty((1, 3))
    K._element_gradient_into(p, R, 0, l0, Cg, Ck, gam0, kap0, g, nm, mm)
    n = p.shape[0]
    dq = np.zeros(12 if n > 1 else 6)  # nodes 0 and 1: all that rows 0..5 of K_n dq reach
    for a in range(3):
        dq[a] = dxw[0, a]
        dq[3 + a] = dthb[0, a]
        if n > 1:
            dq[6 + a] = dxw[1, a]
            dq[9 + a] = dthb[1, a]
    kdq = K._node_block_product(kn, dq, 0, n)  # (K_n dq)[0:6], as `node_matvec` sums it
    for r in range(6):
        acc = kdq[r]
        f = f_ext[0, r]
        if r < 3:
            vx = dxw[0, r] / dt
            out[r] = g[r] - f + (mass[0] * ((vx - v_n[0, r]) / dt + alpha * vx) + beta / dt * acc)
        else:
            vr = dthb[0, r - 3] / dt
            out[r] = g[r] - f + (inertia[0, r - 3] * ((vr - w_n[0, r - 3]) / dt + alpha * vr) + beta / dt * acc)


@njit(cache=True, error_model="numpy")
def _add_inertia_damping(band, kn, mass, inertia, dt, alpha, beta, from_kn):
    """band += (1/dt^2 + alpha/dt) M + (beta/dt) K_n; with ``from_kn`` band is first K_n (the
    frozen beam tangent), in the same pass: the sums of copying it there and adding."""
    n = mass.shape[0]
    cm = 1.0 / (dt * dt) + alpha / dt
    bd = beta / dt
    if from_kn:
        for i in range(n):
            for a in range(3):
                r, q = 6 * i + a, 6 * i + 3 + a
                band[r, 0] = (kn[r, 0] + cm * mass[i]) + bd * kn[r, 0]
                band[q, 0] = (kn[q, 0] + cm * inertia[i, a]) + bd * kn[q, 0]
        for r in range(band.shape[0]):
            for c in range(1, band.shape[1]):
                band[r, c] = kn[r, c] + bd * kn[r, c]
        return
    for i in range(n):
        for a in range(3):
            band[6 * i + a, 0] += cm * mass[i]
            band[6 * i + 3 + a, 0] += cm * inertia[i, a]
    for r in range(band.shape[0]):
        for c in range(band.shape[1]):
            band[r, c] += bd * kn[r, c]


@njit(cache=True, error_model="numpy")
def _factor_sym(band, chol, shift0):
    """Cholesky of band into chol (+ a Levenberg shift grown x10 until positive definite; the
    first try factors band as it is, without a copy). False if hopeless."""
    if K.node_cholesky(band, 1, chol):
        return True
    N = band.shape[0]
    shift = shift0
    for _attempt in range(13):
        chol[:, :] = band
        for r in range(6, N):
            chol[r, 0] += shift
        if K.node_cholesky(chol, 1, chol):
            return True
        shift = 10.0 * shift
    return False


@njit(cache=True, error_model="numpy")
def _step_size(dq, n, max_rot_step, max_dx_step):
    """Largest translation and rotation of an increment, and the factor capping them."""
    rmax = 0.0
    xmax = 0.0
    for i in range(1, n):
        for a in range(3):
            rmax = max(rmax, abs(dq[6 * i + 3 + a]))
            xmax = max(xmax, abs(dq[6 * i + a]))
    scale = 1.0
    if rmax > max_rot_step:
        scale = max_rot_step / rmax
    if xmax * scale > max_dx_step:
        scale = max_dx_step / xmax
    return xmax, rmax, scale


@njit(cache=True, error_model="numpy", inline="always")
def _increment(resid, chol, dq, n, max_rot_step, max_dx_step):
    """The Newton increment dq = -A^-1 resid on the free rows (chol: the factor of A), and its
    largest translation, rotation and capping factor (`_step_size`)."""
    for r in range(dq.shape[0]):
        dq[r] = -resid[r] if r >= 6 else 0.0
    K.node_solve(chol, 1, dq)
    return _step_size(dq, n, max_rot_step, max_dx_step)


@njit(cache=True, error_model="numpy", inline="always")
def _failed(info, it):
    """Record a solve that stopped at iteration ``it`` without converging; returns False."""
    info[0] = it + 1
    info[1] = 0.0
    return False


@njit(cache=True, nogil=True, error_model="numpy")
def solve_newton(p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
                 dt, alpha, beta, static, hmode,
                 c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, c_force, radius, mu, kappa_factor, ghat, eps,
                 max_iter, tol_x, tol_r, max_rot_step, max_dx_step, max_backtracks, freeze_distance, chord_below,
                 grad, band, kn, chol, dq, tmp, nm, mm, dxw, dthb, dthw, resid, info):
    """Minimise the step's incremental potential by Newton + feasible backtracking line search.

    p, R hold the initial guess (node 0 at the prescribed pose, every gap positive) and the result.
    f_ext (n,6): dead loads, world force (N) and body moment (N m) per node (gravity included).
    Static solves drop inertia and damping. On return resid[0:6] holds the gripper wrench (body
    moment) at the result, c_force the contact forces there, info = (iterations, converged, max
    free residual, kappa). A converged dynamic step skips the final beam assembly: the free rows of
    resid (and info[2]) are then those of the iterate before the last, sub-tolerance increment, and
    nm/mm are not updated (`Simulation.internal_forces` computes them at the committed state).
    Returns False if the system is singular, the iterate not finite or not feasible.
    """
    n = p.shape[0]
    N = 6 * n
    converged = False
    it = 0
    kappa = 0.0
    p_try = np.empty_like(p)
    R_try = np.empty_like(R)
    w1 = np.empty(N)
    w2 = np.empty(N)
    fresh = False
    e_fresh = 0.0
    accepted = False  # the last line search accepted its trial: phi_acc, kdq and the increments are at (p, R)
    phi_acc = 0.0
    kdq = np.empty(N)
    moved = 0.0  # bound on how far the iterate is from the first one (where K_n was assembled), m
    use_kn = False  # this iteration takes the beam tangent K_n
    chord = False  # this iteration first tries the last iteration's factor
    for it in range(max_iter):
        first = it == 0
        reuse = fresh and not first
        rest = accepted and not first and not static
        energy = _residual(p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
                           dt, alpha, beta, static, hmode, grad, band, kn, dq, tmp, nm, mm, dxw, dthb,
                           dthw, resid, first, reuse, e_fresh, kdq, rest, use_kn)
        if chord:
            # the last increment was a small full step: Newton has all but converged, and the
            # factor of the last iteration's matrix is enough to tell. Its (chord) increment
            # below a tenth of the tolerance ends the solve without this iteration's contact
            # tangent and factorisation (see the module docstring)
            phi_c = contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa,
                                  ghat, eps, R, dxw, dthw, resid, band, False, c_force)
            if not phi_c < math.inf:
                return _failed(info, it)
            xmax, rmax, scale = _increment(resid, chol, dq, n, max_rot_step, max_dx_step)
            if scale == 1.0 and xmax < 0.1 * tol_x and rmax < 0.1 * tol_r and max_feasible_step(
                    c_elem, c_s, c_n, c_gap, c_off, radius, dxw, dthw, dq) == 1.0:
                K.update_configuration(p, R, dq, 1)
                converged = True
                break
        if not static:
            _add_inertia_damping(band, kn, mass, inertia, dt, alpha, beta, use_kn)
        if it == 0:
            dmax = 0.0
            for i in range(1, n):
                for a in range(3):
                    dmax = max(dmax, band[6 * i + a, 0])
            kappa = kappa_factor * dmax
        if chord:  # not converged after all: the contact tangent (its forces are in resid already)
            contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa, ghat, eps,
                          R, dxw, dthw, w1, band, True, c_force)
        else:
            phi_c = contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa,
                                  ghat, eps, R, dxw, dthw, resid, band, True, c_force)
            if not phi_c < math.inf:
                return _failed(info, it)
        if not _factor_sym(band, chol, 1e-9 * dmax):
            return _failed(info, it)
        xmax, rmax, scale = _increment(resid, chol, dq, n, max_rot_step, max_dx_step)
        if not (rmax < 1e30 and xmax < 1e30):
            info[0] = it + 1
            return False
        scale = min(scale, max_feasible_step(c_elem, c_s, c_n, c_gap, c_off, radius, dxw, dthw, dq))
        for r in range(6, N):
            dq[r] *= scale
        if scale == 1.0 and xmax < tol_x and rmax < tol_r:
            K.update_configuration(p, R, dq, 1)  # converged: the last increment is below tolerance
            converged = True
            break
        if static and c_elem.shape[0] == 0:
            # free static solve: plain (rotation-capped) Newton on the full tangent converges fastest
            K.update_configuration(p, R, dq, 1)
            fresh = False
            accepted = False
            continue
        if rest:  # the merit at (p, R) is the accepted trial's (the same terms, evaluated there)
            phi0 = phi_acc
        else:
            phi0 = energy + phi_c + _merit_rest(dxw, dthb, v_n, w_n, mass, inertia, f_ext, dt, alpha, beta,
                                                static, kn, w1, w2)
        # near the first iterate (a calm step) the trial assembles the gradient only and the next
        # iteration takes K_n as the beam tangent; farther (a snap) the trial assembles the tangent
        freeze = not static and hmode == 1 and moved + scale * xmax < freeze_distance
        ls_mode = 0 if (freeze or hmode != 1) else 1
        step, e_fresh, fresh, accepted, phi_acc = _line_search(
            p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
            dt, alpha, beta, static, c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, c_force,
            radius, mu, kappa, ghat, eps, phi0, dq, resid, max_backtracks,
            grad, band, kn, nm, mm, dxw, dthb, dthw, tmp, p_try, R_try, w1, w2, ls_mode, kdq, freeze)
        use_kn = freeze and fresh
        scale *= step
        moved += scale * xmax
        chord = (not static and accepted and scale == 1.0 and xmax < chord_below * tol_x
                 and rmax < chord_below * tol_r and moved < freeze_distance)
    if converged and not static:
        # the last increment was below tolerance: the free rows keep the residual of the iterate
        # before it; the gripper rows, the increments and the contact forces are evaluated at the
        # result (the element stresses are left to the caller: Simulation computes them on demand)
        fres = 0.0
        for r in range(6, N):
            fres = max(fres, abs(resid[r]))
        K.rotation_increments(R_n, R, dthb, dthw)
        for i in range(n):
            for a in range(3):
                dxw[i, a] = p[i, a] - p_n[i, a]
        w1[:] = 0.0
        _base_rows(p, R, p_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0, dt, alpha, beta, kn,
                   dxw, dthb, w1)
        contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa, ghat, eps,
                      R, dxw, dthw, w1, band, False, c_force)
        for r in range(6):
            resid[r] = w1[r]
    else:
        # final residual and contact forces at the result
        _residual(p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
                  dt, alpha, beta, static, 0, grad, band, kn, dq, tmp, nm, mm, dxw, dthb, dthw, resid, False,
                  False, 0.0, kdq, False, False)
        contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa, ghat, eps,
                      R, dxw, dthw, resid, band, False, c_force)
        fres = 0.0
        for r in range(6, N):
            fres = max(fres, abs(resid[r]))
    info[0] = it + 1
    info[1] = 1.0 if converged else 0.0
    info[2] = fres
    info[3] = kappa
    return fres < 1e300


@njit(cache=True, error_model="numpy")
def _line_search(p, R, p_n, R_n, v_n, w_n, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0,
                 dt, alpha, beta, static, c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, c_force,
                 radius, mu, kappa, ghat, eps, phi0, dq, resid, max_backtracks,
                 grad, band, kn, nm, mm, dxw, dthb, dthw, tmp, p_try, R_try, w1, w2, tangent_mode, kdq,
                 gradient_only):
    """Backtracking (Armijo) on the incremental potential along dq; applies the accepted step.

    The full step is evaluated with the beam tangent (``tangent_mode`` > 0) so that, when it is
    accepted (the usual case), the next Newton iteration reuses that assembly instead of redoing it;
    with ``gradient_only`` the next iteration needs the gradient there only (it takes K_n).
    Returns (accepted step fraction, beam energy there, whether grad (and, without gradient_only,
    band)/nm/mm hold the beam terms at the accepted point, whether a trial was accepted, the merit
    there). On acceptance
    dxw/dthb/dthw hold the increments and kdq = K_n dq at the accepted point. Work arrays grad,
    band, nm, mm, dxw, dthb, dthw, tmp, kdq are overwritten.
    """
    n = p.shape[0]
    N = 6 * n
    slope = 0.0
    for r in range(6, N):
        slope += resid[r] * dq[r]
    step = 1.0
    for _ls in range(max_backtracks):
        p_try[:, :] = p
        R_try[:, :, :] = R
        for r in range(N):
            w1[r] = step * dq[r] if r >= 6 else 0.0
        K.update_configuration(p_try, R_try, w1, 1)
        mode = tangent_mode if _ls == 0 else 0
        e_try = K.assemble_beam(p_try, R_try, l0, Cg, Ck, gam0, kap0, grad, band, nm, mm, mode)
        K.rotation_increments(R_n, R_try, dthb, dthw)
        for i in range(n):
            for a in range(3):
                dxw[i, a] = p_try[i, a] - p_n[i, a]
        m_try = _merit_rest(dxw, dthb, v_n, w_n, mass, inertia, f_ext, dt, alpha, beta, static, kn, w2, kdq)
        c_try = contact_terms(c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, radius, mu, kappa, ghat, eps,
                              R_try, dxw, dthw, tmp, band, False, c_force)
        phi = e_try + m_try + c_try
        if phi <= phi0 + 1e-4 * step * slope or abs(phi - phi0) <= 1e-13 * abs(phi0) + 1e-18:
            p[:, :] = p_try
            R[:, :, :] = R_try
            assembled = mode > 0 or gradient_only
            # the merit summed as the next iteration sums it (beam + contact, then the rest)
            return step, e_try, assembled, True, e_try + c_try + m_try
        step *= 0.5
    p[:, :] = p_try
    R[:, :, :] = R_try
    assembled = False
    return step, e_try, assembled, False, 0.0
