"""`bench/profile_kernels.py`'s perf map: numba's cached kernels named at their addresses."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_SCENARIO = """
import json, sys
sys.path.insert(0, sys.argv[1])
import profile_kernels as P          # installs the loader's hook before any kernel loads
from sim_core import load_kernels
from sim_core import _kernels as K
load_kernels()
syms = P.kernel_symbols()
K.node_cholesky  # a kernel loaded from the cache: its address is in the map
addr = K.node_cholesky.overloads[K.node_cholesky.signatures[0]].library.get_pointer_to_function(
    K.node_cholesky.overloads[K.node_cholesky.signatures[0]].fndesc.llvm_func_name)
hit = [name for a, (name, size) in syms.items() if a <= addr < a + size]
print(json.dumps({"n": len(syms), "names": sorted({n for n, _ in syms.values()}), "hit": hit,
                  "sizes_positive": all(size > 0 for _, size in syms.values())}))
"""


def test_the_perf_map_names_the_cached_kernels_at_their_addresses() -> None:
    out = subprocess.run([sys.executable, "-c", _SCENARIO, str(ROOT / "bench")], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["n"] > 100 and got["sizes_positive"]
    assert got["hit"] == ["sim_core._kernels_node.node_cholesky"]
    assert "sim_core._kernels.assemble_beam" in got["names"]
    assert any(n.startswith("sim_core callees linked into ") for n in got["names"])
