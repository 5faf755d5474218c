"""Wall-proximity field: a blocked uniform grid of exact candidate-triangle lists.

For every cell of edge ``cell_m`` within ``band_m`` of the wall, the field stores every triangle
that can be the closest one for *some* point of the cell, so a query costs one grid lookup plus a
handful of exact point–triangle distances (Ericson). Farther cells keep their nearest triangle
only: there the distance is an upper bound (never below ``band_m``) with the correct sign.
Points outside the field box are at least ``pad`` from every wall and count as free space.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sim_core import _kernels_geometry as K

#: triangles (nearest centroids) among which a far cell's / block's sign is taken
FAR_SIGN_CANDIDATES = 16
#: no start samples wanted (`ProximityField.query_capsules`)
_NONE_1, _NONE_3 = np.zeros(0), np.zeros((0, 3))

Progress = Callable[[str], None]

_ARRAYS = ("tri", "nfeat", "rim", "open_c", "open_n", "origin", "ncell", "nb", "block_of",
           "cell_start", "cand", "cand_d")


@dataclass(frozen=True)
class FieldParams:
    """Resolution of the proximity field.

    cell_m: grid cell edge (m); smaller = shorter candidate lists, more memory.
    band_m: distance from the wall (m) within which answers are exact.
    capsule_step_m: maximum spacing (m) of the samples along a capsule segment.
    capsule_refine_below_m: capsules whose clearance provably exceeds this (m) are not refined
        (their clearance is then an upper bound within half a sample spacing).
    """

    cell_m: float = 0.5e-3
    band_m: float = 3.5e-3
    capsule_step_m: float = 1.0e-3
    capsule_refine_below_m: float = 1.5e-3


@dataclass
class GridSpec:
    """Axis-aligned grid: ``origin`` (3,) m, cell edge ``h`` m, ``nb`` blocks per axis."""

    origin: np.ndarray
    h: float
    nb: np.ndarray

    @property
    def ncell(self) -> np.ndarray:
        return self.nb * K.BLOCK

    @classmethod
    def around(cls, tri: np.ndarray, h: float, pad: float) -> GridSpec:
        """Grid covering the triangles' bounding box grown by ``pad`` (m)."""
        lo = tri.reshape(-1, 3).min(axis=0) - pad
        hi = tri.reshape(-1, 3).max(axis=0) + pad
        nb = np.ceil((hi - lo) / (h * K.BLOCK)).astype(np.int64)
        return cls(origin=lo.astype(np.float64), h=float(h), nb=np.maximum(nb, 1))


class ProximityField:
    """The query structure (mesh frame M). Build with :meth:`build`; arrays are read-only after."""

    def __init__(self, arrays: dict[str, np.ndarray], h: float, pad: float, step: float,
                 refine_below: float = FieldParams.capsule_refine_below_m) -> None:
        for name in _ARRAYS:
            setattr(self, name, np.ascontiguousarray(arrays[name]))
        self.plane = K.triangle_planes(self.tri)
        self.h = float(h)
        self.pad = float(pad)
        self.capsule_step = float(step)
        self.refine_below = float(refine_below)

    # ------------------------------------------------------------------------------ build
    @classmethod
    def build(cls, tri: np.ndarray, nfeat: np.ndarray, rim: np.ndarray, open_c: np.ndarray,
              open_n: np.ndarray, params: FieldParams,
              progress: Progress | None = None) -> ProximityField:
        """Build the field for oriented triangles ``tri`` (k,3,3) m with pseudo-normals ``nfeat``."""
        say = progress or (lambda msg: None)
        h = params.cell_m
        r_cell = 0.5 * math.sqrt(3.0) * h
        pad = params.band_m + 2.0 * r_cell
        grid = GridSpec.around(tri, h, pad)
        say(f"binning {len(tri)} triangles into {int(np.prod(grid.nb))} blocks")
        bstart, bitems = K.bin_triangles(tri, grid.origin, h * K.BLOCK, grid.nb,
                                         params.band_m + 2.0 * r_cell)
        nonempty = np.flatnonzero(np.diff(bstart) > 0).astype(np.int64)
        say(f"candidate lists for {len(nonempty)} active blocks")
        counts = K.count_candidates(tri, grid.origin, h, grid.nb, nonempty, bstart, bitems,
                                    params.band_m)
        cell_start = np.zeros(counts.size + 1, np.int64)
        np.cumsum(counts.ravel(), out=cell_start[1:])
        if cell_start[-1] >= 2**31:
            raise MemoryError(f"proximity field too large ({cell_start[-1]} candidates): use a larger cell_m")
        cell_start = cell_start.astype(np.int32)
        cand, cand_d = K.fill_candidates(tri, grid.origin, h, grid.nb, nonempty, bstart, bitems,
                                         params.band_m, cell_start)
        say("inside/outside flags of the far cells and blocks")
        pos, centres = K.single_candidate_cells(grid.origin, h, grid.nb, nonempty, cell_start, cand, tri,
                                                params.band_m)
        if len(pos):
            code = -(cand[pos].astype(np.int64) + 1) - len(tri) * cls._outside(tri, nfeat, rim, open_c, open_n, centres)
            cand[pos] = code.astype(np.int32)
        block_of = cls._far_blocks(tri, nfeat, rim, open_c, open_n, grid)
        block_of[nonempty] = np.arange(len(nonempty), dtype=np.int64)
        arrays = dict(tri=tri, nfeat=nfeat, rim=rim, open_c=open_c, open_n=open_n,
                      origin=grid.origin, ncell=grid.ncell, nb=grid.nb,
                      block_of=block_of.astype(np.int64), cell_start=cell_start, cand=cand, cand_d=cand_d)
        return cls(arrays, h, pad, params.capsule_step_m, params.capsule_refine_below_m)

    @staticmethod
    def _far_blocks(tri: np.ndarray, nfeat: np.ndarray, rim: np.ndarray, open_c: np.ndarray,
                    open_n: np.ndarray, grid: GridSpec) -> np.ndarray:
        """For every block: -(k+1) - nt * outside, with k an (approximately) nearest triangle to its
        centre, nt the triangle count and outside 1 where the centre is outside the lumen: the sign
        of the exact nearest of the FAR_SIGN_CANDIDATES triangles with the nearest centroids (exact near the wall;
        tens of millimetres from it, where no catheter goes, those can miss the nearest feature)."""
        idx = np.indices(tuple(grid.nb)).reshape(3, -1).T
        centres = np.ascontiguousarray(grid.origin + (idx + 0.5) * grid.h * K.BLOCK)
        tree = cKDTree(tri.mean(axis=1))
        # Approximate nearest centroid (eps = 1: within twice the true nearest centroid distance).
        _, nearest = tree.query(centres, eps=1.0, workers=-1)
        outside = ProximityField._outside(tri, nfeat, rim, open_c, open_n, centres, tree)
        return -(nearest.astype(np.int64) + 1) - len(tri) * outside

    @staticmethod
    def _outside(tri: np.ndarray, nfeat: np.ndarray, rim: np.ndarray, open_c: np.ndarray, open_n: np.ndarray,
                 centres: np.ndarray, tree: cKDTree | None = None) -> np.ndarray:
        """1 where a point is outside the lumen: the exact nearest of the FAR_SIGN_CANDIDATES
        triangles with the nearest centroids, and the sign of its feature's pseudo-normal."""
        tree = tree or cKDTree(tri.mean(axis=1))
        _, near = tree.query(centres, k=min(FAR_SIGN_CANDIDATES, len(tri)), workers=-1)
        near = np.ascontiguousarray(np.asarray(near, np.int64).reshape(len(centres), -1))
        return K.far_outside(np.ascontiguousarray(centres), near, tri, nfeat, rim, open_c, open_n)

    # ------------------------------------------------------------------------------ persistence
    def to_npz(self) -> dict[str, np.ndarray]:
        d = {name: getattr(self, name) for name in _ARRAYS}
        d["scalars"] = np.array([self.h, self.pad, self.capsule_step, self.refine_below])
        return d

    @classmethod
    def from_npz(cls, d: dict[str, np.ndarray]) -> ProximityField:
        h, pad, step, refine = (float(x) for x in d["scalars"])
        return cls({name: d[name] for name in _ARRAYS}, h, pad, step, refine)

    # ------------------------------------------------------------------------------ queries
    def query_points(self, p_W: np.ndarray, R_WM: np.ndarray, p_WM: np.ndarray,
                     sd: np.ndarray, closest: np.ndarray, normal: np.ndarray) -> None:
        """Fill ``sd`` (n,), ``closest`` (n,3), ``normal`` (n,3) for world points ``p_W`` (n,3) m."""
        K.query_points(p_W, R_WM, p_WM, self.tri, self.plane, self.nfeat, self.rim, self.open_c, self.open_n,
                       self.origin, self.h, self.ncell, self.nb, self.block_of, self.cell_start,
                       self.cand, self.cand_d, self.pad, sd, closest, normal)

    def query_capsules(self, a_W: np.ndarray, b_W: np.ndarray, radius: np.ndarray,
                       R_WM: np.ndarray, p_WM: np.ndarray, clearance: np.ndarray, t: np.ndarray,
                       point: np.ndarray, normal: np.ndarray, start_sd: np.ndarray = _NONE_1,
                       start_closest: np.ndarray = _NONE_3, start_normal: np.ndarray = _NONE_3) -> None:
        """Fill the capsule outputs for segments ``a_W`` -> ``b_W`` (n,3) m of radius (n,) m; with
        ``start_*`` of n rows also each capsule's sample at its start point (see the kernel)."""
        K.query_capsules(a_W, b_W, radius, R_WM, p_WM, self.tri, self.plane, self.nfeat, self.rim,
                         self.open_c, self.open_n, self.origin, self.h, self.ncell, self.nb,
                         self.block_of, self.cell_start, self.cand, self.cand_d, self.pad, self.capsule_step,
                         self.refine_below, clearance, t, point, normal, start_sd, start_closest, start_normal)

    def stats(self) -> dict[str, float]:
        """Sizes for reports: triangles, active blocks, mean/max candidates per active cell."""
        counts = np.diff(self.cell_start)
        return {"triangles": float(len(self.tri)), "active_blocks": float(len(counts) // K.BLOCK_CELLS),
                "mean_candidates": float(counts.mean()) if len(counts) else 0.0,
                "max_candidates": float(counts.max()) if len(counts) else 0.0,
                "bytes": float(sum(getattr(self, n).nbytes for n in _ARRAYS))}
