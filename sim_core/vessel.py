"""Vessel models: loading (built-in library, OBJ/STL/PLY files) and fast wall-proximity queries.

Everything here is SI (metres) whatever the file's unit. Frames: M is the mesh frame (the file's
coordinates, converted to metres), W the world; a vessel is posed by ``X_WM`` (4x4, rigid).

    v = Vessel.builtin("curved")
    q = v.query_points(p_W)                  # signed distance (+ inside the lumen), closest, normal
    c = v.query_capsules(a_W, b_W, radius)   # clearance of catheter segments to the wall

How the lumen side is decided for messy meshes is described in :mod:`sim_core.geometry_lumen`;
the query structure in :mod:`sim_core.geometry_field`.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sim_core.geometry_field import FieldParams, ProximityField
from sim_core.geometry_lumen import LumenError, Opening, Surface, prepare_surface

CACHE_VERSION = 9  # 5-8: far cells and blocks carry an inside/outside flag; 9: candidate distances
UNITS = {"mm": 1e-3, "m": 1.0}
BUILTIN = ("straight", "curved", "stenosis", "carotid_bifurcation", "aortic_arch", "tortuous_vein")
_LIBRARY = Path(__file__).resolve().parent.parent / "meshes"


class VesselError(ValueError):
    """A vessel cannot be loaded or posed (bad file, unit, name, mesh or transform)."""


class VesselUnitWarning(UserWarning):
    """The mesh size suggests the declared unit is wrong."""


# --------------------------------------------------------------------------------------- metadata
@dataclass(frozen=True)
class Port:
    """An inlet or outlet: ``position`` (3,) m, unit ``direction`` (3,) (inlet: into the vessel,
    outlet: out of it), lumen ``radius`` m, on branch ``branch``."""

    name: str
    branch: str
    position: np.ndarray
    direction: np.ndarray
    radius: float


@dataclass(frozen=True)
class Centreline:
    """A branch centreline: ``points`` (n,3) m and lumen ``radii`` (n,) m."""

    name: str
    points: np.ndarray
    radii: np.ndarray


@dataclass(frozen=True)
class VesselMetadata:
    """What the generator knows about a model (all SI, mesh frame M)."""

    name: str
    description: str
    inlet: Port
    outlets: tuple[Port, ...]
    branches: tuple[Centreline, ...]

    @classmethod
    def from_json(cls, path: Path) -> VesselMetadata:
        """Read a ``cathlab-vessel`` JSON file. Raises VesselError on a malformed file."""
        try:
            d = json.loads(Path(path).read_text())
            s = UNITS[d["units"]]
            port = lambda p: Port(p["name"], p["branch"], np.asarray(p["position"], float) * s,
                                  _unit(np.asarray(p["direction"], float)), float(p["radius"]) * s)
            return cls(name=d["name"], description=d.get("description", ""), inlet=port(d["inlet"]),
                       outlets=tuple(port(p) for p in d["outlets"]),
                       branches=tuple(Centreline(b["name"], np.asarray(b["points"], float) * s,
                                                 np.asarray(b["radii"], float) * s) for b in d["branches"]))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise VesselError(f"{path}: not a valid cathlab vessel metadata file ({exc!r})") from None

    def openings(self) -> list[Opening]:
        """Inlet and outlets as openings (normals out of the vessel)."""
        ops = [Opening(self.inlet.position, -self.inlet.direction, self.inlet.radius)]
        return ops + [Opening(o.position, o.direction, o.radius) for o in self.outlets]

    def transformed(self, R: np.ndarray, t: np.ndarray) -> VesselMetadata:
        """Copy posed by rotation R (3,3) and translation t (3,) m."""
        P = lambda p: replace(p, position=R @ p.position + t, direction=R @ p.direction)
        return replace(self, inlet=P(self.inlet), outlets=tuple(P(o) for o in self.outlets),
                       branches=tuple(replace(b, points=b.points @ R.T + t) for b in self.branches))


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n == 0.0:
        raise VesselError(f"direction {v.tolist()} is not a non-zero finite vector")
    return v / n


# --------------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class PointQuery:
    """Point query results (world frame): ``signed_distance`` (n,) m (+ in the lumen),
    ``closest`` (n,3) m wall point, ``normal`` (n,3) unit wall normal into the lumen."""

    signed_distance: np.ndarray
    closest: np.ndarray
    normal: np.ndarray

    @classmethod
    def empty(cls, n: int) -> PointQuery:
        return cls(np.empty(n), np.empty((n, 3)), np.empty((n, 3)))


@dataclass(frozen=True)
class CapsuleQuery:
    """Capsule query results (world frame): ``clearance`` (n,) m (negative = penetrating),
    ``t`` (n,) segment parameter of the deepest point, ``point`` (n,3) m closest wall point,
    ``normal`` (n,3) unit wall normal into the lumen."""

    clearance: np.ndarray
    t: np.ndarray
    point: np.ndarray
    normal: np.ndarray

    @classmethod
    def empty(cls, n: int) -> CapsuleQuery:
        return cls(np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)))


# --------------------------------------------------------------------------------------- vessel
class Vessel:
    """A vessel lumen surface with its proximity field, posed in the world by ``X_WM``.

    Attributes (world frame, metres): ``vertices`` (nv,3), ``faces`` (nf,3) int32,
    ``insertion_point`` (3,), ``insertion_direction`` (3,) unit, ``metadata`` (VesselMetadata or
    None), ``name``, ``surface`` (the oriented lumen wall actually queried), ``X_WM`` (4,4).
    """

    def __init__(self, name: str, vertices_M: np.ndarray, faces: np.ndarray,
                 metadata_M: VesselMetadata | None, insertion_point_M: np.ndarray,
                 insertion_direction_M: np.ndarray, surface: Surface, field: ProximityField,
                 X_WM: np.ndarray | None = None) -> None:
        self.name = name
        self._vertices_M = vertices_M
        self.faces = faces.astype(np.int32)
        self._metadata_M = metadata_M
        self._p_M_ins = insertion_point_M
        self._d_M_ins = insertion_direction_M
        self.surface = surface
        self.field = field
        self.X_WM = np.eye(4) if X_WM is None else np.array(X_WM, dtype=np.float64)
        R, t = self.R_WM, self.p_WM
        self.vertices = vertices_M @ R.T + t
        self.insertion_point = R @ insertion_point_M + t
        self.insertion_direction = R @ insertion_direction_M
        self.metadata = None if metadata_M is None else metadata_M.transformed(R, t)

    @property
    def R_WM(self) -> np.ndarray:
        return np.ascontiguousarray(self.X_WM[:3, :3])

    @property
    def p_WM(self) -> np.ndarray:
        return np.ascontiguousarray(self.X_WM[:3, 3])

    def __repr__(self) -> str:
        return (f"Vessel({self.name!r}, {len(self.vertices)} vertices, {len(self.faces)} faces, "
                f"insertion at {np.round(self.insertion_point * 1e3, 2).tolist()} mm)")

    # ------------------------------------------------------------------------------ constructors
    @classmethod
    def builtin(cls, name: str, *, arch_type: str = "I", params: FieldParams | None = None,
                cache: bool = True) -> Vessel:
        """A model of the shipped library: one of ``BUILTIN`` (aortic_arch: ``arch_type`` "I" or "III").

        Raises VesselError for an unknown name or arch type.
        """
        if name not in BUILTIN:
            raise VesselError(f"unknown built-in vessel {name!r}; expected one of {', '.join(BUILTIN)}")
        stem = name
        if name == "aortic_arch":
            if arch_type not in ("I", "III"):
                raise VesselError(f"unknown aortic arch type {arch_type!r}; expected 'I' or 'III'")
            stem = f"aortic_arch_{arch_type}"
        path = _LIBRARY / f"{stem}.obj"
        return cls.from_file(path, unit="mm", metadata=path.with_suffix(".json"), params=params,
                             cache=cache, name=stem)

    @classmethod
    def from_file(cls, path: str | os.PathLike, unit: str = "mm", *,
                  insertion_point: np.ndarray | None = None,
                  insertion_direction: np.ndarray | None = None,
                  metadata: str | os.PathLike | None = None, params: FieldParams | None = None,
                  cache: bool = True, name: str | None = None,
                  progress: Callable[[str], None] | None = None) -> Vessel:
        """Load an OBJ/STL/PLY lumen surface in ``unit`` ("mm" or "m").

        ``metadata``: a cathlab JSON file (default: ``<stem>.json`` beside the mesh when it is one).
        ``insertion_point`` (3,) m / ``insertion_direction`` (3,) in the mesh frame override the
        inlet; without metadata they default to the centre of the largest open boundary loop and
        the loop normal pointing into the mesh.
        Raises VesselError for a missing/unreadable file, an unknown unit, an empty or degenerate
        mesh, or when no lumen can be found from the inlet.
        """
        from sim_core import geometry_mesh as GM

        path = Path(path)
        if unit not in UNITS:
            raise VesselError(f"{path}: unknown unit {unit!r}; expected 'mm' or 'm'")
        vertices, faces = GM.load_mesh(path, UNITS[unit], VesselError)
        GM.warn_if_wrong_unit(path, vertices, unit, VesselUnitWarning)
        meta = cls._find_metadata(path, metadata)
        openings, p_ins, d_ins = GM.inlet_and_openings(path, vertices, faces, meta,
                                                       insertion_point, insertion_direction,
                                                       VesselError)
        params = params or GM.default_params(vertices, faces, meta)
        surface, field = cls._prepared(path, vertices, faces, openings, p_ins, d_ins, params,
                                       cache, progress)
        return cls(name or path.stem, vertices, faces, meta, p_ins, d_ins, surface, field)

    @staticmethod
    def _find_metadata(path: Path, metadata: str | os.PathLike | None) -> VesselMetadata | None:
        if metadata is not None:
            if not Path(metadata).is_file():
                raise VesselError(f"{metadata}: metadata file not found")
            return VesselMetadata.from_json(Path(metadata))
        side = path.with_suffix(".json")
        if side.is_file():
            try:
                if json.loads(side.read_text()).get("format") == "cathlab-vessel":
                    return VesselMetadata.from_json(side)
            except (OSError, ValueError):
                return None
        return None

    @classmethod
    def _prepared(cls, path: Path, vertices: np.ndarray, faces: np.ndarray,
                  openings: list[Opening], p_ins: np.ndarray, d_ins: np.ndarray,
                  params: FieldParams, cache: bool,
                  progress: Callable[[str], None] | None) -> tuple[Surface, ProximityField]:
        """Lumen surface and field, from the on-disk cache when the mesh content is unchanged."""
        key = _content_key(vertices, faces, openings, p_ins, d_ins, params)
        file = cache_dir() / f"vessel-{key}.npz"
        if cache and file.is_file():
            try:
                return _load_cached(file)
            except (OSError, ValueError, KeyError):
                pass  # a corrupt cache entry is rebuilt below
        say = progress or _stderr_progress(path.name)
        t0 = time.perf_counter()
        say("finding the lumen (cap openings, flood fill, orient faces)")
        try:
            surface = prepare_surface(vertices, faces, openings, p_ins, d_ins, params.cell_m)
        except LumenError as exc:
            raise VesselError(f"{path}: {exc}") from None
        field = ProximityField.build(surface.tri, surface.nfeat, surface.rim, surface.open_c,
                                     surface.open_n, params, say)
        say(f"done in {time.perf_counter() - t0:.1f} s")
        if cache:
            _save_cached(file, surface, field)
        return surface, field

    # ------------------------------------------------------------------------------ posing
    def transformed(self, X_WN: np.ndarray) -> Vessel:
        """A copy posed by the rigid transform ``X_WN`` (4,4) applied on top of the current pose.

        Raises VesselError if X_WN is not a finite rigid homogeneous transform.
        """
        X = np.asarray(X_WN, dtype=np.float64)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            raise VesselError(f"vessel pose must be a finite 4x4 matrix, got shape {X.shape}")
        R = X[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0 \
                or not np.allclose(X[3], [0, 0, 0, 1]):
            raise VesselError("vessel pose must be rigid (orthonormal rotation, det +1, last row 0 0 0 1)")
        return Vessel(self.name, self._vertices_M, self.faces, self._metadata_M, self._p_M_ins,
                      self._d_M_ins, self.surface, self.field, X @ self.X_WM)

    # ------------------------------------------------------------------------------ queries
    def query_points(self, p_W: np.ndarray, out: PointQuery | None = None) -> PointQuery:
        """Signed distance (m, + in the lumen), closest wall point and into-lumen normal of p_W (n,3) m.

        Exact within ``band_m`` of the wall; farther, |signed distance| is an upper bound that stays
        beyond the band, with the right sign. ``out`` (preallocated, n rows) avoids allocations.
        """
        p = _points(p_W)
        out = out or PointQuery.empty(len(p))
        self.field.query_points(p, self.R_WM, self.p_WM, out.signed_distance, out.closest, out.normal)
        return out

    def query_capsules(self, a_W: np.ndarray, b_W: np.ndarray, radius: float | np.ndarray,
                       out: CapsuleQuery | None = None, start: PointQuery | None = None) -> CapsuleQuery:
        """Clearance (m) of capsules a_W -> b_W (n,3) m of ``radius`` (m, scalar or (n,)) to the wall.

        clearance = min over the segment of signed_distance - radius; ``t`` is where it is reached.
        ``start`` (n rows): also filled with the signed distance, closest point and normal at each
        capsule's start point, as the capsule query sampled it (what the point capsule (a, a) of
        the same radius gives; like it, an upper bound where the point is provably farther than
        the field's ``capsule_refine_below_m`` + radius from the wall), at no extra query.
        """
        a, b = _points(a_W), _points(b_W)
        if np.ndim(radius) == 0:
            r = np.full(len(a), float(radius))
        else:
            r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(a),)))
        out = out or CapsuleQuery.empty(len(a))
        if start is None:
            self.field.query_capsules(a, b, r, self.R_WM, self.p_WM, out.clearance, out.t, out.point, out.normal)
        else:
            self.field.query_capsules(a, b, r, self.R_WM, self.p_WM, out.clearance, out.t, out.point, out.normal,
                                      start.signed_distance, start.closest, start.normal)
        return out


def _points(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise VesselError(f"query points must have shape (n, 3), got {p.shape}")
    return p if p.flags.c_contiguous else np.ascontiguousarray(p)


def pose(position_m: np.ndarray, rotation_rad: np.ndarray) -> np.ndarray:
    """4x4 rigid transform X_WM from a position (3,) m and XYZ Euler angles (3,) rad (extrinsic:
    about the fixed world X, then Y, then Z), as in the scene's ``[vessel]`` position/rotation."""
    from scipy.spatial.transform import Rotation

    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("xyz", np.asarray(rotation_rad, dtype=float)).as_matrix()
    X[:3, 3] = np.asarray(position_m, dtype=float)
    return X


# --------------------------------------------------------------------------------------- cache
def cache_dir() -> Path:
    """``$CATHLAB_CACHE`` or ``~/.cache/cathlab`` (created on demand)."""
    d = Path(os.environ.get("CATHLAB_CACHE") or Path.home() / ".cache" / "cathlab")
    d.mkdir(parents=True, exist_ok=True)
    return d


def _content_key(vertices: np.ndarray, faces: np.ndarray, openings: list[Opening],
                 p_ins: np.ndarray, d_ins: np.ndarray, params: FieldParams) -> str:
    h = hashlib.sha256()
    h.update(f"cathlab-vessel-cache-{CACHE_VERSION}".encode())
    for arr in (vertices, faces.astype(np.int64), p_ins, d_ins):
        h.update(np.ascontiguousarray(arr).tobytes())
    for o in openings:
        h.update(np.concatenate([o.centre, o.normal, [o.radius]]).tobytes())
    h.update(repr(params).encode())
    return h.hexdigest()[:32]


def _save_cached(file: Path, surface: Surface, field: ProximityField) -> None:
    arrays = {f"field_{k}": v for k, v in field.to_npz().items()}
    arrays.update(s_tri=surface.tri, s_nfeat=surface.nfeat, s_rim=surface.rim,
                  s_open_c=surface.open_c, s_open_n=surface.open_n, s_kept=surface.kept,
                  s_flipped=surface.flipped, s_undecided=np.array([surface.undecided]),
                  s_leaked=np.array([surface.leaked]))
    tmp = file.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, file)


def _load_cached(file: Path) -> tuple[Surface, ProximityField]:
    with np.load(file) as d:
        field = ProximityField.from_npz({k[6:]: d[k] for k in d.files if k.startswith("field_")})
        surface = Surface(tri=d["s_tri"], nfeat=d["s_nfeat"], rim=d["s_rim"], open_c=d["s_open_c"],
                          open_n=d["s_open_n"], kept=d["s_kept"], flipped=d["s_flipped"],
                          undecided=int(d["s_undecided"][0]), leaked=bool(d["s_leaked"][0]))
    return surface, field


def _stderr_progress(label: str) -> Callable[[str], None]:
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        print(f"cathlab: {label}: [{time.perf_counter() - t0:5.1f} s] {msg}", file=sys.stderr, flush=True)
    return say


def vessel_from_scene(sc: Any) -> Vessel | None:
    """The ``[vessel]`` of a `sim_core.scene.Scene` (built-in name, or file + unit), posed in the
    world by ``position_mm`` / ``rotation_deg`` (XYZ Euler angles); None when the scene has none.

    Raises:
        VesselError: the mesh cannot be loaded.
    """
    from scipy.spatial.transform import Rotation

    v = sc.vessel
    builtin, file = getattr(v, "builtin", None), getattr(v, "file", None)
    if not builtin and not file:
        return None
    vessel = Vessel.builtin(builtin) if builtin else Vessel.from_file(file, unit=getattr(v, "unit", "mm"))
    X = np.eye(4)
    X[:3, :3] = Rotation.from_euler("xyz", np.radians(np.asarray(v.rotation_deg, float))).as_matrix()
    X[:3, 3] = np.asarray(v.position_mm, float) * 1e-3
    return vessel if np.allclose(X, np.eye(4)) else vessel.transformed(X)
