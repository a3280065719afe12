"""How long ``solve`` takes, against its time budget, and what it returns beyond the library.

Three measurements, each in this one process (the CasADi functions are built once per pendulum;
the first solve of a pendulum includes that):

* ``--sweep``: the default ``solve(tf, params)`` of each ``--pendulums`` entry for t_f from
  ``--tf-min`` to ``--tf-max`` (step ``--tf-step``): wall time, J, winning start and winding;
  then the longest time against :data:`controllers.optimal.swingup.DEFAULT_TIME_LIMIT`.
* ``--beyond``: ``solve`` at each t_f given (default 30 s) for the DIP, beyond its library's
  6 s: wall time, J, the method (``indirect`` when the refinement ran on the whole horizon,
  ``delayed`` for a refined or stored extremal of a shorter time started late) and the J of
  the delayed 6 s extremal it must not exceed (``ExtremalLibrary.bound``).
* ``--pendulum-file FILE --tf TF [--jobs J] [--unseen K]``: one ``solve`` of any pendulum
  (e.g. a four-link one) with the default budget and ``J`` processes for its windings
  (default 1): how long it ran and what it returned or the one line it failed with. With
  ``--unseen K`` the pendulum's cart is K micrograms heavier: a pendulum nothing was solved
  or compiled for before (give another K each run; for K below 32768, ``$RANDOM``, the
  effort moves by less than 1e-4 relative on the benchmark's pendulums).

    .venv/bin/python benchmarks/bench_solve_bounds.py --sweep
    .venv/bin/python benchmarks/bench_solve_bounds.py --beyond 8 30
    .venv/bin/python benchmarks/bench_solve_bounds.py --pendulum-file quad.yaml --tf 3 --jobs 2
    .venv/bin/python benchmarks/bench_solve_bounds.py --pendulum-file my_rig.yaml --tf 3 \
        --jobs 2 --unseen $RANDOM
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
import warnings

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.library import shipped_library
from controllers.optimal.swingup import DEFAULT_TIME_LIMIT, solve
from dip_env.model import resolve_pendulum


def _timed(tf, params, **kwargs):
    """(seconds, Trajectory or SolverDidNotConverge, warnings) of one solve."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            result = solve(tf, params, **kwargs)
        except SolverDidNotConverge as exc:
            result = exc
    return time.perf_counter() - t0, result, [str(w.message) for w in caught]


def _line(tf, seconds, result, caught) -> str:
    if isinstance(result, SolverDidNotConverge):
        return f"  t_f = {tf:6.3f} s: {seconds:7.1f} s, FAILED: {result}"
    winding = ",".join(str(v) for v in result.extra["winding"])
    note = f" ({len(caught)} warning(s))" if caught else ""
    return (f"  t_f = {tf:6.3f} s: {seconds:7.1f} s, J = {result.cost:.4f} N^2 s, "
            f"{result.method}, '{result.extra['start']}' start, winding {winding}{note}")


def sweep(pendulums, tfs):
    """Print every solve's time; return the longest per pendulum."""
    longest = {}
    for name in pendulums:
        params = resolve_pendulum(name)
        print(f"{name}:")
        times = []
        for tf in tfs:
            seconds, result, caught = _timed(float(tf), params)
            times.append(seconds)
            print(_line(tf, seconds, result, caught), flush=True)
        longest[name] = max(times)
        print(f"  longest {longest[name]:.1f} s of the {DEFAULT_TIME_LIMIT:g} s default budget")
    return longest


def beyond(tfs):
    """The DIP beyond its library's range, against the delayed extremal's J."""
    lib = shipped_library()
    for tf in tfs:
        floor, index = lib.bound(tf)
        seconds, result, caught = _timed(float(tf), None)
        print(_line(tf, seconds, result, caught))
        if not isinstance(result, SolverDidNotConverge):
            print(f"    delayed {lib.tf[index]:g} s extremal: J = {floor:.4f} N^2 s; returned "
                  f"{result.cost:.4f} ({'<=' if result.cost <= floor * (1 + 1e-7) else '>'})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sweep", action="store_true")
    parser.add_argument("--pendulums", default="dip,tip")
    parser.add_argument("--tf-min", type=float, default=1.5)
    parser.add_argument("--tf-max", type=float, default=6.0)
    parser.add_argument("--tf-step", type=float, default=0.25)
    parser.add_argument("--beyond", type=float, nargs="*")
    parser.add_argument("--pendulum-file")
    parser.add_argument("--tf", type=float, default=3.0)
    parser.add_argument("--jobs", type=int, default=1,
                        help="processes for the windings with --pendulum-file (solve's jobs)")
    parser.add_argument("--unseen", type=int, metavar="K",
                        help="with --pendulum-file: its cart K micrograms heavier, a pendulum "
                             "nothing was solved or compiled for")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, default time limit {DEFAULT_TIME_LIMIT:g} s")
    if args.sweep:
        tfs = np.arange(args.tf_min, args.tf_max + 1e-9, args.tf_step)
        sweep([p.strip() for p in args.pendulums.split(",") if p.strip()], tfs)
    if args.beyond is not None:
        beyond(args.beyond or [30.0])
    if args.pendulum_file:
        params = resolve_pendulum(args.pendulum_file)
        if args.unseen is not None:
            params = dataclasses.replace(params, cart_mass=params.cart_mass + 1e-9 * args.unseen)
        seconds, result, caught = _timed(args.tf, params, jobs=args.jobs)
        print(_line(args.tf, seconds, result, caught))
        for message in caught:
            print(f"    warning: {message}")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
