"""The triple pendulum's swing-ups below the shortest time of its extremal library.

The indirect solver does not converge for the triple below about 1.95 s, so
``solve(tf, tip)`` finds no extremal there and the library
(``controllers/optimal/extremals/tip.npz``) starts at 2.0 s. The direct method does
converge: for every winding, starting from the library's shortest extremal,
Hermite-Simpson collocation (``--intervals`` intervals) continues downwards in
steps of ``--step`` s, each solve seeded from the previous one (squeezed in
time), halving the step where it fails. At every time of the grid it records J,
J on twice the intervals (the discretisation check: Hermite-Simpson converges
at fourth order), the peak force, the cart's range and largest excursion, and
whether the indirect solver converges from the direct solution.

The summary gives, per winding and over all, the shortest time whose optimum
stays within the pendulum file's force limit and track: the shortest swing-up
time the force limit allows, as far as this continuation reaches.

    .venv/bin/python benchmarks/tip_short_times.py --json benchmarks/results/tip_short_times.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.library import shipped_library
from controllers.optimal.winding import format_winding
from dip_env.model import pendulum_record, resolve_pendulum


def _entry(tf, trajectory, check, indirect, params):
    x = trajectory.x[:, 0]
    return {"tf": tf, "J": trajectory.cost, "J_check": check.cost if check is not None else None,
            "max_force": trajectory.max_force, "cart_range": trajectory.cart_range,
            "cart_max_abs": float(np.abs(x).max()),
            "within_force_limit": bool(trajectory.max_force <= params.force_limit),
            "within_track": bool(np.abs(x).max() <= params.track_half_length),
            "indirect": indirect}


def continue_down(params, lib, winding, tf_min, step, intervals):
    """Direct continuation of one winding from the library's shortest extremal down to
    ``tf_min`` on the grid of ``step``; list of entries (see the module docstring)."""
    idx = lib.indices(winding)
    current = lib.trajectory(idx[0])
    tf_now = float(lib.tf[idx[0]])
    targets = np.round(np.arange(tf_now - step, tf_min - 1e-9, -step), 6)
    entries = []
    for target in targets:
        h = tf_now - target
        while tf_now > target + 1e-9:
            t_next = max(target, round(tf_now - h, 6))
            try:
                current = solve_direct(t_next, params, guess=current, n_intervals=intervals,
                                       winding=winding)
                tf_now = t_next
            except SolverDidNotConverge:
                h /= 2
                if h < step / 16:
                    return entries
        try:
            check = solve_direct(target, params, guess=current, n_intervals=2 * intervals,
                                 winding=winding)
        except SolverDidNotConverge:
            check = None
        try:
            solve_indirect(current, winding=winding)
            indirect = "converged"
        except SolverDidNotConverge as exc:
            indirect = f"failed ({exc.solver_message})"
        entries.append(_entry(float(target), current, check, indirect, params))
        e = entries[-1]
        print(f"[{format_winding(winding)}] t_f = {target:.2f} s: J = {e['J']:.2f} (x2 intervals "
              f"{e['J_check'] if e['J_check'] is None else round(e['J_check'], 2)}), peak "
              f"{e['max_force']:.1f} N, |x| <= {e['cart_max_abs']:.2f} m, indirect {indirect}",
              flush=True)
    return entries


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pendulum", default="tip")
    parser.add_argument("--tf-min", type=float, default=1.2)
    parser.add_argument("--step", type=float, default=0.05)
    parser.add_argument("--intervals", type=int, default=200)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    params = resolve_pendulum(args.pendulum)
    lib = shipped_library(params)
    if lib is None:
        sys.exit(f"tip_short_times: no extremal library ships for pendulum {args.pendulum!r}")
    results, shortest = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for w in lib.windings:
            entries = continue_down(params, lib, w, args.tf_min, args.step, args.intervals)
            results[format_winding(w)] = entries
            ok = [e["tf"] for e in entries if e["within_force_limit"] and e["within_track"]]
            shortest[format_winding(w)] = min(ok) if ok else None
    feasible = [t for t in shortest.values() if t is not None]
    summary = {"shortest_within_limits": shortest,
               "shortest_overall": min(feasible) if feasible else None,
               "force_limit": params.force_limit, "track_half_length": params.track_half_length}
    print(json.dumps(summary))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as fh:
            json.dump({"pendulum": pendulum_record(args.pendulum),
                       "command": "python benchmarks/tip_short_times.py " + " ".join(
                           argv if argv is not None else sys.argv[1:]),
                       "step": args.step, "intervals": args.intervals, "windings": results,
                       "summary": summary}, fh, indent=1, allow_nan=False)


if __name__ == "__main__":
    main()
