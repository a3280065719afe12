"""How the library start serves the swing-up times between the shipped library's grid points.

For the midpoint of every grid interval and every winding, ``solve(tf, winding=w)``
is run and the way it got its extremal is counted: from the nearer stored extremal,
from the other one, through the 200-interval direct fallback, or from the cold
starts (the library start failed). Prints the counts and every case beyond the
first.

    .venv/bin/python benchmarks/library_coverage.py
"""

from __future__ import annotations

import argparse
import warnings

from controllers.optimal.library import shipped_library
from controllers.optimal.swingup import solve


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    lib = shipped_library()
    counts = {"nearer neighbour": 0, "other neighbour": 0, "direct fallback": 0,
              "cold starts": 0}
    others = []
    for w in lib.windings:
        grid = lib.tf[lib.indices(w)]
        for tf in 0.5 * (grid[:-1] + grid[1:]):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                tr = solve(float(tf), winding=w)
            outcome = tr.extra["starts"]["library"]
            attempts = outcome["attempts"] if isinstance(outcome, dict) else []
            if tr.extra["start"] != "library":
                kind = "cold starts"
            elif any(a.startswith("direct") and "J =" in a for a in attempts):
                kind = "direct fallback"
            elif len(attempts) > 1:
                kind = "other neighbour"
            else:
                kind = "nearer neighbour"
            counts[kind] += 1
            if kind != "nearer neighbour":
                others.append(f"  t_f = {tf:.3f} s, winding {w}: {kind}; {attempts}")
    total = sum(counts.values())
    print(f"{total} (winding, midpoint) cases: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    print("\n".join(others))


if __name__ == "__main__":
    main()
