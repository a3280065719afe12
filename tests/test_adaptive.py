"""Lumped parameters, their identification, re-planning, and the adaptive TVLQR."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import quad

from controllers.tracking.adaptive import AdaptiveSettings, ReplanningTVLQRController
from dip_swingup.catalog import make_controller
from controllers.estimation.identification import identify_lumped, identify_lumped_candidates
from controllers.optimal.replan import mesh_intervals, reference_duals, replan, shifted_guess
from dip_env.model import ChainDynamics, PendulumParams, lumped_parameters, params_from_lumped
from dip_env.bench import load_scenario, run_trial, trial_pulse, validate_scenario

NOMINAL = PendulumParams()


def test_lumped_parameters_determine_the_dynamics():
    # Another split of mass along the links with the same lumped set moves identically.
    true = NOMINAL.scaled(m1=1.1, m2=0.9, a1=1.05, a2=0.95, I2=1.1, l1=1.05)
    rebuilt = params_from_lumped(lumped_parameters(true), NOMINAL)
    assert rebuilt.com_distances == NOMINAL.com_distances
    assert np.allclose(lumped_parameters(rebuilt), lumped_parameters(true), rtol=1e-12)
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 3, (6, 20))
    u = rng.uniform(-50, 50, 20)
    assert np.allclose(ChainDynamics(rebuilt).f(x, u), ChainDynamics(true).f(x, u), rtol=1e-10, atol=1e-10)
    three = PendulumParams(link_masses=(1.0, 0.5, 0.3), com_distances=(0.2, 0.2, 0.1),
                           joint_distances=(0.3, 0.25), inertias=(0.01, 0.02, 0.005),
                           joint_damping=(0.0, 0.0, 0.0))
    assert np.allclose(lumped_parameters(params_from_lumped(lumped_parameters(three), three)),
                       lumped_parameters(three), rtol=1e-12)


def test_unphysical_lumped_parameters_are_rejected():
    theta = lumped_parameters(NOMINAL)
    theta[4] = 0.5 * theta[4]  # J2 below m2 a2^2 for the template's a2: I2 < 0
    with pytest.raises(ValueError, match="I2"):
        params_from_lumped(theta, NOMINAL)
    with pytest.raises(ValueError, match="9 finite lumped parameters"):
        params_from_lumped(theta[:-1], NOMINAL)


def _swing_record(nominal, scales, seconds):
    """True states and applied forces of the nominal TVLQR on a perturbed, noise-free env."""
    sc = validate_scenario({**nominal, "name": "perturbed", "param_scales": scales, "start_noise": 0.0})
    record = []
    run_trial(make_controller("tvlqr", sc), sc, seed=0, trial=0, record=record)
    k = int(round(seconds / sc["control_period"]))
    states = np.array([np.zeros(6)] + [x for _, x, _ in record[:k]])
    forces = np.array([u for _, _, u in record[:k]])
    return states, forces, sc["control_period"]


def test_identification_recovers_the_lumped_parameters_from_half_a_second(nominal):
    scales = {"m2": 1.1, "l1": 0.92, "I1": 1.08, "M": 0.95}
    states, forces, dt = _swing_record(nominal, scales, 0.5)
    true = lumped_parameters(NOMINAL.scaled(**scales))
    inertial = slice(0, 6)  # masses, moments, inertias, coupling; the dampings are tiny
    free = identify_lumped(states, forces, dt, NOMINAL, prior_relative_std=10.0)
    err_free = np.abs(free.theta - true)[inertial] / true[inertial]
    print("relative error, weak prior:", err_free)
    assert err_free.max() < 2e-3
    assert abs(free.cart_coulomb) < 1e-2  # the env has no cart friction here
    default = identify_lumped(states, forces, dt, NOMINAL)
    err_default = np.abs(default.theta - true)[inertial] / true[inertial]
    nominal_err = np.abs(lumped_parameters(NOMINAL) - true)[inertial] / true[inertial]
    print("relative error, default prior:", err_default, "nominal:", nominal_err)
    assert err_default.max() < 0.02 < nominal_err.max()


def test_the_damping_prior_follows_the_pendulum_s_own_damping():
    # A record at rest says nothing about the dampings, so their spread is the prior's: 30% of
    # the pendulum's own damping, small pendulum or large, and for a pendulum without damping
    # DAMPING_FLOOR of its damping unit (its gravity moment over its natural frequency).
    from pathlib import Path

    from controllers.estimation.identification import DAMPING_FLOOR
    from dip_env.model.pendulums import load_pendulum
    from dip_env.model.scales import pendulum_scales

    tiny = load_pendulum(Path(__file__).parent.parent / "benchmarks/pendulums/tiny_dip.yaml")
    undamped = replace(tiny, joint_damping=(0.0, 0.0))
    rest = np.zeros((101, 6)), np.zeros(100), 0.005
    for params in (NOMINAL, tiny):
        result = identify_lumped(*rest, params)
        c = result.names.index("c1"), result.names.index("c2")
        own = lumped_parameters(params)[list(c)]
        assert np.allclose(result.theta_std[list(c)], 0.3 * own, rtol=1e-6), params
    unit = pendulum_scales(undamped)
    result = identify_lumped(*rest, undamped)
    assert np.allclose(result.theta_std[list(c)], 0.3 * DAMPING_FLOOR * unit.moment / unit.rate,
                       rtol=1e-6)


def test_instruments_remove_the_bias_of_noisy_regressors(nominal, optimal):
    scales = {"m2": 1.1, "l1": 0.92, "I1": 1.08, "M": 0.95}
    states, forces, dt = _swing_record(nominal, scales, 0.5)
    true = lumped_parameters(NOMINAL.scaled(**scales))[:6]
    reference = optimal.state(np.arange(states.shape[0]) * dt)
    noise_std = np.array([0.001, 0.002, 0.002, 0.05, 0.05, 0.05])
    plain, instrumented = [], []
    for seed in range(10):
        noisy = states + noise_std * np.random.default_rng(seed).standard_normal(states.shape)
        plain.append(identify_lumped(noisy, forces, dt, NOMINAL).theta[:6] / true - 1)
        instrumented.append(identify_lumped(noisy, forces, dt, NOMINAL, instruments=reference).theta[:6]
                            / true - 1)
    plain_bias, iv_bias = np.mean(plain, axis=0), np.mean(instrumented, axis=0)
    print("mean relative error, least squares:", plain_bias, "instrumental variables:", iv_bias)
    assert plain_bias.max() < -0.1  # attenuated: every inertial parameter 10% or more too small
    assert np.abs(iv_bias).max() < 0.03
    with pytest.raises(ValueError, match="instruments"):
        identify_lumped(states, forces, dt, NOMINAL, instruments=reference[:-1])


def test_identification_takes_a_push_out_of_the_record(nominal):
    scales = {"m2": 1.1, "l1": 0.92, "I1": 1.08, "M": 0.95}
    pushed = {**nominal, "pulse_force": 15.0, "pulse_window": [0.3, 0.3], "pulse_duration": 0.05}
    states, forces, dt = _swing_record(pushed, scales, 0.5)
    push = trial_pulse(validate_scenario({**pushed, "name": "pushed"}), 0, 0)
    true = lumped_parameters(NOMINAL.scaled(**scales))
    inertial = slice(0, 6)
    blind = identify_lumped(states, forces, dt, NOMINAL)
    fitted = identify_lumped(states, forces, dt, NOMINAL, pulse_duration=0.05)
    err_blind = np.abs(blind.theta[inertial] / true[inertial] - 1).max()
    err_fitted = np.abs(fitted.theta[inertial] / true[inertial] - 1).max()
    print("push", push, "found", fitted.pulse, "relative error", err_blind, "->", err_fitted)
    assert blind.pulse is None and err_blind > 0.1
    assert err_fitted < 0.01
    force, start, end = fitted.pulse
    assert force == pytest.approx(push[0], rel=0.02)
    assert start == pytest.approx(push[1], abs=dt) and end == pytest.approx(push[2], abs=dt)
    # Without a push the fitted pulse is small and the estimate as good as without one.
    clean_states, clean_forces, _ = _swing_record(nominal, scales, 0.5)
    quiet = identify_lumped(clean_states, clean_forces, dt, NOMINAL, pulse_duration=0.05)
    assert abs(quiet.pulse[0]) < 0.5
    assert np.abs(quiet.theta[inertial] / true[inertial] - 1).max() < 0.02
    for bad in (0.0, -0.05, np.nan):
        with pytest.raises(ValueError, match="pulse_duration"):
            identify_lumped(states, forces, dt, NOMINAL, pulse_duration=bad)
    with pytest.raises(ValueError, match="pulse_prior_std"):
        identify_lumped(states, forces, dt, NOMINAL, pulse_duration=0.05, pulse_prior_std=0.0)


def test_several_force_records_at_once_give_each_ones_identification(nominal, optimal):
    """As the rig tries candidate actuator delays: one record of states, shifted forces."""
    scales = {"m2": 1.1, "l1": 0.92, "I1": 1.08, "M": 0.95}
    pushed = {**nominal, "pulse_force": 15.0, "pulse_window": [0.3, 0.3], "pulse_duration": 0.05}
    states, forces, dt = _swing_record(pushed, scales, 0.5)
    reference = optimal.state(np.arange(states.shape[0]) * dt)
    candidates = np.array([forces, np.concatenate([[0.0], forces[:-1]]), 1.1 * forces])
    kwargs = dict(instruments=reference, pulse_duration=0.05, coulomb_prior_std=1.0)
    together = identify_lumped_candidates(states, candidates, dt, NOMINAL, **kwargs)
    assert len(together) == 3
    for f, got in zip(candidates, together):
        alone = identify_lumped(states, f, dt, NOMINAL, **kwargs)
        for name in ("theta", "theta_std", "residual_rms"):
            np.testing.assert_array_equal(getattr(got, name), getattr(alone, name))
        assert (got.cart_coulomb, got.pulse, got.windows) == (alone.cart_coulomb, alone.pulse,
                                                               alone.windows)
    # The delayed record fits worse: what the rig's delay search reads.
    assert together[1].residual_rms[0] > together[0].residual_rms[0]
    with pytest.raises(ValueError, match=r"shape \(c, m\)"):
        identify_lumped_candidates(states, forces, dt, NOMINAL)
    with pytest.raises(ValueError, match="one more sample"):
        identify_lumped_candidates(states, candidates[:, 1:], dt, NOMINAL)


def test_identification_rejects_bad_records():
    states = np.zeros((30, 6))
    with pytest.raises(ValueError, match="one more sample"):
        identify_lumped(states, np.zeros(30), 0.005, NOMINAL)
    with pytest.raises(ValueError, match="fewer than one window"):
        identify_lumped(states[:11], np.zeros(10), 0.005, NOMINAL)
    bad = np.zeros(29)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        identify_lumped(states, bad, 0.005, NOMINAL)
    with pytest.raises(ValueError, match="shape"):
        identify_lumped(np.zeros((30, 4)), np.zeros(29), 0.005, NOMINAL)


def test_replan_from_the_reference_reproduces_its_remainder(optimal):
    # Principle of optimality: the tail of an optimal trajectory is optimal from where it starts.
    t0 = 0.5
    plan = replan(optimal.state(t0), optimal.tf - t0, optimal.params, shifted_guess(optimal, t0))
    tail_cost = quad(lambda t: 0.5 * optimal.control(t) ** 2, t0, optimal.tf, limit=200)[0]
    t = np.linspace(0.0, plan.tf, 300)
    print("re-plan cost", plan.cost, "tail", tail_cost)
    assert abs(plan.cost - tail_cost) < 1e-4 * tail_cost
    assert np.abs(plan.state(t) - optimal.state(t + t0)).max() < 2e-3
    assert np.allclose(plan.state(plan.tf), [0, np.pi, np.pi, 0, 0, 0], atol=1e-8)


def test_the_reference_s_multipliers_start_a_re_plan_nearer_its_optimum(optimal):
    # Re-plans as the adaptive controller makes them: another model, from a state off the
    # reference. Warm-started with the multipliers of the reference's own re-plan, IPOPT
    # reaches the same optimum, never in more iterations than from zero multipliers and in
    # fewer over the five.
    t0 = 0.65
    horizon = optimal.tf - t0
    K = mesh_intervals(horizon, 2)
    duals = reference_duals(optimal, t0, K, cart_limit=0.9 * optimal.params.track_half_length)
    assert duals is not None and duals.n_intervals == K
    cases = [({"m2": 1.15}, [0.01, -0.02, 0.02, 0.05, -0.3, 0.2]),
             ({"m2": 1.1, "I2": 0.9}, [0.01, -0.02, 0.02, 0.08, -0.4, -0.2]),
             ({"m1": 0.9, "m2": 1.1}, [0.0, 0.03, -0.02, 0.1, 0.4, -0.3]),
             ({"c1": 1.4, "c2": 1.3}, [0.01, -0.02, 0.02, 0.05, -0.3, 0.2]),
             ({"a2": 1.1, "I1": 0.9}, [0.02, 0.02, 0.0, -0.1, 0.3, 0.3])]
    iterations = []
    for scales, dx in cases:
        model = optimal.params.scaled(**scales)
        x0 = optimal.state(t0) + np.array(dx)
        cold, warm = (replan(x0, horizon, model, shifted_guess(optimal, t0), n_intervals=K,
                             duals=d) for d in (None, duals))
        assert (cold.settings["dual_warm_start"], warm.settings["dual_warm_start"]) == (False, True)
        assert abs(warm.cost - cold.cost) < 1e-7 * cold.cost
        t = np.linspace(0.0, horizon, 200)
        assert np.abs(warm.state(t) - cold.state(t)).max() < 1e-5
        iterations.append((cold.settings["ipopt_iterations"], warm.settings["ipopt_iterations"]))
    print("IPOPT iterations (zero multipliers, the reference's):", iterations)
    assert all(w <= c for c, w in iterations) and sum(w for _, w in iterations) < sum(
        c for c, _ in iterations)
    with pytest.raises(ValueError, match="intervals"):
        replan(x0, horizon, model, shifted_guess(optimal, t0), n_intervals=K + 1, duals=duals)


@pytest.mark.parametrize("scales", [{"m2": 1.15}, {"I2": 0.85}])
def test_adaptive_tvlqr_swings_up_where_nominal_tvlqr_fails(nominal, scales):
    sc = validate_scenario({**nominal, "name": "perturbed", "param_scales": scales})
    assert not run_trial(make_controller("tvlqr", sc), sc, seed=0, trial=0).success
    adaptive = make_controller("tvlqr-adaptive", sc)
    assert adaptive.diagnostics()["event"] == "nominal"
    assert adaptive.diagnostics()["replan_seconds"] is None
    result = run_trial(adaptive, sc, seed=0, trial=0)
    assert adaptive.last_event == "replanned"
    assert result.success and result.final_angle_error < 0.01
    report = adaptive.diagnostics()
    assert report["event"] == "replanned" and report["replan_seconds"] > 0
    assert report["J_replanned_remainder"] == adaptive.plan.cost
    import json

    json.dumps(report, allow_nan=False)


def test_identified_cart_friction_is_compensated(nominal):
    # 5 N of Coulomb friction on the cart: plain TVLQR and the adaptive one without the
    # compensation end in a friction limit cycle beyond 0.1 rad; with it the balance holds.
    sc = validate_scenario({**nominal, "name": "friction", "cart_friction": 5.0})
    shipped = make_controller("tvlqr-adaptive", sc)
    with_comp = run_trial(shipped, sc, seed=0, trial=0)
    assert 3.0 < shipped.identified.cart_coulomb < 6.0
    without = ReplanningTVLQRController(shipped.trajectory, shipped.nominal.design,
                                        friction_compensation=False)
    assert with_comp.success and not run_trial(without, sc, seed=0, trial=0).success
    with pytest.raises(ValueError, match="AdaptiveSettings.friction_smoothing"):
        AdaptiveSettings(friction_smoothing=0.0)


def test_adaptive_tvlqr_is_deterministic_and_resets():
    sc = load_scenario("hard")
    controller = make_controller("tvlqr-adaptive", sc)
    first = run_trial(controller, sc, seed=0, trial=1)
    plan_cost = controller.plan.cost
    second = run_trial(controller, sc, seed=0, trial=1)
    assert first == second and controller.plan.cost == plan_cost


def test_adaptive_settings_are_checked(optimal, nominal):
    design = make_controller("tvlqr-adaptive", nominal).nominal.design
    # Too late for this t_f: only the controller knows the swing's length.
    with pytest.raises(ValueError, match="identify_at"):
        ReplanningTVLQRController(optimal, design,
                                  settings=AdaptiveSettings(identify_at=2.15, replan_lead=0.1))
    for field, bad in (("identify_at", 0.0), ("replan_lead", -0.1), ("replan_interval", 0.0),
                       ("friction_smoothing", float("nan")), ("identify_at", True),
                       ("replan_lead", "0.15")):
        with pytest.raises(ValueError, match=f"AdaptiveSettings.{field}"):
            AdaptiveSettings(**{field: bad})
    with pytest.raises(TypeError, match="AdaptiveSettings"):
        ReplanningTVLQRController(optimal, design, settings={"identify_at": 0.5})


def test_adaptive_settings_are_loaded_per_pendulum_and_can_be_replaced(nominal):
    shipped = make_controller("tvlqr-adaptive", nominal)
    assert shipped.settings == AdaptiveSettings.for_pendulum(shipped.params) == AdaptiveSettings()
    assert shipped.background_lead == pytest.approx(shipped.settings.replan_lead)
    later = ReplanningTVLQRController(shipped.trajectory, shipped.nominal.design,
                                      settings=replace(shipped.settings, identify_at=0.6,
                                                       replan_lead=0.2))
    assert (later.k_identify, later.k_switch) == (round(0.6 / later.dt), round(0.8 / later.dt))


def test_track_cli_reports_the_replan(tmp_path, capsys):
    import json

    from dip_swingup.cli import main

    out = tmp_path / "track.json"
    assert main(["track", "--scenario", "hard", "--seed", "1", "--controller", "tvlqr-adaptive",
                 "--json", str(out), "--plots", str(tmp_path)]) == 0
    summary = json.loads(out.read_text())
    assert summary["success"] and summary["diagnostics"]["event"] == "replanned"
    assert summary["diagnostics"]["switch_time"] == pytest.approx(0.65)
    assert summary["diagnostics"]["J_replanned_remainder"] > 0
    assert (tmp_path / "track_hard_tvlqr-adaptive.png").stat().st_size > 10_000
    assert "at 0.65 s: replanned" in capsys.readouterr().out


def test_the_default_cart_bound_gives_way_to_the_reference_it_re_plans(nominal):
    # A reference that passes closer to the end of the track than the default bound (90% of
    # it) left IPOPT to reshape it under that bound or fail at its iteration limit (a top-heavy
    # DIP on a short track: every re-plan failed, 470 ms each); the bound is widened to the
    # reference's reach, as the rig's is. The DIP's reference, on a track just longer than it.
    sc = validate_scenario({**nominal, "name": "perturbed", "param_scales": {"m2": 1.15}})
    shipped = make_controller("tvlqr-adaptive", sc)
    t_switch = shipped.k_switch * shipped.dt
    horizon = shipped.trajectory.tf - t_switch
    path = shifted_guess(shipped.trajectory, t_switch)(np.linspace(0.0, horizon, 50))[0][:, 0]
    reach = np.abs(path).max()
    short = replace(shipped.trajectory.params, track_half_length=reach / 0.95)
    controller = ReplanningTVLQRController(replace(shipped.trajectory, params=short),
                                           shipped.nominal.design)
    run_trial(controller, sc, seed=0, trial=0)
    assert controller.last_event == "replanned", controller.last_event
    assert 0.9 * short.track_half_length < reach
    assert controller.plan.settings["cart_limit"] == reach


def test_a_cart_bound_is_widened_only_as_far_as_it_must_be():
    from controllers.optimal.replan import widened_cart_limit

    path = np.array([0.1, -0.45, 0.3])
    assert widened_cart_limit(0.6, 0.2, path, 1.0) == 0.6  # as asked: nothing reaches it
    assert widened_cart_limit(0.4, 0.2, path, 1.0) == 0.45  # the path's reach
    assert widened_cart_limit(0.4, -0.7, path, 1.0) == 0.7  # the start's
    assert widened_cart_limit(0.4, 1.3, path, 1.0) == 1.0  # never beyond the track
