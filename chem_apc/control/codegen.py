"""Compile CasADi functions with the system C compiler, once per process and cached on disk.

:func:`compiled` generates C for a function, builds a shared library with ``gcc -O2`` into
a user cache folder (``$CHEM_APC_CACHE``, else ``$XDG_CACHE_HOME/chem_apc``, else
``~/.cache/chem_apc``) under a name that hashes the function's serialised form and the
CasADi version, and loads it with ``casadi.external``. A second call in the same process, or
a later run with the same function, reuses the library without compiling. The library is
written to a temporary name and renamed, so concurrent processes never load half a file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from chem_apc.errors import SolverError

_LOADED: dict[str, ca.Function] = {}


def cache_dir() -> Path:
    """The folder that holds compiled libraries (created on first use)."""
    root = os.environ.get("CHEM_APC_CACHE")
    if root:
        return Path(root).expanduser() / "casadi"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "chem_apc" / "casadi"


def compiler_available() -> bool:
    return shutil.which(os.environ.get("CC", "gcc")) is not None


def compiled(fn: ca.Function, folder: Path | None = None) -> ca.Function:
    """``fn`` as a compiled ``casadi.external`` (same inputs and outputs).

    Raises:
        SolverError: if no C compiler is found or compiling fails (the message has gcc's
            output); the caller may keep the uncompiled ``fn``.
    """
    key = hashlib.sha256((ca.__version__ + fn.serialize()).encode()).hexdigest()[:20]
    name = f"{fn.name()}_{key}"
    folder = cache_dir() if folder is None else Path(folder)
    library = folder / f"{name}.so"
    if str(library) in _LOADED:
        return _LOADED[str(library)]
    if not library.exists():
        _build(fn, name, library)
    loaded = ca.external(fn.name(), str(library))
    _LOADED[str(library)] = loaded
    return loaded


def _build(fn: ca.Function, name: str, library: Path) -> None:
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise SolverError(f"no C compiler '{cc}' on PATH; install gcc or set compile: false")
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        out = Path(tmp) / f"{name}.so"
        run = subprocess.run(
            [cc, "-O2", "-fPIC", "-shared", str(Path(tmp) / f"{name}.c"), "-o", str(out), "-lm"],
            capture_output=True,
            text=True,
            check=False,
        )
        if run.returncode != 0:
            raise SolverError(f"compiling '{fn.name()}' failed: {run.stderr.strip()[:2000]}")
        os.replace(out, library)
