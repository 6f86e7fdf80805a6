"""CasADi functions as compiled C, cached on disk by the hash of their generated code.

CasADi's virtual machine evaluates a small expression (the model's Jacobians: ~550
instructions) several times slower than the same function compiled with the system's C
compiler. :func:`compiled` generates the C code of a function, compiles it once
into a shared library under the cache directory (`$GROUNDSTATION_CACHE` or
`~/.cache/groundstation`, subfolder `casadi`) named by the code's SHA-256, and loads it with
`casadi.external`. Same code, same library: a changed model makes new code and a new library,
so a stale one is never loaded. Where no C compiler is found (`cc`, `gcc` or `clang` on PATH),
or it fails, the function is returned as it is, slower but identical in value.

:class:`Pointwise` evaluates such a function over many points through CasADi's zero-copy
buffers: converting CasADi's outputs to numpy costs more than the evaluation.

Only small functions pay off: whole NLPs make tens of megabytes of C that take minutes to
compile, for little gain (the figures: `docs/DECISIONS.md`, 2026-12-15, the sweep).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from functools import cache
from pathlib import Path

import casadi as ca
import numpy as np

COMPILE_FLAGS = ("-O2", "-shared", "-fPIC")


def cache_dir() -> Path:
    """Where compiled libraries are kept."""
    root = os.environ.get("GROUNDSTATION_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "groundstation"
    return base / "casadi"


@cache
def c_compiler() -> str | None:
    """The C compiler used, or None if there is none on PATH."""
    return next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)


def compiled(fn: ca.Function) -> ca.Function:
    """`fn` compiled to C and loaded (cached), or `fn` itself without a working compiler."""
    compiler = c_compiler()
    if compiler is None:
        return fn
    name = fn.name()
    with tempfile.TemporaryDirectory(prefix="gs-casadi-") as tmp:
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + os.sep)
        source = Path(tmp) / f"{name}.c"
        code = source.read_bytes()
        digest = hashlib.sha256(code + " ".join(COMPILE_FLAGS).encode()).hexdigest()[:24]
        library = cache_dir() / f"{name}-{digest}.so"
        if not library.exists() and not _compile(compiler, source, library):
            return fn
    return ca.external(name, str(library))


def _compile(compiler: str, source: Path, library: Path) -> bool:
    """Compile into `library` atomically (a concurrent process never loads half a file)."""
    library.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=library.parent, prefix=library.name, suffix=".tmp")
    os.close(fd)
    try:
        try:
            done = subprocess.run(
                [compiler, *COMPILE_FLAGS, "-o", tmp, str(source), "-lm"],
                capture_output=True,
                check=False,
                timeout=120,
            )
        except (OSError, subprocess.TimeoutExpired):
            return False
        if done.returncode != 0:
            return False
        os.replace(tmp, library)
        return True
    finally:
        Path(tmp).unlink(missing_ok=True)


class Pointwise:
    """`fn` evaluated point by point over arrays: inputs (N, ·), outputs (N, rows, cols).

    Each input of `fn` is one vector per point; every output is made dense. Points are
    evaluated in chunks of `chunk` by one compiled mapped function writing straight into numpy
    arrays (no conversion), the last chunk padded with copies of the last point. The buffers
    are shared, so a call holds a lock: models are shared between threads (`model_for`).
    """

    def __init__(self, fn: ca.Function, chunk: int = 128) -> None:
        sym_in = [ca.SX.sym(fn.name_in(i), fn.size1_in(i)) for i in range(fn.n_in())]
        outs = fn(*sym_in)
        outs = outs if isinstance(outs, list | tuple) else [outs]
        self._shapes = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        flat = ca.Function(f"{fn.name()}_dense", sym_in, [ca.densify(ca.vec(o)) for o in outs]).map(
            chunk
        )
        self.chunk = chunk
        self._fn = compiled(flat)
        self._args = [np.zeros((chunk, fn.size1_in(i))) for i in range(fn.n_in())]
        self._res = [np.zeros((chunk, r * c)) for r, c in self._shapes]
        buf, self._eval = self._fn.buffer()
        for i, a in enumerate(self._args):
            buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            buf.set_res(i, memoryview(r))
        self._buffer = buf  # keeps the bindings alive
        self._lock = threading.Lock()

    def __call__(self, *args: np.ndarray) -> tuple[np.ndarray, ...]:
        n = len(args[0])
        out = [np.empty((n, r * c)) for r, c in self._shapes]
        with self._lock:
            self._fill(args, out, n)
        # a dense CasADi matrix is stored column by column
        return tuple(
            o.reshape(n, c, r).transpose(0, 2, 1)
            for o, (r, c) in zip(out, self._shapes, strict=True)
        )

    def _fill(self, args: tuple[np.ndarray, ...], out: list[np.ndarray], n: int) -> None:
        for start in range(0, n, self.chunk):
            stop = min(start + self.chunk, n)
            for dst, src in zip(self._args, args, strict=True):
                dst[: stop - start] = src[start:stop]
                dst[stop - start :] = src[stop - 1]
            self._eval()
            for dst, res in zip(out, self._res, strict=True):
                dst[start:stop] = res[: stop - start]
