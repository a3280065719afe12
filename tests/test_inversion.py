"""Graichen's inversion-based swing-up: boundary conditions, force consistency, the paper's figures."""

import numpy as np
import pytest

from controllers.optimal.inversion import InversionProblem, cart_basis, solve_inversion
from dip_env.model import ChainDynamics, PendulumParams

#: The paper's Section 4 claims at t_f = 2.2 s (compared against, never used as input).
PAPER_P = (-0.1014, -0.1865, 0.0924, 0.1355)
PAPER_J_INVERSION = 188.54
PAPER_CART_RANGE = 0.688


@pytest.fixture(scope="module")
def inversion_22():
    return solve_inversion(2.2)


def test_paper_parameters_reproduced(inversion_22):
    p = np.array(inversion_22.extra["p_inversion"])
    assert np.all(np.abs(p - PAPER_P) <= 0.5e-4 + 1e-12), p
    assert inversion_22.settings["start"] == "monotone"


def test_paper_effort_and_cart_travel(inversion_22):
    # The paper prints J to two decimals and the travel to three.
    assert inversion_22.cost == pytest.approx(PAPER_J_INVERSION, abs=0.01)
    assert inversion_22.cart_range == pytest.approx(PAPER_CART_RANGE, abs=0.0015)
    assert 45.0 < inversion_22.max_force < 55.0


def test_boundary_conditions(inversion_22):
    dyn = ChainDynamics(inversion_22.params)
    np.testing.assert_allclose(inversion_22.state(0.0), dyn.hanging_state, atol=1e-8)
    np.testing.assert_allclose(inversion_22.state(2.2), dyn.upright_state, atol=1e-8)


def test_force_realises_the_motion_through_the_full_dynamics(inversion_22):
    # Feeding the computed cart force into the full model (cart mass included)
    # must give back the prescribed cart acceleration and the links' accelerations.
    dyn = ChainDynamics(inversion_22.params)
    xdot = dyn.f(inversion_22.x.T, inversion_22.u).T
    np.testing.assert_allclose(xdot, inversion_22.x_dot, atol=1e-8 * np.abs(xdot).max())


def test_cart_basis_meets_cart_boundary_conditions():
    for n_params in (2, 4, 6):
        for d in (0, 1):
            ends = cart_basis([0.0, 1.7], 1.7, n_params, derivative=d)
            np.testing.assert_allclose(ends, 0.0, atol=1e-12)
    # Derivative consistency by central differences.
    t = np.linspace(0.1, 1.6, 7)
    eps = 1e-6
    for d in (0, 1):
        fd = (cart_basis(t + eps, 1.7, 4, d) - cart_basis(t - eps, 1.7, 4, d)) / (2 * eps)
        np.testing.assert_allclose(fd, cart_basis(t, 1.7, 4, d + 1), rtol=1e-6, atol=1e-6)


def test_single_pendulum_inversion():
    params = PendulumParams(link_masses=(0.853,), com_distances=(0.215,), joint_distances=(),
                            inertias=(0.013,), joint_damping=(0.005,))
    tr = solve_inversion(2.0, params)
    assert len(tr.extra["p_inversion"]) == 2
    np.testing.assert_allclose(tr.state(2.0), [0.0, np.pi, 0.0, 0.0], atol=1e-8)


@pytest.mark.parametrize("tf", [1.8, 2.8])
def test_converges_across_swing_up_times(tf):
    tr = solve_inversion(tf)
    dyn = ChainDynamics(tr.params)
    np.testing.assert_allclose(tr.state(tf), dyn.upright_state, atol=1e-8)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_swing_up_time(bad):
    with pytest.raises(ValueError, match="tf"):
        solve_inversion(bad)


def test_bad_guess_kind():
    with pytest.raises(ValueError, match="kind"):
        InversionProblem().generic_guess(2.2, "sideways")
