"""The benchmark's scenarios: the schema, its defaults, families, and what one trial draws.

Adapted to the cart from the double_pendulum (RealAIGym) benchmark criteria. A
*scenario* fixes one set of realism settings (a JSON or YAML file, or a named
one shipped in ``dip_env/scenarios``); a *criterion* sweeps one setting from zero
to beyond failure. Every trial is seeded: trial i of a run with seed s uses the
environment seed ``s + i`` and draws its parameter spread from
``numpy.random.default_rng([s, i])``, so every controller meets the same
pendulums, the same noise and the same pulses.

Scenario keys (all optional except ``name``; defaults in :data:`SCENARIO_DEFAULTS`):

=====================  ==========================================================
key                    meaning
=====================  ==========================================================
name, description      labels
pendulum               the pendulum: a shipped name (``dip``, the default, or ``tip``),
                       a YAML/JSON parameter file, or a mapping of its fields
tf                     swing-up time of the reference (s)
winding                the reference's upright end state: "robust" (the default: the
                       winding whose closed loop strays least under this scenario's
                       imperfections, kept only where a screening shows it wins
                       more trials than the cheapest: ``dip_swingup.winding_choice``),
                       "best" (the cheapest swing-up over the windings), "paper"
                       (every link at pi, as the paper's method finds it from its
                       cold starts) or one pinned, [w_1, ..., w_N] with odd w_i
                       (th_i(t_f) = pi w_i), the cheapest of that winding
hold_seconds           time after t_f until the episode ends (s)
success_window         final window in which balance must hold (s)
rate_tolerance         the largest link rate of a held balance (rad/s, default 1);
                       the angle's is 0.1 rad (``dip_env.bench.rollout``)
control_period         controller sample period (s)
param_scales           fixed factors by paper symbol, e.g. {"m1": 1.1}; the symbols
                       of the scenario's pendulum (:func:`parameter_symbols`)
param_spread           every physical parameter scaled independently by
                       U(1 - s, 1 + s) per trial
start_noise            half-width of the uniform noise on the hanging start state
                       (m, rad, m/s, rad/s)
cart_friction          Coulomb friction of the cart (N)
joint_friction         Coulomb friction of each joint (N m)
extra_cart_damping     viscous (N s/m)
extra_joint_damping    viscous (N m s/rad)
position_noise         std of the measured positions: number or [cart m, angle rad]
velocity_noise         std of the measured rates: number or [cart m/s, angle rad/s]
                       (with ``rate_measurement`` "sensor")
quantization           encoder resolution: number or [cart m, angle rad]
rate_measurement       what the measured rates are: "sensor" (the true rates with
                       velocity_noise), "difference" (backward differences of the
                       noisy, quantised encoder readings over one control period, as
                       a rig's driver computes them) or "none" (0)
action_noise           std of the force noise (N)
force_lag              time constant of a first-order lag on the force (s)
delay                  actuation delay (s), a whole number of control periods
pulse_force            amplitude of a force pulse on the cart (N), random sign
pulse_duration         its duration (s)
pulse_window           [t0, t1]: the pulse starts at a uniform time in it (s)
=====================  ==========================================================

*Families.* Each of the knobs in :data:`RANGE_KEYS` and each ``param_scales``
entry may be a range ``[lo, hi]`` instead of a number (for the pairs, each of cart
and angle: ``[[lo, hi], [lo, hi]]``). Trial i draws it uniformly
(:func:`trial_scenario`), seeded like the parameter spread, so a family is a
distribution of rigs rather than one point; the controllers are built for its
middle (:func:`nominal_scenario`).

A trial's concrete settings come from :func:`trial_scenario`, its parameter errors
from :func:`trial_scales`, its push from :func:`trial_pulse`, and the environment that
realises them from :func:`env_kwargs`. :func:`scaled_scenario` carries a scenario to a
pendulum of another size, its forces, torques, cart noise and push duration scaled to it.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

from dip_env.env import RATE_MEASUREMENTS
from dip_env.model import (DEFAULT_PENDULUM, PendulumFileError, PendulumParams, pendulum_record,
                           resolve_pendulum)
from dip_env.model.scales import pendulum_scales

__all__ = ["SCENARIO_DEFAULTS", "RANGE_KEYS", "scenario_names", "validate_scenario",
           "load_scenario", "has_ranges", "trial_scenario", "nominal_scenario", "with_pendulum",
           "scaled_scenario",
           "scenario_params", "parameter_symbols", "trial_scales", "trial_pulse", "env_kwargs",
           "episode_steps", "window_steps"]

SCENARIO_DEFAULTS = {
    "name": "custom",
    "description": "",
    "pendulum": DEFAULT_PENDULUM,
    "rate_measurement": "sensor",
    "winding": "robust",
    "tf": 2.2,
    "hold_seconds": 3.0,
    "success_window": 2.0,
    # rad/s: the largest link rate of a held upright (dip_env.bench.rollout.RATE_TOLERANCE)
    "rate_tolerance": 1.0,
    "control_period": 0.005,
    "param_scales": {},
    "param_spread": 0.0,
    "start_noise": 0.01,
    "cart_friction": 0.0,
    "joint_friction": 0.0,
    "extra_cart_damping": 0.0,
    "extra_joint_damping": 0.0,
    "position_noise": 0.0,
    "velocity_noise": 0.0,
    "quantization": 0.0,
    "action_noise": 0.0,
    "force_lag": 0.0,
    "delay": 0.0,
    "pulse_force": 0.0,
    "pulse_duration": 0.05,
    "pulse_window": [0.2, 2.0],
}


def scenario_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files("dip_env") / "scenarios"
    return sorted(p.name.rsplit(".", 1)[0] for p in folder.iterdir()
                  if p.name.endswith((".json", ".yaml")))


#: Knobs that may be a range [lo, hi], drawn per trial; the pairs among them take a range
#: for each entry: [[lo, hi], [lo, hi]] (cart, angle). In this order a trial draws them.
RANGE_KEYS = ("param_spread", "start_noise", "cart_friction", "joint_friction",
              "extra_cart_damping", "extra_joint_damping", "position_noise", "velocity_noise",
              "quantization", "action_noise", "force_lag", "delay", "pulse_force",
              "pulse_duration")
_PAIR_KEYS = ("position_noise", "velocity_noise", "quantization")


def _is_range(value) -> bool:
    return isinstance(value, (list, tuple))


def _magnitude(name, value, *, positive=False):
    """A number (or a range [lo, hi] of them) checked to be finite and >= 0 (> 0)."""
    what = "a positive" if positive else "a non-negative"
    if _is_range(value):
        if not (len(value) == 2 and all(isinstance(v, (int, float)) for v in value)):
            raise ValueError(f"scenario key {name!r} must be {what} number or a range [lo, hi], "
                             f"got {value!r}")
        lo, hi = (_magnitude(name, v, positive=positive) for v in value)
        if lo > hi:
            raise ValueError(f"scenario key {name!r}: range [lo, hi] needs lo <= hi, got {value!r}")
        return [lo, hi]
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"scenario key {name!r} must be {what} number or a range [lo, hi], "
                         f"got {value!r}")
    return float(value)


def _pair(name, value):
    """[cart, angle], each a non-negative number or a range [lo, hi]; a number sets both."""
    if not _is_range(value):
        value = [value, value]
    if len(value) != 2:
        raise ValueError(f"scenario key {name!r} must be a non-negative number or a "
                         f"[cart, angle] pair (each a number or a range [lo, hi]), got {value!r}")
    return [_magnitude(f"{name}[{i}]", v) for i, v in enumerate(value)]


def _upper(value):
    return value[1] if _is_range(value) else value


def validate_scenario(data: dict) -> dict:
    """Fill defaults and check a scenario dictionary.

    Raises
    ------
    ValueError
        For unknown keys, wrong types, negative magnitudes, a range whose ends are
        not in order, or a delay that is not a whole number of control periods.
    """
    if not isinstance(data, dict):
        raise ValueError(f"a scenario must be a JSON object, got {type(data).__name__}")
    unknown = set(data) - set(SCENARIO_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown scenario keys {sorted(unknown)}; "
                         f"known: {sorted(SCENARIO_DEFAULTS)}")
    sc = dict(SCENARIO_DEFAULTS)
    sc.update(data)
    for key in ("tf", "hold_seconds", "success_window", "rate_tolerance", "control_period"):
        if not (isinstance(sc[key], (int, float)) and math.isfinite(sc[key]) and sc[key] > 0):
            raise ValueError(f"scenario key {key!r} must be a positive number, got {sc[key]!r}")
    for key in RANGE_KEYS:
        sc[key] = (_pair(key, sc[key]) if key in _PAIR_KEYS
                   else _magnitude(key, sc[key], positive=key == "pulse_duration"))
    if sc["rate_measurement"] not in RATE_MEASUREMENTS:
        raise ValueError(f"scenario key 'rate_measurement' must be one of {RATE_MEASUREMENTS}, "
                         f"got {sc['rate_measurement']!r}")
    if _upper(sc["param_spread"]) >= 1:
        raise ValueError(f"param_spread must be below 1, got {sc['param_spread']}")
    for delay in (sc["delay"] if _is_range(sc["delay"]) else [sc["delay"]]):
        steps = delay / sc["control_period"]
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"delay {delay} s is not a whole number of control periods "
                             f"({sc['control_period']} s)")
    if sc["success_window"] > sc["hold_seconds"] + sc["tf"]:
        raise ValueError("success_window is longer than the episode")
    window = sc["pulse_window"]
    if not (isinstance(window, (list, tuple)) and len(window) == 2 and 0 <= window[0] <= window[1]):
        raise ValueError(f"pulse_window must be [t0, t1] with 0 <= t0 <= t1, got {window!r}")
    if not isinstance(sc["param_scales"], dict):
        raise ValueError(f"param_scales must be an object, got {sc['param_scales']!r}")
    sc["param_scales"] = {k: _magnitude(f"param_scales.{k}", v, positive=True)
                          for k, v in sc["param_scales"].items()}
    # A mapping of the fields travels with the scenario to workers on other machines, where
    # a file named by a relative path would not exist.
    try:
        sc["pendulum"] = pendulum_record(sc["pendulum"])
    except PendulumFileError as exc:
        raise ValueError(f"scenario key 'pendulum': {exc}") from exc
    sc["winding"] = _checked_winding(sc["winding"], scenario_params(sc).n_links)
    # Names checked there (a range's ends share the checks of one value).
    scenario_params(sc).scaled(**{k: _upper(v) for k, v in sc["param_scales"].items()})
    return sc


def _checked_winding(winding, n_links: int):
    if winding in ("paper", "best", "robust"):
        return winding
    if (isinstance(winding, (list, tuple)) and len(winding) == n_links
            and all(isinstance(w, int) and not isinstance(w, bool) and w % 2 for w in winding)):
        return [int(w) for w in winding]
    raise ValueError(f"scenario key 'winding' must be \"paper\", \"best\", \"robust\" or "
                     f"{n_links} odd integers (th_i(t_f) = pi w_i), got {winding!r}")


def has_ranges(scenario: dict) -> bool:
    """Whether a validated scenario is a family: some knob is a range drawn per trial."""
    for key in RANGE_KEYS:
        entries = scenario[key] if key in _PAIR_KEYS else [scenario[key]]
        if any(_is_range(v) for v in entries):
            return True
    return any(_is_range(v) for v in scenario["param_scales"].values())


def _resolve_ranges(scenario: dict, pick) -> dict:
    """The scenario with every range [lo, hi] replaced by ``pick(key, lo, hi)``, in draw order."""
    sc = dict(scenario)
    for key in RANGE_KEYS:
        if key in _PAIR_KEYS:
            sc[key] = [pick(key, *v) if _is_range(v) else v for v in sc[key]]
        elif _is_range(sc[key]):
            sc[key] = pick(key, *sc[key])
    sc["param_scales"] = {k: pick("param_scales", *v) if _is_range(v) else v
                          for k, v in sorted(sc["param_scales"].items())}
    return sc


def trial_scenario(scenario: dict, seed: int, trial: int) -> dict:
    """The concrete scenario of one trial: every range drawn, uniformly and seeded.

    Trial i of a run with seed s draws from ``numpy.random.default_rng([s, i, 2])``,
    in the order of :data:`RANGE_KEYS` (cart before angle), then ``param_scales`` by
    name. A delay range draws a whole number of control periods. A scenario without
    ranges is returned as it is, and nothing is drawn.
    """
    if not has_ranges(scenario):
        return scenario
    rng = np.random.default_rng([seed, trial, 2])
    dt = scenario["control_period"]

    def draw(key, lo, hi):
        if key == "delay":
            return float(rng.integers(round(lo / dt), round(hi / dt) + 1)) * dt
        return float(rng.uniform(lo, hi))

    return _resolve_ranges(scenario, draw)


def nominal_scenario(scenario: dict) -> dict:
    """What a controller may assume of a family: every range at its middle.

    A delay range takes the whole number of control periods nearest its middle.
    """
    dt = scenario["control_period"]

    def middle(key, lo, hi):
        mid = 0.5 * (lo + hi)
        return round(mid / dt) * dt if key == "delay" else mid

    return _resolve_ranges(scenario, middle)


def with_pendulum(scenario: dict, pendulum, *, scaled: bool = False) -> dict:
    """The scenario with another pendulum (a name, file, mapping or PendulumParams).

    Parameters
    ----------
    scenario : dict
        A scenario; its forces, frictions and noises are written for its own ``pendulum``.
    pendulum : str, path, mapping, PendulumParams or None
        The new pendulum; None returns the scenario as it is.
    scaled : bool
        False keeps the scenario's numbers as written (0.5 N of friction stays 0.5 N on
        any pendulum). True carries them to the new pendulum's weight, size and time
        scale by :func:`scaled_scenario`, named ``<name>-scaled``; where that changes
        nothing (the scenario's own pendulum, or one as fast without imperfections) the
        name is kept too. The command line's ``--imperfections scaled`` (its default) is
        True.

    Returns
    -------
    dict
        The validated scenario.

    Raises
    ------
    ValueError
        For an invalid pendulum, or for ``param_scales`` that name parameters the new
        pendulum does not have.
    """
    if pendulum is None:
        return scenario
    record = pendulum.to_dict() if isinstance(pendulum, PendulumParams) else pendulum
    as_written = validate_scenario({**scenario, "pendulum": record})
    if not scaled:
        return as_written
    carried = scaled_scenario(scenario, pendulum)
    same = [{k: v for k, v in sc.items() if k not in ("name", "description")}
            for sc in (as_written, carried)]
    return as_written if same[0] == same[1] else carried


def _times(value, factor):
    """A number, a range [lo, hi] or a pair of them times ``factor``."""
    if _is_range(value):
        return [_times(v, factor) for v in value]
    return float(value) * factor


def scaled_scenario(scenario: dict, params, name: str | None = None) -> dict:
    """The scenario carried to another pendulum, its physical magnitudes scaled to it.

    Every magnitude is multiplied by the ratio of one scale of ``params`` to the same scale
    of the scenario's own pendulum (:func:`dip_env.model.scales.pendulum_scales`), so the
    new pendulum meets the same imperfections in proportion to its size:

    - forces (``cart_friction``, ``action_noise``, ``pulse_force``, N) by the weight
      (M + sum m_i) g: Coulomb friction grows with the load on the rail, and a push or a
      ripple of the same fraction of the weight accelerates the cart alike;
    - ``joint_friction`` (N m) by the links' gravity moment sum m_i a_i g;
    - ``extra_cart_damping`` (N s/m) by weight / (track x frequency),
      ``extra_joint_damping`` (N m s/rad) by moment / frequency;
    - the cart's position noise and quantization (m) by the track's half length, its rate
      noise (m/s) by track x frequency; angle noise and quantization (rad) unchanged, angle
      rate noise (rad/s) by the frequency (a single number for cart and angles becomes a
      [cart, angle] pair);
    - ``pulse_duration`` (s) by the time scale 1 / frequency;
    - the success criterion's ``rate_tolerance`` (rad/s) by the frequency: a pendulum twice
      as fast, as still in its own time, has twice the rates.

    The rest is the scenario's: t_f, hold and success windows (the benchmark's choices; the
    push window is a part of the swing of t_f), the control period, delay and motor lag
    (the rig's electronics), the start noise, and the parameter errors (fractions).

    Parameters
    ----------
    scenario : dict
        A scenario (:func:`validate_scenario`); its ``pendulum`` is the reference.
    params : PendulumParams, str or mapping
        The new pendulum (as :func:`with_pendulum` takes it).
    name : str, optional
        The new scenario's name; default ``<name>-scaled``.

    Returns
    -------
    dict
        The validated scenario with ``pendulum`` the new one.
    """
    scenario = validate_scenario(scenario)
    new = params if isinstance(params, PendulumParams) else resolve_pendulum(params)
    a, b = pendulum_scales(new), pendulum_scales(scenario_params(scenario))
    force, moment = a.force / b.force, a.moment / b.moment
    length, rate = a.length / b.length, a.rate / b.rate
    out = dict(scenario)
    for key in ("cart_friction", "action_noise", "pulse_force"):
        out[key] = _times(scenario[key], force)
    out["joint_friction"] = _times(scenario["joint_friction"], moment)
    out["extra_cart_damping"] = _times(scenario["extra_cart_damping"], force / (length * rate))
    out["extra_joint_damping"] = _times(scenario["extra_joint_damping"], moment / rate)
    for key, cart, angle in (("position_noise", length, 1.0), ("quantization", length, 1.0),
                             ("velocity_noise", length * rate, rate)):
        out[key] = [_times(scenario[key][0], cart), _times(scenario[key][1], angle)]
    if _times(scenario["pulse_force"], 1.0) not in (0.0, [0.0, 0.0]):
        # Without a push its duration means nothing; left as it is, a scenario without
        # imperfections is the same on every pendulum.
        out["pulse_duration"] = _times(scenario["pulse_duration"], 1.0 / rate)
    out["rate_tolerance"] = scenario["rate_tolerance"] * rate
    out["name"] = name or f"{scenario['name']}-scaled"
    out["description"] = (f"{scenario['description']} Scaled to another pendulum "
                          f"(dip_env.bench.scenario.scaled_scenario).").strip()
    return with_pendulum(out, params)


def scenario_params(scenario: dict) -> PendulumParams:
    """The nominal pendulum of a scenario (before its parameter errors).

    Raises
    ------
    ValueError
        If the scenario's ``pendulum`` is not a valid name, file or mapping.
    """
    try:
        return resolve_pendulum(scenario.get("pendulum", DEFAULT_PENDULUM))
    except PendulumFileError as exc:
        raise ValueError(f"scenario key 'pendulum': {exc}") from exc


def load_scenario(name_or_path) -> dict:
    """A scenario by shipped name (``nominal``, ``realistic``, ``hard``) or from a file.

    JSON files are read with :mod:`json`; ``.yaml``/``.yml`` with PyYAML (which
    also reads JSON).
    """
    text = None
    path = Path(str(name_or_path))
    if path.suffix in (".json", ".yaml", ".yml") or path.exists():
        if not path.exists():
            raise ValueError(f"scenario file {path} does not exist")
        text = path.read_text()
        kind = path.suffix
    else:
        names = scenario_names()
        if name_or_path not in names:
            raise ValueError(f"unknown scenario {name_or_path!r}: give a file or one of {names}")
        folder = resources.files("dip_env") / "scenarios"
        kind = ".json" if (folder / f"{name_or_path}.json").is_file() else ".yaml"
        text = (folder / f"{name_or_path}{kind}").read_text()
    try:
        if kind in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:  # parse errors of either library
        raise ValueError(f"cannot parse scenario {name_or_path}: {exc}") from exc
    return validate_scenario(data)


def parameter_symbols(n_links: int) -> tuple[str, ...]:
    """The physical parameters of an N-link pendulum by paper symbol, in the order in which
    a trial draws their spread: M, m_1..m_N, a_1..a_N, l_1..l_(N-1), I_1..I_N, c_1..c_N."""
    n = int(n_links)
    return ("M", *(f"{kind}{i + 1}" for kind, count in
                   (("m", n), ("a", n), ("l", n - 1), ("I", n), ("c", n)) for i in range(count)))


def trial_scales(scenario: dict, seed: int, trial: int) -> dict:
    """Parameter scale factors of one trial: fixed ones times the random spread."""
    scales = {k: float(v) for k, v in scenario["param_scales"].items()}
    spread = scenario["param_spread"]
    if spread > 0:
        rng = np.random.default_rng([seed, trial])
        for sym in parameter_symbols(scenario_params(scenario).n_links):
            scales[sym] = scales.get(sym, 1.0) * float(rng.uniform(1 - spread, 1 + spread))
    return scales


def trial_pulse(scenario: dict, seed: int, trial: int) -> tuple[float, float, float]:
    """The push of one trial, as the ``push`` reset option of ``DIPSwingUp-v0`` takes it.

    Drawn from ``numpy.random.default_rng([seed, trial, 1])``: the sign of
    ``pulse_force``, then the start, uniform in ``pulse_window``.

    Returns
    -------
    (force, start, end) : tuple of float
        The force on the cart (N, with its random sign) and the times (s) between which
        the steps that start are pushed.
    """
    rng = np.random.default_rng([seed, trial, 1])
    force = scenario["pulse_force"] * rng.choice([-1.0, 1.0])
    start = rng.uniform(*scenario["pulse_window"])
    return float(force), float(start), float(start + scenario["pulse_duration"])


def env_kwargs(scenario: dict, scales: dict) -> dict:
    """Keyword arguments of ``DIPSwingUp-v0`` that realise a concrete scenario (no ranges:
    see :func:`trial_scenario`) with the given parameter scale factors."""
    dt = scenario["control_period"]
    pos, vel = scenario["position_noise"], scenario["velocity_noise"]
    quant = scenario["quantization"]
    pendulum = scenario_params(scenario)
    n = pendulum.n_links
    kwargs = dict(
        pendulum=pendulum,
        control_period=dt,
        param_scales=scales,
        reset_noise_scale=scenario["start_noise"],
        cart_friction=scenario["cart_friction"],
        joint_friction=scenario["joint_friction"],
        extra_cart_damping=scenario["extra_cart_damping"],
        extra_joint_damping=scenario["extra_joint_damping"],
        obs_noise=[pos[0], *[pos[1]] * n, vel[0], *[vel[1]] * n],
        obs_quantization=[quant[0], *[quant[1]] * n],
        action_noise=scenario["action_noise"],
        action_delay=int(round(scenario["delay"] / dt)),
        rate_measurement=scenario["rate_measurement"],
    )
    if scenario["force_lag"] > 0:
        kwargs["force_lag"] = scenario["force_lag"]
    return kwargs


def episode_steps(scenario: dict) -> int:
    """Control steps of one episode: ``(tf + hold_seconds) / control_period``, rounded."""
    return int(round((scenario["tf"] + scenario["hold_seconds"]) / scenario["control_period"]))


def window_steps(scenario: dict) -> int:
    """Control steps of the success window: ``success_window / control_period``, rounded."""
    return int(round(scenario["success_window"] / scenario["control_period"]))
