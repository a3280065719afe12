"""Pieces shared by the boundary-value solvers: the failure exception, quadrature, batching."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import time

import casadi as ca
import numpy as np

__all__ = ["SolverDidNotConverge", "effort_quadrature", "batch_jacobian", "check_tf",
           "jit_compiled", "JIT_ENV", "JIT_BUILD_SECONDS", "BatchEvaluator"]

#: Set this environment variable to "0" to evaluate the CasADi functions in CasADi's
#: virtual machine instead of compiling them.
JIT_ENV = "DIP_SWINGUP_JIT"
#: Wall time (s) spent compiling each JIT function in this process, by name.
JIT_BUILD_SECONDS: dict = {}
_JIT_DIR = []


def _jit_directory() -> str:
    if not _JIT_DIR:
        path = tempfile.mkdtemp(prefix="dip_swingup_jit_")
        atexit.register(shutil.rmtree, path, True)
        _JIT_DIR.append(path)
    return _JIT_DIR[0]


def jit_compiled(fn: ca.Function) -> ca.Function:
    """``fn`` compiled to machine code by CasADi's JIT, or ``fn`` itself if that is not possible.

    The solvers evaluate their right-hand sides and Jacobians on hundreds of
    points per call, 3-4 times faster compiled than in CasADi's SX virtual
    machine. Compiling needs a C compiler (``gcc``) and takes a few tenths of
    a second per function, once per process (the callers cache the result;
    the time is recorded in ``JIT_BUILD_SECONDS``). Without a compiler, with
    ``DIP_SWINGUP_JIT=0``, or if compilation fails for any reason, the
    uncompiled function is returned: same results, slower.
    """
    if os.environ.get(JIT_ENV, "1") == "0" or shutil.which("gcc") is None:
        return fn
    t0 = time.perf_counter()
    try:
        inputs = fn.sx_in()
        compiled = ca.Function(fn.name() + "_jit", inputs, fn.call(inputs),
                               fn.name_in(), fn.name_out(),
                               {"jit": True, "compiler": "shell", "jit_name": fn.name() + "_jit",
                                # The process's temporary directory is removed at exit
                                # (CasADi's own clean-up would run after that and warn).
                                "jit_cleanup": False,
                                "jit_options": {"flags": ["-O2"], "compiler": "gcc",
                                                "directory": _jit_directory(),
                                                "cleanup": False}})
        compiled(*[np.zeros(x.shape) for x in inputs])
    except Exception:  # noqa: BLE001 - any failure means: use the VM version
        return fn
    JIT_BUILD_SECONDS[fn.name()] = time.perf_counter() - t0
    return compiled

# 6-point Gauss-Legendre on [0, 1]: exact for polynomials of degree 11, so the
# quadrature error of J on a cubic-spline solution is far below the solver's.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(6)
_GL_NODES = 0.5 * (_GL_NODES + 1.0)
_GL_WEIGHTS = 0.5 * _GL_WEIGHTS


class SolverDidNotConverge(RuntimeError):
    """A swing-up solver failed; the attributes say how far it got.

    Attributes
    ----------
    tf : float
        Swing-up time (s) of the failed problem.
    max_residual : float
        Largest residual reached (the solver's own measure; NaN if unknown).
    mesh_size : int
        Number of mesh nodes at the end.
    solver_message : str
        The underlying solver's message.
    method : str
        Which solver failed.
    """

    def __init__(self, method: str, tf: float, max_residual: float, mesh_size: int,
                 solver_message: str):
        self.method = method
        self.tf = float(tf)
        self.max_residual = float(max_residual)
        self.mesh_size = int(mesh_size)
        self.solver_message = str(solver_message)
        super().__init__(f"{method} solver did not converge for tf={self.tf:g} s: "
                         f"{self.solver_message} (max residual {self.max_residual:.3g}, "
                         f"{self.mesh_size} mesh nodes)")


def check_tf(tf) -> float:
    """Validate a swing-up time (s): a positive finite number."""
    try:
        value = float(tf)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"tf must be a number, got {tf!r}") from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"tf must be positive and finite, got {tf!r}")
    return value


def effort_quadrature(mesh, control_at) -> float:
    """J = int 0.5 u^2 dt by 6-point Gauss-Legendre on every interval of ``mesh``.

    Parameters
    ----------
    mesh : ndarray, shape (m,)
        Increasing times (s); the integrand is smooth inside each interval.
    control_at : callable
        Vectorised u(t) (N) for t of shape (k,).
    """
    mesh = np.asarray(mesh, float)
    h = np.diff(mesh)
    tq = (mesh[:-1, None] + h[:, None] * _GL_NODES[None, :]).ravel()
    u = np.asarray(control_at(tq), float).reshape(h.size, _GL_NODES.size)
    return float(np.sum(h * (0.5 * u ** 2 @ _GL_WEIGHTS)))


def batch_jacobian(stacked, n_rows: int, n_cols: int):
    """Reorder a CasADi Jacobian evaluated over m columns into shape (n_rows, n_cols, m).

    CasADi evaluates a function on horizontally stacked inputs column by column
    and stacks the (n_rows, n_cols) outputs side by side, shape
    (n_rows, m n_cols); solve_bvp wants the node index last.
    """
    out = np.asarray(stacked)
    m = out.shape[1] // n_cols
    return out.reshape(n_rows, m, n_cols).transpose(0, 2, 1)


class BatchEvaluator:
    """Evaluate a CasADi function on m columns at once, straight into numpy arrays.

    Calling a CasADi function on numpy arrays converts them to and from DM
    element by element, which costs 5-10 times more than the evaluation
    itself for the solvers' few hundred points. This wraps ``fn`` mapped over
    m columns (``fn.map(m)``, built once per m and cached) with a
    ``FunctionBuffer`` bound to contiguous numpy buffers. The result is what
    ``np.asarray(fn(*args))`` gives: output i of shape (rows_i, m cols_i).

    Every argument must be a 2-D array with the function's input rows and the
    same number m of columns (other calls are passed to ``fn`` unchanged).
    Not thread-safe (one buffer per m); processes are fine.

    Parameters
    ----------
    fn : casadi.Function
        Dense inputs; any output sparsity.
    """

    _MAX_SIZES = 64

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._rows_in = [fn.size1_in(i) for i in range(fn.n_in())]
        self._ok = all(fn.sparsity_in(i).is_dense() and fn.size2_in(i) == 1
                       for i in range(fn.n_in()))
        self._out = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            rows, cols = (np.array(a, dtype=int) for a in sp.get_triplet())
            self._out.append((sp.size1(), sp.size2(), sp.nnz(), sp.is_dense(), rows, cols))
        self._buffers = {}

    def name(self):
        return self.fn.name()

    def _buffer(self, m):
        entry = self._buffers.get(m)
        if entry is None:
            if len(self._buffers) >= self._MAX_SIZES:
                self._buffers.clear()
            entry = self._buffers[m] = self.fn.map(m).buffer()
        return entry

    def __call__(self, *args):
        arrays = [np.asarray(a, dtype=float) for a in args]
        m = arrays[0].shape[1] if arrays and arrays[0].ndim == 2 else None
        if (not self._ok or m is None or len(arrays) != len(self._rows_in)
                or any(a.ndim != 2 or a.shape != (r, m) for a, r in zip(arrays, self._rows_in))):
            out = self.fn(*args)
            return out
        fb, evaluate = self._buffer(m)
        # Column-major data of an (r, m) array is the row-major data of its transpose.
        inputs = [np.ascontiguousarray(a.T).ravel() for a in arrays]
        for i, a in enumerate(inputs):
            fb.set_arg(i, memoryview(a))
        results = []
        for i, (_, _, nnz, _, _, _) in enumerate(self._out):
            results.append(np.empty(nnz * m))
            fb.set_res(i, memoryview(results[i]))
        evaluate()
        if fb.ret() != 0:
            raise RuntimeError(f"evaluation of {self.fn.name()} failed (code {fb.ret()})")
        outs = []
        for res, (n_rows, n_cols, nnz, dense, rows, cols) in zip(results, self._out):
            nz = res.reshape(m, nnz)
            if dense:
                # nonzeros of one evaluation: column-major (n_rows, n_cols)
                block = nz.reshape(m, n_cols, n_rows)
            else:
                block = np.zeros((m, n_cols, n_rows))
                block[:, cols, rows] = nz
            outs.append(block.transpose(2, 0, 1).reshape(n_rows, m * n_cols))
        return outs[0] if len(outs) == 1 else tuple(outs)
