"""Robustness benchmark: seeded closed-loop swing-ups under model error and disturbances.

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
winding                the reference's upright end state: "best" (the default: the
                       cheapest swing-up over the windings), "paper" (every link at
                       pi, as the paper's method finds it from its cold starts) or
                       one pinned, [w_1, ..., w_N] with odd w_i (th_i(t_f) = pi w_i),
                       the cheapest of that winding
hold_seconds           time after t_f until the episode ends (s)
success_window         final window in which balance must hold (s)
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

Success: over the last ``success_window`` seconds both links stay within
0.1 rad of upright with rates below 1 rad/s, and the cart stays on the track.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dip_env.env import RATE_MEASUREMENTS
from dip_env.model import (DEFAULT_PENDULUM, PendulumFileError, PendulumParams, pendulum_record,
                           resolve_pendulum, upright_error)
from dip_env.protocols import Controller, DeclaresBackgroundWork

__all__ = ["SCENARIO_DEFAULTS", "load_scenario", "validate_scenario", "summarise", "scenario_names", "wilson_interval",
           "run_trial", "run_trials", "merge_results", "CRITERIA", "criteria_for", "criterion_scenarios",
           "TrialResult", "parameter_symbols", "scenario_params", "with_pendulum", "RANGE_KEYS",
           "has_ranges", "trial_scenario", "nominal_scenario", "ActTiming", "TIMING_KEYS",
           "TIMED_RUNS", "time_controller", "summarise_timing", "PARAMETER_LEVELS",
           "DISTURBANCE_CRITERIA",
           "ANGLE_TOLERANCE", "RATE_TOLERANCE", "SUMMARY_KEYS",
           "check_results_schema"]

ANGLE_TOLERANCE = 0.1  # rad from upright
RATE_TOLERANCE = 1.0   # rad/s

SCENARIO_DEFAULTS = {
    "name": "custom",
    "description": "",
    "pendulum": DEFAULT_PENDULUM,
    "rate_measurement": "sensor",
    "winding": "best",
    "tf": 2.2,
    "hold_seconds": 3.0,
    "success_window": 2.0,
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
        raise ValueError(f"unknown scenario keys {sorted(unknown)}; known: {sorted(SCENARIO_DEFAULTS)}")
    sc = dict(SCENARIO_DEFAULTS)
    sc.update(data)
    for key in ("tf", "hold_seconds", "success_window", "control_period"):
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
    if winding in ("paper", "best"):
        return winding
    if (isinstance(winding, (list, tuple)) and len(winding) == n_links
            and all(isinstance(w, int) and not isinstance(w, bool) and w % 2 for w in winding)):
        return [int(w) for w in winding]
    raise ValueError(f"scenario key 'winding' must be \"paper\", \"best\" or {n_links} odd integers "
                     f"(th_i(t_f) = pi w_i), got {winding!r}")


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


def with_pendulum(scenario: dict, pendulum) -> dict:
    """The scenario with another pendulum (a name, file, mapping or PendulumParams).

    None returns the scenario as it is. Raises ValueError for an invalid pendulum, or
    for ``param_scales`` that name parameters the new pendulum does not have.
    """
    if pendulum is None:
        return scenario
    if isinstance(pendulum, PendulumParams):
        pendulum = pendulum.to_dict()
    return validate_scenario({**scenario, "pendulum": pendulum})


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


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054):
    """Wilson score interval for a binomial proportion (95% by default).

    Returns
    -------
    (low, high) : tuple of float
    """
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # The bounds are exactly 0 and 1 at the extremes; rounding would put them a hair inside.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return (low, high)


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
    """The force pulse of one trial: (force N with its random sign, start s, end s)."""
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


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one seeded episode."""

    success: bool
    terminated: bool
    final_angle_error: float  # max over links, rad, at the end
    effort: float             # int 0.5 u^2 dt of the applied force (N^2 s)
    max_force: float          # N
    swing_up_time: float      # first time balance held until the end (s), nan if never
    residual_rms: float       # RMS over the success window of the largest link's upright
                              # error (rad), nan if the episode ended early


@dataclass(frozen=True)
class ActTiming:
    """Wall time of a controller's ``act()`` calls over one episode.

    Attributes
    ----------
    act_seconds : ndarray, shape (steps,)
        Wall time (s) of each call, less the background work it declared.
    background_seconds : tuple of float
        Wall time (s) of each declared background work (calls that had none are left out).
    background_lead : float or None
        The lead (s) the controller allows its background work; None if it declares none.
    """

    act_seconds: np.ndarray
    background_seconds: tuple
    background_lead: float | None


def run_trial(controller: Controller, scenario: dict, seed: int, trial: int, *, record=None,
              frames=None, fps: float = 50.0, timing: list | None = None) -> TrialResult:
    """One seeded episode of a controller on a scenario.

    Parameters
    ----------
    controller : dip_env.protocols.Controller
        Has ``reset()`` and ``act(t, observation) -> force``.
    scenario : dict
        A validated scenario.
    seed, trial : int
        Run seed and trial index; the environment is reset with ``seed + trial``.
    record : list, optional
        When given, ``(t, true state, applied force)`` of every step is appended.
    frames : list, optional
        When given, rendered RGB frames (H, W, 3) are appended at about ``fps``.
    timing : list, optional
        When given, the :class:`ActTiming` of the episode is appended. The wall time
        of every ``act()`` call is measured; a controller that
        :class:`~dip_env.protocols.DeclaresBackgroundWork` has that work subtracted
        and timed on its own.
    """
    import gymnasium as gym

    import dip_env  # noqa: F401

    scenario = trial_scenario(scenario, seed, trial)
    dt = scenario["control_period"]
    steps = int(round((scenario["tf"] + scenario["hold_seconds"]) / dt))
    window = int(round(scenario["success_window"] / dt))
    render = {"render_mode": "rgb_array"} if frames is not None else {}
    frame_every = max(1, int(round(1.0 / (fps * dt))))
    env = gym.make("DIPSwingUp-v0", max_episode_steps=steps, **render,
                   **env_kwargs(scenario, trial_scales(scenario, seed, trial)))
    try:
        obs, info = env.reset(seed=seed + trial)
        pulse_force, pulse_start, pulse_end = trial_pulse(scenario, seed, trial)
        data = env.unwrapped.data
        controller.reset()
        n_links = env.unwrapped.params.n_links
        track = env.unwrapped.params.track_half_length
        held = np.zeros(steps, bool)
        worst = np.full(steps, np.nan)
        effort = max_force = 0.0
        terminated = False
        background = isinstance(controller, DeclaresBackgroundWork)
        if timing is not None:
            act_seconds, background_seconds = np.zeros(steps), []
        for k in range(steps):
            t = k * dt
            if timing is None:
                force = controller.act(t, obs)
            else:
                start = time.perf_counter()
                force = controller.act(t, obs)
                act_seconds[k] = time.perf_counter() - start
                if background and controller.background_seconds() > 0:
                    background_seconds.append(controller.background_seconds())
                    act_seconds[k] -= background_seconds[-1]
            if pulse_force and pulse_start <= t < pulse_end:
                data.qfrc_applied[0] = pulse_force
            else:
                data.qfrc_applied[0] = 0.0
            obs, _, terminated, truncated, info = env.step(np.array([force], np.float32))
            x = info["state"]
            applied = info["applied_force"]
            effort += 0.5 * applied ** 2 * dt
            max_force = max(max_force, abs(applied))
            err = upright_error(x[1:1 + n_links])
            worst[k] = err.max()
            held[k] = (worst[k] < ANGLE_TOLERANCE and np.abs(x[2 + n_links:]).max() < RATE_TOLERANCE
                       and abs(x[0]) <= track)
            if record is not None:
                record.append((t + dt, x.copy(), applied))
            if frames is not None and k % frame_every == 0:
                frames.append(env.render())
            if terminated or truncated:
                break
        final_error = float(err.max())
    finally:
        env.close()
    if timing is not None:
        timing.append(ActTiming(act_seconds=act_seconds[:k + 1],
                                background_seconds=tuple(background_seconds),
                                background_lead=(float(controller.background_lead)
                                                 if background else None)))
    success = (not terminated) and k == steps - 1 and bool(held[-window:].all())
    # NaN where the episode ended early: the window was not reached.
    residual = float(np.sqrt(np.mean(worst[-window:] ** 2)))
    if held[-1] and not terminated:
        last_fail = np.flatnonzero(~held)
        swing_up = (last_fail[-1] + 1 if last_fail.size else 0) * dt + dt
    else:
        swing_up = float("nan")
    return TrialResult(success=success, terminated=bool(terminated), final_angle_error=final_error,
                       effort=float(effort), max_force=float(max_force), swing_up_time=float(swing_up),
                       residual_rms=residual)


def _run_chunk(controller, scenario, seed, trials, progress=None):
    # A controller that batches runs its trials in lockstep (same results, faster).
    from dip_env.batch import run_chunk

    return run_chunk(controller, scenario, seed, trials, progress=progress)


def run_trials(controller: Controller, scenario: dict, *, trials: int, seed: int = 0, n_jobs: int = 1,
               progress=None) -> list[TrialResult]:
    """Many seeded trials, in parallel with joblib's loky backend when ``n_jobs != 1``.

    The trials are sent to the workers in a few chunks, so the controller is
    pickled a few times rather than once per trial. A controller with
    ``reset_batch``/``act_batch`` runs each chunk in lockstep
    (:func:`dip_env.batch.run_chunk`). Results are in trial order and identical to
    a serial run, and to ``run_trial`` trial by trial. ``progress`` is an optional
    callable taking the number of finished trials.
    """
    if n_jobs == 1:
        return _run_chunk(controller, scenario, seed, list(range(trials)), progress)
    from joblib import Parallel, cpu_count, delayed

    from dip_env.batch import DEFAULT_BATCH_SIZE, batchable_scenario, supports_batch

    workers = cpu_count() if n_jobs < 0 else n_jobs
    # Lockstep batches are only fast when they are large: one chunk per worker, unless
    # that makes chunks larger than a batch. Otherwise a few chunks per worker balance the load.
    lockstep = supports_batch(controller) and batchable_scenario(scenario)
    n_chunks = max(workers, -(-trials // DEFAULT_BATCH_SIZE)) if lockstep else 4 * workers
    chunks = [c for c in np.array_split(np.arange(trials), n_chunks) if c.size]
    results = []
    parallel = Parallel(n_jobs=n_jobs, backend="loky", return_as="generator")
    for part in parallel(delayed(_run_chunk)(controller, scenario, seed, c.tolist())
                         for c in chunks):
        results.extend(part)
        if progress:
            progress(len(part))
    return results


#: The keys of a :func:`summarise` entry, in order; :func:`merge_results` requires them.
SUMMARY_KEYS = ("trials", "successes", "success_rate", "ci_low", "ci_high", "J_mean",
                "max_force_mean", "swing_up_time_mean", "residual_rms_median")

#: The keys of :func:`summarise_timing`, which a scenario result's entries also have.
TIMING_KEYS = ("timed_runs", "act_ms_p50", "act_ms_p99", "act_ms_max",
               "deadline_misses_per_run", "background_ms_max", "background_lead_ms",
               "background_misses")

#: Episodes :func:`time_controller` times by default.
TIMED_RUNS = 3


def time_controller(controller: Controller, scenario: dict, *, seed: int = 0,
                    runs: int = TIMED_RUNS) -> list[ActTiming]:
    """Time ``act()`` over the first ``runs`` trials of a run, one episode at a time.

    The benchmark's trials may run in lockstep batches or in parallel workers, whose
    timing says nothing of one controller on one rig; these episodes run alone in
    this process, as the controller would run on a rig's computer.
    """
    timings = []
    for i in range(runs):
        run_trial(controller, scenario, seed, i, timing=timings)
    return timings


def summarise_timing(timings, control_period: float) -> dict:
    """Compute-time statistics of timed episodes (:data:`TIMING_KEYS`).

    Parameters
    ----------
    timings : sequence of ActTiming
    control_period : float
        The deadline of one ``act()`` call (s).

    Returns
    -------
    dict
        ``timed_runs``; ``act_ms_p50``, ``act_ms_p99``, ``act_ms_max`` over every
        call of every episode (ms, background work excluded);
        ``deadline_misses_per_run``, the mean number of calls per episode that took
        longer than the control period; ``background_ms_max``, the longest declared
        background work (ms), ``background_lead_ms`` the lead it must fit in, and
        ``background_misses``, how many did not (the three None for a controller
        that declares none).
    """
    calls = np.concatenate([t.act_seconds for t in timings]) if timings else np.zeros(0)
    work = [s for t in timings for s in t.background_seconds]
    leads = {t.background_lead for t in timings if t.background_lead is not None}
    lead = min(leads) if leads else None
    stat = (lambda q: float(np.percentile(calls, q)) * 1e3) if calls.size else (lambda q: None)
    return {"timed_runs": len(timings), "act_ms_p50": stat(50), "act_ms_p99": stat(99),
            "act_ms_max": stat(100),
            "deadline_misses_per_run": (float(np.mean([np.sum(t.act_seconds > control_period)
                                                       for t in timings])) if timings else None),
            "background_ms_max": max(work) * 1e3 if work else None,
            "background_lead_ms": lead * 1e3 if lead is not None else None,
            "background_misses": (sum(s > lead for s in work) if lead is not None else None)}


def summarise(results) -> dict:
    """Success counts with the Wilson interval, effort and force statistics over all trials,
    and the mean swing-up time (s) of the successful ones.

    Parameters
    ----------
    results : sequence of TrialResult

    Returns
    -------
    dict
        The :data:`SUMMARY_KEYS`: ``trials``, ``successes``, ``success_rate``,
        ``ci_low``, ``ci_high`` (95% Wilson), ``J_mean`` (N^2 s),
        ``max_force_mean`` (N), ``swing_up_time_mean`` (s) and
        ``residual_rms_median`` (rad: the median over the successful trials of
        each one's RMS upright error over the success window). A statistic with
        nothing to average (no trials; no successful trial for the last two) is
        None, so the dict is strict JSON.
    """
    n = len(results)
    k = sum(r.success for r in results)
    low, high = wilson_interval(k, n)
    times = [r.swing_up_time for r in results if r.success]
    residuals = [r.residual_rms for r in results if r.success]
    return {"trials": n, "successes": k, "success_rate": k / n if n else None,
            "ci_low": low, "ci_high": high,
            "J_mean": float(np.mean([r.effort for r in results])) if n else None,
            "max_force_mean": float(np.mean([r.max_force for r in results])) if n else None,
            # Over the successful trials only; None (JSON null) when there is none.
            "swing_up_time_mean": float(np.mean(times)) if times else None,
            "residual_rms_median": float(np.median(residuals)) if residuals else None}


#: Scale factors of the ``param_<symbol>`` criteria.
PARAMETER_LEVELS = [0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2, 1.3, 1.4,
                    1.7, 2.0]

#: The criteria that do not depend on the pendulum: name -> (scenario key, levels).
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


def criterion_scenarios(criterion: str, base: dict | None = None):
    """(level, scenario) pairs sweeping one criterion over a base scenario.

    Parameters
    ----------
    criterion : str
        A name from :func:`criteria_for` for the base scenario's pendulum.
    base : dict, optional
        The scenario to perturb; default ``nominal``.
    """
    base = validate_scenario(dict(base or load_scenario("nominal")))
    criteria = criteria_for(scenario_params(base).n_links)
    if criterion not in criteria:
        raise ValueError(f"unknown criterion {criterion!r}; known: {sorted(criteria)}")
    key, levels = criteria[criterion]
    out = []
    for level in levels:
        sc = dict(base)
        if key == "param_scales":
            sc["param_scales"] = {**base["param_scales"], criterion[len("param_"):]: level}
        else:
            sc[key] = level
        sc["name"] = f"{criterion}={level}"
        out.append((level, validate_scenario(sc)))
    return out


def _result_kind(result: dict) -> str:
    return "sweep" if "criteria" in result else "scenario"


def check_results_schema(result: dict, label: str = "result") -> None:
    """Check that a result file (``dip-swingup robustness --json``) has today's layout.

    Parameters
    ----------
    result : dict
        A scenario result (``scenario``, ``seed``, ``controllers``) or a sweep
        (``seed``, ``trials``, ``criteria``).
    label : str
        How to name the file in the error.

    Raises
    ------
    ValueError
        If the layout is not one of the two, or an entry does not have exactly
        the :data:`SUMMARY_KEYS` (and, for a scenario result, the :data:`TIMING_KEYS`):
        a file written by another version; re-run it.
    """
    try:
        expected = set(SUMMARY_KEYS)
        if _result_kind(result) == "scenario":
            expected |= set(TIMING_KEYS)
            entries = list(result["controllers"].items())
        else:
            entries = [(f"{crit}/{name}", st) for crit, e in result["criteria"].items()
                       for name, stats in e["controllers"].items() for st in stats]
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{label} is not a robustness result ({exc!r} missing or malformed)") \
            from exc
    for name, st in entries:
        if not isinstance(st, dict) or set(st) != expected:
            keys = set(st) if isinstance(st, dict) else set()
            raise ValueError(f"{label} entry {name!r} does not have the summary keys (missing "
                             f"{sorted(expected - keys)}, unexpected {sorted(keys - expected)}): "
                             "it was written by another version; re-run it")


def merge_results(earlier: dict, later: dict) -> dict:
    """Combine two result files of the same run (scenario or sweep) for more controllers.

    Parameters
    ----------
    earlier, later : dict
        As written by ``dip-swingup robustness --json``; ``later`` wins where both
        have a controller.

    Raises
    ------
    ValueError
        If the two were not run with the same scenario or criteria levels, seed and
        number of trials (their success rates would not be comparable), or if an
        entry does not have the :data:`SUMMARY_KEYS` of :func:`summarise` (a file
        written by an older version: re-run it).
    """
    kind = _result_kind
    check_results_schema(earlier, "earlier")
    check_results_schema(later, "later")

    if kind(earlier) != kind(later):
        raise ValueError("cannot merge a scenario result with a criteria sweep")
    # Files written before pendulums could be chosen were all of the paper's DIP.
    pendulums = [d.get("pendulum", DEFAULT_PENDULUM) for d in (earlier, later)]
    if pendulums[0] != pendulums[1]:
        raise ValueError(f"pendulums differ ({pendulums[0]} vs {pendulums[1]})")
    # Files written before windings could be chosen tracked the paper's (pi, pi).
    windings = [d.get("winding", "paper") for d in (earlier, later)]
    if windings[0] != windings[1]:
        raise ValueError(f"reference windings differ ({windings[0]} vs {windings[1]})")
    if earlier.get("seed") != later.get("seed"):
        raise ValueError(f"seeds differ ({earlier.get('seed')} vs {later.get('seed')})")
    if kind(later) == "scenario":
        if earlier["scenario"] != later["scenario"]:
            raise ValueError(f"scenarios differ ({earlier['scenario']} vs {later['scenario']})")
        trials = {st["trials"] for st in [*earlier["controllers"].values(),
                                          *later["controllers"].values()]}
        if len(trials) > 1:
            raise ValueError(f"numbers of trials differ: {sorted(trials)}")
        return {**later, "controllers": {**earlier["controllers"], **later["controllers"]}}
    if earlier.get("trials") != later.get("trials"):
        raise ValueError(f"numbers of trials differ ({earlier.get('trials')} vs {later.get('trials')})")
    merged = {**later, "criteria": {}}
    for name in list(earlier["criteria"]) + [c for c in later["criteria"] if c not in earlier["criteria"]]:
        a, b = earlier["criteria"].get(name), later["criteria"].get(name)
        if a and b and a["levels"] != b["levels"]:
            raise ValueError(f"levels of {name} differ: {a['levels']} vs {b['levels']}")
        entry = a or b
        merged["criteria"][name] = {"levels": entry["levels"],
                                    "controllers": {**(a or {}).get("controllers", {}),
                                                    **(b or {}).get("controllers", {})}}
    return merged
