"""The solvers' just-in-time compilation: what it did in this process, and a compiled
evaluator for other packages' CasADi functions.

The indirect and inversion solvers compile their CasADi functions to machine code once per
process, or load them from the cache folder of an earlier process (see
``controllers.optimal._bvp.jit_compiled``). :func:`jit_builds` says which functions were
obtained how and in how long, for benchmarks that separate that one-off cost from the solve.
"""

from __future__ import annotations

from controllers.optimal._bvp import (CLOCKED_OPTIMIZATION, JIT_BUILD_SECONDS, JIT_SOURCE,
                                      BatchEvaluator, jit_cache_directory, jit_compiled)

__all__ = ["cache_directory", "compiled_evaluator", "compiled_function", "array_evaluator",
           "jit_builds"]


def compiled_evaluator(fn) -> BatchEvaluator:
    """``fn`` compiled to machine code as the solvers' functions are (cached between
    processes; CasADi's virtual machine without a compiler, to the same results), called on
    m columns at once straight into NumPy arrays. Compiled at gcc's -O2, as the functions a
    re-plan evaluates against its lead.

    Parameters
    ----------
    fn : casadi.Function
        Dense column inputs; its name keys the cached library, with a hash of its code.

    Returns
    -------
    BatchEvaluator
        Called with 2-D arrays of shape (rows of input i, m), it returns what
        ``np.asarray(fn.map(m)(...))`` gives: output i of shape (rows_i, m cols_i).
    """
    return BatchEvaluator(jit_compiled(fn, CLOCKED_OPTIMIZATION))


def compiled_function(fn) -> "casadi.Function":
    """``fn`` compiled to machine code as :func:`compiled_evaluator` compiles it, as a CasADi
    function (to build others on, e.g. its ``mapaccum``); ``fn`` itself without a compiler.

    Parameters
    ----------
    fn : casadi.Function
        Its name keys the cached library, with a hash of its code.

    Returns
    -------
    casadi.Function
    """
    return jit_compiled(fn, CLOCKED_OPTIMIZATION)


def array_evaluator(fn) -> BatchEvaluator:
    """``fn`` as it is (not compiled), called on m columns at once straight into NumPy
    arrays, as :func:`compiled_evaluator` calls its compiled function.

    Parameters
    ----------
    fn : casadi.Function
        Dense column inputs.

    Returns
    -------
    BatchEvaluator
    """
    return BatchEvaluator(fn)


def cache_directory() -> str:
    """The project's cache folder on this machine: compiled functions, the extremal libraries
    ``dip-swingup library`` builds, the references chosen for scenarios.

    ``$DIP_SWINGUP_CACHE``, else ``$XDG_CACHE_HOME/dip-swingup`` or ``~/.cache/dip-swingup``.
    """
    return jit_cache_directory()


def jit_builds() -> dict[str, tuple[str, float]]:
    """The functions compiled or loaded so far in this process (a fresh copy).

    Returns
    -------
    dict
        {function name: (how, seconds)}, in the order they were built: ``how`` is
        ``"compiled"`` or ``"cached"`` (loaded from an earlier process's library),
        ``seconds`` the wall time (s) that took. Empty without a compiler or with
        ``DIP_SWINGUP_JIT=0``.
    """
    return {name: (JIT_SOURCE[name], seconds) for name, seconds in JIT_BUILD_SECONDS.items()}
