"""The triple pendulum (N = 3, the shipped ``tip``): the necessary conditions along one
solved swing-up, and TVLQR swinging it up in MuJoCo.

The swing-up is the tracking reference of the ``tip-nominal`` and ``tip-realistic``
scenarios (their t_f and winding), as the catalog solves it: a refinement by the indirect solver of the stored
extremal of the triple's library (``controllers/optimal/extremals/tip.npz``, written by
``benchmarks/tip_swingups.py``), about a second, where the cold starts take half a
minute for N = 3 and miss the cheap extremals of some windings.
"""

import warnings

import numpy as np
import pytest

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import solve_direct
from controllers.optimal.indirect import IndirectProblem
from controllers.optimal.winding import end_state
from dip_env.model import ChainDynamics
from dip_env.model.pendulums import load_pendulum
from dip_env.bench import load_scenario, run_trial, validate_scenario
from dip_swingup.catalog import make_controller, reference_trajectory, resolve_winding

TIP = load_pendulum("tip")


@pytest.fixture(scope="module")
def tip_scenario():
    """``tip-nominal``: no imperfections, tip-realistic's t_f and the winding chosen there."""
    nominal, realistic = load_scenario("tip-nominal"), load_scenario("tip-realistic")
    chosen = resolve_winding(realistic)["winding"]
    assert (nominal["tf"], nominal["winding"]) == (realistic["tf"], chosen)
    return nominal


@pytest.fixture(scope="module")
def optimum(tip_scenario):
    winding = tip_scenario["winding"]
    return reference_trajectory("optimal", tip_scenario["tf"], TIP,
                                None if winding is None else tuple(winding))


@pytest.fixture(scope="module")
def problem():
    return IndirectProblem(TIP)


@pytest.fixture(scope="module")
def direct(optimum):
    """The direct transcription seeded from the optimum, on 200 and 400 intervals."""
    return {k: solve_direct(optimum.tf, TIP, guess=optimum, n_intervals=k,
                            winding=optimum.extra["winding"]) for k in (200, 400)}


def _z(tr, t):
    return np.vstack([tr.state(t).T, tr.costate_at(t).T])


def test_boundary_conditions(optimum, tip_scenario):
    assert optimum.params == TIP and optimum.method == "indirect"
    winding = tip_scenario["winding"] or [1, 1, 1]
    assert optimum.extra["winding"] == list(winding)
    np.testing.assert_allclose(optimum.x[0], ChainDynamics(TIP).hanging_state, atol=1e-8)
    np.testing.assert_allclose(optimum.x[-1], end_state(3, winding), atol=1e-8)
    assert optimum.max_residual <= 1e-6


def test_stationarity_against_the_direct_control(optimum, problem, direct):
    # dH/du = u + lambda' B(x) with the direct method's control, which never imposed
    # the condition, along the indirect states and costates. The triple's swing has
    # faster phases than the DIP's, so the direct control carries a larger
    # discretisation error (1.5% of the peak force at 200 intervals, 0.3% at 400); the
    # residual must be within 1% at 400 and shrink with the mesh, as an error of the
    # discretisation does and a wrong costate would not.
    t = np.linspace(0.0, optimum.tf, 301)
    z = _z(optimum, t)
    worst = {k: np.max(np.abs(problem.dH_du(z, d.control(t)))) for k, d in direct.items()}
    scale = np.max(np.abs(direct[400].control(t)))
    assert worst[400] < 1e-2 * scale
    assert worst[400] < 0.5 * worst[200]


def test_hamiltonian_constant(optimum, problem):
    t = np.linspace(0.0, optimum.tf, 1001)
    H = problem.hamiltonian(_z(optimum, t))
    assert np.ptp(H) < 1e-4 * np.max(np.abs(H))


def test_cost_matches_direct_transcription(optimum, direct):
    # A minimum, not a saddle: the direct method seeded from it does not descend
    # beyond its discretisation error, which falls with the mesh.
    assert direct[400].cost == pytest.approx(optimum.cost, rel=1e-5)
    assert direct[200].cost == pytest.approx(optimum.cost, rel=1e-4)


def test_tvlqr_swings_up_and_holds_the_triple(tip_scenario, optimum):
    controller = make_controller("tvlqr", tip_scenario)
    # The catalog's cached reference, handed out as a copy.
    assert controller.trajectory is not optimum and controller.trajectory.cost == optimum.cost
    np.testing.assert_array_equal(controller.trajectory.x, optimum.x)
    result = run_trial(controller, tip_scenario, seed=0, trial=0)
    assert result.success and not result.terminated
    assert result.final_angle_error < 1e-3
    # Without imperfections the closed loop applies the reference's force.
    assert result.effort == pytest.approx(optimum.cost, rel=0.02)


@pytest.mark.parametrize("winding", [[1, 1], [1, 2, 1], [1, True, 1], "1,1,1"])
def test_a_scenario_winding_needs_one_odd_integer_per_link(winding):
    with pytest.raises(ValueError, match="'winding' must be \"paper\", \"best\", \"robust\" or 3 "
                                         "odd integers"):
        validate_scenario({"name": "x", "pendulum": "tip", "winding": winding})


def test_a_scenario_winding_reaches_the_reference():
    sc = validate_scenario({"name": "x", "pendulum": "tip", "winding": [1, -1, -1]})
    assert sc["winding"] == [1, -1, -1]
    assert validate_scenario({"name": "x", "pendulum": "tip"})["winding"] == "robust"


def test_a_reference_past_the_replanning_bound_is_held_within_it():
    # The minimum-effort problem has no track constraint: at 2.8 s the cheapest (1, 1, -1)
    # extremal of the triple drives the cart past -1 m. The reference tracked is the
    # cheapest swing-up of that winding within the re-plans' 0.9 m, without a warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reference = reference_trajectory("optimal", 2.8, TIP, (1, 1, -1))
        shipped = reference_trajectory("optimal", 3.0, TIP, (1, 1, -1))
    held = reference.extra["held_on_track"]
    assert held["reach"] > TIP.track_half_length and held["cart_limit"] == pytest.approx(0.9)
    assert np.abs(reference.x[:, 0]).max() <= 0.9 + 1e-8
    assert held["cost"] < reference.cost < 1.1 * held["cost"]
    # tip-realistic's reference (0.85 m) is the extremal itself.
    assert "held_on_track" not in shipped.extra and shipped.method == "indirect"


def test_a_reference_that_cannot_be_held_is_announced(monkeypatch):
    import controllers.optimal.direct as direct
    from dip_swingup import catalog

    held_on_track = direct.held_on_track

    def fails(reference, cart_limit, **kwargs):
        if np.abs(reference.x[:, 0]).max() <= cart_limit:
            return held_on_track(reference, cart_limit, **kwargs)
        raise SolverDidNotConverge("direct", reference.tf, 1.0, 401, "Infeasible_Problem_Detected")

    monkeypatch.setattr(direct, "held_on_track", fails)
    catalog._solved_reference.cache_clear()      # solve it again, with the failing hold
    try:
        with pytest.warns(UserWarning) as caught:
            reference = reference_trajectory("optimal", 2.8, TIP, (1, 1, -1))
    finally:
        catalog._solved_reference.cache_clear()  # leave no failed hold in the cache
    assert np.abs(reference.x[:, 0]).max() > TIP.track_half_length
    assert "Infeasible_Problem_Detected" in reference.extra["not_held"]
    said = [str(w.message) for w in caught]
    assert len(said) == 2 and "off the track of +-1 m" in said[1], said
    assert "no swing-up within that bound was found" in said[0]
