"""The result of a swing-up solve: a dense, saveable open-loop trajectory.

A :class:`Trajectory` holds the samples a solver produced (state, control and,
for the indirect and direct methods, the costate) together with the model they
were solved for, and interpolates between them:

* the state with piecewise cubic Hermite interpolation on (x, x'), x' = f(x, u)
  coming from the dynamics (for the indirect solution these are exactly the
  nodes and slopes of ``solve_bvp``'s C1 cubic spline);
* the costate the same way when its derivative is known, else a cubic spline;
* the control with a cubic spline through the samples.

Outside [0, t_f] every interpolant is clamped to its end value.

File format (``save``/``load``): a NumPy ``.npz`` archive holding the arrays
``t`` (m,), ``x`` (m, n), ``x_dot`` (m, n), ``u`` (m,), optionally ``costate``
and ``costate_dot`` (m, n), and ``metadata``: a 0-d string array with a JSON
object ``{"format": "dip-swingup-trajectory", "format_version": 1,
"params": PendulumParams.to_dict(), "method", "tf", "cost", "max_residual",
"settings", "extra"}``. Everything is checked on load.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from dip_env.model import PendulumParams

from controllers.errors import TrajectoryFileError

__all__ = ["Trajectory", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "dip-swingup-trajectory"
FORMAT_VERSION = 1


def _to_jsonable(value):
    """Numpy scalars and arrays inside settings/extra become plain JSON types."""
    if isinstance(value, dict):
        return {str(k): _to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else (1e308 if value > 0 else -1e308)
    return value


@dataclass
class Trajectory:
    """An open-loop swing-up trajectory with dense interpolation.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Strictly increasing sample times (s) from 0 to ``tf``.
    x : ndarray, shape (m, 2(N+1))
        State samples [x, th_1..th_N, x', th_1'..th_N'] (m, rad, m/s, rad/s).
    u : ndarray, shape (m,)
        Cart force samples (N).
    params : PendulumParams
        The model the problem was solved for.
    tf : float
        Swing-up time (s).
    cost : float
        J = int_0^tf 0.5 u^2 dt (N^2 s), from quadrature on the dense solution.
    max_residual : float
        The solver's largest residual (its own measure; see ``settings``).
    method : str
        ``"indirect"``, ``"inversion"`` or ``"direct"``.
    costate : ndarray, shape (m, 2(N+1)), optional
        Pontryagin costates lambda(t) (N^2 s per state unit); None if the
        method has none.
    x_dot : ndarray, shape (m, 2(N+1)), optional
        State derivative at the samples; computed from the dynamics if omitted.
    costate_dot : ndarray, shape (m, 2(N+1)), optional
        Costate derivative at the samples, for Hermite interpolation.
    settings : dict
        Solver settings used (tolerances, mesh, start, ...), JSON-serialisable.
    extra : dict
        Method-specific results (``p_inversion``, ``start``, ...).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    params: PendulumParams
    tf: float
    cost: float
    max_residual: float
    method: str
    costate: np.ndarray | None = None
    x_dot: np.ndarray | None = None
    costate_dot: np.ndarray | None = None
    settings: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.params, PendulumParams):
            raise TypeError(f"params must be a PendulumParams, got {type(self.params).__name__}")
        n = self.params.n_state
        self.t = np.asarray(self.t, float)
        self.x = np.asarray(self.x, float)
        self.u = np.asarray(self.u, float)
        m = self.t.shape[0] if self.t.ndim == 1 else -1
        if self.t.ndim != 1 or m < 2:
            raise ValueError(f"t must have shape (m,) with m >= 2, got {self.t.shape}")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("t must be strictly increasing")
        self.tf = float(self.tf)
        if not (math.isfinite(self.tf) and self.tf > 0):
            raise ValueError(f"tf must be positive and finite, got {self.tf}")
        if abs(self.t[0]) > 1e-9 * self.tf or abs(self.t[-1] - self.tf) > 1e-9 * self.tf:
            raise ValueError(f"t must run from 0 to tf={self.tf}, got [{self.t[0]}, {self.t[-1]}]")
        if self.x.shape != (m, n):
            raise ValueError(f"x must have shape ({m}, {n}), got {self.x.shape}")
        if self.u.shape != (m,):
            raise ValueError(f"u must have shape ({m},), got {self.u.shape}")
        for name in ("costate", "x_dot", "costate_dot"):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, float)
                if value.shape != (m, n):
                    raise ValueError(f"{name} must have shape ({m}, {n}), got {value.shape}")
                setattr(self, name, value)
        if self.costate_dot is not None and self.costate is None:
            raise ValueError("costate_dot given without costate")
        for name in ("t", "x", "u", "costate", "x_dot", "costate_dot"):
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(value)):
                raise ValueError(f"{name} contains NaN or infinite values")
        self.cost = float(self.cost)
        self.max_residual = float(self.max_residual)
        self.method = str(self.method)
        if self.x_dot is None:
            from dip_env.model import ChainDynamics

            self.x_dot = ChainDynamics(self.params).f(self.x.T, self.u).T
        self._x_interp = CubicHermiteSpline(self.t, self.x, self.x_dot, axis=0)
        self._u_interp = CubicSpline(self.t, self.u)
        self._lam_interp = None
        if self.costate is not None:
            if self.costate_dot is not None:
                self._lam_interp = CubicHermiteSpline(self.t, self.costate, self.costate_dot, axis=0)
            else:
                self._lam_interp = CubicSpline(self.t, self.costate, axis=0)

    # --- interpolation ----------------------------------------------------------------
    @property
    def n_links(self) -> int:
        """N, the number of pendulum links."""
        return self.params.n_links

    def _clamped(self, t):
        t = np.asarray(t, float)
        if not np.all(np.isfinite(t)):
            raise ValueError("times must be finite")
        return np.clip(t, 0.0, self.tf)

    def state(self, t):
        """State at time(s) t (s): shape (n,) for scalar t, (k, n) for t of shape (k,)."""
        return self._x_interp(self._clamped(t))

    def control(self, t):
        """Cart force (N) at time(s) t (s): a float for scalar t, shape (k,) for an array."""
        out = self._u_interp(self._clamped(t))
        return float(out) if np.ndim(out) == 0 else out

    def costate_at(self, t):
        """Costate at time(s) t (s), shapes as :meth:`state`.

        Raises
        ------
        ValueError
            If the trajectory has no costate (e.g. the inversion-based one).
        """
        if self._lam_interp is None:
            raise ValueError(f"the {self.method!r} trajectory has no costate")
        return self._lam_interp(self._clamped(t))

    # --- summaries --------------------------------------------------------------------
    @property
    def cart_range(self) -> float:
        """max - min of the cart position over the dense trajectory (m)."""
        xs = self.state(np.linspace(0.0, self.tf, 2001))[:, 0]
        return float(xs.max() - xs.min())

    @property
    def max_force(self) -> float:
        """Largest ``|u|`` over the dense trajectory (N)."""
        return float(np.max(np.abs(self.control(np.linspace(0.0, self.tf, 2001)))))

    def __repr__(self):
        return (f"Trajectory(method={self.method!r}, N={self.n_links}, tf={self.tf:g}, "
                f"cost={self.cost:.6g}, samples={self.t.size}, max_residual={self.max_residual:.2g})")

    # --- files ------------------------------------------------------------------------
    def metadata(self) -> dict:
        """The JSON metadata written by :meth:`save`."""
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "params": self.params.to_dict(),
            "method": self.method,
            "tf": self.tf,
            "cost": self.cost,
            "max_residual": self.max_residual,
            "settings": _to_jsonable(self.settings),
            "extra": _to_jsonable(self.extra),
        }

    def save(self, path) -> str:
        """Write the trajectory to ``path`` (``.npz`` appended if missing, folders created); returns the path."""
        path = os.fspath(path)
        if not path.endswith(".npz"):
            path = path + ".npz"
        parent = os.path.dirname(path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        arrays = {"t": self.t, "x": self.x, "u": self.u, "x_dot": self.x_dot,
                  "metadata": np.array(json.dumps(self.metadata()))}
        if self.costate is not None:
            arrays["costate"] = self.costate
        if self.costate_dot is not None:
            arrays["costate_dot"] = self.costate_dot
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path, params: PendulumParams | None = None) -> "Trajectory":
        """Read a trajectory written by :meth:`save`.

        Parameters
        ----------
        path : str or path-like
        params : PendulumParams, optional
            The model the caller means to use. If given and different from the
            file's, a ValueError names the differing fields.

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        TrajectoryFileError
            Corrupt or truncated file, missing keys, wrong shapes, NaNs, an
            unknown format or version.
        ValueError
            ``params`` differs from the model in the file.
        """
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"no trajectory file at {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
            raise TrajectoryFileError(f"{path}: not a readable trajectory file "
                                      f"(corrupt or truncated NPZ): {exc}") from exc
        missing = [k for k in ("t", "x", "u", "x_dot", "metadata") if k not in arrays]
        if missing:
            raise TrajectoryFileError(f"{path}: missing keys {missing}")
        try:
            meta = json.loads(str(arrays["metadata"]))
        except (json.JSONDecodeError, TypeError) as exc:
            raise TrajectoryFileError(f"{path}: metadata is not valid JSON: {exc}") from exc
        if not isinstance(meta, dict):
            raise TrajectoryFileError(f"{path}: metadata must be a JSON object")
        if meta.get("format") != FORMAT_NAME:
            raise TrajectoryFileError(f"{path}: not a {FORMAT_NAME} file "
                                      f"(format={meta.get('format')!r})")
        if meta.get("format_version") != FORMAT_VERSION:
            raise TrajectoryFileError(f"{path}: unsupported format_version "
                                      f"{meta.get('format_version')!r} (expected {FORMAT_VERSION})")
        meta_missing = [k for k in ("params", "method", "tf", "cost", "max_residual")
                        if k not in meta]
        if meta_missing:
            raise TrajectoryFileError(f"{path}: metadata lacks {meta_missing}")
        try:
            file_params = PendulumParams.from_dict(meta["params"])
        except (TypeError, ValueError) as exc:
            raise TrajectoryFileError(f"{path}: invalid params in metadata: {exc}") from exc
        if params is not None:
            if not isinstance(params, PendulumParams):
                raise TypeError(f"params must be a PendulumParams, got {type(params).__name__}")
            if params != file_params:
                mine, theirs = params.to_dict(), file_params.to_dict()
                diff = [k for k in mine if mine[k] != theirs.get(k)]
                raise ValueError(f"{path} was solved for another model: differing fields "
                                 + ", ".join(f"{k} (file {theirs.get(k)}, given {mine[k]})"
                                             for k in diff))
        try:
            return cls(t=arrays["t"], x=arrays["x"], u=arrays["u"], x_dot=arrays["x_dot"],
                       costate=arrays.get("costate"), costate_dot=arrays.get("costate_dot"),
                       params=file_params, tf=meta["tf"], cost=meta["cost"],
                       max_residual=meta["max_residual"], method=meta["method"],
                       settings=meta.get("settings", {}), extra=meta.get("extra", {}))
        except (TypeError, ValueError) as exc:
            raise TrajectoryFileError(f"{path}: inconsistent contents: {exc}") from exc
