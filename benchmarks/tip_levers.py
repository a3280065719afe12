"""The triple's tracking levers (issue 11), one at a time, on tuning trials.

Builds one catalog controller (``tvlqr-adaptive`` by default) for a scenario, with its
TVLQR excursions and constructor arguments changed by ``--excursions`` and ``--settings``
(JSON; for ``tvlqr-adaptive``, fields of
:class:`controllers.tracking.adaptive.AdaptiveSettings` change its settings, the other keys
are constructor arguments), and runs it on *tuning* trials (``--seed``, never the benchmark's seed 0). Used
with ``tip-realistic`` (seed 1000) and with the tuning family ``benchmarks/tip-family.yaml``
(seed 2000), which draws tip-realistic's imperfection levels from ranges per trial, so
that nothing is tuned to one point. Prints one ``RESULT`` line; ``--json`` appends it to
a file. The README's "The triple pendulum" > "Tracking" lists what each lever did.

Run::

    python benchmarks/tip_levers.py --scenario benchmarks/tip-family.yaml --seed 2000 \\
        --trials 100 --settings '{"replan_interval": 0.02}'
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import dataclasses

from controllers.tracking.tvlqr import (TVLQRSettings, design_tvlqr, friction_robust_balance_gain,
                                        with_balance_gain)
from dip_env.bench import (load_scenario, nominal_scenario, run_trials, scenario_params,
                                summarise, validate_scenario)
from dip_swingup.catalog import make_controller, reference_trajectory, scenario_winding


def build(name: str, scenario: dict, excursions: dict | None, settings: dict,
          lqr_balance: bool = False):
    """The catalog's controller ``name`` with other excursions and constructor arguments.

    ``lqr_balance``: balance with the LQR's gain, not the friction-robust one of N = 3.
    """
    if not excursions and not settings and not lqr_balance:
        return make_controller(name, scenario)
    nominal = nominal_scenario(scenario)
    params = scenario_params(nominal)
    n = params.n_links
    trajectory = reference_trajectory("optimal", float(nominal["tf"]), params,
                                      scenario_winding(nominal))
    dt = nominal["control_period"]
    tuned = TVLQRSettings.for_pendulum(params)
    Q, R = (dataclasses.replace(tuned, **excursions).weights(n) if excursions
            else (None, None))
    design = design_tvlqr(trajectory, dt=dt, Q=Q, R=R, settings=tuned)
    # As the catalog: the balance gain robust to friction where N has one (N = 3).
    gain = None if lqr_balance else friction_robust_balance_gain(design, params, tuned)
    if gain is not None:
        design = with_balance_gain(design, gain)
    delay_steps = int(round(nominal["delay"] / dt))
    settings = dict(settings)
    if name == "tvlqr-adaptive":
        from controllers.tracking.adaptive import AdaptiveSettings, ReplanningTVLQRController

        if "balance_excursions" in settings:  # only the changed ones need be given
            settings["balance_excursions"] = {**tuned.excursions, **(excursions or {}),
                                              **settings["balance_excursions"]}
        fields = {f.name for f in dataclasses.fields(AdaptiveSettings)}
        adaptive = dataclasses.replace(AdaptiveSettings.for_pendulum(params),
                                       **{k: v for k, v in settings.items() if k in fields})
        return ReplanningTVLQRController(
            trajectory, design, delay_steps=delay_steps, settings=adaptive,
            **{"balance_gain": gain, **{k: v for k, v in settings.items() if k not in fields}})
    if name == "tvlqr-rig":
        from controllers.tracking.rig import RigController, RigSettings

        # For the rig, the settings are changes to its RigSettings, by group.
        rig = RigSettings.for_pendulum(params, tf=float(nominal["tf"]), dt=dt).replaced(settings)
        pos, quant = nominal["position_noise"], nominal["quantization"]
        return RigController(trajectory, design, rig, delay_steps=delay_steps,
                             force_lag=nominal["force_lag"], position_std=[pos[0]] + [pos[1]] * n,
                             quantization=[quant[0]] + [quant[1]] * n)
    if name == "tvlqr-kf":
        from controllers.estimation.kalman import PositionKalmanEstimator
        from controllers.tracking.tvlqr import TVLQRController

        controller = TVLQRController(trajectory, design=design, delay_steps=delay_steps)
        pos, quant = nominal["position_noise"], nominal["quantization"]
        controller.estimator = PositionKalmanEstimator(
            design, position_std=[max(s, 1e-4) for s in [pos[0]] + [pos[1]] * n],
            quantization=[quant[0]] + [quant[1]] * n, **settings)
        controller.reset()
        return controller
    raise ValueError(f"no settings for {name!r}; use tvlqr-adaptive, tvlqr-rig or tvlqr-kf")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="tip-realistic")
    parser.add_argument("--controller", default="tvlqr-adaptive")
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--excursions", default="{}", help="JSON: TVLQR excursions to change")
    parser.add_argument("--settings", default="{}", help="JSON: constructor arguments")
    parser.add_argument("--tf", type=float, default=None,
                        help="swing-up time (s) of the reference (default: the scenario's)")
    parser.add_argument("--lqr-balance", action="store_true",
                        help="balance with the LQR's gain instead of the friction-robust one")
    parser.add_argument("--json", default=None, help="append the result to this JSON file")
    args = parser.parse_args(argv)
    if args.seed == 0:
        parser.error("seed 0 is the benchmark's evaluation seed; tune on another")
    scenario = load_scenario(args.scenario)
    if args.tf is not None:
        scenario = validate_scenario({**scenario, "tf": args.tf})
    excursions, settings = json.loads(args.excursions), json.loads(args.settings)
    controller = build(args.controller, scenario, excursions, settings, args.lqr_balance)
    start = time.perf_counter()
    results = run_trials(controller, scenario, trials=args.trials, seed=args.seed)
    stats = summarise(results)
    row = {"scenario": args.scenario, "controller": args.controller, "seed": args.seed,
           "tf": scenario["tf"], "lqr_balance": args.lqr_balance,
           "excursions": excursions, "settings": settings, **stats,
           "terminated": sum(r.terminated for r in results),
           "failed_trials": [i for i, r in enumerate(results) if not r.success],
           "seconds": time.perf_counter() - start}
    print(f"RESULT {args.controller} {args.scenario} seed {args.seed} t_f {scenario['tf']:g}"
          f"{' LQR balance' if args.lqr_balance else ''} excursions {excursions} "
          f"settings {settings}: {stats['successes']}/{stats['trials']}, residual "
          f"{stats['residual_rms_median']}, {row['terminated']} terminated", flush=True)
    if args.json:
        path = Path(args.json)
        rows = json.loads(path.read_text())["rows"] if path.exists() else []
        path.write_text(json.dumps({"command": "python benchmarks/tip_levers.py ...",
                                    "rows": rows + [row]}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
