"""The tracking reference chosen for robustness: a scenario's ``winding: robust``.

A pendulum's swing-up can end in several uprights (windings, :mod:`controllers.optimal.winding`),
and the cheapest of their extremals is not always the one a tracking controller holds best
under model error and noise: on the triple's ``tip-realistic`` the cheapest, (1, 1, 1),
succeeds in about a third as many trials as (1, 1, -1). The choice is made in two steps,
both on the scenario itself:

1. **A measure along every candidate.** For each winding whose reference stays on the track
   (its cheapest extremal, or where that passes the re-plans' cart bound the cheapest
   swing-up that keeps within it: :func:`dip_swingup.catalog.reference_trajectory`), the
   catalog's TVLQR design along it and the expected LQR cost of its closed
   loop under the scenario's imperfections at their typical levels, by linear covariance
   propagation (:func:`controllers.tracking.sensitivity.closed_loop_sensitivity`: parameter
   spread, Coulomb friction, sensor and force noise, start spread). The references share
   the design's weights, so their costs compare.
2. **A screening that confirms it.** When the candidate of least expected cost is not also
   the cheapest swing-up, both run up to ``SCREENING_TRIALS`` tuning trials of the scenario
   (run seed 1000, never the benchmark's evaluation seed 0) under plain ``tvlqr``, in looks
   of ``SCREENING_LOOK`` trials each. The robust one is chosen only if it wins
   significantly more of them (one-sided two-proportion z test at the 5% level); otherwise
   the cheaper one is kept, as ``"best"`` would.

   The screening stops early, for futility, at a look where the robust reference is not
   ahead (z <= 0). Under the trend observed there, the chance that the full screening would
   still show it better is below 5% (the conditional power 1 - Phi(1.645 / sqrt(1 - t)) at
   the information fraction t). Stopping for futility only ever keeps the cheaper reference,
   so the test's level stays at most 5%. Where both references hold every trial, as on the
   paper's DIP, the screening costs one look instead of the whole.

So a measure that is only a linearisation never costs effort without a measured gain.

A choice is recorded under a key of the scenario's content (:func:`choice_key`: everything
but its name, description and winding, with the screening's size and seed and
:data:`CHOICE_RULE`). The shipped scenarios' choices are data, ``reference_choices.json``
beside this module, made by ``benchmarks/reference_choices.py``; any other scenario's is
made once and kept in the cache folder (:func:`user_choice_path`), so a scenario is screened
once per machine, not once per command.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["CHOICE_RULE", "SCREENING_LOOK", "SCREENING_SEED", "SCREENING_TRIALS", "Candidate",
           "NoCandidate", "WindingChoice", "choice_key", "choose_winding", "imperfections_of",
           "recorded_choice", "record_choice", "shipped_choices", "user_choice_path"]

#: Tuning trials each of the two screened references runs at most.
SCREENING_TRIALS = 50
#: Trials each screened reference runs between two looks at the counts (the futility stop).
SCREENING_LOOK = 10
#: Run seed of the screening: tuning trials, disjoint from the evaluation seed 0.
SCREENING_SEED = 1000
#: The version of the rule: a choice recorded under another is not used. Raise it when the
#: measure, the screening or the references it compares change.
CHOICE_RULE = 3
#: The shipped scenarios' choices (data made by ``benchmarks/reference_choices.py``).
SHIPPED_CHOICES = "reference_choices.json"
#: One-sided 5% critical value of the standard normal (the screening's z test).
_Z_CRITICAL = 1.6448536269514722
#: Why a winding whose extremal leaves the track is no candidate.
_OFF_TRACK = "its extremal leaves the track"


class NoCandidate(ValueError):
    """No winding has a swing-up on the track at the scenario's t_f: nothing to choose from."""


@dataclass(frozen=True)
class Candidate:
    """One winding's reference (its cheapest extremal, held on the track where it needs to be)
    and how its closed loop fares.

    Attributes
    ----------
    winding : tuple of int
    cost : float
        J of the reference (N^2 s).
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
    held_within : float or None
        Where the extremal passed the re-plans' cart bound: that bound (m), which the
        reference keeps within (:func:`controllers.optimal.direct.held_on_track`).
    """

    winding: tuple
    cost: float
    expected_cost: float | None = None
    handover_cost: float | None = None
    final_angle_std: tuple | None = None
    screened: tuple | None = None
    excluded: str | None = None
    held_within: float | None = None

    def to_dict(self) -> dict:
        """A JSON-ready record (lists for tuples)."""
        return {key: list(value) if isinstance(value, tuple) else value
                for key, value in self.__dict__.items()}

    @classmethod
    def from_dict(cls, data: dict) -> "Candidate":
        """The candidate :meth:`to_dict` recorded."""
        return cls(**{key: tuple(value) if isinstance(value, list) else value
                      for key, value in data.items()})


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

    def to_dict(self) -> dict:
        """A JSON-ready record of the choice and its figures."""
        return {"winding": list(self.winding), "reason": self.reason,
                "candidates": [c.to_dict() for c in self.candidates]}

    @classmethod
    def from_dict(cls, data: dict) -> "WindingChoice":
        """The choice :meth:`to_dict` recorded.

        Raises
        ------
        ValueError
            If ``data`` is not such a record.
        """
        try:
            return cls(tuple(int(w) for w in data["winding"]), str(data["reason"]),
                       tuple(Candidate.from_dict(c) for c in data["candidates"]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"not a recorded winding choice ({type(exc).__name__}: {exc})") \
                from exc

    def summary(self) -> str:
        """One line per candidate and the choice, for a command's output."""
        lines = [f"reference winding {_text(self.winding)} chosen for robustness: {self.reason}"]
        for c in self.candidates:
            if c.excluded is not None:
                lines.append(f"  {_text(c.winding):>12}: J {c.cost:.2f} N^2 s, {c.excluded}")
                continue
            screened = ("" if c.screened is None else
                        f", screening {c.screened[0]}/{c.screened[1]}")
            held = ("" if c.held_within is None else
                    f" (held within +-{c.held_within:.3g} m of the track)")
            lines.append(f"  {_text(c.winding):>12}: J {c.cost:.2f} N^2 s{held}, expected "
                         f"closed-loop cost {c.expected_cost:.3g} (at t_f "
                         f"{c.handover_cost:.3g}), final angle RMS "
                         f"{', '.join(f'{v:.3f}' for v in c.final_angle_std)} rad{screened}")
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
                   trials: int = SCREENING_TRIALS, look: int = SCREENING_LOOK) -> WindingChoice:
    """The winding of the reference to track on a scenario, chosen for robustness.

    :func:`dip_swingup.catalog.winding_choice` calls it with the catalog's own references,
    designs and ``tvlqr``, once per process for each scenario.

    Parameters
    ----------
    scenario : dict
        A validated scenario or family; its ``winding`` is ignored.
    reference : callable
        ``reference(tf, params, winding)``: the reference of a winding (a Trajectory; with
        ``extra["held_on_track"]`` where it was held within a cart bound); one whose cart
        leaves the track is no candidate.
    design : callable
        ``design(tf, dt, params, winding)``: the TVLQR design along it.
    tracker : callable
        ``tracker(scenario)``: the screening's controller for the scenario with a pinned
        winding.
    trials : int
        Screening trials per reference, at most.
    look : int
        Trials per reference between two looks (the futility stop; ``look >= trials``
        screens all of them at once).

    Returns
    -------
    WindingChoice

    Raises
    ------
    NoCandidate
        When no winding has an extremal on the track at the scenario's t_f.
    ValueError
        When ``trials`` or ``look`` is not a positive integer.
    """
    from controllers.errors import SolverDidNotConverge
    from controllers.optimal.winding import canonical_windings
    from controllers.tracking.sensitivity import closed_loop_sensitivity
    from dip_env.bench.scenario import nominal_scenario, scenario_params

    for name, value in (("trials", trials), ("look", look)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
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
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            candidates.append(Candidate(winding, math.inf, excluded=(
                f"no extremal ({why if len(why) <= 160 else why[:157] + '...'})")))
            continue
        cart = np.abs(np.asarray(extremal.x)[:, 0]).max()
        if cart > params.track_half_length:
            candidates.append(Candidate(winding, float(extremal.cost), excluded=_OFF_TRACK))
            continue
        s = closed_loop_sensitivity(design(tf, dt, params, winding), params, imperfections)
        held = extremal.extra.get("held_on_track")
        candidates.append(Candidate(winding, float(extremal.cost), s.expected_cost,
                                    s.handover_cost, tuple(float(v) for v in s.final_angle_std),
                                    held_within=None if held is None else held["cart_limit"]))
    usable = [c for c in candidates if c.excluded is None]
    if not usable:
        hint = ("; a longer swing-up (the scenario's tf) or a longer track may keep the cart "
                "on it" if any(c.excluded == _OFF_TRACK for c in candidates) else "")
        raise NoCandidate(f"no winding has a swing-up on the track at t_f = {tf:g} s "
                         f"({', '.join(_text(c.winding) + ': ' + c.excluded for c in candidates)})"
                         f"{hint}")
    cheapest = min(usable, key=lambda c: c.cost)
    robust = min(usable, key=lambda c: c.expected_cost)
    if robust is cheapest:
        return WindingChoice(cheapest.winding, "the cheapest swing-up also strays least",
                             tuple(candidates))
    screened, z = _screen(scenario, robust.winding, cheapest.winding, tracker, trials, look)
    candidates = [Candidate(**{**c.__dict__, "screened": screened.get(c.winding)})
                  for c in candidates]
    ratio = cheapest.expected_cost / robust.expected_cost
    if z > _Z_CRITICAL:
        reason = (f"it strays least (expected cost {ratio:.2f}x lower than the cheapest's) and "
                  f"won significantly more screening trials (z = {z:.2f} > {_Z_CRITICAL:.2f})")
        return WindingChoice(robust.winding, reason, tuple(candidates))
    done = screened[robust.winding][1]
    stopped = (f"; stopped after {done} of {trials} trials, not ahead" if done < trials else "")
    reason = (f"the cheapest; {_text(robust.winding)} strays less ({ratio:.2f}x lower expected "
              f"cost) but did not win significantly more screening trials (z = {z:.2f}"
              f"{stopped})")
    return WindingChoice(cheapest.winding, reason, tuple(candidates))


def _screen(scenario, robust, cheapest, tracker, trials, look):
    """The screening's counts {winding: (successes, trials)} and its final z: both
    references on the same tuning trials, look by look, stopped for futility where the
    robust one is not ahead."""
    from dip_env.bench.runner import run_chunk

    arms = {}
    for winding in (robust, cheapest):
        pinned = {**scenario, "winding": list(winding)}
        arms[winding] = (tracker(pinned), pinned)
    counts = {winding: (0, 0) for winding in arms}
    z = 0.0
    for start in range(0, trials, look):
        chunk = list(range(start, min(start + look, trials)))
        for winding, (controller, pinned) in arms.items():
            results = run_chunk(controller, pinned, SCREENING_SEED, chunk)
            wins, done = counts[winding]
            counts[winding] = (wins + sum(r.success for r in results), done + len(chunk))
        z = _two_proportion_z(counts[robust], counts[cheapest])
        if z <= 0:
            break
    return counts, z


def _two_proportion_z(a: tuple, b: tuple) -> float:
    """z of the one-sided test that success rate a exceeds b (pooled variance); 0 where
    both are all successes or all failures."""
    (ka, na), (kb, nb) = a, b
    pooled = (ka + kb) / (na + nb)
    var = pooled * (1 - pooled) * (1 / na + 1 / nb)
    return 0.0 if var == 0 else (ka / na - kb / nb) / math.sqrt(var)


# --- recorded choices ---------------------------------------------------------------------
def choice_key(scenario: dict, trials: int = SCREENING_TRIALS,
               look: int = SCREENING_LOOK) -> str:
    """The key a scenario's choice is recorded under: a hash of its content.

    Parameters
    ----------
    scenario : dict
        A validated scenario or family. Its ``name``, ``description`` and ``winding`` are
        left out: two scenarios that differ only there get the same reference.
    trials, look : int
        The screening's size (see :func:`choose_winding`).

    Returns
    -------
    str
        16 hexadecimal digits of a SHA-256 of the content, the screening and
        :data:`CHOICE_RULE`.
    """
    content = {k: v for k, v in scenario.items() if k not in ("name", "description", "winding")}
    text = json.dumps({"scenario": content, "trials": trials, "look": look,
                       "seed": SCREENING_SEED, "rule": CHOICE_RULE}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@lru_cache(maxsize=1)
def shipped_choices() -> dict:
    """The shipped scenarios' recorded choices: {key: record}, a record being
    ``{"scenario": name, "choice": WindingChoice.to_dict(), ...}``."""
    text = resources.files(__package__).joinpath(SHIPPED_CHOICES).read_text()
    return json.loads(text)["choices"]


def user_choice_path(key: str) -> Path:
    """Where a choice made on this machine is kept: ``reference_choices/<key>.json`` in the
    cache folder of the compiled functions (``$DIP_SWINGUP_CACHE``, else
    ``$XDG_CACHE_HOME/dip-swingup`` or ``~/.cache/dip-swingup``)."""
    from controllers.optimal.jit import cache_directory

    return Path(cache_directory()) / "reference_choices" / f"{key}.json"


def recorded_choice(key: str) -> WindingChoice | None:
    """The choice recorded under ``key``: shipped, else made on this machine, else None.

    A file in the cache that cannot be read is reported (a warning) and treated as absent,
    so that the choice is made again and the file replaced.
    """
    record = shipped_choices().get(key)
    if record is not None:
        return WindingChoice.from_dict(record["choice"])
    path = user_choice_path(key)
    if not path.is_file():
        return None
    try:
        return WindingChoice.from_dict(json.loads(path.read_text())["choice"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        warnings.warn(f"ignoring the unreadable recorded reference choice {path} ({exc}); "
                      f"choosing again", RuntimeWarning, stacklevel=2)
        return None


def record_choice(key: str, choice: WindingChoice, scenario_name: str) -> Path:
    """Keep a choice made on this machine under ``key`` (:func:`user_choice_path`), written
    whole or not at all; returns the path."""
    path = user_choice_path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"scenario": scenario_name, "rule": CHOICE_RULE,
                               "choice": choice.to_dict()}, indent=1) + "\n")
    os.replace(tmp, path)
    return path
