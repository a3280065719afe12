"""The rig controller: its smoother, actuator model, disturbance filter, and closed loop."""

import json
from dataclasses import replace

import numpy as np
import pytest

from controllers.estimation.disturbance import DisturbanceKalmanEstimator
from controllers.estimation.latency import balance_delay_from_residuals, identified_latency
from controllers.estimation.smoothing import smoothed_states
from controllers.tracking.rig import RigController, RigSettings, actuator_forces
from controllers.tracking.tvlqr import design_tvlqr, with_balance
from dip_env.model import ChainDynamics, resolve_pendulum, upright_error
from dip_env.observation import observation_from_state
from dip_env.protocols import DeclaresBackgroundWork, ReportsDiagnostics
from dip_env.bench import load_scenario, run_trial, trial_pulse, trial_scenario, validate_scenario
from dip_swingup.catalog import CONTROLLERS, make_controller


def test_savitzky_golay_states_are_exact_for_a_quadratic_and_unwrap_the_angles():
    dt = 0.005
    t = np.arange(60) * dt
    x = 0.1 + 0.4 * t - 2.0 * t ** 2
    th = 3.0 + 5.0 * t + 3.0 * t ** 2  # crosses pi: the wrapped samples jump by 2 pi
    wrapped = (th + np.pi) % (2 * np.pi) - np.pi
    states = smoothed_states(np.column_stack([x, wrapped, -th]), dt)
    assert np.allclose(states[:, 0], x, atol=1e-12)
    assert np.allclose(states[:, 1] - states[0, 1] + th[0], th, atol=1e-9)
    assert np.allclose(states[:, 3], 0.4 - 4.0 * t, atol=1e-9)
    assert np.allclose(states[:, 4], 5.0 + 6.0 * t, atol=1e-8)
    assert np.allclose(states[:, 5], -(5.0 + 6.0 * t), atol=1e-8)


def test_savitzky_golay_states_average_quantisation_better_than_a_backward_difference():
    dt, q = 0.005, 0.0031
    t = np.arange(200) * dt
    th = 0.8 * np.sin(4 * t)
    measured = np.round(th / q) * q
    states = smoothed_states(np.column_stack([np.zeros_like(t), measured]), dt)
    true_rate = 3.2 * np.cos(4 * t)
    smooth_err = np.sqrt(np.mean((states[5:-5, 3] - true_rate[5:-5]) ** 2))
    diff_err = np.sqrt(np.mean((np.diff(measured)[4:-5] / dt - true_rate[5:-5]) ** 2))
    assert smooth_err < 0.25 * diff_err


@pytest.mark.parametrize("kwargs, match", [({"window": 8}, "odd"), ({"order": 0}, "order"),
                                           ({"window": 3, "order": 3}, "odd")])
def test_smoothed_states_refuse_bad_windows(kwargs, match):
    with pytest.raises(ValueError, match=match):
        smoothed_states(np.zeros((30, 3)), 0.005, **kwargs)
    with pytest.raises(ValueError, match="fewer"):
        smoothed_states(np.zeros((5, 3)), 0.005)


def test_actuator_forces_delay_and_lag_agree_with_the_exponential_response():
    dt, lag = 0.005, 0.008
    commands = np.array([10.0, 10.0, 10.0, -5.0, -5.0, 0.0])
    held, final = actuator_forces(commands, 2, 0.0, dt)
    assert held.tolist() == [0.0, 0.0, 10.0, 10.0, 10.0, -5.0] and final == -5.0
    mean, final = actuator_forces(commands, 0, lag, dt)
    # A first-order lag from zero under a held step: f = c (1 - exp(-s / lag)).
    s = np.linspace(0.0, dt, 20001)
    first = np.trapezoid(10.0 * (1 - np.exp(-s / lag)), s) / dt
    assert mean[0] == pytest.approx(first, rel=1e-8)
    f = 0.0
    for c in commands:
        f = c + (f - c) * np.exp(-dt / lag)
    assert final == pytest.approx(f, rel=1e-12)
    with pytest.raises(ValueError, match="delay_steps"):
        actuator_forces(commands, -1, lag, dt)
    with pytest.raises(ValueError, match="lag"):
        actuator_forces(commands, 0, -0.1, dt)


@pytest.fixture(scope="module")
def design(optimal):
    return design_tvlqr(optimal, dt=0.005)


def test_with_balance_of_the_same_weights_reproduces_the_design(design, optimal):
    same = with_balance(design, ChainDynamics(optimal.params), design.Q, design.R)
    assert np.allclose(same.K, design.K, rtol=1e-9, atol=1e-9)
    assert np.allclose(same.balance.K, design.balance.K, rtol=1e-9)


def test_a_design_with_balance_weights_is_the_design_handed_to_that_balance(design, optimal):
    """One Riccati sweep instead of two, as the re-planning controllers design in mid-swing."""
    weights = (np.diag([40.0, 900.0, 900.0, 2.0, 10.0, 10.0]), 0.02)
    dynamics = ChainDynamics(optimal.params)
    once = design_tvlqr(optimal, dt=0.005, dynamics=dynamics, balance_weights=weights)
    twice = with_balance(design_tvlqr(optimal, dt=0.005, dynamics=dynamics), dynamics, *weights)
    for name in ("K", "S", "Ad", "Bd", "u_ref", "Q"):
        np.testing.assert_array_equal(getattr(once, name), getattr(twice, name))
    np.testing.assert_array_equal(once.balance.K, twice.balance.K)
    np.testing.assert_array_equal(once.balance.S, twice.balance.S)
    assert once.R == twice.R == design.R
    assert not np.allclose(once.balance.K, design.balance.K, rtol=1e-3)


def test_design_substeps_default_is_the_old_design_and_fewer_are_close(design, optimal):
    explicit = design_tvlqr(optimal, dt=0.005, substeps=10)
    assert np.array_equal(explicit.K, design.K) and np.array_equal(explicit.Ad, design.Ad)
    coarse = design_tvlqr(optimal, dt=0.005, substeps=4)
    assert np.max(np.abs(coarse.Ad - design.Ad)) < 1e-6
    with pytest.raises(ValueError, match="substeps"):
        design_tvlqr(optimal, dt=0.005, substeps=0)


def test_the_filter_finds_a_constant_cart_force_from_positions(design):
    """On the sampled upright linearisation with a hidden 3 N force, from noisy positions."""
    rng = np.random.default_rng(3)
    b = design.balance
    est = DisturbanceKalmanEstimator(design, position_std=1e-3, quantization=0.0015,
                                     accel_std=30.0, disturbance_std=100.0)
    k0 = design.steps  # after t_f: the filter runs on the upright linearisation
    e = np.array([0.0, 0.02, -0.01, 0.0, 0.0, 0.0])
    found = []
    for k in range(k0, k0 + 400):
        y = e + np.concatenate([rng.normal(0, 1e-3, 3), np.zeros(3)])
        e_hat = est.update(k, y)
        du = -float(b.K @ e_hat) - est.disturbance
        est.command(k, du)
        e = b.Ad @ e + b.Bd[:, 0] * (du + 3.0)
        found.append(est.disturbance)
    # The fast observer passes encoder noise on to d; its mean over the last second is 3 N.
    assert np.mean(found[200:]) == pytest.approx(3.0, abs=0.5)
    assert np.abs(e[1:3]).max() < 5e-3  # the compensated loop holds the links upright


@pytest.mark.parametrize("changes, rig, match", [
    ({"replan": {"cart_limit": 1.2}}, {}, "cart_limit"),
    ({"replan": {"identify_at": (0.5, 0.6)}}, {}, "previous switch"),
    ({"replan": {"lead": 0.001}}, {}, "lead"),
    ({"replan": {"interval": 0.1}}, {}, "ReplanSettings.interval must be at most 1/20"),
    ({}, {"force_lag": -0.01}, "force_lag"),
    ({}, {"delay_steps": 1.5}, "delay_steps"),
])
def test_rig_controller_refuses_settings_that_do_not_fit_the_swing_or_rig(optimal, design,
                                                                          changes, rig, match):
    with pytest.raises(ValueError, match=match):
        RigController(optimal, design, RigSettings().replaced(changes), **rig)


@pytest.fixture(scope="module")
def lab():
    # The paper's reference, on which the trials below were picked.
    return validate_scenario({**load_scenario("lab"), "winding": "paper"})


def test_catalog_entry(lab):
    info = {c.name: c for c in CONTROLLERS}["tvlqr-rig"]
    assert info.reads == ("encoders",)
    controller = make_controller("tvlqr-rig", lab)
    assert isinstance(controller, RigController)
    assert isinstance(controller, DeclaresBackgroundWork) and isinstance(controller, ReportsDiagnostics)
    # Designed for the family's middle: 5 ms delay and a 5 ms lag, one period each.
    assert controller.delay_steps == 1 and controller.tracker_delay == 2


def test_the_rate_entries_of_the_observation_are_never_read(lab):
    a, b = make_controller("tvlqr-rig", lab), make_controller("tvlqr-rig", lab)
    a.reset(), b.reset()
    rng = np.random.default_rng(0)
    trajectory = a.trajectory
    for k in range(60):
        x = trajectory.state(k * a.dt) + rng.normal(0, 1e-3, 6)
        obs = np.concatenate([[x[0]], np.sin(x[1:3]), np.cos(x[1:3]), x[3:]])
        garbage = obs.copy()
        garbage[5:] = rng.normal(0, 50, 3)
        assert a.act(k * a.dt, obs) == b.act(k * a.dt, garbage)


def test_a_lab_trial_that_the_adaptive_controller_loses(lab):
    """Trial 19 of run seed 1000: tvlqr-adaptive, reading differenced rates, runs off the track."""
    adaptive = run_trial(make_controller("tvlqr-adaptive", lab), lab, 1000, 19)
    assert not adaptive.success and adaptive.terminated
    rig = make_controller("tvlqr-rig", lab)
    record = []
    result = run_trial(rig, lab, 1000, 19, record=record)
    assert result.success
    d = rig.diagnostics()
    # The DIP's rig controller re-plans twice (its rig.yaml), each switch a lead later.
    replan = rig.settings.replan
    assert len(replan.identify_at) == 2 and d["events"] == ["replanned", "replanned"]
    # Both, and the balance's delay identification after the catch, were timed.
    assert len(d["replan_seconds"]) == 3 and min(d["replan_seconds"]) > 0
    assert d["switch_times"] == pytest.approx([t + replan.lead for t in replan.identify_at])
    json.dumps(d, allow_nan=False)
    # After the swing-up the balance holds well inside the success tolerance.
    states = np.array([x for _, x, _ in record])
    tail = upright_error(states[-400:, 1:3]).max(axis=1)
    assert np.sqrt(np.mean(tail ** 2)) < 0.03


def test_the_default_replans_fit_the_swing():
    dip, tip = resolve_pendulum("dip"), resolve_pendulum("tip")
    assert RigSettings.for_pendulum(dip, tf=2.2, dt=0.005).replan.identify_at == (0.5, 1.1)
    # A swing too short for the second switch keeps the first; the triple keeps the single one.
    assert RigSettings.for_pendulum(dip, tf=1.3, dt=0.005).replan.identify_at == (0.5,)
    assert RigSettings.for_pendulum(tip, tf=2.5, dt=0.005).replan.identify_at == (0.5,)
    # None fits: the first is kept, and the controller refuses it.
    assert RigSettings.for_pendulum(dip, tf=0.7, dt=0.005).replan.identify_at == (0.5,)


def test_a_push_in_the_identification_record_is_taken_out():
    """Trial 35 of run seed 1000 on lab with the push early: -12.2 N at 0.21-0.26 s."""
    lab = validate_scenario(load_scenario("lab"))
    early = validate_scenario({**lab, "name": "lab-early-push", "pulse_window": [0.2, 0.45]})
    force, start, _ = trial_pulse(trial_scenario(early, 1000, 35), 1000, 35)
    first = RigSettings().replan.identify_at
    assert start < first[0] - 0.05
    shipped = make_controller("tvlqr-rig", lab)
    assert shipped.settings.replan.push_duration == 0.05
    # One re-plan, from the record with the push in it (the second one would dilute it).
    once = shipped.settings.replaced({"replan": {"identify_at": first}})
    rig = shipped.with_settings(once)
    blind = shipped.with_settings(once.replaced({"replan": {"push_duration": None}}))
    assert run_trial(rig, early, 1000, 35).success
    assert not run_trial(blind, early, 1000, 35).success
    [(found, found_start, _)] = rig.diagnostics()["pushes"]
    assert blind.diagnostics()["pushes"] == []
    assert np.sign(found) == np.sign(force) and abs(found - force) < 0.3 * abs(force)
    assert abs(found_start - start) < 0.02


def test_the_catalog_filter_takes_its_noise_from_the_rigs_encoders():
    """Measurement variance noise^2 + q^2/12 of the family's middle, per encoder."""
    harsh = validate_scenario(load_scenario("harsh"))
    rig = make_controller("tvlqr-rig", harsh)
    est = rig._plan.tracker.estimator
    pos = np.array([0.0015, 0.0025, 0.0025])
    q = np.array([0.00125, 0.0046, 0.0046])
    assert np.allclose(np.diag(est._V), pos ** 2 + q ** 2 / 12, rtol=1e-12)
    # The DIP's tuned balance: designed with the delay and lag, a quieter filter after t_f.
    s = rig.settings.balance
    assert s.actuator and s.filter_lag and s.accel_std == 5.0
    bal = rig._plan.actuated
    assert bal.delay_steps == 2 and bal.lag == pytest.approx(0.0115)
    assert np.trace(est._W_balance[:6, :6]) < np.trace(est._W[:6, :6])


def test_the_balance_settings_leave_the_swing_alone_and_hold_the_upright():
    """Before t_f the forces are the plain controller's; after it the actuated law holds."""
    scenario = validate_scenario({"tf": 2.2, "control_period": 0.005, "delay": 0.01,
                                  "force_lag": 0.01, "winding": "paper"})
    plain = make_controller("tvlqr-rig", scenario)
    settings = plain.settings.replaced({"balance": {"friction": 0.5}})
    tuned = plain.with_settings(settings)
    plain = plain.with_settings(settings.replaced(
        {"balance": {"actuator": False, "filter_lag": False, "delay": None, "accel_std": None,
                     "friction": 0.0}}))
    assert tuned._plan.actuated is not None and plain._plan.actuated is None
    records = []
    for controller in (plain, tuned):
        record = []
        assert run_trial(controller, scenario, 1000, 0, record=record).success
        records.append(record)
    swing = int(round(2.2 / 0.005))
    forces = np.array([[f for *_, f in r] for r in records])
    assert np.array_equal(forces[0, :swing], forces[1, :swing])
    assert not np.allclose(forces[0, swing + 5:], forces[1, swing + 5:])
    with pytest.raises(ValueError, match="friction needs BalanceSettings.actuator"):
        replace(RigSettings().balance, friction=1.0)


def _upright_scenario(**knobs):
    return validate_scenario({"tf": 2.2, "control_period": 0.005, "delay": 0.01,
                              "force_lag": 0.01, "winding": "paper", **knobs})


def test_the_dither_moves_the_cart_as_its_amplitude_would_directly_and_only_after_t_f():
    """With the same observations, the dithered commands differ by a 50 Hz square wave whose
    lagged force swings the cart's momentum by as much as an 8 N square applied directly."""
    scenario = _upright_scenario()
    base = make_controller("tvlqr-rig", scenario)
    # Without the filter nothing the controller is told feeds back: the observations alone
    # set the tracking command, so the difference is the dither itself.
    settings = base.settings.replaced({"estimation": {"filter": False,
                                                      "disturbance_compensation": False}})
    quiet = base.with_settings(settings.replaced({"dither": {"amplitude": 0.0}}))
    dithered = base.with_settings(settings.replaced({"dither": {"amplitude": 8.0}}))
    rng = np.random.default_rng(3)
    dt, steps = 0.005, int(round(3.0 / 0.005))
    diff = []
    for k in range(steps):
        x = base.trajectory.state(min(k * dt, 2.2)) + rng.normal(0, 1e-3, 6)
        obs = observation_from_state(x, 2)
        diff.append(dithered.act(k * dt, obs) - quiet.act(k * dt, obs))
    diff = np.array(diff)
    swing = int(round(2.2 / dt))
    assert np.all(diff[:swing] == 0.0)
    command = abs(diff[swing])
    assert command > 8.0
    assert np.allclose(diff[swing:], command * np.resize([1.0, 1.0, -1.0, -1.0], steps - swing),
                       rtol=1e-9)
    # The square through the 10 ms lag, integrated finely: in steady state its impulse swings
    # by 8 N times the 10 ms half period, as the direct 8 N square's does.
    h = 1e-5
    square = np.repeat(diff[swing:], int(round(dt / h)))
    force, f = np.empty_like(square), 0.0
    for i, c in enumerate(square):
        f = c + (f - c) * np.exp(-h / 0.01)
        force[i] = f
    impulse = np.cumsum(force[-int(round(0.1 / h)):]) * h
    assert np.ptp(impulse) == pytest.approx(8.0 * 2 * dt, rel=2e-3)


def test_the_dither_ends_the_joint_friction_limit_cycle():
    """Coulomb friction in the joints alone holds the undithered balance in a cycle of a few
    hundredths of a radian; the shipped dither brings it below a hundredth."""
    scenario = _upright_scenario(joint_friction=0.009, winding="best")
    shipped = make_controller("tvlqr-rig", scenario)
    assert shipped.settings.dither.amplitude == 10.0
    undithered = shipped.with_settings(shipped.settings.replaced({"dither": {"amplitude": 0.0}}))
    cycle = run_trial(undithered, scenario, 1000, 0)
    still = run_trial(shipped, scenario, 1000, 0)
    assert still.success
    assert cycle.residual_rms > 0.02
    assert still.residual_rms < 0.01


def test_the_identified_latency_is_the_vertex_of_the_residuals_parabola():
    residuals = {d: 0.05 + 0.01 * (d - 1.3) ** 2 for d in range(5)}
    assert identified_latency(residuals) == pytest.approx(1.3, abs=1e-12)
    # No neighbour on one side: the best whole delay.
    assert identified_latency({0: 0.05, 1: 0.06, 2: 0.08}) == 0.0
    assert identified_latency({2: 0.05}) == 2.0


def test_the_balance_shortens_its_delay_and_lengthens_it_only_for_a_gross_mismatch():
    def parabola(centre, tried=range(7)):
        return {d: 0.05 + 0.01 * (d - centre) ** 2 for d in tried}
    assumed = 3
    # The assumed delay, or up to a period longer: kept (None).
    assert balance_delay_from_residuals(parabola(3.4), assumed, mismatch=2) is None
    assert balance_delay_from_residuals(parabola(3.9), assumed, mismatch=2) is None
    # Shorter: the identified delay.
    assert balance_delay_from_residuals(parabola(2.2), assumed, mismatch=2) == 2
    assert balance_delay_from_residuals(parabola(1.2), assumed, mismatch=2) == 1
    assert balance_delay_from_residuals(parabola(-0.4), assumed, mismatch=2) == 0
    # Two or more periods longer: a period short of it (an over-estimate destabilises more).
    mismatch = RigSettings().balance.delay_mismatch
    longer = assumed + mismatch
    assert balance_delay_from_residuals(parabola(longer + 0.1), assumed, mismatch=mismatch) \
        == longer - 1
    assert balance_delay_from_residuals(parabola(longer + 0.1), assumed, mismatch=3) is None
    # Still falling at the longest delay tried: not a delay error, so kept.
    assert balance_delay_from_residuals(parabola(9.0), assumed, mismatch=mismatch) is None


def test_a_delay_assumed_two_periods_too_long_is_identified_after_the_catch():
    """Trial 0 of run seed 1000 on lab without delay, the controller assuming 10 ms: with
    the delay it balances with fixed, the balance fails; identified, it switches to none."""
    lab = validate_scenario(load_scenario("lab"))
    shipped = make_controller("tvlqr-rig", validate_scenario({**lab, "delay": 0.01}))
    assert shipped.delay_steps == 2 and shipped.settings.balance.delay == "identified"
    fixed = shipped.with_settings(shipped.settings.replaced({"balance": {"delay": None}}))
    no_delay = validate_scenario({**lab, "name": "lab-no-delay", "delay": 0.0})
    assert not run_trial(fixed, no_delay, 1000, 0).success
    assert fixed.diagnostics()["balance_delay"] == 2 and fixed.delay_residuals is None
    assert run_trial(shipped, no_delay, 1000, 0).success
    d = shipped.diagnostics()
    assert d["balance_delay"] == 0 and shipped._plan.actuated.delay_steps == 0
    residuals = shipped.delay_residuals
    assert sorted(residuals) == list(range(0, 2 + 3 + 1))
    assert min(residuals, key=residuals.get) == 0
    # One more background computation, a lead before its switch.
    assert len(d["replan_seconds"]) == len(shipped.settings.replan.identify_at) + 1
    json.dumps(d, allow_nan=False)
    after = shipped.settings.balance.delay_after + shipped.settings.replan.lead
    assert after < lab["hold_seconds"] - lab["success_window"]


def test_an_identification_without_a_physical_realisation_keeps_the_plan(lab, monkeypatch):
    """A fit whose lumped parameters no physical pendulum has (here a negative inertia) is
    rejected like one identify_lumped refuses: the episode goes on with the plan it has."""
    import controllers.tracking.rig.controller as rig_module

    real = rig_module.identify_lumped

    def unphysical(*args, **kwargs):
        result = real(*args, **kwargs)
        theta = np.array(result.theta, float)
        theta[1 + 2 * 2] = -1.0  # the lumped inertia of link 1: I_1 + m_1 a_1^2 + l_1^2 m_2 < 0
        return replace(result, theta=theta)

    monkeypatch.setattr(rig_module, "identify_lumped", unphysical)
    rig = make_controller("tvlqr-rig", lab)
    run_trial(rig, lab, 1000, 19)
    events = rig.diagnostics()["events"]
    assert len(events) == 2
    assert all(e.startswith("identification rejected: the lumped parameters have no physical")
               for e in events)
