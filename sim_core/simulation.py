"""`Simulation`: the catheter rod attached to a gripper, stepped implicitly against a vessel wall.

Declare, then run: the constructor builds the constant model, the preallocated state and the
Newton workspace; `step()` moves the gripper target, solves one backward-Euler step with contact
(`sim_core.integrator`), then detects the contacts of the next step (`sim_core.contact`). Every
getter returns a fresh array. Units SI, world frame W (+X = insertion direction at home).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_core import _kernels as K
from sim_core import _kernels_detect as DK
from sim_core import _kernels_fused as FK
from sim_core import _kernels_step as SK
from sim_core.beam import BeamModel, BeamState, rest_configuration
from sim_core.contact import ContactSet
from sim_core.vessel import Vessel, vessel_from_scene
from sim_core.integrator import Workspace, solve_newton
from sim_core.params import CatheterParams

__all__ = ["Simulation", "SimulationDiverged", "StaticSolveFailed", "Contacts", "StepStats", "GripperPoseError"]


#: N: the last normal force the adaptive barrier stiffness may follow (see `_detect`).
KAPPA_FORCE_CAP_N = 2.0
#: m: default barrier distance (the contact skin: a wall force acts on a gap below it). 0.1 mm,
#: NEIGHBOUR_GAP, so every contact carrying force has its facet-neighbour planes; against 20 um,
#: interleaved on the 150 mm insertion: Newton iterations per step 2.92 -> 2.32, step time -15 %
#: (-17 % on the contact steps), fewer sub-stepped steps (25 -> 21), lower force peaks. Wider
#: than NEIGHBOUR_GAP it fails: 0.2 mm left force-carrying contacts without their facet planes
#: (485 sub-stepped steps). See docs/physics.md.
BARRIER_DISTANCE_M = 1.0e-4
# extra wall planes (facet neighbours) for contacts closer than NEIGHBOUR_GAP, found by probing
# NEIGHBOUR_PROBE m along the wall; planes whose normals agree within NEIGHBOUR_COS are one plane
NEIGHBOUR_GAP = 1.0e-4
NEIGHBOUR_PROBE = 2.0e-4
NEIGHBOUR_COS = 0.9995
# a step that moves the catheter farther than this is redone in (at most MAX_SUBSTEPS) sub-steps:
# tangent planes of a 3 mm lumen stay within r d^2 / 2 ~ 7 um of the wall over 0.2 mm
MAX_STEP_MOTION_M = 2.0e-4
MAX_SUBSTEPS = 32
# rows of the detection farther than contact distance + SKIN_MARGIN_M from the wall (after the
# motion since their last query) are not queried again (see Simulation._query_rows)
SKIN_MARGIN_M = 5.0e-5
# radial clearance of the introducer sheath around the catheter, behind the inlet (at most)
INTRODUCER_CLEARANCE_M = 2.0e-3
# a step that leaves a row deeper than this in the wall is solved again with that row's wall
# plane pinned (at most MAX_PLANE_RETRIES times)
PENETRATION_RETRY_M = 1.0e-5
MAX_PLANE_RETRIES = 3
#: the empty constraint set (zero-size arrays: nothing can be written into it)
_NO_CONSTRAINTS = ContactSet()
_NO_ROWS, _NO_ACC, _NO_3 = np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3))  # 'none' for the row kernels
_NO_PLANES = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))


class SimulationDiverged(RuntimeError):
    """A step produced NaN/inf, exploding velocities or a singular system; the last good state was restored."""


class StaticSolveFailed(RuntimeError):
    """solve_static did not reach equilibrium within its iteration budget (the state is left unchanged)."""


class GripperPoseError(ValueError):
    """A gripper pose or increment is malformed (wrong shape, not finite, zero quaternion)."""


@dataclass(frozen=True)
class Contacts:
    """Active contacts of the last step (k of them), forces on the catheter in N, world frame.

    node (k,) int32 nearest node of the contact point; segment (k,) int32 element index; s (k,)
    parameter along the element in [0, 1]; point (k,3) wall point (m); normal (k,3) unit, into the
    lumen; force (k,3) total = normal_force * normal + friction_force; normal_force (k,) >= 0;
    friction_force (k,3) tangential.
    """

    node: np.ndarray
    segment: np.ndarray
    s: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    force: np.ndarray
    normal_force: np.ndarray
    friction_force: np.ndarray

    def __len__(self) -> int:
        return int(self.node.shape[0])

    def per_node(self, n_nodes: int) -> np.ndarray:
        """Contact forces lumped on nodes by the segment parameter (linear shape functions), (n_nodes, 3) N."""
        out = np.zeros((n_nodes, 3))
        np.add.at(out, self.segment, (1.0 - self.s)[:, None] * self.force)
        np.add.at(out, self.segment + 1, self.s[:, None] * self.force)
        return out


@dataclass
class StepStats:
    """Figures of the last step: wall time (s), contacts, Newton iterations, convergence, residual (N:
    the largest free-node residual of the last Newton iterate evaluated, which for a converged
    dynamic step is the one before the final, sub-tolerance increment), sub-steps it was redone in
    (1 = none)."""

    wall_time_s: float = 0.0
    active_contacts: int = 0
    constraints: int = 0
    solver_iterations: int = 0
    converged: bool = True
    residual: float = 0.0
    substeps: int = 1
    retries: int = 0
    queried: int = 0
    fused: bool = False  # the step ran as one compiled call (`Simulation.fused_step`)


@dataclass(frozen=True)
class _SolverSettings:
    # Newton iterations per (sub-)step. With 10, where the tip jams and snaps at a bend, 30 of the
    # 3000 insertion steps were redone in up to 32 sub-steps whose solves mostly stopped at the cap
    # too, and 7 steps ended on a capped solve. 20 (interleaved 3000-step insertions): 25 sub-stepped,
    # 1 ended capped, 2.92 instead of 2.98 iterations per step, p99 2.9-4.2 instead of 6.5-9.6 ms
    max_iter: int = 20
    # a step has converged when Newton's next increment is below these (m, rad); convergence is
    # quadratic by then. Against a 1e-10 m solve of the same steps of the insertion bench (20 steps):
    # 5e-7 m leaves <= 16 nm in the node positions, <= 13 mN in a contact force (of up to 4.9 N) and
    # <= 0.08 mN in the base force; 1e-7 m left 0.3 nm / 0.03 mN / 0.002 mN for 0.56 more Newton
    # iterations per contact step (4.41 vs 3.85 with >= 50 contacts, ~13 % of the solve)
    tol_x: float = 5e-7  # m, Newton increment
    tol_r: float = 5e-5  # rad
    max_rot_step: float = 0.5  # rad per iteration
    # m per Newton iteration in a vessel (a trust region): the step's minimiser is then the local one,
    # not a snap to another buckled shape that the line search would accept as an energy decrease
    max_dx_step: float = 1.0e-4
    max_backtracks: int = 20  # line-search halvings per iteration
    kappa_factor: float = 1e-4  # barrier stiffness / max translational diagonal of the tangent
    max_speed: float = 100.0  # m/s, above which a step is declared diverged
    # dynamics: while the iterate stays this close (m) to the step's first one, its iterations take
    # the beam tangent K_n assembled there (the trial points assemble the gradient only); 0: never
    freeze_distance: float = 5e-5
    # dynamics, in a calm step (see freeze_distance): after a full step below this many tolerances,
    # the next increment is first tried with the last iteration's factor (a chord step), which ends
    # the solve if below a tenth of the tolerance; 0: never
    chord_below: float = 10.0


def _as_vec(x: Any, n: int, what: str) -> np.ndarray:
    # a copy: the caller's array (often a read-only view of a message) is neither aliased nor
    # handed to the compiled kernels as a read-only type they would be compiled again for
    a = np.array(x, dtype=float).reshape(-1)
    # math.isfinite on the few values: np.isfinite(a).all() costs ~4 us per call on a 3-vector
    if a.shape != (n,) or not all(map(math.isfinite, a.tolist())):
        raise GripperPoseError(f"{what} must be {n} finite numbers, got {x!r}")
    return a


def _quat_to_R(q_xyzw: Any) -> np.ndarray:
    x, y, z, w = _as_vec(q_xyzw, 4, "quaternion (x, y, z, w)").tolist()
    if math.hypot(x, y, z, w) < 1e-12:
        raise GripperPoseError(f"quaternion {q_xyzw!r} has zero norm; expected a unit (x, y, z, w)")
    # K.quat_to_mat's operations, in its order, on plain floats (bit for bit the same; tested):
    # a kernel call costs more than these few products in its argument dispatch
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
                     [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
                     [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)]])


def _R_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    K.mat_to_quat(np.ascontiguousarray(R), q)
    return q


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation matrix taking unit vector a to unit vector b."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [0.0, 1.0, 0.0])
        v = math.pi * axis / np.linalg.norm(axis)
    else:
        v = v / s * math.atan2(s, c)
    R = np.empty((3, 3))
    K.so3_exp(v, R)
    return R


class Simulation:
    """Catheter rod + gripper + optional vessel, stepped with backward Euler and frictional contact.

    Args:
        params: catheter description (SI).
        vessel: object with the `Vessel` query interface (`insertion_point`, `insertion_direction`,
            `query_capsules`), or None for free space.
        dt: time step (s). gravity: (3,) m/s^2 world. friction: Coulomb mu (>= 0).
        rayleigh_mass: alpha (1/s); rayleigh_stiffness: beta (s); damping D = alpha M + beta K.
        alarm_distance, contact_distance: m; sub-capsules closer than the alarm distance are tracked,
            those closer than the contact distance are constraints (non-penetration: clearance >= 0).
        contact_subdivisions: sub-capsules per element tested against the wall.
        barrier_distance: m, gap below which the non-penetration barrier acts (the contact "skin":
            a catheter held, or started, closer than this to a wall is pushed off it).
        stick_velocity: m/s, slip speed below which Coulomb friction is smoothed (static friction).
        introducer: guide the catheter behind the inlet in a straight sheath of the inlet's radius
            (None = for mesh vessels, not for analytic tubes); without it, only elements past the
            inlet plane are tested against the wall.
        max_newton_iterations: cap per step (a step never hangs).

    With no vessel the catheter starts straight along +X from the gripper at the origin; with a
    vessel the gripper starts on the insertion axis with the catheter tip at the inlet.
    """

    def __init__(self, params: CatheterParams | None = None, vessel: Any = None, dt: float = 1e-3,
                 gravity: Any = (0.0, 0.0, -9.81), friction: float = 0.1, rayleigh_mass: float = 0.1,
                 rayleigh_stiffness: float = 0.1, alarm_distance: float = 1.5e-3,
                 contact_distance: float = 1.0e-3, contact_subdivisions: int = 4,
                 max_newton_iterations: int = 20, barrier_distance: float = BARRIER_DISTANCE_M,
                 stick_velocity: float = 1.0e-3, introducer: bool | None = None) -> None:
        self.params = params if params is not None else CatheterParams()
        if not dt > 0.0:
            raise ValueError(f"dt = {dt!r}: expected a time step > 0 s")
        if friction < 0.0:
            raise ValueError(f"friction = {friction!r}: expected a Coulomb coefficient >= 0")
        if not 0.0 <= contact_distance <= alarm_distance:
            raise ValueError(f"contact_distance = {contact_distance!r} m must be in [0, alarm_distance = "
                             f"{alarm_distance!r} m]")
        self.model = BeamModel.from_params(self.params)
        self.vessel = vessel
        self.dt = float(dt)
        self.gravity = _as_vec(gravity, 3, "gravity")
        self.friction = float(friction)
        self.rayleigh_mass = float(rayleigh_mass)
        self.rayleigh_stiffness = float(rayleigh_stiffness)
        self.alarm_distance = float(alarm_distance)
        self.contact_distance = float(contact_distance)
        self.subdivisions = int(contact_subdivisions)
        self.barrier_distance = float(barrier_distance)
        self.stick_velocity = float(stick_velocity)
        self.settings = _SolverSettings(max_iter=int(max_newton_iterations))
        n = self.model.n
        self.state = BeamState.zeros(n)
        self._saved = BeamState.zeros(n)
        self._guess = BeamState.zeros(n)
        self._start = BeamState.zeros(n)  # a step's initial state, for its retries (_advance_checked)
        self._ws = Workspace(n)
        self._f_user = np.zeros((n, 6))
        self._f_ext = np.zeros((n, 6))
        self._dp0 = np.zeros(3)
        self._shift = np.zeros(3)
        #: the Newton guess moves the catheter with the gripper's unpredicted displacement (see
        #: `_prepare_guess`); False: velocity extrapolation alone
        self.guess_follows_gripper = True
        #: the Newton guess extrapolates the mean of the last two steps' velocities (see
        #: `_prepare_guess`); False: the last step's alone
        self.guess_velocity_average = True
        #: identical constraints (a sub-capsule witness at its start or end and the boundary-point
        #: row there) are evaluated once with their multiplicity (`DK.twin_constraints`; the same
        #: potential to rounding); False: each on its own
        self.merge_twin_constraints = True
        #: the common step in a mesh vessel (no sub-steps) runs as one compiled call
        #: (`FK.mesh_step`: the same kernels in the same order, bit-for-bit the Python chain's
        #: results); False: the Python chain always
        self.fused_step = True
        self._skin: dict[str, np.ndarray] | None = None  # detection cache (see _query_rows)
        self._pinned: tuple[np.ndarray, ...] | None = None  # planes of a retried step
        self.detection_skin = True  # False: query every row every step (same results, slower)
        self._home = self._home_pose()
        if vessel is not None:  # the inlet plane of the behind-the-inlet tests (as the vessel gives it)
            self._inlet_p = np.ascontiguousarray(vessel.insertion_point, dtype=float)
            self._inlet_d = np.ascontiguousarray(vessel.insertion_direction, dtype=float)
        from sim_core.analytic_vessels import AnalyticTube

        use_sheath = introducer if introducer is not None else not isinstance(vessel, AnalyticTube)
        self._smooth_wall = isinstance(vessel, AnalyticTube)
        # the mesh vessel reports each capsule's start sample (`Vessel.query_capsules` start)
        self._capsule_starts = isinstance(vessel, Vessel)
        self._introducer = self._make_introducer() if (vessel is not None and use_sheath) else None
        self._mesh_rows = self._mesh_row_arguments()
        self.reset()

    # ------------------------------------------------------------------ construction helpers
    def _home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        if self.vessel is None:
            return np.zeros(3), np.eye(3)
        d = np.asarray(self.vessel.insertion_direction, float)
        d = d / np.linalg.norm(d)
        p_in = np.asarray(self.vessel.insertion_point, float)
        # tip 1 um before the inlet plane so that no node starts inside the wall test region
        return p_in - (self.params.length + 1e-6) * d, _rotation_between(np.array([1.0, 0.0, 0.0]), d)

    @classmethod
    def from_scene(cls, scene: Any = None) -> "Simulation":
        """Build from a scene: a path, a `sim_core.scene.Scene`, or None for the packaged default.

        Maps the scene's mm/deg/MPa keys to SI; loads and poses the vessel. Raises
        sim_core.scene.ConfigError for a bad scene and sim_core.vessel.VesselError for a bad mesh.
        """
        from sim_core.scene import Scene, load_scene

        sc = scene if isinstance(scene, Scene) else load_scene(None if scene is None else Path(scene))
        c, sm, ct = sc.catheter, sc.simulation, sc.contact
        params = CatheterParams(length=c.length, n_nodes=int(c.n_nodes), outer_radius=c.outer_radius,
                                inner_radius=c.inner_radius,
                                fem_radius=None if c.fem_radius_mm is None else c.fem_radius,
                                density=c.density, young_modulus=c.young_modulus,
                                poisson_ratio=c.poisson_ratio, tip_angle=c.tip_angle,
                                tip_length=c.tip_length)
        sim = cls(params, vessel=vessel_from_scene(sc), dt=sm.dt, gravity=tuple(sm.gravity),
                  friction=ct.friction, rayleigh_mass=sm.rayleigh_mass,
                  rayleigh_stiffness=sm.rayleigh_stiffness, alarm_distance=ct.alarm_distance,
                  contact_distance=ct.contact_distance)
        if sc.controller.automatic:
            sim.set_auto_insertion(sc.controller.auto_insertion_speed)
        return sim

    def reset(self) -> None:
        """Return to the initial state: rest shape at the home gripper pose, time 0, no contacts."""
        self._p_target, self._R_target = self._home[0].copy(), self._home[1].copy()
        rest_configuration(self.model, self._p_target, self._R_target, self.state)
        self._auto_speed: float | None = None
        self.time = 0.0
        self.step_index = 0
        # previous normal force per contact slot: sub-capsule witnesses, boundary points, the tip
        # (sized here, so a change of `subdivisions` takes effect at the next reset)
        self._lag_normal = np.zeros(self._row_count())
        self._skin = None
        self._base_wrench = (np.zeros(3), np.zeros(3))
        self._wrench_src = (np.zeros(6), np.eye(3))
        self._no_contacts = self._empty_contacts()
        self._contacts = self._no_contacts
        self._contact_src = None
        self._internal = np.zeros((self.model.n - 1, 6))
        self._v_prev, self._w_prev = np.zeros((self.model.n, 3)), np.zeros((self.model.n, 3))
        # a step's start: the slots' forces and the previous velocities (`_advance_checked`, `_fused`)
        self._lag0 = np.zeros_like(self._lag_normal)
        self._v_prev0, self._w_prev0 = np.zeros((self.model.n, 3)), np.zeros((self.model.n, 3))
        self.stats = StepStats()
        self._detect()

    # ------------------------------------------------------------------ gripper commands
    def set_gripper_pose(self, position: Any, quat_xyzw: Any) -> None:
        """Set the gripper target (m, world; unit quaternion xyzw); the base reaches it at the next step."""
        self._p_target = _as_vec(position, 3, "gripper position")
        self._R_target = _quat_to_R(quat_xyzw)

    def gripper_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded gripper pose: position (3,) m and quaternion (4,) xyzw, world frame."""
        return self._p_target.copy(), _R_to_quat(self._R_target)

    def move_gripper(self, translation: Any = (0.0, 0.0, 0.0), rotation: Any = (0.0, 0.0, 0.0)) -> None:
        """Increment the gripper target: translation (3,) m world; rotation (3,) rad rotation vector in
        the world frame, applied about the gripper position."""
        dp = _as_vec(translation, 3, "translation increment")
        dr = _as_vec(rotation, 3, "rotation increment")
        E = np.empty((3, 3))
        K.so3_exp(dr, E)
        self._p_target = self._p_target + dp
        self._R_target = E @ self._R_target

    def set_auto_insertion(self, speed_m_s: float | None) -> None:
        """Automatic insertion at `speed_m_s` (m/s) along the gripper's insertion axis; None stops it."""
        if speed_m_s is not None and not math.isfinite(speed_m_s):
            raise GripperPoseError(f"auto insertion speed {speed_m_s!r} must be finite (m/s) or None")
        self._auto_speed = None if speed_m_s is None else float(speed_m_s)

    def set_external_force(self, node: int, force: Any) -> None:
        """Dead load (N, world frame) on `node` (negative indices from the tip); replaces the previous one."""
        self._f_user[self._node_index(node), 0:3] = _as_vec(force, 3, "external force")

    def clear_external_forces(self) -> None:
        """Remove every dead load set with set_external_force."""
        self._f_user[:] = 0.0

    def set_configuration(self, p_W: Any, quat_xyzw: Any) -> None:
        """Place every node (positions (n,3) m, quaternions (n,4) xyzw) at rest; the gripper target
        becomes node 0's pose. Raises GripperPoseError on wrong shapes."""
        p = np.asarray(p_W, float)
        q = np.asarray(quat_xyzw, float)
        n = self.model.n
        if p.shape != (n, 3) or q.shape != (n, 4) or not (np.isfinite(p).all() and np.isfinite(q).all()):
            raise GripperPoseError(f"configuration must be finite arrays ({n},3) and ({n},4), got {p.shape}, {q.shape}")
        self.state.p[:] = p
        for i in range(n):
            K.quat_to_mat(q[i].copy(), self.state.R[i])
        self.state.v[:] = 0.0
        self.state.w[:] = 0.0
        self._v_prev[:] = 0.0
        self._w_prev[:] = 0.0
        self._p_target, self._R_target = p[0].copy(), self.state.R[0].copy()
        self._lag_normal[:] = 0.0
        self._detect()

    def _node_index(self, node: int) -> int:
        n = self.model.n
        if not -n <= int(node) < n:
            raise IndexError(f"node {node} out of range for {n} nodes")
        return int(node) % n

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance n steps of dt. Raises SimulationDiverged (state restored to the last good step)."""
        for _ in range(int(n)):
            t0 = time.perf_counter()
            self.stats.substeps = 1
            self.stats.retries = 0
            self.stats.fused = False
            if self._auto_speed is not None:
                # in place: _p_target is never handed out (gripper_pose copies it)
                SK.advance_along(self._p_target, self._R_target, self._auto_speed * self.dt)
            if self.vessel is None:
                self._advance()
            else:
                self._advance_checked()  # detects at the result
            self.time += self.dt
            self.step_index += 1
            self.stats.wall_time_s = time.perf_counter() - t0

    def _advance_checked(self) -> None:
        """`_advance`, then detection at the result; a row found deeper than PENETRATION_RETRY_M in
        the wall (a facet none of the step's planes covered) pins its wall plane and the step is
        solved again from its start with it, up to MAX_PLANE_RETRIES times."""
        start, lag0, cset0 = self._start, self._lag0, self._cset
        fused = self._fused()  # the first attempt done in one compiled call (keeps start and lag0)
        if not fused:
            start.copy_from(self.state)
            lag0[:] = self._lag_normal
        try:
            for attempt in range(MAX_PLANE_RETRIES + 1):
                if attempt or not fused:
                    self._advance()
                    self._detect()
                c = self._cset
                if attempt == MAX_PLANE_RETRIES or not DK.any_below(c.gap0, -PENETRATION_RETRY_M):
                    return
                deep = np.nonzero(c.gap0 < -PENETRATION_RETRY_M)[0]
                pin = (c.elem[deep], c.s[deep], c.point[deep], c.normal[deep], c.sub[deep])
                self._pinned = pin if self._pinned is None else tuple(
                    np.concatenate([a, b]) for a, b in zip(self._pinned, pin))
                self.state.copy_from(start)
                self._lag_normal[:] = lag0
                self._detect()  # the step's constraints again, with the pinned planes
                self.stats.retries = attempt + 1
        except SimulationDiverged:
            self.state.copy_from(start)
            self._lag_normal[:] = lag0
            self._cset = cset0
            raise
        finally:
            if self._pinned is not None:
                self._pinned = None
                self._detect()  # the next step's constraints, without this step's pins

    def _fused(self) -> bool:
        """`_advance` then `_detect` in one compiled call (`FK.mesh_step`) where `_detect` takes
        `_detect_mesh` and the step needs no sub-steps; also keeps the step's start in `_start` and
        `_lag0`. Returns False, having changed nothing, where it does not apply or the step is to
        be redone in sub-steps (the Python chain then runs it from the start)."""
        if not (self.fused_step and self._mesh_detection()):
            return False
        sk = self._skin  # made by the detection after the last step (or the reset)
        if sk is None or sk["clear"].shape[0] != self._row_count():
            return False
        m, s, ws, c, st, g, sv = self.model, self.state, self._ws, self._cset, self.settings, self._guess, self._saved
        start = self._start
        code, active, force, detected = FK.mesh_step(
            s.p, s.R, s.v, s.w, start.p, start.R, start.v, start.w, sv.p, sv.R, sv.v, sv.w, g.p, g.R, g.v, g.w,
            self._v_prev, self._w_prev, self._v_prev0, self._w_prev0, self._lag_normal, self._lag0,
            self._p_target, self._R_target, self.dt, self.guess_follows_gripper, self.guess_velocity_average,
            self._dp0, self._shift, self._f_ext, self._f_user, self.gravity, m.mass, m.inertia, m.l0, m.Cg, m.Ck,
            m.gam0, m.kap0, self.rayleigh_mass, self.rayleigh_stiffness,
            c.elem, c.sub, c.s, c.normal, c.t1, c.t2, c.gap0, c.off, c.lag, c.kappa, c.twin, c.force, m.radius,
            self.friction, st.kappa_factor, self.barrier_distance, self.stick_velocity * self.dt,
            st.max_iter, st.tol_x, st.tol_r, st.max_rot_step, st.max_dx_step, st.max_backtracks,
            st.freeze_distance, st.chord_below, ws.grad, ws.band, ws.kn, ws.chol, ws.dq, ws.tmp,
            ws.nm, ws.mm, ws.dxw, ws.dthb, ws.dthw, ws.resid, ws.info, st.max_speed, *self._wrench_src,
            MAX_STEP_MOTION_M, *self._detect_mesh_args(sk))
        if code != FK.DONE:
            return False
        self.stats.fused = True
        self._commit_outputs((active, force))
        self._min_clearance = math.inf
        self._cset = _NO_CONSTRAINTS
        self._take_detection(detected)
        return True

    def _advance(self) -> None:
        """One step of dt from the current state and constraint set (no detection after it)."""
        p_prev, R_prev = self.state.p[0].copy(), self.state.R[0].copy()
        lag_prev = self._lag_normal.copy()
        try:
            converged = self._solve(static=False, load=1.0)
            moved = self._step_motion()
            if self.vessel is not None and (moved > MAX_STEP_MOTION_M or not converged):
                # a snap (a jammed catheter releasing) moved the catheter farther than its wall
                # planes stay valid, or Newton stopped at its cap on a hard contact step: redo
                # the step in sub-steps, each with fresh planes
                self.state.copy_from(self._saved)
                self._lag_normal[:] = lag_prev  # the rejected solve's forces must not feed friction
                m = max(2, min(MAX_SUBSTEPS, int(math.ceil(moved / MAX_STEP_MOTION_M))))
                self.stats.substeps = self._substeps(p_prev, R_prev, m)
        except SimulationDiverged:
            self._lag_normal[:] = lag_prev
            # retry with 4 sub-steps; re-raises if that fails too
            self.stats.substeps = self._substeps(p_prev, R_prev)

    def _step_motion(self) -> float:
        """Largest displacement (m) of a node or of the section's surface over the last solve."""
        return DK.step_motion(self.state.p, self._saved.p, self._ws.dthb, self.model.radius)

    def _substeps(self, p_prev: np.ndarray, R_prev: np.ndarray, m: int = 4) -> int:
        """Redo a step as sub-steps, starting at dt/m, the gripper interpolated (exact geodesic for
        the rotation). In a vessel a sub-step that moves the catheter more than MAX_STEP_MOTION_M is
        halved again (down to dt/MAX_SUBSTEPS), each sub-step with fresh wall planes. Returns the
        number of sub-steps. Raises SimulationDiverged with the step's initial state restored if
        one fails."""
        start = self.state.copy()
        p_new, R_new = self._p_target.copy(), self._R_target.copy()
        rel = np.empty(3)
        K.so3_log(np.ascontiguousarray(R_prev.T @ R_new), rel)
        dt, E = self.dt, np.empty((3, 3))
        lo, h, count = 0.0, 1.0 / m, 0
        try:
            while lo < 1.0 - 1e-12:
                hi = min(1.0, lo + h)
                K.so3_exp(rel * hi, E)
                self._p_target, self._R_target = p_prev + (p_new - p_prev) * hi, R_prev @ E
                self.dt = dt * (hi - lo)
                lag = self._lag_normal.copy()
                self._solve(static=False, load=1.0)
                if (self.vessel is not None and h > 1.5 / MAX_SUBSTEPS
                        and self._step_motion() > MAX_STEP_MOTION_M):
                    self.state.copy_from(self._saved)  # too far for its planes: halve it
                    self._lag_normal[:] = lag
                    h *= 0.5
                    continue
                lo, count = hi, count + 1
                if lo < 1.0 - 1e-12:
                    self._detect()
        except SimulationDiverged:
            self.state.copy_from(start)
            self._p_target, self._R_target = p_new, R_new
            raise
        finally:
            self.dt = dt
        return count

    def _prepare_guess(self, static: bool) -> None:
        """Initial Newton iterate: node 0 at the gripper target; in dynamics the others advanced by
        their last velocity, unless that would close a constraint's gap by half (then at rest:
        a scaled-down velocity step was tried and converged no faster, with larger force peaks).

        With `guess_follows_gripper` the others also take, as a rigid translation, the part of the
        gripper's displacement this step that its last velocity did not predict (unless that closes
        a gap by half). A gripper driven by the stack moves unevenly from step to step (its poses
        and the physics steps are not in phase: 0, 1 or 2 increments per step); a stiff, damped
        catheter follows its base nearly rigidly, so this guess saves Newton the iteration that
        the velocity guess would need to catch up.

        In a vessel the velocity step is scaled down to reach no farther than the solve's trust
        region (`max_dx_step`, 0.1 mm, against the largest velocity component x dt): the guess stays where
        Newton itself may go in one iteration. After a snap a node's last velocity is metres per
        second; extrapolated, it put the guess of each sub-step at the next buckled shape, beyond
        the trust region, and the redone step chattered (the motion per 25 us sub-step grew ~1.7x
        per sub-step to 0.5 mm, fell back, and again): its 38 sub-stepped steps took over 40 % of
        the insertion bench's CPU time. A steady insertion (50 um a step) is not affected.

        With `guess_velocity_average` the velocities extrapolated are the means of the state's and
        the previous committed solve's (`_v_prev`, `_w_prev`, kept by the commit): in contact the
        velocity zig-zags at a period of two steps, and the mean halves the guess error
        (docs/physics.md item 30). The first solve of a step redone from its start (in sub-steps,
        with a pinned plane) has the start's velocities as both, i.e. extrapolates them alone."""
        g, s, c = self._guess, self.state, self._cset
        SK.prepare_guess(g.p, g.R, g.v, g.w, s.p, s.R, s.v, s.w, self._p_target, self._R_target, static,
                         self.dt, c.elem, c.s, c.normal, c.gap0, c.off, self._dp0, self._shift, self._ws.tmp,
                         self.guess_follows_gripper,
                         self.settings.max_dx_step if self.vessel is not None else math.inf,
                         self._v_prev, self._w_prev, self.guess_velocity_average)

    def _solve(self, static: bool, load: float, hmode: int | None = None,
               settings: _SolverSettings | None = None) -> bool:
        """One Newton solve from the current state; commits it on success. Returns converged."""
        st = settings or self.settings
        m, s, ws, c = self.model, self.state, self._ws, self._cset
        self._saved.copy_from(s)
        self._prepare_guess(static)
        SK.fill_loads(self._f_ext, load, m.mass, self.gravity, self._f_user)
        g = self._guess
        eps = self.stick_velocity * self.dt if not static else self.stick_velocity * 1e-3
        ok = solve_newton(g.p, g.R, s.p, s.R, s.v, s.w, m.mass, m.inertia, self._f_ext, m.l0, m.Cg, m.Ck,
                          m.gam0, m.kap0, self.dt, self.rayleigh_mass, self.rayleigh_stiffness, static,
                          2 if static else (hmode or 1),
                          c.elem, c.s, c.normal, c.t1, c.t2, c.gap0, c.off, c.lag, c.kappa, c.twin, c.force, m.radius,
                          self.friction, st.kappa_factor, self.barrier_distance, eps,
                          st.max_iter, st.tol_x, st.tol_r, st.max_rot_step,
                          st.max_dx_step if (self.vessel is not None and not static) else math.inf,
                          st.max_backtracks, st.freeze_distance, st.chord_below,
                          ws.grad, ws.band, ws.kn, ws.chol, ws.dq, ws.tmp,
                          ws.nm, ws.mm, ws.dxw, ws.dthb, ws.dthw, ws.resid, ws.info)
        status, vmax = (SK.finish_solve(g.p, g.R, g.v, g.w, s.p, s.R, s.v, s.w, self._v_prev, self._w_prev, ws.dxw,
                                        ws.dthb, self.dt, static, st.max_speed) if ok else (1, 0.0))
        if status == 1:
            return self._diverged("the Newton system is singular or not finite", static)
        if status == 2:
            return self._diverged(f"node speed {vmax:.3g} m/s exceeds {st.max_speed} m/s", static)
        self._commit_outputs()
        return bool(ws.info[1])

    def _diverged(self, reason: str, static: bool) -> bool:
        self.state.copy_from(self._saved)
        if static:
            return False
        raise SimulationDiverged(f"step {self.step_index + 1} (t = {self.time + self.dt:.6g} s): {reason}; "
                                 f"state restored to step {self.step_index}; reduce dt or the gripper speed")

    def _commit_outputs(self, kept: tuple[int, np.ndarray] | None = None) -> None:
        """The committed solve's outputs; ``kept``: what `SK.keep_outputs` returned for it, if
        called already (`_fused`)."""
        ws, c, s = self._ws, self._cset, self.state
        # the wrench's torque (world) and the active contacts are made when first asked for (a
        # step's outputs are mostly not read: ~25 us a contact step): their sources are kept, with
        # each slot's total normal force over its planes (the next step's friction and barrier).
        # The constraint arrays are replaced, not written, by the next detection; the forces are
        # written by any later solve of this set (a rejected one too): a copy
        active, force = kept or SK.keep_outputs(ws.resid, s.R, self._lag_normal, c.sub, c.force,
                                                *self._wrench_src)
        self._base_wrench = None
        self._internal = None  # element stresses: computed on demand at the committed state
        self._contact_src = (c, force) if active else None
        self._contacts = None
        self.stats.active_contacts = active
        self.stats.constraints = c.size
        self.stats.solver_iterations = int(ws.info[0])
        self.stats.converged = bool(ws.info[1])
        self.stats.residual = float(ws.info[2])

    # ------------------------------------------------------------------ static equilibrium
    def solve_static(self, max_iterations: int = 60, tolerance: float = 1e-11) -> int:
        """Static equilibrium under gravity, dead loads, contacts (and the gripper pose).

        Ramps the load (1, 4, 16 increments) until Newton converges; contact detection is redone
        until the set of constraints is stable. Returns the number of Newton iterations used.
        Raises StaticSolveFailed if no ramp converges (the state is restored).
        """
        st = _SolverSettings(max_iter=max_iterations, tol_x=tolerance, tol_r=tolerance * 100.0,
                             max_rot_step=0.3, kappa_factor=self.settings.kappa_factor)
        start = self.state.copy()
        for n_inc in (1, 4, 16):
            self.state.copy_from(start)
            self._detect()
            total, ok = 0, True
            for k in range(1, n_inc + 1):
                ok = self._static_increment(k / n_inc, st)
                total += int(self._ws.info[0])
                if not ok:
                    break
            if ok:
                self.state.v[:] = 0.0
                self.state.w[:] = 0.0
                return total
        self.state.copy_from(start)
        self._detect()
        raise StaticSolveFailed(f"solve_static: no equilibrium within {max_iterations} Newton iterations "
                                f"(load ramps 1/4/16); the loads may exceed a buckling limit")

    def _static_increment(self, load: float, st: _SolverSettings) -> bool:
        for _ in range(6):  # contact set refinement
            if not self._solve(static=True, load=load, settings=st):
                return False
            before = self._cset.size
            self._detect()
            if self._cset.size == before and self.max_penetration() <= 1e-3 * self.model.radius:
                return True
        return True

    # ------------------------------------------------------------------ contact detection
    def _inside_elements(self) -> np.ndarray:
        """Elements past the vessel inlet plane (both nodes), as indices."""
        p = self.state.p
        d = np.asarray(self.vessel.insertion_direction, float)
        a = (p - np.asarray(self.vessel.insertion_point, float)) @ d
        past = np.nonzero(a > 0.0)[0]
        if past.size == 0:
            return np.zeros(0, np.int64)
        return np.arange(max(int(past[0]), 0), self.model.n - 1, dtype=np.int64)

    def _make_introducer(self) -> Any:
        """A straight sheath on the insertion axis behind the inlet, of the inlet's lumen radius but
        at most INTRODUCER_CLEARANCE_M wider than the catheter: the catheter between gripper and
        vessel is guided (as by a robot's introducer) instead of buckling through the open end of
        the mesh."""
        from sim_core.analytic_vessels import StraightSheath

        d = np.asarray(self.vessel.insertion_direction, float)
        d = d / np.linalg.norm(d)
        p_in = np.asarray(self.vessel.insertion_point, float)
        probe = self.vessel.query_points((p_in + 1e-4 * d)[None, :])
        r_in = float(probe.signed_distance[0])
        if not r_in > self.model.radius:
            r_in = 3.0 * self.model.radius
        # a sheath, not the lumen: at most INTRODUCER_CLEARANCE_M wider than the catheter (a sheath
        # as wide as an aorta lets the catheter buckle in it and, being round where the lumen is
        # not, puts points past the seam at the inlet outside the mesh wall)
        r_in = min(r_in, self.model.radius + INTRODUCER_CLEARANCE_M)
        back = 2.0 * self.params.length + 0.1
        return StraightSheath(r_in, back + 2.0 * self.model.radius, start=p_in - back * d, direction=d)

    def _mesh_row_arguments(self) -> tuple[tuple[Any, ...], tuple[Any, ...], tuple[Any, ...]] | None:
        """The compiled detection's arguments (`DK.answer_mesh_rows`, `DK.detect_mesh`,
        `DK.mesh_neighbour_planes`): the sheath's, the mesh vessel's field and pose (its point
        query's), and the capsule query's sampling. None unless the vessel is a mesh `Vessel` and
        the introducer, if any, a `StraightSheath`."""
        from sim_core.analytic_vessels import StraightSheath

        v, sheath = self.vessel, self._introducer
        if not isinstance(v, Vessel) or not (sheath is None or isinstance(sheath, StraightSheath)):
            return None
        if sheath is None:  # no row is behind the inlet: placeholders
            sh: tuple[Any, ...] = (np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, 0.0)
        else:
            sh = (sheath.start, sheath.direction, sheath.length, sheath.radius)
        f = v.field
        mesh = (np.ascontiguousarray(v.R_WM, dtype=float), np.ascontiguousarray(v.p_WM, dtype=float), f.tri,
                f.plane, f.nfeat, f.rim, f.open_c, f.open_n, f.origin, f.h, f.ncell, f.nb, f.block_of,
                f.cell_start, f.cand, f.cand_d, f.pad)
        return sh, mesh, (f.capsule_step, f.refine_below)

    def _behind_inlet(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Rows (capsules a-b) whose midpoint is less than two radii past the inlet plane (where a
        mesh's open end is ill-defined and the introducer sheath answers instead)."""
        out = np.empty(a.shape[0], np.bool_)
        DK.behind_inlet(a, b, self._inlet_p, self._inlet_d, 2.0 * self.model.radius, out)
        return out

    def _answer_rows(self, a: np.ndarray, b: np.ndarray, rows: np.ndarray, behind: np.ndarray, km: int,
                     clear: np.ndarray, t: np.ndarray, point: np.ndarray, normal: np.ndarray,
                     acc: np.ndarray) -> None:
        """Query the capsules ``rows`` of (a, b) and write their answers into the row arrays (and
        restart their motion bound ``acc``, if it has a row each). Rows behind the inlet (and up
        to two radii past it, where a mesh's open end is ill-defined: ``behind``) ask the
        introducer sheath, the others the vessel. For a mesh vessel (one compiled call,
        `DK.answer_mesh_rows`) with ``km`` > 0 (detection rows, see _kernels_detect), a boundary point
        km + j whose sub-capsule j is asked too is answered from that capsule query's first sample,
        which is the same point (`Vessel.query_capsules` ``start``); any other vessel answers every
        row through its own query."""
        r = self.model.radius
        if self._mesh_rows is not None and self._capsule_starts:
            sheath, mesh, capsule = self._mesh_rows
            DK.answer_mesh_rows(a, b, rows, behind, km, km > 0, *sheath, r, *mesh, *capsule,
                                clear, t, point, normal, acc)
            return
        # any other vessel (or `_capsule_starts` off): every row queried through the vessel's API
        ahead, back, _, _ = DK.plan_row_queries(rows, behind, km, False)
        if back.size:
            qb = self._introducer.query_capsules(a[back], b[back], r)
            DK.store_row_answers(back, np.asarray(qb.clearance, float), np.asarray(qb.t, float),
                                 np.asarray(qb.point, float), np.asarray(qb.normal, float), _NO_ROWS, _NO_ROWS,
                                 _NO_ACC, _NO_3, _NO_3, r, clear, t, point, normal, acc)
        if ahead.size:
            qa = self.vessel.query_capsules(a[ahead], b[ahead], r)
            DK.store_row_answers(ahead, np.asarray(qa.clearance, float), np.asarray(qa.t, float),
                                 np.asarray(qa.point, float), np.asarray(qa.normal, float), _NO_ROWS, _NO_ROWS,
                                 _NO_ACC, _NO_3, _NO_3, r, clear, t, point, normal, acc)

    def _constraint_distance(self) -> float:
        """Rows closer than this become constraints: the scene's contact distance, but no more than
        the barrier's reach plus the farthest a (sub-)step may move the catheter
        (MAX_STEP_MOTION_M; a step moving it farther is redone in sub-steps), so a row left out
        cannot come within the barrier, where a constraint starts to act, during the step."""
        return min(self.contact_distance, self.barrier_distance + MAX_STEP_MOTION_M)

    def _query_rows(self, a: np.ndarray, b: np.ndarray, row_e: np.ndarray,
                    full: bool) -> tuple[np.ndarray, ...]:
        """`_query` for the detection rows, skipping those provably clear (a Verlet skin): returns
        (clearance, t, point, normal) of every row.

        The clearance is 1-Lipschitz in the capsule's end points, and a row's end points move no
        farther than the larger displacement of its element's two nodes. A row whose last queried
        clearance, minus the motion accumulated since, still exceeds the contact distance by
        SKIN_MARGIN_M cannot be a constraint: it keeps its cached answer and is not queried. The
        constraint set is exactly the one a full query gives. Only for a fixed set of rows
        (`full`: every element tested, as with an introducer); otherwise every row is queried.
        Either way a boundary point is answered by its sub-capsule's query when both are asked
        (`_answer_rows`).
        """
        n, km = a.shape[0], (a.shape[0] - 1) // 2
        behind = self._behind_inlet(a, b) if self._introducer is not None else np.zeros(n, np.bool_)
        if not full:
            clear, t, point, normal = np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3))
            self._answer_rows(a, b, np.arange(n, dtype=np.int64), behind, km, clear, t, point, normal, _NO_ACC)
            return clear, t, point, normal
        p = self.state.p
        sk = self._skin_for(n)
        idx = DK.skin_update(p, sk["p"], row_e, sk["clear"], sk["acc"], behind, sk["behind"],
                             self._constraint_distance() + SKIN_MARGIN_M, sk["need"])
        self.stats.queried = int(idx.size)
        if idx.size:
            self._answer_rows(a, b, idx, behind, km, sk["clear"], sk["t"], sk["point"], sk["normal"], sk["acc"])
        # skipped rows report their cached clearance (> the contact distance; exact for the rest)
        return sk["clear"], sk["t"], sk["point"], sk["normal"]

    def _detect(self) -> None:
        """Query the wall for the sub-capsules of the inserted elements; build the next constraint set."""
        self._min_clearance = math.inf
        self._cset = _NO_CONSTRAINTS
        if self.vessel is None:
            return
        if self._mesh_detection():
            self._detect_mesh()
            return
        elems = (np.arange(self.model.n - 1, dtype=np.int64) if self._introducer is not None
                 else self._inside_elements())
        if elems.size == 0:
            return
        m, p = self.subdivisions, self.state.p
        # rows (sim_core._kernels_detect): the sub-capsules (witness point where each is closest to
        # the wall), then the fixed points at the sub-capsule boundaries and the tip (degenerate
        # capsules): a witness alone lets the rest of its sub-capsule dip into a wall that curves
        # towards it
        n_rows = 2 * elems.size * m + 1
        a, b = np.empty((n_rows, 3)), np.empty((n_rows, 3))
        row_e, row_sa, row_slot = np.empty(n_rows, np.int64), np.empty(n_rows), np.empty(n_rows, np.int64)
        DK.capsule_rows(p, elems, m, a, b, row_e, row_sa, row_slot)
        clear, t, point, normal = self._query_rows(a, b, row_e, full=self._introducer is not None and self.detection_skin)
        (self._min_clearance, elem, s_par, point, normal, t1, t2, gap, sub,
         lag) = DK.select_rows(p, clear, t, point, normal, row_e, row_sa, row_slot, elems.size * m, m,
                               self._constraint_distance(), self._lag_normal)
        if elem.size == 0 and self._pinned is None:
            return  # nothing near the wall (no row, hence no facet neighbour): no constraints
        # lag: the previous step's normal force of the sub-capsule (all planes); friction rides on
        # the row's own plane only: mu x that total force
        fric = lag.copy()
        # extra wall planes on rows' points: facet neighbours, and the planes a retried step pinned
        extra = [self._neighbour_planes(elem, s_par, normal, gap, sub)]
        if self._pinned is not None:
            extra.append(self._pinned)
        for x_elem, x_s, x_point, x_normal, x_sub in extra:
            if x_elem.size:
                elem, s_par, point, normal, t1, t2, gap, sub, lag, fric = DK.append_planes(
                    p, self.model.radius, self._lag_normal, elem, s_par, point, normal, t1, t2, gap, sub,
                    lag, fric, x_elem, x_s, np.ascontiguousarray(x_point), np.ascontiguousarray(x_normal), x_sub)
        # the barrier needs a positive gap: a penetration left by the previous step's planes (wall
        # curvature, normal changes; micrometres) moves the barrier origin below it, so it is pushed out
        off = np.minimum(0.0, gap - 0.1 * self.barrier_distance)
        # the adaptive barrier stiffness follows the last normal force, capped: uncapped, a large
        # force stiffens the barrier, which makes the next force larger (a runaway to 1e24 N)
        kappa = 2.0 * np.minimum(lag, KAPPA_FORCE_CAP_N) / self.barrier_distance
        self._cset = ContactSet(
            elem=elem, sub=sub, s=s_par, point=point, normal=normal, t1=t1, t2=t2, gap0=gap, off=off,
            lag=fric, force=np.zeros((elem.size, 3)), kappa=kappa,
            twin=DK.twin_constraints(elem, s_par, normal, t1, gap, off, fric, kappa, self.subdivisions)
            if self.merge_twin_constraints else np.full(elem.size, -1, np.int64))

    def _skin_for(self, n: int) -> dict[str, np.ndarray]:
        """The detection's skin cache (`_query_rows`) for n rows: a new one, whose every row is
        queried at its first use (clearance -inf), when there is none or the row count changed."""
        sk = self._skin
        if sk is None or sk["clear"].shape[0] != n:
            sk = self._skin = {"clear": np.full(n, -np.inf), "t": np.zeros(n), "point": np.zeros((n, 3)),
                               "normal": np.zeros((n, 3)), "acc": np.zeros(n), "p": self.state.p.copy(),
                               "behind": np.zeros(n, np.bool_), "need": np.zeros(n, np.bool_)}
        return sk

    def _detect_mesh(self) -> None:
        """`_detect` for a mesh vessel behind the introducer with the skin and no pinned planes, as
        one compiled call (`DK.detect_mesh`: the same rows, queries and constraints)."""
        self._take_detection(DK.detect_mesh(self.state.p, *self._detect_mesh_args(self._skin_for(self._row_count()))))

    def _mesh_detection(self) -> bool:
        """`_detect` takes `_detect_mesh`: a mesh vessel behind the introducer, the skin on, no pinned planes."""
        return (self._mesh_rows is not None and self._capsule_starts and self._introducer is not None
                and self.detection_skin and self._pinned is None)

    def _row_count(self) -> int:
        """Detection rows (and contact slots): the sub-capsules, their start points, the tip."""
        return 2 * (self.model.n - 1) * self.subdivisions + 1

    def _detect_mesh_args(self, sk: dict[str, np.ndarray]) -> tuple[Any, ...]:
        """`DK.detect_mesh`'s arguments after the positions, with the skin ``sk``."""
        sheath, mesh, capsule = self._mesh_rows
        return (self.subdivisions, self._inlet_p, self._inlet_d, self.model.radius, self._constraint_distance(),
                SKIN_MARGIN_M, self._lag_normal, sk["clear"], sk["t"], sk["point"], sk["normal"], sk["acc"],
                sk["p"], sk["behind"], sk["need"], NEIGHBOUR_GAP, NEIGHBOUR_PROBE, NEIGHBOUR_COS,
                NEIGHBOUR_GAP + NEIGHBOUR_PROBE, self.barrier_distance, KAPPA_FORCE_CAP_N, *sheath, *mesh, *capsule)

    def _take_detection(self, detected: tuple[Any, ...]) -> None:
        """The constraint set (and smallest clearance, rows queried) from `DK.detect_mesh`'s outputs."""
        (self._min_clearance, queried, elem, sub, s_par, point, normal, t1, t2, gap, off, fric,
         kappa, twin) = detected
        self.stats.queried = int(queried)
        if not self.merge_twin_constraints:
            twin[:] = -1
        if elem.size:
            self._cset = ContactSet(elem=elem, sub=sub, s=s_par, point=point, normal=normal, t1=t1, t2=t2,
                                    gap0=gap, off=off, lag=fric, force=np.zeros((elem.size, 3)), kappa=kappa,
                                    twin=twin)

    def _neighbour_planes(self, elem: np.ndarray, s_par: np.ndarray, normal: np.ndarray, gap: np.ndarray,
                          sub: np.ndarray) -> tuple[np.ndarray, ...]:
        """Extra wall planes for sub-capsules within ``NEIGHBOUR_GAP`` of a faceted wall.

        One tangent plane per contact lets a point slide across the edge between two facets into
        the next one (its normal turns by the facet angle, ~11 deg on the built-in meshes), and the
        tip then penetrates by micrometres per step. Probing the wall from the contact's centreline
        point shifted by ``NEIGHBOUR_PROBE`` along four tangent directions finds the neighbouring
        facets; each plane whose normal differs from the contact's becomes a constraint of the same
        point, so the point is kept inside the local intersection of the wall's half-spaces.
        Returns (elem, s, point, normal, sub) of the extra planes (possibly empty).
        """
        if self.vessel is None or not hasattr(self.vessel, "query_points") or self._smooth_wall:
            return _NO_PLANES  # a smooth analytic wall: its tangent planes need no facet neighbours
        p = self.state.p
        if self._mesh_rows is not None:  # the same chain in one compiled call
            return DK.mesh_neighbour_planes(p, elem, s_par, normal, gap, sub, NEIGHBOUR_GAP, NEIGHBOUR_PROBE,
                                            self._inlet_p, self._inlet_d, 2.0 * self.model.radius,
                                            self._introducer is not None, NEIGHBOUR_COS,
                                            NEIGHBOUR_GAP + NEIGHBOUR_PROBE, self.model.radius,
                                            *self._mesh_rows[1])
        # without an introducer the vessel answers everywhere; with one, only past the inlet
        near, probes = DK.neighbour_probes(p, elem, s_par, normal, gap, NEIGHBOUR_GAP, NEIGHBOUR_PROBE,
                                           self._inlet_p, self._inlet_d, 2.0 * self.model.radius,
                                           self._introducer is not None)
        if near.size == 0:
            return _NO_PLANES
        pos, unique = DK.unique_probe_rows(probes, near.size)  # each distinct point queried once
        q = self.vessel.query_points(unique)
        q_normal, q_closest = DK.expand_probe_rows(pos, np.ascontiguousarray(q.normal, dtype=float),
                                                   np.ascontiguousarray(q.closest, dtype=float))
        return DK.neighbour_planes(p, elem, s_par, normal, sub, near, q_normal, q_closest, NEIGHBOUR_COS,
                                   NEIGHBOUR_GAP + NEIGHBOUR_PROBE, self.model.radius)

    # ------------------------------------------------------------------ outputs
    def _empty_contacts(self) -> Contacts:
        z3 = np.zeros((0, 3))
        return Contacts(np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0), z3, z3.copy(),
                        z3.copy(), np.zeros(0), z3.copy())

    def _active_contacts(self) -> Contacts:
        """The last committed solve's active contacts (made at the first call after it)."""
        if self._contacts is None:
            if self._contact_src is None:
                self._contacts = self._no_contacts  # never mutated: contacts() hands out copies
            else:
                c, force = self._contact_src
                self._contacts = Contacts(*DK.active_contacts(c.elem, c.s, c.point, c.normal, c.t1, c.t2, force))
        return self._contacts

    def node_positions(self) -> np.ndarray:
        """(n, 3) m, world frame; node 0 is at the gripper."""
        return self.state.p.copy()

    def node_quaternions(self) -> np.ndarray:
        """(n, 4) node frame orientations, xyzw, world frame (material e1 = catheter tangent)."""
        q = np.empty((self.model.n, 4))
        for i in range(self.model.n):
            K.mat_to_quat(self.state.R[i], q[i])
        return q

    def node_frames(self) -> np.ndarray:
        """(n, 3, 3) rotation matrices material -> world."""
        return self.state.R.copy()

    def node_velocities(self) -> np.ndarray:
        """(n, 3) m/s, world frame."""
        return self.state.v.copy()

    def node_angular_velocities(self) -> np.ndarray:
        """(n, 3) rad/s, world frame."""
        return np.einsum("nij,nj->ni", self.state.R, self.state.w)

    def contacts(self) -> Contacts:
        """Active contacts of the last step (fresh arrays), forces on the catheter (N)."""
        c = self._active_contacts()
        return Contacts(c.node.copy(), c.segment.copy(), c.s.copy(), c.point.copy(), c.normal.copy(),
                        c.force.copy(), c.normal_force.copy(), c.friction_force.copy())

    def node_contact_forces(self) -> np.ndarray:
        """Contact forces grouped per node (the study's ordered list), (n, 3) N, world frame."""
        return self._active_contacts().per_node(self.model.n)

    def base_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(force (3,) N, torque (3,) N m about the gripper point): gripper on catheter, world frame."""
        if self._base_wrench is None:
            r, R0 = self._wrench_src
            self._base_wrench = (r[0:3].copy(), R0 @ r[3:6])
        return self._base_wrench[0].copy(), self._base_wrench[1].copy()

    def internal_forces(self) -> np.ndarray:
        """Per element (n-1, 6) in the mid-element frame: axial N, shear N (2), torsion N m, bending N m (2)."""
        if self._internal is None:
            m, s, n = self.model, self.state, self.model.n
            nm, mm = np.empty((n - 1, 3)), np.empty((n - 1, 3))
            K.assemble_beam(s.p, s.R, m.l0, m.Cg, m.Ck, m.gam0, m.kap0, np.empty(6 * n), np.empty((0, 0)),
                            nm, mm, 0)
            self._internal = np.concatenate([nm, mm], axis=1)
        return self._internal.copy()

    def max_penetration(self) -> float:
        """Largest penetration of the catheter surface into the wall at the current state (m, >= 0)."""
        return max(0.0, -self._min_clearance) if math.isfinite(self._min_clearance) else 0.0

    def min_clearance(self) -> float:
        """Smallest clearance between the catheter surface and the wall (m; inf without vessel)."""
        return self._min_clearance

    def natural_frequencies(self, n_modes: int = 6) -> np.ndarray:
        """Lowest natural frequencies (Hz) of the clamped rod linearised about the current state."""
        from scipy.linalg import eig_banded

        m, s, ws = self.model, self.state, self._ws
        K.assemble_beam(s.p, s.R, m.l0, m.Cg, m.Ck, m.gam0, m.kap0, ws.grad, ws.band, ws.nm, ws.mm, 2)
        # K v = w^2 M v with M diagonal -> symmetric band problem of M^-1/2 K M^-1/2 (free DOFs)
        Minv = 1.0 / np.sqrt(np.concatenate([m.mass[:, None].repeat(3, 1), m.inertia], axis=1).reshape(-1))
        band = ws.band[6:] * Minv[6:, None]
        N = band.shape[0]
        lower = np.zeros((K.BW + 1, N))
        for k in range(K.BW + 1):
            lower[k, : N - k] = band[k:, k] * Minv[6:][: N - k]
        w2 = eig_banded(lower, lower=True, eigvals_only=True, select="i", select_range=(0, n_modes - 1))
        return np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi)
