"""Which reference the triple's controllers should track: swing-up time and winding, measured.

For every swing-up time of ``--tfs`` and every winding of ``--windings`` (default all
canonical ones of the triple), the controllers of ``--controllers`` run on the
``tip-realistic`` scenario (or ``--scenario``) with that t_f and winding, on *tuning*
trials (run seed ``--seed``, 1000 by default, never the benchmark's seed 0). The
references are the catalog's (refined from the triple's extremal library, ``controllers/optimal/extremals/tip.npz``), so
the measurement is of what ``dip-swingup robustness`` will run. Deterministic.

Run::

    python benchmarks/tip_tracking.py --tfs 2.5,3.0 --trials 20 \\
        --json benchmarks/results/tip_tracking.json
    python benchmarks/tip_tracking.py --scenario benchmarks/tip-family.yaml --seed 2000 \\
        --tfs 2.5,3.0 --windings 1,1,-1 --controllers tvlqr-adaptive --trials 100
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from controllers.errors import SolverDidNotConverge
from controllers.optimal.winding import canonical_windings, format_winding
from dip_env.bench import load_scenario, run_trials, summarise, validate_scenario
from dip_swingup.catalog import controller_reference, make_controller

TUNING_SEED = 1000


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="tip-realistic")
    parser.add_argument("--tfs", default="2.5", help="comma-separated swing-up times (s)")
    parser.add_argument("--windings", default=None,
                        help="semicolon-separated windings, e.g. '1,1,1;1,-1,-1' (default all "
                             "canonical)")
    parser.add_argument("--controllers", default="tvlqr,tvlqr-adaptive")
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=TUNING_SEED, help="run seed (not 0)")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.seed == 0:
        parser.error("seed 0 is the benchmark's evaluation seed; tune on another")
    base = load_scenario(args.scenario)
    n = len(base["pendulum"]["link_masses"])
    windings = (canonical_windings(n) if args.windings is None else
                [tuple(int(v) for v in w.split(",")) for w in args.windings.split(";")])
    rows = []
    for tf in (float(v) for v in args.tfs.split(",")):
        for w in windings:
            scenario = validate_scenario({**base, "tf": tf, "winding": list(w)})
            for name in args.controllers.split(","):
                t0 = time.perf_counter()
                try:
                    controller = make_controller(name, scenario)
                except SolverDidNotConverge as exc:
                    rows.append({"tf": tf, "winding": list(w), "controller": name,
                                 "error": exc.solver_message})
                    print(f"t_f {tf:g} {format_winding(w)} {name}: {exc.solver_message}")
                    continue
                reference = controller_reference(name, scenario)
                stats = summarise(run_trials(controller, scenario, trials=args.trials,
                                             seed=args.seed, n_jobs=args.jobs))
                rows.append({"tf": tf, "winding": list(w), "controller": name,
                             "seed": args.seed, "J_reference": reference.cost,
                             "max_force_reference": reference.max_force,
                             "cart_range_reference": reference.cart_range,
                             "seconds": time.perf_counter() - t0, **stats})
                print(f"t_f {tf:g} {format_winding(w):>9} {name:>15}: "
                      f"{stats['successes']}/{stats['trials']} (reference J "
                      f"{reference.cost:.1f}, peak {reference.max_force:.1f} N)", flush=True)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(
            {"scenario": args.scenario, "tuning_seed": args.seed, "trials": args.trials,
             "command": "python benchmarks/tip_tracking.py " + " ".join(
                 sys.argv[1:] if argv is None else argv),
             "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
