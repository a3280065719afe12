"""How many Newton iterations the "transfer" start's refinements need, and what a smaller
iteration limit would lose.

For every pendulum file and swing-up time given, each winding's
:func:`controllers.optimal.transfer.transfer_guesses` is refined by
:func:`controllers.optimal.indirect.solve_indirect` as ``solve`` refines them (30 Newton
iterations per mesh). Printed: the refinements that converged, their Newton iterations (all
meshes), the seconds spent on failed and on converged ones; then, for each smaller limit,
those that converged are refined again with it (a failed one fails with any smaller limit
too), and in how many cases (pendulum, t_f, winding) the start's cheapest extremal would be
lost, and the seconds the limit would save on the failed ones.

    .venv/bin/python benchmarks/transfer_iterations.py benchmarks/pendulums/{heavy_cart,heavy,light,long,mid,scaled,stubby}_dip.yaml \\
        --tf 2.0,2.6,3.4
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from controllers.errors import SolverDidNotConverge
from controllers.optimal.indirect import solve_indirect
from controllers.optimal.transfer import reference_library, transfer_guesses
from controllers.optimal.winding import canonical_windings
from dip_env.model import load_pendulum

SOLVE_LIMIT = 30  # solve_indirect's default, which the transfer start keeps


def refine(guess, tf, winding, limit):
    """(J or None, Newton iterations or None, seconds) of one refinement."""
    start = time.perf_counter()
    try:
        tr = solve_indirect(guess, tf=tf, tol=1e-6, max_nodes=5000, start="transfer",
                            winding=winding, max_iter=limit)
        return tr.cost, tr.settings["newton_iterations"], time.perf_counter() - start
    except SolverDidNotConverge:
        return None, None, time.perf_counter() - start


def refinements(files, times):
    """One record per refinement: case, guess, J (N^2 s), iterations, seconds."""
    rows = []
    for path in files:
        params = load_pendulum(path)
        reference = reference_library(params)
        if reference is None:
            print(f"{path}: no reference library (skipped)")
            continue
        for tf in times:
            for winding in canonical_windings(params.n_links):
                for guess in transfer_guesses(tf, params, winding, reference):
                    cost, iterations, seconds = refine(guess, tf, winding, SOLVE_LIMIT)
                    rows.append({"case": (path, tf, tuple(winding)), "guess": guess,
                                 "J": cost, "iterations": iterations, "seconds": seconds})
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pendulums", nargs="+", help="pendulum files")
    parser.add_argument("--tf", default="2.0,2.6,3.4", help="comma-separated t_f (s)")
    parser.add_argument("--limits", default="15,20,26", help="smaller limits to weigh")
    args = parser.parse_args()
    rows = refinements(args.pendulums, [float(t) for t in args.tf.split(",")])
    converged = [r for r in rows if r["J"] is not None]
    failed_seconds = sum(r["seconds"] for r in rows if r["J"] is None)
    print(f"{len(rows)} refinements, {len(converged)} converged; seconds: failed "
          f"{failed_seconds:.1f}, converged {sum(r['seconds'] for r in converged):.1f}")
    print("Newton iterations of the converged (all meshes): median",
          np.median([r["iterations"] for r in converged]))
    cases = collections.defaultdict(list)
    for r in converged:
        cases[r["case"]].append(r)
    for limit in (int(v) for v in args.limits.split(",")):
        lost = kept_count = 0
        for case, found in cases.items():
            kept = [cost for r in found
                    if (cost := refine(r["guess"], case[1], case[2], limit)[0]) is not None]
            kept_count += len(kept)
            lost += not kept or min(kept) > min(r["J"] for r in found) * (1 + 1e-9)
        print(f"limit {limit}: {kept_count} of {len(converged)} converge; the start's cheapest "
              f"extremal lost in {lost} of {len(cases)} cases; the failed ones' seconds would "
              f"be about {failed_seconds * limit / SOLVE_LIMIT:.1f}")


if __name__ == "__main__":
    main()
