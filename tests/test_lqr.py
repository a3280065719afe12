"""The backward Riccati recursion and the balance LQR."""

import control
import numpy as np
import pytest

from controllers.tracking.lqr import actuated_balance_lqr, balance_lqr, discretize, finite_horizon_dlqr
from dip_env.model import wrap_angle_error
from controllers.tracking.tvlqr import TVLQRSettings
from dip_env.model import ChainDynamics

DT = 0.01


@pytest.fixture(scope="module")
def upright():
    dyn = ChainDynamics()
    A, B = dyn.jacobians(dyn.upright_state, 0.0)
    return dyn, A, B


def test_long_horizon_recursion_converges_to_dlqr(upright):
    _, A, B = upright
    Ad, Bd = discretize(A, B, DT)
    Q, R = TVLQRSettings().weights(2)
    Qd, Rd = Q * DT, np.array([[R * DT]])
    steps = 3000
    K, S = finite_horizon_dlqr(np.repeat(Ad[None], steps, 0), np.repeat(Bd[None], steps, 0),
                               Qd, Rd, np.zeros_like(Q))
    K_ref, S_ref, _ = control.dlqr(Ad, Bd, Qd, Rd)
    assert np.allclose(S[0], S_ref, rtol=1e-8, atol=1e-8 * np.abs(S_ref).max())
    assert np.allclose(K[0], K_ref, rtol=1e-8, atol=1e-8 * np.abs(K_ref).max())
    # Far from the horizon the gains are stationary; near it they differ.
    assert not np.allclose(K[-1], K_ref, rtol=1e-2)


def test_discrete_lqr_matches_continuous_lqr_as_dt_shrinks(upright):
    _, A, B = upright
    Q, R = TVLQRSettings().weights(2)
    K_c, _, _ = control.lqr(A, B.reshape(-1, 1), Q, R)
    gaps = []
    for dt in (1e-4, 1e-5):
        Ad, Bd = discretize(A, B, dt)
        K_d, _, _ = control.dlqr(Ad, Bd, Q * dt, np.array([[R * dt]]))
        gaps.append(np.abs(K_d - K_c).max() / np.abs(K_c).max())
    # The sampled design converges to the continuous one at first order in dt.
    assert gaps[1] < 1e-3
    assert 8 < gaps[0] / gaps[1] < 12


def test_closed_loop_cost_equals_quadratic_form(upright):
    """As dm_control's lqr_test: the realised cost of the linear loop is x0' S x0."""
    dyn, _, _ = upright
    Q, R = TVLQRSettings().weights(2)
    bal = balance_lqr(dyn, Q, R, DT)
    rng = np.random.default_rng(0)
    e = rng.normal(scale=0.02, size=dyn.n_state)
    expected = e @ bal.S @ e
    cost = 0.0
    for _ in range(5000):
        du = -bal.K @ e
        cost += (e @ Q @ e + R * du ** 2) * DT
        e = bal.Ad @ e + bal.Bd[:, 0] * du
    assert cost == pytest.approx(expected, rel=1e-9)
    assert np.all(np.abs(bal.closed_loop_poles) < 1.0)


def test_balance_lqr_stabilises_the_nonlinear_model_near_upright(upright):
    """Near the upright the nonlinear closed loop follows the designed linear one and decays."""
    dyn, _, _ = upright
    Q, R = TVLQRSettings().weights(2)
    bal = balance_lqr(dyn, Q, R, DT)
    from scipy.integrate import solve_ivp

    e0 = np.array([0.02, 0.01, -0.01, 0.0, 0.0, 0.0])
    x, e_lin = dyn.upright_state + e0, e0.copy()
    A_cl = bal.Ad - bal.Bd @ bal.K[None, :]
    worst = 0.0
    for _ in range(500):
        u = bal(x)
        x = solve_ivp(lambda t, s: dyn.f(s, u), (0, DT), x, rtol=1e-10, atol=1e-12).y[:, -1]
        e_lin = A_cl @ e_lin
        worst = max(worst, np.abs(wrap_angle_error(x - dyn.upright_state, dyn.n_dof) - e_lin).max())
    e_end = wrap_angle_error(x - dyn.upright_state, dyn.n_dof)
    assert worst < 0.02 * np.abs(e0).max()
    assert np.abs(e_end).max() < 0.5 * np.abs(e0).max()


def test_wrap_angle_error_wraps_only_angles():
    e = wrap_angle_error(np.array([7.0, 2 * np.pi + 0.1, -2 * np.pi - 0.1, 7.0, 7.0, 7.0]), 3)
    assert np.allclose(e, [7.0, 0.1, -0.1, 7.0, 7.0, 7.0])


def test_actuated_balance_without_delay_or_lag_is_the_plain_balance(upright):
    dyn, _, _ = upright
    Q, R = TVLQRSettings().weights(2)
    plain = balance_lqr(dyn, Q, R, 0.005)
    actuated = actuated_balance_lqr(dyn, Q, R, 0.005)
    assert actuated.K.shape == plain.K.shape and not actuated.memory
    assert np.allclose(actuated.K, plain.K, rtol=1e-10, atol=1e-10)
    assert np.allclose(actuated.S, plain.S, rtol=1e-10, atol=1e-10 * np.abs(plain.S).max())
    e = np.array([0.01, 0.02, -0.01, 0.0, 0.1, 0.0])
    assert actuated.command(e, 5.0, []) == pytest.approx(plain(plain.x_eq + e), rel=1e-10)


def test_actuated_balance_state_holds_the_commands_in_flight_and_the_lag(upright):
    dyn, _, _ = upright
    Q, R = TVLQRSettings().weights(2)
    bal = actuated_balance_lqr(dyn, Q, R, 0.005, delay_steps=2, lag=0.0115)
    assert bal.K.shape == (6 + 1 + 2,) and bal.n_lag == 1
    assert np.abs(bal.closed_loop_poles).max() < 1
    # The model: a held command reaches the lagged force after the delay, then rises as
    # 1 - exp(-t / lag).
    z = np.zeros(9)
    forces = []
    for _ in range(6):
        z = bal.Ad @ z + bal.Bd[:, 0] * 1.0
        forces.append(z[6])
    a = np.exp(-0.005 / 0.0115)
    assert forces[:2] == [0.0, 0.0]
    assert np.allclose(forces[2:], 1 - a ** np.arange(1, 5), rtol=1e-10)
    with pytest.raises(ValueError, match="in flight"):
        bal.command(np.zeros(6), 0.0, [0.0])
    with pytest.raises(ValueError, match="delay_steps"):
        actuated_balance_lqr(dyn, Q, R, 0.005, delay_steps=-1)


def test_a_command_rate_cost_lowers_the_gains_and_vanishes_when_loose(upright):
    dyn, _, _ = upright
    Q, R = TVLQRSettings().weights(2)
    free = actuated_balance_lqr(dyn, Q, R, 0.005, delay_steps=1, lag=0.005)
    loose = actuated_balance_lqr(dyn, Q, R, 0.005, delay_steps=1, lag=0.005, command_rate=1e7)
    tight = actuated_balance_lqr(dyn, Q, R, 0.005, delay_steps=1, lag=0.005, command_rate=300.0)
    assert np.allclose(loose.K, free.K, rtol=1e-4)
    assert np.all(np.abs(tight.K[:3]) < np.abs(free.K[:3]))
    # Without a delay the last command is one more state.
    memory = actuated_balance_lqr(dyn, Q, R, 0.005, command_rate=300.0)
    assert memory.memory and memory.K.shape == (7,)
    with pytest.raises(ValueError, match="command_rate"):
        actuated_balance_lqr(dyn, Q, R, 0.005, command_rate=0.0)


@pytest.mark.parametrize("n", [4, 6, 8])
def test_the_compiled_riccati_sweep_gives_the_loop_s_gains(n):
    """The re-plans' compiled sweep is the same recursion: gains and costs to rounding."""
    rng = np.random.default_rng(n)
    steps = 57
    Ad = np.eye(n) + 0.02 * rng.normal(size=(steps, n, n))
    Bd = 0.02 * rng.normal(size=(steps, n, 1))
    Q, R = 0.01 * np.eye(n), np.array([[0.005]])
    S_final = np.diag(rng.uniform(1.0, 3.0, n))
    K, S = finite_horizon_dlqr(Ad, Bd, Q, R, S_final)
    K_c, S_c = finite_horizon_dlqr(Ad, Bd, Q, R, S_final, compiled=True)
    assert K_c.shape == K.shape and S_c.shape == S.shape
    assert np.max(np.abs(K_c - K)) <= 1e-12 * np.max(np.abs(K))
    assert np.max(np.abs(S_c - S)) <= 1e-12 * np.max(np.abs(S))
    assert np.array_equal(S_c[-1], S_final)
    # Two inputs have no compiled sweep: the loop's own bits.
    Bd2 = 0.02 * rng.normal(size=(steps, n, 2))
    K2, S2 = finite_horizon_dlqr(Ad, Bd2, Q, np.eye(2), S_final)
    K2_c, S2_c = finite_horizon_dlqr(Ad, Bd2, Q, np.eye(2), S_final, compiled=True)
    assert np.array_equal(K2, K2_c) and np.array_equal(S2, S2_c)
