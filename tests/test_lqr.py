"""The backward Riccati recursion and the balance LQR."""

import control
import numpy as np
import pytest

from controllers.lqr import balance_lqr, discretize, finite_horizon_dlqr
from dip_env.model import wrap_angle_error
from controllers.tvlqr import default_weights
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
    Q, R = default_weights()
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
    Q, R = default_weights()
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
    Q, R = default_weights()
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
    Q, R = default_weights()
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
