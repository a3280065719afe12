"""J*(t_f) per winding at chosen swing-up times, each with its direct-method check.

For every t_f: ``solve(tf)`` (best over windings, the default), then for every
winding's extremal the direct Hermite-Simpson transcription seeded from it on
200 and 400 intervals (fourth order: the two differ by about 1/16 of the
200-interval error, and neither may fall below the extremal by more than that
error, or the extremal would not be a minimum), its cart range and peak force.

    .venv/bin/python benchmarks/windings_table.py [--tfs 1.5,2.0,2.2,2.5,3.0,4.0,5.0,6.0]
"""

from __future__ import annotations

import argparse
import os

from controllers.optimal.direct import solve_direct
from controllers.optimal.swingup import solve_windings
from controllers.optimal.winding import format_winding


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tfs", default="1.5,2.0,2.2,2.5,3.0,4.0,5.0,6.0")
    args = parser.parse_args(argv)
    tfs = [float(v) for v in args.tfs.split(",")]
    print("| t_f (s) | winding | J* indirect (N^2 s) | J direct 200 | J direct 400 | "
          "descent 400 (rel.) | cart range (m) | peak force (N) | start | solve_seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for tf in tfs:
        best, per_winding = solve_windings(tf)
        for w, tr in per_winding.items():
            if not hasattr(tr, "cost"):
                print(f"| {tf:g} | {format_winding(w)} | failed: {tr} | | | | | | | |")
                continue
            d200 = solve_direct(tf, tr.params, guess=tr, n_intervals=200)
            d400 = solve_direct(tf, tr.params, guess=tr, n_intervals=400)
            mark = " (best)" if tr is best else ""
            print(f"| {tf:g} | {format_winding(w)}{mark} | {tr.cost:.6f} | {d200.cost:.6f} | "
                  f"{d400.cost:.6f} | {(tr.cost - d400.cost) / tr.cost:.1e} | "
                  f"{tr.cart_range:.3f} | {tr.max_force:.1f} | {tr.extra['start']} | "
                  f"{best.settings['solve_seconds']:.3f} (all windings) |", flush=True)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
