"""Training of the RL baseline: :func:`train` writes a policy, its logs and its learning curve.

Training uses :func:`controllers.rl.training_env.make_training_env` (the
environment with the RL-friendly reward and control period), VecNormalize,
SB3's ``EvalCallback`` on a separately seeded environment, and the callbacks of
:mod:`controllers.rl.callbacks` (a wall-clock budget and a periodic check on the
benchmark's nominal swing-up). The run directory is a policy directory
(:mod:`controllers.rl.policy`) with the logs beside it.

Stable-Baselines3 and the callbacks are imported inside :func:`train`, after
:func:`controllers.rl.config.require_rl`, so that ``from controllers.rl import
train`` works without the ``rl`` extra and calling it says how to install it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

from dip_env.model import pendulum_record

from .config import (ALGORITHMS, NON_SB3_KEYS, algorithm_class, complete_env_settings,
                     load_hyperparams, require_rl)
from .logs import plot_learning_curve
from .policy import save_policy
from .training_env import make_training_env

__all__ = ["train"]


def _force_limit(env) -> float:
    """Force of the action +1 (N) of an unwrapped training env (nominal or rig family)."""
    limit = getattr(env, "force_limit", None)
    return float(limit if limit is not None else env.params.force_limit)


def train(algo: str = "sac", *, steps: int | None = None, seed: int = 0, out="runs/sac",
          tensorboard: bool = False, max_seconds: float | None = None, hyperparams=None,
          pendulum=None, scenario=None, progress_bar: bool = True,
          benchmark_eval: bool = True, verbose: int = 0) -> dict:
    """Train a policy and write it, its logs and its learning curve to ``out``.

    Parameters
    ----------
    algo : {"sac", "tqc", "ppo"}
    steps : int, optional
        Environment steps (all copies together); default the YAML's ``n_timesteps``.
    seed : int
        Seeds SB3 (torch, numpy), the training envs (seed + i) and the EvalCallback
        env (seed + 10000). With a scenario, env seed s runs the trials of
        benchmark run seed 10^6 + s (:func:`controllers.rl.training_env.training_run_seed`),
        disjoint from the evaluation (0) and tuning (1000) run seeds.
    out : str or Path
        Output directory: ``model.zip`` (last), ``best_benchmark/`` (best policy on
        the benchmark check, checked every ``eval.eval_freq`` steps: by default
        the nominal swing-up, trial 0 of run seed 0; ``eval.benchmark_scenario``,
        ``eval.benchmark_seed`` and ``eval.benchmark_trials`` choose others),
        ``eval/best_model.zip`` (EvalCallback's best mean training reward),
        ``monitor/``, ``benchmark_evals.csv``, ``learning_curve.png``, ``rl_config.json``.
    tensorboard : bool
        Also log to ``out/tensorboard`` (needs the ``tensorboard`` package).
    max_seconds : float, optional
        Wall-clock budget (s): training stops after it, keeping everything saved.
    hyperparams : dict, str or Path, optional
        A hyperparameter dictionary (layout of the YAML) or a YAML file; default
        the shipped ``controllers/rl/hyperparams/<algo>.yml``.
    pendulum : None, str, os.PathLike, dict or PendulumParams
        The pendulum to train on (a shipped name such as ``"tip"``, a YAML/JSON
        parameter file, a mapping of its fields, or the parameters); it replaces
        the hyperparameters' ``env.pendulum``. None keeps theirs (``dip`` in the
        shipped files). The benchmark check runs the nominal scenario on it, and
        ``rl_config.json`` records it by name and every field.
    scenario : None, str, os.PathLike or dict
        A robustness scenario (family) to train on with domain randomisation
        (:class:`controllers.rl.training_env.RigFamilyTrainingEnv`); it replaces
        the hyperparameters' ``env.scenario``. None keeps theirs (none in
        ``sac.yml``, ``lab`` in ``sac_lab.yml``). ``rl_config.json`` records the
        validated scenario with its ranges.
    progress_bar : bool
        SB3's progress bar (tqdm + rich).
    benchmark_eval : bool
        Run the benchmark evaluation callback.
    verbose : int
        SB3's verbosity (0 quiet, 1 training statistics).

    Returns
    -------
    dict
        The run's ``rl_config.json`` content (settings, timesteps, wall time, steps/s).

    Raises
    ------
    ImportError
        Without the ``rl`` extra.
    ValueError
        For an unknown algorithm or env setting, a missing hyperparameter file,
        a pendulum that cannot be resolved, non-positive ``steps`` or
        ``max_seconds``.
    """
    torch, sb3 = require_rl()
    from stable_baselines3.common.callbacks import CallbackList, EvalCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from .callbacks import BenchmarkEval, SaveNormalization, WallClockStop

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {ALGORITHMS}")
    if isinstance(hyperparams, dict):
        hp = load_hyperparams(algo)
        hp.update({k: v for k, v in hyperparams.items() if k != "env"})
        hp["env"] = complete_env_settings({**hp["env"], **(hyperparams.get("env") or {})})
    else:
        hp = load_hyperparams(algo, hyperparams)
    if pendulum is not None:
        # Resolved here so that a bad name is reported as the argument, not as an env setting.
        hp["env"] = complete_env_settings({**hp["env"], "pendulum": pendulum_record(pendulum)})
    if scenario is not None:
        hp["env"] = complete_env_settings({**hp["env"], "scenario": scenario})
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

    kwargs = {k: v for k, v in hp.items() if k not in NON_SB3_KEYS}
    policy = kwargs.pop("policy", "MlpPolicy")
    if tensorboard:
        kwargs["tensorboard_log"] = str(out / "tensorboard")
    model = algorithm_class(algo)(policy, venv, seed=seed, verbose=verbose, device="cpu",
                                  **kwargs)

    eval_cfg = hp.get("eval") or {}
    eval_freq = int(eval_cfg.get("eval_freq", 10_000))
    callbacks = [EvalCallback(eval_venv, n_eval_episodes=int(eval_cfg.get("n_eval_episodes", 5)),
                              eval_freq=max(1, eval_freq // n_envs),
                              callback_on_new_best=SaveNormalization(out / "eval", vec_normalize),
                              best_model_save_path=str(out / "eval"), log_path=str(out / "eval"),
                              deterministic=True, verbose=0)]
    bench = None
    if benchmark_eval:
        bench = BenchmarkEval(out, eval_freq, n_envs, env_settings["control_period"],
                              vec_normalize, pendulum=env_settings["pendulum"],
                              scenario=eval_cfg.get("benchmark_scenario", "nominal"),
                              seed=int(eval_cfg.get("benchmark_seed", 0)),
                              trials=int(eval_cfg.get("benchmark_trials", 1)),
                              observation=env_settings["observation"])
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
        save_policy(out / "interrupted", model, vec_normalize)
        raise
    wall = time.perf_counter() - start
    if bench is not None and (not bench.rows or bench.rows[-1]["timesteps"] != model.num_timesteps):
        bench.evaluate_now()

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
        "force_limit": _force_limit(venv.get_attr("unwrapped")[0]),
        "hyperparams": {k: v for k, v in hp.items() if k != "env"},
        "command": " ".join([os.path.basename(sys.argv[0])] + sys.argv[1:]),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": sb3.__version__},
    }
    save_policy(out, model, vec_normalize, config)
    successes = sorted((out / "benchmark_successes").glob("*")) \
        if (out / "benchmark_successes").is_dir() else []
    if (out / "eval" / "best_model.zip").is_file():
        os.replace(out / "eval" / "best_model.zip", out / "eval" / "model.zip")
    for sub in ["best_benchmark", "eval", *(str(p.relative_to(out)) for p in successes)]:
        if (out / sub / "model.zip").is_file():
            (out / sub / "rl_config.json").write_text(json.dumps(config, indent=2) + "\n")
    try:
        plot_learning_curve(out, out / "learning_curve.png",
                            title=f"{algo.upper()} on DIPSwingUp-v0, pendulum "
                                  f"'{env_settings['pendulum']['name']}'"
                                  + (f", rigs of '{env_settings['scenario']['name']}'"
                                     if env_settings["scenario"] is not None else ""))
    except Exception as exc:  # a failed plot must not lose a finished run
        print(f"learning curve not drawn: {exc}", file=sys.stderr)
    venv.close()
    eval_venv.close()
    return config
