"""``sim_core`` as it was at another git revision, importable next to the working tree's.

For paired A/B runs of two versions of the compiled kernels in one process (`physics_ab.py
--base REV`): between processes the machine's speed drifts by tens of per cent (and its two vCPUs
differ), so the only fair comparison of two kernel versions steps both in the same process,
alternately. The revision's ``sim_core`` (and the ``meshes`` it reads) are exported with
``git archive`` into ``~/.cache/cathlab/revisions/<sha>/`` and the package renamed
``sim_core_<sha12>`` (every ``sim_core`` name in its sources rewritten), so that its modules, its
numba kernels and their on-disk cache are its own. Its first use compiles its kernels (minutes).
"""
from __future__ import annotations

import importlib
import io
import re
import subprocess
import sys
import tarfile
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "cathlab" / "revisions"


def _git(*args: str) -> bytes:
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True).stdout
    except FileNotFoundError:
        raise SystemExit("--base needs git on PATH") from None
    except subprocess.CalledProcessError as e:
        raise SystemExit(f"git {' '.join(args)}: {e.stderr.decode(errors='replace').strip()}") from None


def export(rev: str, cache: Path = CACHE, say=lambda msg: print(msg, file=sys.stderr)) -> tuple[Path, str]:
    """Export revision ``rev``'s ``sim_core`` (renamed) and ``meshes`` under ``cache``/<sha>; returns
    (that directory, the package's name). SystemExit with git's message when ``rev`` is not a
    revision of this repository."""
    sha = _git("rev-parse", "--verify", f"{rev}^{{commit}}").decode().strip()
    name = f"sim_core_{sha[:12]}"
    home = cache / sha
    pkg = home / name
    if not (pkg / "__init__.py").exists():
        say(f"exporting sim_core at {sha[:12]} to {home}")
        tar = _git("archive", "--format=tar", sha, "sim_core", "meshes")
        home.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(tar)) as t:
            t.extractall(home, filter="data")
        word = re.compile(r"\bsim_core\b")
        for path in (home / "sim_core").rglob("*.py"):
            path.write_text(word.sub(name, path.read_text(encoding="utf-8")), encoding="utf-8")
        (home / "sim_core").rename(pkg)
    return home, name


def package_at(rev: str, say=lambda msg: print(msg, file=sys.stderr)) -> ModuleType:
    """The ``sim_core`` package of revision ``rev`` (any name git resolves), imported under its
    own name, its kernels loaded (compiled on first use)."""
    home, name = export(rev, say=say)
    if str(home) not in sys.path:
        sys.path.append(str(home))  # last: its `meshes` must not shadow the working tree's
    say(f"loading {name}'s kernels (compiled on first use: a few minutes)")
    module = importlib.import_module(name)
    module.load_kernels()
    return module
