"""Guesses that need no library: smooth shape guesses and a solution started late.

:func:`shape_guess` is a model-independent link motion for the ``"monotone"``,
``"preswing"`` and ``"counterswing"`` starts of :func:`controllers.optimal.swingup.solve`;
:func:`delayed` turns a swing-up into a feasible one for a longer time (waiting while hanging is
free), the ``"delayed"`` and ``"continuation"`` starts.
"""

from __future__ import annotations

import numpy as np

from dip_env.model import PendulumParams

from controllers.optimal.inversion import link_rise
from controllers.optimal.trajectory import Trajectory

__all__ = ["SHAPE_STARTS", "shape_guess", "delayed"]

#: Shape guesses: the offset added to every link's monotone rise, per link.
SHAPE_STARTS = ("monotone", "preswing", "counterswing")


def shape_guess(tf: float, params: PendulumParams, kind: str = "monotone",
                n_nodes: int = 81, winding=None) -> Trajectory:
    """A smooth, model-independent guess trajectory (cart at rest, u = 0), with the link
    angles of :func:`controllers.optimal.inversion.link_rise` of the given ``kind``, ending
    upright in ``winding`` (default (1, ..., 1)).

    Returns
    -------
    Trajectory
        ``method="guess"``, with analytic state derivatives.
    """
    if kind not in SHAPE_STARTS:
        raise ValueError(f"kind must be one of {SHAPE_STARTS}, got {kind!r}")
    t = np.linspace(0.0, tf, n_nodes)
    th, thd, thdd = link_rise(t, tf, params.n_links, kind, winding)
    zeros = np.zeros((1, t.size))
    x = np.vstack([zeros, th, zeros, thd])
    x_dot = np.vstack([zeros, thd, zeros, thdd])
    return Trajectory(t=t, x=x.T, u=np.zeros(t.size), x_dot=x_dot.T, params=params, tf=tf,
                      cost=0.0, max_residual=float("nan"), method="guess",
                      extra={"shape": kind})


def delayed(trajectory: Trajectory, tf: float) -> Trajectory:
    """A swing-up of time ``trajectory.tf`` started late so that it ends at ``tf``.

    Waiting hanging at rest costs nothing (u = 0 holds the equilibrium), so the result is
    feasible for swing-up time ``tf`` with the same effort: a continuation start that makes
    J*(t_f) found by :func:`sweep` non-increasing.
    """
    delay = tf - trajectory.tf
    if delay < 0:
        raise ValueError(f"cannot delay a {trajectory.tf:g} s swing-up to end at {tf:g} s")
    if delay == 0:
        return trajectory
    n_wait = max(2, int(np.ceil(delay / trajectory.tf * trajectory.t.size)))
    t_wait = np.linspace(0.0, delay, n_wait)[:-1]
    rest = np.zeros((t_wait.size, trajectory.x.shape[1]))
    return Trajectory(t=np.concatenate([t_wait, trajectory.t + delay]),
                      x=np.vstack([rest, trajectory.x]),
                      u=np.concatenate([np.zeros(t_wait.size), trajectory.u]),
                      x_dot=np.vstack([rest, trajectory.x_dot]), params=trajectory.params,
                      tf=tf, cost=trajectory.cost, max_residual=float("nan"), method="guess",
                      extra={"delayed_from": trajectory.tf})
