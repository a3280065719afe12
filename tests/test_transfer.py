"""The "transfer" start: a shipped pendulum's stored extremals carried over to a pendulum
nobody searched (:mod:`controllers.optimal.transfer`)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from controllers.optimal.indirect import solve_indirect
from controllers.optimal.library import shipped_library
from controllers.optimal.swingup import COLD_STARTS, DEFAULT_STARTS, solve
from controllers.optimal.transfer import (mapped_time, reference_library, transfer_guesses,
                                          transferred)
from dip_env.model import PendulumParams
from dip_env.model.pendulums import load_pendulum
from dip_env.model.scales import pendulum_scales

ROOT = Path(__file__).resolve().parents[1]
#: Lengths and masses of the DIP scaled by these: an exactly similar pendulum.
LENGTH, MASS = 1.8, 2.5


def similar_dip() -> PendulumParams:
    """The DIP with every length times LENGTH and every mass times MASS: its motions are the
    DIP's in the time t sqrt(LENGTH), with the force times MASS (joint damping scaled to
    keep the equations the same: a torque per rate, M L^2 / T)."""
    dip = PendulumParams()
    return dataclasses.replace(
        dip, cart_mass=dip.cart_mass * MASS,
        link_masses=tuple(m * MASS for m in dip.link_masses),
        com_distances=tuple(a * LENGTH for a in dip.com_distances),
        joint_distances=tuple(a * LENGTH for a in dip.joint_distances),
        link_lengths=tuple(a * LENGTH for a in dip.link_lengths),
        inertias=tuple(j * MASS * LENGTH ** 2 for j in dip.inertias),
        joint_damping=tuple(d * MASS * LENGTH ** 1.5 for d in dip.joint_damping),
        force_limit=dip.force_limit * MASS, track_half_length=dip.track_half_length * LENGTH)


def test_an_extremal_carried_to_a_similar_pendulum_is_its_extremal():
    big = similar_dip()
    lib = shipped_library()
    assert reference_library(big) is lib
    time_ratio = pendulum_scales(PendulumParams()).rate / pendulum_scales(big).rate
    assert time_ratio == pytest.approx(math.sqrt(LENGTH), rel=1e-12)
    index = int(lib.indices((1, -1))[np.argmin(np.abs(lib.tf[lib.indices((1, -1))] - 2.2))])
    stored = lib.trajectory(index)
    tf = stored.tf * time_ratio
    assert mapped_time(tf, big, lib.params) == pytest.approx(stored.tf, rel=1e-12)
    guess = transferred(stored, big, tf)
    assert guess.tf == pytest.approx(tf) and guess.params == big
    # The cart's path, the rates and the force follow the similarity law exactly.
    np.testing.assert_allclose(guess.x[:, 0], LENGTH * stored.x[:, 0], rtol=1e-12)
    np.testing.assert_allclose(guess.x[:, 4], stored.x[:, 4] / time_ratio, rtol=1e-12)
    np.testing.assert_allclose(guess.u, MASS * stored.u, rtol=1e-12)
    # J = int u^2 dt: MASS^2 from the force, time_ratio from the time. The stored extremal
    # is float32 samples, refined on both pendulums to the same tolerance.
    expected = solve_indirect(stored, winding=(1, -1)).cost * MASS ** 2 * time_ratio
    for carried in (False, True):
        result = solve_indirect(transferred(stored, big, tf, costate=carried), winding=(1, -1))
        assert result.cost == pytest.approx(expected, rel=1e-8)
    carried = transferred(stored, big, tf, costate=True)
    np.testing.assert_allclose(carried.costate[:, 0],
                               MASS ** 2 * time_ratio * stored.costate[:, 0] / LENGTH, rtol=1e-12)
    with pytest.raises(ValueError, match="no costate"):
        transferred(guess, PendulumParams(), 2.2, costate=True)


def test_a_shipped_pendulum_or_one_with_no_shipped_kin_gets_no_transfer():
    assert reference_library(PendulumParams()) is None
    assert reference_library(load_pendulum("tip")) is None
    heavy = dataclasses.replace(PendulumParams(), cart_mass=1.5)
    assert reference_library(heavy) is shipped_library()
    tip = load_pendulum("tip")
    assert reference_library(dataclasses.replace(tip, cart_mass=1.2)) is shipped_library(tip)
    four = dataclasses.replace(tip, link_masses=tip.link_masses + (0.3,),
                               com_distances=tip.com_distances + (0.15,),
                               joint_distances=tip.joint_distances + (0.448,),
                               inertias=tip.inertias + (0.00225,),
                               joint_damping=tip.joint_damping + (0.015,),
                               link_lengths=tip.link_lengths + (0.3,))
    assert reference_library(four) is None and transfer_guesses(3.0, four, (1, 1, 1, 1)) == []


def test_guesses_come_nearest_in_dimensionless_time_first():
    heavy = dataclasses.replace(PendulumParams(), cart_mass=1.5, link_masses=(1.2, 0.8))
    guesses = transfer_guesses(3.0, heavy, (1, 1), window=0.2, spacing=0.05)
    assert guesses and len(guesses) % 2 == 0
    own_time, stretched = guesses[::2], guesses[1::2]
    assert all(g.tf == g.extra["transfer_from_tf"] for g in own_time)
    assert all(g.tf == 3.0 for g in stretched) and all(g.params == heavy for g in guesses)
    mapped = mapped_time(3.0, heavy, PendulumParams())
    times = [g.extra["transfer_from_tf"] for g in own_time]
    distance = [abs(math.log(t / mapped)) for t in times]
    assert distance == sorted(distance) and max(distance) <= 0.2 + 1e-12
    distinct = sorted(set(times))
    assert all(math.log(b / a) >= 0.05 - 1e-12 for a, b in zip(distinct, distinct[1:]))


def test_solve_on_a_heavy_dip_finds_a_cheaper_extremal_than_the_cold_starts():
    """The issue's heavy, long DIP at 3 s: the cold starts stop at 154.5 N^2 s, the DIP's
    extremals carried over reach 130.8."""
    heavy = load_pendulum(ROOT / "benchmarks" / "pendulums" / "heavy_dip.yaml")
    assert "transfer" in DEFAULT_STARTS
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        best = solve(3.0, heavy, winding=(1, -1))
        cold = solve(3.0, heavy, winding=(1, -1), starts=COLD_STARTS)
    assert best.extra["start"] == "transfer"
    assert best.extra["starts"]["transfer"]["reference"] == "dip.npz"
    assert best.cost < 0.9 * cold.cost
    assert best.max_residual <= 1e-6 and best.params == heavy


def test_the_descent_leaves_a_saddle_for_a_cheaper_extremal_and_keeps_a_minimum():
    """An extremal satisfies only the first-order conditions. The long DIP's (1, -1)
    extremal carried over from the DIP at 2.2 s is not a minimum of the effort: the direct
    NLP seeded by it descends to a cheaper extremal. The heavy DIP's is one, and stays."""
    pendulums = ROOT / "benchmarks" / "pendulums"
    long_dip = load_pendulum(pendulums / "long_dip.yaml")
    carried = solve(2.2, long_dip, winding=(1, -1), starts=("transfer",))
    best = solve(2.2, long_dip, winding=(1, -1), starts=("transfer", "descent"))
    assert "descent" in DEFAULT_STARTS and DEFAULT_STARTS[-1] == "descent"
    assert best.extra["start"] == "descent"
    assert best.extra["descended_from"] == {"start": "transfer", "J": carried.cost}
    assert best.cost < 0.95 * carried.cost and best.max_residual <= 1e-6
    heavy = load_pendulum(pendulums / "heavy_dip.yaml")
    carried = solve(2.2, heavy, winding=(1, -1), starts=("transfer",))
    kept = solve(2.2, heavy, winding=(1, -1), starts=("transfer", "descent"))
    assert kept.extra["start"] == "transfer" and repr(kept.cost) == repr(carried.cost)
    assert kept.extra["starts"]["descent"]["indirect"] == "returned to the same extremal"


def test_library_false_means_no_stored_extremal_at_all():
    heavy = dataclasses.replace(PendulumParams(), cart_mass=1.5)
    best = solve(2.2, heavy, winding=(1, 1), starts=("transfer", "inversion"), library=False)
    assert best.extra["starts"]["transfer"] == "skipped: library=False"
    assert best.extra["start"] == "inversion"
