"""Numba kernels for the wall-proximity field: exact point–triangle distance, field build, queries.

All lengths are metres in the mesh frame M. The field is a uniform grid of cubic cells of edge
``h`` grouped in blocks of ``B**3`` cells (B = 4). An *active* block stores, for each of its cells,
the list of triangles that can be the closest one for some point of the cell (exact candidate
sets within the band); an *inactive* block (far from every wall) stores a single triangle.

Triangle data ("tri pack"), one row per triangle k:
  ``tri[k, 3, 3]``     vertices a, b, c
  ``nfeat[k, 7, 3]``   pseudo-normals pointing into the lumen, indexed by feature code:
                       0 face, 1..3 vertices a, b, c, 4..6 edges ab, bc, ca
  ``rim[k, 7]``        opening id when that feature lies on an opening rim, else -1
Opening planes: ``open_c[m, 3]`` centre, ``open_n[m, 3]`` unit normal pointing out of the vessel.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

SHIFT = 2
BLOCK = 1 << SHIFT
MASK = BLOCK - 1
BLOCK_CELLS = BLOCK * BLOCK * BLOCK


@njit(cache=True, inline="always")
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@njit(cache=True)
def closest_on_triangle(px, py, pz, tri, k):
    """Closest point of triangle k to p (Ericson, Real-Time Collision Detection §5.1.5).

    Returns (qx, qy, qz, feature) with feature 0 face, 1..3 vertex a/b/c, 4..6 edge ab/bc/ca.
    """
    ax, ay, az = tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2]
    bx, by, bz = tri[k, 1, 0], tri[k, 1, 1], tri[k, 1, 2]
    cx, cy, cz = tri[k, 2, 0], tri[k, 2, 1], tri[k, 2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = _dot(abx, aby, abz, apx, apy, apz)
    d2 = _dot(acx, acy, acz, apx, apy, apz)
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, 1
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = _dot(abx, aby, abz, bpx, bpy, bpz)
    d4 = _dot(acx, acy, acz, bpx, bpy, bpz)
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, 2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz, 4
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = _dot(abx, aby, abz, cpx, cpy, cpz)
    d6 = _dot(acx, acy, acz, cpx, cpy, cpz)
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, 3
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz, 6
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz), 5
    denom = va + vb + vc
    if denom == 0.0:  # degenerate triangle: fall back to vertex a
        return ax, ay, az, 1
    inv = 1.0 / denom
    v = vb * inv
    w = vc * inv
    return (ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w, 0)


@njit(cache=True)
def _dist_tri(px, py, pz, tri, k):
    qx, qy, qz, f = closest_on_triangle(px, py, pz, tri, k)
    return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2), qx, qy, qz


# ----------------------------------------------------------------------------------------------
# build


@njit(cache=True)
def bin_triangles(tri, origin, block_size, nb, margin):
    """CSR lists of triangles whose AABB, grown by ``margin``, overlaps each block's box."""
    n = tri.shape[0]
    nbt = nb[0] * nb[1] * nb[2]
    counts = np.zeros(nbt + 1, np.int64)
    lo = np.empty((n, 3), np.int64)
    hi = np.empty((n, 3), np.int64)
    for k in range(n):
        for d in range(3):
            mn = min(tri[k, 0, d], tri[k, 1, d], tri[k, 2, d]) - margin
            mx = max(tri[k, 0, d], tri[k, 1, d], tri[k, 2, d]) + margin
            lo[k, d] = max(0, int(math.floor((mn - origin[d]) / block_size)))
            hi[k, d] = min(nb[d] - 1, int(math.floor((mx - origin[d]) / block_size)))
        for i in range(lo[k, 0], hi[k, 0] + 1):
            for j in range(lo[k, 1], hi[k, 1] + 1):
                for l in range(lo[k, 2], hi[k, 2] + 1):
                    counts[(i * nb[1] + j) * nb[2] + l + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    items = np.empty(start[-1], np.int32)
    for k in range(n):
        for i in range(lo[k, 0], hi[k, 0] + 1):
            for j in range(lo[k, 1], hi[k, 1] + 1):
                for l in range(lo[k, 2], hi[k, 2] + 1):
                    b = (i * nb[1] + j) * nb[2] + l
                    items[fill[b]] = k
                    fill[b] += 1
    return start, items


@njit(cache=True)
def _cell_centre(origin, h, bi, bj, bl, c):
    li = c // (BLOCK * BLOCK)
    lj = (c // BLOCK) % BLOCK
    ll = c % BLOCK
    return (origin[0] + ((bi * BLOCK + li) + 0.5) * h,
            origin[1] + ((bj * BLOCK + lj) + 0.5) * h,
            origin[2] + ((bl * BLOCK + ll) + 0.5) * h)


@njit(cache=True)
def _block_cells(tri, origin, h, nb, b, bstart, bitems, band, want_fill, out_count, out_items, out_dist):
    """Nearest distance and candidate lists for the BLOCK_CELLS cells of block b.

    A triangle T is a candidate of cell C (centre c, half-diagonal r) when its lower bound
    dist(c,T) - |g|_1 h/2 (g: unit gradient of dist(.,T) at c; convexity of the distance to a
    convex set) does not exceed the upper bound d_min(c) + r of the cell's nearest distance.
    Cells farther than ``band`` keep only their nearest binned triangle. The block's triangles
    are visited by increasing distance to the block centre and the scan stops once
    dist(centre, T) - |c - centre| exceeds d_min + 2r (no later triangle can qualify).
    """
    bi = b // (nb[1] * nb[2])
    bj = (b // nb[2]) % nb[1]
    bl = b % nb[2]
    s, e = bstart[b], bstart[b + 1]
    m = e - s
    half = 0.5 * BLOCK * h
    bcx = origin[0] + bi * BLOCK * h + half
    bcy = origin[1] + bj * BLOCK * h + half
    bcz = origin[2] + bl * BLOCK * h + half
    d_block = np.empty(m)
    for t in range(m):
        d_block[t], qx, qy, qz = _dist_tri(bcx, bcy, bcz, tri, bitems[s + t])
    order = np.argsort(d_block)
    ks = np.empty(m, np.int64)
    dbs = np.empty(m)
    for t in range(m):
        ks[t] = bitems[s + order[t]]
        dbs[t] = d_block[order[t]]
    dist = np.empty(m)
    lb = np.empty(m)
    r = 0.5 * math.sqrt(3.0) * h
    total = 0
    for c in range(BLOCK_CELLS):
        px, py, pz = _cell_centre(origin, h, bi, bj, bl, c)
        rc = math.sqrt((px - bcx) ** 2 + (py - bcy) ** 2 + (pz - bcz) ** 2)
        dmin = 1e300
        kmin = -1
        nc = 0
        for t in range(m):
            if dbs[t] - rc > dmin + 2.0 * r + 1e-12:
                break
            d, qx, qy, qz = _dist_tri(px, py, pz, tri, ks[t])
            dist[t] = d
            if d > 0.0:
                g1 = (abs(px - qx) + abs(py - qy) + abs(pz - qz)) / d
            else:
                g1 = math.sqrt(3.0)
            lb[t] = d - g1 * 0.5 * h
            if d < dmin:
                dmin = d
                kmin = t
            nc = t + 1
        cnt = 0
        if dmin <= band:
            ub = dmin + r + 1e-12
            for t in range(nc):
                if lb[t] <= ub:
                    cnt += 1
            if want_fill:
                # Nearest-to-centre first, so that the plane test of the query prunes the rest.
                sel = np.empty(cnt, np.int64)
                q = 0
                for t in range(nc):
                    if lb[t] <= ub:
                        sel[q] = t
                        q += 1
                o2 = np.argsort(dist[sel])
                for q in range(cnt):
                    out_items[total + q] = ks[sel[o2[q]]]
                    # the distance from the cell centre, rounded down (float32): the query's
                    # early exit needs a lower bound
                    out_dist[total + q] = np.float32(dist[sel[o2[q]]] * (1.0 - 1e-6))
        else:
            if want_fill and kmin >= 0:
                out_items[total] = ks[kmin]
                out_dist[total] = 0.0
            cnt = 1
        out_count[c] = cnt
        total += cnt
    return total


@njit(cache=True, parallel=True)
def count_candidates(tri, origin, h, nb, active, bstart, bitems, band):
    """Per active block cell counts (n_active, BLOCK_CELLS)."""
    na = active.shape[0]
    counts = np.zeros((na, BLOCK_CELLS), np.int32)
    dummy = np.empty(0, np.int32)
    dummy_d = np.empty(0, np.float32)
    for a in prange(na):
        _block_cells(tri, origin, h, nb, active[a], bstart, bitems, band, False, counts[a], dummy, dummy_d)
    return counts


@njit(cache=True, parallel=True)
def fill_candidates(tri, origin, h, nb, active, bstart, bitems, band, cell_start):
    """Candidate triangle ids for every active cell, laid out by ``cell_start`` (CSR), nearest to
    the cell centre first, and their distances from the cell centre (float32, rounded down)."""
    na = active.shape[0]
    items = np.empty(cell_start[-1], np.int32)
    dists = np.empty(cell_start[-1], np.float32)
    for a in prange(na):
        s = cell_start[a * BLOCK_CELLS]
        e = cell_start[(a + 1) * BLOCK_CELLS]
        tmp = np.empty(BLOCK_CELLS, np.int32)
        _block_cells(tri, origin, h, nb, active[a], bstart, bitems, band, True, tmp, items[s:e], dists[s:e])
    return items, dists


@njit(cache=True, parallel=True)
def rasterize_blocked(tri, origin, h, n, thickness):
    """Dense uint8 grid (n cells per axis): 1 where a cell centre lies within ``thickness`` of a triangle."""
    grid = np.zeros((n[0], n[1], n[2]), np.uint8)
    nt = tri.shape[0]
    for k in prange(nt):
        i0 = np.empty(3, np.int64)
        i1 = np.empty(3, np.int64)
        for d in range(3):
            mn = min(tri[k, 0, d], tri[k, 1, d], tri[k, 2, d]) - thickness
            mx = max(tri[k, 0, d], tri[k, 1, d], tri[k, 2, d]) + thickness
            i0[d] = max(0, int(math.floor((mn - origin[d]) / h - 0.5)))
            i1[d] = min(n[d] - 1, int(math.ceil((mx - origin[d]) / h - 0.5)))
        for i in range(i0[0], i1[0] + 1):
            px = origin[0] + (i + 0.5) * h
            for j in range(i0[1], i1[1] + 1):
                py = origin[1] + (j + 0.5) * h
                for l in range(i0[2], i1[2] + 1):
                    pz = origin[2] + (l + 0.5) * h
                    d, qx, qy, qz = _dist_tri(px, py, pz, tri, k)
                    if d <= thickness:
                        grid[i, j, l] = 1  # benign race: every writer stores 1
    return grid


@njit(cache=True)
def flood_fill(blocked, seed):
    """6-connected flood fill of the free cells from ``seed`` (i, j, l); returns a uint8 mask."""
    n0, n1, n2 = blocked.shape
    mask = np.zeros((n0, n1, n2), np.uint8)
    queue = np.empty(n0 * n1 * n2, np.int32)
    if blocked[seed[0], seed[1], seed[2]]:
        return mask
    head = 0
    tail = 0
    queue[tail] = (seed[0] * n1 + seed[1]) * n2 + seed[2]
    tail += 1
    mask[seed[0], seed[1], seed[2]] = 1
    while head < tail:
        c = queue[head]
        head += 1
        i = c // (n1 * n2)
        j = (c // n2) % n1
        l = c % n2
        for nb in range(6):
            ii, jj, ll = i, j, l
            if nb == 0:
                ii -= 1
            elif nb == 1:
                ii += 1
            elif nb == 2:
                jj -= 1
            elif nb == 3:
                jj += 1
            elif nb == 4:
                ll -= 1
            else:
                ll += 1
            if ii < 0 or jj < 0 or ll < 0 or ii >= n0 or jj >= n1 or ll >= n2:
                continue
            if mask[ii, jj, ll] or blocked[ii, jj, ll]:
                continue
            mask[ii, jj, ll] = 1
            queue[tail] = (ii * n1 + jj) * n2 + ll
            tail += 1
    return mask


# ----------------------------------------------------------------------------------------------
# queries


@njit(cache=True)
def _query_one(px, py, pz, tri, plane, nfeat, rim, open_c, open_n, origin, inv_h, h, ncell, nb,
               block_of, cell_start, cand, cand_d, pad, out, skip_above=1e301):
    """Signed distance, closest point and into-lumen normal of one point (mesh frame).

    Writes out[0] = signed distance, out[1:4] = closest point, out[4:7] = normal. With a finite
    ``skip_above`` (m) a point provably farther than that from the wall may return an upper bound.
    """
    fi = (px - origin[0]) * inv_h
    fj = (py - origin[1]) * inv_h
    fl = (pz - origin[2]) * inv_h
    if not (0.0 <= fi < ncell[0] and 0.0 <= fj < ncell[1] and 0.0 <= fl < ncell[2]):
        # Outside the field box: free space (every wall is farther than ``pad``).
        cx = min(max(px, origin[0]), origin[0] + ncell[0] * h)
        cy = min(max(py, origin[1]), origin[1] + ncell[1] * h)
        cz = min(max(pz, origin[2]), origin[2] + ncell[2] * h)
        dx, dy, dz = px - cx, py - cy, pz - cz
        dd = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dd > 0.0:
            dx, dy, dz = dx / dd, dy / dd, dz / dd
        else:
            dx, dy, dz = 1.0, 0.0, 0.0
        out[0] = pad + dd
        out[1], out[2], out[3] = cx, cy, cz
        out[4], out[5], out[6] = dx, dy, dz
        return
    i = int(fi)
    j = int(fj)
    l = int(fl)
    b = block_of[((i >> SHIFT) * nb[1] + (j >> SHIFT)) * nb[2] + (l >> SHIFT)]
    if b >= 0:
        c = b * BLOCK_CELLS + ((i & MASK) * BLOCK + (j & MASK)) * BLOCK + (l & MASK)
        s = cell_start[c]
        e = cell_start[c + 1]
    else:
        s = -1
        e = 0
    best = 1e300
    best_d = 1e150
    bqx = bqy = bqz = 0.0
    bk = -1
    bf = 0
    # |p - c| for the cell centre c: a candidate at distance d_c from c is at least d_c - |p - c|
    # from p, and the list is sorted by d_c, so once that bound reaches the best distance found
    # no later candidate can be nearer (the answer is the one a full scan gives)
    rp = 0.0
    if e - s > 1:
        rp = math.sqrt((px - (origin[0] + (i + 0.5) * h)) ** 2 + (py - (origin[1] + (j + 0.5) * h)) ** 2
                       + (pz - (origin[2] + (l + 0.5) * h)) ** 2)
    # A far cell or block (beyond the band) holds one representative triangle coded -(k+1) - nt
    # * outside: only roughly the nearest, so the sign of its feature is unreliable and the flag
    # (exact at the cell / block centre, built once) decides the sign.
    nt = tri.shape[0]
    far = False
    far_outside = False
    for t in range(s, e):
        k = cand[t] if t >= 0 else b
        if k < 0:
            far = True
            far_outside = -k - 1 >= nt
            k = (-k - 1) % nt
        # The distance to the triangle's plane is a lower bound: skip when it cannot win.
        pd = plane[k, 0] * px + plane[k, 1] * py + plane[k, 2] * pz - plane[k, 3]
        if pd * pd >= best:
            continue
        if t >= 0 and cand_d[t] - rp >= best_d:
            break  # (tested only for candidates the plane bound did not skip: short lists pay nothing)
        qx, qy, qz, f = closest_on_triangle(px, py, pz, tri, k)
        d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
        if d2 < best:
            best = d2
            best_d = math.sqrt(d2)
            bqx, bqy, bqz = qx, qy, qz
            bk = k
            bf = f
        if t == s and skip_above < 1e300:
            # The first candidate is the nearest to the cell centre c, so the true distance is at
            # least d0 - 2|p - c|: when that already exceeds ``skip_above`` keep d0 (an upper bound).
            ccx = origin[0] + (i + 0.5) * h
            ccy = origin[1] + (j + 0.5) * h
            ccz = origin[2] + (l + 0.5) * h
            rc = math.sqrt((px - ccx) ** 2 + (py - ccy) ** 2 + (pz - ccz) ** 2)
            # Only inside the lumen: outside, an upper bound of the distance is a lower bound of
            # the signed distance, which a caller testing "clear by more than" cannot use.
            if math.sqrt(best) - 2.0 * rc > skip_above and _dot(
                    px - bqx, py - bqy, pz - bqz, nfeat[bk, bf, 0], nfeat[bk, bf, 1], nfeat[bk, bf, 2]) > 0.0:
                break
    d = math.sqrt(best)
    dx, dy, dz = px - bqx, py - bqy, pz - bqz
    nx, ny, nz = nfeat[bk, bf, 0], nfeat[bk, bf, 1], nfeat[bk, bf, 2]
    sgn = 1.0 if _dot(dx, dy, dz, nx, ny, nz) >= 0.0 else -1.0
    o = rim[bk, bf]
    if far:
        sgn = -1.0 if far_outside else 1.0
    elif o >= 0 and sgn < 0.0:
        # Beyond an opening's plane the space is free (the catheter waits there before insertion).
        if _dot(px - open_c[o, 0], py - open_c[o, 1], pz - open_c[o, 2],
                open_n[o, 0], open_n[o, 1], open_n[o, 2]) > 0.0:
            sgn = 1.0
    out[0] = sgn * d
    out[1], out[2], out[3] = bqx, bqy, bqz
    if d > 1e-12:
        out[4], out[5], out[6] = sgn * dx / d, sgn * dy / d, sgn * dz / d
    else:
        out[4], out[5], out[6] = nx, ny, nz


@njit(cache=True)
def _to_mesh(p, R, t, i):
    # p_M = R^T (p_W - t)
    x = p[i, 0] - t[0]
    y = p[i, 1] - t[1]
    z = p[i, 2] - t[2]
    return (R[0, 0] * x + R[1, 0] * y + R[2, 0] * z,
            R[0, 1] * x + R[1, 1] * y + R[2, 1] * z,
            R[0, 2] * x + R[1, 2] * y + R[2, 2] * z)


@njit(cache=True)
def _to_world(R, t, x, y, z, is_point):
    wx = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z
    wy = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z
    wz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z
    if is_point:
        wx += t[0]
        wy += t[1]
        wz += t[2]
    return wx, wy, wz


@njit(cache=True, nogil=True)
def query_points(p_W, R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell, nb, block_of,
                 cell_start, cand, cand_d, pad, sd, closest, normal):
    """Point queries; inputs and outputs in the world frame (pose R, t of the mesh frame)."""
    out = np.empty(7)
    inv_h = 1.0 / h
    for i in range(p_W.shape[0]):
        x, y, z = _to_mesh(p_W, R, t, i)
        _query_one(x, y, z, tri, plane, nfeat, rim, open_c, open_n, origin, inv_h, h, ncell, nb,
                   block_of, cell_start, cand, cand_d, pad, out)
        sd[i] = out[0]
        closest[i, 0], closest[i, 1], closest[i, 2] = _to_world(R, t, out[1], out[2], out[3], True)
        normal[i, 0], normal[i, 1], normal[i, 2] = _to_world(R, t, out[4], out[5], out[6], False)


@njit(cache=True)
def _insert_sample(T, F, D, n, tt, out):
    """Insert sample (t, f, closest+normal) keeping T sorted; returns the new count."""
    j = n
    while j > 0 and T[j - 1] > tt:
        T[j] = T[j - 1]
        F[j] = F[j - 1]
        D[j, :] = D[j - 1, :]
        j -= 1
    T[j] = tt
    F[j] = out[0]
    for m in range(6):
        D[j, m] = out[1 + m]
    return n + 1


@njit(cache=True)
def _next_t(T, F, D, n, sx, sy, sz, L2, best):
    """Where to sample next along a segment, or -1 when no interval can hold a lower value.

    The normal is the gradient of the signed distance, so every sample also gives the slope
    g = n·(b - a) of f(t). A local minimum lies inside [t_j, t_j+1] only when g_j < 0 < g_j+1;
    there the two tangent lines meet at t*, which is exact for a V-shaped crease, the secant
    step on g for a smooth minimum, and their value there is a lower bound of f on the interval
    when f is convex on it. The most promising such interval is sampled at t*.
    """
    jb = -1
    tb = -1.0
    lowest = best - 1e-7
    for j in range(n - 1):
        g0 = D[j, 3] * sx + D[j, 4] * sy + D[j, 5] * sz
        g1 = D[j + 1, 3] * sx + D[j + 1, 4] * sy + D[j + 1, 5] * sz
        if not (g0 < 0.0 < g1):
            continue
        t0, t1 = T[j], T[j + 1]
        ts = (F[j + 1] - F[j] + g0 * t0 - g1 * t1) / (g0 - g1)
        margin = 0.02 * (t1 - t0)
        ts = min(max(ts, t0 + margin), t1 - margin)
        est = min(F[j] + g0 * (ts - t0), F[j + 1] + g1 * (ts - t1))
        if est < lowest and (t1 - t0) * math.sqrt(L2) > 2e-7:
            lowest = est
            jb = j
            tb = ts
    return tb if jb >= 0 else -1.0


@njit(cache=True, nogil=True)
def query_capsules(a_W, b_W, radius, R, t, tri, plane, nfeat, rim, open_c, open_n, origin, h, ncell,
                   nb, block_of, cell_start, cand, cand_d, pad, max_step, refine_below, clearance, tpar,
                   point, normal, start_sd, start_closest, start_normal):
    """Capsule queries: minimum over each segment of signed distance minus radius.

    The segment is sampled every ``max_step`` metres (at least both ends, at most 12 samples),
    then up to six more samples go where the slopes (normal · segment) bracket a local minimum
    (see ``_next_t``), unless the capsule provably stays ``refine_below`` m clear. A segment starting where the previous one ended reuses that
    end sample (within 1e-12 m: catheter chains and sub-divided elements cost one sample less).

    When ``start_sd`` has a row per capsule, it and ``start_closest`` / ``start_normal`` receive each
    capsule's first sample: the signed distance, closest point and normal at its start point a, as
    the degenerate capsule (a, a) would get them (an upper bound, as there, where the point
    provably lies farther than ``refine_below`` + radius + half the sample spacing from the wall).
    A caller that also needs the capsule's start as a point row takes it from there.
    """
    out = np.empty(7)
    prev = np.empty(7)
    T = np.empty(16)
    F = np.empty(16)
    D = np.empty((16, 6))
    inv_h = 1.0 / h
    pbx = pby = pbz = np.nan
    want_start = start_sd.shape[0] == a_W.shape[0]
    for i in range(a_W.shape[0]):
        ax, ay, az = _to_mesh(a_W, R, t, i)
        bx, by, bz = _to_mesh(b_W, R, t, i)
        sx, sy, sz = bx - ax, by - ay, bz - az
        L2 = sx * sx + sy * sy + sz * sz
        # a degenerate capsule (a point: the rows at sub-capsule boundaries) takes one sample
        ns = 1 if L2 == 0.0 else min(12, max(1, int(math.ceil(math.sqrt(L2) / max_step))) + 1)
        # Samples provably farther than tau from the wall may be upper bounds: such a capsule is
        # clear by more than refine_below even between samples (1-Lipschitz), see below.
        tau = radius[i] + refine_below + (0.5 * math.sqrt(L2) / (ns - 1) if ns > 1 else 0.0)
        n = 0
        for j in range(ns):
            tt = j / (ns - 1) if ns > 1 else 0.0
            if j == 0 and abs(ax - pbx) + abs(ay - pby) + abs(az - pbz) < 1e-12:
                out[:] = prev[:]
            elif j == ns - 1 and ns > 1:  # the end sample at b itself (shared with a chain's next start)
                _query_one(bx, by, bz, tri, plane, nfeat, rim, open_c, open_n, origin, inv_h, h, ncell, nb,
                           block_of, cell_start, cand, cand_d, pad, out, tau)
            else:
                _query_one(ax + tt * sx, ay + tt * sy, az + tt * sz, tri, plane, nfeat, rim, open_c,
                           open_n, origin, inv_h, h, ncell, nb, block_of, cell_start, cand, cand_d, pad,
                           out, tau)
            if j == ns - 1:
                prev[:] = out[:]
            n = _insert_sample(T, F, D, n, tt, out)
        pbx, pby, pbz = bx, by, bz
        fmin = F[0]
        for j in range(1, n):
            fmin = min(fmin, F[j])
        # The signed distance is 1-Lipschitz: between samples h apart it cannot dip more than h/2
        # below them, so a capsule that stays clear by ``refine_below`` needs no refinement.
        if L2 > 0.0 and fmin < tau:
            for it in range(min(6, 16 - n)):
                tt = _next_t(T, F, D, n, sx, sy, sz, L2, fmin)
                if tt < 0.0:
                    break
                _query_one(ax + tt * sx, ay + tt * sy, az + tt * sz, tri, plane, nfeat, rim, open_c,
                           open_n, origin, inv_h, h, ncell, nb, block_of, cell_start, cand, cand_d, pad,
                           out)
                n = _insert_sample(T, F, D, n, tt, out)
                fmin = min(fmin, out[0])
        jb = 0
        for j in range(1, n):
            if F[j] < F[jb]:
                jb = j
        clearance[i] = F[jb] - radius[i]
        tpar[i] = T[jb]
        point[i, 0], point[i, 1], point[i, 2] = _to_world(R, t, D[jb, 0], D[jb, 1], D[jb, 2], True)
        normal[i, 0], normal[i, 1], normal[i, 2] = _to_world(R, t, D[jb, 3], D[jb, 4], D[jb, 5], False)
        if want_start:  # the sample at t = 0 sorts first (refinements lie strictly inside)
            start_sd[i] = F[0]
            start_closest[i, 0], start_closest[i, 1], start_closest[i, 2] = _to_world(
                R, t, D[0, 0], D[0, 1], D[0, 2], True)
            start_normal[i, 0], start_normal[i, 1], start_normal[i, 2] = _to_world(
                R, t, D[0, 3], D[0, 4], D[0, 5], False)


@njit(cache=True, parallel=True)
def brute_force_unsigned(p, tri):
    """Exact unsigned distance of each point to the nearest triangle (O(n·m), for tests)."""
    n = p.shape[0]
    d = np.empty(n)
    for i in prange(n):
        best = 1e300
        for k in range(tri.shape[0]):
            dk, qx, qy, qz = _dist_tri(p[i, 0], p[i, 1], p[i, 2], tri, k)
            best = min(best, dk)
        d[i] = best
    return d


def triangle_planes(tri: np.ndarray) -> np.ndarray:
    """(k,4) unit plane normal and offset n·a of each triangle (degenerate: zero normal)."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(norm > 0, n / np.where(norm > 0, norm, 1.0), 0.0)
    return np.ascontiguousarray(np.concatenate([n, np.einsum("ij,ij->i", n, tri[:, 0])[:, None]], axis=1))


@njit(cache=True, parallel=True)
def far_outside(centres, near, tri, nfeat, rim, open_c, open_n):
    """1 where a point (a far cell's or block's centre) is outside the lumen, from the exact
    nearest among its candidate triangles ``near`` (m, K) and that feature's pseudo-normal
    (beyond an opening: inside)."""
    m = centres.shape[0]
    out = np.zeros(m, np.int64)
    for i in prange(m):
        px, py, pz = centres[i, 0], centres[i, 1], centres[i, 2]
        best = 1e300
        bk = -1
        bf = 0
        bx = by = bz = 0.0
        for j in range(near.shape[1]):
            k = near[i, j]
            qx, qy, qz, f = closest_on_triangle(px, py, pz, tri, k)
            d2 = (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2
            if d2 < best:
                best, bk, bf, bx, by, bz = d2, k, f, qx, qy, qz
        if _dot(px - bx, py - by, pz - bz, nfeat[bk, bf, 0], nfeat[bk, bf, 1], nfeat[bk, bf, 2]) < 0.0:
            o = rim[bk, bf]
            if not (o >= 0 and _dot(px - open_c[o, 0], py - open_c[o, 1], pz - open_c[o, 2],
                                    open_n[o, 0], open_n[o, 1], open_n[o, 2]) > 0.0):
                out[i] = 1
    return out


@njit(cache=True)
def single_candidate_cells(origin, h, nb, active, cell_start, cand, tri, band):
    """Positions in ``cand`` of the active cells whose one candidate lies farther than ``band``
    from the cell centre (the far cells), and those centres (k,3)."""
    pos = []
    for a in range(active.shape[0]):
        b = active[a]
        bi = b // (nb[1] * nb[2])
        bj = (b // nb[2]) % nb[1]
        bl = b % nb[2]
        for c in range(BLOCK_CELLS):
            cs = cell_start[a * BLOCK_CELLS + c]
            if cell_start[a * BLOCK_CELLS + c + 1] - cs != 1:
                continue
            px, py, pz = _cell_centre(origin, h, bi, bj, bl, c)
            d, qx, qy, qz = _dist_tri(px, py, pz, tri, cand[cs])
            if d > band:
                pos.append((cs, px, py, pz))
    out = np.empty(len(pos), np.int64)
    centres = np.empty((len(pos), 3))
    for i in range(len(pos)):
        out[i] = pos[i][0]
        centres[i, 0], centres[i, 1], centres[i, 2] = pos[i][1], pos[i][2], pos[i][3]
    return out, centres
