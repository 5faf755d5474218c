"""The compiled core of `sim_core.forces.handle_forces`: per-node sums, clusters, approximation.

One call does what took ~25 numpy calls on small arrays (``bincount`` per axis, ``einsum``,
``flatnonzero``, ``reduceat`` ...): 200 entries on 100 nodes 74-92 us -> see `bench/forces.py`.
The arithmetic is the numpy version's, in its order (sums in entry / node order, the weights as
``exp((i - c)² · (-1 / 2σ²))``), so the results agree with it to the last bits or nearly (numpy's
single-cluster dot product may round differently).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

#: `reduce_contacts` status codes
OK, NODE_OUT_OF_RANGE, NOT_FINITE = 0, 1, 2


@njit(cache=True, error_model="numpy", nogil=True)
def reduce_contacts(node, force, n_nodes, threshold, clusterization_factor, grouping_model, sigma):  # noqa: ANN001, ANN201
    """Reduce contact entries to one approximated force per cluster (steps 1-3 of `handle_forces`).

    Args:
        node: (k,) integer node index of each entry; force: (k, 3) N. n_nodes: >= 1.
        threshold: N, >= 0 (0: any non-zero node sum bears force). clusterization_factor: >= 0.
        grouping_model: 0 = centre of gravity, 1 = node of highest |f|. sigma: Gaussian width, nodes.

    Returns:
        ``(status, n_clusters, tip_bears_force, c, F)``: status `OK`, `NODE_OUT_OF_RANGE` or
        `NOT_FINITE` (then nothing else is meaningful); ``c[:n_clusters]`` the application nodes
        (node units) and ``F[:n_clusters]`` the forces, N, in node order; whether the tip node
        bears force.
    """
    k = node.shape[0]
    c = np.empty(n_nodes)
    big_f = np.empty((n_nodes, 3))
    for j in range(k):
        if node[j] < 0 or node[j] >= n_nodes:
            return NODE_OUT_OF_RANGE, 0, False, c, big_f
    for j in range(k):
        if not (math.isfinite(force[j, 0]) and math.isfinite(force[j, 1]) and math.isfinite(force[j, 2])):
            return NOT_FINITE, 0, False, c, big_f
    f = np.zeros((n_nodes, 3))
    for j in range(k):
        i = node[j]
        f[i, 0] += force[j, 0]
        f[i, 1] += force[j, 1]
        f[i, 2] += force[j, 2]
    m = np.empty(n_nodes)
    active = np.empty(n_nodes, dtype=np.int64)
    n_active = 0
    for i in range(n_nodes):
        mi = math.sqrt(f[i, 0] * f[i, 0] + f[i, 1] * f[i, 1] + f[i, 2] * f[i, 2])
        m[i] = mi
        if (mi >= threshold) if threshold > 0.0 else (mi > 0.0):
            active[n_active] = i
            n_active += 1
    scale = -0.5 / (sigma * sigma)
    n_clusters = 0
    s = 0
    while s < n_active:
        e = s + 1  # the cluster is active[s:e]
        while e < n_active and active[e] - active[e - 1] - 1 <= clusterization_factor:
            e += 1
        if grouping_model == 0:
            num = 0.0
            den = 0.0
            for q in range(s, e):
                num += m[active[q]] * active[q]
                den += m[active[q]]
            cj = num / den
        else:  # the lowest node whose |f| is the cluster's largest
            best = s
            for q in range(s + 1, e):
                if m[active[q]] > m[active[best]]:
                    best = q
            cj = float(active[best])
        w_sum = 0.0
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for q in range(s, e):
            i = active[q]
            d = i - cj
            w = math.exp(d * d * scale)
            w_sum += w
            fx += w * f[i, 0]
            fy += w * f[i, 1]
            fz += w * f[i, 2]
        if w_sum == 0.0:  # every weight underflowed (sigma far below the node spacing): the limit
            # sigma -> 0 of the weighted mean, the mean of the force-bearing node(s) nearest c
            d_min = math.inf
            for q in range(s, e):
                d_min = min(d_min, abs(active[q] - cj))
            for q in range(s, e):
                i = active[q]
                if abs(i - cj) == d_min:
                    w_sum += 1.0
                    fx += f[i, 0]
                    fy += f[i, 1]
                    fz += f[i, 2]
        c[n_clusters] = cj
        big_f[n_clusters, 0] = fx / w_sum
        big_f[n_clusters, 1] = fy / w_sum
        big_f[n_clusters, 2] = fz / w_sum
        n_clusters += 1
        s = e
    tip = n_active > 0 and active[n_active - 1] == n_nodes - 1
    return OK, n_clusters, tip, c, big_f
