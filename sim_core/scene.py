"""Scene configuration: a TOML file parsed into frozen dataclasses, one per section.

Field names are exactly the TOML keys. Values are in SI unless the key names another
unit (``_mm``, ``_deg``, ``_mpa``, ``_mm_s``); each section offers SI properties for those
(e.g. ``scene.catheter.length`` in m). Every value is type- and range-checked; every
mistake raises `ConfigError` with a one-line message naming the file, the key, the value,
what was expected and, for an unknown key, the nearest valid one.

>>> scene = load_scene(None)            # the packaged scenes/default.toml
>>> scene.catheter.length               # 0.2 (m)
>>> dataclasses.replace(scene, simulation=dataclasses.replace(scene.simulation, dt=5e-4))
"""
from __future__ import annotations

import dataclasses
import importlib.resources
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim_core._scene_parse import ConfigError, bounded, nearest, parse_section

ConfigError.__module__ = __name__  # its public home

__all__ = ["SECTIONS", "CatheterSection", "ConfigError", "ContactSection", "ControllerSection",
           "ForcesSection", "HapticsSection", "Scene", "SimulationSection", "VesselSection",
           "default_scene_path", "load_scene", "scene_from_dict"]

Vec3 = tuple[float, float, float]
Str3 = tuple[str, str, str]


@dataclass(frozen=True)
class CatheterSection:
    """``[catheter]``: geometry and material of the catheter (a Cosserat/beam rod).

    Attributes:
        length_mm: total length, mm, > 0.
        n_nodes: number of FEM nodes, 2..10000.
        outer_radius_mm: outer radius, mm, > 0.
        inner_radius_mm: inner (lumen) radius, mm, 0 <= r < outer_radius_mm.
        fem_radius_mm: radius of the FEM section (the study's FEMradius), mm; None = outer radius.
        density: kg/m^3, > 0.
        young_modulus_mpa: Young's modulus, MPa, > 0.
        poisson_ratio: -1 < nu < 0.5.
        tip_angle_deg: bend angle of the pre-shaped distal segment, deg, -180..180 (0 = straight).
        tip_length_mm: length of the pre-shaped distal segment, mm, 0..length_mm.
    """

    length_mm: float = bounded(200.0, 0.0, None, lo_open=True)
    n_nodes: int = bounded(100, 2, 10000)
    outer_radius_mm: float = bounded(1.0, 0.0, None, lo_open=True)
    inner_radius_mm: float = bounded(0.8, 0.0, None)
    fem_radius_mm: float | None = bounded(None, 0.0, None, lo_open=True)
    density: float = bounded(1550.0, 0.0, None, lo_open=True)
    young_modulus_mpa: float = bounded(1.0e4, 0.0, None, lo_open=True)
    poisson_ratio: float = bounded(0.49, -1.0, 0.5, lo_open=True, hi_open=True)
    tip_angle_deg: float = bounded(0.0, -180.0, 180.0)
    tip_length_mm: float = bounded(0.0, 0.0, None)

    def problems(self) -> list[tuple[str, str]]:
        out = []
        if self.inner_radius_mm >= self.outer_radius_mm:
            out.append(("inner_radius_mm", f"expected a value < outer_radius_mm = {self.outer_radius_mm}"))
        if self.tip_length_mm > self.length_mm:
            out.append(("tip_length_mm", f"expected a value <= length_mm = {self.length_mm}"))
        return out

    @property
    def length(self) -> float:
        """Length, m."""
        return self.length_mm * 1e-3

    @property
    def outer_radius(self) -> float:
        """Outer radius, m."""
        return self.outer_radius_mm * 1e-3

    @property
    def inner_radius(self) -> float:
        """Inner radius, m."""
        return self.inner_radius_mm * 1e-3

    @property
    def fem_radius(self) -> float:
        """FEM section radius, m (the outer radius when not given)."""
        return (self.fem_radius_mm if self.fem_radius_mm is not None else self.outer_radius_mm) * 1e-3

    @property
    def young_modulus(self) -> float:
        """Young's modulus, Pa."""
        return self.young_modulus_mpa * 1e6

    @property
    def tip_angle(self) -> float:
        """Pre-shaped tip bend angle, rad."""
        return math.radians(self.tip_angle_deg)

    @property
    def tip_length(self) -> float:
        """Pre-shaped tip length, m."""
        return self.tip_length_mm * 1e-3


@dataclass(frozen=True)
class VesselSection:
    """``[vessel]``: the vessel mesh and its pose in the world frame. Exactly one of builtin / file.

    Attributes:
        builtin: name of a built-in vessel of the meshes library (e.g. "curved"), or None.
        file: path of an OBJ/STL mesh (relative paths are resolved against the scene file's
            directory; the file must exist), or None.
        unit: length unit of the mesh file's coordinates, "mm" or "m".
        position_mm: position of the mesh origin in the world frame, mm.
        rotation_deg: XYZ Euler angles of the mesh in the world frame, deg.
    """

    builtin: str | None = bounded("curved")
    file: Path | None = bounded(None)
    unit: str = bounded("mm", choices=("mm", "m"))
    position_mm: Vec3 = bounded((0.0, 0.0, 0.0))
    rotation_deg: Vec3 = bounded((0.0, 0.0, 0.0))

    def problems(self) -> list[tuple[str, str]]:
        if (self.builtin is None) == (self.file is None):
            return [("builtin", "expected exactly one of builtin = \"<name>\" or file = \"<path>\"")]
        if self.builtin is not None and not re.fullmatch(r"[A-Za-z0-9_\-]+", self.builtin):
            return [("builtin", "expected a built-in vessel name (letters, digits, '_', '-')")]
        if self.file is not None and not self.file.is_file():
            return [("file", f"no such mesh file {str(self.file)!r}")]
        return []

    @property
    def position(self) -> Vec3:
        """Position of the mesh origin, m."""
        return (self.position_mm[0] * 1e-3, self.position_mm[1] * 1e-3, self.position_mm[2] * 1e-3)

    @property
    def rotation(self) -> Vec3:
        """XYZ Euler angles, rad."""
        return (math.radians(self.rotation_deg[0]), math.radians(self.rotation_deg[1]),
                math.radians(self.rotation_deg[2]))

    @property
    def unit_scale(self) -> float:
        """Factor from mesh-file units to m."""
        return 1e-3 if self.unit == "mm" else 1.0


@dataclass(frozen=True)
class SimulationSection:
    """``[simulation]``: time stepping and damping.

    Attributes:
        dt: physics time step, s, 0 < dt <= 0.1.
        gravity: gravity vector in the world frame, m/s^2.
        rayleigh_mass: Rayleigh damping mass coefficient, 1/s, >= 0.
        rayleigh_stiffness: Rayleigh damping stiffness coefficient, s, >= 0.
        clock: "realtime" (each service at its own rate) or "lockstep" (deterministic).
    """

    dt: float = bounded(0.001, 0.0, 0.1, lo_open=True)
    gravity: Vec3 = bounded((0.0, 0.0, -9.81))
    rayleigh_mass: float = bounded(0.1, 0.0, None)
    rayleigh_stiffness: float = bounded(0.1, 0.0, None)
    clock: str = bounded("realtime", choices=("realtime", "lockstep"))

    def problems(self) -> list[tuple[str, str]]:
        return []


@dataclass(frozen=True)
class ContactSection:
    """``[contact]``: collision detection distances and friction.

    Attributes:
        alarm_distance_mm: proximity at which a contact pair is considered, mm, >= 0.
        contact_distance_mm: distance kept between catheter surface and wall, mm, 0..alarm.
        friction: Coulomb friction coefficient mu, 0..10.
    """

    alarm_distance_mm: float = bounded(1.5, 0.0, None)
    contact_distance_mm: float = bounded(1.0, 0.0, None)
    friction: float = bounded(0.1, 0.0, 10.0)

    def problems(self) -> list[tuple[str, str]]:
        if self.contact_distance_mm > self.alarm_distance_mm:
            return [("contact_distance_mm", f"expected a value <= alarm_distance_mm = {self.alarm_distance_mm}")]
        return []

    @property
    def alarm_distance(self) -> float:
        """Alarm distance, m."""
        return self.alarm_distance_mm * 1e-3

    @property
    def contact_distance(self) -> float:
        """Contact distance, m."""
        return self.contact_distance_mm * 1e-3


@dataclass(frozen=True)
class ControllerSection:
    """``[controller]``: keyboard increments and automatic insertion.

    Attributes:
        translation_increment_mm: keyboard step along the insertion axis, mm, > 0.
        rotation_increment_deg: keyboard step about the insertion axis, deg, > 0.
        auto_insertion_speed_mm_s: automatic insertion speed, mm/s, >= 0.
        automatic: insert automatically (the study's AUTOMATIC_MOVEMENT).
    """

    translation_increment_mm: float = bounded(1.0, 0.0, None, lo_open=True)
    rotation_increment_deg: float = bounded(5.0, 0.0, None, lo_open=True)
    auto_insertion_speed_mm_s: float = bounded(50.0, 0.0, None)
    automatic: bool = bounded(False)

    def problems(self) -> list[tuple[str, str]]:
        return []

    @property
    def translation_increment(self) -> float:
        """Keyboard translation step, m."""
        return self.translation_increment_mm * 1e-3

    @property
    def rotation_increment(self) -> float:
        """Keyboard rotation step, rad."""
        return math.radians(self.rotation_increment_deg)

    @property
    def auto_insertion_speed(self) -> float:
        """Automatic insertion speed, m/s."""
        return self.auto_insertion_speed_mm_s * 1e-3


_AXIS = re.compile(r"[+-][xyz]")
_JOINT = re.compile(r"[+-]j[456]")


@dataclass(frozen=True)
class HapticsSection:
    """``[haptics]``: the haptic device and the device <-> world mapping.

    Attributes:
        device: driver name: mock | auto | keyboard | openhaptics-udp | zenoh | an entry point.
        udp_host: host of the OpenHaptics UDP client.
        udp_port: UDP port, 1..65535.
        force_scale: world force -> device force gain, >= 0.
        translation_scale: per world axis, device displacement -> gripper displacement gain.
        rotation_scale: per world axis, gimbal angle -> gripper rotation gain.
        axis_map: world axis i takes sign * device axis, e.g. ("-z", "+y", "+x"); a permutation.
        rotation_map: world rotation axis i takes sign * gimbal joint, e.g. ("+j6", "+j4", "+j5").
        max_force: force clamp on the device, N, > 0.
        force_timeout_s: ramp the rendered force to zero after this long without a fresh one, s, > 0.
    """

    device: str = bounded("mock")
    udp_host: str = bounded("127.0.0.1")
    udp_port: int = bounded(5005, 1, 65535)
    force_scale: float = bounded(10.0, 0.0, None)
    translation_scale: Vec3 = bounded((0.05, 0.0, 0.0))
    rotation_scale: Vec3 = bounded((1.0 / 6.0, 1.0, 1.0))
    axis_map: Str3 = bounded(("-z", "+y", "+x"))
    rotation_map: Str3 = bounded(("+j6", "+j4", "+j5"))
    max_force: float = bounded(3.3, 0.0, None, lo_open=True)
    force_timeout_s: float = bounded(0.08, 0.0, None, lo_open=True)

    def problems(self) -> list[tuple[str, str]]:
        out = []
        if not self.device:
            out.append(("device", "expected a device driver name, e.g. \"mock\""))
        for key, pattern, example in (("axis_map", _AXIS, '["-z", "+y", "+x"]'),
                                      ("rotation_map", _JOINT, '["+j6", "+j4", "+j5"]')):
            entries = getattr(self, key)
            if not all(pattern.fullmatch(e) for e in entries) or len({e[1:] for e in entries}) != 3:
                out.append((key, f"expected a signed permutation like {example}"))
        return out


@dataclass(frozen=True)
class ForcesSection:
    """``[forces]``: force handling (handle_forces) parameters.

    Attributes:
        threshold: contact forces below this magnitude are ignored, N, >= 0.
        grouping_model: 0 = Gaussian at the centre of gravity, 1 = at the node of max |f|.
        mode: 0 all, 1 tip cluster, 2 max, 3 sum, 4 base force.
        clusterization_factor: a run of more than this many force-free nodes ends a cluster
            (0: any gap splits), >= 0.
        sigma_nodes: Gaussian width, in nodes, > 0.
        blend_time_s: blend duration when switching mode/grouping, s, >= 0.
    """

    threshold: float = bounded(0.0, 0.0, None)
    grouping_model: int = bounded(0, choices=(0, 1))
    mode: int = bounded(1, 0, 4)
    clusterization_factor: int = bounded(1, 0, None)
    sigma_nodes: float = bounded(2.0, 0.0, None, lo_open=True)
    blend_time_s: float = bounded(0.05, 0.0, None)

    def problems(self) -> list[tuple[str, str]]:
        return []


SECTIONS: dict[str, type] = {
    "catheter": CatheterSection, "vessel": VesselSection, "simulation": SimulationSection,
    "contact": ContactSection, "controller": ControllerSection, "haptics": HapticsSection,
    "forces": ForcesSection,
}


@dataclass(frozen=True)
class Scene:
    """A whole scene: one frozen dataclass per TOML section, plus the file it came from."""

    catheter: CatheterSection = field(default_factory=CatheterSection)
    vessel: VesselSection = field(default_factory=VesselSection)
    simulation: SimulationSection = field(default_factory=SimulationSection)
    contact: ContactSection = field(default_factory=ContactSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    haptics: HapticsSection = field(default_factory=HapticsSection)
    forces: ForcesSection = field(default_factory=ForcesSection)
    path: Path | None = None

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The scene as plain TOML-like data (tuples as lists, paths as strings, None dropped)."""
        out: dict[str, dict[str, Any]] = {}
        for name in SECTIONS:
            section = dataclasses.asdict(getattr(self, name))
            out[name] = {k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
                         for k, v in section.items() if v is not None}
        return out


# --- parsing ---------------------------------------------------------------------------------
def default_scene_path() -> Path:
    """Path of the packaged ``scenes/default.toml``."""
    return Path(str(importlib.resources.files("scenes").joinpath("default.toml")))


def load_scene(path: str | Path | None = None) -> Scene:
    """Load and validate a scene TOML file (None = the packaged default scene).

    Raises:
        ConfigError: the file is missing or unreadable, is not TOML, or holds an unknown
            section/key or a value of the wrong type or out of range.
    """
    path = default_scene_path() if path is None else Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such scene file", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read scene file: {exc}", path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}", path) from None
    return scene_from_dict(data, path)


def scene_from_dict(data: dict[str, Any], path: Path | None = None) -> Scene:
    """Build a `Scene` from parsed TOML data; relative vessel files resolve against ``path``'s directory.

    Raises:
        ConfigError: unknown section/key, wrong type, value out of range.
    """
    where = str(path) if path is not None else "<scene>"
    for name in data:
        if name not in SECTIONS:
            raise ConfigError(f"{where}: [{name}]: unknown section{nearest(name, SECTIONS)}", path, name)
    sections = {name: parse_section(name, cls, data.get(name, {}), path, where)
                for name, cls in SECTIONS.items()}
    return Scene(**sections, path=path.resolve() if path is not None else None)
