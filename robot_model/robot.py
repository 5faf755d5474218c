"""`CatheterRobot`: a URDF catheter robot with Pinocchio FK/IK, placed in the world frame W.

World frame W = simulation frame: +X is the insertion direction at the gripper's home
pose. The robot's base frame B is placed in W by ``X_W_base`` (folded once into the
Pinocchio model, so ``data.oMf`` is directly in W). `CatheterRobot.placed_for` computes
the ``X_W_base`` that puts the home gripper pose where the physics expects the catheter base.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from robot_model.errors import RobotModelError
from robot_model.ik import DLSSolver, IKParams, IKResult
from robot_model.urdf_spec import GRIPPER_FRAME, UrdfSpec, Visual, check_urdf, read_urdf

URDF_DIR = Path(__file__).resolve().parent / "urdf"
#: Built-in robots: name -> URDF file.
BUILTIN_URDFS: dict[str, Path] = {
    "full": URDF_DIR / "catheter_robot.urdf",
    "drive": URDF_DIR / "catheter_drive.urdf",
}
#: Home configurations (rad / m) by URDF <robot name>; joints not listed are 0 (clipped into limits).
HOME_Q: dict[str, dict[str, float]] = {
    "cathlab_catheter_robot": {"shoulder_pitch": -np.pi / 6, "elbow_pitch": np.pi / 3, "wrist_pitch": -np.pi / 6},
    "cathlab_catheter_drive": {},
}
#: Joint cost of the catheter drive joints relative to 1.0 for every other joint.
DRIVE_WEIGHT = 1e-3
DRIVE_JOINTS = ("insertion", "roll")
#: Random configurations tabulated (with their gripper poses) to seed `ik(restarts=...)`.
SEED_TABLE_SIZE = 16384


class CatheterRobot:
    """A catheter robot: Pinocchio ``model`` (never changes) and ``data`` (workspace).

    Args:
        urdf: path to a URDF file, "full" (arm + drive, the default when None) or "drive"
            (insertion + roll only).
        X_W_base: pose of the robot base frame B in the world W (identity when None).
        home: joint name -> home position (m or rad), overriding the built-in table.
        weights: joint name -> IK joint cost (default 1.0; `DRIVE_WEIGHT` for insertion/roll).
        ik_params: solver settings.

    Raises:
        RobotModelError: missing/unreadable file, malformed URDF, no ``gripper`` link,
            unsupported joint type, bad limits, unknown joint name in `home`/`weights`,
            or a home configuration outside the limits.

    Not thread-safe: ``data`` and the IK work arrays are shared by all calls.
    """

    def __init__(self, urdf: str | Path | None = None, X_W_base: pin.SE3 | None = None, *,
                 home: Mapping[str, float] | None = None, weights: Mapping[str, float] | None = None,
                 ik_params: IKParams | None = None) -> None:
        source, xml = _resolve_urdf(urdf)
        self.spec: UrdfSpec = check_urdf(xml, source)
        self.urdf_path = source
        self.X_W_base = pin.SE3.Identity() if X_W_base is None else _checked_se3(X_W_base, "X_W_base")
        self.model = _build_model(xml, source, self.X_W_base)
        self.data = self.model.createData()
        self.gripper_frame_id = self.model.getFrameId(GRIPPER_FRAME)
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.lower = _readonly(self.model.lowerPositionLimit)
        self.upper = _readonly(self.model.upperPositionLimit)
        self.velocity_limit = _readonly(self.model.velocityLimit)
        self._reach_dt: float | None = None  # `_reach` keeps the travel of the last dt
        self._reach_q = self.velocity_limit
        self.effort_limit = _readonly(self.model.effortLimit)
        self._home = _readonly(self._config_from(self._home_table(home), "home", fill=self.neutral()))
        self.ik_params = ik_params or IKParams()
        self._solver = DLSSolver(self.model, self.data, self.gripper_frame_id,
                                 self._weights(weights), self.ik_params)
        # the drive's one-DOF joints, (q index, Jacobian column): `_drive_move`
        self._drive = tuple((self.model.joints[j].idx_q, self.model.joints[j].idx_v)
                            for j in (self.model.getJointId(n) for n in DRIVE_JOINTS if n in self.joint_names)
                            if self.model.joints[j].nq == 1 and self.model.joints[j].nv == 1)
        self._drive_cols: list[list[float]] | None = None  # their last Jacobian columns (a pre-test)
        self._rng = np.random.default_rng(0)
        self._seed_q: np.ndarray | None = None  # restart table, built on first use
        self._seed_p: np.ndarray | None = None
        self._seed_R: np.ndarray | None = None

    # ----------------------------------------------------------------- construction
    @classmethod
    def placed_for(cls, X_W_gripper_home: pin.SE3, urdf: str | Path | None = None,
                   **kwargs: object) -> CatheterRobot:
        """A robot whose gripper, at `home_q()`, is exactly at `X_W_gripper_home`.

        ``X_W_base = X_W_gripper_home * X_B_gripper(home_q)^-1``. Keyword arguments go to
        the constructor.

        Raises:
            RobotModelError: as the constructor, or `X_W_gripper_home` is not a valid pose.
        """
        X_W_home = _checked_se3(X_W_gripper_home, "X_W_gripper_home")
        at_origin = cls(urdf, None, **kwargs)  # type: ignore[arg-type]
        X_B_home = at_origin.fk(at_origin.home_q())
        return cls(urdf, X_W_home * X_B_home.inverse(), **kwargs)  # type: ignore[arg-type]

    @property
    def name(self) -> str:
        """The URDF <robot name>."""
        return str(self.model.name)

    @property
    def nq(self) -> int:
        """Number of joints (each 1 DOF: m for prismatic, rad for revolute)."""
        return int(self.model.nq)

    # ----------------------------------------------------------------- configurations
    def neutral(self) -> np.ndarray:
        """Zero configuration clipped into the position limits (m / rad)."""
        return np.clip(pin.neutral(self.model), self.lower, self.upper)

    def home_q(self) -> np.ndarray:
        """The documented home configuration (a copy), m / rad."""
        return self._home.copy()

    def joint_index(self, name: str) -> int:
        """Index of joint `name` in q.

        Raises:
            RobotModelError: no such joint.
        """
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise RobotModelError(
                f"{self.urdf_path}: no joint '{name}' (joints: {', '.join(self.joint_names)})") from None

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> bool:
        """True when lower - tol <= q <= upper + tol for every joint."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # ----------------------------------------------------------------- kinematics
    def fk(self, q: np.ndarray) -> pin.SE3:
        """Pose X_W_gripper of the ``gripper`` frame in the world for joints q (m / rad).

        Raises:
            RobotModelError: q has the wrong shape or is not finite.
        """
        q = self._checked_q(q, "q")
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.gripper_frame_id))

    def ik(self, target: pin.SE3, q0: np.ndarray, dt: float | None = None, *,
           restarts: int = 0, params: IKParams | None = None) -> IKResult:
        """Joints that put the gripper at `target` (X_W_gripper), starting from q0.

        Args:
            target: desired gripper pose in the world.
            q0: start (warm-start) configuration, m / rad; clipped into the limits.
            dt: when given, the per-call velocity limit |q - q0| <= velocity_limit * dt (s):
                the step from q0 towards the solution is scaled down uniformly (its
                direction kept) until every joint is within its velocity limit.
            restarts: if not converged, retry from up to this many seeds: tabulated
                configurations inside the box whose gripper poses are nearest the target
                (useful for far targets; keep 0 for tracking).
            params: solver settings for this call (default: the robot's).

        Returns:
            `IKResult`; q is always within the position limits (and the velocity limit).
            An unreachable target gives the nearest reachable pose with converged=False.

        Raises:
            RobotModelError: bad q0 shape / values, dt <= 0, or target not a valid pose.
        """
        target = _checked_se3(target, "target")
        q0 = np.minimum(np.maximum(self._checked_q(q0, "q0"), self.lower), self.upper)  # = np.clip, cheaper
        reach = self._reach(dt)
        p = params or self.ik_params
        drive, first = self._drive_move(target, q0, p)
        if drive is not None:  # along / about one drive axis, the common increment: exact, one step
            (q, X_err), iters = drive, 1
        else:  # (the DLS starts from the error at q0 computed for the drive's test)
            q, iters, X_err = self._solver.solve(target, q0, self.lower, self.upper, p, first=first)
        err = _errors(X_err)
        k = restarts if restarts > 0 and not _reached(err, p) else 0
        for seed in self._seeds(target, self.lower, self.upper, k):
            q_try, n, X_try = self._solver.solve(target, seed, self.lower, self.upper, p)
            iters += n
            if _scaled_cost(X_try, self._solver.scale) < _scaled_cost(X_err, self._solver.scale):
                q, X_err = q_try, X_try
                err = _errors(X_err)
            if _reached(err, p):
                break
        reason = "" if _reached(err, p) else self._limit_reason(q, X_err)
        if reach is not None:
            step = q - q0
            s = _velocity_scale(step, reach)
            if s < 1.0:
                q = q0 + s * step
                X_err = self.fk(q).actInv(target)
                err = _errors(X_err)
                reason = "velocity_limit"
        return _result(q, err, iters, p, reason)

    def visuals(self, q: np.ndarray) -> list[tuple[Visual, np.ndarray]]:
        """Primitive visuals with their 4x4 world poses X_W_visual (m) at joints q.

        Raises:
            RobotModelError: bad q.
        """
        q = self._checked_q(q, "q")
        pin.framesForwardKinematics(self.model, self.data, q)
        out = []
        for vis in self.spec.visuals:
            X_W_link = self.data.oMf[self.model.getFrameId(vis.link)].homogeneous
            out.append((vis, X_W_link @ vis.X_link_visual))
        return out

    # ----------------------------------------------------------------- helpers
    def _reach(self, dt: float | None) -> np.ndarray | None:
        """Per-call joint travel allowed by the velocity limits, m / rad (None: unlimited)."""
        if dt is None:
            return None
        if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0.0):
            raise RobotModelError(f"ik: dt={dt!r} s must be a positive finite time step (or None)")
        if dt != self._reach_dt:  # the same dt every tick: its travel is computed once
            self._reach_dt, self._reach_q = dt, _readonly(self.velocity_limit * dt)
        return self._reach_q

    def _drive_move(self, target: pin.SE3, q0: np.ndarray, p: IKParams
                    ) -> tuple[tuple[np.ndarray, pin.SE3] | None, tuple[pin.SE3, np.ndarray] | None]:
        """(q, X_err): the target reached by moving one drive joint (insertion or roll) alone,
        or None; and (X_err, e) at q0 for the DLS when it was computed and is still valid
        (`DLSSolver.error`'s result, with ``data`` holding q0's Jacobians), else None.

        A one-DOF joint moved alone by ``delta`` moves the gripper by ``exp6(delta * S)``, S its
        Jacobian column in the gripper's frame (constant along that motion: the joints after
        it do not move). So when the error twist e = log6(X(q0)^-1 target) is S times a scalar
        (to 1e-9 of |e|: a translation along the insertion axis, a rotation about the roll
        axis, the operator's common increments), that scalar is the exact solution, at the
        cost of one Jacobian and one FK instead of a DLS iteration (the IK call 56 -> 34 us in
        `bench/kinematics.py`). It is taken
        only when inside the position limits and verified to reach the target; otherwise (and
        for every other target) the DLS solves from q0. The DLS would give almost the same
        joints: its weights make the drive 1000x cheaper than the arm (`DRIVE_WEIGHT`), so for
        such a target it moves the arm by ~1e-4 of the drive's step; here the arm stays."""
        if not self._drive:
            return None, None
        first = self._solver.error(q0, target)
        e = first[1].tolist()
        ee = sum(x * x for x in e)
        if ee == 0.0:
            return None, first  # already there: the DLS returns q0 at once
        # pre-test on the columns of the last call (they change slowly with q): an error twist
        # more than ~0.06 degree (1e-3 rad) from every drive axis goes to the DLS without a Jacobian
        if self._drive_cols is not None and all(_along(e, ee, c, 1e-6) is None for c in self._drive_cols):
            return None, first
        m, d, f = self.model, self.data, self.gripper_frame_id
        J = pin.getFrameJacobian(m, d, f, pin.ReferenceFrame.LOCAL)
        self._drive_cols = [J[:, iv].tolist() for _, iv in self._drive]
        for (iq, _), s in zip(self._drive, self._drive_cols):
            delta = _along(e, ee, s, 1e-18)  # |e - delta s| <= 1e-9 |e|
            if delta is None:
                continue
            q = q0.copy()
            q[iq] += delta
            if not self.lower[iq] <= q[iq] <= self.upper[iq]:
                return None, first
            pin.forwardKinematics(m, d, q)
            X_err = pin.updateFramePlacement(m, d, f).actInv(target)
            # (the FK at q replaced q0's placements in data, not its Jacobians; the DLS recomputes both)
            return ((q, X_err), None) if _reached(_errors(X_err), p) else (None, None)
        return None, first

    def _limit_reason(self, q: np.ndarray, X_err: pin.SE3, eps: float = 1e-12) -> str:
        """Why a solution within the position limits missed the target: "joint_limit" when a
        joint sits on a limit that the error descent direction pushes against, else "unreachable"."""
        on_low, on_high = q <= self.lower + eps, q >= self.upper - eps
        if not (on_low.any() or on_high.any()):
            return "unreachable"
        J = pin.computeFrameJacobian(self.model, self.data, q, self.gripper_frame_id, pin.ReferenceFrame.LOCAL)
        scale = self._solver.scale
        descent = (pin.Jlog6(X_err.inverse()) @ J).T @ (scale * scale * pin.log6(X_err).vector)
        if np.any(on_low & (descent < -eps)) or np.any(on_high & (descent > eps)):
            return "joint_limit"
        return "unreachable"

    def _seeds(self, target: pin.SE3, lb: np.ndarray, ub: np.ndarray, k: int) -> list[np.ndarray]:
        """Up to k restart configurations: the table entries inside [lb, ub] whose gripper
        poses are nearest the target (|dp| + L * angle), then random ones."""
        if k <= 0:
            return []
        if self._seed_q is None:
            self._build_seed_table()
        assert self._seed_q is not None and self._seed_p is not None and self._seed_R is not None
        inside = np.all((self._seed_q >= lb) & (self._seed_q <= ub), axis=1)
        cos = (np.einsum("ij,nij->n", target.rotation, self._seed_R) - 1.0) / 2.0
        dist = (np.linalg.norm(self._seed_p - target.translation, axis=1)
                + self.ik_params.rotation_length * np.arccos(np.clip(cos, -1.0, 1.0)))
        dist[~inside] = np.inf
        order = [i for i in np.argsort(dist)[:k] if np.isfinite(dist[i])]
        seeds = [self._seed_q[i] for i in order]
        seeds += [self._rng.uniform(lb, ub) for _ in range(k - len(seeds))]
        return seeds

    def _build_seed_table(self, n: int = SEED_TABLE_SIZE) -> None:
        rng = np.random.default_rng(12345)
        self._seed_q = rng.uniform(self.lower, self.upper, size=(n, self.nq))
        poses = [self.fk(q) for q in self._seed_q]
        self._seed_p = np.array([X.translation for X in poses])
        self._seed_R = np.array([X.rotation for X in poses])

    def _checked_q(self, q: np.ndarray, what: str) -> np.ndarray:
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.nq,) or not all(map(math.isfinite, arr.tolist())):
            raise RobotModelError(
                f"{what}: expected {self.nq} finite joint values ({', '.join(self.joint_names)}), got {q!r}")
        return arr

    def _home_table(self, home: Mapping[str, float] | None) -> Mapping[str, float]:
        return home if home is not None else HOME_Q.get(self.name, {})

    def _config_from(self, values: Mapping[str, float], what: str, fill: np.ndarray) -> np.ndarray:
        q = fill.copy()
        for name, value in values.items():
            q[self.joint_index(name)] = float(value)
        if not self.within_limits(q):
            raise RobotModelError(f"{self.urdf_path}: {what} configuration {dict(values)} is outside the joint limits")
        return q

    def _weights(self, weights: Mapping[str, float] | None) -> np.ndarray:
        w = np.array([DRIVE_WEIGHT if n in DRIVE_JOINTS else 1.0 for n in self.joint_names])
        for name, value in (weights or {}).items():
            if not (np.isfinite(value) and value > 0.0):
                raise RobotModelError(f"weights: joint '{name}' weight {value!r} must be a positive number")
            w[self.joint_index(name)] = value
        return w


def _resolve_urdf(urdf: str | Path | None) -> tuple[str, str]:
    """(source name, XML text) for a path or a built-in robot name."""
    if urdf is None:
        urdf = "full"
    if isinstance(urdf, str) and urdf in BUILTIN_URDFS:
        urdf = BUILTIN_URDFS[urdf]
    return str(urdf), read_urdf(urdf)


def _build_model(xml: str, source: str, X_W_base: pin.SE3) -> pin.Model:
    """Pinocchio model from XML with the base placement folded into the root joints and frames."""
    try:
        model = pin.buildModelFromXML(xml)
    except (ValueError, RuntimeError) as exc:
        raise RobotModelError(f"{source}: Pinocchio cannot build the model ({str(exc).splitlines()[0]})") from None
    if model.nq != model.nv:
        raise RobotModelError(f"{source}: only 1-DOF revolute/prismatic joints are supported (nq={model.nq}, nv={model.nv})")
    for j in range(1, model.njoints):
        if model.parents[j] == 0:
            model.jointPlacements[j] = X_W_base * model.jointPlacements[j]
    for i, frame in enumerate(model.frames):
        if frame.parentJoint == 0 and i > 0:
            frame.placement = X_W_base * frame.placement
            model.frames[i] = frame
    return model


def _along(e: list[float], ee: float, s: list[float], tol: float) -> float | None:
    """delta = e.s / s.s when e is s times delta to within |e - delta s|^2 <= tol |e|^2
    (ee = |e|^2), else None; on plain floats."""
    ss = sum(x * x for x in s)
    if ss == 0.0:
        return None
    es = sum(x * y for x, y in zip(e, s))
    return es / ss if ee - es * es / ss <= tol * ee else None


def _velocity_scale(dq: np.ndarray, reach: np.ndarray) -> float:
    """Largest s <= 1 with |s dq_i| <= reach_i for all i: the step keeps its direction."""
    worst = 0.0
    for a, b in zip(dq.tolist(), reach.tolist()):  # plain floats: 7 numpy ufuncs cost ~4x this loop
        r = abs(a) / b if b > 0.0 else (math.inf if a else 0.0)  # (a zero limit holds its joint)
        if r > worst:
            worst = r
    return 1.0 if worst <= 1.0 else 1.0 / worst


def _errors(X_err: pin.SE3) -> tuple[float, float]:
    """(position error m, rotation angle rad) of X_err, on plain floats."""
    tx, ty, tz = X_err.translation.tolist()
    wx, wy, wz = pin.log3(X_err.rotation).tolist()
    return math.sqrt(tx * tx + ty * ty + tz * tz), math.sqrt(wx * wx + wy * wy + wz * wz)


def _result(q: np.ndarray, err: tuple[float, float], iters: int, p: IKParams, reason: str) -> IKResult:
    pos, rot = err
    converged = pos <= p.tol_position and rot <= p.tol_rotation
    return IKResult(q=q, converged=converged, position_error=pos, rotation_error=rot,
                    iterations=iters, clip_reason="" if converged else (reason or "unreachable"))


def _reached(err: tuple[float, float], p: IKParams) -> bool:
    return err[0] <= p.tol_position and err[1] <= p.tol_rotation


def _scaled_cost(X_err: pin.SE3, scale: np.ndarray) -> float:
    e = pin.log6(X_err).vector * scale
    return float(e @ e)


def _checked_se3(X: pin.SE3, what: str) -> pin.SE3:
    if not isinstance(X, pin.SE3):
        raise RobotModelError(f"{what}: expected a pinocchio.SE3 pose, got {type(X).__name__}")
    (a, b, c), (d, e, f), (g, h, i) = X.rotation.tolist()  # plain floats: a third of numpy's cost at 3x3
    px, py, pz = X.translation.tolist()
    # R^T R - I entry by entry (columns u, v, w); NaN fails every comparison: catches non-finite R
    gram_dev = (a * a + d * d + g * g - 1.0, b * b + e * e + h * h - 1.0, c * c + f * f + i * i - 1.0,
                a * b + d * e + g * h, a * c + d * f + g * i, b * c + e * f + h * i)
    ok = all(-1e-9 <= x <= 1e-9 for x in gram_dev)
    if not (ok and math.isfinite(px * px + py * py + pz * pz)):
        raise RobotModelError(f"{what}: pose is not finite with an orthonormal rotation")
    if a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) < 0.0:
        raise RobotModelError(f"{what}: rotation has det -1 (a reflection), expected det +1")
    return X


def _readonly(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def home_gripper_pose(p_W_entry: np.ndarray, d_W_insertion: np.ndarray, catheter_length: float) -> pin.SE3:
    """Home gripper pose for a catheter of `catheter_length` (m) whose tip rests at the vessel
    entry point `p_W_entry` (m), pointing along `d_W_insertion`.

    Position ``p_W_entry - catheter_length * d``; orientation: the smallest rotation taking
    +X to d (for d = -X: pi about -Y), the convention of `sim_core.Simulation`'s home pose.

    Raises:
        RobotModelError: d is zero / not finite, or the length is negative.
    """
    d = np.asarray(d_W_insertion, dtype=float)
    p = np.asarray(p_W_entry, dtype=float)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if p.shape != (3,) or not np.isfinite(norm) or norm < 1e-12 or not np.all(np.isfinite(p)):
        raise RobotModelError(f"home_gripper_pose: need a 3-vector entry point and a nonzero direction, "
                              f"got {p_W_entry!r}, {d_W_insertion!r}")
    if not (np.isfinite(catheter_length) and catheter_length >= 0.0):
        raise RobotModelError(f"home_gripper_pose: catheter_length={catheter_length!r} m must be >= 0")
    x = d / norm
    return pin.SE3(_rotation_from_x(x), p - catheter_length * x)


def _rotation_from_x(d: np.ndarray) -> np.ndarray:
    """Smallest rotation taking +X to the unit vector d (axis-angle from their cross product)."""
    ex = np.array([1.0, 0.0, 0.0])
    v, c = np.cross(ex, d), float(ex @ d)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else pin.exp3(np.array([0.0, -np.pi, 0.0]))
    return pin.exp3(v / s * np.arctan2(s, c))
