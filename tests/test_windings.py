"""Windings of the end state, the extremal library, and solve() at any swing-up time."""

import dataclasses

import numpy as np
import pytest

from controllers.errors import SolverDidNotConverge
from controllers.optimal.direct import held_on_track, solve_direct
from controllers.optimal.library import ExtremalLibrary, shipped_library
from controllers.optimal.library_build import DESCENT_TOLERANCE
from controllers.optimal.swingup import BOUND_SLACK, _library_for, solve, sweep
from controllers.optimal.trajectory import Trajectory
from controllers.optimal.winding import (canonical_windings, check_winding, end_state, mirrored,
                                 parse_winding, winding_of)
from dip_env.model import ChainDynamics, PendulumParams

pytestmark = pytest.mark.skipif(shipped_library() is None, reason="extremal library not installed")


@pytest.fixture(scope="module")
def library():
    return shipped_library()


@pytest.fixture(scope="module")
def best_2_2():
    return solve(2.2)


def test_windings_are_validated_and_listed_once_per_mirror_pair():
    assert canonical_windings(2) == [(1, 1), (1, -1)]
    assert len(canonical_windings(3)) == 4 and all(w[0] == 1 for w in canonical_windings(3))
    assert parse_winding("1,-3", 2) == (1, -3)
    np.testing.assert_allclose(end_state(2, (1, -1)), [0, np.pi, -np.pi, 0, 0, 0])
    assert winding_of([0.0, np.pi, -3 * np.pi + 0.1, 0, 0, 0], 2) == (1, -3)
    for bad, match in (((1, 2), "odd"), ((1,), "one entry per link"), ("1,x", "comma"),
                       ((1.5, 1), "odd")):
        with pytest.raises(ValueError, match=match):
            check_winding(bad, 2) if not isinstance(bad, str) else parse_winding(bad, 2)
    with pytest.raises(ValueError, match="odd"):
        solve(2.2, winding=(1, 0))


def test_best_winding_at_2_2_is_the_cheapest_and_a_minimum(best_2_2):
    # The physical task (both links upright at rest) at 2.2 s: link 2 comes up the other
    # way round. The direct transcription converges to 49.849048 (120..800 intervals).
    assert tuple(best_2_2.extra["winding"]) == (1, -1)
    assert best_2_2.cost == pytest.approx(49.849048, abs=2e-6)
    assert best_2_2.max_residual <= 1e-6
    dyn = ChainDynamics(best_2_2.params)
    np.testing.assert_allclose(best_2_2.x[-1], end_state(2, (1, -1)), atol=1e-8)
    np.testing.assert_allclose(best_2_2.x[0], dyn.hanging_state, atol=1e-8)
    per = best_2_2.extra["windings"]
    assert set(per) == {"1,1", "1,-1"} and per["1,-1"]["J"] == best_2_2.cost
    # The paper's end state has a cheaper extremal than the one its start reaches (74.16).
    assert per["1,1"]["J"] < 74.0
    # A minimum, not only a stationary point: the direct method seeded from it does
    # not descend (it lands within its own discretisation error, 2e-6 relative).
    check = solve_direct(2.2, best_2_2.params, guess=best_2_2, n_intervals=400)
    assert check.cost == pytest.approx(best_2_2.cost, rel=1e-5)


def test_a_swing_up_held_on_a_shorter_track_keeps_within_it_at_a_little_more_effort(best_2_2):
    """held_on_track: the extremal's cart reaches 0.271 m; held within 0.25 m the cheapest
    swing-up of the same winding keeps there, costs more, and starts and ends as the task
    says. A bound the extremal keeps within changes nothing."""
    reach = np.abs(best_2_2.x[:, 0]).max()
    assert held_on_track(best_2_2, reach + 1e-3) is best_2_2
    held = held_on_track(best_2_2, 0.25)
    assert np.abs(held.x[:, 0]).max() <= 0.25 + 1e-8
    assert np.isclose(np.abs(held.x[:, 0]).max(), 0.25, atol=1e-6)   # the bound is active
    assert best_2_2.cost < held.cost < 1.05 * best_2_2.cost
    assert held.extra["held_on_track"] == {"cart_limit": 0.25, "cost": best_2_2.cost,
                                           "reach": reach, "method": "indirect"}
    assert tuple(held.extra["winding"]) == (1, -1)
    np.testing.assert_allclose(held.x[-1], end_state(2, (1, -1)), atol=1e-8)
    np.testing.assert_allclose(held.x[0], best_2_2.x[0], atol=1e-12)
    with pytest.raises(ValueError, match="cart_limit must be a positive number"):
        solve_direct(2.2, best_2_2.params, guess=best_2_2, cart_limit=-0.1)
    with pytest.raises(SolverDidNotConverge):   # no swing-up of 2.2 s keeps within 2 cm
        held_on_track(best_2_2, 0.02)


def test_mirror_winding_is_the_mirror_image(best_2_2):
    other = solve(2.2, winding=(-1, 1))
    assert other.cost == pytest.approx(best_2_2.cost, rel=1e-12)
    assert tuple(other.extra["winding"]) == (-1, 1)
    t = np.linspace(0.0, 2.2, 51)
    np.testing.assert_allclose(other.state(t), -best_2_2.state(t), atol=1e-12)
    np.testing.assert_allclose(mirrored(other).control(t), best_2_2.control(t), atol=1e-12)


def test_winding_survives_save_and_load(best_2_2, tmp_path):
    back = Trajectory.load(best_2_2.save(tmp_path / "best.npz"))
    assert back.extra["winding"] == [1, -1] and back.extra["windings"]["1,-1"]["J"] == back.cost


def test_any_swing_up_time_converges_and_effort_never_rises(library):
    # Including the times that failed or came out non-monotone before the library
    # (3.25, 3.75, 4.0), both ends of [1.5, 6] s and beyond them.
    tfs = (1.45, 2.2, 3.25, 3.75, 4.0, 6.0, 6.4)
    results = [solve(tf) for tf in tfs]
    costs = np.array([r.cost for r in results])
    assert all(r.max_residual <= 1e-6 for r in results)
    assert np.all(np.diff(costs) <= BOUND_SLACK * costs[:-1]), dict(zip(tfs, costs))
    for tf, r in zip(tfs, results):
        bound, _ = library.bound(tf)
        assert r.cost <= bound * (1 + BOUND_SLACK)  # no worse than a stored shorter swing-up


def test_pinned_winding_is_kept(library):
    r = solve(3.25, winding=(1, 1))
    assert tuple(r.extra["winding"]) == (1, 1) and list(r.extra["windings"]) == ["1,1"]
    assert r.cost <= library.bound(3.25, (1, 1))[0] * (1 + BOUND_SLACK)


def test_library_is_monotone_and_every_entry_a_checked_minimum(library):
    assert library.applies_to(PendulumParams())
    assert library.tf.min() <= 1.5 and library.tf.max() >= 6.0
    for w in library.windings:
        idx = library.indices(w)
        assert np.all(np.diff(library.cost[idx]) <= 1e-9 * library.cost[idx][:-1])
    assert np.all(library.max_residual <= 1e-6)
    assert np.all(library.direct_cost >= library.cost * (1 - DESCENT_TOLERANCE))
    # The file records the command that built it, under the module's name at the time
    # (now controllers.optimal.library_build).
    assert "python -m controllers.library" in library.metadata["command"]


def test_library_is_not_used_for_another_model():
    other = dataclasses.replace(PendulumParams(), cart_mass=0.9)
    assert _library_for(other, True) is None
    result = solve(2.2, other, winding=(1, 1), starts=("library", "inversion"),
                   direct_seed=False)
    assert result.extra["starts"]["library"].startswith("skipped")
    assert result.extra["start"] == "inversion"


def test_library_file_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError):
        ExtremalLibrary.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable extremal library"):
        ExtremalLibrary.load(bad)


def test_failure_lists_every_winding_and_start():
    with pytest.raises(SolverDidNotConverge) as info:
        solve(0.2, starts=("inversion",), library=False)
    message = info.value.detail  # str() is the one-line summary (tests/test_solve_bounds.py)
    assert "winding 1,1" in message and "winding 1,-1" in message and "inversion" in message


def test_sweep_reports_every_winding():
    results = sweep([2.0, 2.2])
    assert [r.tf for r in results] == [2.0, 2.2]
    for r in results:
        per = r.extra["windings"]
        assert set(per) == {"1,1", "1,-1"}
        assert r.cost == min(v["J"] for v in per.values())



@pytest.mark.parametrize("tf", [4.775, 5.775])
def test_long_off_grid_time_is_served_by_the_library_start(library, tf):
    # Where stretching a stored extremal used to fail and the direct fallback took 7-11 s:
    # every winding comes from the library start, between its stored neighbours' efforts.
    result = solve(tf)
    for key, summary in result.extra["windings"].items():
        assert summary["start"] == "library", key
        w = tuple(int(v) for v in key.split(","))
        below, above = sorted(library.neighbours(tf, w), key=lambda i: library.tf[i])
        assert library.cost[above] * (1 - 1e-9) <= summary["J"] <= library.cost[below] * (1 + 1e-9)
    assert result.max_residual <= 1e-6
