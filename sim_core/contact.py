"""Frictional contact between the catheter (a chain of capsules) and the vessel wall.

Detection: every element is cut into `subdivisions` sub-capsules of the catheter's outer radius;
the vessel answers their clearance (signed distance of the segment to the wall minus the radius,
negative = penetrating), closest parameter t, wall point and inward normal n. Sub-capsules with a
clearance below the alarm distance are tracked; those below the contact distance become unilateral
constraints of the next step.

Solution: an interior-point (barrier) treatment of the unilateral constraints g_c >= 0 inside the
step's incremental potential (Li et al. 2020, "Incremental Potential Contact"). With the wall
linearised by its tangent plane at the detected witness point, the gap g_c = gap0 + n . dp_c is
linear in the node increments, and the step minimises

    Phi(dq) = inertia + damping + E_beam - W_ext + sum_c kappa b(g_c) + sum_c mu lambda_c f0(|u_c|)

with the barrier b(g) = -(g - ghat)^2 ln(g / ghat) on (0, ghat) (its multiplier estimate
lambda_c = -kappa b'(g_c) >= 0 is the normal force, N) and IPC's smoothed Coulomb potential f0 of
the tangential slip u_c of the catheter's *surface* point over the step (includes the section's
rotation, so twisting friction reaches the base torque), with the normal force lagged by one step.
The line search never lets a gap reach zero (exact continuous collision check, the gap being
linear), so the catheter cannot tunnel. Each contact adds a rank-1..3 term to the 12x12 block of
its element's two nodes, so the system keeps the block-tridiagonal band: a step costs
O(nodes + contacts), independent of how many contacts are active.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

__all__ = ["ContactSet", "contact_terms", "max_feasible_step", "tangent_basis"]



@dataclass
class ContactSet:
    """Constraints of one step (structure of arrays, k contacts). Units: m, N.

    elem: element index; sub: sub-capsule slot (elem * subdivisions + k); s: parameter along the
    element in [0, 1]; point: wall point (world); normal/t1/t2: contact frame (world, normal into the
    lumen); gap0: clearance at detection (m); off: barrier origin (m, <= 0); lag: normal force of the previous step (N),
    the friction cone radius / mu; twin: -w for a constraint that stands for w identical ones, the
    index of that one for the others (`contact_terms`); force: (normal, friction t1, friction t2)
    on the catheter (N).
    """

    elem: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sub: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    point: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    t1: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    t2: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    gap0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    off: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kappa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lag: np.ndarray = field(default_factory=lambda: np.zeros(0))
    twin: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    force: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def size(self) -> int:
        """Number of constraints k."""
        return int(self.elem.shape[0])


def tangent_basis(normal: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal tangents (k,3) for normals (k,3): t1 = n x axis (circumferential), t2 = t1 x n.

    Falls back to a fixed helper direction where the axis is parallel to the normal.
    """
    normal = np.ascontiguousarray(normal, dtype=np.float64)
    axis = np.ascontiguousarray(np.broadcast_to(axis, normal.shape), dtype=np.float64)
    t1, t2 = np.empty_like(normal), np.empty_like(normal)
    _tangent_basis(normal, axis, t1, t2)
    return t1, t2


@njit(cache=True, error_model="numpy")
def _tangent_basis(n, axis, t1, t2):
    for i in range(n.shape[0]):
        x = n[i, 1] * axis[i, 2] - n[i, 2] * axis[i, 1]
        y = n[i, 2] * axis[i, 0] - n[i, 0] * axis[i, 2]
        z = n[i, 0] * axis[i, 1] - n[i, 1] * axis[i, 0]
        norm = math.sqrt(x * x + y * y + z * z)
        if norm < 1e-9:  # axis parallel to the normal: a fixed helper direction instead
            hx, hy, hz = (1.0, 0.0, 0.0) if abs(n[i, 0]) < 0.9 else (0.0, 1.0, 0.0)
            x = n[i, 1] * hz - n[i, 2] * hy
            y = n[i, 2] * hx - n[i, 0] * hz
            z = n[i, 0] * hy - n[i, 1] * hx
            norm = math.sqrt(x * x + y * y + z * z)
        x, y, z = x / norm, y / norm, z / norm
        t1[i, 0], t1[i, 1], t1[i, 2] = x, y, z
        t2[i, 0] = y * n[i, 2] - z * n[i, 1]
        t2[i, 1] = z * n[i, 0] - x * n[i, 2]
        t2[i, 2] = x * n[i, 1] - y * n[i, 0]


@njit(cache=True, error_model="numpy", inline="always")
def _rows(R, i, j, s, e, nrm, r, row):
    """Jacobian row (12,) of the surface-point displacement along e for a contact on element (i, j)."""
    w0 = r * (e[1] * nrm[2] - e[2] * nrm[1])
    w1 = r * (e[2] * nrm[0] - e[0] * nrm[2])
    w2 = r * (e[0] * nrm[1] - e[1] * nrm[0])
    for k in range(3):
        row[k] = (1.0 - s) * e[k]
        row[3 + k] = (1.0 - s) * (R[i, 0, k] * w0 + R[i, 1, k] * w1 + R[i, 2, k] * w2)
        row[6 + k] = s * e[k]
        row[9 + k] = s * (R[j, 0, k] * w0 + R[j, 1, k] * w1 + R[j, 2, k] * w2)


@njit(cache=True, error_model="numpy", inline="always")
def _barrier(g, ghat):
    """b(g) = -(g - ghat)^2 ln(g / ghat) for 0 < g < ghat (else 0), and b', b''."""
    if g >= ghat:
        return 0.0, 0.0, 0.0
    d = g - ghat
    lg = math.log(g / ghat)
    return -d * d * lg, -2.0 * d * lg - d * d / g, -2.0 * lg - 4.0 * d / g + d * d / (g * g)


@njit(cache=True, error_model="numpy", inline="always")
def _friction(y, eps):
    """Smoothed Coulomb: potential f0(y), force factor f1(y) and f1'(y) for a slip length y (m)."""
    if y >= eps:
        return y, 1.0, 0.0
    return y * y / eps - y * y * y / (3.0 * eps * eps) + eps / 3.0, 2.0 * y / eps - y * y / (eps * eps), \
        2.0 / eps - 2.0 * y / (eps * eps)


@njit(cache=True, error_model="numpy", inline="always")
def _surface_displacement(i, j, sc, n, radius, dxw, dthw, dp):
    """Displacement (m) of the catheter surface point -r n of a contact on element (i, j) at s."""
    r0 = (1.0 - sc) * dthw[i, 0] + sc * dthw[j, 0]
    r1 = (1.0 - sc) * dthw[i, 1] + sc * dthw[j, 1]
    r2 = (1.0 - sc) * dthw[i, 2] + sc * dthw[j, 2]
    for a in range(3):
        dp[a] = (1.0 - sc) * dxw[i, a] + sc * dxw[j, a]
    dp[0] += -radius * (r1 * n[2] - r2 * n[1])
    dp[1] += -radius * (r2 * n[0] - r0 * n[2])
    dp[2] += -radius * (r0 * n[1] - r1 * n[0])


@njit(cache=True, error_model="numpy")
def contact_terms(elem, s, nrm, t1, t2, gap0, off, lam_lag, kap_c, twin, radius, mu, kappa, ghat, eps,
                  R, dxw, dthw, resid, band, assemble, force_out):
    """Contact potential (J); adds the contact forces to the residual and (if assemble) the
    Hessian to the lower band. Returns +inf if a gap is not positive (infeasible iterate).

    Per contact: gap g = gap0 + n . dp (linearised wall plane), barrier kc b(g - off) with
    kc = max(kappa, kap_c) (kap_c ~ 2 lambda_lag / ghat: the last force is reached mid-barrier) on
    (off, ghat) with off = min(0, gap0 - ghat/10) (so a detected penetration is pushed back out);
    friction mu lambda_lag f0(|u_t|) with the tangential slip u_t of the surface point over the step.
    force_out (k,3) = (normal force, friction t1, friction t2) on the catheter (N).

    twin (k,): -w for a constraint standing for w identical ones (every input equal: the rows of
    a sub-capsule witness at its start and of the boundary point there, `twin_constraints`),
    the index of that constraint (earlier in the set) for each of the others, which take its
    forces; its terms count w times (w = 1: the arithmetic of a lone constraint, bit for bit).
    """
    k = elem.shape[0]
    rows = np.empty((3, 12))
    hr, ht1, ht2 = np.empty(12), np.empty(12), np.empty(12)
    dp = np.empty(3)
    fw = np.empty(3)
    phi = 0.0
    for c in range(k):
        i = elem[c]
        j = i + 1
        sc = s[c]
        n = nrm[c]
        tw = twin[c]
        if tw >= 0:  # an identical constraint earlier in the set has the terms of both
            force_out[c, 0] = force_out[tw, 0]
            force_out[c, 1] = force_out[tw, 1]
            force_out[c, 2] = force_out[tw, 2]
            continue
        w = -float(tw)
        cf = mu * lam_lag[c]
        if cf == 0.0:
            # no friction and (usually: most constraints are within the constraint distance but
            # not the barrier's) no barrier: the gap takes the translations only (the surface
            # point's rotation -r (dth x n) is normal to n), and clearly past the barrier's end the
            # constraint adds nothing (the full path below gives zero terms there, bit for bit)
            gt = gap0[c] - off[c]
            for a in range(3):
                gt += n[a] * ((1.0 - sc) * dxw[i, a] + sc * dxw[j, a])
            if gt > (ghat - off[c]) * (1.0 + 1e-9):
                force_out[c, 0] = 0.0
                force_out[c, 1] = 0.0
                force_out[c, 2] = 0.0
                continue
        _surface_displacement(i, j, sc, n, radius, dxw, dthw, dp)
        # barrier variable measured from off[c] <= 0 (a penetration found at detection is pushed out)
        g = gap0[c] + n[0] * dp[0] + n[1] * dp[1] + n[2] * dp[2] - off[c]
        if not g > 0.0:
            return math.inf
        b, db, ddb = _barrier(g, ghat - off[c])
        kc = max(kappa, kap_c[c])
        fn = -kc * db
        phi += w * (kc * b)
        u1 = t1[c, 0] * dp[0] + t1[c, 1] * dp[1] + t1[c, 2] * dp[2]
        u2 = t2[c, 0] * dp[0] + t2[c, 1] * dp[1] + t2[c, 2] * dp[2]
        y = math.sqrt(u1 * u1 + u2 * u2)
        f0, f1, df1 = _friction(y, eps)
        phi += w * (cf * f0)
        # friction force on the catheter: -cf f1(y) u/|u|  (f1(y)/y -> 2/eps as y -> 0)
        fy = f1 / y if y > 1e-300 else 2.0 / eps
        ft1 = -cf * fy * u1
        ft2 = -cf * fy * u2
        force_out[c, 0] = fn
        force_out[c, 1] = ft1
        force_out[c, 2] = ft2
        if fn == 0.0 and cf == 0.0:
            continue
        o = 6 * i
        # the rows are linear in their direction: the residual takes the row of the total force
        # F = fn n + ft1 t1 + ft2 t2 (one row instead of three weighted ones)
        for a in range(3):
            fw[a] = w * (fn * n[a] + ft1 * t1[c, a] + ft2 * t2[c, a])
        _rows(R, i, j, sc, fw, n, radius, hr)
        for a in range(12):
            resid[o + a] -= hr[a]
        if not assemble:
            continue
        _rows(R, i, j, sc, n, n, radius, rows[0])
        hn = w * kc * ddb
        if cf == 0.0:
            # no friction (a facet-neighbour plane, a row new to contact): the normal part alone,
            # the same sums as below without their two zero products
            for a in range(12):
                hr[a] = hn * rows[0, a]
            for a in range(12):
                r0a = rows[0, a]
                for bb in range(a + 1):
                    band[o + a, a - bb] += r0a * hr[bb]
            continue
        _rows(R, i, j, sc, t1[c], n, radius, rows[1])
        _rows(R, i, j, sc, t2[c], n, radius, rows[2])
        # friction Hessian cf [f1' e e^T + f1/y (I - e e^T)], e = u/|u|
        cw = w * cf
        h11 = cw * fy
        h22 = cw * fy
        h12 = 0.0
        if y > 1e-300:
            e1 = u1 / y
            e2 = u2 / y
            d = cw * (df1 - fy)
            h11 += d * e1 * e1
            h22 += d * e2 * e2
            h12 = d * e1 * e2
        # hn r0 r0^T + [r1 r2] [[h11, h12], [h12, h22]] [r1 r2]^T = r0 (hn r0)^T + r1 ht1^T + r2 ht2^T
        # with ht1 = h11 r1 + h12 r2, ht2 = h12 r1 + h22 r2: three products per entry instead of seven
        for a in range(12):
            hr[a] = hn * rows[0, a]
            ht1[a] = h11 * rows[1, a] + h12 * rows[2, a]
            ht2[a] = h12 * rows[1, a] + h22 * rows[2, a]
        for a in range(12):
            r0a, r1a, r2a = rows[0, a], rows[1, a], rows[2, a]
            for bb in range(a + 1):
                band[o + a, a - bb] += r0a * hr[bb] + r1a * ht1[bb] + r2a * ht2[bb]
    return phi


@njit(cache=True, error_model="numpy")
def max_feasible_step(elem, s, nrm, gap0, off, radius, dxw, dthw, dq):
    """Largest step fraction (<= 1) along dq keeping every linearised gap positive (the gap is
    linear in the node translations, so this is an exact continuous collision check)."""
    alpha = 1.0
    dp = np.empty(3)
    for c in range(elem.shape[0]):
        i = elem[c]
        j = i + 1
        sc = s[c]
        n = nrm[c]
        dg = 0.0
        for a in range(3):
            dg += n[a] * ((1.0 - sc) * dq[6 * i + a] + sc * dq[6 * j + a])
        if dg < 0.0:  # a closing gap (the gap itself is needed only then)
            _surface_displacement(i, j, sc, n, radius, dxw, dthw, dp)
            g = gap0[c] + n[0] * dp[0] + n[1] * dp[1] + n[2] * dp[2] - off[c]
            alpha = min(alpha, 0.9 * g / (-dg))
    return alpha
