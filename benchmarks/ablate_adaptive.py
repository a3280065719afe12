"""How ``tvlqr-adaptive``'s settings were chosen, and what each of its parts is worth.

On tuning trials (run seed 1000, disjoint from the benchmark's seed 0) of ``hard``
and of ``hard`` with +-20% parameters, it counts successes of

* ``identified``: the controller as shipped, identification at ``identify_at``;
* ``nominal``: the same re-plan and TVLQR redesign, but for the nominal model
  (only the cart friction is identified): is re-planning from the measured state enough?
* ``true``: the same for the simulator's true parameters (an oracle no real
  controller has): the most identification could give;
* ``no-friction``: as shipped but without the compensation of the identified
  cart friction (also on ``hard`` with 3 N of cart friction);

for several identification times, with the lead fixed at the shipped
:attr:`controllers.tracking.adaptive.AdaptiveSettings.replan_lead`. Plain ``tvlqr`` on the same trials is the baseline.
Writes nothing; prints one line per setting.

Run: ``python benchmarks/ablate_adaptive.py [--trials 100] [--jobs 2]``
(about 0.3 s per trial and core).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from controllers.tracking.adaptive import ReplanningTVLQRController
from dip_swingup.catalog import make_controller
from dip_env.bench import load_scenario, run_trial, trial_scales, validate_scenario

SEED = 1000


class _Variant(ReplanningTVLQRController):
    """The adaptive controller with the identified model replaced, for the ablation."""

    def __init__(self, *args, model: str, scenario: dict, **kwargs):
        super().__init__(*args, **kwargs)
        self.model, self.scenario, self.trial = model, scenario, 0

    def _identify(self, states, forces):
        identified = super()._identify(states, forces)  # also estimates the cart friction
        if self.model == "nominal":
            return self.params
        if self.model == "true":
            return self.params.scaled(**trial_scales(self.scenario, SEED, self.trial))
        return identified


def _successes(scenario, model, identify_at, trials):
    if model == "tvlqr":
        controller = make_controller("tvlqr", scenario)
    else:
        shipped = make_controller("tvlqr-adaptive", scenario)
        controller = _Variant(shipped.trajectory, shipped.nominal.design,
                              delay_steps=shipped.delay_steps,
                              settings=replace(shipped.settings, identify_at=identify_at),
                              model="identified" if model == "no-friction" else model,
                              scenario=scenario, friction_compensation=model != "no-friction")
    count = 0
    for i in range(trials):
        controller.trial = i
        count += run_trial(controller, scenario, SEED, i).success
    return count


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--winding", default="paper",
                        help="the reference (default paper: the one the committed results were "
                             "measured on; 'best' for today's default)")
    args = parser.parse_args(argv)
    from joblib import Parallel, delayed

    hard = validate_scenario({**load_scenario("hard"), "winding": args.winding})
    wide = validate_scenario({**hard, "name": "hard, +-20%", "param_spread": 0.2})
    friction = validate_scenario({**hard, "name": "hard, 3 N", "cart_friction": 3.0})
    jobs = [(sc, "tvlqr", None) for sc in (hard, wide, friction)]
    jobs += [(hard, model, 0.5) for model in ("identified", "nominal", "true", "no-friction")]
    jobs += [(friction, model, 0.5) for model in ("identified", "no-friction")]
    jobs += [(wide, "identified", t) for t in (0.3, 0.4, 0.5, 0.6, 0.7)]
    jobs += [(wide, "true", t) for t in (0.5, 1.0)]
    counts = Parallel(n_jobs=args.jobs, backend="loky")(
        delayed(_successes)(sc, model, t, args.trials) for sc, model, t in jobs)
    lead = make_controller("tvlqr-adaptive", hard).settings.replan_lead
    print(f"successes of {args.trials} tuning trials (run seed {SEED}), lead {lead} s")
    for (sc, model, t), k in zip(jobs, counts):
        when = "" if t is None else f", identify at {t:.1f} s"
        print(f"  {sc['name']:12s} {model:12s}{when:22s} {k}/{args.trials}")


if __name__ == "__main__":
    main()
