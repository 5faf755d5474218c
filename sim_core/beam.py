"""Discrete geometrically exact rod built from `CatheterParams`: constants (`BeamModel`) and state.

Model (Simo-Reissner / Cosserat rod, 2-node elements, one-point quadrature): node i carries a
position p_i (world) and a frame R_i (material -> world, e1 = tangent). Element e = (i, i+1) of rest
length l0 has the exact strains

    psi = log(R_i^T R_{i+1}),  kappa = psi / l0            (torsion kappa_1, bending kappa_2, kappa_3)
    R_e = R_i exp(psi / 2),    gamma = R_e^T (p_{i+1} - p_i) / l0 - e1   (stretch gamma_1, shear 2, 3)

and the energy E_e = l0/2 [(gamma - gamma0)^T Cg (gamma - gamma0) + (kappa - kappa0)^T Ck (kappa - kappa0)],
Cg = diag(EA, kGA, kGA), Ck = diag(GJ, EI, EI). It is invariant under rigid motions for any rotation
size (no small-angle approximation); the mid-point shear evaluation makes it free of shear locking.
A pre-shaped tip is a rest curvature kappa0_3 over the distal tip_length (rounded to whole elements)
whose integral is tip_angle.
Masses are lumped: m_i = rho A l0 (half at the ends), rotary inertia rho l0 diag(2I, I, I).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_core import _kernels as K
from sim_core import _kernels_step as SK
from sim_core.params import CatheterParams

__all__ = ["BeamModel", "BeamState", "rest_configuration"]


@dataclass(frozen=True)
class BeamModel:
    """Constant arrays of the discretised rod (read-only after construction)."""

    n: int
    l0: float  # m
    Cg: np.ndarray  # (3,) N: EA, kGA, kGA
    Ck: np.ndarray  # (3,) N m^2: GJ, EI, EI
    gam0: np.ndarray  # (n-1, 3) rest stretch/shear
    kap0: np.ndarray  # (n-1, 3) rest curvature (1/m)
    mass: np.ndarray  # (n,) kg
    inertia: np.ndarray  # (n, 3) kg m^2, body frame diagonal
    radius: float  # m, contact (outer) radius

    @classmethod
    def from_params(cls, p: CatheterParams) -> "BeamModel":
        """Build the element constants and lumped masses of `p`."""
        n, l0 = int(p.n_nodes), p.element_length
        Cg = np.array([p.axial_stiffness, p.shear_stiffness, p.shear_stiffness])
        Ck = np.array([p.torsional_stiffness, p.bending_stiffness, p.bending_stiffness])
        gam0 = np.zeros((n - 1, 3))
        kap0 = np.zeros((n - 1, 3))
        if p.tip_length > 0.0 and p.tip_angle != 0.0:
            s_mid = (np.arange(n - 1) + 0.5) * l0  # arc length of element mid-points from the base
            tip = s_mid >= p.length - p.tip_length  # the curved segment, rounded to whole elements
            kap0[tip, 2] = p.tip_angle / (max(int(tip.sum()), 1) * l0)  # total turn = tip_angle exactly
        w = np.full(n, l0)
        w[[0, -1]] = 0.5 * l0
        mass = p.mass_per_length * w
        Im = p.mass_second_moment
        inertia = p.density * w[:, None] * np.array([2.0 * Im, Im, Im])[None, :]
        for a in (Cg, Ck, gam0, kap0, mass, inertia):
            a.setflags(write=False)
        return cls(n, l0, Cg, Ck, gam0, kap0, mass, inertia, p.outer_radius)


@dataclass
class BeamState:
    """Mutable state: preallocated arrays, updated in place by the integrator.

    p (n,3) m world positions, R (n,3,3) frames (material -> world), v (n,3) m/s world velocities,
    w (n,3) rad/s body-frame angular velocities.
    """

    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    w: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "BeamState":
        """A state of n nodes at the origin with identity frames, at rest."""
        R = np.zeros((n, 3, 3))
        R[:] = np.eye(3)
        return cls(np.zeros((n, 3)), R, np.zeros((n, 3)), np.zeros((n, 3)))

    def copy_from(self, other: "BeamState") -> None:
        """Copy every array of `other` into this state (no allocation, one compiled call)."""
        SK.copy_state(self.p, self.R, self.v, self.w, other.p, other.R, other.v, other.w)

    def copy(self) -> "BeamState":
        """A deep copy."""
        return BeamState(self.p.copy(), self.R.copy(), self.v.copy(), self.w.copy())


def rest_configuration(model: BeamModel, p_W_base: np.ndarray, R_W_base: np.ndarray,
                       state: BeamState) -> None:
    """Write the stress-free shape (straight, or with its pre-shaped tip) hanging from the base pose.

    Integrates R_{i+1} = R_i exp(kappa0 l0), p_{i+1} = p_i + R_i exp(kappa0 l0 / 2) e1 l0, which
    zeroes every element strain exactly.
    """
    state.p[0] = p_W_base
    state.R[0] = R_W_base
    E = np.empty((3, 3))
    H = np.empty((3, 3))
    for e in range(model.n - 1):
        psi = model.kap0[e] * model.l0
        K.so3_exp(psi, E)
        K.so3_exp(0.5 * psi, H)
        state.R[e + 1] = state.R[e] @ E
        state.p[e + 1] = state.p[e] + (state.R[e] @ H)[:, 0] * model.l0
    state.v[:] = 0.0
    state.w[:] = 0.0
