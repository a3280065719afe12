"""The upright end state's winding: which multiple of pi every link ends at.

Link i is upright at th_i = pi w_i for any odd integer w_i (angles are absolute
and unwrapped, so w_i = 1 and w_i = -1 are different swing-ups: the link comes
up on the other side). A winding is a tuple (w_1, ..., w_N) of odd integers; the
paper's boundary condition is (1, ..., 1).

The problem is symmetric under the mirror x -> -x, th -> -th, u -> -u (the
equations of motion are odd in (x, u), the effort even), so windings w and -w
have the same optimum, mirrored. :func:`canonical_windings` lists one of every
such pair (w_1 > 0).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["check_winding", "canonical_windings", "canonical", "end_state", "winding_of",
           "format_winding", "parse_winding", "mirrored", "paper_winding"]


def paper_winding(n_links: int) -> tuple:
    """(1, ..., 1): every link ends at th = pi, the paper's Eq. (25)."""
    return (1,) * int(n_links)


def check_winding(winding, n_links: int) -> tuple:
    """Validate a winding for N links; returns it as a tuple of ints.

    Raises
    ------
    ValueError
        If it is not N odd integers.
    """
    try:
        values = tuple(winding)
    except TypeError as exc:
        raise ValueError(f"winding must be a sequence of {n_links} odd integers, "
                         f"got {winding!r}") from exc
    if len(values) != n_links:
        raise ValueError(f"winding must have one entry per link ({n_links}), got {winding!r}")
    out = []
    for v in values:
        if isinstance(v, bool) or not float(v).is_integer() or int(v) % 2 == 0:
            raise ValueError(f"winding entries must be odd integers (th_i(t_f) = pi w_i), "
                             f"got {winding!r}")
        out.append(int(v))
    return tuple(out)


def canonical(winding) -> tuple:
    """The member of {w, -w} with w_1 > 0."""
    w = tuple(int(v) for v in winding)
    return w if w[0] > 0 else tuple(-v for v in w)


def canonical_windings(n_links: int, max_turn: int = 1) -> list:
    """One winding of every mirror pair with every ``|w_i| <= max_turn`` (odd), w_1 > 0.

    Ordered by ``sum |w_i|``, then with the paper's (1, ..., 1) first: for N = 2 and
    ``max_turn=1``, [(1, 1), (1, -1)].
    """
    if int(max_turn) != max_turn or max_turn < 1 or max_turn % 2 == 0:
        raise ValueError(f"max_turn must be a positive odd integer, got {max_turn!r}")
    odd = [v for k in range(1, int(max_turn) + 1, 2) for v in (k, -k)]
    found = {canonical(w) for w in itertools.product(odd, repeat=int(n_links))}
    return sorted(found, key=lambda w: (sum(abs(v) for v in w),
                                        tuple(-1 if v > 0 else 1 for v in w), w))


def end_state(n_links: int, winding) -> np.ndarray:
    """The upright state at rest, cart at the origin, th_i = pi w_i; shape (2(N+1),)."""
    w = check_winding(winding, n_links)
    x = np.zeros(2 * (n_links + 1))
    x[1:n_links + 1] = np.pi * np.asarray(w, float)
    return x


def winding_of(state, n_links: int) -> tuple:
    """The winding whose upright a state (shape (2(N+1),)) is closest to.

    Raises
    ------
    ValueError
        If a link is nearer a hanging position (an even multiple of pi).
    """
    th = np.asarray(state, float)[1:n_links + 1]
    w = np.round(th / np.pi).astype(int)
    if np.any(w % 2 == 0):
        raise ValueError(f"link angles {th} (rad) are not near an upright position")
    return tuple(int(v) for v in w)


def format_winding(winding) -> str:
    """"1,-1" for (1, -1): the form of ``--winding`` and of the summaries' keys."""
    return ",".join(str(int(v)) for v in winding)


def parse_winding(text: str, n_links: int) -> tuple:
    """The winding of a comma-separated string such as "1,-1" (see :func:`check_winding`)."""
    try:
        values = [int(v) for v in str(text).split(",")]
    except ValueError as exc:
        raise ValueError(f"winding must be comma-separated odd integers such as "
                         f"{format_winding(paper_winding(n_links))}, got {text!r}") from exc
    return check_winding(values, n_links)


def mirrored(trajectory):
    """The mirror image x -> -x, th -> -th, u -> -u of a trajectory (same effort).

    The costate changes sign with the state. ``extra["winding"]`` is mirrored
    if present.
    """
    from controllers.optimal.trajectory import Trajectory

    extra = dict(trajectory.extra)
    if "winding" in extra:
        extra["winding"] = [-int(v) for v in extra["winding"]]
    neg = (lambda a: None if a is None else -a)
    return Trajectory(t=trajectory.t, x=-trajectory.x, u=-trajectory.u, params=trajectory.params,
                      tf=trajectory.tf, cost=trajectory.cost,
                      max_residual=trajectory.max_residual, method=trajectory.method,
                      costate=neg(trajectory.costate), x_dot=-trajectory.x_dot,
                      costate_dot=neg(trajectory.costate_dot),
                      settings=dict(trajectory.settings), extra=extra)
