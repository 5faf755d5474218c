"""Hand-worked cases for `sim_core.handle_forces`: every mode x grouping, clusterization 0/1/3, thresholds.

The reference input (n_nodes = 10, σ = 2 nodes so 2σ² = 8), summed per node by hand:

    node 1: (1, 0, 0)                     |f| = 1
    node 2: (0, 1, 0) + (0, 1, 0)         f = (0, 2, 0), |f| = 2
    node 5: (0, 0, 3)                     |f| = 3
    node 7: (0.1, 0, 0)                   |f| = 0.1
    node 9: (-1, 0, 0) + (-0.5, 0, 0)     f = (-1.5, 0, 0), |f| = 1.5   (the tip)

Each case below lists the clusters worked out by hand, with their application node c and the
Gaussian weights w_i = exp(-(i - c)² / 8) written out; the cluster force is Σ w_i f_i / Σ w_i.
"""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from sim_core import AppliedForce, handle_forces
from sim_core.forces import ForceArgumentError

N_NODES = 10
NODE = np.array([1, 2, 2, 5, 7, 9, 9])
FORCE = np.array(
    [[1, 0, 0], [0, 1, 0], [0, 1, 0], [0, 0, 3], [0.1, 0, 0], [-1, 0, 0], [-0.5, 0, 0]], dtype=float
)
F = {1: (1.0, 0, 0), 2: (0, 2.0, 0), 5: (0, 0, 3.0), 7: (0.1, 0, 0), 9: (-1.5, 0, 0)}
E = math.exp
TOL = {"rel": 1e-12, "abs": 1e-12}


def mean(weights: dict[int, float]) -> np.ndarray:
    """Σ w_i f_i / Σ w_i over the hand-given weights."""
    num = sum(w * np.array(F[i]) for i, w in weights.items())
    return num / sum(weights.values())


# cluster {1, 2}, grouping 0: c = (1·1 + 2·2) / (1 + 2) = 5/3; (1 - 5/3)² = 4/9, (2 - 5/3)² = 1/9
C12_G0 = (5 / 3, mean({1: E(-4 / 9 / 8), 2: E(-1 / 9 / 8)}))
# cluster {1, 2}, grouping 1: c = 2 (|f_2| = 2 is the largest); w_1 = e^(-1/8), w_2 = 1
C12_G1 = (2.0, mean({1: E(-1 / 8), 2: 1.0}))
C5 = (5.0, np.array([0, 0, 3.0]))
C7 = (7.0, np.array([0.1, 0, 0]))
C9 = (9.0, np.array([-1.5, 0, 0]))
# cluster {5, 7, 9}, grouping 0: c = (3·5 + 0.1·7 + 1.5·9) / 4.6 = 29.2 / 4.6
_c = 29.2 / 4.6
C579_G0 = (_c, mean({5: E(-((5 - _c) ** 2) / 8), 7: E(-((7 - _c) ** 2) / 8), 9: E(-((9 - _c) ** 2) / 8)}))
# cluster {5, 7, 9}, grouping 1: c = 5; w = 1, e^(-4/8), e^(-16/8)
C579_G1 = (5.0, mean({5: 1.0, 7: E(-0.5), 9: E(-2.0)}))
# cluster {1, 2, 5, 9} (node 7 below threshold), grouping 0: c = (1 + 4 + 15 + 13.5) / 7.5 = 33.5 / 7.5
_c = 33.5 / 7.5
C1259_G0 = (_c, mean({i: E(-((i - _c) ** 2) / 8) for i in (1, 2, 5, 9)}))
# grouping 1: c = 5; (1-5)² = 16, (2-5)² = 9, (9-5)² = 16
C1259_G1 = (5.0, mean({1: E(-2.0), 2: E(-9 / 8), 5: 1.0, 9: E(-2.0)}))
# cluster {2, 5, 9}: grouping 0 gives c = (4 + 15 + 13.5) / 6.5 = 5 exactly, the same as grouping 1
C259 = (5.0, mean({2: E(-9 / 8), 5: 1.0, 9: E(-2.0)}))
C2 = (2.0, np.array([0, 2.0, 0]))

# (threshold, clusterization_factor, grouping) -> (clusters in node order, index of the strongest,
# whether the tip bears force)
CASES = {
    # node 7 force-free; gaps 2 (nodes 3, 4) and 3 (nodes 6-8) both split with factor 0 or 1
    "th0.2-cf0-g0": (0.2, 0, 0, [C12_G0, C5, C9], 1, True),
    "th0.2-cf0-g1": (0.2, 0, 1, [C12_G1, C5, C9], 1, True),
    "th0.2-cf1-g0": (0.2, 1, 0, [C12_G0, C5, C9], 1, True),
    "th0.2-cf1-g1": (0.2, 1, 1, [C12_G1, C5, C9], 1, True),
    # factor 3: gaps of 2 and 3 nodes no longer split -> one cluster
    "th0.2-cf3-g0": (0.2, 3, 0, [C1259_G0], 0, True),
    "th0.2-cf3-g1": (0.2, 3, 1, [C1259_G1], 0, True),
    # threshold 0: node 7 bears force; factor 0 splits every gap, factor 1 joins 5-7-9
    "th0-cf0-g0": (0.0, 0, 0, [C12_G0, C5, C7, C9], 1, True),
    "th0-cf0-g1": (0.0, 0, 1, [C12_G1, C5, C7, C9], 1, True),
    "th0-cf1-g0": (0.0, 1, 0, [C12_G0, C579_G0], 1, True),
    "th0-cf1-g1": (0.0, 1, 1, [C12_G1, C579_G1], 1, True),
    # threshold 1.2 N: nodes 1 and 7 are force-free
    "th1.2-cf1-g0": (1.2, 1, 0, [C2, C5, C9], 1, True),
    "th1.2-cf1-g1": (1.2, 1, 1, [C2, C5, C9], 1, True),
    "th1.2-cf3-g0": (1.2, 3, 0, [C259], 0, True),
    "th1.2-cf3-g1": (1.2, 3, 1, [C259], 0, True),
    # threshold 2.5 N: only node 5 remains; the tip is force-free
    "th2.5-cf3-g0": (2.5, 3, 0, [C5], 0, False),
    "th2.5-cf3-g1": (2.5, 3, 1, [C5], 0, False),
    # threshold 5 N: nothing remains
    "th5-cf1-g0": (5.0, 1, 0, [], None, False),
    "th5-cf1-g1": (5.0, 1, 1, [], None, False),
}


def run(mode: int, threshold: float, cf: int, grouping: int, **kw) -> list[AppliedForce]:
    return handle_forces(
        NODE, FORCE, n_nodes=N_NODES, force_threshold=threshold, grouping_model=grouping,
        mode=mode, clusterization_factor=cf, **kw,
    )


def assert_forces(got: list[AppliedForce], expected: list[tuple[float | None, np.ndarray]]) -> None:
    assert len(got) == len(expected), [g.node for g in got]
    for g, (c, f) in zip(got, expected):
        if c is None:
            assert g.node is None
        else:
            assert g.node == pytest.approx(c, **TOL)
        assert g.force.shape == (3,)
        np.testing.assert_allclose(g.force, f, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", CASES)
def test_mode0_every_cluster(case: str) -> None:
    threshold, cf, grouping, clusters, _, _ = CASES[case]
    assert_forces(run(0, threshold, cf, grouping), clusters)


@pytest.mark.parametrize("case", CASES)
def test_mode1_tip_cluster(case: str) -> None:
    threshold, cf, grouping, clusters, _, tip = CASES[case]
    assert_forces(run(1, threshold, cf, grouping), clusters[-1:] if tip else [])


@pytest.mark.parametrize("case", CASES)
def test_mode2_strongest(case: str) -> None:
    threshold, cf, grouping, clusters, strongest, _ = CASES[case]
    assert_forces(run(2, threshold, cf, grouping), [] if strongest is None else [clusters[strongest]])


@pytest.mark.parametrize("case", CASES)
def test_mode3_sum(case: str) -> None:
    threshold, cf, grouping, clusters, _, _ = CASES[case]
    total = sum((f for _, f in clusters), np.zeros(3))
    assert_forces(run(3, threshold, cf, grouping), [(None, total)])


def test_hand_values_in_numbers() -> None:
    """Two of the cases above in plain numbers, so the table cannot share a mistake with the code."""
    # {1, 2} grouping 1: ((1,0,0)·e^-0.125 + (0,2,0)) / (1 + e^-0.125), e^-0.125 = 0.88249690
    got = run(0, 0.2, 0, 1)[0]
    assert got.node == 2.0
    np.testing.assert_allclose(got.force, [0.46879063, 1.06241875, 0.0], atol=5e-9)
    # {2, 5, 9}: weights e^-1.125 = 0.32465247, 1, e^-2 = 0.13533528; sum 1.45998775;
    # F = (-1.5·0.13533528, 2·0.32465247, 3) / 1.45998775
    (got,) = run(1, 1.2, 3, 0)
    assert got.node == pytest.approx(5.0, abs=1e-12)
    np.testing.assert_allclose(got.force, [-0.13904427, 0.44473314, 2.05481176], atol=5e-9)


def test_docstring_worked_example() -> None:
    node = [2, 3, 3, 6, 9]
    force = [(0, 1, 0), (0, 0.5, 0), (0, 0.5, 0), (0.2, 0, 0), (-2, 0, 0)]
    kw = {"n_nodes": 10, "force_threshold": 0.5, "clusterization_factor": 1, "sigma_nodes": 1.0}
    assert_forces(handle_forces(node, force, grouping_model=0, mode=0, **kw),
                  [(2.5, np.array([0, 1, 0])), (9.0, np.array([-2, 0, 0]))])
    assert_forces(handle_forces(node, force, grouping_model=0, mode=1, **kw), [(9.0, np.array([-2, 0, 0]))])
    assert_forces(handle_forces(node, force, grouping_model=0, mode=2, **kw), [(9.0, np.array([-2, 0, 0]))])
    assert_forces(handle_forces(node, force, grouping_model=0, mode=3, **kw), [(None, np.array([-2, 1, 0]))])
    assert_forces(handle_forces(node, force, grouping_model=1, mode=0, **kw),
                  [(2.0, np.array([0, 1, 0])), (9.0, np.array([-2, 0, 0]))])


def test_sigma_changes_weights() -> None:
    """σ = 1: cluster {1, 2} with grouping 1 has weights e^(-1/2) and 1."""
    got = run(0, 0.2, 0, 1, sigma_nodes=1.0)[0]
    w = E(-0.5)
    np.testing.assert_allclose(got.force, [w / (1 + w), 2 / (1 + w), 0], rtol=1e-12)


def test_cancelling_entries_make_a_node_force_free_at_zero_threshold() -> None:
    # node 4 gets +1 and -1 N: zero net force, so with factor 0 it separates nodes 3 and 5
    node = [3, 4, 4, 5]
    force = [(0, 0, 1), (1, 0, 0), (-1, 0, 0), (0, 0, 2)]
    got = handle_forces(node, force, n_nodes=6, force_threshold=0.0, grouping_model=0, mode=0,
                        clusterization_factor=0)
    assert_forces(got, [(3.0, np.array([0, 0, 1])), (5.0, np.array([0, 0, 2]))])


def test_threshold_is_inclusive() -> None:
    """|f_i| == threshold bears force; just above it does not."""
    kw = {"n_nodes": 3, "grouping_model": 0, "mode": 0, "clusterization_factor": 0}
    assert len(handle_forces([1], [(0, 0.5, 0)], force_threshold=0.5, **kw)) == 1
    assert handle_forces([1], [(0, 0.5, 0)], force_threshold=0.5000001, **kw) == []


def test_grouping1_tie_takes_lowest_node_and_mode2_tie_takes_first_cluster() -> None:
    node = [0, 1, 5]
    force = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    kw = {"n_nodes": 6, "force_threshold": 0.0, "grouping_model": 1, "clusterization_factor": 0, "sigma_nodes": 2.0}
    w = E(-1 / 8)
    # cluster {0, 1}: |f| tie -> c = 0, weights 1, e^(-1/8); |F| = sqrt(1 + w²)/(1 + w) < 1
    assert_forces(handle_forces(node, force, mode=0, **kw),
                  [(0.0, np.array([1, w, 0]) / (1 + w)), (5.0, np.array([0, 0, 1]))])
    # magnitudes 1 and 1 in the other layout: the first in node order wins
    got = handle_forces([0, 5], [(0, 1, 0), (1, 0, 0)], mode=2, **kw)
    assert_forces(got, [(0.0, np.array([0, 1, 0]))])


def test_mode1_is_empty_when_the_tip_is_force_free_even_inside_the_reach_of_a_cluster() -> None:
    # node 7 bears force, nodes 8, 9 (tip) are free: factor 3 would bridge that gap, but the tip has no force
    got = handle_forces([7], [(1, 0, 0)], n_nodes=10, force_threshold=0.0, grouping_model=0, mode=1,
                        clusterization_factor=3)
    assert got == []


def test_no_entries() -> None:
    kw = {"n_nodes": 5, "force_threshold": 0.0, "grouping_model": 0, "clusterization_factor": 1}
    for mode in (0, 1, 2):
        assert handle_forces(np.zeros(0, int), np.zeros((0, 3)), mode=mode, **kw) == []
    (total,) = handle_forces([], [], mode=3, **kw)
    assert total.node is None and np.array_equal(total.force, np.zeros(3))


# ------------------------------------------------------------------------------------- mode 4


@pytest.mark.parametrize("grouping", [0, 1])
@pytest.mark.parametrize("cf", [0, 1, 3])
def test_mode4_renders_the_reaction_at_node_zero(grouping: int, cf: int) -> None:
    (got,) = run(4, 0.2, cf, grouping, base_force=[2.0, -0.5, 0.25])
    assert got.node == 0.0
    np.testing.assert_array_equal(got.force, [-2.0, 0.5, -0.25])


def test_mode4_in_equilibrium_equals_the_contact_resultant() -> None:
    """Static catheter, no weight: base force + Σ contacts = 0, so mode 4 feels Σ contacts."""
    base = -FORCE.sum(axis=0)  # (-1 + 0.1 - 1 - 0.5, ...) = -(-0.4, 2, 3) -> (0.4, -2, -3)
    np.testing.assert_allclose(base, [0.4, -2.0, -3.0])
    (got,) = run(4, 0.0, 0, 0, base_force=base)
    np.testing.assert_allclose(got.force, [-0.4, 2.0, 3.0], atol=1e-15)
    # pushing into a wall along +X: the contact pushes back (-X), the gripper pushes (+X),
    # and the rendered force is -X in mode 4 as in mode 3
    (m3,) = handle_forces([9], [(-1.0, 0, 0)], n_nodes=10, force_threshold=0, grouping_model=0,
                          mode=3, clusterization_factor=0)
    (m4,) = handle_forces([9], [(-1.0, 0, 0)], n_nodes=10, force_threshold=0, grouping_model=0,
                          mode=4, clusterization_factor=0, base_force=[1.0, 0, 0])
    assert m3.force[0] < 0 and m4.force[0] < 0


def test_mode4_ignores_the_threshold() -> None:
    (got,) = run(4, 100.0, 1, 0, base_force=[0.01, 0, 0])
    np.testing.assert_array_equal(got.force, [-0.01, 0, 0])


def test_mode4_without_base_force_names_the_argument() -> None:
    with pytest.raises(ValueError, match="base_force"):
        run(4, 0.0, 1, 0)


# ---------------------------------------------------------------------------------- validation

GOOD = {"n_nodes": N_NODES, "force_threshold": 0.0, "grouping_model": 0, "mode": 1, "clusterization_factor": 1}


@pytest.mark.parametrize(
    "change, name",
    [
        ({"mode": 5}, "mode"),
        ({"mode": -1}, "mode"),
        ({"mode": 1.5}, "mode"),
        ({"grouping_model": 2}, "grouping_model"),
        ({"force_threshold": -0.1}, "force_threshold"),
        ({"force_threshold": float("nan")}, "force_threshold"),
        ({"force_threshold": "x"}, "force_threshold"),
        ({"clusterization_factor": -1}, "clusterization_factor"),
        ({"clusterization_factor": 1.5}, "clusterization_factor"),
        ({"sigma_nodes": 0.0}, "sigma_nodes"),
        ({"sigma_nodes": float("inf")}, "sigma_nodes"),
        ({"n_nodes": 0}, "n_nodes"),
        ({"n_nodes": 9}, "node index 9"),
        ({"node": NODE.reshape(1, -1)}, "node"),
        ({"node": NODE.astype(float)}, "node must hold integers"),
        ({"node": np.array([-1, 2, 2, 5, 7, 9, 9])}, "node index -1"),
        ({"force": FORCE[:, :2]}, "force must have shape"),
        ({"force": FORCE[:-1]}, "force must have shape"),
        ({"force": np.where(FORCE == 3, np.nan, FORCE)}, "force holds NaN"),
        ({"force": np.where(FORCE == 3, np.inf, FORCE)}, "force holds NaN or Inf"),
        ({"mode": 4, "base_force": [1.0, 2.0]}, "base_force must have shape"),
        ({"mode": 4, "base_force": [1.0, np.nan, 0.0]}, "base_force holds NaN"),
    ],
)
def test_invalid_arguments_raise_value_error_naming_the_argument(change: dict, name: str) -> None:
    kw = {**GOOD, "node": NODE, "force": FORCE, **change}
    node, force = kw.pop("node"), kw.pop("force")
    with pytest.raises(ForceArgumentError, match=name) as info:
        handle_forces(node, force, **kw)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------- output contract


def test_verbosity_logs_every_approximated_force(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="sim_core.forces"):
        run(1, 0.2, 0, 1, verbosity=True)
    lines = [r.getMessage() for r in caplog.records if r.name == "sim_core.forces"]
    assert len(lines) == 3  # clusters {1,2}, {5}, {9}
    assert "node 2.000" in lines[0] and "node 5.000" in lines[1] and "node 9.000" in lines[2]
    assert "[0, 0, 3] N" in lines[1] and "|F| = 3 N" in lines[1]
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="sim_core.forces"):
        run(1, 0.2, 0, 1)
    assert not caplog.records


def test_outputs_are_read_only_and_independent_of_the_input() -> None:
    force = FORCE.copy()
    out = run(0, 0.2, 0, 0) + handle_forces(NODE, force, **{**GOOD, "mode": 4}, base_force=[1.0, 0, 0])
    for a in out:
        with pytest.raises(ValueError):
            a.force[0] = 1.0
    force[:] = 0.0
    assert out[1].force[2] == 3.0
    assert AppliedForce(1.0, np.array([3.0, 4.0, 0.0])).magnitude == 5.0


# ----------------------------------------------------------------------------- against a reference


def reference(node: np.ndarray, force: np.ndarray, n_nodes: int, threshold: float, cf: int,
              grouping: int, sigma: float) -> list[tuple[float, np.ndarray]]:
    """Steps 1-3 of the module docstring written out in plain Python, one cluster at a time."""
    f = [np.zeros(3) for _ in range(n_nodes)]
    for i, fi in zip(node.tolist(), force):
        f[i] = f[i] + fi
    m = [float(np.sqrt(v @ v)) for v in f]
    bearing = [i for i in range(n_nodes) if m[i] > 0.0 and m[i] >= threshold]
    clusters: list[list[int]] = []
    for i in bearing:
        if clusters and i - clusters[-1][-1] - 1 <= cf:
            clusters[-1].append(i)
        else:
            clusters.append([i])
    out = []
    for cl in clusters:
        if grouping == 0:
            c = sum(m[i] * i for i in cl) / sum(m[i] for i in cl)
        else:
            c = float(max(cl, key=lambda i: (m[i], -i)))
        w = {i: math.exp(-((i - c) ** 2) / (2 * sigma * sigma)) for i in cl}
        out.append((c, sum((w[i] * f[i] for i in cl), np.zeros(3)) / sum(w.values())))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_every_cluster_matches_a_plain_reference_on_random_contacts(seed: int) -> None:
    """Random forces (not exact in binary), random clusters, both grouping models, and the node
    dtypes the callers pass: int32 read-only views of a wire buffer (the forces service), int64."""
    rng = np.random.default_rng(seed)
    n_nodes = int(rng.integers(2, 120))
    k = int(rng.integers(1, 250))
    node = rng.integers(0, n_nodes, size=k)
    force = rng.normal(scale=0.3, size=(k, 3))
    threshold = float(rng.choice([0.0, 0.2, 0.6]))
    cf, grouping, sigma = int(rng.integers(0, 4)), int(seed % 2), float(rng.choice([0.7, 2.0, 5.0]))
    wire_node = np.frombuffer(node.astype("<i4").tobytes(), dtype="<i4")
    wire_force = np.frombuffer(force.tobytes(), dtype="<f8").reshape(k, 3)
    expected = reference(node, force, n_nodes, threshold, cf, grouping, sigma)
    for n_arr, f_arr in ((node, force), (wire_node, wire_force)):
        got = handle_forces(n_arr, f_arr, n_nodes=n_nodes, force_threshold=threshold, grouping_model=grouping,
                            mode=0, clusterization_factor=cf, sigma_nodes=sigma)
        assert len(got) == len(expected)
        for a, (c, big_f) in zip(got, expected):
            assert a.node == pytest.approx(c, rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(a.force, big_f, rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("grouping", [0, 1])
def test_a_sigma_far_below_a_node_gives_the_nearest_nodes_force_not_nan(grouping: int) -> None:
    """exp(-(i - c)² / 2σ²) underflows to 0 for every node when σ = 1e-3 nodes and c = 2.75: the
    weighted mean would be 0/0. Its limit as σ -> 0 is the force of the node nearest c."""
    node, force = np.array([2, 3]), np.array([[0.0, 1.0, 0.0], [0.0, 3.0, 0.0]])
    (a,) = handle_forces(node, force, n_nodes=10, force_threshold=0.0, grouping_model=grouping, mode=0,
                         clusterization_factor=1, sigma_nodes=1e-3)
    assert a.node == (2.75 if grouping == 0 else 3.0)  # (1·2 + 3·3) / 4; the node of highest |f|
    np.testing.assert_array_equal(a.force, [0.0, 3.0, 0.0])
    # equidistant nodes share the limit: c = 2.5 between two equal magnitudes
    (b,) = handle_forces(node, np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), n_nodes=10, force_threshold=0.0,
                         grouping_model=0, mode=0, clusterization_factor=1, sigma_nodes=1e-3)
    assert b.node == 2.5
    np.testing.assert_array_equal(b.force, [0.5, 0.5, 0.0])
