"""The time budget of the swing-up pipeline (:mod:`controllers.optimal.swingup`).

One :class:`SolveBudget` per call: checked between windings, starts and meshes, it records
what it left out, counts the starts tried, keeps the smallest residual and the best effort
found, and reports each step to an optional progress callback. :func:`failure_line` turns it
into the one line a failed solve says; :func:`windings_in_processes` shares a budget out
among worker processes.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

__all__ = ["SolveBudget", "checked_jobs", "failure_line", "not_tried_text",
           "windings_in_processes"]


class SolveBudget:
    """The time budget of one swing-up solve, and its progress reports.

    Parameters
    ----------
    time_limit : float or None
        Seconds from now; None: no limit.
    progress : callable, optional
        Called as ``progress(winding, step, best_J)`` by :meth:`step`.

    Attributes
    ----------
    winding : str
        The winding being solved (:meth:`start_winding`), for the progress reports.
    windings : int
        Windings tried.
    best : float or None
        The cheapest effort found so far (N^2 s).
    tried : int
        Starts tried.
    residual : float
        The smallest residual a failed winding ended with (set by the pipeline; inf if none).
    not_tried : list of str
        What the budget left out.
    """

    def __init__(self, time_limit, progress):
        if time_limit is not None and not time_limit > 0:
            raise ValueError(f"time_limit must be positive (s) or None, got {time_limit!r}")
        self.time_limit, self.progress = time_limit, progress
        self.deadline = None if time_limit is None else time.perf_counter() + time_limit
        self.winding, self.best, self.tried, self.residual = "", None, 0, float("inf")
        self.not_tried = []  # what the budget left out, for the warning and the error
        self.steps = self.windings = 0

    def start_winding(self, winding: str):
        """Note the winding being solved now (for the reports and the count tried)."""
        self.winding, self.windings = winding, self.windings + 1

    def spent(self, what: str) -> bool:
        """Whether the budget has run out; if so, ``what`` is recorded as not tried. The
        first step always runs, so that even a tiny budget tries something."""
        if self.deadline is None or not self.steps or time.perf_counter() < self.deadline:
            return False
        self.not_tried.append(what)
        return True

    def step(self, what: str, start: bool = True):
        """Report the step starting now (counted as a start tried if ``start``)."""
        self.tried += bool(start)
        self.steps += 1
        if self.progress is not None:
            self.progress(self.winding, what, self.best)

    def note_ran_out(self, best):
        """If the budget ran out, say so in ``best.extra["time_limit"]`` and a RuntimeWarning:
        the cheapest extremal found is returned, and what was not tried."""
        if not self.not_tried:
            return
        best.extra["time_limit"] = {"seconds": self.time_limit, "not_tried": self.not_tried}
        warnings.warn(f"t_f = {best.tf:g} s: the time limit of {self.time_limit:g} s ran out; "
                      f"returning the cheapest extremal found (J = {best.cost:.6g}, winding "
                      f"{','.join(str(w) for w in best.extra['winding'])}); not tried: "
                      + not_tried_text(self.not_tried), RuntimeWarning, stacklevel=3)

    def found(self, cost: float):
        """Note an extremal's effort (N^2 s): the best so far is reported."""
        self.best = cost if self.best is None else min(self.best, cost)


def failure_line(tf: float, lib, n_windings: int, budget: SolveBudget,
                 longest_cold_tf: float = float("inf")) -> str:
    """The one line of a failed swing-up solve: what was tried, what to try next.

    Parameters
    ----------
    tf : float
        Swing-up time (s).
    lib : ExtremalLibrary or None
        The library the solve used, whose t_f range is suggested.
    n_windings : int
        Windings asked for.
    budget : SolveBudget
        The solve's budget: starts tried, smallest residual, what was not tried.
    longest_cold_tf : float
        Without a library, the longest t_f the starts solve at (s): beyond it a longer t_f
        changes nothing, so it is not suggested.
    """
    ran_out = (f"; the time limit of {budget.time_limit:g} s ran out before "
               + not_tried_text(budget.not_tried) if budget.not_tried else "")
    residual = (f", smallest residual {budget.residual:.2g}" if np.isfinite(budget.residual)
                else "")
    if lib is None:
        hints = ["a longer t_f"] if tf <= longest_cold_tf else []
    elif lib.tf.min() <= tf <= lib.tf.max():
        hints = []
    else:
        hints = [f"a t_f in the shipped library's range {lib.tf.min():g}-{lib.tf.max():g} s"]
    hints += ["other starts (--starts)"]
    hints += ["a longer time limit (--time-limit)"] if budget.not_tried else []
    return (f"swing-up pipeline did not converge for t_f = {tf:g} s: tried {budget.windings} "
            f"of {n_windings} winding(s), {budget.tried} start(s){residual}{ran_out}; try "
            + ", ".join(hints[:-1]) + (" or " if len(hints) > 1 else "") + hints[-1])


def not_tried_text(not_tried: list) -> str:
    """What the budget left out, short: the first two steps and how many more."""
    more = len(not_tried) - 2
    return ", ".join(not_tried[:2]) + (f" and {more} more" if more > 0 else "")


def checked_jobs(jobs) -> int:
    """``jobs`` if it is a positive whole number of processes; else ValueError."""
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    return int(jobs)


def _in_worker(solve_one, args, deadline, label, first):
    """``solve_one(*args, budget)`` in a worker process, with its own budget up to the wall
    clock's ``deadline`` (None: none); None if that had passed when the worker got to it,
    unless it is the ``first`` call, whose first step runs whatever the budget (as
    :meth:`SolveBudget.spent` lets it in one process). Returns the outcome and what the
    budget counted."""
    left = None if deadline is None else deadline - time.time()
    if left is not None and left <= 0:
        if not first:
            return None, (0, 0, float("inf"), [label])
        left = 1e-9
    budget = SolveBudget(left, None)
    outcome = solve_one(*args, budget)
    return outcome, (budget.tried, budget.steps, budget.residual, budget.not_tried)


def windings_in_processes(solve_one, arguments, labels, jobs: int, budget: SolveBudget) -> list:
    """``[solve_one(*args, budget) for args in arguments]``, in ``jobs`` loky processes.

    Parameters
    ----------
    solve_one : callable
        A module-level function ``solve_one(*args, budget) -> (result, summary)``, whose
        result may have an effort ``cost`` (N^2 s).
    arguments : list of tuple
        One argument tuple per call (each a winding).
    labels : list of str
        What each call is, for :attr:`SolveBudget.not_tried`.
    jobs : int
        Worker processes (at most one per call).
    budget : SolveBudget
        The caller's budget. Its deadline holds for every call: one that a worker gets to
        after it is not run (its outcome is None), but for the first, which tries one step.
        The caller's counts (windings, starts, residual, what was not tried, the best
        effort) take in the workers', and its progress callback hears of each call's end.

    Returns
    -------
    list
        The outcomes (or None), in the order of ``arguments``.
    """
    from joblib import Parallel, delayed

    # The wall clock, which every process on this machine reads alike.
    deadline = (None if budget.deadline is None
                else time.time() + max(budget.deadline - time.perf_counter(), 1e-3))
    jobs = min(jobs, len(arguments))
    budget.winding = "all"
    budget.step(f"{len(arguments)} windings in {jobs} processes", start=False)
    with warnings.catch_warnings():
        # loky replaces a worker whose memory grew over a long search, and says so; the work
        # goes on in the new one.
        warnings.filterwarnings("ignore", message="A worker stopped while some jobs",
                                category=UserWarning)
        runs = Parallel(n_jobs=jobs, backend="loky", return_as="generator")(
            delayed(_in_worker)(solve_one, args, deadline, label, i == 0)
            for i, (args, label) in enumerate(zip(arguments, labels)))
        outcomes = []
        for label, (outcome, (tried, steps, residual, not_tried)) in zip(labels, runs):
            budget.windings += outcome is not None
            budget.tried += tried
            budget.steps += steps
            budget.residual = min(budget.residual, residual)
            budget.not_tried.extend(not_tried)
            cost = None if outcome is None else getattr(outcome[0], "cost", None)
            if cost is not None:
                budget.found(cost)
            if budget.progress is not None:
                budget.progress(budget.winding, f"{label} done ({len(outcomes) + 1} of {len(labels)})",
                                budget.best)
            outcomes.append(outcome)
    return outcomes
