"""Compiled glue of `Simulation`'s step: the small per-step array operations around the Newton
solve and the detection, fused so that a step does not pay a NumPy call (a few microseconds
each) for every one of them. Each kernel does, in the same order, the same floating-point
operations as the NumPy code it replaces, so results are bit-for-bit those of that code; the one
addition is `prepare_guess`'s rigid shift (``follow``, `Simulation.guess_follows_gripper`).

Kept apart from the large kernel modules so that editing it does not invalidate their cache.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_core import _kernels as K
from sim_core import _kernels_detect as DK

__all__ = ["state_finite", "copy_state", "advance_along", "fill_loads", "prepare_guess", "set_velocities",
           "commit_state", "finish_solve", "keep_outputs"]

#: m: the gripper's unpredicted displacement below which `prepare_guess` does not shift the guess
#: (round-off of a steady motion, e.g. the automatic insertion, is ~1e-20 m: left bit-for-bit as
#: without the shift; the stack's uneven gripper is off by ~1 um)
FOLLOW_MIN_M = 1e-9


@njit(cache=True, error_model="numpy")
def state_finite(p, R, v, w):
    """True if no entry of the state arrays is NaN or infinite."""
    for i in range(p.shape[0]):
        for a in range(3):
            if not (math.isfinite(p[i, a]) and math.isfinite(v[i, a]) and math.isfinite(w[i, a])):
                return False
            for b in range(3):
                if not math.isfinite(R[i, a, b]):
                    return False
    return True


@njit(cache=True, error_model="numpy")
def copy_state(p, R, v, w, src_p, src_R, src_v, src_w):
    """p, R, v, w = the source arrays (`BeamState.copy_from` in one call)."""
    p[:, :] = src_p
    R[:, :, :] = src_R
    v[:, :] = src_v
    w[:, :] = src_w


@njit(cache=True, error_model="numpy")
def advance_along(p, R, ds):
    """p += ds R[:, 0] in place (the automatic insertion's gripper target, ds in m)."""
    for a in range(3):
        p[a] = p[a] + ds * R[a, 0]


@njit(cache=True, error_model="numpy")
def fill_loads(f_ext, load, mass, gravity, f_user):
    """f_ext[:, 0:3] = load * (mass g + user dead loads): the step's world forces (N)."""
    for i in range(f_ext.shape[0]):
        for a in range(3):
            f_ext[i, a] = load * (mass[i] * gravity[a] + f_user[i, a])


@njit(cache=True, error_model="numpy")
def prepare_guess(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, p_target, R_target, static, dt,
                  c_elem, c_s, c_normal, c_gap0, c_off, dp0, shift, work, follow, max_reach, v_prev, w_prev,
                  smooth):
    """Initial Newton iterate (see `Simulation._prepare_guess`): the state, node 0 at the gripper
    target and, in dynamics, the other nodes advanced by their last velocity unless that would
    close a constraint's gap by half. ``follow``: the other nodes also take, as a rigid
    translation, the part of the gripper's displacement its last velocity did not predict (if over
    `FOLLOW_MIN_M`), unless
    that closes a gap by half (then as without it). In dynamics the velocities are first scaled
    down so that the velocity step reaches at most ``max_reach`` (m, against the largest velocity
    component x dt: the solve's trust region; inf for none). dp0 and shift (3,) are scratch; work
    (6n,) is overwritten. With ``smooth`` the velocities extrapolated are the means of the state's
    and the previous step's (``v_prev``, ``w_prev``)."""
    # the velocities extrapolated are built in g_v, g_w (the guess's own), which then stand for
    # s_v, s_w below
    g_v[:, :] = s_v
    g_w[:, :] = s_w
    if not static and smooth:
        for i in range(g_v.shape[0]):
            for a in range(3):
                g_v[i, a] = 0.5 * (g_v[i, a] + v_prev[i, a])
                g_w[i, a] = 0.5 * (g_w[i, a] + w_prev[i, a])
    s_v = g_v
    s_w = g_w
    if not static:
        vmax = 0.0
        for i in range(s_v.shape[0]):
            for a in range(3):
                vmax = max(vmax, abs(s_v[i, a]))
        reach = dt * vmax
        if reach > max_reach:
            k = max_reach / reach
            for i in range(s_v.shape[0]):
                for a in range(3):
                    s_v[i, a] *= k
                    s_w[i, a] *= k
    g_p[:, :] = s_p
    g_R[:, :, :] = s_R
    for a in range(3):
        g_p[0, a] = p_target[a]
        for b in range(3):
            g_R[0, a, b] = R_target[a, b]
    if static:
        return
    n = s_v.shape[0]
    for a in range(3):
        dp0[a] = g_p[0, a] - s_p[0, a]
        shift[a] = dp0[a] - dt * s_v[0, a] if follow else 0.0
    shifted = follow and shift[0] * shift[0] + shift[1] * shift[1] + shift[2] * shift[2] > FOLLOW_MIN_M * FOLLOW_MIN_M
    if c_elem.shape[0]:
        if shifted and DK.predictor_closes_gap(c_elem, c_s, c_normal, c_gap0, c_off, s_v, dt, dp0, shift):
            shifted = False
        if not shifted:
            shift[:] = 0.0
            if DK.predictor_closes_gap(c_elem, c_s, c_normal, c_gap0, c_off, s_v, dt, dp0, shift):
                return
    for i in range(n):
        for a in range(3):
            work[6 * i + a] = dt * s_v[i, a] + shift[a] if shifted else dt * s_v[i, a]
            work[6 * i + 3 + a] = dt * s_w[i, a]
    K.update_configuration(g_p, g_R, work, 1)


@njit(cache=True, error_model="numpy")
def set_velocities(v, w, dxw, dthb, dt):
    """v = dxw / dt, w = dthb / dt (the backward-Euler velocities of the step); returns max |v|."""
    vmax = 0.0
    for i in range(v.shape[0]):
        for a in range(3):
            v[i, a] = dxw[i, a] / dt
            w[i, a] = dthb[i, a] / dt
            vmax = max(vmax, abs(v[i, a]))
    return vmax


@njit(cache=True, error_model="numpy")
def commit_state(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, v_prev, w_prev):
    """Re-orthonormalise the result's frames and copy it into the state; the state's velocities
    first go to v_prev, w_prev (the guess of the next step averages them, `prepare_guess`)."""
    v_prev[:, :] = s_v
    w_prev[:, :] = s_w
    K.orthonormalize(g_R)
    s_p[:, :] = g_p
    s_R[:, :, :] = g_R
    s_v[:, :] = g_v
    s_w[:, :] = g_w


@njit(cache=True, error_model="numpy")
def keep_outputs(resid, R, lag_normal, sub, force, wrench_resid, wrench_R):
    """What a committed solve leaves for its outputs: the gripper rows resid[0:6] and node 0's
    frame (the base wrench's sources, into wrench_resid (6,) and wrench_R (3,3)), each contact
    slot's total normal force (into lag_normal, zeroed first). Returns (the number of constraints
    carrying a normal force, a copy of force)."""
    for r in range(6):
        wrench_resid[r] = resid[r]
    for a in range(3):
        for b in range(3):
            wrench_R[a, b] = R[0, a, b]
    lag_normal[:] = 0.0
    active = 0
    for c in range(sub.shape[0]):
        lag_normal[sub[c]] += force[c, 0]
        active += force[c, 0] > 0.0
    return active, force.copy()


@njit(cache=True, error_model="numpy")
def finish_solve(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, v_prev, w_prev, dxw, dthb, dt, static, max_speed):
    """The end of a converged (or capped) Newton solve in one call: the result g must be finite;
    its velocities are set (`set_velocities`, zero for a static solve) and must stay at most
    ``max_speed``; then it is committed (`commit_state`). Returns (0 committed, 1 not finite or
    2 too fast: nothing committed; the largest speed, m/s)."""
    if not state_finite(g_p, g_R, g_v, g_w):
        return 1, 0.0
    vmax = 0.0
    if static:
        g_v[:, :] = 0.0
        g_w[:, :] = 0.0
    else:
        vmax = set_velocities(g_v, g_w, dxw, dthb, dt)
        if vmax > max_speed:
            return 2, vmax
    commit_state(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, v_prev, w_prev)
    return 0, vmax
