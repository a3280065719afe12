"""TVLQR tracking of the swing-up in MuJoCo."""

import numpy as np
import pytest

from controllers.estimation.kalman import PositionKalmanEstimator
from controllers.tracking.tvlqr import TVLQRController, bryson_weights, design_tvlqr
from dip_env.model import upright_error
from dip_env.observation import observation_from_state, state_from_observation
from dip_env.bench import load_scenario, run_trial, validate_scenario
from dip_swingup.catalog import make_controller


def test_design_carries_gains_costs_and_reference(optimal, nominal):
    design = design_tvlqr(optimal, dt=nominal["control_period"])
    steps = int(round(optimal.tf / design.dt))
    assert design.K.shape == (steps, 6) and design.S.shape == (steps + 1, 6, 6)
    assert np.allclose(design.x_ref[0], 0.0, atol=1e-8)
    assert np.allclose(design.x_ref[-1], [0, np.pi, np.pi, 0, 0, 0], atol=1e-8)
    assert np.allclose(design.S[-1], design.balance.S)
    # Cost-to-go matrices are symmetric positive definite along the whole reference.
    assert np.all(np.linalg.eigvalsh(design.S) > 0)
    # The interval-averaged feedforward is the reference force held over each period.
    mid = optimal.control(design.t[:-1] + design.dt / 2)
    assert np.abs(design.u_ref - mid).max() < 0.05 * np.abs(mid).max()


def test_swing_up_and_hold_on_nominal_env(nominal):
    controller = make_controller("tvlqr", nominal)
    record = []
    result = run_trial(controller, nominal, seed=0, trial=0, record=record)
    assert result.success
    # Held for the 3 s after t_f, and converged tightly at the end.
    t = np.array([r[0] for r in record])
    x = np.array([r[1] for r in record])
    after = t > nominal["tf"]
    assert upright_error(x[after, 1:3]).max() < 0.1
    assert result.final_angle_error < 1e-3


def test_feedforward_alone_fails_on_the_same_env(nominal, optimal):
    """The swing passes through unstable motions: even from an exact start, the open-loop
    optimal force amplifies the tiny zero-order-hold mismatch until the pendulum is lost."""
    exact_start = validate_scenario(dict(nominal, start_noise=0.0))
    record = []
    result = run_trial(make_controller("feedforward", exact_start), exact_start, seed=0, trial=0,
                       record=record)
    assert not result.success
    t = np.array([r[0] for r in record])
    x = np.array([r[1] for r in record])
    deviation = np.abs(x[:, 1:3] - optimal.state(np.minimum(t, optimal.tf))[:, 1:3]).max(axis=1)
    early = deviation[np.argmin(np.abs(t - 0.3))]
    at_tf = deviation[np.argmin(np.abs(t - optimal.tf))]
    assert early < 1e-3            # the feedforward itself is right
    assert at_tf > 1000 * early    # but every mismatch grows
    assert at_tf > 0.5


def test_kalman_filter_mode_swings_up_from_encoders(nominal):
    sc = dict(nominal, position_noise=[1e-3, 2e-3], velocity_noise=[5.0, 5.0])
    sc = validate_scenario(sc)
    controller = make_controller("tvlqr-kf", sc)
    assert isinstance(controller.estimator, PositionKalmanEstimator)
    # Rates in the observation are useless (std 5): only the estimator's rates can work.
    assert run_trial(controller, sc, seed=3, trial=0).success


def test_state_from_observation_roundtrip():
    x = np.array([0.3, 3.0, -2.0, 0.1, -0.2, 0.5])
    obs = np.concatenate(([x[0]], np.sin(x[1:3]), np.cos(x[1:3]), x[3:]))
    assert np.allclose(state_from_observation(obs, 2), x)
    assert np.array_equal(observation_from_state(x, 2), obs)
    with pytest.raises(ValueError, match="shape"):
        state_from_observation(obs[:-1], 2)
    with pytest.raises(ValueError, match="shape"):
        observation_from_state(x, 3)


def test_bad_settings_are_rejected(optimal):
    with pytest.raises(ValueError, match="delay_steps"):
        TVLQRController(optimal, dt=0.005, delay_steps=1.5)
    with pytest.raises(ValueError, match="whole number"):
        design_tvlqr(optimal, dt=0.007)
    with pytest.raises(ValueError, match="R must be positive"):
        design_tvlqr(optimal, dt=0.005, R=0.0)


def test_take_over_continues_exactly_where_another_controller_was(nominal):
    sc = validate_scenario({**nominal, "name": "delayed", "delay": 0.015})
    first = make_controller("tvlqr", sc)
    second = make_controller("tvlqr", sc)
    assert first.delay_steps == 3
    record, commands = [], []

    class Recorder:
        def reset(self):
            first.reset()

        def act(self, t, obs):
            record.append((t, obs))
            commands.append(first.act(t, obs))
            return commands[-1]

    run_trial(Recorder(), sc, seed=0, trial=0)
    k = 150
    t, obs = record[k]
    second.take_over(commands[:k], k)
    assert second.act(t, obs) == pytest.approx(commands[k], abs=1e-12)


def test_a_design_refuses_the_settings_it_already_fixes(optimal):
    design = design_tvlqr(optimal, dt=0.005)
    assert TVLQRController(optimal, design=design).dt == 0.005
    for settings in ({"dt": 0.01}, {"Q": design.Q}, {"R": design.R}):
        with pytest.raises(ValueError, match="design= already fixes dt, Q and R"):
            TVLQRController(optimal, design=design, **settings)


@pytest.mark.parametrize("name", ["tvlqr", "tvlqr-kf", "feedforward", "tvlqr-adaptive"])
def test_catalog_controllers_keep_the_contracts(name):
    from controllers.estimation.kalman import Estimator
    from dip_env.protocols import Controller, ReferenceTrajectory
    from dip_swingup.catalog import controller_reference

    sc = load_scenario("realistic")
    controller = make_controller(name, sc)
    assert isinstance(controller, Controller)
    assert isinstance(controller_reference(name, sc), ReferenceTrajectory)
    if name == "tvlqr-kf":
        assert isinstance(controller.estimator, Estimator)


def test_the_default_reference_on_the_dip_is_the_cheapest_winding():
    shipped = load_scenario("nominal")
    assert shipped["winding"] == "robust"
    controller = make_controller("tvlqr", shipped)
    assert controller.trajectory.extra["winding"] == [1, -1]
    result = run_trial(controller, shipped, seed=0, trial=0)
    assert result.success and result.final_angle_error < 1e-3


def test_bryson_weights_take_one_excursion_per_link_or_one_for_all():
    Q, R = bryson_weights(0.5, 0.1, 0.2, (0.25, 0.7), 2.0)
    assert np.allclose(np.diag(Q), 1.0 / np.array([0.5, 0.1, 0.1, 0.2, 0.25, 0.7]) ** 2)
    assert R == 0.25
    same, _ = bryson_weights(0.5, [0.1, 0.1], 0.2, 0.4, 2.0)
    assert np.allclose(same, bryson_weights(0.5, 0.1, 0.2, (0.4, 0.4), 2.0)[0])
    with pytest.raises(ValueError, match="one per link"):
        bryson_weights(0.5, 0.1, 0.2, (0.25, 0.7, 1.0), 2.0)
    with pytest.raises(ValueError, match="positive"):
        bryson_weights(0.5, 0.1, 0.2, (0.25, -0.7), 2.0)
