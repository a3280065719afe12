"""Lockstep rollouts (dip_env.bench.lockstep) give every trial exactly what the per-trial path gives it."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dip_swingup.catalog import make_controller
from dip_env.bench import run_batch, run_chunk, supports_batch
from dip_env.observation import state_from_observation
from dip_env.bench import load_scenario, run_trial, run_trials, validate_scenario

SEED = 4


@pytest.fixture(scope="module")
def every_setting():
    """``realistic`` (parameter spread, frictions, noise, delay) with every other knob on too."""
    # The cheapest reference, not one chosen for this scenario (feedforward leaves the track on
    # it in every trial).
    return validate_scenario({
        **load_scenario("realistic"), "name": "every-setting", "winding": "best",
        "hold_seconds": 1.0, "success_window": 0.5, "action_noise": 2.0, "force_lag": 0.01,
        "delay": 0.01, "quantization": [0.0005, 0.001], "pulse_force": 30.0, "pulse_window": [0.3, 1.0],
        "extra_cart_damping": 0.1, "extra_joint_damping": 0.002})


def _fields(result):
    # The fields a result's equality compares (wall-clock timings are not among them).
    return np.array([getattr(result, f.name) for f in dataclasses.fields(result) if f.compare],
                    float)


@pytest.mark.parametrize("name", ["tvlqr", "tvlqr-kf", "feedforward"])
def test_lockstep_equals_per_trial_to_the_last_bit(every_setting, name):
    controller = make_controller(name, every_setting)
    trials = [0, 1, 2, 5]
    records = {}
    batched = run_batch(controller, every_setting, SEED, trials, records=records)
    for trial, result in zip(trials, batched):
        record = []
        alone = run_trial(controller, every_setting, SEED, trial, record=record)
        assert np.array_equal(_fields(alone), _fields(result), equal_nan=True), (trial, alone, result)
        assert alone == result or np.isnan(alone.swing_up_time)
        assert len(records[trial]) == len(record)
        assert [r[0] for r in records[trial]] == [r[0] for r in record]
        assert np.array_equal(np.array([r[1] for r in records[trial]]), np.array([r[1] for r in record]))
        assert [r[2] for r in records[trial]] == [r[2] for r in record]
    if name == "feedforward":
        # Open loop the cart leaves the track, at a different step in each trial: the
        # finished rows must not disturb the ones still running.
        assert all(r.terminated for r in batched)
        assert len({len(records[t]) for t in trials}) > 1
    else:
        assert any(r.success for r in batched)


def test_batches_of_any_size_give_the_same_trials(every_setting):
    controller = make_controller("tvlqr-kf", every_setting)
    whole = run_batch(controller, every_setting, SEED, [0, 1, 2])
    ticks = []
    split = run_chunk(controller, every_setting, SEED, [0, 1, 2], batch_size=2, progress=ticks.append)
    assert ticks == [2, 1]
    assert np.array_equal([_fields(r) for r in whole], [_fields(r) for r in split], equal_nan=True)
    assert run_batch(controller, every_setting, SEED, [1]) == [whole[1]]


def test_run_trials_batches_a_batching_controller(nominal):
    short = validate_scenario({**nominal, "hold_seconds": 0.5, "success_window": 0.5})
    controller = make_controller("tvlqr", short)
    assert supports_batch(controller)
    serial = run_trials(controller, short, trials=3, seed=1, n_jobs=1)
    assert serial == [run_trial(controller, short, 1, i) for i in range(3)]
    assert all(r.success for r in serial)


class _PerTrialOnly:
    """A controller without a batch path: a constant push."""

    def reset(self):
        pass

    def act(self, t, observation):
        return 5.0


def test_controllers_that_cannot_batch_run_one_by_one(nominal):
    short = validate_scenario({**nominal, "hold_seconds": 0.2, "success_window": 0.2})
    assert not supports_batch(_PerTrialOnly())
    one_by_one = run_chunk(_PerTrialOnly(), short, 0, [0, 1])
    alone = [run_trial(_PerTrialOnly(), short, 0, i) for i in (0, 1)]
    assert np.array_equal([_fields(r) for r in one_by_one], [_fields(r) for r in alone], equal_nan=True)
    with pytest.raises(ValueError, match="no reset_batch/act_batch"):
        run_batch(_PerTrialOnly(), short, 0, [0])
    # A TVLQR controller whose estimator has no batch methods says it cannot batch.
    controller = make_controller("tvlqr", short)
    controller.estimator = type("Plain", (), {"reset": lambda self: None})()
    assert not supports_batch(controller)
    with pytest.raises(ValueError, match="estimator"):
        controller.reset_batch(2)


class _Broken:
    def __init__(self, output):
        self.output = output

    def reset(self):
        pass

    def act(self, t, observation):
        return 0.0

    def reset_batch(self, n_trials):
        pass

    def act_batch(self, t, observations):
        return self.output


def test_bad_batch_input_is_refused(nominal):
    with pytest.raises(ValueError, match=r"shape \(3,\) for 2 trials"):
        run_batch(_Broken(np.zeros(3)), nominal, 0, [0, 1])
    with pytest.raises(ValueError, match=r"non-finite force .* trials \[1\]"):
        run_batch(_Broken(np.array([0.0, np.nan])), nominal, 0, [0, 1])
    # As in run_trial, a force beyond float32's range is not finite once the env gets it.
    with pytest.raises(ValueError, match=r"non-finite force .* trials \[0\]"):
        run_batch(_Broken(np.array([1e39, 0.0])), nominal, 0, [0, 1])
    with pytest.raises(ValueError, match="non-negative integers"):
        run_batch(_Broken(np.zeros(1)), nominal, 0, [-1])
    with pytest.raises(ValueError, match="no trials"):
        run_batch(_Broken(np.zeros(0)), nominal, 0, [])
    with pytest.raises(ValueError, match="batch_size"):
        run_chunk(_Broken(np.zeros(1)), nominal, 0, [0], batch_size=0)
    controller = make_controller("tvlqr", nominal)
    with pytest.raises(ValueError, match="reset_batch"):
        type(controller)(controller.trajectory, design=controller.design).act_batch(0.0, np.zeros((1, 8)))
    controller.reset_batch(2)
    with pytest.raises(ValueError, match=r"\(2, 8\)"):
        controller.act_batch(0.0, np.zeros((3, 8)))
    with pytest.raises(ValueError, match="positive integer"):
        controller.reset_batch(0)
    kf = make_controller("tvlqr-kf", nominal).estimator
    with pytest.raises(ValueError, match="reset_batch"):
        type(kf)(kf.design).update_batch(0, np.zeros((2, 6)))
    kf.reset_batch(2)
    with pytest.raises(ValueError, match=r"shape \(2, 6\)"):
        kf.update_batch(0, np.zeros((3, 6)))


def test_state_from_observation_takes_a_batch():
    rng = np.random.default_rng(0)
    th = rng.uniform(-3, 3, (5, 2))
    obs = np.column_stack([rng.normal(size=5), np.sin(th), np.cos(th), rng.normal(size=(5, 3))])
    batch = state_from_observation(obs, 2)
    assert batch.shape == (5, 6)
    assert np.array_equal(batch, [state_from_observation(o, 2) for o in obs])
    with pytest.raises(ValueError, match=r"\(B, 8\)"):
        state_from_observation(np.zeros((5, 7)), 2)


def test_the_harness_does_not_import_controllers():
    code = ("import sys, dip_env.bench; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'controllers'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "[]"


def test_run_many_equals_run_trials_pair_by_pair(nominal):
    from dip_env.bench import run_many

    short = validate_scenario({**nominal, "hold_seconds": 0.3, "success_window": 0.3,
                               "position_noise": 0.001, "delay": 0.005})
    jobs = [(make_controller("tvlqr", short), short), (_PerTrialOnly(), short)]
    ticks = []
    together = run_many(jobs, trials=3, seed=2, n_jobs=2, progress=ticks.append)
    assert sum(ticks) == 6
    for (controller, scenario), results in zip(jobs, together):
        alone = run_trials(controller, scenario, trials=3, seed=2)
        assert np.array_equal([_fields(r) for r in results], [_fields(r) for r in alone], equal_nan=True)
    with pytest.raises(ValueError, match="n_jobs"):
        run_many(jobs, trials=3, n_jobs=0)
    with pytest.raises(ValueError, match="trials"):
        run_many(jobs, trials=0)


def test_families_and_differenced_rates_run_one_by_one_with_the_same_results():
    from dip_env.bench import batchable_scenario

    lab = load_scenario("lab")
    differenced = validate_scenario({**load_scenario("realistic"), "name": "differenced",
                                     "rate_measurement": "difference"})
    for scenario in (lab, differenced):
        assert not batchable_scenario(scenario)
        controller = make_controller("tvlqr", scenario)
        with pytest.raises(ValueError, match="run it with dip_env.bench.run_trial"):
            run_batch(controller, scenario, SEED, [0])
        chunk = run_chunk(controller, scenario, SEED, [0, 1])
        alone = [run_trial(controller, scenario, SEED, i) for i in (0, 1)]
        assert np.array_equal(np.array([_fields(r) for r in chunk]),
                              np.array([_fields(r) for r in alone]), equal_nan=True)


@pytest.mark.parametrize("stepping", ["batch", "one by one"])
@pytest.mark.parametrize("setting", ["every", "none"])
def test_the_batched_step_core_is_advance_step_for_step(every_setting, nominal, setting, stepping,
                                                        monkeypatch):
    """The lockstep's step core gives every trial, step after step, what DIPSwingUpEnv.advance gives
    it: observation, true state, applied force and termination, with clipped forces, pushes and
    trials that end at different steps; with MuJoCo's batch of simulations (MuJoCo 4.2 and later)
    and with one mj_step call per trial (before)."""
    import dip_env.bench.lockstep as lockstep
    from dip_env.bench.lockstep import _LockstepPhysics, _trial_envs

    if stepping == "one by one":
        monkeypatch.setattr(lockstep, "_MjBatch", None)
    elif lockstep._MjBatch is None:
        pytest.skip("MuJoCo before 4.2 has no mujoco.batch")
    scenario = every_setting if setting == "every" else nominal
    trials, steps = [0, 1, 2, 3, 7], 160
    batch_envs, batch_first = _trial_envs(scenario, SEED, trials)
    alone_envs, alone_first = _trial_envs(scenario, SEED, trials)
    assert np.array_equal(batch_first, alone_first)
    physics = _LockstepPhysics(batch_envs, steps)
    assert (physics._sims is not None) == (stepping == "batch")
    rng = np.random.default_rng(3)
    running, ended, clipped = list(range(len(trials))), {}, 0
    for k in range(steps):
        # Up to 2.5 times the force limit: some forces are clipped, and carts leave the track.
        forces = rng.normal(0.0, 80.0, len(trials)).astype(np.float32).astype(float)
        forces[list(ended)] = np.nan  # what a finished trial is sent must not matter
        obs, state, applied, done = physics.advance(k, forces, running)
        for b in running:
            o, x, _, u, _, d = alone_envs[b].advance(forces[b])
            assert np.array_equal(o, obs[b]) and np.array_equal(x, state[b]), (k, b)
            assert (u, d) == (applied[b], bool(done[b])), (k, b)
            clipped += abs(forces[b]) > 80.0
        ended.update({b: k for b in running if done[b]})
        running = [b for b in running if not done[b]]
    assert clipped > 0
    # Trials end at different steps (or run on): the rows still running go on undisturbed.
    assert ended and len(set(ended.values())) + bool(running) > 1, ended
    if setting == "every":
        assert all(env.push is not None for env in batch_envs)


def test_the_chunks_cover_every_trial_once_in_order():
    from dip_env.bench.runner import chunk_trials

    for trials in (1, 3, 31, 100):
        for lockstep in (True, False):
            for workers in (1, 2, 8):
                chunks = chunk_trials(trials, lockstep=lockstep, workers=workers)
                assert sum(chunks, []) == list(range(trials))
                if workers == 1:
                    assert len(chunks) == 1
                elif lockstep:
                    assert max(map(len, chunks)) <= 32
                    assert len(chunks) >= min(workers, trials)
    assert chunk_trials(5, lockstep=True, workers=2, chunk_size=2) == [[0, 1], [2, 3], [4]]


def test_the_filter_batch_reuses_its_gains_only_in_order_and_for_its_design(nominal):
    """A batch of the Kalman filter looks the covariances of steps 0, 1, 2, ... up from an
    earlier batch; a batch that skips a step, or a filter given another design, computes them."""
    from dataclasses import replace

    from controllers.estimation.kalman import PositionKalmanEstimator

    design = make_controller("tvlqr", nominal).design
    other = replace(design, Ad=design.Ad * 0.99)
    rng = np.random.default_rng(5)
    errors, dus = rng.normal(0.0, 0.01, (40, 3, 6)), rng.normal(0.0, 1.0, (40, 3))

    def run(estimator, ks):
        estimator.reset_batch(3)
        out = []
        for k in ks:
            out.append(estimator.update_batch(k, errors[k]))
            estimator.command_batch(k, dus[k])
        return np.array(out)

    kf = PositionKalmanEstimator(design)
    first = run(kf, range(40))
    assert len(kf._gains) == 40
    assert np.array_equal(run(kf, range(40)), first)
    skipping = [0, 1, 3, 4, 5, 9, 10]  # missed updates: the covariance is predicted over the gap
    assert np.array_equal(run(kf, skipping), run(PositionKalmanEstimator(design), skipping))
    kf.design = other
    assert np.array_equal(run(kf, range(40)), run(PositionKalmanEstimator(other), range(40)))
    assert not np.array_equal(run(kf, range(40)), first)
