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
from scipy.linalg.lapack import dposv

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
        self._scale_col = self.scale[:, None].copy()
        self._eye6 = np.eye(6)
        self._winv_free = np.empty(n)
        self._dq = np.empty(n)

    def error(self, q: np.ndarray, target: pin.SE3) -> tuple[pin.SE3, np.ndarray]:
        """FK + joint Jacobians at q; return (X_gripper_target, e (6,) local log6 error)."""
        pin.computeJointJacobians(self.model, self.data, q)
        X_W_g = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        X_err = X_W_g.actInv(target)
        return X_err, pin.log6(X_err).vector

    def solve(self, target: pin.SE3, q0: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              params: IKParams | None = None) -> tuple[np.ndarray, int, pin.SE3]:
        """Iterate from q0 (clipped into [lb, ub]).

        Returns:
            (best q, iterations, X_err = X_W_gripper(q)^-1 X_W_target).
        """
        p = params or self.params
        q = np.minimum(np.maximum(q0, lb), ub)  # = np.clip, at a third of its call overhead
        X_err, e = self.error(q, target)
        cost = _cost(e, self.scale)
        mu, it = 1.0, 0
        for it in range(1, p.max_iters + 1):
            if _reached(X_err, e, p):
                return q, it - 1, X_err
            J = pin.Jlog6(X_err.inverse()) @ pin.getFrameJacobian(self.model, self.data, self.frame_id, LOCAL)
            Js, es = J * self._scale_col, e * self.scale
            accepted = False
            while mu < 1e12:
                lam = mu * (p.damping_min + p.damping_gain * cost)
                dq = self._box_step(Js, es, lam, q, lb, ub)
                r = es - Js @ dq
                if cost - float(r @ r) <= p.stall_ratio * cost:
                    return q, it, X_err  # the linear model promises nothing: (constrained) optimum
                q_new = q + dq
                np.maximum(q_new, lb, out=q_new)  # guards round-off at the bounds
                np.minimum(q_new, ub, out=q_new)
                X_new, e_new = self.error(q_new, target)
                cost_new = _cost(e_new, self.scale)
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

    def _box_step(self, J: np.ndarray, e: np.ndarray, lam: float, q: np.ndarray,
                  lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
        """Weighted DLS step with the active set: joints leaving [lb, ub] are put on the bound."""
        winv, fixed = self._winv_free, self._dq
        winv[:] = self.winv
        fixed[:] = 0.0
        r = e
        for _ in range(q.shape[0]):
            dq = winv * (J.T @ _spd_solve((J * winv) @ J.T + lam * self._eye6, r))
            q_try = q + dq + fixed
            low, high = q_try < lb, q_try > ub
            if not (low | high).any():
                return dq + fixed
            fixed[low], fixed[high] = lb[low] - q[low], ub[high] - q[high]
            winv[low | high] = 0.0
            r = e - J @ fixed
        return fixed.copy()


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A^-1 b for the symmetric positive definite DLS matrix (LAPACK posv: ~10x less
    call overhead than numpy.linalg.solve at 6x6); falls back to a general solve."""
    _, x, info = dposv(A, b)
    return x if info == 0 else np.linalg.solve(A, b)


def _cost(e: np.ndarray, scale: np.ndarray) -> float:
    es = e * scale
    return float(es @ es)


def _reached(X_err: pin.SE3, e: np.ndarray, p: IKParams) -> bool:
    t, w = X_err.translation, e[3:]
    return bool(t @ t <= p.tol_position ** 2 and w @ w <= p.tol_rotation ** 2)
