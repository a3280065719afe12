"""The Stable-Baselines3 baseline: training end to end, policy controller, committed policy.

The policy controller, the training wrapper and the hyperparameter files are plain
NumPy/Gymnasium and are tested without the ``rl`` extra; the tests that train, load
or build an SB3 model skip without it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import dip_env  # noqa: F401
from controllers import rl
from controllers.rl.config import NON_SB3_KEYS, algorithm_class
from dip_env.model import PendulumParams, load_pendulum, pendulum_record, save_pendulum
from dip_env.bench import load_scenario, validate_scenario, with_pendulum

_RL_EXTRA = ("torch", "stable_baselines3", "sb3_contrib")


def _require_rl_extra():
    for module in _RL_EXTRA:
        pytest.importorskip(module)


#: A few thousand steps of SAC: random actions first, then gradient steps.
_SHORT = {"learning_starts": 1000, "buffer_size": 5000, "batch_size": 64,
          "policy_kwargs": {"net_arch": [32, 32]},
          "eval": {"eval_freq": 1000, "n_eval_episodes": 1},
          "env": {"episode_seconds": 2.0, "upright_start_prob": 0.5}}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    _require_rl_extra()
    out = tmp_path_factory.mktemp("sac_short")
    config = rl.train("sac", steps=2000, seed=3, out=out, hyperparams=_SHORT, progress_bar=False)
    return out, config


#: A few hundred steps of SAC on the triple pendulum: enough to write every file, not to learn.
_TINY = {"learning_starts": 100, "buffer_size": 1000, "batch_size": 32,
         "policy_kwargs": {"net_arch": [16, 16]},
         "eval": {"eval_freq": 300, "n_eval_episodes": 1},
         "env": {"episode_seconds": 1.0}}


@pytest.fixture(scope="module")
def tip_run(tmp_path_factory):
    """A run on the shipped triple pendulum given as a relative file path, deleted afterwards
    (the saved configuration must not depend on it)."""
    _require_rl_extra()
    root = tmp_path_factory.mktemp("sac_tip")
    save_pendulum(load_pendulum("tip"), root / "tip3.yaml")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(root)
        config = rl.train("sac", steps=300, seed=0, out=root / "run", hyperparams=_TINY,
                          pendulum="tip3.yaml", progress_bar=False)
    (root / "tip3.yaml").unlink()
    return root / "run", config


def test_short_training_run_saves_and_loads(short_run):
    out, config = short_run
    assert config["timesteps"] == 2000
    for name in ("model.zip", "obs_normalization.json", "vecnormalize.pkl", "rl_config.json",
                 "learning_curve.png", "benchmark_evals.csv", "best_benchmark/model.zip",
                 "eval/model.zip", "eval/obs_normalization.json"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "rl_config.json").read_text())
    assert saved["algo"] == "sac" and saved["seed"] == 3 and saved["env"]["control_period"] == 0.02
    assert saved["env"]["pendulum"] == pendulum_record("dip")
    logs = rl.read_monitor_logs(out / "monitor")
    assert logs["timesteps"][-1] <= 2000 and len(logs["reward"]) >= 1
    controller = rl.load_policy_controller(out)
    obs, _ = gym.make("DIPSwingUp-v0").reset(seed=0)
    force = controller.act(0.0, obs)
    assert math.isfinite(force) and abs(force) <= 80.0
    summary = rl.evaluate(out, episodes=2)
    assert summary["trials"] == 2 and 0.0 <= summary["success_rate"] <= 1.0
    assert summary["ci_low"] <= summary["success_rate"] <= summary["ci_high"]
    assert summary["J_mean"] > 0 and 0 < summary["max_force_mean"] <= 80.0


def test_saved_policy_acts_like_the_trained_model(short_run):
    """The controller built from the saved files reproduces the model's own deterministic action."""
    out, _ = short_run
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model = SAC.load(out / "model.zip", device="cpu")
    stats = VecNormalize.load(str(out / "vecnormalize.pkl"),
                              DummyVecEnv([lambda: rl.make_training_env()]))
    controller = rl.load_policy_controller(out)
    env = gym.make("DIPSwingUp-v0", control_period=0.02)
    obs, _ = env.reset(seed=5)
    for _ in range(20):
        expected, _ = model.predict(stats.normalize_obs(obs.astype(np.float32)), deterministic=True)
        controller.reset()
        assert controller.act(0.0, obs) == pytest.approx(80.0 * float(expected[0]),
                                                         rel=1e-6, abs=1e-4)
        obs, *_ = env.step(env.action_space.sample())


def test_training_is_deterministic(short_run, tmp_path):
    out, _ = short_run
    rl.train("sac", steps=2000, seed=3, out=tmp_path, hyperparams=_SHORT, progress_bar=False,
             benchmark_eval=False)
    a = rl.load_policy_controller(out)
    b = rl.load_policy_controller(tmp_path)
    obs, _ = gym.make("DIPSwingUp-v0").reset(seed=1)
    assert a.act(0.0, obs) == b.act(0.0, obs)
    np.testing.assert_array_equal(rl.read_monitor_logs(out / "monitor")["reward"],
                                  rl.read_monitor_logs(tmp_path / "monitor")["reward"])


def test_a_policy_trained_on_another_pendulum_records_it_and_runs_only_on_it(tip_run):
    out, config = tip_run
    tip = load_pendulum("tip")
    saved = json.loads((out / "rl_config.json").read_text())
    assert config["env"]["pendulum"] == saved["env"]["pendulum"] == {"name": "tip3",
                                                                     **tip.to_dict()}
    assert saved["force_limit"] == tip.force_limit != 80.0
    assert len(json.loads((out / "obs_normalization.json").read_text())["mean"]) == 3 * 3 + 2
    # A failed benchmark check only prints: its row shows it ran on the triple pendulum.
    rows = (out / "benchmark_evals.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("300,")
    controller = rl.load_policy_controller(out)
    assert controller.pendulum == tip and controller.pendulum_name == "tip3"
    assert controller.force_limit == tip.force_limit
    summary = rl.evaluate(out, episodes=1, scenario=with_pendulum(load_scenario("nominal"), "tip"))
    assert summary["pendulum"] == "tip" and summary["trials"] == 1
    assert 0.0 < summary["max_force_mean"] <= tip.force_limit
    with pytest.raises(ValueError, match=r"trained on pendulum 'tip3' \(3 links\); scenario "
                                         r"'nominal' has pendulum 'dip' \(2 links\)"):
        rl.evaluate(out, episodes=1, scenario="nominal")


def test_eval_rl_runs_a_policy_on_its_own_pendulum_unless_told(tip_run, tmp_path, capsys):
    from dip_swingup.cli import main

    out, _ = tip_run
    summary_file = tmp_path / "eval.json"
    assert main(["eval-rl", "--model", str(out), "--episodes", "1", "--scenario", "realistic",
                 "--json", str(summary_file)]) == 0
    summary = json.loads(summary_file.read_text())
    # realistic is written for the DIP: the policy's triple meets it scaled to its size.
    assert summary["pendulum"] == "tip3" and summary["scenario"] == "realistic-scaled"
    assert "on 'realistic-scaled' with pendulum 'tip3'" in capsys.readouterr().out
    assert main(["eval-rl", "--model", str(out), "--episodes", "1", "--pendulum", "dip"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dip-swingup eval-rl: the policy was trained on pendulum 'tip3'")
    assert err.count("\n") == 1


def test_a_controller_refuses_a_scenario_on_another_pendulum():
    nominal = load_scenario("nominal")
    controller = rl.PolicyController(lambda o: np.zeros(1), pendulum="dip")
    assert controller.pendulum == PendulumParams() and controller.pendulum_name == "dip"
    controller.check_scenario(nominal)
    # Parameter errors perturb the scenario's pendulum; they do not make it another one.
    controller.check_scenario(validate_scenario({**nominal, "param_scales": {"m1": 1.2},
                                                 "param_spread": 0.1}))
    on_tip = with_pendulum(nominal, "tip")
    message = (r"trained on pendulum 'dip' \(2 links\); scenario 'nominal' has pendulum 'tip' "
               r"\(3 links\): a policy runs only on the pendulum it was trained on")
    with pytest.raises(ValueError, match=message):
        controller.check_scenario(on_tip)
    with pytest.raises(ValueError, match=message):
        rl.evaluate(controller, episodes=1, scenario=on_tip)
    heavier = with_pendulum(nominal, {**pendulum_record("dip"), "cart_mass": 1.0})
    with pytest.raises(ValueError, match="has pendulum 'dip' with other parameters"):
        controller.check_scenario(heavier)
    # Without a known pendulum there is nothing to check against.
    rl.PolicyController(lambda o: np.zeros(1)).check_scenario(on_tip)


def test_the_training_env_is_of_the_chosen_pendulum():
    _require_rl_extra()
    tip = load_pendulum("tip")
    env = rl.make_training_env({"pendulum": "tip"}, seed=0)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.params == tip and obs.shape == (3 * 3 + 2,)
    # The action +1 is the pendulum's own force limit, not the DIP's 80 N.
    *_, info = env.step(np.array([1.0], np.float32))
    assert info["applied_force"] == pytest.approx(tip.force_limit)


def test_controller_holds_the_action_over_the_training_period():
    calls = []

    def predict(obs):
        calls.append(obs.copy())
        return np.array([len(calls) / 10.0])

    controller = rl.PolicyController(predict, control_period=0.02, force_limit=80.0)
    forces = [controller.act(k * 0.005, np.zeros(8)) for k in range(12)]
    assert len(calls) == 3  # at t = 0, 0.02, 0.04
    assert forces == [8.0] * 4 + [16.0] * 4 + [24.0] * 4
    controller.reset()
    assert controller.act(0.0, np.zeros(8)) == pytest.approx(32.0)


def test_controller_normalises_and_clips_like_vecnormalize():
    seen = []
    controller = rl.PolicyController(lambda o: seen.append(o) or np.array([2.0]),
                                     obs_mean=np.ones(8), obs_var=np.full(8, 4.0), clip_obs=3.0,
                                     epsilon=0.0, control_period=0.02, force_limit=80.0)
    assert controller.act(0.0, np.array([3.0, 1, 1, 1, 1, 1, 1, 101.0])) == 80.0  # action clipped
    np.testing.assert_allclose(seen[0], [1.0, 0, 0, 0, 0, 0, 0, 3.0])


def test_controller_rejects_bad_arguments():
    with pytest.raises(TypeError, match="predict"):
        rl.PolicyController(None)
    with pytest.raises(ValueError, match="control_period"):
        rl.PolicyController(lambda o: 0.0, control_period=0.0)


def test_balance_bonus_only_near_upright_at_rest():
    env = rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), reward="balance")
    env.reset(seed=0, options={"state": [0, np.pi, np.pi, 0, 0, 0]})
    _, reward, *_, info = env.step(np.array([0.0], np.float32))
    assert info["reward_terms"]["balance"] == pytest.approx(1.0, abs=1e-3)
    terms = info["reward_terms"]
    assert reward == pytest.approx(1.0 + terms["upright"] * terms["centered"]
                                   * terms["small_control"] * terms["small_velocity"])
    env.reset(seed=0, options={"state": [0, np.pi + 0.3, np.pi, 0, 0, 0]})
    *_, info = env.step(np.array([0.0], np.float32))
    assert info["reward_terms"]["balance"] == pytest.approx(0.1, abs=0.02)  # at the angle margin
    env.reset(seed=0, options={"state": [0, np.pi, np.pi, 0, 4.0, 0]})
    *_, info = env.step(np.array([0.0], np.float32))
    assert info["reward_terms"]["balance"] < 1e-3  # spinning through the top earns nothing
    env.reset(seed=0)
    *_, info = env.step(np.array([0.0], np.float32))
    assert info["reward_terms"]["balance"] < 1e-12


def test_upright_starts_follow_the_probability_and_the_seed():
    env = rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), upright_start_prob=0.5)
    starts = []
    for seed in range(40):
        _, info = env.reset(seed=seed)
        starts.append(info["state"][1] > 2.0)
    assert 8 <= sum(starts) <= 32
    _, first = env.reset(seed=7)
    _, again = env.reset(seed=7)
    np.testing.assert_array_equal(first["state"], again["state"])


def test_catch_starts_lie_in_their_box_and_leave_the_upright_starts_as_they_were():
    def starts(**kwargs):
        env = rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), **kwargs)
        return np.array([env.reset(seed=seed)[1]["state"] for seed in range(60)])

    upright_only = starts(upright_start_prob=0.3)
    with_catch = starts(upright_start_prob=0.3, catch_start_prob=0.4, catch_start_angle=0.8,
                        catch_start_rate=4.0)
    hanging = np.abs(with_catch[:, 1:3]).max(axis=1) < 0.1
    upright = np.all(np.abs(upright_only[:, 1:3] - np.pi) <= 0.3, axis=1)
    # One draw picks the kind: an episode the upright starts put upright stays as it was.
    np.testing.assert_array_equal(with_catch[upright], upright_only[upright])
    catch = ~hanging & ~upright
    assert 10 <= catch.sum() <= 38
    assert np.abs(with_catch[catch, 1:3] - np.pi).max() <= 0.8
    assert np.abs(with_catch[catch, 1:3] - np.pi).max() > 0.3   # wider than an upright start
    assert np.abs(with_catch[catch, 4:6]).max() <= 4.0
    assert np.abs(with_catch[catch, 4:6]).max() > 1.0
    np.testing.assert_array_equal(with_catch[catch, 3], 0.0)


def test_rig_family_catch_starts_follow_the_seed():
    env = rl.RigFamilyTrainingEnv(load_scenario("lab"), run_seed=5, upright_start_prob=0.25,
                                  catch_start_prob=0.5)
    first = [env.reset(seed=3)[1]["state"]] + [env.reset()[1]["state"] for _ in range(11)]
    second = [env.reset(seed=3)[1]["state"]] + [env.reset()[1]["state"] for _ in range(11)]
    np.testing.assert_array_equal(first, second)
    assert sum(abs(state[1]) > 2.0 for state in first) >= 4


def test_wrapper_and_hyperparams_reject_bad_settings(tmp_path):
    with pytest.raises(ValueError, match="reward"):
        rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), reward="height")
    with pytest.raises(ValueError, match="upright_start_prob"):
        rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), upright_start_prob=1.5)
    with pytest.raises(ValueError, match="upright_start_prob \\+ catch_start_prob"):
        rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), upright_start_prob=0.6,
                                  catch_start_prob=0.6)
    with pytest.raises(ValueError, match="catch_start_rate"):
        rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), catch_start_prob=0.2,
                                  catch_start_rate=-1.0)
    with pytest.raises(ValueError, match="unknown algorithm"):
        rl.load_hyperparams("ddpg")
    bad = tmp_path / "bad.yml"
    bad.write_text("env:\n  control_perod: 0.02\n")
    with pytest.raises(ValueError, match="control_perod"):
        rl.load_hyperparams("sac", bad)
    bad.write_text("env:\n  - 0.02\n")
    with pytest.raises(ValueError, match="env settings must be a mapping"):
        rl.load_hyperparams("sac", bad)
    bad.write_text("env:\n  pendulum: quad\n")
    with pytest.raises(ValueError, match="env setting 'pendulum': unknown pendulum 'quad'"):
        rl.load_hyperparams("sac", bad)
    with pytest.raises(ValueError, match="neither"):
        rl.load_policy_controller(tmp_path / "missing")


@pytest.mark.parametrize("algo", rl.ALGORITHMS)
def test_shipped_hyperparams_build_a_model(algo):
    hp = rl.load_hyperparams(algo)
    assert hp["env"]["control_period"] > 0 and hp["n_timesteps"] > 0
    assert hp["env"]["pendulum"] == pendulum_record("dip")
    _require_rl_extra()
    if algo in rl.SBX_ALGORITHMS:
        pytest.importorskip("sbx")
    model_cls = algorithm_class(algo)
    env = rl.make_training_env(hp["env"], seed=0)
    kwargs = {k: v for k, v in hp.items() if k not in NON_SB3_KEYS and k != "policy"}
    model_cls(hp["policy"], env, device="cpu", **kwargs)


def test_missing_rl_extra_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ImportError, match=r'pip install torch==2\.13\.0 && pip install "\.\[rl\]"'):
        rl.require_rl()


def test_without_the_rl_extra_only_the_sb3_parts_fail_and_they_say_how_to_install(tmp_path):
    """With torch, SB3 and sb3-contrib unimportable, the wrapper, the controller and the
    hyperparameters work, and what needs SB3 raises require_rl's message when called."""
    code = f"""
import sys
for module in {_RL_EXTRA!r}:
    sys.modules[module] = None
import gymnasium as gym
import numpy as np
from controllers import rl
from controllers.rl import *  # every re-exported name imports

env = rl.SwingUpTrainingWrapper(gym.make("DIPSwingUp-v0"), upright_start_prob=1.0)
obs, _ = env.reset(seed=0)
controller = rl.PolicyController(lambda o: np.array([0.5]), control_period=0.02)
_, reward, *_ = env.step(np.array([controller.act(0.0, obs)], np.float32))
assert 0.0 < reward <= 2.0 and rl.load_hyperparams("sac")["env"]["control_period"] == 0.02
calls = {{"train": lambda: rl.train("sac", steps=1, out={str(tmp_path)!r}),
          "load_policy_controller": rl.load_policy_controller,
          "make_training_env": rl.make_training_env,
          "evaluate": lambda: rl.evaluate(None, episodes=1)}}
for name, call in calls.items():
    try:
        call()
    except ImportError as exc:
        assert rl.INSTALL_HINT in str(exc), (name, exc)
    else:
        raise AssertionError(name + " ran without the rl extra")
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ok"]


def test_normalization_files_only_describe_what_was_normalised(tmp_path):
    """obs_normalization.json is what the controller applies: absent when VecNormalize
    left observations raw, else VecNormalize's own statistics."""
    _require_rl_extra()
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from controllers.rl.policy import save_normalization

    for norm_obs in (False, True):
        directory = tmp_path / f"norm_obs_{norm_obs}"
        directory.mkdir()
        venv = VecNormalize(DummyVecEnv([lambda: rl.make_training_env(seed=0)]), norm_obs=norm_obs)
        venv.reset()
        for _ in range(5):
            venv.step(np.array([[0.3]], np.float32))
        save_normalization(directory, venv)
        assert (directory / "vecnormalize.pkl").is_file()
        stats_file = directory / "obs_normalization.json"
        assert stats_file.is_file() == norm_obs
        if norm_obs:
            stats = json.loads(stats_file.read_text())
            np.testing.assert_array_equal(stats["mean"], venv.obs_rms.mean)
            np.testing.assert_array_equal(stats["var"], venv.obs_rms.var)
            assert stats["clip_obs"] == venv.clip_obs and stats["epsilon"] == venv.epsilon


def test_core_package_does_not_import_torch():
    code = ("import sys, gymnasium as gym, dip_env, dip_swingup.cli, dip_env.bench, "
            "dip_swingup.catalog, controllers.rl; gym.make('DIPSwingUp-v0').reset(seed=0); "
            "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.skipif(not (rl.DEFAULT_POLICY_DIR / "model.zip").is_file(),
                    reason="no committed policy")
def test_committed_policy_swings_up_and_holds():
    _require_rl_extra()
    documented = json.loads((rl.DEFAULT_POLICY_DIR / "evaluation_nominal.json").read_text())
    summary = rl.evaluate(None, episodes=5, seed=0, scenario="nominal")
    assert documented["success_rate"] >= 0.9
    assert summary["success_rate"] >= documented["success_rate"] - 0.2


@pytest.mark.skipif(not (rl.DEFAULT_POLICY_DIR / "model.zip").is_file(),
                    reason="no committed policy")
def test_committed_policy_is_of_the_dip_and_refused_on_another_pendulum():
    _require_rl_extra()
    from dip_swingup.catalog import make_controller

    # Written before pendulums could be chosen: no env.pendulum, which means the DIP.
    committed = json.loads((rl.DEFAULT_POLICY_DIR / "rl_config.json").read_text())
    assert "pendulum" not in committed["env"]
    controller = rl.load_policy_controller()
    assert controller.pendulum == PendulumParams() and controller.pendulum_name == "dip"
    on_tip = with_pendulum(load_scenario("nominal"), "tip")
    message = (r"trained on pendulum 'dip' \(2 links\); scenario 'nominal' has pendulum 'tip' "
               r"\(3 links\)")
    with pytest.raises(ValueError, match=message):
        rl.evaluate(None, episodes=1, scenario=on_tip)
    with pytest.raises(ValueError, match=message):
        make_controller("rl", on_tip)
