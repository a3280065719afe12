"""The adaptive TVLQR's settings for the triple pendulum (N = 3): the re-plan's cart bound and
mesh, a balance regulator of its own, and the balance gain robust to friction in joint 3
(README, "The triple pendulum" > "Tracking")."""

from dataclasses import replace

import numpy as np
import pytest

from controllers.tracking.adaptive import AdaptiveSettings, ReplanningTVLQRController
from controllers.tracking.lqr import DAMPING_RADIUS_BOUND, balance_lqr, damping_robust_gain, discretize
from controllers.optimal.replan import REFERENCE_INTERVAL, default_interval, mesh_intervals, replan_problem
from controllers.tracking.tvlqr import TVLQRSettings, bryson_weights, with_balance
from dip_env.env import DIPSwingUpEnv
from dip_env.model import ChainDynamics, resolve_pendulum, upright_error
from dip_env.bench import load_scenario, run_trial
from dip_swingup.catalog import make_controller


@pytest.fixture(scope="module")
def tip_adaptive():
    """The catalog's ``tvlqr-adaptive`` for ``tip-nominal`` (N = 3)."""
    scenario = load_scenario("tip-nominal")
    controller = make_controller("tvlqr-adaptive", scenario)
    assert controller.params.n_links == 3
    return scenario, controller


def test_with_balance_is_shared_by_the_rig_and_the_adaptive_controller():
    from controllers.tracking import adaptive, tvlqr
    from controllers.tracking.rig import controller as rig

    assert rig.with_balance is tvlqr.with_balance is adaptive.with_balance


def test_balance_excursions_set_the_balance_regulator_at_n3(tip_adaptive):
    _, base = tip_adaptive
    design = base.nominal.design
    excursions = {**TVLQRSettings.for_pendulum(base.params).excursions, "e_th": 0.02}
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
                                           delay_steps=base.delay_steps, cart_limit=0.75,
                                           settings=replace(base.settings, replan_interval=0.03))
    result = run_trial(controller, scenario, seed=1000, trial=0)
    assert controller.last_event == "replanned", controller.last_event
    plan = controller.plan
    horizon = base.trajectory.tf - controller.k_switch * controller.dt
    assert plan.settings["cart_limit"] == 0.75
    assert plan.settings["n_intervals"] == int(round(horizon / 0.03))
    assert np.abs(plan.x[:, 0]).max() <= 0.75 + 1e-6
    assert result.success
    # The defaults: 90% of the track, and for N = 3 20 ms intervals (tuned/tip/adaptive.yaml).
    run_trial(base, scenario, seed=1000, trial=0)
    assert base.plan.settings["cart_limit"] == pytest.approx(0.9 * base.params.track_half_length)
    assert base.plan.settings["n_intervals"] == int(round(horizon / 0.02))


def test_the_dip_keeps_the_10_ms_replan_mesh(nominal):
    controller = make_controller("tvlqr-adaptive", nominal)
    horizon = controller.trajectory.tf - controller.k_switch * controller.dt
    assert controller.params.n_links == 2
    assert controller.replan_intervals == int(round(horizon / 0.01))
    assert replan_problem(controller.params, horizon).n_intervals == int(round(horizon / 0.01))


def test_the_default_replan_mesh_coarsens_with_the_cube_of_the_state_dimension():
    assert default_interval(2) == REFERENCE_INTERVAL == 0.01
    assert default_interval(3) == pytest.approx(0.01 * (8 / 6) ** 3)
    assert default_interval(4) == pytest.approx(0.01 * (10 / 6) ** 3)
    assert mesh_intervals(2.25, 3) == int(round(2.25 / default_interval(3)))
    assert mesh_intervals(0.1, 4) == 20  # never fewer than 20
    assert mesh_intervals(1.5, 3, 0.03) == 50


def test_adaptive_settings_for_the_triple_are_checked(tip_adaptive):
    _, base = tip_adaptive
    args = (base.trajectory, base.nominal.design)
    with pytest.raises(ValueError, match="cart_limit"):
        ReplanningTVLQRController(*args, cart_limit=base.params.track_half_length)
    with pytest.raises(ValueError, match="replan_interval"):
        ReplanningTVLQRController(*args, settings=AdaptiveSettings(replan_interval=0.5))
    with pytest.raises(ValueError, match="replan_interval"):
        AdaptiveSettings(replan_interval=0.0)


# --- the balance gain robust to friction in the top joint (controllers.tracking.lqr.damping_robust_gain)

@pytest.fixture(scope="module")
def tip_balance():
    """The triple's balance LQR at 5 ms and its damping-robust gain for joint 3."""
    dynamics = ChainDynamics(resolve_pendulum("tip"))
    lqr = balance_lqr(dynamics, *TVLQRSettings.for_pendulum(dynamics.params).weights(3), 0.005)
    return dynamics, lqr, damping_robust_gain(dynamics, lqr.K, 0.005, joint=3)


def _balance_residual(params, gain, joint_friction, offset=(0.01, 0.01, 0.01)):
    """RMS over the last 2 of 6 s of the largest link's upright error, true-state feedback,
    from the upright state with the links' angles offset by ``offset`` (rad)."""
    env = DIPSwingUpEnv(pendulum=params, control_period=0.005, joint_friction=joint_friction)
    env.reset(seed=0)
    upright = ChainDynamics(params).upright_state
    env.set_state(upright + np.r_[0.0, offset, 0.0, 0.0, 0.0, 0.0])
    errors = []
    for _ in range(1200):
        env.step(np.array([-float(gain @ (env.state() - upright))]))
        errors.append(upright_error(env.state()[1:4]).max())
    return float(np.sqrt(np.mean(np.square(errors[-400:]))))


def test_the_robust_gain_stays_stable_where_the_lqr_turns_unstable(tip_balance):
    dynamics, lqr, robust = tip_balance
    assert robust.joint == 3 and robust.added_damping > 0
    assert robust.spectral_radius < DAMPING_RADIUS_BOUND <= 1.0 < robust.lqr_spectral_radius
    for added in (0.0, 0.03, robust.added_damping):
        params = dynamics.params
        damping = np.array(params.joint_damping)
        damping[2] += added
        damped = ChainDynamics(replace(params, joint_damping=tuple(damping)))
        A, B = damped.jacobians(damped.upright_state, 0.0)
        Ad, Bd = discretize(A, B, 0.005)
        radius = np.abs(np.linalg.eigvals(Ad - Bd @ robust.K.reshape(1, -1))).max()
        assert radius <= robust.spectral_radius + 1e-12
    # The regulator with the new gain reports its own closed loop.
    swapped = lqr.with_gain(robust.K)
    np.testing.assert_allclose(np.sort(np.abs(swapped.closed_loop_poles)),
                               np.sort(np.abs(np.linalg.eigvals(lqr.Ad - lqr.Bd @ robust.K[None]))))
    np.testing.assert_array_equal(swapped.S, lqr.S)


def test_the_robust_gain_balances_and_costs_nothing_in_the_joint_friction_cycle(tip_balance):
    """Joint 3's friction alone holds either gain in a cycle of about 0.06 rad, whatever the
    start (its size from one start moves by 10-20% on another CPU). The robust gain's is no
    larger; its benefit under the scenario's imperfections is measured in
    ``benchmarks/results/tip_balance_gain.json``, not here."""
    dynamics, lqr, robust = tip_balance
    params = dynamics.params
    assert _balance_residual(params, robust.K, 0.0) < 0.005  # it still balances
    friction = [0.0, 0.0, 0.005]
    ratios = []
    for offset in ((0.01, 0.01, 0.01), (0.01, 0.0, 0.0), (0.0, 0.0, 0.01)):
        lqr_cycle = _balance_residual(params, lqr.K, friction, offset)
        robust_cycle = _balance_residual(params, robust.K, friction, offset)
        assert 0.04 < lqr_cycle < 0.1 and robust_cycle < 0.1  # a cycle, inside the success bound
        ratios.append(robust_cycle / lqr_cycle)
    assert np.median(ratios) < 1.1


def test_bad_robust_gain_requests_are_refused(tip_balance):
    dynamics, lqr, _ = tip_balance
    with pytest.raises(ValueError, match="joint"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=4)
    with pytest.raises(ValueError, match="joint"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=0)
    with pytest.raises(ValueError, match="tops"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=3, tops=(0.1, 0.05))
    with pytest.raises(ValueError, match="tops"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=3, tops=(0.005,))
    with pytest.raises(ValueError, match="radius_bound"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=3, radius_bound=1.0)
    with pytest.raises(ValueError, match="shape"):
        damping_robust_gain(dynamics, lqr.K[:4], 0.005, joint=3)
    with pytest.raises(ValueError, match="damping_scale"):
        damping_robust_gain(dynamics, lqr.K, 0.005, joint=3, damping_scale=0.0)


def test_the_robust_gain_s_dampings_follow_the_damping_scale(tip_balance):
    # A pendulum with another damping unit seeks robustness over dampings in its own unit.
    dynamics, lqr, _ = tip_balance
    tops = (0.02, 0.05)
    for scale in (1.0, 0.25):
        robust = damping_robust_gain(dynamics, lqr.K, 0.005, joint=3, tops=tops,
                                     damping_scale=scale)
        assert robust.added_damping in [t * scale for t in tops]
        assert robust.spectral_radius < DAMPING_RADIUS_BOUND
    with pytest.raises(ValueError, match="gain"):
        lqr.with_gain(np.full(8, np.nan))


def test_the_catalog_balances_the_triple_with_the_robust_gain_and_keeps_it_after_a_replan(
        tip_adaptive, tip_balance):
    scenario, controller = tip_adaptive
    _, lqr, robust = tip_balance
    np.testing.assert_allclose(controller.nominal.design.balance.K, robust.K, rtol=1e-9)
    np.testing.assert_allclose(make_controller("tvlqr", scenario).design.balance.K, robust.K,
                               rtol=1e-9)
    run_trial(controller, scenario, seed=1000, trial=1)
    assert controller.last_event == "replanned", controller.last_event
    np.testing.assert_array_equal(controller._active.design.balance.K, robust.K)
    # Without it, the re-plan balances with the identified model's LQR.
    plain = ReplanningTVLQRController(controller.trajectory, controller.nominal.design,
                                      delay_steps=controller.delay_steps)
    run_trial(plain, scenario, seed=1000, trial=1)
    assert not np.allclose(plain._active.design.balance.K, robust.K, rtol=1e-3)
    with pytest.raises(ValueError, match="gain"):
        ReplanningTVLQRController(controller.trajectory, controller.nominal.design,
                                  balance_gain=np.zeros(3))


def test_the_dip_keeps_its_lqr_balance_gain(nominal):
    design = make_controller("tvlqr", nominal).design
    expected = balance_lqr(ChainDynamics(), *TVLQRSettings().weights(2),
                           design.dt)
    np.testing.assert_allclose(design.balance.K, expected.K, rtol=1e-9)


def test_the_rig_replans_the_triple_on_its_coarser_default_mesh():
    rig = make_controller("tvlqr-rig", load_scenario("tip-realistic"))
    dip_rig = make_controller("tvlqr-rig", load_scenario("realistic"))
    for controller, interval in ((rig, default_interval(3)), (dip_rig, 0.01)):
        horizons = [controller.trajectory.tf - t for t in controller.diagnostics()["switch_times"]]
        assert controller.replan_intervals == tuple(int(round(h / interval)) for h in horizons)
