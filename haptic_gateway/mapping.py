"""Operator mapping: clutch, device -> world axis map, per-axis scaling, the inverse force map,
and button edges (debounced; button 2 cycles the force mode, both buttons toggle the grouping).

Motion is delta based (seed study §3.1): each sample contributes the increment since the
previous sample, and only while button 1 (the clutch) is held. On the clutch press the
reference is reset, so pressing never makes the gripper jump. With the study's defaults a
stylus pushed 20 mm along -Z_D with the clutch held moves the gripper 1 mm along +X_W.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from haptic_gateway.errors import MappingError

BUTTON_1 = 1 << 0
BUTTON_2 = 1 << 1
_AXES = {"x": 0, "y": 1, "z": 2}
_ANGLES = {"j4": 0, "j5": 1, "j6": 2}
_EPS_S = 1e-9  # time comparisons tolerate float rounding of sampled clocks


def signed_permutation(entries: Sequence[str], names: dict[str, int], what: str) -> np.ndarray:
    """Matrix M (3, 3) with row i = sign * unit(source axis) for entry i ("+x", "-z", "+j6", ...).

    So ``v_W = M @ v_D``: world axis i takes the signed source axis named by ``entries[i]``.

    Raises:
        MappingError: not three entries, an unknown axis name, a missing sign, or an axis used twice.
    """
    if len(entries) != 3:
        raise MappingError(f"{what} = {list(entries)}: expected 3 entries like {list(names)[:1]}")
    m = np.zeros((3, 3))
    used: set[int] = set()
    for i, entry in enumerate(entries):
        e = str(entry).strip().lower()
        if len(e) < 2 or e[0] not in "+-" or e[1:] not in names:
            raise MappingError(f"{what}[{i}] = {entry!r}: expected a sign and one of {sorted(names)}, e.g. '+{next(iter(names))}'")
        j = names[e[1:]]
        if j in used:
            raise MappingError(f"{what} = {list(entries)}: {e[1:]!r} is used twice (each source axis once)")
        used.add(j)
        m[i, j] = 1.0 if e[0] == "+" else -1.0
    return m


def _vec3(value: Sequence[float], what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise MappingError(f"{what} = {value!r}: expected three finite numbers")
    return v


@dataclass(frozen=True)
class MappingParams:
    """Operator mapping parameters (the scene's ``[haptics]`` keys).

    Attributes:
        axis_map: world axis i <- signed device axis, default the study's (-Z_D -> +X_W, +Y_D -> +Y_W, +X_D -> +Z_W).
        rotation_map: world rotation axis i <- signed gimbal angle (J6 -> X_W, J4 -> Y_W, J5 -> Z_W).
        translation_scale: per world axis, dimensionless (m of gripper per m of stylus).
        rotation_scale: per world axis, dimensionless (rad per rad).
        force_scale: device force per world force, dimensionless (N/N).
    """

    axis_map: tuple[str, str, str] = ("-z", "+y", "+x")
    rotation_map: tuple[str, str, str] = ("+j6", "+j4", "+j5")
    translation_scale: tuple[float, float, float] = (1.0 / 20.0, 0.0, 0.0)
    rotation_scale: tuple[float, float, float] = (1.0 / 6.0, 1.0, 1.0)
    force_scale: float = 10.0

    def __post_init__(self) -> None:
        signed_permutation(self.axis_map, _AXES, "axis_map")
        signed_permutation(self.rotation_map, _ANGLES, "rotation_map")
        _vec3(self.translation_scale, "translation_scale")
        _vec3(self.rotation_scale, "rotation_scale")
        if not (math.isfinite(self.force_scale) and self.force_scale >= 0):
            raise MappingError(f"force_scale = {self.force_scale!r}: expected a finite number >= 0")

    @classmethod
    def from_haptics(cls, haptics: Any) -> MappingParams:
        """Build from a scene ``[haptics]`` section (any object with the same attribute names).

        Raises:
            MappingError: a malformed value.
        """
        ts, rs = (float(v) for v in haptics.translation_scale), (float(v) for v in haptics.rotation_scale)
        return cls(axis_map=tuple(haptics.axis_map), rotation_map=tuple(haptics.rotation_map),
                   translation_scale=tuple(ts),  # type: ignore[arg-type]  # length checked in __post_init__
                   rotation_scale=tuple(rs),  # type: ignore[arg-type]
                   force_scale=float(haptics.force_scale))

    @classmethod
    def identity(cls) -> MappingParams:
        """Unit mapping for world-aligned virtual devices (keyboard, auto); forces are not scaled."""
        return cls(axis_map=("+x", "+y", "+z"), rotation_map=("+j4", "+j5", "+j6"),
                   translation_scale=(1.0, 1.0, 1.0), rotation_scale=(1.0, 1.0, 1.0), force_scale=1.0)


_TWO_PI = 2.0 * np.pi


def _wrapped(a: float) -> float:
    """`wrap_angle` of one angle, on a plain float (Python's float % is numpy's np.mod: the same bits)."""
    return (a + np.pi) % _TWO_PI - np.pi


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) into [-pi, pi), in place, so a gimbal crossing +-pi gives a small increment."""
    a += np.pi
    np.mod(a, 2.0 * np.pi, out=a)
    a -= np.pi
    return a


class OperatorMapper:
    """Turns successive device readings into world-frame increments (clutch on button 1).

    Outputs are preallocated: ``dp_W`` (3,) m, ``drot_W`` (3,) rad rotation vector, ``clutch``.
    """

    def __init__(self, params: MappingParams) -> None:
        self.params = params
        self.A_WD = signed_permutation(params.axis_map, _AXES, "axis_map")
        self.R_WG = signed_permutation(params.rotation_map, _ANGLES, "rotation_map")
        self.s_trans = _vec3(params.translation_scale, "translation_scale")
        self.s_rot = _vec3(params.rotation_scale, "rotation_scale")
        self.dp_W = np.zeros(3)
        self.drot_W = np.zeros(3)
        self.clutch = False
        # A signed permutation applied as a gather: (A v)_i = sign_i * v[src_i]; scale folded in.
        # Plain Python numbers: the step runs for every device packet (1 kHz), and numpy's calls on
        # 3-vectors cost several times their arithmetic there.
        src_t = np.abs(self.A_WD).argmax(axis=1)
        src_r = np.abs(self.R_WG).argmax(axis=1)
        self._gather_t = tuple(zip(src_t.tolist(), (self.s_trans * self.A_WD[np.arange(3), src_t]).tolist()))
        self._gather_r = tuple(zip(src_r.tolist(), (self.s_rot * self.R_WG[np.arange(3), src_r]).tolist()))
        self._p_ref = (0.0, 0.0, 0.0)
        self._g_ref = (0.0, 0.0, 0.0)

    def step(self, p_D: np.ndarray, gimbal: np.ndarray, buttons: int) -> None:
        """Update ``dp_W``, ``drot_W`` and ``clutch`` from one reading.

        Args:
            p_D: stylus position (3,), m, device frame.
            gimbal: gimbal angles (j4, j5, j6), rad.
            buttons: bitmask; bit 0 (button 1) is the clutch.
        """
        held = bool(buttons & BUTTON_1)
        p = tuple(p_D.tolist()) if isinstance(p_D, np.ndarray) else tuple(map(float, p_D))
        g = tuple(gimbal.tolist()) if isinstance(gimbal, np.ndarray) else tuple(map(float, gimbal))
        if held and self.clutch:  # dp_W = s_trans * A_WD (p_D - p_ref); drot_W likewise
            r = self._p_ref
            d = (p[0] - r[0], p[1] - r[1], p[2] - r[2])
            for i, (src, k) in enumerate(self._gather_t):
                self.dp_W[i] = d[src] * k
            r = self._g_ref
            d = (_wrapped(g[0] - r[0]), _wrapped(g[1] - r[1]), _wrapped(g[2] - r[2]))
            for i, (src, k) in enumerate(self._gather_r):
                self.drot_W[i] = d[src] * k
        else:  # released, or just pressed: the reference resets, no jump
            self.dp_W.fill(0.0)
            self.drot_W.fill(0.0)
        self._p_ref = p
        self._g_ref = g
        self.clutch = held

    def force_to_device(self, f_W: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Inverse axis map and force scaling: ``out = force_scale * A_WD^T f_W`` (N, device frame).

        The axis map is a signed permutation, so its inverse is its transpose.
        """
        np.matmul(self.A_WD.T, f_W, out=out)
        out *= self.params.force_scale
        return out


@dataclass(frozen=True)
class ButtonParams:
    """Button handling: ``debounce_s`` a level must be stable before it counts, s;
    ``chord_s`` how long a button-2 press waits for button 1 before it counts as "mode", s."""

    debounce_s: float = 0.02
    chord_s: float = 0.05


@dataclass(frozen=True, slots=True)
class ButtonEvent:
    """What a button edge asks for: ``cycle_mode`` (button 2) or ``toggle_grouping`` (both)."""

    cycle_mode: bool = False
    toggle_grouping: bool = False


class ButtonEdges:
    """Debounced edge detection for the two stylus buttons.

    - a level change counts once it has been stable for ``debounce_s``;
    - button 2 pressed alone -> `ButtonEvent(cycle_mode=True)`, emitted ``chord_s`` after the press
      unless button 1 joins meanwhile (or was already down);
    - both buttons down (rising edge of b1 AND b2) -> `ButtonEvent(toggle_grouping=True)`.
    """

    def __init__(self, params: ButtonParams = ButtonParams()) -> None:
        self.params = params
        self.stable = 0
        self._raw = 0
        self._raw_since = -math.inf
        self._pending_cycle_at: float | None = None

    def update(self, buttons: int, now_s: float) -> ButtonEvent | None:
        """Feed one sample (bitmask, time in s); return the event it completes, if any."""
        raw = buttons & (BUTTON_1 | BUTTON_2)
        if raw != self._raw:
            self._raw, self._raw_since = raw, now_s
        event = None
        if raw != self.stable and now_s - self._raw_since >= self.params.debounce_s - _EPS_S:
            event = self._on_stable_change(self.stable, raw, now_s)
            self.stable = raw
        if event is None and self._pending_cycle_at is not None and now_s >= self._pending_cycle_at - _EPS_S:
            self._pending_cycle_at = None
            event = ButtonEvent(cycle_mode=True)
        return event

    def _on_stable_change(self, old: int, new: int, now_s: float) -> ButtonEvent | None:
        both = BUTTON_1 | BUTTON_2
        if new == both and old != both:
            self._pending_cycle_at = None
            return ButtonEvent(toggle_grouping=True)
        if new & BUTTON_2 and not old & BUTTON_2:
            self._pending_cycle_at = now_s + self.params.chord_s
        return None
