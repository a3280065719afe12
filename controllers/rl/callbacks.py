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
    """Every ``eval_freq`` env steps, runs the benchmark's nominal swing-up with the
    current policy; keeps the best one (success first, then final angle error).

    Each check appends a row to ``out_dir/benchmark_evals.csv``; the best policy so
    far is saved to ``out_dir/best_benchmark/`` and every successful one to
    ``out_dir/benchmark_successes/<timesteps>/``.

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
    """

    def __init__(self, out_dir: Path, eval_freq: int, n_envs: int, control_period: float,
                 vec_normalize):
        super().__init__()
        self.out_dir = Path(out_dir)
        self.eval_freq = max(1, int(eval_freq) // max(1, n_envs))
        self.control_period = control_period
        self.vec_normalize = vec_normalize
        self.best_key = None
        self.rows = []

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq == 0:
            self.evaluate_now()
        return True

    def evaluate_now(self):
        """Run one nominal benchmark trial with the current policy and record it."""
        from dip_env.robustness import run_trial

        controller = PolicyController.from_model(self.model, self.vec_normalize,
                                                 control_period=self.control_period)
        try:
            result = run_trial(controller, self.scenario, 0, 0)
        except Exception as exc:  # a failed check must not end hours of training
            print(f"[benchmark] {self.num_timesteps} steps: evaluation failed: {exc!r}",
                  file=sys.stderr, flush=True)
            return
        row = {"timesteps": self.num_timesteps, "success": int(result.success),
               "final_angle_error": result.final_angle_error,
               "swing_up_time": result.swing_up_time, "J": result.effort,
               "wall_seconds": time.monotonic() - self._t0}
        self.rows.append(row)
        path = self.out_dir / "benchmark_evals.csv"
        new = not path.exists()
        with path.open("a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        err = result.final_angle_error if math.isfinite(result.final_angle_error) else 1e9
        key = (int(result.success), -err)
        if self.best_key is None or key > self.best_key:
            self.best_key = key
            save_policy(self.out_dir / "best_benchmark", self.model, self.vec_normalize)
        if result.success:
            # Every successful snapshot, to choose among them on more episodes later.
            save_policy(self.out_dir / "benchmark_successes" / f"{self.num_timesteps:08d}",
                        self.model, self.vec_normalize)
        print(f"[benchmark] {self.num_timesteps} steps: "
              f"{'SUCCESS' if result.success else 'failure'}, final angle error "
              f"{result.final_angle_error:.3f} rad", flush=True)

    def _on_training_start(self) -> None:
        from dip_env.robustness import load_scenario

        self._t0 = time.monotonic()
        # Read once: the scenario file may change on disk during a long run.
        self.scenario = load_scenario("nominal")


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
