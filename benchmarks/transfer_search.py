"""How far the "transfer" start's window and spacing reach: every stored extremal near each
case carried over and refined, then which choices of window and spacing would have found the
cheapest extremal known.

For every pendulum file and swing-up time given (a case):

1. every stored extremal of the reference library (:func:`controllers.optimal.transfer.
   reference_library`) within ``--window`` of the mapped time, of every canonical winding, is
   carried over three ways (in its own time, stretched to t_f, stretched with its costate
   carried: :func:`~controllers.optimal.transfer.transferred`) and refined by
   :func:`controllers.optimal.indirect.solve_indirect`; the effort (or the failure) and the
   seconds of each are recorded;
2. ``solve(tf, params, starts=COLD_STARTS)`` gives the cold starts' answer;
3. the cheapest of all of that is the case's "known" optimum.

Then for each rule (ways, window, spacing, as :func:`~controllers.optimal.transfer.
transfer_guesses` applies them) it prints how many cases the rule, together with the cold
starts, leaves more than 0.2 % above the known optimum, and the refinements and seconds it
would spend. The shipped rule (:data:`~controllers.optimal.transfer.TRANSFER_WINDOW`,
:data:`~controllers.optimal.transfer.TRANSFER_SPACING`, the first two ways) is marked.

    .venv/bin/python benchmarks/transfer_search.py benchmarks/pendulums/heavy_dip.yaml \\
        benchmarks/pendulums/light_dip.yaml benchmarks/pendulums/mid_dip.yaml \\
        --tf 2.0,2.5,3.0,3.5,4.5 --json benchmarks/results/transfer_search.json
    .venv/bin/python benchmarks/transfer_search.py --analyse benchmarks/results/transfer_search.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.swingup import COLD_STARTS, solve
from controllers.optimal.transfer import (TRANSFER_SPACING, TRANSFER_WINDOW, mapped_time,
                                          reference_library, transferred)
from controllers.optimal.winding import canonical_windings, format_winding
from dip_env.model import load_pendulum

#: The ways an extremal is carried over, in the order the rows store them.
WAYS = ("own time", "stretched", "stretched with costate")
#: The ways the "transfer" start uses (transfer_guesses: own time, then stretched).
SHIPPED_WAYS = (0, 1)
#: A case counts as missed above this relative excess over the known optimum.
MISS = 2e-3


def run_case(path: str, tf: float, window: float) -> dict:
    """Every stored extremal near one case, carried over every way and refined."""
    params = load_pendulum(path)
    library = reference_library(params)
    if library is None:
        raise SystemExit(f"{path}: no shipped pendulum with {params.n_links} links to carry "
                         f"extremals over from, or a shipped pendulum itself")
    mapped = mapped_time(tf, params, library.params)
    case = {"pendulum": path, "tf": tf, "mapped_tf": mapped, "windings": {}}
    for winding in canonical_windings(params.n_links):
        idx = library.indices(winding)
        distance = np.abs(np.log(library.tf[idx] / mapped))
        rows = []
        for k in np.argsort(distance, kind="stable"):
            if distance[k] > window + 1e-12:
                break
            stored = library.trajectory(int(idx[k]))
            row = {"tf_ref": float(library.tf[idx[k]]), "distance": float(distance[k]),
                   "J": [], "seconds": []}
            for way in range(len(WAYS)):
                guess = transferred(stored, params, stored.tf if way == 0 else tf,
                                    costate=way == 2)
                start = time.perf_counter()
                try:
                    cost = solve_indirect(guess, tf=tf, winding=winding).cost
                except SolverDidNotConverge:
                    cost = None
                row["J"].append(cost)
                row["seconds"].append(time.perf_counter() - start)
            rows.append(row)
        case["windings"][format_winding(winding)] = rows
    start = time.perf_counter()
    try:
        case["cold"] = solve(tf, params, starts=COLD_STARTS).cost
    except SolverDidNotConverge:
        case["cold"] = None
    case["cold_seconds"] = time.perf_counter() - start
    return case


def apply_rule(case: dict, ways, window: float, spacing: float):
    """(cheapest effort, refinements, seconds) of one rule on one recorded case."""
    best, count, seconds = math.inf, 0, 0.0
    for rows in case["windings"].values():
        chosen = []
        for row in rows:
            if row["distance"] > window + 1e-12:
                break
            if row["tf_ref"] not in chosen:
                if any(abs(math.log(row["tf_ref"] / c)) < spacing - 1e-12 for c in chosen):
                    continue
                chosen.append(row["tf_ref"])
            for way in ways:
                count += 1
                seconds += row["seconds"][way]
                if row["J"][way] is not None:
                    best = min(best, row["J"][way])
    return best, count, seconds


def known_optimum(case: dict) -> float:
    every = apply_rule(case, range(len(WAYS)), math.inf, 0.0)[0]
    return min(every, math.inf if case["cold"] is None else case["cold"])


def analyse(cases: list) -> list:
    """One line per rule: cases missed, refinements and seconds, over all cases."""
    rules = [(SHIPPED_WAYS, TRANSFER_WINDOW, TRANSFER_SPACING)]
    for ways in ((0, 1), (0, 1, 2), (1,), (2,)):
        for window in (0.2, 0.25, 0.3, 0.35):
            for spacing in (0.0, 0.025, 0.035, 0.05):
                if (ways, window, spacing) not in rules:
                    rules.append((ways, window, spacing))
    cold_missed = [c for c in cases if c["cold"] is None
                   or c["cold"] > known_optimum(c) * (1 + MISS)]
    lines = [f"{len(cases)} cases; the cold starts alone miss {len(cold_missed)}"]
    for ways, window, spacing in rules:
        missed, count, seconds = [], 0, 0.0
        for case in cases:
            best, n, s = apply_rule(case, ways, window, spacing)
            count, seconds = count + n, seconds + s
            final = min(best, math.inf if case["cold"] is None else case["cold"])
            gap = final / known_optimum(case) - 1
            if gap > MISS:
                missed.append(f"{case['pendulum'].split('/')[-1]} {case['tf']:g} s "
                              f"+{100 * gap:.1f}%")
        mark = "  <- shipped" if (ways, window, spacing) == rules[0] else ""
        lines.append(f"ways {','.join(str(w) for w in ways):6s} window {window:.2f} spacing "
                     f"{spacing:.3f}: missed {len(missed):2d}, {count:5d} refinements, "
                     f"{seconds:6.1f} s {missed}{mark}")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pendulums", nargs="*", help="pendulum files (YAML/JSON)")
    ap.add_argument("--tf", default="2.0,2.5,3.0,3.5,4.5", help="comma-separated t_f (s)")
    ap.add_argument("--window", type=float, default=0.35,
                    help="carry over every stored extremal this near (log t_f)")
    ap.add_argument("--json", help="write the recorded cases here")
    ap.add_argument("--analyse", nargs="*", metavar="JSON", default=None,
                    help="only analyse recorded cases (one or more --json files)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    if args.analyse is not None:
        cases = [c for path in args.analyse for c in json.loads(open(path).read())["cases"]]
    else:
        if not args.pendulums:
            ap.error("give pendulum files, or --analyse JSON")
        cases = []
        for path in args.pendulums:
            for tf in (float(v) for v in args.tf.split(",")):
                cases.append(run_case(path, tf, args.window))
                known = known_optimum(cases[-1])
                print(f"{path} t_f = {tf:g} s: known optimum {known:.6g} N^2 s, cold starts "
                      f"{cases[-1]['cold']}", flush=True)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"ways": WAYS, "window": args.window, "cases": cases}, fh, indent=1)
    for line in analyse(cases):
        print(line)


if __name__ == "__main__":
    main()
