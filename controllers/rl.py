"""Stable-Baselines3 baseline: train SAC, TQC or PPO on ``DIPSwingUp-v0`` and run the policy.

Everything here that needs PyTorch or Stable-Baselines3 imports it lazily, so
``import controllers.rl`` works without the optional ``rl`` extra; the first
call that needs them raises an ImportError that says how to install them.

Training (:func:`train`) uses the same environment as everyone else with two
RL-friendly settings, both documented in the per-algorithm YAML files of
``controllers/rl_hyperparams``:

* a coarser control period (0.02 s instead of the benchmark's 0.005 s): the
  policy controller (:class:`PolicyController`) holds each action over the
  corresponding number of benchmark steps, which reproduces the training
  dynamics exactly;
* a reward variant (:class:`SwingUpTrainingWrapper`): the environment's reward
  plus a balance bonus that is only earned near upright at low rates. A plain
  tip-height reward learns to swing up quickly but settles into spinning through
  the top with brief catches, a well-known local optimum; part of the episodes
  also start near upright so that balancing is learnt early.

Evaluation (:func:`evaluate`) never uses the training reward: it is the
robustness benchmark's swing-up task and success criterion
(:func:`dip_env.robustness.run_trial`): both links within 0.1 rad of upright with
rates below 1 rad/s over the last 2 s of a 5.2 s episode, cart on the track.

A trained policy directory holds

==========================  =====================================================
file                        content
==========================  =====================================================
``model.zip``               the SB3 model (no replay buffer)
``obs_normalization.json``  VecNormalize observation statistics (mean, var, clip)
``vecnormalize.pkl``        the same statistics as SB3 pickles them (for resuming)
``rl_config.json``          algorithm, training-env settings, seed, steps, timing
==========================  =====================================================
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

__all__ = ["ALGORITHMS", "INSTALL_HINT", "DEFAULT_POLICY_DIR", "require_rl", "load_hyperparams",
           "SwingUpTrainingWrapper", "make_training_env", "PolicyController",
           "load_policy_controller", "train", "evaluate", "read_monitor_logs",
           "plot_learning_curve"]

ALGORITHMS = ("sac", "tqc", "ppo")

INSTALL_HINT = 'pip install torch==2.13.0 && pip install ".[rl]"'

#: The committed policy (see its README.md for how it was trained).
DEFAULT_POLICY_DIR = Path(__file__).resolve().parent / "policies" / "sac_dip"

#: The shipped per-algorithm YAML files.
_HYPERPARAMS_DIR = Path(__file__).resolve().parent / "rl_hyperparams"

#: Environment settings of the training wrapper and their defaults.
ENV_DEFAULTS = {
    "control_period": 0.02,
    "episode_seconds": 8.0,
    "reward": "balance",
    "balance_weight": 1.0,
    "balance_angle_margin": 0.3,
    "balance_rate_margin": 2.0,
    "upright_start_prob": 0.0,
    "reset_noise_scale": 0.01,
}

_REWARDS = ("env", "balance")
_NON_SB3_KEYS = ("env", "n_timesteps", "n_envs", "normalize", "eval")


def require_rl():
    """Import and return ``(torch, stable_baselines3)``, or explain how to install them.

    Raises
    ------
    ImportError
        When PyTorch, Stable-Baselines3 or sb3-contrib is missing, with the
        install command in the message.
    """
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise ImportError(f"the RL baseline needs the optional 'rl' extra (PyTorch, "
                          f"Stable-Baselines3, sb3-contrib), which is not installed "
                          f"({exc}). Install it with: {INSTALL_HINT}") from exc
    return torch, stable_baselines3


def _algorithm_class(algo: str):
    require_rl()
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "tqc":
        from sb3_contrib import TQC

        return TQC
    raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")


# --- hyperparameters -------------------------------------------------------------------
def load_hyperparams(algo: str, path=None) -> dict:
    """The hyperparameters of one algorithm: the shipped YAML, or the file ``path``.

    Parameters
    ----------
    algo : {"sac", "tqc", "ppo"}
    path : str or Path, optional
        A YAML file with the same layout as ``controllers/rl_hyperparams/<algo>.yml``.

    Returns
    -------
    dict
        With ``env`` completed from :data:`ENV_DEFAULTS`.
    """
    import yaml

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    if path is None:
        text = (_HYPERPARAMS_DIR / f"{algo}.yml").read_text()
    else:
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"hyperparameter file {path} does not exist")
        text = path.read_text()
    hp = yaml.safe_load(text)
    if not isinstance(hp, dict):
        raise ValueError(f"hyperparameters of {algo} must be a YAML mapping, "
                         f"got {type(hp).__name__}")
    env = dict(ENV_DEFAULTS)
    unknown = set(hp.get("env") or {}) - set(ENV_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown env settings {sorted(unknown)}; known: {sorted(ENV_DEFAULTS)}")
    env.update(hp.get("env") or {})
    hp["env"] = env
    return hp


# --- training environment --------------------------------------------------------------
def _gaussian_tolerance(distance: float, margin: float) -> float:
    """1 at zero, 0.1 at ``margin`` (the dm_control gaussian)."""
    d = distance / margin * math.sqrt(-2.0 * math.log(0.1))
    return math.exp(-0.5 * d * d)


class SwingUpTrainingWrapper(gym.Wrapper):
    """RL-friendly reward and start states on top of ``DIPSwingUp-v0`` (training only).

    Parameters
    ----------
    env : gymnasium.Env
        A ``DIPSwingUp-v0`` environment (with its TimeLimit).
    reward : {"env", "balance"}
        ``"env"`` keeps the environment's reward; ``"balance"`` adds
        ``balance_weight * tol(max_i |th_i - pi|, balance_angle_margin) *
        tol(max_i |th_i'|, balance_rate_margin)``, a bonus in [0, 1] only earned
        near upright with small rates (``tol`` is 1 at 0 and 0.1 at the margin).
        The bonus is in ``info["reward_terms"]["balance"]``.
    balance_weight : float
        Weight of the bonus (the environment's reward is in [0, 1]).
    balance_angle_margin : float
        rad.
    balance_rate_margin : float
        rad/s.
    upright_start_prob : float
        Probability in [0, 1] that an episode starts near upright instead of
        hanging: angles pi + U(-0.3, 0.3) rad, rates U(-1, 1) rad/s, cart at
        U(-0.3, 0.3) m, at rest. Drawn from the environment's seeded generator.
    """

    def __init__(self, env, *, reward="balance", balance_weight=1.0, balance_angle_margin=0.3,
                 balance_rate_margin=2.0, upright_start_prob=0.0):
        super().__init__(env)
        if reward not in _REWARDS:
            raise ValueError(f"reward must be one of {_REWARDS}, got {reward!r}")
        for name, value in (("balance_weight", balance_weight),
                            ("balance_angle_margin", balance_angle_margin),
                            ("balance_rate_margin", balance_rate_margin)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if balance_angle_margin == 0 or balance_rate_margin == 0:
            raise ValueError("balance margins must be positive")
        if not (isinstance(upright_start_prob, (int, float)) and 0.0 <= upright_start_prob <= 1.0):
            raise ValueError(f"upright_start_prob must be in [0, 1], got {upright_start_prob!r}")
        self.reward_kind = reward
        self.balance_weight = float(balance_weight)
        self.balance_angle_margin = float(balance_angle_margin)
        self.balance_rate_margin = float(balance_rate_margin)
        self.upright_start_prob = float(upright_start_prob)
        self._n_links = env.unwrapped.n_links

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        rng = self.env.unwrapped.np_random
        if not options and self.upright_start_prob > 0 and rng.uniform() < self.upright_start_prob:
            n = self._n_links
            start = np.concatenate([
                rng.uniform(-0.3, 0.3, 1),
                np.pi + rng.uniform(-0.3, 0.3, n),
                np.zeros(1),
                rng.uniform(-1.0, 1.0, n)])
            obs, info = self.env.reset(options={"state": start})
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.reward_kind == "balance":
            n = self._n_links
            state = info["state"]
            err = np.abs((state[1:1 + n] - np.pi + np.pi) % (2 * np.pi) - np.pi).max()
            rate = np.abs(state[2 + n:]).max()
            bonus = (_gaussian_tolerance(float(err), self.balance_angle_margin)
                     * _gaussian_tolerance(float(rate), self.balance_rate_margin))
            info["reward_terms"] = {**info["reward_terms"], "balance": bonus}
            reward = float(reward) + self.balance_weight * bonus
        return obs, reward, terminated, truncated, info


def make_training_env(env_settings: dict | None = None, *, seed: int | None = None,
                      monitor_file: str | None = None):
    """One training environment: ``DIPSwingUp-v0``, the wrapper, actions in [-1, 1], Monitor.

    Parameters
    ----------
    env_settings : dict, optional
        Keys of :data:`ENV_DEFAULTS` (missing ones take their default).
    seed : int, optional
        Seeds the environment's generator and the action space.
    monitor_file : str, optional
        Prefix of the Monitor CSV (``<monitor_file>.monitor.csv``); None keeps no log.
    """
    require_rl()
    from stable_baselines3.common.monitor import Monitor

    import dip_env  # noqa: F401  (registers the environment)

    settings = dict(ENV_DEFAULTS)
    unknown = set(env_settings or {}) - set(ENV_DEFAULTS)
    if unknown:
        raise ValueError(f"unknown env settings {sorted(unknown)}; known: {sorted(ENV_DEFAULTS)}")
    settings.update(env_settings or {})
    dt = float(settings["control_period"])
    steps = int(round(settings["episode_seconds"] / dt))
    if steps < 1:
        raise ValueError(f"episode_seconds {settings['episode_seconds']} is shorter than one "
                         f"control period {dt}")
    env = gym.make("DIPSwingUp-v0", control_period=dt, max_episode_steps=steps,
                   reset_noise_scale=settings["reset_noise_scale"])
    env = SwingUpTrainingWrapper(
        env, reward=settings["reward"], balance_weight=settings["balance_weight"],
        balance_angle_margin=settings["balance_angle_margin"],
        balance_rate_margin=settings["balance_rate_margin"],
        upright_start_prob=settings["upright_start_prob"])
    env = gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))
    env = Monitor(env, monitor_file)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


# --- the policy as a benchmark controller -------------------------------------------------
class PolicyController:
    """A trained policy behind the benchmark's controller interface.

    The policy decides every ``control_period`` seconds (its training period) and
    its force is held in between, whatever the period at which :meth:`act` is
    called: a new action is computed when ``t`` reaches the next multiple of
    ``control_period`` (to 1e-9 s). With a calling period that divides the
    training period this reproduces the training dynamics exactly.

    Parameters
    ----------
    predict : callable
        ``predict(normalized_obs (d,)) -> action in [-1, 1]``, deterministic.
    obs_mean, obs_var : ndarray, shape (d,)
        Observation normalisation statistics; None for no normalisation.
    clip_obs : float
        Normalised observations are clipped to [-clip_obs, clip_obs].
    epsilon : float
        Added to the variance before the square root.
    control_period : float
        Decision period of the policy (s).
    force_limit : float
        Force of the action +1 (N).
    """

    def __init__(self, predict, *, obs_mean=None, obs_var=None, clip_obs=10.0, epsilon=1e-8,
                 control_period=0.02, force_limit=80.0):
        if not callable(predict):
            raise TypeError(f"predict must be callable, got {type(predict).__name__}")
        if not (control_period > 0 and math.isfinite(control_period)):
            raise ValueError(f"control_period must be a positive number of seconds, "
                             f"got {control_period!r}")
        self._predict = predict
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, float)
        self.obs_std = None if obs_var is None else np.sqrt(np.asarray(obs_var, float) + epsilon)
        self.clip_obs = float(clip_obs)
        self.control_period = float(control_period)
        self.force_limit = float(force_limit)
        self.reset()

    def reset(self) -> None:
        """Forget the held action: the next :meth:`act` decides afresh."""
        self._next_decision = 0.0
        self._force = 0.0

    def normalize(self, observation) -> np.ndarray:
        """The observation as the policy saw it in training, shape (d,)."""
        obs = np.asarray(observation, float)
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)

    def act(self, t: float, observation) -> float:
        """Cart force (N) at time ``t`` (s) for the environment observation, shape (d,)."""
        if t >= self._next_decision - 1e-9:
            action = float(np.asarray(self._predict(self.normalize(observation))).reshape(-1)[0])
            self._force = float(np.clip(action, -1.0, 1.0)) * self.force_limit
            while self._next_decision <= t + 1e-9:
                self._next_decision += self.control_period
        return self._force

    @classmethod
    def from_model(cls, model, vec_normalize=None, *, control_period: float,
                   force_limit: float = 80.0):
        """A controller from an in-memory SB3 model and its VecNormalize (or None)."""
        def predict(obs):
            action, _ = model.predict(obs.astype(np.float32), deterministic=True)
            return action

        kwargs = {}
        if vec_normalize is not None and vec_normalize.norm_obs:
            kwargs = dict(obs_mean=vec_normalize.obs_rms.mean.copy(),
                          obs_var=vec_normalize.obs_rms.var.copy(),
                          clip_obs=vec_normalize.clip_obs, epsilon=vec_normalize.epsilon)
        return cls(predict, control_period=control_period, force_limit=force_limit, **kwargs)


class _LazyPolicy:
    """``predict`` of a saved model, loaded on first use (so the controller pickles cheaply)."""

    def __init__(self, model_path: Path, algo: str):
        self.model_path = Path(model_path)
        self.algo = algo
        self._model = None

    def __call__(self, obs):
        if self._model is None:
            torch, _ = require_rl()
            torch.set_num_threads(1)
            self._model = _algorithm_class(self.algo).load(self.model_path, device="cpu")
        action, _ = self._model.predict(obs.astype(np.float32), deterministic=True)
        return action

    def __getstate__(self):
        return {"model_path": self.model_path, "algo": self.algo, "_model": None}


def _policy_dir(path) -> Path:
    path = DEFAULT_POLICY_DIR if path is None else Path(path)
    if path.is_file() and path.suffix == ".zip":
        path = path.parent
    if not path.is_dir():
        raise ValueError(f"policy {path} is neither a directory written by train-rl nor its "
                         f"model.zip")
    for name in ("model.zip", "rl_config.json"):
        if not (path / name).is_file():
            raise ValueError(f"policy directory {path} has no {name}")
    return path


def load_policy_controller(path=None) -> PolicyController:
    """The policy saved in ``path`` (default: the committed one) as a benchmark controller.

    Parameters
    ----------
    path : str or Path, optional
        A directory written by :func:`train` (or its ``model.zip``); default
        :data:`DEFAULT_POLICY_DIR`.

    Returns
    -------
    PolicyController
        Its ``act(t, observation)`` may be called at any period dividing the
        training period (0.005 s in the benchmark).

    Raises
    ------
    ImportError
        Without the ``rl`` extra.
    ValueError
        When the directory lacks the model or its configuration.
    """
    require_rl()
    directory = _policy_dir(path)
    config = json.loads((directory / "rl_config.json").read_text())
    norm = {}
    norm_file = directory / "obs_normalization.json"
    if norm_file.is_file():
        stats = json.loads(norm_file.read_text())
        norm = dict(obs_mean=stats["mean"], obs_var=stats["var"], clip_obs=stats["clip_obs"],
                    epsilon=stats["epsilon"])
    return PolicyController(_LazyPolicy(directory / "model.zip", config["algo"]),
                            control_period=config["env"]["control_period"],
                            force_limit=config.get("force_limit", 80.0), **norm)


# --- evaluation on the benchmark ---------------------------------------------------------
def _summary(results) -> dict:
    from dip_env.robustness import wilson_interval

    n = len(results)
    k = sum(r.success for r in results)
    low, high = wilson_interval(k, n)
    times = [r.swing_up_time for r in results if r.success]
    return {
        "episodes": n,
        "successes": k,
        "success_rate": k / n if n else float("nan"),
        "ci_low": low,
        "ci_high": high,
        "J_mean": float(np.mean([r.effort for r in results])) if n else float("nan"),
        "max_force_mean": float(np.mean([r.max_force for r in results])) if n else float("nan"),
        # over the successful episodes: a failed one has no swing-up time
        "swing_up_time_mean": float(np.mean(times)) if times else float("nan"),
    }


def evaluate(controller=None, *, episodes: int = 100, seed: int = 0, scenario="nominal",
             n_jobs: int = 1, progress=None) -> dict:
    """Success rate and effort of a policy on the robustness benchmark's swing-up task.

    Parameters
    ----------
    controller : object, str, Path or None
        A controller with ``reset()`` and ``act(t, observation)`` (a
        :class:`PolicyController`, or any benchmark controller such as TVLQR for a
        side-by-side figure), or a policy directory for
        :func:`load_policy_controller` (None: the committed policy).
    episodes : int
        Seeded trials (trial i uses environment seed ``seed + i``).
    seed : int
        Run seed of :func:`dip_env.robustness.run_trials`.
    scenario : str or dict
        Scenario name, file, or validated dictionary (default "nominal").
    n_jobs : int
        joblib workers.
    progress : callable, optional
        Called with 1 after each trial.

    Returns
    -------
    dict
        ``episodes``, ``successes``, ``success_rate``, ``ci_low``, ``ci_high``
        (95 % Wilson), ``J_mean`` (mean of int 0.5 u^2 dt of the applied force,
        N^2 s), ``max_force_mean`` (N), ``swing_up_time_mean`` (s, over the
        successful episodes; NaN when none), and ``scenario``, ``seed``.
    """
    from dip_env.robustness import load_scenario, run_trials, validate_scenario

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
    results = run_trials(controller, sc, trials=episodes, seed=seed, n_jobs=n_jobs,
                         progress=progress)
    return {"scenario": sc["name"], "seed": seed, **_summary(results)}


# --- training ----------------------------------------------------------------------------
def _callback_classes():
    from stable_baselines3.common.callbacks import BaseCallback

    class WallClockStop(BaseCallback):
        """Stops training after ``max_seconds`` of wall time (checked every step)."""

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
        current policy; keeps the best one (success first, then final angle error)."""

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
                _save_policy(self.out_dir / "best_benchmark", self.model, self.vec_normalize)
            if result.success:
                # Every successful snapshot, to choose among them on more episodes later.
                _save_policy(self.out_dir / "benchmark_successes" / f"{self.num_timesteps:08d}",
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
        """On EvalCallback's new best model, saves the observation statistics it was run with."""

        def __init__(self, directory: Path, vec_normalize):
            super().__init__()
            self.directory = Path(directory)
            self.vec_normalize = vec_normalize

        def _on_step(self) -> bool:
            if self.vec_normalize is not None:
                self.directory.mkdir(parents=True, exist_ok=True)
                _save_policy_stats_only(self.directory, self.vec_normalize)
            return True

    return WallClockStop, BenchmarkEval, SaveNormalization


def _save_policy(directory: Path, model, vec_normalize, config: dict | None = None) -> None:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model.save(directory / "model.zip")
    if vec_normalize is not None:
        vec_normalize.save(str(directory / "vecnormalize.pkl"))
        if vec_normalize.norm_obs:
            stats = {"mean": vec_normalize.obs_rms.mean.tolist(),
                     "var": vec_normalize.obs_rms.var.tolist(),
                     "count": float(vec_normalize.obs_rms.count),
                     "clip_obs": float(vec_normalize.clip_obs),
                     "epsilon": float(vec_normalize.epsilon)}
            (directory / "obs_normalization.json").write_text(json.dumps(stats, indent=2) + "\n")
    if config is not None:
        (directory / "rl_config.json").write_text(json.dumps(config, indent=2) + "\n")


def train(algo: str = "sac", *, steps: int | None = None, seed: int = 0, out="runs/sac",
          tensorboard: bool = False, max_seconds: float | None = None, hyperparams=None,
          progress_bar: bool = True, benchmark_eval: bool = True, verbose: int = 0) -> dict:
    """Train a policy and write it, its logs and its learning curve to ``out``.

    Parameters
    ----------
    algo : {"sac", "tqc", "ppo"}
    steps : int, optional
        Environment steps (all copies together); default the YAML's ``n_timesteps``.
    seed : int
        Seeds SB3 (torch, numpy), the training envs (seed + i) and the EvalCallback
        env (seed + 10000).
    out : str or Path
        Output directory: ``model.zip`` (last), ``best_benchmark/`` (best policy on
        the benchmark's nominal swing-up, checked every ``eval.eval_freq`` steps),
        ``eval/best_model.zip`` (EvalCallback's best mean training reward),
        ``monitor/``, ``benchmark_evals.csv``, ``learning_curve.png``, ``rl_config.json``.
    tensorboard : bool
        Also log to ``out/tensorboard`` (needs the ``tensorboard`` package).
    max_seconds : float, optional
        Wall-clock budget (s): training stops after it, keeping everything saved.
    hyperparams : dict, str or Path, optional
        A hyperparameter dictionary (layout of the YAML) or a YAML file; default
        the shipped ``controllers/rl_hyperparams/<algo>.yml``.
    progress_bar : bool
        SB3's progress bar (tqdm + rich).
    benchmark_eval : bool
        Run the benchmark evaluation callback.

    Returns
    -------
    dict
        The run's ``rl_config.json`` content (settings, timesteps, wall time, steps/s).
    """
    torch, sb3 = require_rl()
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    if isinstance(hyperparams, dict):
        hp = load_hyperparams(algo)
        hp.update({k: v for k, v in hyperparams.items() if k != "env"})
        hp["env"].update(hyperparams.get("env") or {})
    else:
        hp = load_hyperparams(algo, hyperparams)
    steps = int(hp.get("n_timesteps", 100_000) if steps is None else steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps}")
    if max_seconds is not None and not max_seconds > 0:
        raise ValueError(f"max_seconds must be positive, got {max_seconds!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "monitor").mkdir(exist_ok=True)
    for stale in (out / "benchmark_evals.csv",):
        if stale.exists():
            stale.unlink()

    # One thread: two made SAC's gradient step 3-4x slower on this 2-core machine.
    torch.set_num_threads(1)
    set_random_seed(seed)
    env_settings = hp["env"]
    n_envs = int(hp.get("n_envs", 1))

    def factory(i):
        return lambda: make_training_env(env_settings, seed=seed + i,
                                         monitor_file=str(out / "monitor" / f"train_{i}"))

    venv = DummyVecEnv([factory(i) for i in range(n_envs)])
    eval_venv = DummyVecEnv([lambda: make_training_env(
        env_settings, seed=seed + 10_000, monitor_file=str(out / "monitor" / "eval"))])
    eval_venv.seed(seed + 10_000)
    venv.seed(seed)
    norm = hp.get("normalize") or None
    vec_normalize = None
    if norm:
        norm = {} if norm is True else dict(norm)
        venv = vec_normalize = VecNormalize(venv, gamma=hp.get("gamma", 0.99), **norm)
        eval_venv = VecNormalize(eval_venv, training=False, norm_obs=norm.get("norm_obs", True),
                                 norm_reward=False, clip_obs=norm.get("clip_obs", 10.0))

    kwargs = {k: v for k, v in hp.items() if k not in _NON_SB3_KEYS}
    policy = kwargs.pop("policy", "MlpPolicy")
    if tensorboard:
        kwargs["tensorboard_log"] = str(out / "tensorboard")
    model = _algorithm_class(algo)(policy, venv, seed=seed, verbose=verbose, device="cpu",
                                   **kwargs)

    eval_cfg = hp.get("eval") or {}
    eval_freq = int(eval_cfg.get("eval_freq", 10_000))
    WallClockStop, BenchmarkEval, SaveNormalization = _callback_classes()
    callbacks = [EvalCallback(eval_venv, n_eval_episodes=int(eval_cfg.get("n_eval_episodes", 5)),
                              eval_freq=max(1, eval_freq // n_envs),
                              callback_on_new_best=SaveNormalization(out / "eval", vec_normalize),
                              best_model_save_path=str(out / "eval"), log_path=str(out / "eval"),
                              deterministic=True, verbose=0)]
    bench = None
    if benchmark_eval:
        bench = BenchmarkEval(out, eval_freq, n_envs, env_settings["control_period"],
                              vec_normalize)
        callbacks.append(bench)
    clock = None
    if max_seconds is not None:
        clock = WallClockStop(max_seconds)
        callbacks.append(clock)

    start = time.perf_counter()
    try:
        model.learn(total_timesteps=steps, callback=CallbackList(callbacks),
                    progress_bar=progress_bar, tb_log_name=algo)
    except BaseException:
        # Keep what was learnt (interrupt, or an error in a callback) before re-raising.
        _save_policy(out / "interrupted", model, vec_normalize)
        raise
    wall = time.perf_counter() - start
    if bench is not None and (not bench.rows or bench.rows[-1]["timesteps"] != model.num_timesteps):
        bench.evaluate_now()

    import stable_baselines3 as _sb3

    config = {
        "algo": algo,
        "seed": seed,
        "requested_timesteps": steps,
        "timesteps": int(model.num_timesteps),
        "wall_seconds": round(wall, 1),
        "steps_per_second": round(model.num_timesteps / wall, 1),
        "stopped_by_wall_clock": bool(clock is not None and clock.stopped_early),
        "max_seconds": max_seconds,
        "env_id": "DIPSwingUp-v0",
        "env": env_settings,
        "force_limit": float(venv.get_attr("unwrapped")[0].params.force_limit),
        "hyperparams": {k: v for k, v in hp.items() if k != "env"},
        "command": " ".join([os.path.basename(sys.argv[0])] + sys.argv[1:]),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": _sb3.__version__},
    }
    _save_policy(out, model, vec_normalize, config)
    successes = sorted((out / "benchmark_successes").glob("*")) \
        if (out / "benchmark_successes").is_dir() else []
    if (out / "eval" / "best_model.zip").is_file():
        os.replace(out / "eval" / "best_model.zip", out / "eval" / "model.zip")
    for sub in ["best_benchmark", "eval", *(str(p.relative_to(out)) for p in successes)]:
        if (out / sub / "model.zip").is_file():
            (out / sub / "rl_config.json").write_text(json.dumps(config, indent=2) + "\n")
    try:
        plot_learning_curve(out, out / "learning_curve.png",
                            title=f"{algo.upper()} on DIPSwingUp-v0")
    except Exception as exc:  # a failed plot must not lose a finished run
        print(f"learning curve not drawn: {exc}", file=sys.stderr)
    venv.close()
    eval_venv.close()
    return config


def _save_policy_stats_only(directory: Path, vec_normalize) -> None:
    vec_normalize.save(str(directory / "vecnormalize.pkl"))
    stats = {"mean": vec_normalize.obs_rms.mean.tolist(), "var": vec_normalize.obs_rms.var.tolist(),
             "count": float(vec_normalize.obs_rms.count), "clip_obs": float(vec_normalize.clip_obs),
             "epsilon": float(vec_normalize.epsilon)}
    (directory / "obs_normalization.json").write_text(json.dumps(stats, indent=2) + "\n")


# --- logs and plots ----------------------------------------------------------------------
def read_monitor_logs(directory) -> dict:
    """Episodes of the Monitor CSVs ``train_*.monitor.csv`` in ``directory``, in time order.

    Returns
    -------
    dict
        ``reward`` (episode return), ``length`` (steps), ``time`` (s since the
        start), ``timesteps`` (cumulative env steps at the episode's end), each an
        ndarray of shape (episodes,).
    """
    rows = []
    files = sorted(Path(directory).glob("train_*.monitor.csv"))
    if not files:
        raise ValueError(f"no train_*.monitor.csv in {directory}")
    for path in files:
        with path.open() as fh:
            first = fh.readline()
            if not first.startswith("#"):
                raise ValueError(f"{path} is not a Monitor log (no JSON header line)")
            for row in csv.DictReader(fh):
                rows.append((float(row["t"]), float(row["r"]), int(row["l"])))
    rows.sort()
    t = np.array([r[0] for r in rows])
    r = np.array([r[1] for r in rows])
    lengths = np.array([r[2] for r in rows], int)
    return {"reward": r, "length": lengths, "time": t, "timesteps": np.cumsum(lengths)}


def plot_learning_curve(run_dir, path, title: str = "learning curve", selected=None):
    """Episode return vs env steps from the Monitor logs, with the benchmark evaluations.

    Parameters
    ----------
    run_dir : str or Path
        A directory written by :func:`train` (``monitor/``, ``benchmark_evals.csv``).
    path : str or Path
        PNG to write.
    title : str
        Figure title.
    selected : int, optional
        Timesteps of the snapshot kept as the policy: drawn as a vertical line.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    logs = read_monitor_logs(run_dir / "monitor")
    fig, ax = plt.subplots(figsize=(7, 4))
    steps = logs["timesteps"]
    per_step = logs["reward"] / np.maximum(logs["length"], 1)
    ax.plot(steps, per_step, ".", ms=2, alpha=0.3, color="C0",
            label="episode (mean reward per step)")
    window = max(1, min(50, len(per_step) // 10))
    if len(per_step) >= window:
        smooth = np.convolve(per_step, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1:], smooth, color="C0", label=f"running mean of {window}")
    if selected is not None:
        ax.axvline(int(selected), color="k", ls="--", lw=1,
                   label=f"kept snapshot ({selected} steps)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training reward per step")
    ax.grid(alpha=0.3)
    bench = run_dir / "benchmark_evals.csv"
    if bench.is_file():
        with bench.open() as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            ax2 = ax.twinx()
            ax2.step([int(r["timesteps"]) for r in rows], [int(r["success"]) for r in rows],
                     where="post", color="C3", label="nominal benchmark success")
            ax2.set_ylim(-0.05, 1.05)
            ax2.set_yticks([0, 1], ["fail", "success"])
            ax2.legend(loc="lower right", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
