"""One compiled call for the common step of `Simulation` in a mesh vessel (the default scene).

`mesh_step` does, in the same order and with the same kernels, what `Simulation._advance_checked`
does in Python for the first attempt of a step that needs no sub-steps: keep the step's start
(state, contact slots' normal forces), save the state, build the Newton guess and the loads,
solve, commit, keep the outputs, measure the step's motion, then detect the next constraint
set (`DK.detect_mesh`). Results are bit-for-bit those of the Python chain; what it saves is the
chain's interpreter time and eleven dispatches (~10 % of a contact step, docs/physics.md item 35).

A step the chain would redo in sub-steps (a solve that failed, diverged, stopped at its cap or
moved the catheter more than its wall planes allow) is handed back: `mesh_step` then leaves the
state, the slots' forces and the previous velocities as it found them, and returns its code, and
`Simulation` runs the Python chain from the start (one wasted solve in ~1 % of the steps).

It runs without the GIL (``nogil``): while a step runs, the caller's other threads run Python (a
service's Zenoh callbacks take their samples instead of waiting the step out). The arrays it is
given must not be touched meanwhile; `Simulation` is not thread-safe, and the physics service
steps, resets and reads its simulation from its stepping thread only.

Kept apart from the other kernel modules so that editing it does not invalidate their cache.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim_core import _kernels_detect as DK
from sim_core import _kernels_step as SK
from sim_core.integrator import solve_newton

__all__ = ["mesh_step", "DONE", "FAILED", "DIVERGED", "TOO_FAST", "REDO"]

#: `mesh_step` codes: done; the solve failed (singular, not finite, infeasible); the result was not
#: finite; a node moved faster than ``max_speed``; the step is to be redone in sub-steps
DONE, FAILED, DIVERGED, TOO_FAST, REDO = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy")
def _handed_back(code):
    """`mesh_step`'s return for a step it hands back: the code, no contacts, no detection."""
    none_f = np.empty((0, 3))
    none_i = np.empty(0, np.int64)
    none_1 = np.empty(0)
    return code, 0, none_f, (np.inf, 0, none_i, none_i, none_1, none_f, none_f, none_f, none_f, none_1, none_1,
                             none_1, none_1, none_i)


@njit(cache=True, nogil=True, error_model="numpy")
def mesh_step(s_p, s_R, s_v, s_w, st_p, st_R, st_v, st_w, sv_p, sv_R, sv_v, sv_w, g_p, g_R, g_v, g_w,
              v_prev, w_prev, vp0, wp0, lag_normal, lag0, p_target, R_target, dt, follow, smooth, dp0, shift,
              f_ext, f_user, gravity, mass, inertia, l0, Cg, Ck, gam0, kap0, alpha, beta,
              c_elem, c_sub, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, c_force, radius,
              mu, kappa_factor, ghat, eps, max_iter, tol_x, tol_r, max_rot_step, max_dx_step, max_backtracks,
              freeze_distance, chord_below, grad, band, kn, chol, dq, tmp, nm, mm, dxw, dthb, dthw, resid, info,
              max_speed, wrench_resid, wrench_R, max_motion, *detect_args):
    """The step (see the module docstring). Arrays ``s_*`` are the state, ``st_*`` the step's start,
    ``sv_*`` the solve's saved state, ``g_*`` the guess; ``lag0``, ``vp0``, ``wp0`` receive the
    slots' forces and previous velocities at the start; the rest are the arguments of
    `SK.prepare_guess`, `solve_newton`, `SK.finish_solve` and `SK.keep_outputs` as `Simulation`
    passes them for a dynamic step in a vessel, and ``detect_args`` those of `DK.detect_mesh`
    after the positions (`Simulation._detect_mesh_args`).

    Returns (code, active contacts, the contact forces' copy, `DK.detect_mesh`'s outputs); with a
    code other than DONE the rest are empty and nothing of the caller's changed (but the work
    arrays, the guess, the saved state and the constraints' forces, which the Python chain
    overwrites)."""
    SK.copy_state(st_p, st_R, st_v, st_w, s_p, s_R, s_v, s_w)
    lag0[:] = lag_normal
    SK.copy_state(sv_p, sv_R, sv_v, sv_w, s_p, s_R, s_v, s_w)
    SK.prepare_guess(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, p_target, R_target, False, dt,
                     c_elem, c_s, c_n, c_gap, c_off, dp0, shift, tmp, follow, max_dx_step, v_prev, w_prev, smooth)
    SK.fill_loads(f_ext, 1.0, mass, gravity, f_user)
    ok = solve_newton(g_p, g_R, s_p, s_R, s_v, s_w, mass, inertia, f_ext, l0, Cg, Ck, gam0, kap0, dt, alpha, beta,
                      False, 1, c_elem, c_s, c_n, c_t1, c_t2, c_gap, c_off, c_lag, c_kap, c_twin, c_force, radius,
                      mu, kappa_factor, ghat, eps, max_iter, tol_x, tol_r, max_rot_step, max_dx_step,
                      max_backtracks, freeze_distance, chord_below,
                      grad, band, kn, chol, dq, tmp, nm, mm, dxw, dthb, dthw, resid, info)
    if not ok:
        return _handed_back(FAILED)
    vp0[:, :] = v_prev
    wp0[:, :] = w_prev
    status, vmax = SK.finish_solve(g_p, g_R, g_v, g_w, s_p, s_R, s_v, s_w, v_prev, w_prev, dxw, dthb, dt,
                                   False, max_speed)
    if status != 0:  # nothing committed
        return _handed_back(DIVERGED if status == 1 else TOO_FAST)
    active, force = SK.keep_outputs(resid, s_R, lag_normal, c_sub, c_force, wrench_resid, wrench_R)
    moved = DK.step_motion(s_p, sv_p, dthb, radius)
    if moved > max_motion or info[1] == 0.0:
        SK.copy_state(s_p, s_R, s_v, s_w, st_p, st_R, st_v, st_w)
        lag_normal[:] = lag0
        v_prev[:, :] = vp0
        w_prev[:, :] = wp0
        return _handed_back(REDO)
    return DONE, active, force, DK.detect_mesh(s_p, *detect_args)
