"""Stable-Baselines3 callbacks of :func:`controllers.rl.train`: wall-clock stop, benchmark checks.

Only training imports this module, so it imports Stable-Baselines3 at the top;
everything else in :mod:`controllers.rl` works without it.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from dip_env.model import pendulum_record

from .policy import PolicyController, save_normalization, save_policy

__all__ = ["WallClockStop", "BenchmarkEval", "SaveNormalization"]


class WallClockStop(BaseCallback):
    """Stops training after ``max_seconds`` of wall time (checked every step).

    Parameters
    ----------
    max_seconds : float
        Wall-clock budget (s) from the start of training.
    """

    def __init__(self, max_seconds: float):
        super().__init__()
        self.max_seconds = float(max_seconds)
        self.stopped_early = False

    def _on_training_start(self) -> None:
        self._start = time.monotonic()

    def _on_step(self) -> bool:
        if time.monotonic() - self._start > self.max_seconds:
            self.stopped_early = True
            return False
        return True


class BenchmarkEval(BaseCallback):
    """Every ``eval_freq`` env steps, runs benchmark trials (by default the nominal
    swing-up, trial 0 of run seed 0, on the training pendulum) with the current
    policy; keeps the best one (most successes first, then the smallest median
    final angle error).

    Each check appends a row to ``out_dir/benchmark_evals.csv``; the best policy so
    far is saved to ``out_dir/best_benchmark/`` and every one with a success to
    ``out_dir/benchmark_successes/<timesteps>/``. A policy trained for a rig family
    is checked on tuning trials (``scenario="lab"``, ``seed=1000``), never on the
    evaluation seeds.

    Parameters
    ----------
    out_dir : str or Path
        The run's output directory.
    eval_freq : int
        Environment steps between checks (all copies together).
    n_envs : int
        Number of training environments (each callback call is ``n_envs`` steps).
    control_period : float
        Decision period of the policy (s).
    vec_normalize : stable_baselines3.common.vec_env.VecNormalize or None
        The training normalisation, whose current statistics the check uses.
    pendulum : None, str, os.PathLike, dict or PendulumParams
        The training pendulum, which replaces the nominal scenario's (None: the
        default, ``dip``); its ``force_limit`` (N) is the force of the action +1.
    scenario : str or dict
        The scenario of the checks: a shipped name, a file or a validated mapping,
        carried to ``pendulum`` with its imperfections scaled to it.
    seed : int
        Run seed of the checks (:func:`dip_env.bench.run_trials`).
    trials : int
        Trials per check (trials 0 .. trials-1 of ``seed``).
    observation : {"env", "encoders"}
        What the policy observes (:class:`controllers.rl.policy.PolicyController`).
    """

    def __init__(self, out_dir: Path, eval_freq: int, n_envs: int, control_period: float,
                 vec_normalize, pendulum=None, *, scenario="nominal", seed: int = 0,
                 trials: int = 1, observation: str = "env"):
        super().__init__()
        self.out_dir = Path(out_dir)
        self.eval_freq = max(1, int(eval_freq) // max(1, n_envs))
        self.control_period = control_period
        self.vec_normalize = vec_normalize
        self.pendulum = pendulum_record(pendulum)
        if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
            raise ValueError(f"benchmark trials must be a positive integer, got {trials!r}")
        self.scenario_spec = scenario
        self.seed = int(seed)
        self.trials = trials
        self.observation = observation
        self.best_key = None
        self.rows = []

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq == 0:
            self.evaluate_now()
        return True

    def evaluate_now(self):
        """Run the check's benchmark trials with the current policy and record them."""
        import numpy as np

        from dip_env.bench import run_trials

        controller = PolicyController.from_model(self.model, self.vec_normalize,
                                                 control_period=self.control_period,
                                                 force_limit=self.pendulum["force_limit"],
                                                 pendulum=self.pendulum,
                                                 observation=self.observation)
        try:
            results = run_trials(controller, self.scenario, trials=self.trials, seed=self.seed)
        except Exception as exc:  # a failed check must not end hours of training
            print(f"[benchmark] {self.num_timesteps} steps: evaluation failed: {exc!r}",
                  file=sys.stderr, flush=True)
            return
        successes = sum(r.success for r in results)
        errors = [r.final_angle_error if math.isfinite(r.final_angle_error) else 1e9
                  for r in results]
        times = [r.swing_up_time for r in results if r.success]
        row = {"timesteps": self.num_timesteps, "success": successes, "trials": self.trials,
               "final_angle_error": float(np.median(errors)),
               "swing_up_time": float(np.mean(times)) if times else float("nan"),
               "J": float(np.mean([r.effort for r in results])),
               "wall_seconds": time.monotonic() - self._t0}
        self.rows.append(row)
        path = self.out_dir / "benchmark_evals.csv"
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        key = (successes, -row["final_angle_error"])
        if self.best_key is None or key > self.best_key:
            self.best_key = key
            save_policy(self.out_dir / "best_benchmark", self.model, self.vec_normalize)
        if successes:
            # Every successful snapshot, to choose among them on more episodes later.
            save_policy(self.out_dir / "benchmark_successes" / f"{self.num_timesteps:08d}",
                        self.model, self.vec_normalize)
        outcome = ((f"{successes}/{self.trials} successes" if self.trials > 1
                    else "SUCCESS") if successes else
                   (f"0/{self.trials} successes" if self.trials > 1 else "failure"))
        print(f"[benchmark] {self.num_timesteps} steps: {outcome}, "
              f"{'median ' if self.trials > 1 else ''}final angle error "
              f"{row['final_angle_error']:.3f} rad", flush=True)

    def _on_training_start(self) -> None:
        from dip_env.bench import load_scenario, validate_scenario, with_pendulum

        self._t0 = time.monotonic()
        # Read once: the scenario file may change on disk during a long run.
        spec = self.scenario_spec
        scenario = (validate_scenario(dict(spec)) if isinstance(spec, dict)
                    else load_scenario(spec))
        self.scenario = with_pendulum(scenario, self.pendulum, scaled=True)


class SaveNormalization(BaseCallback):
    """On EvalCallback's new best model, saves the observation statistics it was run with.

    Parameters
    ----------
    directory : str or Path
        Where EvalCallback saves its best model.
    vec_normalize : stable_baselines3.common.vec_env.VecNormalize or None
        The training normalisation; None saves nothing.
    """

    def __init__(self, directory: Path, vec_normalize):
        super().__init__()
        self.directory = Path(directory)
        self.vec_normalize = vec_normalize

    def _on_step(self) -> bool:
        if self.vec_normalize is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
            save_normalization(self.directory, self.vec_normalize)
        return True
