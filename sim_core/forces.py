"""Force handling: reduce every contact force on the catheter to the force rendered on the stylus.

This is the seed study's ``handle_forces`` (§3.4) with every step pinned down, plus a new
mode that renders the base force (what the gripper feels). numpy and one compiled kernel
(`sim_core._kernels_forces`), no messaging.

Algorithm (``n_nodes`` nodes, node ``n_nodes - 1`` is the tip; all forces in N, world frame W):

1. **Per-node sum.** The entries are summed per node, ``f_i = Σ_{entries at i} force``.
   Node ``i`` *bears force* when ``|f_i| > 0`` and ``|f_i| >= force_threshold``; every other
   node (no entry, entries that cancel, or below the threshold) is *force-free* and takes no
   further part (its force is dropped, not averaged in).
2. **Clusters.** Walk the force-bearing nodes in increasing order; two successive ones, ``a < b``,
   belong to the same cluster when the run of force-free nodes between them is not longer than
   ``clusterization_factor``: ``b - a - 1 <= clusterization_factor`` (0 → any gap splits).
3. **Approximation.** Each cluster becomes one force ``F = Σ w_i f_i / Σ w_i`` applied at node
   position ``c`` (a float, in node units), with Gaussian weights
   ``w_i = exp(-(i - c)² / (2 σ²))``, ``σ = sigma_nodes``, the sums running over the cluster's
   force-bearing nodes:

   - ``grouping_model = 0``: ``c = Σ |f_i| i / Σ |f_i|`` (centre of gravity of the magnitudes);
   - ``grouping_model = 1``: ``c`` = the node of highest ``|f_i|`` (lowest index on a tie).

   ``F`` is a weighted *mean*, as in the study: two equal forces on neighbouring nodes give
   that force, not twice it. Where every weight underflows to 0 (σ far below one node), ``F``
   is its limit as σ → 0: the mean force of the cluster's force-bearing node(s) nearest ``c``
   (never NaN).
4. **Mode** (what is returned, a list of `AppliedForce`):

   - ``0``: every cluster's approximated force, in node order;
   - ``1``: the approximated force of the cluster containing the tip node; ``[]`` when the tip
     is force-free;
   - ``2``: the approximated force of highest magnitude (first in node order on a tie);
     ``[]`` when there is no cluster;
   - ``3``: the sum of all approximated forces, ``node=None``; a zero force when there is no cluster;
   - ``4``: the force rendered for the base: ``-base_force`` at node 0 (see below).

**Mode 4 sign.** ``base_force`` is the force the gripper exerts *on the catheter*
(``BaseWrench.force_W``). The physician's hand holds the gripper, so it feels the reaction, the
force of the catheter on the gripper: mode 4 returns ``-base_force``. This keeps all modes on
one convention — modes 0–3 render forces the vessel exerts on the catheter, and in quasi-static
equilibrium ``base_force + Σ contact forces (+ weight) = 0``, so ``-base_force`` equals the
resultant of the contacts: pushing the catheter into a wall along +X is felt along -X in every
mode. The threshold and clusters do not apply to mode 4.

Worked example (``n_nodes=10``, threshold 0.5 N, ``clusterization_factor=1``, σ = 1)::

    node  = [2,           3,           3,           6,           9]
    force = [(0, 1, 0),   (0, 0.5, 0), (0, 0.5, 0), (0.2, 0, 0), (-2, 0, 0)]

Per node: ``f_2 = (0, 1, 0)``, ``f_3 = (0, 1, 0)``, ``f_6 = (0.2, 0, 0)`` (below 0.5 N:
force-free), ``f_9 = (-2, 0, 0)``. Gaps: 3→9 holds 5 force-free nodes > 1, so the clusters are
{2, 3} and {9}. With grouping 0, cluster {2, 3} has ``c = (1·2 + 1·3)/2 = 2.5``, equal weights,
``F = (0, 1, 0)``; cluster {9} has ``c = 9``, ``F = (-2, 0, 0)``. Mode 0 →
``[AppliedForce(2.5, (0, 1, 0)), AppliedForce(9.0, (-2, 0, 0))]``; mode 1 → the tip cluster
``[AppliedForce(9.0, (-2, 0, 0))]``; mode 2 → the same (2 N > 1 N); mode 3 →
``[AppliedForce(None, (-2, 1, 0))]``. With grouping 1, cluster {2, 3} has a tie, so ``c = 2``,
weights ``1`` and ``e^(-1/2)``, ``F = (0, 1, 0)`` again (both forces are equal).
"""
from __future__ import annotations

import logging
import math
import operator
from typing import Any, NamedTuple

import numpy as np

from sim_core import _kernels_forces as FK

__all__ = ["GROUPING_MODELS", "MODES", "AppliedForce", "ForceArgumentError", "handle_forces", "warm_kernel"]

log = logging.getLogger(__name__)

_NO_C, _NO_F = np.zeros(0), np.zeros((0, 3))  # no cluster (read-only: handed to _select)
_NO_C.flags.writeable = _NO_F.flags.writeable = False

#: mode -> one-line meaning
MODES: dict[int, str] = {
    0: "every cluster's approximated force",
    1: "the tip cluster's approximated force",
    2: "the approximated force of highest magnitude",
    3: "the sum of all approximated forces",
    4: "the base force (reaction of the catheter on the gripper)",
}
#: grouping model -> one-line meaning
GROUPING_MODELS: dict[int, str] = {
    0: "Gaussian centred at the cluster's centre of gravity",
    1: "Gaussian centred at the cluster's node of highest |f|",
}


class ForceArgumentError(ValueError):
    """An argument of `handle_forces` is invalid; the message names it and what was expected."""


class AppliedForce(NamedTuple):
    """One force to render (an immutable named tuple: ``node, force = applied`` works too).

    Attributes:
        node: application position in node units (0 = base, ``n_nodes - 1`` = tip; fractional
            between nodes), or ``None`` for a resultant that has no single application point.
        force: (3,) force in N, world frame W (read-only array).
    """

    node: float | None
    force: np.ndarray

    @property
    def magnitude(self) -> float:
        """|force| in N."""
        return float(math.sqrt(float(self.force @ self.force)))


def _applied(node: float | None, force: np.ndarray) -> AppliedForce:
    f = np.array(force, dtype=np.float64)
    f.flags.writeable = False
    return AppliedForce(None if node is None else float(node), f)


# ---------------------------------------------------------------------------------------------
# validation


def _int_arg(name: str, value: Any, minimum: int) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        raise ForceArgumentError(f"{name} must be an integer >= {minimum}, got {value!r}") from None
    if v < minimum:
        raise ForceArgumentError(f"{name} must be an integer >= {minimum}, got {v}")
    return v


def _choice_arg(name: str, value: Any, choices: dict[int, str]) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        v = None
    if v not in choices:
        raise ForceArgumentError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return v


def _float_arg(name: str, value: Any, *, positive: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ForceArgumentError(f"{name} must be a finite number, got {value!r}") from None
    bad = not math.isfinite(v) or (v <= 0.0 if positive else v < 0.0)
    if bad:
        expected = "> 0" if positive else ">= 0"
        raise ForceArgumentError(f"{name} must be a finite number {expected}, got {value!r}")
    return v


def _entries(node: Any, force: Any) -> tuple[np.ndarray, np.ndarray]:
    """Check the entries' shapes and types; return ``node`` (k,) integers and ``force`` float64
    (k, 3). Their values (node range, finiteness) are checked by `reduce_contacts`."""
    node_a = np.asarray(node)
    force_a = np.asarray(force, dtype=np.float64)
    if node_a.ndim != 1:
        raise ForceArgumentError(f"node must be a 1-D array of node indices, got shape {node_a.shape}")
    k = node_a.shape[0]
    if k == 0:
        if force_a.size != 0:
            raise ForceArgumentError(f"force must have shape (0, 3) for 0 nodes, got {force_a.shape}")
        return node_a, force_a
    if node_a.dtype.kind not in "iu":
        raise ForceArgumentError(f"node must hold integers, got dtype {node_a.dtype}")
    if force_a.shape != (k, 3):
        raise ForceArgumentError(f"force must have shape ({k}, 3) to match node, got {force_a.shape}")
    return node_a, force_a


def _value_error(status: int, node: np.ndarray, n_nodes: int) -> ForceArgumentError:
    """The error for a `reduce_contacts` status other than OK."""
    if status == FK.NODE_OUT_OF_RANGE:
        lo, hi = int(node.min()), int(node.max())
        bad = lo if lo < 0 else hi
        return ForceArgumentError(f"node index {bad} is outside [0, n_nodes - 1 = {n_nodes - 1}]")
    return ForceArgumentError("force holds NaN or Inf; every component must be finite (N)")


def _base_force(base_force: Any) -> np.ndarray:
    if base_force is None:
        raise ForceArgumentError("base_force is required for mode 4 (the BaseWrench force_W, N)")
    b = np.asarray(base_force, dtype=np.float64)
    if b.shape != (3,):
        raise ForceArgumentError(f"base_force must have shape (3,), got {b.shape}")
    if not np.isfinite(b).all():
        raise ForceArgumentError("base_force holds NaN or Inf; every component must be finite (N)")
    return b


# ---------------------------------------------------------------------------------------------
# selection


def _select(mode: int, c: np.ndarray, big_f: np.ndarray, tip_bears_force: bool) -> list[AppliedForce]:
    """Apply the mode (0–3) to the approximated cluster forces (possibly none)."""
    n = c.shape[0]
    if mode == 3:
        return [_applied(None, big_f.sum(axis=0) if n else np.zeros(3))]
    if n == 0:
        return []
    big_f.flags.writeable = False  # the rows handed out below are read-only views
    if mode == 0:
        return [AppliedForce(cj, fj) for cj, fj in zip(c.tolist(), big_f)]
    if mode == 1:
        # the tip is the highest node, so its cluster is the last one
        return [AppliedForce(float(c[-1]), big_f[-1])] if tip_bears_force else []
    j = int(np.argmax(np.einsum("ij,ij->i", big_f, big_f))) if n > 1 else 0
    return [AppliedForce(float(c[j]), big_f[j])]


def _reaction(base: np.ndarray) -> AppliedForce:
    """Mode 4: the catheter's reaction on the gripper, -base, at node 0 (0 - b: no negative zeros)."""
    return _applied(0.0, 0.0 - base)


def _log_clusters(c: np.ndarray, big_f: np.ndarray) -> None:
    for j in range(c.shape[0]):
        fx, fy, fz = big_f[j]
        log.info(
            "cluster %d: node %.3f  F_W = [%.6g, %.6g, %.6g] N  |F| = %.6g N",
            j, c[j], fx, fy, fz, float(np.linalg.norm(big_f[j])),
        )


# ---------------------------------------------------------------------------------------------
# public entry points


def warm_kernel() -> None:
    """Load `reduce_contacts` from numba's cache (or compile it) for the arrays callers pass: int64
    nodes (plain numpy), and read-only little-endian int32 nodes with read-only float64 forces
    (views of a received ContactForces). Call it before a loop that must not stall at its first
    contact (~0.1-0.4 s from the cache, seconds to compile)."""
    node, force = np.array([1]), np.ones((1, 3))
    wire = np.frombuffer(node.astype("<i4").tobytes(), "<i4"), np.frombuffer(force.tobytes(), "<f8").reshape(1, 3)
    for n, f in ((node, force), wire):
        FK.reduce_contacts(n, f, 2, 0.0, 1, 0, 2.0)


def handle_forces(
    node: Any,
    force: Any,
    *,
    n_nodes: int,
    force_threshold: float,
    grouping_model: int,
    mode: int,
    clusterization_factor: int,
    sigma_nodes: float = 2.0,
    base_force: Any = None,
    verbosity: bool = False,
) -> list[AppliedForce]:
    """Reduce the contact forces on the catheter to the force(s) to render (see the module doc).

    Args:
        node: (k,) integer node index of each contact entry (repeats allowed; k may be 0).
        force: (k, 3) force of each entry on the catheter, N, world frame W.
        n_nodes: number of catheter nodes (>= 1); node ``n_nodes - 1`` is the tip.
        force_threshold: N (>= 0); a node whose summed force is below it is force-free.
        grouping_model: 0 = Gaussian at the centre of gravity, 1 = at the node of highest |f|.
        mode: 0 all clusters, 1 tip cluster, 2 strongest cluster, 3 sum, 4 base force.
        clusterization_factor: longest run of force-free nodes inside one cluster (>= 0).
        sigma_nodes: Gaussian width σ, in nodes (> 0).
        base_force: (3,) gripper-on-catheter force (``BaseWrench.force_W``), N; required for mode 4.
        verbosity: log every approximated force (node, vector, magnitude) at INFO on
            the ``sim_core.forces`` logger.

    Returns:
        The forces to render, in node order: mode 0 one per cluster; modes 1 and 2 zero or one;
        mode 3 exactly one with ``node=None``; mode 4 exactly one at node 0 with ``-base_force``.

    Raises:
        ForceArgumentError (a ValueError): an unknown mode or grouping model, a negative or
            non-finite threshold, clusterization factor or sigma, shapes that do not match, a node
            index out of range, NaN/Inf in a force, or mode 4 without ``base_force``; the
            message names the argument.
    """
    n_nodes = _int_arg("n_nodes", n_nodes, 1)
    threshold = _float_arg("force_threshold", force_threshold, positive=False)
    grouping_model = _choice_arg("grouping_model", grouping_model, GROUPING_MODELS)
    mode = _choice_arg("mode", mode, MODES)
    clusterization_factor = _int_arg("clusterization_factor", clusterization_factor, 0)
    sigma = _float_arg("sigma_nodes", sigma_nodes, positive=True)
    node_a, force_a = _entries(node, force)
    base = _base_force(base_force) if mode == 4 else None

    if node_a.shape[0] == 0:  # no contact (most steps of a free catheter): no cluster, no node sums
        if base is not None:
            return [_reaction(base)]
        return _select(mode, _NO_C, _NO_F, False)
    # one compiled call: the entries' values checked, summed per node, clustered, approximated
    # (mode 4 too, for the check: it needs no clusters, but a bad entry is an error in every mode)
    status, n, tip_bears_force, c, big_f = FK.reduce_contacts(
        node_a, force_a, n_nodes, threshold, clusterization_factor, grouping_model, sigma)
    if status != FK.OK:
        raise _value_error(status, node_a, n_nodes)
    c, big_f = c[:n], big_f[:n]
    if verbosity:
        _log_clusters(c, big_f)
    if base is not None:
        return [_reaction(base)]
    return _select(mode, c, big_f, tip_bears_force)
