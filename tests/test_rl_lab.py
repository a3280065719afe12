"""Domain-randomised RL training over a scenario family, and its encoder-only observations.

The training environment draws its rigs as the benchmark draws trials, its episodes
are those trials step for step, and what the policy sees there is what the benchmark
controller builds from the benchmark's observations.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import dip_env  # noqa: F401
from controllers import rl
from controllers.rl.config import complete_env_settings
from controllers.rl.training_env import (TRAINING_SEED_BASE, RigFamilyTrainingEnv,
                                         training_run_seed)
from dip_env.bench import (load_scenario, run_trial, trial_scales, trial_scenario,
                           validate_scenario)

_RL_EXTRA = ("torch", "stable_baselines3", "sb3_contrib")


def _require_rl_extra():
    for module in _RL_EXTRA:
        pytest.importorskip(module)


@pytest.fixture(scope="module")
def lab():
    return load_scenario("lab")


def _rig(env: RigFamilyTrainingEnv) -> tuple:
    """What makes the current episode's rig: its parameters and its imperfections."""
    rig = env.unwrapped_rig
    return (rig.params, rig.cart_friction, tuple(rig.joint_friction), rig.action_delay,
            rig.force_lag, rig.action_noise, tuple(rig.obs_quantization), rig.push)


def _swinging(obs):
    """A fixed policy that pumps with the link-1 rate and keeps the cart near the middle."""
    return np.array([np.clip(0.3 * obs[6] - 0.5 * obs[0] - 0.1 * obs[5], -1.0, 1.0)])


def _rollout(env, decisions, policy=_swinging):
    obs, _ = env.reset()
    seen, states = [], []
    for _ in range(decisions):
        seen.append(obs.copy())
        obs, _, terminated, _, info = env.step(policy(obs))
        states.append(info["state"].copy())
        if terminated:
            break
    return np.array(seen), np.array(states)


def test_each_episode_is_a_new_rig_and_the_same_seed_gives_the_same_rigs(lab):
    a = RigFamilyTrainingEnv(lab, run_seed=0)
    b = RigFamilyTrainingEnv(lab, run_seed=0)
    c = RigFamilyTrainingEnv(lab, run_seed=0)
    rigs = {}
    for env, seed in ((a, 3), (b, 3), (c, 4)):
        env.reset(seed=seed)
        rigs[id(env)] = [_rig(env)]
        for _ in range(2):
            env.reset()
            rigs[id(env)].append(_rig(env))
    assert rigs[id(a)] == rigs[id(b)]
    assert len(set(map(repr, rigs[id(a)]))) == 3       # every episode another rig
    assert not set(map(repr, rigs[id(a)])) & set(map(repr, rigs[id(c)]))
    # The episodes are the trials of the training run seed, drawn by the benchmark's own code.
    assert a.run_seed == training_run_seed(3) == TRAINING_SEED_BASE + 3 and a.episode == 2
    drawn = trial_scenario(lab, a.run_seed, 2)
    assert a.unwrapped_rig.params == a.unwrapped_rig.nominal_params.scaled(
        **trial_scales(drawn, a.run_seed, 2))
    assert a.unwrapped_rig.cart_friction == drawn["cart_friction"]


def test_training_seeds_cannot_reach_the_evaluation_or_tuning_run_seeds():
    assert min(training_run_seed(0), training_run_seed(10_000)) > 1000 + 10_000
    for bad in (-1, TRAINING_SEED_BASE, 1.5, True):
        with pytest.raises(ValueError, match="training seed"):
            training_run_seed(bad)


def test_encoder_observations_carry_no_rate_sensor_information(lab):
    """The rate sensor's noise, or whether there is one, changes nothing the policy sees;
    with the env's own observation it does (so the comparison can tell)."""
    seen = {}
    for kind in ("encoders", "env"):
        for rates, noise in (("sensor", 0.0), ("sensor", 0.5), ("difference", 0.0)):
            sc = validate_scenario({**lab, "rate_measurement": rates,
                                    "velocity_noise": [noise, noise]})
            seen[kind, rates, noise] = _rollout(RigFamilyTrainingEnv(sc, run_seed=11,
                                                                     observation=kind), 40)[0]
    reference = seen["encoders", "sensor", 0.0]
    assert reference.shape[1] == 9
    for key in (("encoders", "sensor", 0.5), ("encoders", "difference", 0.0)):
        np.testing.assert_array_equal(seen[key], reference)
    assert not np.array_equal(seen["env", "sensor", 0.5], seen["env", "sensor", 0.0])


def test_the_benchmark_controller_sees_exactly_what_training_showed(lab):
    """Episode k of run seed s in training is trial k of run seed s in the benchmark: the
    same rig, noise, push and delay, the same observations at every decision, the same
    states after every decision period."""
    env = RigFamilyTrainingEnv(lab, run_seed=7, upright_start_prob=0.0)
    train_obs, train_states = _rollout(env, 120)  # 2.4 s: through the push window
    assert len(train_obs) == 120
    seen, record = [], []
    controller = rl.PolicyController(lambda o: seen.append(np.array(o)) or _swinging(o),
                                     control_period=0.02, force_limit=env.force_limit,
                                     pendulum="dip", observation="encoders")
    run_trial(controller, lab, 7, 0, record=record)
    np.testing.assert_array_equal(np.array(seen[:120]), train_obs)
    np.testing.assert_array_equal(np.array([record[4 * j + 3][1] for j in range(120)]),
                                  train_states)
    # The rates are encoder differences over 20 ms, not the env's 5 ms differences.
    assert np.abs(train_obs[1:, 5:8]).max() > 0


def test_the_encoder_observer_differences_across_the_angle_wrap():
    observer = rl.EncoderObserver(2, 0.02)
    first = observer.observe([0.0, np.sin(3.13), 0.0, np.cos(3.13), 1.0, 9, 9, 9], 0.5)
    np.testing.assert_array_equal(first[5:8], 0.0)
    assert first[8] == 0.5
    second = observer.observe([0.01, np.sin(-3.13), 0.0, np.cos(-3.13), 1.0, 9, 9, 9], -1.0)
    np.testing.assert_allclose(second[5:8], [0.5, (2 * np.pi - 6.26) / 0.02, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        observer.observe(np.zeros(9), 0.0)


def test_the_lab_hyperparams_load_and_build_a_model():
    hp = rl.load_hyperparams("sac", "sac_lab")
    env = hp["env"]
    assert env["scenario"] == load_scenario("lab") and env["observation"] == "encoders"
    # Snapshots are chosen on tuning trials, never the evaluation run seed 0.
    assert hp["eval"]["benchmark_scenario"] == "lab" and hp["eval"]["benchmark_seed"] == 1000
    _require_rl_extra()
    from stable_baselines3 import SAC

    train_env = rl.make_training_env(env, seed=0)
    assert train_env.observation_space.shape == (9,)
    assert train_env.unwrapped.run_seed == training_run_seed(0)
    SAC("MlpPolicy", train_env, device="cpu", learning_starts=10, buffer_size=100,
        policy_kwargs={"net_arch": [8]})


def test_env_settings_refuse_encoders_without_a_scenario_and_unknown_kinds():
    with pytest.raises(ValueError, match="'encoders' needs a 'scenario'"):
        complete_env_settings({"observation": "encoders"})
    with pytest.raises(ValueError, match="observation' must be one of"):
        complete_env_settings({"observation": "pixels"})
    with pytest.raises(ValueError, match="env setting 'scenario': unknown scenario"):
        complete_env_settings({"scenario": "moon"})
    # Old settings keep the nominal environment and the env's observation.
    settings = complete_env_settings({})
    assert settings["scenario"] is None and settings["observation"] == "env"


def test_configs_round_trip_and_old_ones_load_as_before(tmp_path, lab):
    _require_rl_extra()
    from stable_baselines3 import SAC

    settings = complete_env_settings({"scenario": "lab", "observation": "encoders"})
    env = rl.make_training_env(settings, seed=0)
    model = SAC("MlpPolicy", env, device="cpu", seed=0, learning_starts=10, buffer_size=100,
                policy_kwargs={"net_arch": [8]})
    new = tmp_path / "new"
    rl.policy.save_policy(new, model, None, {"algo": "sac", "env": settings,
                                             "force_limit": 80.0})
    saved = json.loads((new / "rl_config.json").read_text())
    assert complete_env_settings(saved["env"]) == settings
    controller = rl.load_policy_controller(new)
    assert controller.observation == "encoders"
    seen = []
    controller._predict = lambda o: seen.append(o) or np.zeros(1)
    controller.act(0.0, np.zeros(8))
    assert seen[0].shape == (9,)
    # A configuration without the new keys (the committed nominal policy's) is as before.
    old = json.loads((rl.DEFAULT_POLICY_DIR / "rl_config.json").read_text())
    assert "observation" not in old["env"] and "scenario" not in old["env"]
    nominal = rl.load_policy_controller()
    assert nominal.observation == "env"
    seen.clear()
    nominal._predict = lambda o: seen.append(o) or np.zeros(1)
    obs = np.arange(8.0)
    nominal.act(0.0, obs)
    np.testing.assert_array_equal(seen[0], nominal.normalize(obs))


def test_a_short_lab_run_records_its_family_and_checks_on_tuning_trials(tmp_path):
    _require_rl_extra()
    import csv

    hp = {"learning_starts": 50, "buffer_size": 500, "batch_size": 16,
          "policy_kwargs": {"net_arch": [8]},
          "env": {"scenario": "lab", "observation": "encoders", "episode_seconds": 1.0},
          "eval": {"eval_freq": 100, "n_eval_episodes": 1, "benchmark_scenario": "lab",
                   "benchmark_seed": 1000, "benchmark_trials": 2}}
    config = rl.train("sac", steps=200, seed=1, out=tmp_path, hyperparams=hp,
                      progress_bar=False)
    assert config["env"]["scenario"]["name"] == "lab"
    assert config["env"]["observation"] == "encoders" and config["force_limit"] == 80.0
    with (tmp_path / "benchmark_evals.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["timesteps"]) for r in rows] == [100, 200]
    assert all(int(r["trials"]) == 2 for r in rows)
    assert rl.load_policy_controller(tmp_path).observation == "encoders"


def test_rl_lab_is_in_the_catalog_and_reads_the_encoders_only(lab):
    from dip_swingup.catalog import CONTROLLERS, controller_reference, make_controller

    info = {c.name: c for c in CONTROLLERS}["rl-lab"]
    assert info.reads == ("encoders",) and info.extra == "rl"
    assert controller_reference("rl-lab", lab) is None
    _require_rl_extra()
    controller = make_controller("rl-lab", lab)
    config = json.loads((rl.LAB_POLICY_DIR / "rl_config.json").read_text())
    assert config["env"]["scenario"]["name"] == "lab" and controller.observation == "encoders"
    assert controller.obs_mean.shape == (9,)
    force = controller.act(0.0, np.zeros(8))
    assert np.isfinite(force) and abs(force) <= 80.0
