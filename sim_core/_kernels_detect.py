"""Compiled glue of `Simulation`: the detection rows, their Verlet skin, the constraint selection
and the facet-neighbour probes around the vessel's own (compiled) queries; and the step's
bookkeeping (the predictor's gap test, the deep-penetration scan, the active-contact outputs).

Rows (R = 2 k m + 1 for k tested elements of m sub-capsules each): rows 0..km-1 are the
sub-capsules (the wall answers the witness point where each is closest), rows km..2km-1 the fixed
points at the sub-capsule starts (degenerate capsules), row 2km the tip. Each row has an element,
a parameter offset ``sa`` (the sub-capsule start, in [0, 1)) and a contact slot: ``e m + j`` for a
sub-capsule, ``(n - 1) m + e m + j`` for a boundary point, ``2 (n - 1) m`` for the tip; the slot
carries the row's normal force from one step to the next (friction, barrier stiffness).

Units m, world frame. Every kernel writes into arrays it is given or returns fresh ones; the
arithmetic follows the numpy expressions it replaced term by term.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_core._kernels_geometry import query_capsules, query_points
from sim_core.analytic_vessels import _sheath_capsules
from sim_core.contact import _tangent_basis

__all__ = ["capsule_rows", "behind_inlet", "skin_update", "select_rows", "neighbour_probes",
           "plan_row_queries", "store_row_answers", "answer_mesh_rows", "mesh_neighbour_planes", "detect_mesh", "unique_probe_rows", "expand_probe_rows", "neighbour_planes", "plane_gaps", "append_planes", "predictor_closes_gap", "any_below",
           "active_contacts", "step_motion", "twin_constraints"]


@njit(cache=True, error_model="numpy")
def capsule_rows(p, elems, m, a, b, row_e, row_sa, row_slot):
    """Fill the R = 2 k m + 1 detection rows of elements ``elems`` (capsule ends a, b; a
    sub-capsule ends exactly where the next one of the chain starts)."""
    k = elems.shape[0]
    n_slots = (p.shape[0] - 1) * m
    km = k * m
    r = 0
    for ii in range(k):
        e = elems[ii]
        for j in range(m):
            sa = j / m
            sb = (j + 1) / m
            for c in range(3):
                d = p[e + 1, c] - p[e, c]
                a[r, c] = p[e, c] + sa * d
                # the next sub-capsule's start, bit for bit (its element's next node at the end):
                # the capsule query takes a chain's shared end sample once, and a boundary point
                # answered from it is the same whichever of the two capsules was queried
                b[r, c] = p[e, c] + sb * d if j + 1 < m else p[e + 1, c]
                a[km + r, c] = a[r, c]
                b[km + r, c] = a[r, c]
            row_e[r] = e
            row_e[km + r] = e
            row_sa[r] = sa
            row_sa[km + r] = sa
            row_slot[r] = e * m + j
            row_slot[km + r] = n_slots + e * m + j
            r += 1
    t = 2 * km
    for c in range(3):
        a[t, c] = p[p.shape[0] - 1, c]
        b[t, c] = p[p.shape[0] - 1, c]
    row_e[t] = p.shape[0] - 2
    row_sa[t] = 1.0
    row_slot[t] = 2 * n_slots


@njit(cache=True, error_model="numpy")
def behind_inlet(a, b, p_in, d, limit, out):
    """out[r] = the midpoint of row r lies less than ``limit`` past the inlet plane (p_in, d)."""
    for r in range(a.shape[0]):
        s = 0.0
        for c in range(3):
            s += (0.5 * (a[r, c] + b[r, c]) - p_in[c]) * d[c]
        out[r] = s < limit


@njit(cache=True, error_model="numpy")
def skin_update(p, p_last, row_e, clear, acc, behind, behind_last, threshold, need):
    """Verlet skin: add each row's motion bound since the last call (the larger displacement of its
    element's two nodes) to ``acc``; a row needs a query when its cached clearance minus that bound
    is below ``threshold`` or it crossed the inlet's test boundary. Updates p_last and behind_last;
    returns the indices of the rows to query."""
    n = p.shape[0]
    disp = np.empty(n)
    for i in range(n):
        dx, dy, dz = p[i, 0] - p_last[i, 0], p[i, 1] - p_last[i, 1], p[i, 2] - p_last[i, 2]
        disp[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
        p_last[i, 0], p_last[i, 1], p_last[i, 2] = p[i, 0], p[i, 1], p[i, 2]
    count = 0
    for r in range(row_e.shape[0]):
        e = row_e[r]
        acc[r] += max(disp[e], disp[e + 1])
        need[r] = clear[r] - acc[r] < threshold or behind[r] != behind_last[r]
        behind_last[r] = behind[r]
        count += need[r]
    idx = np.empty(count, np.int64)
    k = 0
    for r in range(row_e.shape[0]):
        if need[r]:
            idx[k] = r
            k += 1
    return idx


@njit(cache=True, error_model="numpy")
def plan_row_queries(idx, behind, km, derive):
    """Split the rows ``idx`` (ascending) to answer into the wall's and the introducer's queries.

    Returns (ahead, back, derived, source): ``ahead`` the rows the vessel answers, ``back`` those
    behind the inlet (the introducer answers them), and, with ``derive``, the boundary-point rows
    (km + j) that the vessel's query of their own sub-capsule (row j, also in ``ahead``) answers
    from its first sample (`Vessel.query_capsules` with ``start``): ``derived`` those point rows,
    ``source`` the position of their sub-capsule in ``ahead``. The point at a sub-capsule's start
    is the sample its capsule query takes first, so querying it again cost a fifth of the
    detection. A point row whose sub-capsule is not queried now, or either of them behind the
    inlet, is queried itself.
    """
    n = idx.shape[0]
    pos = np.full(km, -1, np.int64)  # position in `ahead` of each queried sub-capsule
    ahead = np.empty(n, np.int64)
    back = np.empty(n, np.int64)
    derived = np.empty(n, np.int64)
    source = np.empty(n, np.int64)
    ia = 0
    ib = 0
    idr = 0
    for k in range(n):  # ascending: a sub-capsule (row j < km) comes before its point (km + j)
        r = idx[k]
        if behind[r]:
            back[ib] = r
            ib += 1
        elif derive and km <= r < 2 * km and pos[r - km] >= 0:
            derived[idr] = r
            source[idr] = pos[r - km]
            idr += 1
        else:
            if r < km:
                pos[r] = ia
            ahead[ia] = r
            ia += 1
    ahead, back, derived, source = ahead[:ia].copy(), back[:ib].copy(), derived[:idr].copy(), source[:idr].copy()
    return ahead, back, derived, source


@njit(cache=True, error_model="numpy")
def store_row_answers(rows, q_clear, q_t, q_point, q_normal, derived, source, s_sd, s_closest, s_normal,
                      radius, clear, t, point, normal, acc):
    """Write the answers of the queried ``rows`` and of the ``derived`` point rows (their
    sub-capsule's start sample ``s_*`` at position ``source``: clearance = signed distance - radius,
    t = 0) into the row arrays; their motion bound ``acc`` restarts (a zero-size ``acc``: none)."""
    keep = acc.shape[0] == clear.shape[0]
    for k in range(rows.shape[0]):
        r = rows[k]
        clear[r] = q_clear[k]
        t[r] = q_t[k]
        for c in range(3):
            point[r, c] = q_point[k, c]
            normal[r, c] = q_normal[k, c]
        if keep:
            acc[r] = 0.0
    for k in range(derived.shape[0]):
        r = derived[k]
        j = source[k]
        clear[r] = s_sd[j] - radius
        t[r] = 0.0
        for c in range(3):
            point[r, c] = s_closest[j, c]
            normal[r, c] = s_normal[j, c]
        if keep:
            acc[r] = 0.0


@njit(cache=True, error_model="numpy")
def _gather(x, rows):
    out = np.empty((rows.shape[0], 3))
    for k in range(rows.shape[0]):
        for c in range(3):
            out[k, c] = x[rows[k], c]
    return out


@njit(cache=True, error_model="numpy")
def answer_mesh_rows(a, b, rows, behind, km, derive, sh_start, sh_d, sh_length, sh_radius, radius,
                     R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell, nbk, block_of, cell_start,
                     cand, cand_d, pad, max_step, refine_below, clear, t_out, point, normal, acc):
    """`Simulation._answer_rows` for a mesh vessel (its proximity field's arrays and pose R, t)
    and a straight introducer sheath (start, direction, length, lumen radius), in one call: the
    same queries and answers as through `StraightSheath.query_capsules` and
    `Vessel.query_capsules` (with ``start`` when ``derive``), without their Python wrappers."""
    ahead, back, derived, source = plan_row_queries(rows, behind, km, derive)
    none_i = np.empty(0, np.int64)
    none_1 = np.empty(0)
    none_3 = np.empty((0, 3))
    nq = back.shape[0]
    if nq:
        qc, qt, qp, qn = np.empty(nq), np.empty(nq), np.empty((nq, 3)), np.empty((nq, 3))
        _sheath_capsules(_gather(a, back), _gather(b, back), sh_start, sh_d, sh_length, sh_radius, radius,
                         qc, qt, qp, qn)
        store_row_answers(back, qc, qt, qp, qn, none_i, none_i, none_1, none_3, none_3, radius,
                          clear, t_out, point, normal, acc)
    nq = ahead.shape[0]
    if nq:
        qc, qt, qp, qn = np.empty(nq), np.empty(nq), np.empty((nq, 3)), np.empty((nq, 3))
        ns = nq if derived.shape[0] else 0
        s_sd, s_cl, s_n = np.empty(ns), np.empty((ns, 3)), np.empty((ns, 3))
        query_capsules(_gather(a, ahead), _gather(b, ahead), np.full(nq, radius), R, t, tri, plane, nfeat, rim,
                       open_c, open_n, origin, h, ncell, nbk, block_of, cell_start, cand, cand_d, pad, max_step,
                       refine_below, qc, qt, qp, qn, s_sd, s_cl, s_n)
        store_row_answers(ahead, qc, qt, qp, qn, derived, source, s_sd, s_cl, s_n, radius,
                          clear, t_out, point, normal, acc)


@njit(cache=True, error_model="numpy")
def _centreline(p, e, s, out):
    """out = the centreline point at parameter s of element e."""
    for c in range(3):
        out[c] = (1.0 - s) * p[e, c] + s * p[e + 1, c]


@njit(cache=True, error_model="numpy")
def _element_axis(p, e, out):
    """out = the unit axis of element e (node e to node e + 1)."""
    dx, dy, dz = p[e + 1, 0] - p[e, 0], p[e + 1, 1] - p[e, 1], p[e + 1, 2] - p[e, 2]
    ln = math.sqrt(dx * dx + dy * dy + dz * dz)
    out[0], out[1], out[2] = dx / ln, dy / ln, dz / ln


@njit(cache=True, error_model="numpy")
def _plane_gap(x, point, normal, radius):
    """Clearance (m) of a catheter surface around centreline point x from the plane through
    ``point`` (3,) with inward ``normal`` (3,)."""
    return (normal[0] * (x[0] - point[0]) + normal[1] * (x[1] - point[1])
            + normal[2] * (x[2] - point[2])) - radius


@njit(cache=True, error_model="numpy")
def select_rows(p, clear, t, point, normal, row_e, row_sa, row_slot, n_cap, m, cdist, lag_normal):
    """Rows closer than ``cdist`` become constraints: their element, parameter along the element
    (sa + t / m for a sub-capsule's witness), wall point, normal, contact frame, clearance, slot and
    the slot's previous normal force. Also the smallest clearance of the sub-capsules (inf if none
    is finite)."""
    R = clear.shape[0]
    min_clear = math.inf
    for r in range(n_cap):
        if clear[r] < min_clear:
            min_clear = clear[r]
    k = 0
    for r in range(R):
        k += clear[r] < cdist
    elem = np.empty(k, np.int64)
    s = np.empty(k)
    pt = np.empty((k, 3))
    nrm = np.empty((k, 3))
    axis = np.empty((k, 3))
    gap = np.empty(k)
    sub = np.empty(k, np.int64)
    lag = np.empty(k)
    i = 0
    for r in range(R):
        if not clear[r] < cdist:
            continue
        e = row_e[r]
        elem[i] = e
        s[i] = row_sa[r] + t[r] / m if r < n_cap else row_sa[r]
        _element_axis(p, e, axis[i])
        for c in range(3):
            pt[i, c] = point[r, c]
            nrm[i, c] = normal[r, c]
        gap[i] = clear[r]
        sub[i] = row_slot[r]
        lag[i] = lag_normal[row_slot[r]]
        i += 1
    t1 = np.empty((k, 3))
    t2 = np.empty((k, 3))
    _tangent_basis(nrm, axis, t1, t2)
    return min_clear, elem, s, pt, nrm, t1, t2, gap, sub, lag


@njit(cache=True, error_model="numpy")
def plane_gaps(p, elem, s, point, normal, radius):
    """Clearance (m) of the catheter surface at the centreline points (elem, s) from the planes
    through ``point`` with inward ``normal``."""
    out = np.empty(elem.shape[0])
    x = np.empty(3)
    for i in range(elem.shape[0]):
        _centreline(p, elem[i], s[i], x)
        out[i] = _plane_gap(x, point[i], normal[i], radius)
    return out


@njit(cache=True, error_model="numpy")
def neighbour_probes(p, elem, s, normal, gap, max_gap, probe, p_in, d, behind_limit, use_inlet):
    """Constraints within ``max_gap`` of the wall (and, ``use_inlet``, at least ``behind_limit`` past
    the inlet plane) and their four probe points: the centreline point shifted by ``probe`` along
    +t1, -t1, +t2, -t2 of its contact frame, laid out as (4 * nn, 3) direction-major."""
    k = elem.shape[0]
    x = np.empty((k, 3))
    keep = np.zeros(k, np.bool_)
    nn = 0
    for i in range(k):
        _centreline(p, elem[i], s[i], x[i])
        ahead = True
        if use_inlet:
            a = 0.0
            for c in range(3):
                a += (x[i, c] - p_in[c]) * d[c]
            ahead = not a < behind_limit
        keep[i] = gap[i] < max_gap and ahead
        nn += keep[i]
    near = np.empty(nn, np.int64)
    j = 0
    for i in range(k):
        if keep[i]:
            near[j] = i
            j += 1
    axis = np.empty((nn, 3))
    nrm = np.empty((nn, 3))
    for j in range(nn):
        _element_axis(p, elem[near[j]], axis[j])
        for c in range(3):
            nrm[j, c] = normal[near[j], c]
    u1 = np.empty((nn, 3))
    u2 = np.empty((nn, 3))
    _tangent_basis(nrm, axis, u1, u2)
    probes = np.empty((4 * nn, 3))
    for j in range(nn):
        for c in range(3):
            xc = x[near[j], c]
            probes[j, c] = xc + probe * u1[j, c]
            probes[nn + j, c] = xc - probe * u1[j, c]
            probes[2 * nn + j, c] = xc + probe * u2[j, c]
            probes[3 * nn + j, c] = xc - probe * u2[j, c]
    return near, probes


@njit(cache=True, error_model="numpy")
def unique_probe_rows(probes, nn):
    """The probe rows (of `neighbour_probes`' layout: nn rows of 4 points, direction-major) that do
    not repeat an earlier row's four points exactly (a sub-capsule's witness at either end is a
    boundary row's point or the tip: ~a third of the rows on the insertion bench). Returns (pos (nn,): the
    unique row each row answers from, the unique rows' probes (4 nu, 3) in the same layout).
    A point query being a function of its point, answering a repeat from its first is exact."""
    order = np.argsort(probes[:nn, 0], kind="mergesort")  # stable: equal rows keep index order
    first = np.arange(nn)
    a = 0
    while a < nn:
        b = a + 1
        while b < nn and probes[order[b], 0] == probes[order[a], 0]:
            b += 1
        for i in range(a + 1, b):  # within a run of equal first coordinates (short)
            ri = order[i]
            for j in range(a, i):
                rj = order[j]
                if first[rj] != rj:
                    continue
                same = True
                for d in range(4):
                    for c in range(3):
                        if probes[d * nn + ri, c] != probes[d * nn + rj, c]:
                            same = False
                if same:
                    first[ri] = rj
                    break
        a = b
    pos = np.empty(nn, np.int64)
    nu = 0
    for j in range(nn):
        if first[j] == j:
            pos[j] = nu
            nu += 1
        else:
            pos[j] = pos[first[j]]  # first[j] < j: already numbered
    out = np.empty((4 * nu, 3))
    for j in range(nn):
        if first[j] == j:
            for d in range(4):
                for c in range(3):
                    out[d * nu + pos[j], c] = probes[d * nn + j, c]
    return pos, out


@njit(cache=True, error_model="numpy")
def expand_probe_rows(pos, q_normal, q_closest):
    """The answers of `unique_probe_rows`' probes laid out again for every row (4 nn, 3 each)."""
    nn = pos.shape[0]
    nu = q_normal.shape[0] // 4
    qn = np.empty((4 * nn, 3))
    qc = np.empty((4 * nn, 3))
    for d in range(4):
        for j in range(nn):
            for c in range(3):
                qn[d * nn + j, c] = q_normal[d * nu + pos[j], c]
                qc[d * nn + j, c] = q_closest[d * nu + pos[j], c]
    return qn, qc


@njit(cache=True, error_model="numpy")
def neighbour_planes(p, elem, s, normal, sub, near, q_normal, q_closest, cos_same, max_plane_gap, radius):
    """From the probes' answers (4 * nn rows, as laid out by `neighbour_probes`), the extra planes:
    a probe's (unit-normal) plane whose normal differs from its contact's (cos <= cos_same) and from
    the planes of the earlier probes of the same contact, and which passes within
    ``max_plane_gap`` of the contact's surface point. In contact order, then probe order.
    Returns (elem, s, point, normal, sub) of the extra planes."""
    nn = near.shape[0]
    new = np.zeros((4, nn), np.bool_)
    for j in range(4):
        for k in range(nn):
            r = j * nn + k
            q0, q1, q2 = q_normal[r, 0], q_normal[r, 1], q_normal[r, 2]
            unit = abs(math.sqrt(q0 * q0 + q1 * q1 + q2 * q2) - 1.0) <= 1e-6
            c0 = normal[near[k]]
            new[j, k] = unit and (q0 * c0[0] + q1 * c0[1] + q2 * c0[2]) <= cos_same
    for j in range(1, 4):  # one plane per direction: drop probes repeating an earlier probe's plane
        for i in range(j):
            for k in range(nn):
                if new[j, k] and new[i, k]:
                    rj, ri = j * nn + k, i * nn + k
                    dot = (q_normal[rj, 0] * q_normal[ri, 0] + q_normal[rj, 1] * q_normal[ri, 1]
                           + q_normal[rj, 2] * q_normal[ri, 2])
                    if dot > cos_same:
                        new[j, k] = False
    count = 0
    for k in range(nn):
        for j in range(4):
            count += new[j, k]
    o_elem = np.empty(count, np.int64)
    o_s = np.empty(count)
    o_pt = np.empty((count, 3))
    o_n = np.empty((count, 3))
    o_sub = np.empty(count, np.int64)
    x = np.empty(3)
    i = 0
    for k in range(nn):
        c = near[k]
        _centreline(p, elem[c], s[c], x)
        for j in range(4):
            if not new[j, k]:
                continue
            r = j * nn + k
            if not _plane_gap(x, q_closest[r], q_normal[r], radius) < max_plane_gap:  # not the local wall
                continue
            o_elem[i] = elem[c]
            o_s[i] = s[c]
            o_sub[i] = sub[c]
            for a in range(3):
                o_pt[i, a] = q_closest[r, a]
                o_n[i, a] = q_normal[r, a]
            i += 1
    return o_elem[:i].copy(), o_s[:i].copy(), o_pt[:i].copy(), o_n[:i].copy(), o_sub[:i].copy()


@njit(cache=True, error_model="numpy")
def append_planes(p, radius, lag_normal, elem, s, point, normal, t1, t2, gap, sub, lag, fric,
                  x_elem, x_s, x_point, x_normal, x_sub):
    """The constraint arrays with the extra planes (x_*) of rows' points appended: their contact
    frame, their gap from the catheter surface, the slot's previous normal force; no friction
    (friction rides on the row's own plane)."""
    k0, k1 = elem.shape[0], x_elem.shape[0]
    k = k0 + k1
    o_elem = np.empty(k, np.int64)
    o_s = np.empty(k)
    o_pt = np.empty((k, 3))
    o_n = np.empty((k, 3))
    o_t1 = np.empty((k, 3))
    o_t2 = np.empty((k, 3))
    o_gap = np.empty(k)
    o_sub = np.empty(k, np.int64)
    o_lag = np.empty(k)
    o_fric = np.empty(k)
    for i in range(k0):
        o_elem[i], o_s[i], o_gap[i], o_sub[i], o_lag[i], o_fric[i] = elem[i], s[i], gap[i], sub[i], lag[i], fric[i]
        for c in range(3):
            o_pt[i, c], o_n[i, c], o_t1[i, c], o_t2[i, c] = point[i, c], normal[i, c], t1[i, c], t2[i, c]
    axis = np.empty((k1, 3))
    for i in range(k1):
        _element_axis(p, x_elem[i], axis[i])
    xt1 = np.empty((k1, 3))
    xt2 = np.empty((k1, 3))
    _tangent_basis(x_normal, axis, xt1, xt2)
    xg = plane_gaps(p, x_elem, x_s, x_point, x_normal, radius)
    for i in range(k1):
        j = k0 + i
        o_elem[j], o_s[j], o_gap[j], o_sub[j] = x_elem[i], x_s[i], xg[i], x_sub[i]
        o_lag[j] = lag_normal[x_sub[i]]
        o_fric[j] = 0.0
        for c in range(3):
            o_pt[j, c], o_n[j, c], o_t1[j, c], o_t2[j, c] = x_point[i, c], x_normal[i, c], xt1[i, c], xt2[i, c]
    return o_elem, o_s, o_pt, o_n, o_t1, o_t2, o_gap, o_sub, o_lag, o_fric


@njit(cache=True, error_model="numpy")
def twin_constraints(elem, s, nrm, t1, gap0, off, lag, kappa, m):
    """Identical constraints of a set (`ContactSet.twin`): -w for the first of w constraints whose
    every input to `contact_terms` is equal (element, parameter, normal, frame, gap, barrier
    origin and stiffness, friction force), the index of that first one for the others.

    They arise where a sub-capsule's witness lies at its start or end (t = 0 or 1): the same
    point as the boundary-point row there, answered from the same sample, so every input is equal
    bit for bit, and so are the facet-neighbour planes of the two. Only parameters on a
    sub-capsule boundary (s m an integer) can coincide; those are chained per element and
    boundary and compared exactly (in a contact step of the insertion ~40 % of the constraints
    in or near the barrier are such twins)."""
    k = elem.shape[0]
    twin = np.full(k, -1, np.int64)
    if k == 0:
        return twin
    n_el = 0
    for c in range(k):
        n_el = max(n_el, elem[c] + 1)
    head = np.full(n_el * (m + 1), -1, np.int64)
    nxt = np.full(k, -1, np.int64)
    for c in range(k):
        x = s[c] * m
        j = int(math.floor(x)) if 0.0 <= x <= m else -1
        if j < 0 or x != j:
            continue
        site = elem[c] * (m + 1) + j
        r = head[site]
        while r >= 0:
            if (s[r] == s[c] and gap0[r] == gap0[c] and off[r] == off[c] and lag[r] == lag[c]
                    and kappa[r] == kappa[c] and nrm[r, 0] == nrm[c, 0] and nrm[r, 1] == nrm[c, 1]
                    and nrm[r, 2] == nrm[c, 2] and t1[r, 0] == t1[c, 0] and t1[r, 1] == t1[c, 1]
                    and t1[r, 2] == t1[c, 2]):
                break
            r = nxt[r]
        if r >= 0:
            twin[c] = r
            twin[r] -= 1
        else:
            nxt[c] = head[site]
            head[site] = c
    return twin


# ---------------------------------------------------------------------- step bookkeeping


@njit(cache=True, error_model="numpy")
def predictor_closes_gap(elem, s, normal, gap0, off, v, dt, dp0, shift):
    """Whether advancing every node by dt v + shift (node 0 by dp0 instead) would close some
    constraint's gap (measured from its barrier origin) by half or more."""
    for c in range(elem.shape[0]):
        i = elem[c]
        dg = 0.0
        for a in range(3):
            di = dp0[a] if i == 0 else dt * v[i, a] + shift[a]
            dj = dt * v[i + 1, a] + shift[a]
            dg += normal[c, a] * ((1.0 - s[c]) * di + s[c] * dj)
        g = gap0[c] - off[c]
        if g + dg <= 0.5 * g:
            return True
    return False


@njit(cache=True, error_model="numpy")
def step_motion(p, p_before, dth, radius):
    """Largest node displacement |p - p_before| plus ``radius`` times the largest rotation
    increment |dth| (m): how far a point of the section's surface moved at most."""
    d2 = 0.0
    for i in range(p.shape[0]):
        x, y, z = p[i, 0] - p_before[i, 0], p[i, 1] - p_before[i, 1], p[i, 2] - p_before[i, 2]
        d2 = max(d2, x * x + y * y + z * z)
    w2 = 0.0
    for i in range(dth.shape[0]):
        w2 = max(w2, dth[i, 0] * dth[i, 0] + dth[i, 1] * dth[i, 1] + dth[i, 2] * dth[i, 2])
    return math.sqrt(d2) + radius * math.sqrt(w2)


@njit(cache=True, error_model="numpy")
def any_below(x, limit):
    """True if an entry of x is below ``limit`` (NaN is not)."""
    for i in range(x.shape[0]):
        if x[i] < limit:
            return True
    return False


@njit(cache=True, error_model="numpy")
def active_contacts(elem, s, point, normal, t1, t2, force):
    """The constraints carrying a normal force: nearest node, element, parameter, wall point,
    normal, total force (normal + friction), normal force, friction force (world, N)."""
    k = 0
    for c in range(elem.shape[0]):
        k += force[c, 0] > 0.0
    node = np.empty(k, np.int32)
    seg = np.empty(k, np.int32)
    sp = np.empty(k)
    pt = np.empty((k, 3))
    nrm = np.empty((k, 3))
    tot = np.empty((k, 3))
    fn = np.empty(k)
    ft = np.empty((k, 3))
    i = 0
    for c in range(elem.shape[0]):
        if not force[c, 0] > 0.0:
            continue
        seg[i] = elem[c]
        sp[i] = s[c]
        node[i] = elem[c] + (1 if s[c] >= 0.5 else 0)
        fn[i] = force[c, 0]
        for a in range(3):
            pt[i, a] = point[c, a]
            nrm[i, a] = normal[c, a]
            ft[i, a] = force[c, 1] * t1[c, a] + force[c, 2] * t2[c, a]
            tot[i, a] = fn[i] * normal[c, a] + ft[i, a]
        i += 1
    return node, seg, sp, pt, nrm, tot, fn, ft


@njit(cache=True, error_model="numpy")
def mesh_neighbour_planes(p, elem, s, normal, gap, sub, max_gap, probe, p_in, d, behind_limit, use_inlet,
                          cos_same, max_plane_gap, radius, R, t, tri, plane, nfeat, rim, open_c, open_n, origin,
                          h, ncell, nbk, block_of, cell_start, cand, cand_d, pad):
    """`Simulation._neighbour_planes` for a mesh vessel in one call: `neighbour_probes`, each distinct
    probe queried once (`unique_probe_rows`, the field's point query), `expand_probe_rows` and
    `neighbour_planes`, as the Python glue chains them. Returns (elem, s, point, normal, sub)."""
    near, probes = neighbour_probes(p, elem, s, normal, gap, max_gap, probe, p_in, d, behind_limit, use_inlet)
    if near.shape[0] == 0:
        return (np.empty(0, np.int64), np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty(0, np.int64))
    pos, unique = unique_probe_rows(probes, near.shape[0])
    nq = unique.shape[0]
    sd, closest, q_normal = np.empty(nq), np.empty((nq, 3)), np.empty((nq, 3))
    query_points(unique, R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell, nbk, block_of,
                 cell_start, cand, cand_d, pad, sd, closest, q_normal)
    qn, qc = expand_probe_rows(pos, q_normal, closest)
    return neighbour_planes(p, elem, s, normal, sub, near, qn, qc, cos_same, max_plane_gap, radius)


@njit(cache=True, error_model="numpy")
def detect_mesh(p, m, inlet_p, inlet_d, radius, cdist, skin_margin, lag_normal, sk_clear, sk_t, sk_point, sk_normal,
                sk_acc, sk_p, sk_behind, sk_need, max_gap, probe, cos_same, max_plane_gap, barrier, kappa_cap,
                sh_start, sh_d, sh_length, sh_radius, R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell,
                nbk, block_of, cell_start, cand, cand_d, pad, max_step, refine_below):
    """`Simulation._detect` in one call for a mesh vessel behind an introducer sheath with the
    Verlet skin (the default scene), no pinned planes: the rows of every element (`capsule_rows`),
    those the skin (arrays ``sk_*``, updated) cannot skip answered (`answer_mesh_rows`), the
    constraints (`select_rows`), their facet-neighbour planes (`mesh_neighbour_planes`,
    `append_planes`), barrier origins and stiffnesses, with the same arithmetic as the Python
    chain. Returns (smallest sub-capsule clearance, rows queried, elem, sub, s, point, normal,
    t1, t2, gap0, off, lag (friction), kappa, twin), the constraint arrays empty when none is near."""
    n_el = p.shape[0] - 1
    elems = np.arange(n_el)
    km = n_el * m
    n_rows = 2 * km + 1
    a, b = np.empty((n_rows, 3)), np.empty((n_rows, 3))
    row_e, row_sa, row_slot = np.empty(n_rows, np.int64), np.empty(n_rows), np.empty(n_rows, np.int64)
    capsule_rows(p, elems, m, a, b, row_e, row_sa, row_slot)
    behind = np.empty(n_rows, np.bool_)
    behind_inlet(a, b, inlet_p, inlet_d, 2.0 * radius, behind)
    idx = skin_update(p, sk_p, row_e, sk_clear, sk_acc, behind, sk_behind, cdist + skin_margin, sk_need)
    if idx.shape[0]:
        answer_mesh_rows(a, b, idx, behind, km, True, sh_start, sh_d, sh_length, sh_radius, radius,
                         R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell, nbk, block_of, cell_start,
                         cand, cand_d, pad, max_step, refine_below, sk_clear, sk_t, sk_point, sk_normal, sk_acc)
    min_clear, elem, s_par, point, normal, t1, t2, gap, sub, lag = select_rows(
        p, sk_clear, sk_t, sk_point, sk_normal, row_e, row_sa, row_slot, km, m, cdist, lag_normal)
    fric = lag.copy()
    if elem.shape[0]:
        x_elem, x_s, x_point, x_normal, x_sub = mesh_neighbour_planes(
            p, elem, s_par, normal, gap, sub, max_gap, probe, inlet_p, inlet_d, 2.0 * radius, True, cos_same,
            max_plane_gap, radius, R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell, nbk, block_of,
            cell_start, cand, cand_d, pad)
        if x_elem.shape[0]:
            elem, s_par, point, normal, t1, t2, gap, sub, lag, fric = append_planes(
                p, radius, lag_normal, elem, s_par, point, normal, t1, t2, gap, sub, lag, fric,
                x_elem, x_s, x_point, x_normal, x_sub)
    k = elem.shape[0]
    off = np.empty(k)
    kappa = np.empty(k)
    for i in range(k):
        off[i] = min(0.0, gap[i] - 0.1 * barrier)
        kappa[i] = 2.0 * min(lag[i], kappa_cap) / barrier
    twin = twin_constraints(elem, s_par, normal, t1, gap, off, fric, kappa, m)
    return min_clear, idx.shape[0], elem, sub, s_par, point, normal, t1, t2, gap, off, fric, kappa, twin
