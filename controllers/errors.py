"""The public exceptions of :mod:`controllers`, in one place to import them from.

Each says what went wrong in terms of the user's request: a solver that did not converge
(with how far it got), or a trajectory or library file that cannot be read.
"""

from __future__ import annotations

__all__ = ["SolverDidNotConverge", "TrajectoryFileError", "LibraryFileError"]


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
    detail : str
        The full account: the solver's message with the residual and mesh reached (for the
        swing-up pipeline, every winding's and start's outcome); for debugging.
    summary : str
        One line for a user: ``summary`` if given (the swing-up pipeline says what it tried
        and what to try next), else :attr:`detail`. ``str(exc)`` is this line.
    """

    def __init__(self, method: str, tf: float, max_residual: float, mesh_size: int,
                 solver_message: str, summary: str | None = None):
        self.method = method
        self.tf = float(tf)
        self.max_residual = float(max_residual)
        self.mesh_size = int(mesh_size)
        self.solver_message = str(solver_message)
        self.detail = (f"{method} solver did not converge for tf={self.tf:g} s: "
                       f"{self.solver_message} (max residual {self.max_residual:.3g}, "
                       f"{self.mesh_size} mesh nodes)")
        self.summary = self.detail if summary is None else " ".join(str(summary).split())
        super().__init__(self.summary)

    def __reduce__(self):
        # Rebuilt from its own arguments, so that it crosses process boundaries (loky, Dask).
        return (type(self), (self.method, self.tf, self.max_residual, self.mesh_size,
                             self.solver_message, self.summary))


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read: corrupt, truncated, incomplete or inconsistent."""


class LibraryFileError(ValueError):
    """A library file that cannot be read or does not hold a valid library."""
