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
import types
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


class _Loaded(Arr):
    """An input array whose entries are loaded once, at first use, into temporaries."""

    def __init__(self, fmt: str, shape: tuple[int, ...]) -> None:
        super().__init__(shape)
        self.fmt = fmt

    def __getitem__(self, idx):
        key = self._key(idx)
        if len(key) == len(self.shape) and key not in self.cells:
            self.cells[key] = TAPE.temp(self.fmt.format(*key))
        return super().__getitem__(idx)


def _pure_kernels() -> types.SimpleNamespace:
    """sim_core._kernels' functions as plain Python: each kernel's own code, calling the others'
    (a compiled kernel cannot take the symbolic arrays)."""
    sys.path.insert(0, str(ROOT))
    from numba.core.registry import CPUDispatcher  # noqa: PLC0415

    from sim_core import _kernels as K  # noqa: PLC0415

    env = dict(vars(K))
    for name, obj in vars(K).items():
        if isinstance(obj, CPUDispatcher):
            env[name] = types.FunctionType(obj.py_func.__code__, env, name, obj.py_func.__defaults__)
    return types.SimpleNamespace(**env)


def trace() -> list[str]:
    """Record `_strains_from_angles`, `_resultants_and_gradient` and `_band_element_tangent` (the
    kernels' own Python code: they have no branch) as `element_terms` and `assemble_beam` call them."""
    K = _pure_kernels()
    Ri = _Loaded("R[e, {0}, {1}]", (3, 3))
    pi = _Loaded("p[e, {0}]", (3,))
    pj = _Loaded("p[j, {0}]", (3,))
    Cg = _Loaded("Cg[{0}]", (3,))
    Ck = _Loaded("Ck[{0}]", (3,))
    gam0 = _Loaded("gam0[e, {0}]", (3,))
    kap0 = _Loaded("kap0[e, {0}]", (3,))
    # the prologue's `_strain_angles` (its branches run at run time)
    psi = Arr((3,), lambda i: Sym(f"psi{i[0]}"))
    half = Arr((3,), lambda i: Sym(f"half{i[0]}"))
    th2, ea, eb, t2, c, ja, jb, l0 = (Sym(n) for n in ("th2", "ea", "eb", "t2", "cc", "ja", "jb", "l0"))
    S = Arr((10, 3, 3))
    Re, u, gam, kap = Arr((3, 3)), Arr((3,)), Arr((3,)), Arr((3,))
    K._strains_from_angles(pi, Ri, pj, l0, psi, half, th2, ea, eb, t2, c, ja, jb, gam, kap, Re, S, u)
    nm, mm, g = Arr((3,)), Arr((3,)), Arr((12,))
    energy = K._resultants_and_gradient(l0, Cg, Ck, gam0, kap0, gam, kap, Re, S[2], S[5], S[6], u, g, nm, mm)
    lines = TAPE.lines
    lines.append(f"energy = {_name(energy)}")
    for a in range(12):
        lines.append(f"grad[o + {a}] += {_name(g[a])}")
    for k in range(3):
        lines.append(f"nm_out[e, {k}] = {_name(nm[k])}")
        lines.append(f"mm_out[e, {k}] = {_name(mm[k])}")
    # the band tangent, as assemble_beam calls it
    G, Sm, Ti, Tj = (Arr((3, 3)) for _ in range(4))
    K._band_element_tangent(Band(), Offset(), Cg, Ck, l0, nm, Re, S[2], S[5], S[6], S[8], S[9], u, G, Sm, Ti, Tj)
    return lines


PROLOGUE = '''    j = e + 1
    o = 6 * e
    # element_strains' branches: psi = log(Ri^T Rj) and its coefficients near zero angle
    psi0, psi1, psi2, half0, half1, half2, th2, ea, eb, t2, cc, ja, jb = _strain_angles(R[e], R[j])
'''

HEADER = '''"""One beam element's energy, gradient and band tangent on scalars (`assemble_beam` mode 1).

GENERATED by tools/gen_beam_tangent.py from `_strains_from_angles`, `_resultants_and_gradient`
and `_band_element_tangent` (sim_core/_kernels.py): do not edit by hand (tests/sim_core/test_beam_element.py
checks that this file is what the generator writes, and that its band and gradient equal those
kernels' bit for bit).
"""
from __future__ import annotations

from numba import njit

from sim_core._kernels import _strain_angles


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
