"""Damped-least-squares inverse kinematics with joint weights and box limits.

The solver is a Levenberg-Marquardt iteration on the 6-D pose error
``e = log6(X_W_gripper(q)^-1 X_W_target)`` (gripper frame, linear part in m, angular part
in rad):

    J_e = Jlog6(X_err^-1) J_gripper(q)                        (d e / d q, up to sign)
    dq  = W^-1 J_e^T (J_e W^-1 J_e^T + lambda I)^-1 S e        (weighted DLS)
    lambda = mu (lambda_min + gain |S e|^2)                    (Sugihara 2011, adaptive)

``W = diag(weights)`` is the joint cost: a cheap joint (small weight) takes the larger
share of any motion it can produce, which is how the catheter drive joints take the motion
along and about the catheter axis. ``S = diag(1, 1, 1, L, L, L)`` makes a rotation error
of 1 rad count like L metres. The error-dependent damping keeps the step bounded near
singularities and for unreachable targets; ``mu`` grows when a step would increase the
error (the step is rejected) and shrinks when it decreases it.

Box limits ``lb <= q <= ub`` (the joint position limits) are enforced by an active set
inside each step: a joint whose update would leave the box is set on its bound and removed
from the free set, and the step is re-solved for the remaining joints. The iterate
therefore never leaves the box, and an unreachable target ends on the nearest reachable
pose (in the metric ``|S e|``) with ``converged=False``. (The per-call velocity limit is
applied by `CatheterRobot.ik` afterwards, by scaling the whole step uniformly.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

LOCAL = pin.ReferenceFrame.LOCAL


@dataclass(frozen=True)
class IKParams:
    """Solver settings.

    Attributes:
        max_iters: iteration cap per call.
        tol_position: convergence threshold on |p_target - p_gripper|, m.
        tol_rotation: convergence threshold on the rotation angle between target and gripper, rad.
        rotation_length: L of the task scaling S: 1 rad of rotation error weighs like L metres, m.
        damping_min: lambda floor (regularises exact singularities), m^2.
        damping_gain: lambda gain on the squared scaled error, 1.
        stall_ratio: stop (not converged) when a step lowers |S e|^2 (predicted by the linear model,
            or achieved) by less than this fraction.
    """

    max_iters: int = 100
    tol_position: float = 1e-8
    tol_rotation: float = 1e-7
    rotation_length: float = 0.1
    damping_min: float = 1e-10
    damping_gain: float = 1.0
    stall_ratio: float = 1e-10


@dataclass(frozen=True)
class IKResult:
    """Outcome of one `CatheterRobot.ik` call.

    Attributes:
        q: joint positions (n,), m or rad per joint; always within the limits it was given.
        converged: True when the target pose was reached within the tolerances.
        position_error: |p_target - p_gripper(q)|, m.
        rotation_error: rotation angle between target and gripper(q) orientations, rad.
        iterations: solver iterations used.
        clip_reason: "" when converged; otherwise "velocity_limit" (a joint is held by the
            per-call velocity box: the target is reachable later), "joint_limit" (a joint
            sits on a position limit) or "unreachable" (out of the workspace / singular).
    """

    q: np.ndarray
    converged: bool
    position_error: float
    rotation_error: float
    iterations: int = 0
    clip_reason: str = ""


class DLSSolver:
    """Weighted, box-constrained DLS on one frame of a Pinocchio model.

    Holds preallocated work arrays; one solver per `pin.Data` (not thread-safe).
    """

    def __init__(self, model: pin.Model, data: pin.Data, frame_id: int, weights: np.ndarray,
                 params: IKParams) -> None:
        self.model, self.data, self.frame_id, self.params = model, data, frame_id, params
        n = model.nv
        self.winv = 1.0 / np.asarray(weights, dtype=float)
        self.scale = np.array([1.0, 1.0, 1.0] + [params.rotation_length] * 3)
        self._scale2 = [float(v) ** 2 for v in self.scale]  # for `_cost` on plain floats
        self._scale_col = self.scale[:, None].copy()
        # load (or compile, once per machine: numba's cache) the step kernel now, not on the first
        # tick; with read-only bounds, as CatheterRobot passes its limits (a numba type of their own)
        lo, hi = np.full(n, -1.0), np.full(n, 1.0)
        lo.flags.writeable = hi.flags.writeable = False
        _box_step(np.zeros((6, n)), np.zeros(6), 1.0, np.zeros(n), lo, hi, self.winv)

    def error(self, q: np.ndarray, target: pin.SE3) -> tuple[pin.SE3, np.ndarray]:
        """FK + joint Jacobians at q; return (X_gripper_target, e (6,) local log6 error)."""
        pin.computeJointJacobians(self.model, self.data, q)
        X_W_g = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        X_err = X_W_g.actInv(target)
        return X_err, pin.log6(X_err).vector

    def solve(self, target: pin.SE3, q0: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              params: IKParams | None = None, first: tuple[pin.SE3, np.ndarray] | None = None
              ) -> tuple[np.ndarray, int, pin.SE3]:
        """Iterate from q0 (clipped into [lb, ub]).

        ``first``: `error` (q0, target) as the caller just computed it, q0 within [lb, ub] and
        ``data`` still holding q0's Jacobians; it is then not computed again.

        Returns:
            (best q, iterations, X_err = X_W_gripper(q)^-1 X_W_target).
        """
        p = params or self.params
        q = np.minimum(np.maximum(q0, lb), ub)  # = np.clip, at a third of its call overhead
        X_err, e = first if first is not None else self.error(q, target)
        cost = _cost(e, self._scale2)
        mu, it = 1.0, 0
        for it in range(1, p.max_iters + 1):
            if _reached(X_err, e, p):
                return q, it - 1, X_err
            J = pin.Jlog6(X_err.inverse()) @ pin.getFrameJacobian(self.model, self.data, self.frame_id, LOCAL)
            Js, es = J * self._scale_col, e * self.scale
            accepted = False
            while mu < 1e12:
                lam = mu * (p.damping_min + p.damping_gain * cost)
                dq = _box_step(Js, es, lam, q, lb, ub, self.winv)
                r = es - Js @ dq
                if cost - float(r @ r) <= p.stall_ratio * cost:
                    return q, it, X_err  # the linear model promises nothing: (constrained) optimum
                q_new = q + dq
                np.maximum(q_new, lb, out=q_new)  # guards round-off at the bounds
                np.minimum(q_new, ub, out=q_new)
                X_new, e_new = self.error(q_new, target)
                cost_new = _cost(e_new, self._scale2)
                if cost_new < cost:
                    accepted = True
                    break
                mu *= 10.0
            if not accepted:
                return q, it, X_err
            stalled = cost - cost_new < p.stall_ratio * cost
            q, X_err, e, cost, mu = q_new, X_new, e_new, cost_new, max(mu / 10.0, 1.0)
            if stalled:
                return q, it, X_err
        return q, it, X_err


@njit(cache=True)
def _box_step(J, e, lam, q, lb, ub, winv_all):  # noqa: ANN001, ANN202 -- numba kernel
    """Weighted DLS step with the active set, compiled: dq = W^-1 J^T (J W^-1 J^T + lam I)^-1 r over the free
    joints; a joint whose update would leave [lb, ub] is put on its bound and dropped, and the step
    re-solved (at most n times). For 7 joints this is a few hundred multiply-adds: compiled, a
    fraction of the call overhead of the numpy expressions it replaces."""
    m, n = J.shape
    winv = winv_all.copy()
    fixed = np.zeros(n)
    r = e.copy()
    A = np.empty((m, m))
    x = np.empty(m)
    dq = np.zeros(n)
    for _ in range(n):
        for a in range(m):
            for b in range(a + 1):
                acc = 0.0
                for k in range(n):
                    acc += J[a, k] * winv[k] * J[b, k]
                A[a, b] = acc
                A[b, a] = acc
            A[a, a] += lam
        _spd_solve_small(A, r, x)
        out = False
        for k in range(n):
            acc = 0.0
            for a in range(m):
                acc += J[a, k] * x[a]
            dq[k] = winv[k] * acc
            q_try = q[k] + dq[k] + fixed[k]
            if q_try < lb[k] or q_try > ub[k]:
                out = True
        if not out:
            return dq + fixed
        for k in range(n):
            q_try = q[k] + dq[k] + fixed[k]
            if q_try < lb[k]:
                fixed[k] = lb[k] - q[k]
                winv[k] = 0.0
            elif q_try > ub[k]:
                fixed[k] = ub[k] - q[k]
                winv[k] = 0.0
        for a in range(m):
            acc = 0.0
            for k in range(n):
                acc += J[a, k] * fixed[k]
            r[a] = e[a] - acc
    return fixed.copy()


@njit(cache=True)
def _spd_solve_small(A, b, x):  # noqa: ANN001, ANN202 -- numba kernel
    """x = A^-1 b for the small symmetric positive definite DLS matrix (Cholesky); Gaussian
    elimination with partial pivoting if a pivot is not positive (singular J, tiny damping)."""
    m = A.shape[0]
    L = np.zeros((m, m))
    spd = True
    for j in range(m):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            spd = False
            break
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    if spd:
        for i in range(m):  # L y = b
            v = b[i]
            for k in range(i):
                v -= L[i, k] * x[k]
            x[i] = v / L[i, i]
        for i in range(m - 1, -1, -1):  # L^T x = y
            v = x[i]
            for k in range(i + 1, m):
                v -= L[k, i] * x[k]
            x[i] = v / L[i, i]
        return
    M = A.copy()
    y = b.copy()
    for j in range(m):
        piv = j
        for i in range(j + 1, m):
            if abs(M[i, j]) > abs(M[piv, j]):
                piv = i
        if piv != j:
            for k in range(m):
                M[j, k], M[piv, k] = M[piv, k], M[j, k]
            y[j], y[piv] = y[piv], y[j]
        for i in range(j + 1, m):
            f = M[i, j] / M[j, j] if M[j, j] != 0.0 else 0.0
            for k in range(j, m):
                M[i, k] -= f * M[j, k]
            y[i] -= f * y[j]
    for i in range(m - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, m):
            v -= M[i, k] * x[k]
        x[i] = v / M[i, i] if M[i, i] != 0.0 else 0.0


def _cost(e: np.ndarray, scale2: list[float]) -> float:
    """|S e|^2 (``scale2``: the squared diagonal of S), on plain floats: a 6-vector's numpy
    products and dot cost ~3x the arithmetic, and this runs twice a tick."""
    e0, e1, e2, e3, e4, e5 = e.tolist()
    s0, s1, s2, s3, s4, s5 = scale2
    return s0 * e0 * e0 + s1 * e1 * e1 + s2 * e2 * e2 + s3 * e3 * e3 + s4 * e4 * e4 + s5 * e5 * e5


def _reached(X_err: pin.SE3, e: np.ndarray, p: IKParams) -> bool:
    tx, ty, tz = X_err.translation.tolist()
    _, _, _, wx, wy, wz = e.tolist()
    return (tx * tx + ty * ty + tz * tz <= p.tol_position ** 2
            and wx * wx + wy * wy + wz * wz <= p.tol_rotation ** 2)
