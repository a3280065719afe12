"""How the TVLQR weights were chosen: Bryson's rule with the excursions found by random search.

Q = diag(1 / e^2) with e = [e_x, e_th, ..., e_th, e_xd, e_thd, ..., e_thd] (one e_th and
one e_thd for every link) and R = 1 / u^2, the five acceptable excursions drawn
log-uniformly from wide ranges; each candidate is scored by its success count on a
scenario (default ``hard``) over *tuning* trials (run seed 1000, disjoint from the
benchmark's seed 0), stopping early when it is clearly worse than a coin flip. A count over 32 trials is noisy (a binomial
standard deviation of about 2), so the best ``--finalists`` are scored again on
``--final-trials`` trials, and the best of those became the DIP's excursions
(``controllers/tuned/dip/tvlqr.yaml``, read as :class:`controllers.tracking.tvlqr.TVLQRSettings`).
Deterministic for a given ``--seed``.

Run: ``python benchmarks/tune_tvlqr_weights.py --winding paper [--candidates 70] [--trials 32]
[--finalists 6] [--final-trials 120] [--seed 2] [--json benchmarks/results/tvlqr_weights.json]``
(about 30 min on 2 cores). These settings chose the DIP's weights, on the paper's reference
(the default reference was that one then).

``--scenario``, ``--pendulum``, ``--tf`` and ``--winding`` tune for another scenario,
pendulum, swing-up time or end state of the reference (default: the scenario's);
``--controller tvlqr-adaptive`` scores the adaptive controller (its nominal and its
re-planned TVLQR both with the candidate weights); ``--around F`` draws every
excursion within a factor F of the pendulum's tuned ones
(:meth:`controllers.tracking.tvlqr.TVLQRSettings.for_pendulum`) instead of the wide ranges;
``--jobs`` runs the trials in parallel; ``--evaluate`` scores only the defaults on
``--final-trials`` trials.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dip_swingup.catalog import reference_trajectory
from controllers.tracking.tvlqr import TVLQRController, TVLQRSettings, bryson_weights, design_tvlqr
from dip_env.bench import (load_scenario, run_trial, run_trials, scenario_params,
                                with_pendulum)

RANGES = {"e_x": (0.05, 0.6), "e_th": (0.01, 0.3), "e_xd": (0.2, 3.0), "e_thd": (0.3, 20.0),
          "u": (0.2, 10.0)}
TUNING_SEED = 1000


def score(trajectory, scenario, excursions, trials, early_stop=True, controller="tvlqr",
          jobs=1):
    Q, R = bryson_weights(**excursions, n_links=trajectory.params.n_links)
    delay_steps = int(round(scenario["delay"] / scenario["control_period"]))
    if controller == "tvlqr-adaptive":
        from controllers.tracking.adaptive import ReplanningTVLQRController

        # Its nominal TVLQR and the one it designs after the re-plan share these weights.
        design = design_tvlqr(trajectory, dt=scenario["control_period"], Q=Q, R=R)
        controller = ReplanningTVLQRController(trajectory, design, delay_steps=delay_steps)
    else:
        controller = TVLQRController(trajectory, dt=scenario["control_period"], Q=Q, R=R,
                                     delay_steps=delay_steps)
    if jobs != 1:
        # In parallel every trial runs: no early stop.
        return sum(r.success for r in run_trials(controller, scenario, trials=trials,
                                                 seed=TUNING_SEED, n_jobs=jobs))
    successes = 0
    for i in range(trials):
        successes += run_trial(controller, scenario, TUNING_SEED, i).success
        if early_stop and i == trials // 3 and successes < (i + 1) / 2:
            break
    return successes


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=70)
    parser.add_argument("--trials", type=int, default=32)
    parser.add_argument("--finalists", type=int, default=6)
    parser.add_argument("--final-trials", type=int, default=120)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--json", default=None)
    parser.add_argument("--scenario", default="hard", help="scenario name or file (default hard)")
    parser.add_argument("--pendulum", default=None, help="pendulum name or file (default: the "
                                                           "scenario's)")
    parser.add_argument("--tf", type=float, default=None,
                        help="swing-up time of the reference (s; default: the scenario's)")
    parser.add_argument("--winding", default=None,
                        help="end state of the reference: paper, best or e.g. 1,-1,-1 "
                             "(default: the scenario's)")
    parser.add_argument("--controller", default="tvlqr", choices=("tvlqr", "tvlqr-adaptive"),
                        help="the controller scored (default tvlqr)")
    parser.add_argument("--around", type=float, default=None, metavar="F",
                        help="draw each excursion log-uniformly within a factor F of the "
                             "pendulum's default instead of the wide ranges")
    parser.add_argument("--jobs", type=int, default=1,
                        help="parallel trials (no early stop when > 1)")
    parser.add_argument("--evaluate", action="store_true",
                        help="only score the pendulum's default weights on --final-trials")
    args = parser.parse_args(argv)

    scenario = with_pendulum(load_scenario(args.scenario), args.pendulum)
    if args.tf is not None:
        scenario = {**scenario, "tf": args.tf}
    if args.winding is not None:
        scenario = {**scenario, "winding": (args.winding if args.winding in ("paper", "best")
                                            else [int(v) for v in args.winding.split(",")])}
    winding = scenario["winding"]
    trajectory = reference_trajectory("optimal", scenario["tf"], scenario_params(scenario),
                                      winding)
    setting = {"scenario": scenario["name"], "pendulum": scenario["pendulum"]["name"],
               "tf": scenario["tf"], "winding": winding, "tuning_seed": TUNING_SEED,
               "J_reference": trajectory.cost}
    setting["controller"] = args.controller
    defaults = TVLQRSettings.for_pendulum(trajectory.params).excursions
    ranges = (RANGES if args.around is None else
              {k: (defaults[k] / args.around, defaults[k] * args.around) for k in RANGES})
    if args.evaluate:
        excursions = defaults
        s = score(trajectory, scenario, excursions, args.final_trials, early_stop=False,
                  controller=args.controller, jobs=args.jobs)
        print(f"default weights: {s}/{args.final_trials}  {excursions}  {setting}")
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps({**setting, "successes": s,
                                                   "trials": args.final_trials,
                                                   **excursions}, indent=2) + "\n")
        return
    rng = np.random.default_rng(args.seed)
    results = []
    for c in range(args.candidates):
        excursions = {k: float(np.round(np.exp(rng.uniform(np.log(lo), np.log(hi))), 4))
                      for k, (lo, hi) in ranges.items()}
        s = score(trajectory, scenario, excursions, args.trials, controller=args.controller,
                  jobs=args.jobs)
        results.append({"successes": s, "trials": args.trials, **excursions})
        print(f"{c:3d}: {s:2d}/{args.trials}  {excursions}", flush=True)
    results.sort(key=lambda r: -r["successes"])
    finals = []
    for r in results[:args.finalists]:
        excursions = {k: r[k] for k in RANGES}
        s = score(trajectory, scenario, excursions, args.final_trials, early_stop=False,
                  controller=args.controller, jobs=args.jobs)
        finals.append({"successes": s, "trials": args.final_trials, **excursions})
        print(f"final: {s:3d}/{args.final_trials}  {excursions}", flush=True)
    finals.sort(key=lambda r: -r["successes"])
    print("best:", finals[0])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        dip_defaults = (args.scenario == "hard" and args.pendulum is None and args.tf is None
                        and args.winding is None and args.controller == "tvlqr"
                        and args.around is None)
        # The DIP's file keeps its original keys; other settings say what they tuned.
        head = ({"scenario": "hard", "tuning_seed": TUNING_SEED} if dip_defaults
                else {**setting, "ranges": ranges})
        Path(args.json).write_text(json.dumps({**head, "search_seed": args.seed,
                                               "finalists": finals, "search": results},
                                              indent=2) + "\n")


if __name__ == "__main__":
    main()
