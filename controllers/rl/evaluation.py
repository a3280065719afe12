"""Evaluation of a policy (or any controller) on the robustness benchmark's swing-up task.

Evaluation never uses the training reward: it is the robustness benchmark's
swing-up task and success criterion (:func:`dip_env.bench.run_trial`): both
links within 0.1 rad of upright with rates below the scenario's ``rate_tolerance``
(1 rad/s on the DIP) over the last 2 s of a 5.2 s episode, cart on the track.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from dip_env.bench import load_scenario, run_trials, summarise, validate_scenario

from .policy import PolicyController, load_policy_controller

__all__ = ["TUNING_SEED", "evaluate", "rank_snapshots", "snapshot_candidates",
           "snapshot_timesteps"]

#: Run seed of the tuning trials snapshots are chosen on; the benchmark evaluates with 0.
TUNING_SEED = 1000


def evaluate(controller=None, *, episodes: int = 100, seed: int = 0, scenario="nominal",
             n_jobs: int = 1, progress=None) -> dict:
    """Success rate and effort of a policy on the robustness benchmark's swing-up task.

    Parameters
    ----------
    controller : object, str, Path or None
        A controller with ``reset()`` and ``act(t, observation)`` (a
        :class:`controllers.rl.policy.PolicyController`, or any benchmark
        controller such as TVLQR for a side-by-side figure), or a policy
        directory for
        :func:`controllers.rl.policy.load_policy_controller` (None: the committed
        policy).
    episodes : int
        Seeded trials (trial i uses environment seed ``seed + i``).
    seed : int
        Run seed of :func:`dip_env.bench.run_trials`.
    scenario : str or dict
        Scenario name, file, or validated dictionary (default "nominal"). Its
        pendulum must be the policy's own (a policy runs only on the pendulum it
        was trained on; :func:`dip_env.bench.with_pendulum` replaces a
        scenario's pendulum).
    n_jobs : int
        joblib workers.
    progress : callable, optional
        Called with 1 after each trial.

    Returns
    -------
    dict
        ``scenario`` (its name), ``pendulum`` (the scenario's pendulum, by
        name), ``seed``, and the benchmark's summary
        (:func:`dip_env.bench.summarise`): ``trials`` (the number of
        episodes), ``successes``, ``success_rate``, ``ci_low``, ``ci_high`` (95 %
        Wilson), ``J_mean`` (mean of int 0.5 u^2 dt of the applied force,
        N^2 s), ``max_force_mean`` (N), ``swing_up_time_mean`` (s, over the
        successful episodes; None when none succeeded).

    Raises
    ------
    ValueError
        For ``episodes`` that is not a positive integer, an unknown scenario, a
        policy directory without its files, or a scenario whose pendulum is not
        the policy's (:meth:`controllers.rl.policy.PolicyController.check_scenario`).
    TypeError
        For a controller without ``reset()`` and ``act(t, observation)``.
    ImportError
        When a policy is to be loaded without the ``rl`` extra.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if controller is None or isinstance(controller, (str, os.PathLike)):
        controller = load_policy_controller(controller)
    elif not (callable(getattr(controller, "act", None))
              and callable(getattr(controller, "reset", None))):
        raise TypeError(f"controller must have reset() and act(t, observation), or be a policy "
                        f"path; got {type(controller).__name__}")
    sc = (validate_scenario(dict(scenario)) if isinstance(scenario, dict)
          else load_scenario(scenario))
    if isinstance(controller, PolicyController):
        controller.check_scenario(sc)
    results = run_trials(controller, sc, trials=episodes, seed=seed, n_jobs=n_jobs,
                         progress=progress)
    return {"scenario": sc["name"], "pendulum": sc["pendulum"]["name"], "seed": seed,
            **summarise(results)}


def snapshot_candidates(run_dir, top: int) -> list[tuple[str, Path, int | None]]:
    """(label, directory, check successes) of a training run's policies worth comparing.

    A run of ``dip-swingup train-rl`` checks its policy every ``eval.eval_freq`` steps
    (``benchmark_evals.csv``) and saves each snapshot with a success to
    ``benchmark_successes/<timesteps>/``, the best check so far to ``best_benchmark/``,
    EvalCallback's best to ``eval/`` and the last policy to the run directory itself.
    These are the ``top`` saved snapshots with the most check successes (ties: the later;
    label: their timesteps), then ``best_benchmark``, ``eval`` and ``last`` where the run
    wrote them (check successes None: not recorded per directory).

    Parameters
    ----------
    run_dir : str or Path
        A training run's output directory.
    top : int
        How many saved snapshots to take.

    Raises
    ------
    ValueError
        When the run has no ``benchmark_evals.csv``, or no policy at all.
    """
    run_dir = Path(run_dir)
    evals = run_dir / "benchmark_evals.csv"
    if not evals.is_file():
        raise ValueError(f"{run_dir} has no benchmark_evals.csv: not a train-rl run directory")
    with evals.open() as fh:
        rows = [(int(r["timesteps"]), int(r["success"])) for r in csv.DictReader(fh)]
    saved = [(t, k) for t, k in rows
             if (run_dir / "benchmark_successes" / f"{t:08d}" / "model.zip").is_file()]
    out = [(str(t), run_dir / "benchmark_successes" / f"{t:08d}", k)
           for t, k in sorted(saved, key=lambda r: (r[1], r[0]), reverse=True)[:top]]
    for label, directory in (("best_benchmark", run_dir / "best_benchmark"),
                             ("eval", run_dir / "eval"), ("last", run_dir)):
        if (directory / "model.zip").is_file() and (directory / "rl_config.json").is_file():
            out.append((label, directory, None))
    if not out:
        raise ValueError(f"{run_dir} has no policy")
    return out


def rank_snapshots(run_dir, scenario="lab", *, trials: int = 100, top: int = 6,
                   n_jobs: int = 1, echo=None) -> list[dict]:
    """A run's :func:`snapshot_candidates` ranked on tuning trials (run seed
    :data:`TUNING_SEED`, never the benchmark's evaluation seed 0).

    Each candidate runs ``trials`` trials of ``scenario``; they are ranked by successes,
    then by the median final angle error over all trials (a failed trial's counted as
    infinite when it left no finite error).

    Parameters
    ----------
    run_dir : str or Path
        A training run's output directory.
    scenario : str or dict
        The scenario to choose on (name, file or validated dictionary).
    trials : int
        Tuning trials per candidate.
    top : int
        Saved snapshots to compare (:func:`snapshot_candidates`).
    n_jobs : int
        joblib workers.
    echo : callable, optional
        Called with one line of text per candidate as it finishes.

    Returns
    -------
    list of dict
        Best first: ``policy`` (label), ``check_successes``, ``directory``,
        ``final_angle_error_median`` (rad) and the benchmark's summary
        (:func:`dip_env.bench.summarise`).
    """
    sc = (validate_scenario(dict(scenario)) if isinstance(scenario, dict)
          else load_scenario(scenario))
    table = []
    for label, directory, check in snapshot_candidates(run_dir, top):
        controller = load_policy_controller(directory)
        controller.check_scenario(sc)
        results = run_trials(controller, sc, trials=trials, seed=TUNING_SEED, n_jobs=n_jobs)
        errors = [r.final_angle_error if math.isfinite(r.final_angle_error) else math.inf
                  for r in results]
        stats = summarise(results)
        table.append({"policy": label, "check_successes": check, "directory": str(directory),
                      "final_angle_error_median": float(np.median(errors)), **stats})
        if echo is not None:
            residual = stats["residual_rms_median"]
            echo(f"{label:>14} (check {check}): {stats['successes']}/{stats['trials']} "
                 f"[{stats['ci_low']:.3f}, {stats['ci_high']:.3f}], median final angle error "
                 f"{table[-1]['final_angle_error_median']:.3f} rad, residual "
                 + (f"{residual:.4f} rad" if residual is not None else "-"))
    table.sort(key=lambda r: (-r["successes"], r["final_angle_error_median"]))
    return table


def snapshot_timesteps(run_dir, label: str) -> int:
    """The env steps at which a training run saved one of its :func:`snapshot_candidates`.

    A saved snapshot's label is its step count; ``"last"`` is the run's final count
    (``rl_config.json``); ``"best_benchmark"`` is the first check with the most successes,
    then the least median final angle error, as the benchmark check keeps it
    (``benchmark_evals.csv``); ``"eval"`` the first evaluation of the highest mean reward,
    as EvalCallback keeps it (``eval/evaluations.npz``).

    Parameters
    ----------
    run_dir : str or Path
        A training run's output directory.
    label : str
        A candidate's label.

    Raises
    ------
    ValueError
        For an unknown label, or a run without the log that records it.
    """
    run_dir = Path(run_dir)
    if label.isdigit():
        return int(label)
    if label == "last":
        import json

        return int(json.loads((run_dir / "rl_config.json").read_text())["timesteps"])
    if label == "best_benchmark":
        evals = run_dir / "benchmark_evals.csv"
        if not evals.is_file():
            raise ValueError(f"{run_dir} has no benchmark_evals.csv")
        with evals.open() as fh:
            rows = list(csv.DictReader(fh))
        best = max(range(len(rows)), key=lambda i: (int(rows[i]["success"]),
                                                    -float(rows[i]["final_angle_error"]), -i))
        return int(rows[best]["timesteps"])
    if label == "eval":
        path = run_dir / "eval" / "evaluations.npz"
        if not path.is_file():
            raise ValueError(f"{run_dir} has no eval/evaluations.npz")
        with np.load(path) as data:
            means = data["results"].mean(axis=1)
            return int(data["timesteps"][int(np.argmax(means))])
    raise ValueError(f"unknown snapshot label {label!r}: a step count, 'last', "
                     f"'best_benchmark' or 'eval'")
