"""The trainers of ``train-rl --algo``: the SBX (JAX) ones beside Stable-Baselines3.

The hyperparameter files, ``--n-envs`` and the messages without the extra are tested
without JAX; the tests that train or load an SBX model skip without ``sbx``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from controllers import rl
from controllers.rl.config import (HYPERPARAMS_DIR, NON_SB3_KEYS, SB3_ALGORITHMS,
                                   SBX_ALGORITHMS, algorithm_class, hyperparams_file)
from controllers.rl.training import resolve_hyperparams
from dip_swingup.cli import main
from dip_swingup.cli.rl import ALGOS


def _require_sbx():
    for module in ("torch", "stable_baselines3", "sb3_contrib", "jax", "sbx"):
        pytest.importorskip(module)


def _tiny(algo: str) -> dict:
    """A few hundred steps on small networks: enough to update every parameter, not to learn."""
    arch = {"pi": [16, 16], "qf": [32, 32]} if algo == "sbx-crossq" else [16, 16]
    hp = {"learning_starts": 100, "buffer_size": 1000, "batch_size": 32,
          "policy_kwargs": {**rl.load_hyperparams(algo).get("policy_kwargs", {}),
                            "net_arch": arch},
          "eval": {"eval_freq": 10**6, "n_eval_episodes": 1},
          "env": {"episode_seconds": 1.0, "upright_start_prob": 0.5}}
    if algo == "sbx-droq":
        hp.update(gradient_steps=4, policy_delay=4)
    return hp


def _parameters(model) -> list[np.ndarray]:
    """Every array of an SBX model's training states: weights, optimiser moments, norm stats."""
    import jax

    states = [value for name, value in sorted(vars(model.policy).items())
              if name.endswith("_state")]
    states.append(model.ent_coef_state)
    return [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(states)]


def test_the_command_line_offers_every_algorithm():
    assert ALGOS == rl.ALGORITHMS == SB3_ALGORITHMS + SBX_ALGORITHMS


@pytest.mark.parametrize("algo", SBX_ALGORITHMS)
def test_shipped_sbx_files_name_their_algorithm_for_both_envs(algo):
    nominal = rl.load_hyperparams(algo)
    lab = rl.load_hyperparams(None, hyperparams_file(algo).stem + "_lab")
    assert nominal["algo"] == lab["algo"] == algo
    assert nominal["env"]["scenario"] is None and nominal["env"]["observation"] == "env"
    assert lab["env"]["scenario"]["name"] == "lab" and lab["env"]["observation"] == "encoders"
    # The lab file keeps sac_lab.yml's environment and checks, so only the trainer differs.
    sac_lab = rl.load_hyperparams("sac", "sac_lab")
    assert lab["env"] == sac_lab["env"] and lab["eval"] == sac_lab["eval"]
    assert nominal["gradient_steps"] == lab["gradient_steps"]


def test_a_file_for_one_algorithm_is_refused_for_another_and_chooses_by_default():
    assert rl.load_hyperparams(None, "sbx_crossq_lab")["algo"] == "sbx-crossq"
    assert rl.load_hyperparams(None, "sac_lab")["algo"] == "sac"
    assert rl.load_hyperparams("tqc", "sac_lab")["algo"] == "tqc"
    with pytest.raises(ValueError, match="sbx_crossq_lab.yml are for sbx-crossq, not sac"):
        rl.load_hyperparams("sac", "sbx_crossq_lab")
    with pytest.raises(ValueError, match="unknown algorithm 'crossq'"):
        rl.load_hyperparams("crossq")


def test_n_envs_keeps_the_gradient_steps_per_env_step(tmp_path):
    assert resolve_hyperparams("sbx-droq", n_envs=2)["gradient_steps"] == 40
    two = resolve_hyperparams("sbx-crossq", "sbx_crossq_lab", n_envs=2)
    assert (two["n_envs"], two["gradient_steps"], two["policy_delay"]) == (2, 2, 3)
    assert resolve_hyperparams("sac", n_envs=1)["gradient_steps"] == 1
    # PPO's steps per update are n_steps x n_envs; it has no gradient steps per env step.
    assert "gradient_steps" not in resolve_hyperparams("ppo", n_envs=2)
    with pytest.raises(ValueError, match="not a whole number"):
        resolve_hyperparams("sac", {"n_envs": 2, "gradient_steps": 1}, n_envs=3)
    with pytest.raises(ValueError, match="positive integer"):
        resolve_hyperparams("sac", n_envs=0)
    with pytest.raises(ValueError, match="vec_env must be one of"):
        resolve_hyperparams("sac", {"vec_env": "threads"})


@pytest.mark.parametrize("algo", SBX_ALGORITHMS)
def test_shipped_sbx_files_build_their_model(algo):
    _require_sbx()
    import sbx

    expected = {"sbx-sac": sbx.SAC, "sbx-droq": sbx.SAC, "sbx-tqc": sbx.TQC,
                "sbx-crossq": sbx.CrossQ}[algo]
    assert algorithm_class(algo) is expected
    for stem in (hyperparams_file(algo).stem, hyperparams_file(algo).stem + "_lab"):
        hp = rl.load_hyperparams(algo, HYPERPARAMS_DIR / f"{stem}.yml")
        env = rl.make_training_env(hp["env"], seed=0)
        kwargs = {k: v for k, v in hp.items() if k not in NON_SB3_KEYS and k != "policy"}
        model = expected(hp["policy"], env, device="cpu", **kwargs)
        assert model.gradient_steps == hp["gradient_steps"]


@pytest.mark.parametrize("algo", SBX_ALGORITHMS)
def test_the_same_seed_gives_the_same_sbx_policy(algo, tmp_path):
    """Two runs with one seed agree in every parameter bit for bit; another seed does not."""
    _require_sbx()
    models = []
    for run, seed in (("a", 5), ("b", 5), ("c", 6)):
        rl.train(algo, steps=300, seed=seed, out=tmp_path / run, hyperparams=_tiny(algo),
                 progress_bar=False, benchmark_eval=False)
        models.append(algorithm_class(algo).load(tmp_path / run / "model.zip", device="cpu"))
    first, same, other = (_parameters(m) for m in models)
    assert len(first) == len(same) > 0
    assert all(np.array_equal(x, y) for x, y in zip(first, same))
    assert not all(np.array_equal(x, y) for x, y in zip(first, other))
    assert models[0].num_timesteps == 300


def test_train_rl_writes_an_sbx_policy_that_eval_rl_runs(tmp_path, capsys):
    """The file's algo chooses the trainer; the saved policy loads through SBX and acts
    through the same controller as the model that was trained."""
    _require_sbx()
    import yaml

    algo = "sbx-crossq"
    file = tmp_path / "tiny.yml"
    file.write_text(yaml.safe_dump({"algo": algo, "normalize": {"norm_obs": True},
                                    **_tiny(algo)}))
    out = tmp_path / "run"
    assert main(["train-rl", "--hyperparams", str(file), "--steps", "300", "--seed", "2",
                 "--out", str(out), "--no-progress-bar"]) == 0
    assert f"{algo} on pendulum 'dip': 300 steps" in capsys.readouterr().out
    config = json.loads((out / "rl_config.json").read_text())
    assert config["algo"] == algo and {"jax", "sbx"} <= set(config["versions"])
    assert (out / "obs_normalization.json").is_file()

    controller = rl.load_policy_controller(out)
    model = algorithm_class(algo).load(out / "model.zip", device="cpu")
    observations = np.random.default_rng(0).normal(size=(5, 8))
    for obs in observations:
        controller.reset()
        expected, _ = model.predict(controller.normalize(obs).astype(np.float32),
                                    deterministic=True)
        assert controller.act(0.0, obs) == pytest.approx(float(expected[0]) * 80.0, abs=1e-6)

    summary_file = tmp_path / "eval.json"
    assert main(["eval-rl", "--model", str(out), "--episodes", "2",
                 "--json", str(summary_file)]) == 0
    summary = json.loads(summary_file.read_text())
    assert summary["trials"] == 2 and summary["pendulum"] == "dip"


def test_a_policy_of_an_unknown_algorithm_is_refused_in_one_line(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("torch")
    pytest.importorskip("sb3_contrib")
    (tmp_path / "model.zip").write_bytes(b"")
    (tmp_path / "rl_config.json").write_text(json.dumps(
        {"algo": "redq", "env": {"control_period": 0.02}}))
    with pytest.raises(ValueError, match=r"algo 'redq' is not one this version loads"):
        rl.load_policy_controller(tmp_path)


def test_without_jax_the_sbx_trainers_say_how_to_install(tmp_path):
    """With torch and SB3 present but JAX or SBX not, SB3's trainers work and the SBX ones
    (training and loading a policy) raise the install hint."""
    for module in ("torch", "stable_baselines3", "sb3_contrib"):
        pytest.importorskip(module)
    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "model.zip").write_bytes(b"")
    (policy / "rl_config.json").write_text(json.dumps(
        {"algo": "sbx-sac", "env": {"control_period": 0.02}}))
    code = f"""
import sys
sys.modules["sbx"] = None
sys.modules["jax"] = None
from controllers import rl
from controllers.rl.config import algorithm_class
assert algorithm_class("sac").__name__ == "SAC"
calls = {{"class": lambda: algorithm_class("sbx-crossq"),
          "train": lambda: rl.train("sbx-sac", steps=1, out={str(tmp_path / 'run')!r}),
          "load": lambda: rl.load_policy_controller({str(policy)!r})}}
for name, call in calls.items():
    try:
        call()
    except ImportError as exc:
        assert rl.INSTALL_HINT in str(exc) and "sbx-rl" in str(exc), (name, exc)
    else:
        raise AssertionError(name + " ran without JAX")
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ok"]


def test_rl_seeds_chooses_evaluates_and_aggregates_every_seed(tmp_path):
    """benchmarks/rl_seeds.py: one chosen snapshot per seed, the same evaluation trials for
    each, the mean and std of their success rates, the median seed, one figure of all."""
    _require_sbx()
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "rl_seeds.py"
    spec = importlib.util.spec_from_file_location("rl_seeds", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    runs = []
    for seed in (3, 4):
        runs.append(tmp_path / f"seed{seed}")
        rl.train("sbx-sac", steps=300, seed=seed, out=runs[-1], hyperparams=_tiny("sbx-sac"),
                 progress_bar=False)
    out, figure = tmp_path / "seeds.json", tmp_path / "seeds.png"
    assert script.main([*map(str, runs), "--select-scenario", "nominal", "--select-trials", "2",
                        "--top", "1", "--evaluate", "nominal:2,realistic:1", "--json", str(out),
                        "--figure", str(figure)]) == 0
    result = json.loads(out.read_text())
    assert [s["seed"] for s in result["seeds"]] == [3, 4]
    for s in result["seeds"]:
        assert s["evaluation"]["nominal"]["trials"] == 2
        assert s["selection"][0]["policy"] == s["chosen"]
        assert isinstance(s["chosen_timesteps"], int) and 0 < s["chosen_timesteps"] <= 300
    rates = [s["evaluation"]["nominal"]["success_rate"] for s in result["seeds"]]
    row = result["summary"]["nominal"]
    assert row["success_rate_mean"] == pytest.approx(np.mean(rates))
    assert row["success_rate_std"] == pytest.approx(np.std(rates, ddof=1))
    assert result["median_seed"] in (3, 4)
    assert figure.stat().st_size > 0
    with pytest.raises(SystemExit):
        script.main([str(tmp_path), "--evaluate", "nominal:2"])  # not a run directory
    with pytest.raises(SystemExit):
        script.main([*map(str, runs), "--evaluate", "nominal"])  # no trial count


def test_snapshot_timesteps_reads_the_step_each_kept_policy_was_saved_at(tmp_path):
    from controllers.rl.evaluation import snapshot_timesteps

    (tmp_path / "benchmark_evals.csv").write_text(
        "timesteps,success,trials,final_angle_error\n10,0,20,2.0\n20,3,20,0.5\n"
        "30,3,20,0.4\n40,3,20,0.4\n50,1,20,0.1\n")
    (tmp_path / "eval").mkdir()
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=np.array([10, 20, 30]),
             results=np.array([[1.0, 2.0], [5.0, 5.0], [4.0, 6.0]]))
    (tmp_path / "rl_config.json").write_text(json.dumps({"timesteps": 55}))
    assert snapshot_timesteps(tmp_path, "00000040") == 40
    assert snapshot_timesteps(tmp_path, "best_benchmark") == 30  # first of the best
    assert snapshot_timesteps(tmp_path, "eval") == 20            # first of the highest mean
    assert snapshot_timesteps(tmp_path, "last") == 55
    with pytest.raises(ValueError, match="unknown snapshot label"):
        snapshot_timesteps(tmp_path, "median")
