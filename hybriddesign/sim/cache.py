"""Compiled CasADi kernels cached on disk, so that a kernel is compiled once per machine.

A kernel is keyed by the SHA-256 of its serialised expression, the C compiler (its
path and ``--version`` line), the flags and the CasADi version: a change of any of
them is a different file, never a stale hit. Each shared library has a sidecar
``.json`` with its own SHA-256; a library whose digest does not match, or that
CasADi cannot load, is corrupt and rebuilt. Writes go to a temporary name in the
cache directory and are moved into place (atomic on one file system), so parallel
runs (sweep workers) never see a half-written file.

The directory is ``$HYBRIDDESIGN_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/hybriddesign``
(default ``~/.cache/hybriddesign``); the compiler is ``$CC`` (default ``cc``).

:func:`choose_flags` decides whether a kernel is worth compiling at all, and at which
optimisation level, from its size, its horizon and what the cache already holds.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

FLAGS = ("-O1",)  # for jit=True; simulate chooses between -O0 and -O1 itself
ENV = "HYBRIDDESIGN_CACHE_DIR"


def directory() -> Path:
    """The cache directory (not created here)."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hybriddesign"


@functools.lru_cache(maxsize=None)
def compiler(name: str | None = None) -> tuple[str, str]:
    """``(path, version line)`` of the C compiler; raises ``RuntimeError`` if there is none."""
    name = name or os.environ.get("CC", "cc")
    path = shutil.which(name)
    if path is None:
        raise RuntimeError(f"no C compiler: {name!r} is not on PATH (set CC)")
    version = subprocess.run([path, "--version"], capture_output=True, text=True, check=False).stdout
    return path, (version.splitlines() or [""])[0]


def key(fn: ca.Function, flags: tuple[str, ...] = FLAGS, expression: str | None = None) -> str:
    """The cache key of ``fn`` compiled with ``flags``; ``expression`` is ``fn.serialize()`` if at hand."""
    text = "\n".join([expression or fn.serialize(), *compiler(), *flags, ca.__version__])
    return hashlib.sha256(text.encode()).hexdigest()


def _paths(fn: ca.Function, flags: tuple[str, ...], expression: str | None) -> tuple[Path, Path]:
    library = directory() / f"{fn.name()}-{key(fn, flags, expression)[:40]}.so"
    return library, library.with_suffix(".json")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _valid(library: Path, sidecar: Path) -> bool:
    try:
        return library.is_file() and json.loads(sidecar.read_text())["sha256"] == _digest(library)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def cached(fn: ca.Function, flags: tuple[str, ...] = FLAGS, expression: str | None = None) -> bool:
    """Whether a valid compiled ``fn`` is in the cache (``expression``: as for :func:`key`)."""
    return _valid(*_paths(fn, flags, expression))


def compiled(fn: ca.Function, flags: tuple[str, ...] = FLAGS,
             expression: str | None = None) -> tuple[ca.Function, bool]:
    """``fn`` as a compiled library, from the cache or built into it; and whether it was a hit.

    ``expression``: as for :func:`key`. Raises ``RuntimeError`` when there is no
    compiler or compilation fails.
    """
    library, sidecar = _paths(fn, flags, expression)
    if _valid(library, sidecar):
        try:
            return ca.external(fn.name(), str(library)), True
        except RuntimeError:
            pass  # corrupt despite its digest (e.g. a foreign architecture): rebuild
    _build(fn, flags, library, sidecar)
    return ca.external(fn.name(), str(library)), False


def _build(fn: ca.Function, flags: tuple[str, ...], library: Path, sidecar: Path) -> None:
    """Generate C, compile it into a temporary file in the cache and move it into place."""
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent, prefix=".build-") as tmp:
        generator = ca.CodeGenerator(f"{fn.name()}.c")
        generator.add(fn)
        source = generator.generate(str(Path(tmp)) + os.sep)
        target = Path(tmp) / library.name
        done = subprocess.run([compiler()[0], *flags, "-shared", "-fPIC", source, "-o", str(target), "-lm"],
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"compiling {fn.name()} failed: {done.stderr.strip()[-400:]}")
        note = Path(tmp) / sidecar.name
        note.write_text(json.dumps({"sha256": _digest(target), "function": fn.name(),
                                    "compiler": list(compiler()), "flags": list(flags), "casadi": ca.__version__}))
        os.replace(target, library)
        os.replace(note, sidecar)


# CPU seconds per instruction (compile) and per instruction and step (run), measured on the
# closed loops of benchmarks/simulation.py (16 k and 37 k instructions; 2-core x86-64, gcc 12).
# -O2 runs no faster than -O1 there and compiles half as long again, so it is not offered.
BUILDS = {("-O0",): (4e-5, 1.9e-9), ("-O1",): (1.6e-4, 6e-10)}  # flags -> (compile, run)
VM_S_PER_OP = 5e-9  # the CasADi virtual machine, per instruction and step


def choose_flags(fn: ca.Function, n_steps: int, expression: str) -> tuple[str, ...] | None:
    """The compiler flags of the fastest way to run ``n_steps`` of ``fn``, or None for the virtual machine.

    Each build costs its run time plus, unless the kernel cache holds it, its compile
    time (:data:`BUILDS`): a short horizon runs in the virtual machine or at ``-O0``, a
    long one compiles at ``-O1``, and a cached kernel is used when that is cheapest.
    A build's compile time is reduced by the run time it would have saved on the earlier
    runs of the same kernel in this process (ski rental): the points of a sweep, which
    share one kernel (parameters and controller gains are its inputs), run in the
    virtual machine until it has cost as much as compiling, then compile once.
    ``expression`` is ``fn.serialize()``.
    """
    ops = fn.n_instructions()
    run = {None: n_steps * ops * VM_S_PER_OP, **{f: n_steps * ops * r for f, (_, r) in BUILDS.items()}}
    saved = SAVED.setdefault(hashlib.sha256(expression.encode()).hexdigest(), {})
    cost = dict(run)
    try:
        for flags, (compile_s, _) in BUILDS.items():
            if not cached(fn, flags, expression):
                cost[flags] += max(0.0, ops * compile_s - saved.get(flags, 0.0))
    except RuntimeError:  # no compiler
        return None
    choice = min(cost, key=cost.__getitem__)
    for flags in BUILDS:
        saved[flags] = saved.get(flags, 0.0) + max(0.0, run[choice] - run[flags])
    return choice


# expression digest -> {flags: run seconds that build would have saved so far}; a fresh process starts empty
SAVED: dict[str, dict] = {}
