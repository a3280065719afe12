"""Pieces shared by the boundary-value solvers: the failure exception, quadrature, batching."""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

__all__ = ["effort_quadrature", "batch_jacobian", "constant_jacobian_rows", "check_tf",
           "jit_compiled", "jit_functions", "jit_available", "shared_library", "is_cached",
           "jit_cache_directory", "KERNEL_OPTIMIZATION", "CLOCKED_OPTIMIZATION", "JIT_ENV",
           "JIT_CACHE_ENV", "JIT_BUILD_SECONDS", "JIT_SOURCE",
           "BatchEvaluator", "model_dynamics", "model_terms"]

#: Set this environment variable to "0" to evaluate the CasADi functions in CasADi's
#: virtual machine instead of compiling them.
JIT_ENV = "DIP_SWINGUP_JIT"
#: The folder of compiled functions kept between processes (default
#: ``$XDG_CACHE_HOME/dip-swingup`` or ``~/.cache/dip-swingup``).
JIT_CACHE_ENV = "DIP_SWINGUP_CACHE"
#: Wall time (s) spent compiling or loading each function in this process, by name.
JIT_BUILD_SECONDS: dict = {}
#: How each function was obtained in this process: "compiled" or "cached" (loaded).
JIT_SOURCE: dict = {}
#: gcc's optimisation level for the solvers' functions: straight-line arithmetic, as fast at
#: -O1 as at -O2 (a new pendulum's solve, warm: 8.2-8.3 s and 8.1-9.8 s) and compiled in 0.75
#: of the time. Without -ffast-math and FMA both give the same bits.
KERNEL_OPTIMIZATION = "-O1"
#: The level of the functions a re-plan evaluates against its lead (its NLP, the lumped
#: model, the identification's regressor), compiled once per controller build.
CLOCKED_OPTIMIZATION = "-O2"
_COMPILER_FLAGS = ("-shared", "-fPIC")
_TMP_DIR = []


def _temporary_directory() -> str:
    if not _TMP_DIR:
        path = tempfile.mkdtemp(prefix="dip_swingup_jit_")
        atexit.register(shutil.rmtree, path, True)
        _TMP_DIR.append(path)
    return _TMP_DIR[0]


def jit_cache_directory() -> str:
    """Where compiled functions are kept between processes (see ``JIT_CACHE_ENV``)."""
    if os.environ.get(JIT_CACHE_ENV):
        return os.environ[JIT_CACHE_ENV]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "dip-swingup")


def _shared_library(fn: ca.Function, optimization: str | None = None) -> tuple:
    """Path of ``fn`` compiled to a shared library, and whether it was already there
    (:func:`shared_library` of its generated C code)."""
    gen = ca.CodeGenerator(fn.name() + ".c", {"with_header": False})
    gen.add(fn)
    return shared_library(fn.name(), gen.dump(), optimization=optimization)


def _flags(optimization: str | None) -> tuple:
    return (optimization or KERNEL_OPTIMIZATION, *_COMPILER_FLAGS)


def _library_name(stem: str, text: str, optimization: str | None = None) -> str:
    """The cached library's file name (no suffix): ``stem`` and a hash of ``text``, CasADi's
    version and the compiler flags."""
    key = hashlib.sha256("\n".join([text, ca.__version__, *_flags(optimization)]).encode())
    return f"{stem}_{key.hexdigest()[:20]}"


def is_cached(stem: str, key: str) -> bool:
    """Whether :func:`shared_library` (``stem``, a code or ``key`` string, the default
    optimisation) would load a library compiled earlier rather than compile one."""
    return os.path.exists(os.path.join(jit_cache_directory(), _library_name(stem, key) + ".so"))


@contextlib.contextmanager
def _exclusive(path: str):
    """An exclusive lock on ``path`` between processes (a no-op where ``fcntl`` is missing), so
    that processes needing the same library at once compile it once: the others wait, then
    load it."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def shared_library(stem: str, code, key: str | None = None,
                   optimization: str | None = None) -> tuple:
    """Path of C ``code`` compiled to a shared library, and whether it was already there.

    The file name is ``stem`` and a hash of the code, CasADi's version and the
    compiler flags, so a changed model or CasADi compiles anew and a stale file is
    never loaded. Written to a temporary name and renamed, so concurrent processes
    never load a half-written file, and compiled under a lock, so that they compile it
    once. If the cache folder cannot be written, the library goes to a folder removed
    at exit.

    With ``key`` (a string that determines the code), the name hashes the key
    instead, and ``code`` may be a callable returning the code, called only if
    the library has to be compiled. ``optimization`` is gcc's ``-O`` flag (default
    :data:`KERNEL_OPTIMIZATION`).

    Raises
    ------
    OSError
        If no folder can be written; ``subprocess.CalledProcessError`` if gcc fails.
    """
    name = _library_name(stem, code if key is None else key, optimization)
    for folder in (jit_cache_directory(), None):
        try:
            folder = folder if folder is not None else _temporary_directory()
            target = os.path.join(folder, name + ".so")
            if os.path.exists(target):
                return target, True
            locks = os.path.join(folder, ".locks")
            os.makedirs(locks, exist_ok=True)
            with _exclusive(os.path.join(locks, name)):
                if os.path.exists(target):  # another process compiled it meanwhile
                    return target, True
                _compile(folder, name, code() if callable(code) else code, target,
                         _flags(optimization))
            return target, False
        except OSError:
            continue
    raise OSError("no writable folder for the compiled functions")


def _compile(folder: str, name: str, code: str, target: str, flags: tuple):
    """gcc ``code`` to the shared library ``target``, through a temporary name."""
    fd, c_path = tempfile.mkstemp(suffix=".c", prefix=name + "_", dir=folder)
    with os.fdopen(fd, "w") as fh:
        fh.write(code)
    so_tmp = c_path[:-2] + ".so"
    try:
        subprocess.run(["gcc", *flags, c_path, "-o", so_tmp, "-lm"],
                       check=True, capture_output=True)
        os.replace(so_tmp, target)
    finally:
        for leftover in (c_path, so_tmp):
            if os.path.exists(leftover):
                os.remove(leftover)


def jit_available() -> bool:
    """Whether functions are compiled: a ``gcc`` on the path and ``DIP_SWINGUP_JIT`` not "0"."""
    return os.environ.get(JIT_ENV, "1") != "0" and shutil.which("gcc") is not None


def jit_compiled(fn: ca.Function, optimization: str | None = None) -> ca.Function:
    """``fn`` compiled to machine code, or ``fn`` itself if that is not possible.

    The solvers evaluate their right-hand sides and Jacobians on hundreds of
    points per call, 3-4 times faster compiled than in CasADi's SX virtual
    machine. Compiling needs a C compiler (``gcc``) and takes a few tenths of a
    second per function; the shared library is kept in
    :func:`jit_cache_directory`, so later processes only load it (a few
    milliseconds). The time is recorded in ``JIT_BUILD_SECONDS``, how it was
    obtained in ``JIT_SOURCE``. Without a compiler, with ``DIP_SWINGUP_JIT=0``,
    or if compilation fails for any reason, the uncompiled function is
    returned: same results, slower. ``optimization``: gcc's ``-O`` flag (default
    :data:`KERNEL_OPTIMIZATION`).
    """
    if not jit_available():
        return fn
    t0 = time.perf_counter()
    try:
        path, cached = _shared_library(fn, optimization)
        compiled = ca.external(fn.name(), path)
        compiled(*[np.zeros(fn.sparsity_in(i).shape) for i in range(fn.n_in())])
    except Exception:  # noqa: BLE001 - any failure means: use the VM version
        return fn
    JIT_BUILD_SECONDS[fn.name()] = time.perf_counter() - t0
    JIT_SOURCE[fn.name()] = "cached" if cached else "compiled"
    return compiled


def _compile_workers() -> int:
    """How many gcc processes :func:`jit_functions` runs at once: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def jit_functions(names: dict, key: str, build) -> dict:
    """The CasADi functions ``build()`` returns, compiled, loaded without building them
    when an earlier process compiled them.

    Those not compiled yet are generated one after another and compiled side by side, one
    gcc per core: the collocation solver's largest functions take seconds each to
    compile, once per installation.

    Parameters
    ----------
    names : dict
        {label: function name}: the functions ``build()`` returns, by label.
    key : str
        Determines the functions completely (the data they are built from and the source
        of the code that builds them): a cached library of the same name and key is
        loaded as it is.
    build : callable
        Returns {label: casadi.Function}, each named as in ``names``. Called only if one
        is not in the cache, or without a compiler (then its functions are returned as
        they are, as :func:`jit_compiled` does).

    Returns
    -------
    dict
        {label: casadi.Function}.
    """
    if not jit_available():
        return build()
    keys = {label: f"{key}\n{name}" for label, name in names.items()}
    built = {}
    generating = threading.RLock()  # build() and CasADi's code generation: one at a time

    def functions():
        with generating:
            if not built:
                built.update(build())
            return built

    def code(label):
        with generating:
            gen = ca.CodeGenerator(names[label] + ".c", {"with_header": False})
            gen.add(functions()[label])
            return gen.dump()

    # The code of those to compile, generated here, so that the threads below only run gcc.
    codes = {}
    for label in names:
        if not is_cached(names[label], keys[label]):
            try:
                codes[label] = code(label)
            except Exception:  # noqa: BLE001 - library() tries again and falls back to the VM
                pass

    def library(label):
        t0 = time.perf_counter()
        try:
            return (*shared_library(names[label], codes.get(label) or (lambda: code(label)),
                                    key=keys[label]), t0)
        except Exception:  # noqa: BLE001 - any failure means: use the VM version
            return None

    workers = min(len(codes), _compile_workers())
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            libraries = dict(zip(names, pool.map(library, names)))
    else:
        libraries = {label: library(label) for label in names}
    out = {}
    for label, name in names.items():
        try:
            path, cached, t0 = libraries[label]
            fn = ca.external(name, path)
            fn(*[np.zeros(fn.sparsity_in(i).shape) for i in range(fn.n_in())])
        except Exception:  # noqa: BLE001 - any failure means: use the VM version
            out[label] = functions()[label]
            continue
        JIT_BUILD_SECONDS[name] = time.perf_counter() - t0
        JIT_SOURCE[name] = "cached" if cached else "compiled"
        out[label] = fn
    return out


# 6-point Gauss-Legendre on [0, 1]: exact for polynomials of degree 11, so the
# quadrature error of J on a cubic-spline solution is far below the solver's.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(6)
_GL_NODES = 0.5 * (_GL_NODES + 1.0)
_GL_WEIGHTS = 0.5 * _GL_WEIGHTS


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


def constant_jacobian_rows(rhs, y, others=()) -> dict:
    """The rows of a symbolic right-hand side whose Jacobian is constant.

    Parameters
    ----------
    rhs : casadi.SX, shape (n, 1)
        F(y, ...).
    y : casadi.SX, shape (n, 1)
        The state F is differentiated by.
    others : sequence of casadi.SX
        Further arguments (time-dependent inputs, parameters) rows must not depend on.

    Returns
    -------
    dict
        {a: dF_a/dy (n,)} for every row a with dF_a/dy independent of y and of
        ``others``, and F_a independent of ``others`` (``linear_rows`` of
        :class:`controllers.optimal._collocation.GaussCollocation`).
    """
    jac = ca.jacobian(rhs, y)
    out = {}
    for a in range(rhs.shape[0]):
        row = jac[a, :]
        if ca.depends_on(row, y) or any(ca.depends_on(rhs[a], v) for v in others):
            continue
        out[a] = np.array(ca.evalf(row), dtype=float).ravel()
    return out


def batch_jacobian(stacked, n_rows: int, n_cols: int):
    """Reorder a CasADi Jacobian evaluated over m columns into shape (n_rows, n_cols, m).

    CasADi evaluates a function on horizontally stacked inputs column by column
    and stacks the (n_rows, n_cols) outputs side by side, shape
    (n_rows, m n_cols); solve_bvp wants the node index last.
    """
    out = np.asarray(stacked)
    m = out.shape[1] // n_cols
    return out.reshape(n_rows, m, n_cols).transpose(0, 2, 1)


def model_terms(params, q, qd):
    """D(q), b(q, q'), h(q) of a pendulum as its solvers' compiled functions take them.

    A shipped pendulum's (:func:`dip_env.model.is_shipped`) have its parameters folded in:
    fewer operations per evaluation, compiled once like every shipped pendulum's. Any other
    pendulum's take its lumped parameters theta (:func:`dip_env.model.lumped_parameters`)
    as a last input, so its functions are the same for every pendulum of N links and g:
    compiled once, and a new pendulum compiles nothing (a first ``solve`` on it saves the
    several seconds its compilation took).

    Parameters
    ----------
    params : PendulumParams
    q, qd : casadi.SX, shape (N+1, 1)
        Generalised coordinates [x, th_1..th_N] (m, rad) and their rates.

    Returns
    -------
    D, b, h : casadi.SX
        As :func:`dip_env.model.symbolic_terms`.
    constants : list of casadi.SX
        ``[]``, or ``[theta]``: the inputs every function built from them takes last.
    values : tuple of ndarray
        Their values, for :class:`BatchEvaluator`'s ``fixed``.
    """
    from dip_env.model import (is_shipped, lumped_parameter_names, lumped_parameters,
                               lumped_terms, symbolic_terms)

    if is_shipped(params):
        return (*symbolic_terms(params, q, qd), [], ())
    n = params.n_links
    theta = ca.SX.sym("theta", len(lumped_parameter_names(n)))
    return (*lumped_terms(theta, q, qd, float(params.gravity), n), [theta],
            (lumped_parameters(params),))


def model_dynamics(params, x, u):
    """x' = f(x, u) of a pendulum as its solvers' compiled functions take it (see
    :func:`model_terms`): ``(f, constants, values)``, f of shape (2(N+1), 1) for x of that
    shape and a scalar u (casadi.SX)."""
    from dip_env.model import accelerations_from_terms

    nq = params.n_links + 1
    D, b, h, constants, values = model_terms(params, x[:nq], x[nq:])
    return ca.vertcat(x[nq:], accelerations_from_terms(D, b, h, u)), constants, values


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
    fixed : sequence of array_like, optional
        Values of ``fn``'s last ``len(fixed)`` inputs, the same for every column (e.g. a
        model's parameters); the call then takes only the others.
    """

    _MAX_SIZES = 64

    def __init__(self, fn: ca.Function, fixed=()):
        self.fn = fn
        self._fixed = [np.ascontiguousarray(np.asarray(v, dtype=float).ravel()) for v in fixed]
        n_var = fn.n_in() - len(self._fixed)
        if n_var < 0 or any(v.size != fn.numel_in(n_var + i) for i, v in enumerate(self._fixed)):
            raise ValueError(f"fixed inputs of {fn.name()} do not match its last inputs")
        self._rows_in = [fn.size1_in(i) for i in range(n_var)]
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
            n_var = len(self._rows_in)
            shared = list(range(n_var, n_var + len(self._fixed)))
            entry = self._buffers[m] = self.fn.map(f"{self.fn.name()}_map{m}", "serial", m,
                                                   shared, []).buffer()
        return entry

    def __call__(self, *args):
        arrays = [np.asarray(a, dtype=float) for a in args]
        m = arrays[0].shape[1] if arrays and arrays[0].ndim == 2 else None
        if (not self._ok or m is None or len(arrays) != len(self._rows_in)
                or any(a.ndim != 2 or a.shape != (r, m) for a, r in zip(arrays, self._rows_in))):
            out = self.fn(*args, *self._fixed)
            return out
        fb, evaluate = self._buffer(m)
        # Column-major data of an (r, m) array is the row-major data of its transpose.
        inputs = [np.ascontiguousarray(a.T).ravel() for a in arrays] + self._fixed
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
