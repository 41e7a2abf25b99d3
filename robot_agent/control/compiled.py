"""CasADi functions compiled to C once, cached across runs, and called without conversions.

:func:`native` turns a CasADi function into a callable that takes and returns numpy arrays:

* the function is written out with CasADi's code generator (a ``mapaccum`` becomes a loop, so
  the C file stays small), compiled with the system C compiler (``cc``/``gcc``; -O1 compiles
  in half the time of -O2 for solves 4 % slower) into a
  shared library cached under ``$OMNIFORMATION_CACHE/casadi`` (default
  ``~/.cache/omniformation/casadi``) and keyed by the SHA-256 of the generated source, so a
  second start loads it in milliseconds and a change of the model compiles a new one;
* it is called through ``ctypes`` on preallocated numpy buffers, using the generated code's
  standard entry points (``NAME``, ``NAME_work``). Converting CasADi matrices to numpy costs
  about 65 ns per number, which for a 20-step horizon was more than the whole solve.

Without a compiler, when compiling fails, or with ``OMNIFORMATION_NO_CODEGEN`` set, CasADi's
own evaluation is used behind the same interface (several times slower) and a warning says so.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi
import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def cache_dir() -> Path:
    """The compiled code's folder: ``casadi`` in the cache root (``$OMNIFORMATION_CACHE``, else
    ``~/.cache/omniformation``), beside the drives' parsed dictionaries (drivers.object_dictionary)."""
    root = os.environ.get("OMNIFORMATION_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "omniformation") / "casadi"


def _compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return name
    return None


class _Evaluated:
    """CasADi's own evaluation, returning numpy arrays (the fallback)."""

    def __init__(self, function: casadi.Function) -> None:
        self.function = function
        self.compiled = False

    def __call__(self, *args: NDArray) -> list[NDArray]:
        """Evaluate on arguments as :meth:`_Native.__call__` takes them (its shape or its size)."""
        shapes = [self.function.size_in(i) for i in range(len(args))]
        out = self.function(*(np.reshape(a, shape, order="F") for a, shape in zip(args, shapes, strict=True)))
        return [np.asarray(value) for value in (out if isinstance(out, tuple) else (out,))]


class _Native:
    """A compiled function called through ctypes on preallocated, column-major numpy buffers."""

    def __init__(self, function: casadi.Function, library: Path) -> None:
        self.function = function
        self.compiled = True
        name = function.name()
        self._library = ctypes.CDLL(str(library))
        self._entry = getattr(self._library, name)
        self._entry.restype = ctypes.c_int
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(self._library, f"{name}_work")(*(ctypes.byref(size) for size in sizes))
        n_arg, n_res, n_iw, n_w = (size.value for size in sizes)
        self._inputs = [np.zeros(function.sparsity_in(i).shape, order="F") for i in range(function.n_in())]
        self._flat_inputs = [buffer.reshape(-1, order="F") for buffer in self._inputs]  # views (column-major)
        self._outputs = [np.zeros(function.sparsity_out(i).shape, order="F") for i in range(function.n_out())]
        self._arg = (_DOUBLE_P * max(n_arg, 1))(*(a.ctypes.data_as(_DOUBLE_P) for a in self._inputs))
        self._res = (_DOUBLE_P * max(n_res, 1))(*(r.ctypes.data_as(_DOUBLE_P) for r in self._outputs))
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        self._iw_p = self._iw.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong))
        self._w_p = self._w.ctypes.data_as(_DOUBLE_P)

    def __call__(self, *args: NDArray) -> list[NDArray]:
        """Evaluate; the returned arrays are reused by the next call (copy what you keep).

        Each argument is an array of its input's shape, or of its size, read in column-major
        order (a vector for an n × 1 input, z for an n_u × N one); an array of the input's shape
        is copied as it is, a vector into the buffer's flat view (one copy each: the loop calls
        these once a cycle, where every numpy call counts)."""
        for buffer, flat, value in zip(self._inputs, self._flat_inputs, args, strict=True):
            shape = getattr(value, "shape", None)
            if shape == buffer.shape:
                buffer[...] = value
            elif shape is not None and len(shape) == 1 and shape[0] == flat.shape[0]:
                flat[...] = value
            else:
                buffer[...] = np.reshape(value, buffer.shape, order="F")
        if self._entry(self._arg, self._res, self._iw_p, self._w_p, 0) != 0:
            raise RuntimeError(f"{self.function.name()}: evaluation failed")
        return self._outputs


def native(function: casadi.Function):
    """``function`` compiled and callable on numpy arrays (or evaluated by CasADi as a fallback).

    Inputs and outputs must be dense; inputs are given as arrays of the declared shapes.
    """
    for i in range(function.n_out()):
        if not function.sparsity_out(i).is_dense():
            raise ValueError(f"{function.name()}: output {i} must be dense (use casadi.densify)")
    compiler = _compiler()
    if compiler is None or os.environ.get("OMNIFORMATION_NO_CODEGEN"):
        log.warning("no C compiler (or OMNIFORMATION_NO_CODEGEN set): %s runs uncompiled", function.name())
        return _Evaluated(function)
    name = function.name()
    with tempfile.TemporaryDirectory() as scratch:
        generator = casadi.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int"})
        generator.add(function)
        generator.generate(scratch + os.sep)
        source = Path(scratch) / f"{name}.c"
        digest = hashlib.sha256(source.read_bytes()).hexdigest()[:20]
        library = cache_dir() / f"{name}_{digest}.so"
        if not library.exists():
            library.parent.mkdir(parents=True, exist_ok=True)
            partial = library.with_suffix(f".{os.getpid()}.tmp")
            result = subprocess.run(
                [compiler, "-O1", "-fPIC", "-shared", str(source), "-o", str(partial), "-lm"],
                capture_output=True,
                text=True,
                timeout=300,
            )
            if result.returncode != 0:
                log.warning("compiling %s failed, running it uncompiled: %s", name, result.stderr.strip()[:300])
                partial.unlink(missing_ok=True)
                return _Evaluated(function)
            partial.replace(library)  # atomic: parallel processes never load half a file
    return _Native(function, library)
