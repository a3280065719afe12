"""The ``"descent"`` start: from an extremal that is a saddle of the effort to a cheaper one.

The indirect solver finds extremals, trajectories that satisfy Pontryagin's first-order
conditions. An extremal may still be a saddle of the effort, with a cheaper swing-up of the
same winding next to it (the long DIP of ``benchmarks/pendulums/`` at 2.2 s, winding (1, -1):
73.73 N^2 s, with 66.58 next to it). The direct NLP seeded by such an extremal can move
downhill from it (on the coarse mesh the extremal is not even a stationary point), and the
indirect solver refines where IPOPT stops. At a minimum it returns to the same extremal, which is then kept as it was.
:func:`controllers.optimal.swingup.solve` runs it last, from each winding's cheapest
extremal (docs/guide/solving.md), as a library build checks every extremal it stores
(:mod:`controllers.optimal.library_build`, step 3). There the check runs on the finer
``refine_intervals`` mesh and refines only where the direct cost is lower; at solve time the
coarse mesh's optimum is always refined, since its cost carries the mesh's error.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import winding_of

__all__ = ["DESCENT", "DESCENT_GAIN", "descend"]

#: The start's name, in ``extra["start"]`` of the extremal it finds.
DESCENT = "descent"
#: Relative drop in J below which the extremal found is the one the descent started from:
#: the same extremal re-solved differs by round-off only.
DESCENT_GAIN = 1e-6


def descend(extremal: Trajectory, *, winding=None, n_intervals: int = 100, tol: float = 1e-6,
            max_nodes: int = 5000, max_iter: int | None = None) -> tuple:
    """``extremal``, or the cheaper extremal the direct NLP seeded by it leads to.

    Parameters
    ----------
    extremal : Trajectory
        An indirect solution (its t_f and model are kept).
    winding : sequence of odd int, optional
        The end state's winding; default the one ``extremal`` ends at.
    n_intervals : int
        K of the direct NLP (default 100, the cold starts' coarse mesh).
    tol, max_nodes : float, int
        The indirect solver's residual tolerance and mesh size limit.
    max_iter : int, optional
        Its Newton iterations per mesh.

    Returns
    -------
    trajectory : Trajectory
        A cheaper extremal (by more than :data:`DESCENT_GAIN` relative), with
        ``extra["start"] == "descent"`` and ``extra["descended_from"]`` = {"start", "J"} of
        ``extremal``; else ``extremal`` itself.
    outcome : dict or str
        What happened, for ``extra["starts"]["descent"]``.
    """
    if winding is None:
        winding = winding_of(extremal.state(extremal.tf), extremal.params.n_links)
    origin = extremal.extra.get("start")
    kwargs = {} if max_iter is None else {"max_iter": int(max_iter)}
    try:
        direct = solve_direct(extremal.tf, extremal.params, guess=extremal,
                              n_intervals=n_intervals, start=DESCENT, winding=winding)
        found = solve_indirect(direct, tol=tol, max_nodes=max_nodes, start=DESCENT,
                               winding=winding, **kwargs)
    except SolverDidNotConverge as exc:
        # A refined 200-interval direct solution first, as the cold starts take, cost 3-4 s
        # where this failed and found nothing cheaper on the 21 check cases.
        return extremal, f"failed from {origin}'s extremal: {exc.method} solver"
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        return extremal, f"failed from {origin}'s extremal: {type(exc).__name__}"
    if found.cost < extremal.cost * (1.0 - DESCENT_GAIN):
        found.extra["descended_from"] = {"start": origin, "J": extremal.cost}
        return found, {"from": origin, "J_from": extremal.cost, "J": found.cost}
    same = found.cost <= extremal.cost * (1.0 + DESCENT_GAIN)
    return extremal, {"from": origin, "J_from": extremal.cost,
                      "indirect": "returned to the same extremal" if same else
                      f"reached a dearer extremal (J = {found.cost:.6g})"}
