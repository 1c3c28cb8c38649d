"""CasADi's Hamiltonian compiled into one grid kernel: CasADi generates the C code of the
per-cell function (H, dH/dp, the minimiser) and a ten-line loop over the cells is appended, so
the grid evaluation pays no per-cell call overhead (CasADi's map of a JIT-compiled function
paid 0.7-1.4 us per cell through its external-function interface; the kernel pays ~tens of ns).
Compiled once per process with the system C compiler into a private temporary folder (removed
at exit); without a compiler :func:`grid_kernel` returns None and the caller falls back to
CasADi's own evaluation (same numbers, slower).
"""

from __future__ import annotations

import atexit
import ctypes
import functools
import os
import shutil
import subprocess
import tempfile

import casadi as ca
import numpy as np

# gnu89: CasADi's fmax/fmin are then plain comparisons (C99's fmax is a libm call per use);
# no semantic interposition: the exported helpers inline into the loop; no math errno: sqrt is
# one instruction. None of these changes a result (checked against a hand-written kernel).
COMPILE_FLAGS = ("-std=gnu89", "-O3", "-march=native", "-fno-semantic-interposition",
                 "-fno-math-errno", "-fPIC", "-shared")

_LOOP = r"""
/* appended by mfg.hamiltonian_kernel: evaluate the generated function on every cell */
void {name}_grid(long long cells, const double* p, const double* c, const double* f,
                 double vmax, double* out) {{
  double w[{sz_w} + 1];
  long long iw[{sz_iw} + 1];
  const double* arg[{sz_arg}];
  double* res[{sz_res}];
  long long i;
  for (i = 0; i < cells; ++i) {{
    arg[0] = p + 4 * i; arg[1] = c + i; arg[2] = f + i; arg[3] = &vmax;
    res[0] = out + {n_out} * i;
    casadi_f0(arg, res, iw, w, 0);  /* the generated function's body, inlined */
  }}
}}
"""


@functools.cache
def _build_dir() -> str:
    d = tempfile.mkdtemp(prefix="mfaoi-hamiltonian-")
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    return d


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on the PATH), or None."""
    for cand in (os.environ.get("CC"), "cc", "gcc"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    return None


class GridKernel:
    """out (N, n_out) = the CasADi function on each of N cells, in one compiled call."""

    def __init__(self, library: ctypes.CDLL, name: str, n_out: int):
        self._fn = getattr(library, f"{name}_grid")
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn.argtypes = [ctypes.c_longlong, dp, dp, dp, ctypes.c_double, dp]
        self._fn.restype = None
        self._library = library  # keeps the shared object loaded
        self.n_out = n_out

    def __call__(self, p: np.ndarray, c: np.ndarray, f: np.ndarray, v_max: float,
                 out: np.ndarray) -> None:
        """p (N*4,), c, f (N,), out (N*n_out,): contiguous float64 arrays (checked)."""
        cells = c.size
        for a, size in ((p, 4 * cells), (c, cells), (f, cells), (out, self.n_out * cells)):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != size:
                raise ValueError("grid kernel: arrays must be contiguous float64 of the grid")
        dp = ctypes.POINTER(ctypes.c_double)
        self._fn(cells, p.ctypes.data_as(dp), c.ctypes.data_as(dp), f.ctypes.data_as(dp),
                 float(v_max), out.ctypes.data_as(dp))


def compile_grid_kernel(fn: ca.Function) -> GridKernel | None:
    """Generate fn's C code, append the grid loop, compile it (-O3) and load it; None when no
    compiler is available or the compilation fails. fn: (p[4], c, f, v_max) -> out[n_out]."""
    cc = compiler()
    if cc is None:
        return None
    name = fn.name()
    folder = _build_dir()
    source = os.path.join(folder, f"{name}.c")
    cwd = os.getcwd()
    try:  # CasADi writes into the working directory: generate inside the private folder
        os.chdir(folder)
        fn.generate(f"{name}.c", {"with_header": False, "casadi_real": "double",
                                  "casadi_int": "long long"})
    finally:
        os.chdir(cwd)
    n_out = fn.size1_out(0)
    with open(source, "a") as fh:
        fh.write(_LOOP.format(name=name, sz_w=fn.sz_w(), sz_iw=fn.sz_iw(), sz_arg=fn.sz_arg(),
                              sz_res=fn.sz_res(), n_out=n_out))
    library = os.path.join(folder, f"lib{name}.so")
    done = subprocess.run([cc, *COMPILE_FLAGS, "-o", library, source], capture_output=True,
                          text=True)
    if done.returncode != 0:
        return None
    return GridKernel(ctypes.CDLL(library), name, n_out)
