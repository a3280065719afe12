"""The tracking reference chosen for robustness: a scenario's ``winding: robust``.

A pendulum's swing-up can end in several uprights (windings, :mod:`controllers.optimal.winding`),
and the cheapest of their extremals is not always the one a tracking controller holds best
under model error and noise: on the triple's ``tip-realistic`` the cheapest, (1, 1, 1),
succeeds in about a third as many trials as (1, 1, -1). The choice is made in two steps,
both on the scenario itself:

1. **A measure along every candidate.** For each winding whose cheapest extremal stays on
   the track, the catalog's TVLQR design along it and the expected LQR cost of its closed
   loop under the scenario's imperfections at their typical levels, by linear covariance
   propagation (:func:`controllers.tracking.sensitivity.closed_loop_sensitivity`: parameter
   spread, Coulomb friction, sensor and force noise, start spread). The references share
   the design's weights, so their costs compare.
2. **A screening that confirms it.** When the candidate of least expected cost is not also
   the cheapest swing-up, both run ``SCREENING_TRIALS`` tuning trials of the scenario (run
   seed 1000, never the benchmark's evaluation seed 0) under plain ``tvlqr``. The robust
   one is chosen only if it wins significantly more of them (one-sided two-proportion z
   test at the 5% level); otherwise the cheaper one is kept, as ``"best"`` would.

So a measure that is only a linearisation never costs effort without a measured gain.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["SCREENING_SEED", "SCREENING_TRIALS", "Candidate", "WindingChoice",
           "choose_winding", "imperfections_of"]

#: Tuning trials each of the two screened references runs.
SCREENING_TRIALS = 50
#: Run seed of the screening: tuning trials, disjoint from the evaluation seed 0.
SCREENING_SEED = 1000
#: One-sided 5% critical value of the standard normal (the screening's z test).
_Z_CRITICAL = 1.6448536269514722


@dataclass(frozen=True)
class Candidate:
    """One winding's cheapest extremal and how its closed loop fares.

    Attributes
    ----------
    winding : tuple of int
    cost : float
        J of the extremal (N^2 s).
    expected_cost : float or None
        Expected LQR cost of the TVLQR closed loop under the scenario's imperfections; None
        where the candidate was left out (``excluded`` says why).
    handover_cost : float or None
        Its part at t_f, the balance's cost-to-go of the error.
    final_angle_std : tuple of float or None
        RMS angle errors (rad) at t_f.
    screened : tuple of int or None
        (successes, trials) of the screening, where it ran.
    excluded : str or None
        Why the winding is no candidate (its extremal leaves the track, none was found).
    """

    winding: tuple
    cost: float
    expected_cost: float | None = None
    handover_cost: float | None = None
    final_angle_std: tuple | None = None
    screened: tuple | None = None
    excluded: str | None = None


@dataclass(frozen=True)
class WindingChoice:
    """The winding ``"robust"`` stands for in a scenario, and why.

    Attributes
    ----------
    winding : tuple of int
    reason : str
        One line: which measure and screening decided.
    candidates : tuple of Candidate
    """

    winding: tuple
    reason: str
    candidates: tuple

    def summary(self) -> str:
        """One line per candidate and the choice, for a command's output."""
        lines = [f"reference winding {_text(self.winding)} chosen for robustness: {self.reason}"]
        for c in self.candidates:
            if c.excluded is not None:
                lines.append(f"  {_text(c.winding):>12}: J {c.cost:.2f} N^2 s, {c.excluded}")
                continue
            screened = ("" if c.screened is None else
                        f", screening {c.screened[0]}/{c.screened[1]}")
            lines.append(f"  {_text(c.winding):>12}: J {c.cost:.2f} N^2 s, expected closed-loop "
                         f"cost {c.expected_cost:.3g} (at t_f {c.handover_cost:.3g}), final angle "
                         f"RMS {', '.join(f'{v:.3f}' for v in c.final_angle_std)} rad{screened}")
        return "\n".join(lines)


def _text(winding) -> str:
    return "(" + ", ".join(f"{w:+d}" for w in winding) + ")"


def imperfections_of(scenario: dict):
    """The :class:`controllers.tracking.sensitivity.Imperfections` of a scenario at their
    typical levels (a family's ranges at their middle): quantisation adds its uniform
    variance (step^2 / 12) to the position noise; differenced rates
    (``rate_measurement: difference``) have the noise of two positions over a period."""
    from controllers.tracking.sensitivity import Imperfections
    from dip_env.bench.scenario import nominal_scenario

    sc = nominal_scenario(scenario)

    def pair(key):
        return np.broadcast_to(np.asarray(sc[key], float).ravel(), (2,))

    position = np.sqrt(pair("position_noise") ** 2 + pair("quantization") ** 2 / 12.0)
    if sc["rate_measurement"] == "difference":
        rate = math.sqrt(2.0) * position / float(sc["control_period"])
    else:
        rate = pair("velocity_noise")
    return Imperfections(param_spread=float(sc["param_spread"]),
                         cart_friction=float(sc["cart_friction"]),
                         joint_friction=float(sc["joint_friction"]),
                         position_std=tuple(position), rate_std=tuple(rate),
                         force_std=float(sc["action_noise"]),
                         start_half_width=float(sc["start_noise"]))


def choose_winding(scenario: dict, *, reference, design, tracker,
                   trials: int = SCREENING_TRIALS) -> WindingChoice:
    """The winding of the reference to track on a scenario, chosen for robustness.

    :func:`dip_swingup.catalog.winding_choice` calls it with the catalog's own references,
    designs and ``tvlqr``, once per process for each scenario.

    Parameters
    ----------
    scenario : dict
        A validated scenario or family; its ``winding`` is ignored.
    reference : callable
        ``reference(tf, params, winding)``: the cheapest extremal of a winding (a
        Trajectory); one whose cart leaves the track is no candidate.
    design : callable
        ``design(tf, dt, params, winding)``: the TVLQR design along it.
    tracker : callable
        ``tracker(scenario)``: the screening's controller for the scenario with a pinned
        winding.
    trials : int
        Screening trials per reference.

    Returns
    -------
    WindingChoice

    Raises
    ------
    ValueError
        When no winding has an extremal on the track at the scenario's t_f, or ``trials``
        is not a positive integer.
    """
    from controllers.errors import SolverDidNotConverge
    from controllers.optimal.winding import canonical_windings
    from controllers.tracking.sensitivity import closed_loop_sensitivity
    from dip_env.bench import run_trials, summarise
    from dip_env.bench.scenario import nominal_scenario, scenario_params

    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    nominal = nominal_scenario(scenario)
    params = scenario_params(nominal)
    tf, dt = float(nominal["tf"]), float(nominal["control_period"])
    imperfections = imperfections_of(scenario)
    candidates = []
    for winding in canonical_windings(params.n_links):
        winding = tuple(int(w) for w in winding)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # off the track: said below
                extremal = reference(tf, params, winding)
        except SolverDidNotConverge as exc:
            candidates.append(Candidate(winding, math.inf, excluded=f"no extremal ({exc})"))
            continue
        cart = np.abs(np.asarray(extremal.x)[:, 0]).max()
        if cart > params.track_half_length:
            candidates.append(Candidate(winding, float(extremal.cost),
                                        excluded="its extremal leaves the track"))
            continue
        s = closed_loop_sensitivity(design(tf, dt, params, winding), params, imperfections)
        candidates.append(Candidate(winding, float(extremal.cost), s.expected_cost,
                                    s.handover_cost, tuple(float(v) for v in s.final_angle_std)))
    usable = [c for c in candidates if c.excluded is None]
    if not usable:
        raise ValueError(f"no winding has a swing-up on the track at t_f = {tf:g} s "
                         f"({', '.join(_text(c.winding) + ': ' + c.excluded for c in candidates)})")
    cheapest = min(usable, key=lambda c: c.cost)
    robust = min(usable, key=lambda c: c.expected_cost)
    if robust is cheapest:
        return WindingChoice(cheapest.winding, "the cheapest swing-up also strays least",
                             tuple(candidates))
    screened = {}
    for c in (cheapest, robust):
        pinned = {**scenario, "winding": list(c.winding)}
        stats = summarise(run_trials(tracker(pinned), pinned, trials=trials, seed=SCREENING_SEED))
        screened[c.winding] = (int(stats["successes"]), int(stats["trials"]))
    candidates = [Candidate(**{**c.__dict__, "screened": screened.get(c.winding)})
                  for c in candidates]
    z = _two_proportion_z(screened[robust.winding], screened[cheapest.winding])
    ratio = cheapest.expected_cost / robust.expected_cost
    if z > _Z_CRITICAL:
        reason = (f"it strays least (expected cost {ratio:.2f}x lower than the cheapest's) and "
                  f"won significantly more screening trials (z = {z:.2f} > {_Z_CRITICAL:.2f})")
        return WindingChoice(robust.winding, reason, tuple(candidates))
    reason = (f"the cheapest; {_text(robust.winding)} strays less ({ratio:.2f}x lower expected "
              f"cost) but did not win significantly more screening trials (z = {z:.2f})")
    return WindingChoice(cheapest.winding, reason, tuple(candidates))


def _two_proportion_z(a: tuple, b: tuple) -> float:
    """z of the one-sided test that success rate a exceeds b (pooled variance); 0 where
    both are all successes or all failures."""
    (ka, na), (kb, nb) = a, b
    pooled = (ka + kb) / (na + nb)
    var = pooled * (1 - pooled) * (1 / na + 1 / nb)
    return 0.0 if var == 0 else (ka / na - kb / nb) / math.sqrt(var)
