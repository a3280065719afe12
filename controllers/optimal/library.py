"""The extremal library: stored minimum-effort extremals over t_f, per pendulum.

The indirect method converges only from close guesses, and the swing-up has
many local minima (for the paper's end state at t_f = 2.2 s alone: 74.16,
57.09, 113.1, ... N^2 s). Finding the cheapest is a global search that takes
minutes (:mod:`controllers.optimal.library_build`); refining a stored extremal of a
nearby t_f takes tens of milliseconds. So :func:`controllers.optimal.swingup.solve`
starts from a stored library (the ``"library"`` start) whenever the model is the one
the library was built for. This module reads and writes the files.

File format: a NumPy ``.npz`` with ``tf`` (E,), ``winding`` (E, N) int,
``cost`` (E,), ``direct_cost`` (E,) (the build's minimum check), ``max_residual``
(E,), and the extremals sampled at ``SAMPLES`` equally spaced times each:
``x`` and ``costate`` (E, SAMPLES, 2(N+1)), ``u`` (E, SAMPLES) as float32 (a
starting guess needs no more), plus ``metadata``: JSON with the format name and
version, the model (``PendulumParams.to_dict()``), the build settings and the
command that rebuilt it.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from dip_env.model import PendulumParams

from controllers.errors import LibraryFileError
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import check_winding

__all__ = ["ExtremalLibrary", "shipped_library", "library_for", "user_library_path",
           "SHIPPED_PATH", "SAMPLES", "FORMAT_NAME", "FORMAT_VERSION", "REFINE_INTERVALS",
           "refine_intervals"]

FORMAT_NAME = "dip-swingup-extremal-library"
FORMAT_VERSION = 1
#: The DIP's shipped library; the libraries of other pendulums sit beside it.
SHIPPED_PATH = Path(__file__).resolve().parent / "extremals" / "dip.npz"
#: Samples stored per extremal: 40 per second at the longest t_f of the grid (with 20 per
#: second the indirect solver does not converge from a 6 s extremal's samples).
SAMPLES = 241
#: Direct intervals of the refinement of a stored extremal and of the build's minimum check.
REFINE_INTERVALS = 200


class ExtremalLibrary:
    """Stored extremals J*(t_f) per winding for one model.

    Parameters
    ----------
    arrays : dict of ndarray
        As in the file format (module docstring).
    metadata : dict
        Its ``params`` key is ``PendulumParams.to_dict()``.
    """

    def __init__(self, arrays: dict, metadata: dict):
        self.source = None  # the file it was read from (set by :meth:`load`)
        self.metadata = dict(metadata)
        self.params = PendulumParams.from_dict(self.metadata["params"])
        self.tf = np.asarray(arrays["tf"], float)
        self.winding = np.asarray(arrays["winding"], int).reshape(self.tf.size, -1)
        self.cost = np.asarray(arrays["cost"], float)
        self.direct_cost = np.asarray(arrays["direct_cost"], float)
        self.max_residual = np.asarray(arrays["max_residual"], float)
        self.x = np.asarray(arrays["x"])
        self.costate = np.asarray(arrays["costate"])
        self.u = np.asarray(arrays["u"])
        n, e = self.params.n_state, self.tf.size
        if (self.winding.shape != (e, self.params.n_links) or self.cost.shape != (e,)
                or self.x.shape[::2] != (e, n) or self.costate.shape != self.x.shape
                or self.u.shape != self.x.shape[:2]):
            raise LibraryFileError("library arrays have inconsistent shapes")

    # --- queries ----------------------------------------------------------------------
    def applies_to(self, params: PendulumParams) -> bool:
        """Whether the library was built for this model."""
        return params == self.params

    @property
    def windings(self) -> list:
        """The windings stored, as tuples, in first-appearance order."""
        return list(dict.fromkeys(tuple(int(v) for v in w) for w in self.winding))

    def indices(self, winding) -> np.ndarray:
        """Entries of one winding, by increasing t_f."""
        w = np.asarray(check_winding(winding, self.params.n_links))
        idx = np.flatnonzero(np.all(self.winding == w[None, :], axis=1))
        return idx[np.argsort(self.tf[idx])]

    def neighbours(self, tf: float, winding) -> list:
        """The entries of ``winding`` nearest ``tf`` from below and from above (0-2 indices,
        nearest first)."""
        idx = self.indices(winding)
        below = idx[self.tf[idx] <= tf + 1e-12]
        above = idx[self.tf[idx] >= tf - 1e-12]
        out = []
        if below.size:
            out.append(int(below[-1]))
        if above.size and int(above[0]) not in out:
            out.append(int(above[0]))
        return sorted(out, key=lambda i: abs(self.tf[i] - tf))

    def bound(self, tf: float, winding=None):
        """The cheapest stored extremal for a swing-up time <= ``tf`` (of one winding, or of
        any): waiting while hanging first makes it feasible at ``tf`` for the same effort.

        Returns
        -------
        (cost, index), or (inf, None) if the library has none that short.
        """
        idx = np.arange(self.tf.size) if winding is None else self.indices(winding)
        idx = idx[self.tf[idx] <= tf + 1e-12]
        if not idx.size:
            return float("inf"), None
        best = int(idx[np.argmin(self.cost[idx])])
        return float(self.cost[best]), best

    def trajectory(self, index: int) -> Trajectory:
        """Entry ``index`` as a Trajectory (``method="indirect"``, from the stored samples)."""
        from controllers.optimal.indirect import _problem

        tf = float(self.tf[index])
        t = np.linspace(0.0, tf, self.x.shape[1])
        x = self.x[index].astype(float)
        lam = self.costate[index].astype(float)
        zp = _problem(self.params).rhs(np.vstack([x.T, lam.T]))
        n = self.params.n_state
        w = [int(v) for v in self.winding[index]]
        return Trajectory(t=t, x=x, u=self.u[index].astype(float), costate=lam,
                          x_dot=zp[:n].T, costate_dot=zp[n:].T, params=self.params, tf=tf,
                          cost=float(self.cost[index]),
                          max_residual=float(self.max_residual[index]), method="indirect",
                          settings={"library": True},
                          extra={"winding": w, "start": "library", "library_tf": tf})

    # --- files ------------------------------------------------------------------------
    @classmethod
    def load(cls, path) -> "ExtremalLibrary":
        """Read a library file (see the module docstring).

        Raises
        ------
        FileNotFoundError, LibraryFileError
        """
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no extremal library at {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
            meta = json.loads(str(arrays.pop("metadata")))
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise LibraryFileError(f"{path}: not a readable extremal library: {exc}") from exc
        if meta.get("format") != FORMAT_NAME or meta.get("format_version") != FORMAT_VERSION:
            raise LibraryFileError(f"{path}: not a {FORMAT_NAME} file of version "
                                   f"{FORMAT_VERSION}")
        try:
            library = cls(arrays, meta)
        except (KeyError, TypeError, ValueError) as exc:
            raise LibraryFileError(f"{path}: invalid contents: {exc}") from exc
        library.source = path
        return library

    def save(self, path) -> str:
        """Write the library to ``path`` (compressed NPZ); returns the path."""
        path = os.fspath(path)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, tf=self.tf, winding=self.winding, cost=self.cost,
                                direct_cost=self.direct_cost, max_residual=self.max_residual,
                                x=self.x.astype(np.float32),
                                costate=self.costate.astype(np.float32),
                                u=self.u.astype(np.float32),
                                metadata=np.array(json.dumps(self.metadata)))
        return path


@lru_cache(maxsize=1)
def _shipped_libraries() -> tuple:
    return tuple(ExtremalLibrary.load(path) for path in sorted(SHIPPED_PATH.parent.glob("*.npz")))


def shipped_library(params: PendulumParams | None = None) -> ExtremalLibrary | None:
    """The library shipped for a pendulum (``controllers/optimal/extremals/*.npz``), or None.

    Parameters
    ----------
    params : PendulumParams, optional
        The pendulum (default: the paper's DIP). A library applies only to the exact
        model it was built for (:meth:`ExtremalLibrary.applies_to`).
    """
    params = PendulumParams() if params is None else params
    return next((lib for lib in _shipped_libraries() if lib.applies_to(params)), None)


def user_library_path(params: PendulumParams) -> Path:
    """Where ``dip-swingup library`` keeps the library it built for a pendulum.

    ``extremals/<N>link-<hash>.npz`` in the cache folder of the compiled functions
    (:func:`controllers.optimal._bvp.jit_cache_directory`: ``$DIP_SWINGUP_CACHE``, else
    ``$XDG_CACHE_HOME/dip-swingup`` or ``~/.cache/dip-swingup``). The hash is of every
    parameter, so an edited pendulum file never finds the library of the old one.

    Parameters
    ----------
    params : PendulumParams
    """
    from controllers.optimal._bvp import jit_cache_directory

    content = json.dumps(params.to_dict(), sort_keys=True).encode()
    digest = hashlib.sha256(content).hexdigest()[:16]
    return Path(jit_cache_directory()) / "extremals" / f"{params.n_links}link-{digest}.npz"


def library_for(params: PendulumParams | None = None) -> ExtremalLibrary | None:
    """The library :func:`controllers.optimal.swingup.solve` starts from for a pendulum.

    The shipped one (:func:`shipped_library`), else the one ``dip-swingup library`` built for
    exactly this pendulum (:func:`user_library_path`), else None.

    Parameters
    ----------
    params : PendulumParams, optional
        The pendulum (default: the paper's DIP).

    Raises
    ------
    LibraryFileError
        When the built library's file is there but unreadable (corrupt, another format).
    """
    params = PendulumParams() if params is None else params
    shipped = shipped_library(params)
    if shipped is not None:
        return shipped
    path = user_library_path(params)
    if not path.is_file():
        return None
    lib = _user_library(str(path), path.stat().st_mtime_ns)
    return lib if lib.applies_to(params) else None


@lru_cache(maxsize=8)
def _user_library(path: str, mtime_ns: int) -> ExtremalLibrary:
    return ExtremalLibrary.load(path)


def refine_intervals(tf: float) -> int:
    """Direct intervals of the refinement and the minimum check: ``REFINE_INTERVALS``, or
    80 per second of t_f if more (a long swing-up ends with a slow creep near the
    upright that a coarser mesh leaves too rough for the indirect solver)."""
    return max(REFINE_INTERVALS, int(round(80 * tf)))
