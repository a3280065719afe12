"""The adaptive TVLQR's settings for the triple pendulum (N = 3): the re-plan's cart bound and
mesh, and a balance regulator of its own (README, "The triple pendulum" > "Tracking")."""

import numpy as np
import pytest

from controllers.adaptive import ReplanningTVLQRController
from controllers.lqr import balance_lqr
from controllers.replan import replan_problem
from controllers.tvlqr import bryson_weights, default_excursions, with_balance
from dip_env.model import ChainDynamics
from dip_env.robustness import load_scenario, run_trial
from dip_swingup.catalog import make_controller


@pytest.fixture(scope="module")
def tip_adaptive():
    """The catalog's ``tvlqr-adaptive`` for ``tip-nominal`` (N = 3)."""
    scenario = load_scenario("tip-nominal")
    controller = make_controller("tvlqr-adaptive", scenario)
    assert controller.params.n_links == 3
    return scenario, controller


def test_with_balance_is_shared_by_the_rig_and_the_adaptive_controller():
    from controllers import rig, tvlqr

    assert rig.with_balance is tvlqr.with_balance


def test_balance_excursions_set_the_balance_regulator_at_n3(tip_adaptive):
    _, base = tip_adaptive
    design = base.nominal.design
    excursions = {**default_excursions(3), "e_th": 0.02}
    controller = ReplanningTVLQRController(base.trajectory, design, delay_steps=base.delay_steps,
                                           balance_excursions=excursions)
    expected = balance_lqr(ChainDynamics(base.params), *bryson_weights(**excursions, n_links=3),
                           design.dt)
    got = controller.nominal.design
    np.testing.assert_allclose(got.balance.K, expected.K, rtol=1e-9)
    assert not np.allclose(got.balance.K, design.balance.K, rtol=1e-3)
    # The tracking weights stay those of the design; only the gains leading into t_f change.
    np.testing.assert_array_equal(got.Q, design.Q)
    assert got.R == design.R
    def change(k):
        return np.linalg.norm(got.K[k] - design.K[k]) / np.linalg.norm(design.K[k])
    assert change(0) < 0.05 < change(-1)
    again = with_balance(design, ChainDynamics(base.params),
                         *bryson_weights(**excursions, n_links=3))
    np.testing.assert_allclose(again.K, got.K)


def test_replan_keeps_the_cart_bound_and_mesh_it_is_given_at_n3(tip_adaptive):
    scenario, base = tip_adaptive
    controller = ReplanningTVLQRController(base.trajectory, base.nominal.design,
                                           delay_steps=base.delay_steps, cart_limit=0.6,
                                           replan_interval=0.03)
    result = run_trial(controller, scenario, seed=1000, trial=0)
    assert controller.last_event == "replanned", controller.last_event
    plan = controller.plan
    horizon = base.trajectory.tf - controller.k_switch * controller.dt
    assert plan.settings["cart_limit"] == 0.6
    assert plan.settings["n_intervals"] == int(round(horizon / 0.03))
    assert np.abs(plan.x[:, 0]).max() <= 0.6 + 1e-6
    assert result.success
    # The defaults: 90% of the track, and for N = 3 20 ms intervals (REPLAN_INTERVAL_BY_LINKS).
    run_trial(base, scenario, seed=1000, trial=0)
    assert base.plan.settings["cart_limit"] == pytest.approx(0.9 * base.params.track_half_length)
    assert base.plan.settings["n_intervals"] == int(round(horizon / 0.02))


def test_the_dip_keeps_the_10_ms_replan_mesh(nominal):
    controller = make_controller("tvlqr-adaptive", nominal)
    assert controller.params.n_links == 2 and controller.replan_intervals is None
    horizon = controller.trajectory.tf - controller.k_switch * controller.dt
    assert replan_problem(controller.params, horizon).n_intervals == int(round(horizon / 0.01))


def test_adaptive_settings_for_the_triple_are_checked(tip_adaptive):
    _, base = tip_adaptive
    args = (base.trajectory, base.nominal.design)
    with pytest.raises(ValueError, match="cart_limit"):
        ReplanningTVLQRController(*args, cart_limit=base.params.track_half_length)
    with pytest.raises(ValueError, match="replan_interval"):
        ReplanningTVLQRController(*args, replan_interval=0.5)
    with pytest.raises(ValueError, match="replan_interval"):
        ReplanningTVLQRController(*args, replan_interval=0.0)
