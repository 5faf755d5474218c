"""Write `sim_core/_kernels_tangent.py`: one beam element's gradient and band tangent, on scalars.

`assemble_beam` mode 1 (the Newton loop's first assembly of a step) went through `element_terms`
and `_band_element_tangent`, whose 3x3 intermediates (the frames' products, the Jacobian blocks)
live in scratch arrays: numba keeps them in memory, where every store into the band may alias
them. This generator runs those kernels' own Python code on symbolic arrays, which record each
arithmetic operation in order as a line of straight-line code over named scalars: the generated
kernel performs the same operations in the same order (its band and gradient are those of
`element_terms` bit for bit, tests/sim_core/test_beam_element.py), only without the arrays. The
few data-dependent branches (the quaternion, the series near zero angle) are written by hand in
the prologue, as `element_strains` has them.

Run from the repository root after changing this generator or the kernels it traces (a test
checks the file is current):

    .venv/bin/python tools/gen_beam_tangent.py
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "sim_core" / "_kernels_tangent.py"


class Tape:
    """The straight-line code being recorded: one SSA temporary per operation."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.count = 0

    def temp(self, expr: str) -> Sym:
        name = f"v{self.count}"
        self.count += 1
        self.lines.append(f"{name} = {expr}")
        return Sym(name)


TAPE = Tape()


def _name(x: object) -> str:
    if isinstance(x, Sym):
        return x.name
    if isinstance(x, float):
        return repr(x)
    if isinstance(x, int):
        return repr(float(x))
    raise TypeError(f"cannot trace {x!r}")


class Sym:
    """A scalar known by name; each arithmetic operation records one line."""

    def __init__(self, name: str) -> None:
        self.name = name

    def _bin(self, op: str, other: object, swap: bool = False) -> Sym:
        a, b = (_name(other), self.name) if swap else (self.name, _name(other))
        return TAPE.temp(f"{a} {op} {b}")

    def __add__(self, o): return self._bin("+", o)  # noqa: E704
    def __radd__(self, o): return self._bin("+", o, True)  # noqa: E704
    def __sub__(self, o): return self._bin("-", o)  # noqa: E704
    def __rsub__(self, o): return self._bin("-", o, True)  # noqa: E704
    def __mul__(self, o): return self._bin("*", o)  # noqa: E704
    def __rmul__(self, o): return self._bin("*", o, True)  # noqa: E704
    def __truediv__(self, o): return self._bin("/", o)  # noqa: E704
    def __rtruediv__(self, o): return self._bin("/", o, True)  # noqa: E704
    def __neg__(self): return TAPE.temp(f"-{self.name}")  # noqa: E704


class Arr:
    """A small array of Syms (a scratch array of the traced kernels); writes rebind its entries."""

    def __init__(self, shape: tuple[int, ...], init: object = None) -> None:
        self.shape = shape
        self.cells: dict[tuple[int, ...], object] = {}
        if init is not None:
            for idx in _indices(shape):
                self.cells[idx] = init(idx)

    @staticmethod
    def _key(idx: object) -> tuple[int, ...]:
        return idx if isinstance(idx, tuple) else (idx,)

    def __getitem__(self, idx):
        key = self._key(idx)
        if len(key) < len(self.shape):  # a row: a view of the remaining axes
            return _View(self, key)
        if key not in self.cells:
            raise KeyError(f"read of an unset entry {key}")
        return self.cells[key]

    def __setitem__(self, idx, value) -> None:
        self.cells[self._key(idx)] = value


class _View:
    def __init__(self, base: Arr, prefix: tuple[int, ...]) -> None:
        self.base, self.prefix = base, prefix

    def __getitem__(self, idx):
        return self.base[self.prefix + Arr._key(idx)]

    def __setitem__(self, idx, value) -> None:
        self.base[self.prefix + Arr._key(idx)] = value


def _indices(shape: tuple[int, ...]):
    if not shape:
        yield ()
        return
    for i in range(shape[0]):
        for rest in _indices(shape[1:]):
            yield (i,) + rest


class Offset:
    """The element's first DOF ``o`` (a runtime integer) plus a known offset."""

    def __init__(self, k: int = 0) -> None:
        self.k = k

    def __add__(self, k: int) -> Offset:
        return Offset(self.k + k)

    __radd__ = __add__


class Band:
    """The output band: `band[o + r, c] += x` records a load, the addition and a store."""

    def __getitem__(self, idx):
        row, col = idx
        return TAPE.temp(f"band[o + {row.k}, {col}]")

    def __setitem__(self, idx, value) -> None:
        row, col = idx
        TAPE.lines.append(f"band[o + {row.k}, {col}] = {_name(value)}")


def _loaded(fmt: str, shape: tuple[int, ...]) -> Arr:
    """An input array whose entries are loaded once, at first use, into temporaries."""
    arr = Arr(shape)
    orig = arr.__class__.__getitem__

    class Lazy(Arr):
        def __getitem__(self, idx):
            key = self._key(idx)
            if len(key) == len(self.shape) and key not in self.cells:
                self.cells[key] = TAPE.temp(fmt.format(*key))
            return orig(self, idx)

    lazy = Lazy(shape)
    return lazy


def trace() -> list[str]:
    """Record the element's strains' array part, `element_terms`' gradient and
    `_band_element_tangent`, from the kernels' own Python code where it has no branch."""
    sys.path.insert(0, str(ROOT))
    from sim_core import _kernels as K  # noqa: PLC0415

    Ri = _loaded("R[e, {0}, {1}]", (3, 3))
    Rj = _loaded("R[j, {0}, {1}]", (3, 3))
    pi = _loaded("p[e, {0}]", (3,))
    pj = _loaded("p[j, {0}]", (3,))
    Cg = _loaded("Cg[{0}]", (3,))
    Ck = _loaded("Ck[{0}]", (3,))
    gam0 = _loaded("gam0[e, {0}]", (3,))
    kap0 = _loaded("kap0[e, {0}]", (3,))
    del Rj  # only the prologue's relative rotation reads Rj
    psi = Arr((3,), lambda i: Sym(f"psi{i[0]}"))
    half = Arr((3,), lambda i: Sym(f"half{i[0]}"))
    th2, ea, eb, t2, c, ja, jb, l0 = (Sym(n) for n in ("th2", "ea", "eb", "t2", "cc", "ja", "jb", "l0"))
    H, Re, Jri, Jrh, U, Ji, Jj, Bi, Bj = (Arr((3, 3)) for _ in range(9))
    u, gam, kap = Arr((3,)), Arr((3,)), Arr((3,))
    # element_strains, after its branches (the order of its statements)
    K._i_hat_hat2.py_func(half, th2, ea, eb, H)
    K.mm3.py_func(Ri, H, Re)
    d0, d1, d2 = pj[0] - pi[0], pj[1] - pi[1], pj[2] - pi[2]
    for a in range(3):
        u[a] = Re[0, a] * d0 + Re[1, a] * d1 + Re[2, a] * d2
    gam[0] = u[0] / l0 - 1.0
    gam[1] = u[1] / l0
    gam[2] = u[2] / l0
    for a in range(3):
        kap[a] = psi[a] / l0
    K._i_hat_hat2.py_func(psi, t2, 0.5, c, Jri)
    K._i_hat_hat2.py_func(half, th2, -ja, jb, Jrh)
    K.hat.py_func(u, U)
    for r in range(3):
        for cc in range(3):
            sij = 0.0
            sjj = 0.0
            for k in range(3):
                sij += Jrh[r, k] * Jri[cc, k]
                sjj += Jrh[r, k] * Jri[k, cc]
            Ji[r, cc] = H[cc, r] - 0.5 * sij
            Jj[r, cc] = 0.5 * sjj
    K.mm3.py_func(U, Ji, Bi)
    K.mm3.py_func(U, Jj, Bj)
    # element_terms without the tangent (its order)
    nm, mm, g = Arr((3,)), Arr((3,)), Arr((12,))
    energy = 0.0
    for k in range(3):
        nm[k] = Cg[k] * (gam[k] - gam0[k])
        mm[k] = Ck[k] * (kap[k] - kap0[k])
        energy += 0.5 * l0 * (nm[k] * (gam[k] - gam0[k]) + mm[k] * (kap[k] - kap0[k]))
    w0 = nm[1] * u[2] - nm[2] * u[1]
    w1 = nm[2] * u[0] - nm[0] * u[2]
    w2 = nm[0] * u[1] - nm[1] * u[0]
    for a in range(3):
        f = Re[a, 0] * nm[0] + Re[a, 1] * nm[1] + Re[a, 2] * nm[2]
        g[a] = -f
        g[6 + a] = f
        g[3 + a] = (Ji[0, a] * w0 + Ji[1, a] * w1 + Ji[2, a] * w2
                    - (Jri[a, 0] * mm[0] + Jri[a, 1] * mm[1] + Jri[a, 2] * mm[2]))
        g[9 + a] = (Jj[0, a] * w0 + Jj[1, a] * w1 + Jj[2, a] * w2
                    + Jri[0, a] * mm[0] + Jri[1, a] * mm[1] + Jri[2, a] * mm[2])
    lines = TAPE.lines
    lines.append(f"energy = {_name(energy)}")
    for a in range(12):
        lines.append(f"grad[o + {a}] += {_name(g[a])}")
    for k in range(3):
        lines.append(f"nm_out[e, {k}] = {_name(nm[k])}")
        lines.append(f"mm_out[e, {k}] = {_name(mm[k])}")
    # the band tangent, as assemble_beam calls it
    G, Sm, Ti, Tj = (Arr((3, 3)) for _ in range(4))
    K._band_element_tangent.py_func(Band(), Offset(), Cg, Ck, l0, nm, Re, Jri, Ji, Jj, Bi, Bj, u, G, Sm, Ti, Tj)
    return lines


PROLOGUE = '''    j = e + 1
    o = 6 * e
    # element_strains' branches: psi = log(Ri^T Rj) through the unit quaternion of Ri^T Rj
    q = _mtm_entries(R[e], R[j])
    x, y, z, w = _quat_of9(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7], q[8])
    f, s2, s, th = _quat_log(x, y, z, w)
    psi0 = f * x
    psi1 = f * y
    psi2 = f * z
    half0 = 0.5 * psi0
    half1 = 0.5 * psi1
    half2 = 0.5 * psi2
    th2 = half0 * half0 + half1 * half1 + half2 * half2
    if th2 < 1e-12:
        ea = 1.0 - th2 / 6.0
        eb = 0.5 - th2 / 24.0
    else:
        ea = s / th
        eb = s2 / ((1.0 + w) * th2)
    t2 = 4.0 * th2
    if t2 < 1e-6:
        cc = 1.0 / 12.0 + t2 / 720.0
    else:
        cc = 1.0 / t2 - w / (4.0 * th * s)
    if th2 < 1e-8:
        ja = 0.5 - th2 / 24.0
        jb = 1.0 / 6.0 - th2 / 120.0
    else:
        ja = eb
        jb = (th - s) / (th2 * th)
'''

HEADER = '''"""One beam element's energy, gradient and band tangent on scalars (`assemble_beam` mode 1).

GENERATED by tools/gen_beam_tangent.py from `element_strains`, `element_terms` and
`_band_element_tangent` (sim_core/_kernels.py): do not edit by hand (tests/sim_core/test_beam_element.py
checks that this file is what the generator writes, and that its band and gradient equal those
kernels' bit for bit).
"""
from __future__ import annotations

from numba import njit

from sim_core._kernels import _mtm_entries, _quat_log, _quat_of9


@njit(cache=True, error_model="numpy", inline="always")
def element_tangent_into(p, R, e, l0, Cg, Ck, gam0, kap0, grad, band, nm_out, mm_out):
    """Element e's energy (J, returned), its gradient added into grad[6 e : 6 e + 12], its
    stress resultants into nm_out[e], mm_out[e] and its tangent (material + geometric) added into
    the lower band rows 6 e .. 6 e + 11: `element_terms` then `_band_element_tangent`, the same
    operations in the same order."""
'''


def source() -> str:
    """The module's text."""
    global TAPE
    TAPE = Tape()
    body = trace()
    return HEADER + PROLOGUE + "".join(f"    {line}\n" for line in body) + "    return energy\n"


def main() -> int:
    TARGET.write_text(source(), encoding="utf-8")
    print(f"wrote {TARGET} ({TAPE.count} temporaries)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
