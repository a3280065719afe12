"""Extremals of a shipped pendulum carried over to one nobody searched (the ``"transfer"`` start).

A pendulum's swing-ups depend on its parameters mostly through its scales
(:func:`dip_env.model.scales.pendulum_scales`). Two pendulums that differ only in size are
exactly similar: with lengths times L, masses times M and inertias times M L^2, the equations
of motion in the time t / T (T = 1 / rate) are the same once the cart's position is measured
in units of L and the force in units of the weight. So an extremal of one, with its time
stretched by the ratio of the time scales, its cart motion by the ratio of the chains'
lengths and its force by the ratio of the weights, is an extremal of the other. For a
pendulum of other proportions it is not, but it is a start whose motion has the right shape:
the indirect solver (:func:`controllers.optimal.indirect.solve_indirect`, least-squares
costates) refines it, or gives up, in 0.04-0.2 s.

The shipped library holds every winding's extremals over a grid of t_f, sometimes several
per time (the local minima the offline search kept). :func:`transfer_guesses` carries over those
whose time, in the reference's time scale, is within :data:`TRANSFER_WINDOW` (in log t_f) of the
asked one: nearest first, times at least :data:`TRANSFER_SPACING` apart (neighbouring times of
one branch lead to the same extremal), every stored extremal at a chosen time. Each is offered
twice: in its own time (the indirect solver fits costates along it there, where it is nearly
an extremal, and stretches both to t_f) and stretched to t_f first (costates fitted along the
stretched motion). The two fits lead Newton to different extremals, and neither is always the
cheaper.

The window and spacing were chosen on five two-link pendulums at five swing-up times each
(0.4-2.5 times the DIP's mass, 0.7-1.8 times its chain length), and checked on them and two
more at other times with ``benchmarks/transfer_search.py`` (docs/guide/solving.md).
"""

from __future__ import annotations

import math
import os

import numpy as np

from dip_env.model import PendulumParams
from dip_env.model.scales import pendulum_scales

from controllers.errors import SolverDidNotConverge
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.library import ExtremalLibrary, _shipped_libraries, shipped_library
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import format_winding

__all__ = ["TRANSFER_WINDOW", "TRANSFER_SPACING", "reference_library", "transferred",
           "transfer_guesses", "chain_length", "mapped_time", "transfer_start"]

#: Largest distance ``abs(log(tf_ref / (tf rate / rate_ref)))`` of a stored extremal carried
#: over: +-28 % in the dimensionless swing-up time. The cheapest extremals of the pendulums it was chosen
#: on came from up to 0.2 away.
TRANSFER_WINDOW = 0.25
#: Smallest distance (log t_f) between the stored times carried over: 3.5 %, about 0.1 s at
#: 3 s. On the pendulums it was chosen on, denser sampling found nothing cheaper; on the
#: check's 21 cases, every stored time finds 2 cheaper, at 2.6 times the work.
TRANSFER_SPACING = 0.035


def chain_length(params: PendulumParams) -> float:
    """The chain's length, sum of the links' lengths (m): the scale of the cart's motion."""
    return float(sum(params.link_lengths))


def _distance(a: PendulumParams, b: PendulumParams) -> float:
    """How far apart two pendulums are in their dimensionless proportions (mass and length
    ratios of the links to the cart and the chain, log scale)."""
    def shape(p):
        total = p.cart_mass + sum(p.link_masses)
        length = chain_length(p)
        return np.log(np.concatenate([np.asarray(p.link_masses) / total,
                                      np.asarray(p.link_lengths) / length,
                                      np.asarray(p.com_distances) / length]))
    return float(np.linalg.norm(shape(a) - shape(b)))


def reference_library(params: PendulumParams) -> ExtremalLibrary | None:
    """The shipped library to carry extremals over from: of a pendulum with as many links,
    the nearest in its proportions; None if no shipped pendulum has ``params.n_links``
    links, or if ``params`` is a shipped pendulum itself (its own library applies)."""
    same = [lib for lib in _shipped_libraries() if lib.params.n_links == params.n_links]
    if not same or any(lib.applies_to(params) for lib in same):
        return None
    return min(same, key=lambda lib: _distance(lib.params, params))


def transferred(extremal: Trajectory, params: PendulumParams, tf: float,
                costate: bool = False) -> Trajectory:
    """A stored extremal of one pendulum carried over to ``params`` and stretched to ``tf``.

    With S = diag(L, 1, ..., 1, L / T, 1 / T, ..., 1 / T) (L the ratio of the chains'
    lengths, T = tf / extremal.tf) and F the ratio of the weights: the state is S x at the
    time T t, the force F u and, with ``costate``, the costate F^2 T S^-1 lambda. For a pendulum
    similar to the reference with these ratios that is its extremal: the Hamiltonian
    u^2 + lambda' f becomes F^2 times the reference's, so the costate equations and
    u* = -b' lambda / 2 carry over. Without ``costate`` the costate is left out and the
    indirect solver fits its own to the carried force.

    Parameters
    ----------
    extremal : Trajectory
        Of the reference pendulum (``extremal.params``).
    params : PendulumParams
        The pendulum to carry it to (same number of links).
    tf : float
        Swing-up time (s) of the result.
    costate : bool
        Carry the costate over too (the extremal must have one).

    Returns
    -------
    Trajectory
        ``method="guess"``, ``extra`` with ``"transfer_from_tf"`` and ``"winding"``.
    """
    ref = extremal.params
    if ref.n_links != params.n_links:
        raise ValueError(f"cannot carry a {ref.n_links}-link extremal to a "
                         f"{params.n_links}-link pendulum")
    stretch = tf / extremal.tf
    length = chain_length(params) / chain_length(ref)
    force = pendulum_scales(params).force / pendulum_scales(ref).force
    n = params.n_links + 1
    state_scale = np.ones(2 * n)
    state_scale[[0, n]] = length
    state_scale[n:] /= stretch
    lam = None
    if costate:
        if extremal.costate is None:
            raise ValueError("the extremal has no costate to carry over")
        lam = np.asarray(extremal.costate, float) * (force ** 2 * stretch / state_scale)
    return Trajectory(t=np.asarray(extremal.t, float) * stretch,
                      x=np.asarray(extremal.x, float) * state_scale,
                      u=np.asarray(extremal.u, float) * force, params=params, tf=tf,
                      cost=float("nan"), max_residual=float("nan"), method="guess", costate=lam,
                      extra={"transfer_from_tf": float(extremal.tf),
                             "winding": list(extremal.extra.get("winding", ()))})


def transfer_guesses(tf: float, params: PendulumParams, winding, library=None,
                     window: float = TRANSFER_WINDOW,
                     spacing: float = TRANSFER_SPACING) -> list:
    """The stored extremals of ``winding`` carried over to ``params`` for ``tf``, nearest in
    dimensionless time first (module docstring).

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams
    winding : tuple of odd int
        A canonical winding (w_1 > 0) of ``params``.
    library : ExtremalLibrary, optional
        Where from; default :func:`reference_library`.
    window, spacing : float
        :data:`TRANSFER_WINDOW`, :data:`TRANSFER_SPACING` (log t_f).

    Returns
    -------
    list of Trajectory
        Two per stored extremal (its own time, then stretched to ``tf``); for
        ``solve_indirect(guess, tf=tf)``. Empty if there is no reference library or none of
        its extremals is near enough.
    """
    library = reference_library(params) if library is None else library
    if library is None:
        return []
    idx = library.indices(winding)
    if not idx.size:
        return []
    mapped = mapped_time(tf, params, library.params)
    distance = np.abs(np.log(library.tf[idx] / mapped))
    chosen_times, guesses = [], []
    for k in np.argsort(distance, kind="stable"):
        if distance[k] > window + 1e-12:
            break
        t_ref = float(library.tf[idx[k]])
        if t_ref not in chosen_times:
            if any(abs(math.log(t_ref / c)) < spacing - 1e-12 for c in chosen_times):
                continue
            chosen_times.append(t_ref)
        stored = library.trajectory(int(idx[k]))
        guesses += [transferred(stored, params, stored.tf), transferred(stored, params, tf)]
    return guesses


def mapped_time(tf: float, params: PendulumParams, reference: PendulumParams) -> float:
    """``tf`` in the reference pendulum's time scale (s): tf rate / rate_ref."""
    return tf * pendulum_scales(params).rate / pendulum_scales(reference).rate


def transfer_start(tf: float, params: PendulumParams, winding, *, tol: float, max_nodes: int,
                   outcomes: dict, budget, own_library=None, library=True) -> list:
    """The ``"transfer"`` start of :func:`controllers.optimal.swingup.solve`: the
    :func:`transfer_guesses` refined by the indirect solver.

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    params : PendulumParams
    winding : tuple of odd int
        A canonical winding.
    tol, max_nodes
        Of :func:`controllers.optimal.indirect.solve_indirect`.
    outcomes : dict
        Gets ``outcomes["transfer"]``: why it was skipped, or the reference library's file
        name, one note per guess and the cheapest effort.
    budget : controllers.optimal._budget.SolveBudget
        Checked before each refinement.
    own_library : ExtremalLibrary, optional
        The pendulum's own library (then the start is skipped).
    library : bool or ExtremalLibrary
        ``solve``'s argument: False means no stored extremal at all.

    Returns
    -------
    list of Trajectory
        Every extremal that converged (possibly none).
    """
    if library is False:
        outcomes["transfer"] = "skipped: library=False"
        return []
    if own_library is not None:
        outcomes["transfer"] = "skipped: the pendulum's own library applies"
        return []
    reference = reference_library(params)
    if reference is None:
        outcomes["transfer"] = (f"skipped: no shipped pendulum with {params.n_links} links"
                                if shipped_library(params) is None
                                else "skipped: the pendulum's own library applies")
        return []
    guesses = transfer_guesses(tf, params, winding, reference)
    if not guesses:
        outcomes["transfer"] = (f"skipped: no stored extremal of winding "
                                f"{format_winding(winding)} near t_f = "
                                f"{mapped_time(tf, params, reference.params):.3g} s of the "
                                f"reference")
        return []
    budget.step(f"transfer ({len(guesses) // 2} stored extremals)")
    found, notes = [], []
    for guess in guesses:
        label = (f"from t_f = {guess.extra['transfer_from_tf']:g}"
                 + (" stretched" if guess.tf != guess.extra["transfer_from_tf"] else ""))
        if budget.spent(f"transfer {label} (winding {format_winding(winding)})"):
            notes.append(f"{label}: not run: time limit")
            break
        try:
            found.append(solve_indirect(guess, tf=tf, tol=tol, max_nodes=max_nodes,
                                        start="transfer", winding=winding))
            found[-1].extra["transfer_from_tf"] = guess.extra["transfer_from_tf"]
            notes.append(f"{label}: J = {found[-1].cost:.6g}")
        except SolverDidNotConverge as exc:
            notes.append(f"{label}: failed ({exc.solver_message})")
    outcomes["transfer"] = {"reference": os.path.basename(reference.source or "?"),
                            "attempts": notes}
    if found:
        outcomes["transfer"]["J_indirect"] = min(tr.cost for tr in found)
    return found
