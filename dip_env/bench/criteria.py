"""The criteria sweeps: one setting of the nominal scenario from zero to beyond failure.

Adapted to the cart from the double_pendulum (RealAIGym) benchmark criteria: each
criterion sets one parameter's scale factor (``param_<symbol>``, over
:data:`PARAMETER_LEVELS`) or one disturbance (:data:`DISTURBANCE_CRITERIA`), and
:func:`criterion_scenarios` gives its scenario at every level.
"""

from __future__ import annotations

from dip_env.model import resolve_pendulum
from dip_env.bench.scenario import (load_scenario, parameter_symbols, scaled_scenario,
                                    scenario_params, validate_scenario, with_pendulum)

__all__ = ["PARAMETER_LEVELS", "DISTURBANCE_CRITERIA", "LEVELS_PENDULUM", "CRITERIA",
           "criteria_for", "levels_carried", "criterion_scenarios", "criteria_plan"]

#: Scale factors of the ``param_<symbol>`` criteria.
PARAMETER_LEVELS = [0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2, 1.3, 1.4,
                    1.7, 2.0]

#: The pendulum the disturbance levels are written for, in its units (N, N m, m, rad/s, s).
#: Another pendulum meets each level carried to it by
#: :func:`~dip_env.bench.scenario.scaled_scenario` (forces by the weight, and so on).
LEVELS_PENDULUM = "dip"

#: The criteria that do not depend on the pendulum's links: name -> (scenario key, levels
#: for :data:`LEVELS_PENDULUM`).
DISTURBANCE_CRITERIA = {
    "param_spread": ("param_spread", [0.0, 0.05, 0.1, 0.15, 0.2, 0.3]),
    "cart_friction": ("cart_friction", [0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0]),
    "joint_friction": ("joint_friction", [0.0, 0.005, 0.01, 0.015, 0.02, 0.04, 0.08]),
    "extra_joint_damping": ("extra_joint_damping", [0.0, 0.005, 0.01, 0.015, 0.02, 0.05, 0.1]),
    "position_noise": ("position_noise", [0.0, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]),
    "velocity_noise": ("velocity_noise", [0.0, 0.02, 0.05, 0.1, 0.2, 0.5]),
    "action_noise": ("action_noise", [0.0, 1.0, 2.0, 5.0, 10.0, 20.0]),
    "force_lag": ("force_lag", [0.0, 0.005, 0.01, 0.02, 0.04, 0.08, 0.15]),
    "delay": ("delay", [0.0, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08]),
    "pulse_force": ("pulse_force", [0.0, 5.0, 10.0, 20.0, 40.0, 80.0]),
}


def criteria_for(n_links: int) -> dict:
    """The criteria of the sweep for an N-link pendulum: name -> (scenario key, levels).

    ``param_<symbol>`` (one per :func:`parameter_symbols`) sets one parameter's scale
    factor; the others set one disturbance; each over the nominal scenario.
    """
    return {**{f"param_{s}": ("param_scales", PARAMETER_LEVELS)
               for s in parameter_symbols(n_links)},
            **DISTURBANCE_CRITERIA}


#: The criteria of the paper's double pendulum (:func:`criteria_for` with N = 2).
CRITERIA = criteria_for(2)


def levels_carried(base: dict, scaled: bool = True) -> bool:
    """Whether a sweep over ``base`` carries its disturbance levels to another pendulum:
    ``scaled`` and the base scenario's pendulum is not :data:`LEVELS_PENDULUM`."""
    return bool(scaled) and scenario_params(base) != resolve_pendulum(LEVELS_PENDULUM)


def criterion_scenarios(criterion: str, base: dict | None = None, *, scaled: bool = True):
    """(level, scenario) pairs sweeping one criterion over a base scenario.

    Parameters
    ----------
    criterion : str
        A name from :func:`criteria_for` for the base scenario's pendulum.
    base : dict, optional
        The scenario to perturb; default ``nominal``.
    scaled : bool
        True carries each disturbance level from :data:`LEVELS_PENDULUM` to the base
        scenario's pendulum (a no-op on that pendulum), so that a small pendulum is not
        swept with forces written for a large one; False sets the levels as written.
        The rest of the base scenario is left as it is.

    Returns
    -------
    list of (float, dict)
        Each level, as written for :data:`LEVELS_PENDULUM`, with its validated scenario,
        named ``"<criterion>=<level>"``.

    Raises
    ------
    ValueError
        For a criterion the base scenario's pendulum does not have.
    """
    base = validate_scenario(dict(base or load_scenario("nominal")))
    criteria = criteria_for(scenario_params(base).n_links)
    if criterion not in criteria:
        raise ValueError(f"unknown criterion {criterion!r}; known: {sorted(criteria)}")
    key, levels = criteria[criterion]
    params = scenario_params(base)
    carry = key != "param_scales" and levels_carried(base, scaled)
    written = load_scenario("nominal") if carry else None  # nominal: no other imperfection
    out = []
    for level in levels:
        sc = dict(base)
        if key == "param_scales":
            sc["param_scales"] = {**base["param_scales"], criterion[len("param_"):]: level}
        elif carry:
            at_level = with_pendulum({**written, key: level}, LEVELS_PENDULUM)
            sc[key] = scaled_scenario(at_level, params)[key]
        else:
            sc[key] = level
        sc["name"] = f"{criterion}={level}"
        out.append((level, validate_scenario(sc)))
    return out


def criteria_plan(base: dict, criteria=None, *, scaled: bool = True) -> dict:
    """The scenarios of several criteria sweeps over one base scenario.

    Parameters
    ----------
    base : dict
        The scenario to perturb (usually ``nominal``).
    criteria : sequence of str, optional
        Names from :func:`criteria_for`; None takes every criterion of the base
        scenario's pendulum.
    scaled : bool
        As :func:`criterion_scenarios`.

    Returns
    -------
    dict
        ``{criterion: [(level, scenario), ...]}``, in the order given.

    Raises
    ------
    ValueError
        For an unknown criterion.
    """
    if criteria is None:
        criteria = list(criteria_for(scenario_params(base).n_links))
    return {c: criterion_scenarios(c, base, scaled=scaled) for c in criteria}
