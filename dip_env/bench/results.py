"""The benchmark's results: statistics, the result files (their schema and merge), and the runs
that write them.

:func:`run_scenario` and :func:`run_sweep` are what ``dip-swingup robustness`` runs:
they build each controller (a controller that cannot be built for a scenario gets
an :data:`UNAVAILABLE` entry that says why, and the others run), run the trials
(:func:`~dip_env.bench.runner.run_many`), and assemble the result file.

A *scenario result* is ``{"scenario", "pendulum", "winding", "seed", "controllers":
{name: entry}}``, each entry the :data:`SUMMARY_KEYS` of :func:`summarise` and the
:data:`TIMING_KEYS` of :func:`summarise_timing`. A *sweep* is ``{"pendulum",
"winding", "seed", "trials", "criteria": {criterion: {"levels": [...],
"controllers": {name: [entry per level]}}}}``, each entry the :data:`SUMMARY_KEYS`.
In both, an entry may instead be ``{"unavailable": "<why>"}``: the controller
could not be built for that scenario (level), and ran no trial.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from dip_env.bench.criteria import criteria_plan, levels_carried
from dip_env.bench.rollout import ActTiming, run_trial
from dip_env.bench.runner import run_many
from dip_env.model import DEFAULT_PENDULUM
from dip_env.protocols import Controller

__all__ = ["SUMMARY_KEYS", "TIMING_KEYS", "BACKGROUND_KEYS", "TIMED_RUNS", "UNAVAILABLE",
           "wilson_interval", "summarise", "summarise_timing", "summarise_background", "time_controller", "check_results_schema",
           "merge_results", "run_scenario", "run_sweep", "summary_lines"]

#: The key of an entry for a controller that could not be built: ``{UNAVAILABLE: why}``.
UNAVAILABLE = "unavailable"

#: The keys of a :func:`summarise` entry, in order; :func:`merge_results` requires them.
SUMMARY_KEYS = ("trials", "successes", "success_rate", "ci_low", "ci_high", "J_mean",
                "max_force_mean", "swing_up_time_mean", "residual_rms_median")

#: The keys of :func:`summarise_timing`, which a scenario result's entries also have.
TIMING_KEYS = ("timed_runs", "act_ms_p50", "act_ms_p99", "act_ms_max",
               "deadline_misses_per_run", "background_ms_max", "background_lead_ms",
               "background_misses")

#: The keys of :func:`summarise_background`, which a scenario result's entries have for a
#: controller that declares background work.
BACKGROUND_KEYS = ("background_jobs", "background_late", "background_ms_p50",
                   "background_ms_p99", "successes_on_time")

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


def summarise_background(results) -> dict | None:
    """What the background work (identifications, re-plans) of every trial took.

    A job is late when it missed its lead: in the default, deterministic mode, when it
    took longer than the lead (the episode used its result at the lead all the same, as a
    faster computer would have); in real time, when its result came after the lead or
    never (:func:`~dip_env.bench.rollout.run_trial`).

    Parameters
    ----------
    results : sequence of TrialResult

    Returns
    -------
    dict or None
        The :data:`BACKGROUND_KEYS`: ``background_jobs`` and ``background_late``
        (counts over all trials), ``background_ms_p50`` and ``background_ms_p99`` (of
        each trial's longest job, ms) and ``successes_on_time``, the successful trials
        none of whose jobs was late; None if no trial did background work.
    """
    busy = [r for r in results if r.background_jobs]
    if not busy:
        return None
    longest = np.array([r.background_seconds_max for r in busy], float)
    return {"background_jobs": int(sum(r.background_jobs for r in busy)),
            "background_late": int(sum(r.background_late for r in busy)),
            "background_ms_p50": float(np.percentile(longest, 50)) * 1e3,
            "background_ms_p99": float(np.percentile(longest, 99)) * 1e3,
            "successes_on_time": int(sum(r.success and r.background_late == 0
                                         for r in results))}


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


#: The key of a sweep whose disturbance levels were carried to another pendulum than the one
#: they are written for (absent where they were set as written, or on that pendulum).
LEVELS_CARRIED = "levels_carried_to_pendulum"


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
        the :data:`SUMMARY_KEYS` (and, for a scenario result, the :data:`TIMING_KEYS`,
        and all or none of the :data:`BACKGROUND_KEYS`) nor is ``{"unavailable": why}``:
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
        if isinstance(st, dict) and set(st) == {UNAVAILABLE}:
            if not isinstance(st[UNAVAILABLE], str):
                raise ValueError(f"{label} entry {name!r}: the reason it is unavailable must be "
                                 f"a string, got {st[UNAVAILABLE]!r}")
            continue
        keys = set(st) if isinstance(st, dict) else set()
        # A controller with background work has its figures too; one without, or an entry of
        # a run before they were counted, has none.
        wanted = (expected | set(BACKGROUND_KEYS)
                  if _result_kind(result) == "scenario" and keys & set(BACKGROUND_KEYS)
                  else expected)
        if not isinstance(st, dict) or keys != wanted:
            raise ValueError(f"{label} entry {name!r} does not have the summary keys (missing "
                             f"{sorted(wanted - keys)}, unexpected {sorted(keys - wanted)}): "
                             "it was written by another version; re-run it")


def merge_results(earlier: dict, later: dict) -> dict:
    """Combine two result files of the same run (scenario or sweep) for more controllers.

    Parameters
    ----------
    earlier, later : dict
        As written by ``dip-swingup robustness --json``; ``later`` wins where both
        have a controller (an unavailable entry included).

    Returns
    -------
    dict
        The merged result, of the layout of ``later``.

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
                                          *later["controllers"].values()]
                  if UNAVAILABLE not in st}
        if len(trials) > 1:
            raise ValueError(f"numbers of trials differ: {sorted(trials)}")
        return {**later, "controllers": {**earlier["controllers"], **later["controllers"]}}
    if earlier.get("trials") != later.get("trials"):
        raise ValueError(f"numbers of trials differ ({earlier.get('trials')} vs "
                         f"{later.get('trials')})")
    carried = [d.get(LEVELS_CARRIED, False) for d in (earlier, later)]
    if carried[0] != carried[1]:
        raise ValueError("one sweep's disturbance levels were carried to the pendulum and the "
                         "other's were set as written (--imperfections)")
    merged = {**later, "criteria": {}}
    names = list(earlier["criteria"])
    for name in names + [c for c in later["criteria"] if c not in names]:
        a, b = earlier["criteria"].get(name), later["criteria"].get(name)
        if a and b and a["levels"] != b["levels"]:
            raise ValueError(f"levels of {name} differ: {a['levels']} vs {b['levels']}")
        entry = a or b
        merged["criteria"][name] = {"levels": entry["levels"],
                                    "controllers": {**(a or {}).get("controllers", {}),
                                                    **(b or {}).get("controllers", {})}}
    return merged


def _entry_line(name: str, st: dict) -> str:
    if UNAVAILABLE in st:
        return f"{name:>16}: unavailable: {st[UNAVAILABLE]}"
    residual = st["residual_rms_median"]
    if st.get("background_jobs"):
        background = (f", longest re-plan p50 {st['background_ms_p50']:.0f} / p99 "
                      f"{st['background_ms_p99']:.0f} ms of {st['background_lead_ms']:.0f} ms "
                      f"lead, {st['background_late']} of {st['background_jobs']} late, "
                      f"{st['successes_on_time']} successes on time")
    elif st["background_ms_max"] is not None:
        background = (f", background {st['background_ms_max']:.0f} ms of "
                      f"{st['background_lead_ms']:.0f} ms lead")
    else:
        background = ""
    return (f"{name:>16}: {st['successes']}/{st['trials']} = {st['success_rate']:.3f} "
            f"[{st['ci_low']:.3f}, {st['ci_high']:.3f}], residual "
            + (f"{residual:.4f} rad" if residual is not None else "-")
            + f", act() p50 {st['act_ms_p50']:.3f} ms, p99 {st['act_ms_p99']:.3f} ms"
            + background)


def summary_lines(result: dict) -> list[str]:
    """The text summary of a result (scenario or sweep), one line per controller (criterion).

    Parameters
    ----------
    result : dict
        A scenario result or a sweep (see the module docstring).

    Returns
    -------
    list of str
        For a scenario, each controller's successes, Wilson interval, residual and
        ``act()`` timing, or why it is unavailable; for a sweep, each criterion and
        each controller's success rate per level ("-" where it was unavailable,
        with the reasons after).
    """
    if "controllers" in result:
        return [_entry_line(name, st) for name, st in result["controllers"].items()]
    lines = []
    for crit, entry in result["criteria"].items():
        lines.append(crit)
        for name, stats in entry["controllers"].items():
            rates = " ".join("-" if UNAVAILABLE in s else f"{s['success_rate']:.2f}"
                             for s in stats)
            lines.append(f"  {name:>16}: levels {entry['levels']} -> {rates}")
            reasons: dict[str, list] = {}
            for level, s in zip(entry["levels"], stats):
                if UNAVAILABLE in s:
                    reasons.setdefault(s[UNAVAILABLE], []).append(level)
            lines += [f"  {'':>16}  unavailable at {levels}: {why}"
                      for why, levels in reasons.items()]
    return lines


def _build_all(build, pairs, unavailable) -> list:
    """Each pair's controller, or the one-line reason why it cannot be built."""
    built = []
    for name, scenario in pairs:
        try:
            built.append(build(name, scenario))
        except unavailable as exc:
            built.append(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    if all(isinstance(b, str) for b in built):
        reasons = "; ".join(dict.fromkeys(f"{name}: {why}"
                                          for (name, _), why in zip(pairs, built)))
        raise ValueError(f"no controller could be built: {reasons}")
    return built


def _run_built(pairs, built, *, trials, seed, n_jobs, scheduler, progress,
               realtime=False) -> list:
    """The trials of every pair whose controller was built (None for the others)."""
    jobs = [(controller, scenario) for (_, scenario), controller in zip(pairs, built)
            if not isinstance(controller, str)]
    results = iter(run_many(jobs, trials=trials, seed=seed, n_jobs=n_jobs, scheduler=scheduler,
                            progress=progress(trials * len(jobs)) if progress else None,
                            realtime=realtime))
    return [None if isinstance(controller, str) else next(results) for controller in built]


def run_scenario(names: Sequence[str], build: Callable[[str, dict], object], scenario: dict, *,
                 trials: int, seed: int = 0, n_jobs: int = 1, scheduler=None,
                 unavailable: tuple[type[BaseException], ...] = (),
                 progress: Callable[[int], Callable[[int], object]] | None = None,
                 realtime: bool = False) -> dict:
    """Benchmark controllers on one scenario: what ``dip-swingup robustness --scenario`` writes.

    Every controller is built before the first trial runs; then every controller's
    trials go to the workers at once. Each is timed afterwards, alone in this
    process (:func:`time_controller`), whatever ran its trials.

    Parameters
    ----------
    names : sequence of str
        The controllers, in the order of the result.
    build : callable
        ``build(name, scenario) -> controller``.
    scenario : dict
        A validated scenario.
    trials : int
        Trials per controller.
    seed : int
        Run seed.
    n_jobs, scheduler
        Where the trials run (:func:`~dip_env.bench.runner.run_many`).
    unavailable : tuple of exception classes
        What ``build`` raises for a controller that cannot be built for the
        scenario: its entry becomes ``{"unavailable": <the message's first line>}``.
        Any other exception stops the run.
    progress : callable, optional
        ``progress(total)`` is called once every controller is built, with the
        number of trials to run, and returns the callable that is then called with
        the number of trials finished (``tqdm(total=total).update``, say).
    realtime : bool
        Run background work in wall-clock time (:func:`~dip_env.bench.rollout.run_trial`);
        the result then says ``"realtime": true``. Default: deterministic.

    Returns
    -------
    dict
        The scenario result (see the module docstring); a controller with background
        work also has the :data:`BACKGROUND_KEYS` (:func:`summarise_background`).

    Raises
    ------
    ValueError
        If no controller could be built (the reasons are in the message), or for
        invalid counts.
    """
    pairs = [(name, scenario) for name in names]
    built = _build_all(build, pairs, unavailable)
    results = _run_built(pairs, built, trials=trials, seed=seed, n_jobs=n_jobs,
                         scheduler=scheduler, progress=progress, realtime=realtime)
    out = {"scenario": scenario["name"], "pendulum": scenario["pendulum"]["name"],
           "winding": scenario["winding"], "seed": seed, "controllers": {}}
    if realtime:
        out["realtime"] = True
    for name, controller, res in zip(names, built, results):
        if res is None:
            out["controllers"][name] = {UNAVAILABLE: controller}
            continue
        timing = time_controller(controller, scenario, seed=seed, runs=min(TIMED_RUNS, trials))
        out["controllers"][name] = {**summarise(res),
                                    **summarise_timing(timing, scenario["control_period"]),
                                    **(summarise_background(res) or {})}
    return out


def run_sweep(names: Sequence[str], build: Callable[[str, dict], object], base: dict,
              criteria: Sequence[str] | None = None, *, trials: int, seed: int = 0,
              n_jobs: int = 1, scheduler=None, unavailable: tuple[type[BaseException], ...] = (),
              progress: Callable[[int], Callable[[int], object]] | None = None,
              scaled: bool = True) -> dict:
    """Benchmark controllers over criteria sweeps: what ``robustness --criteria`` writes.

    Parameters
    ----------
    names : sequence of str
        The controllers.
    build : callable
        ``build(name, scenario) -> controller``, called for every level's scenario.
    base : dict
        The validated scenario the criteria perturb (usually ``nominal``).
    criteria : sequence of str, optional
        Names from :func:`~dip_env.bench.criteria.criteria_for`; None sweeps every
        criterion of the base scenario's pendulum.
    trials, seed, n_jobs, scheduler, unavailable, progress
        As :func:`run_scenario`; a controller has an unavailable entry at each level
        where it could not be built.
    scaled : bool
        Whether the disturbance levels are carried to the base scenario's pendulum
        (:func:`~dip_env.bench.criteria.criterion_scenarios`). The levels recorded are
        those written for :data:`~dip_env.bench.criteria.LEVELS_PENDULUM` either way.

    Returns
    -------
    dict
        The sweep (see the module docstring).

    Raises
    ------
    ValueError
        For an unknown criterion, if no controller could be built at any level, or for
        invalid counts.
    """
    plan = criteria_plan(base, criteria, scaled=scaled)
    keys = [(crit, name) for crit, levels in plan.items() for name in names for _ in levels]
    pairs = [(name, sc) for crit, levels in plan.items() for name in names for _, sc in levels]
    built = _build_all(build, pairs, unavailable)
    results = _run_built(pairs, built, trials=trials, seed=seed, n_jobs=n_jobs,
                         scheduler=scheduler, progress=progress)
    out = {"pendulum": base["pendulum"]["name"], "winding": base["winding"], "seed": seed,
           "trials": trials, **({LEVELS_CARRIED: True} if levels_carried(base, scaled) else {}),
           "criteria": {crit: {"levels": [lvl for lvl, _ in levels],
                               "controllers": {name: [] for name in names}}
                        for crit, levels in plan.items()}}
    for (crit, name), controller, res in zip(keys, built, results):
        entry = {UNAVAILABLE: controller} if res is None else summarise(res)
        out["criteria"][crit]["controllers"][name].append(entry)
    return out
