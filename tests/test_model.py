"""The MJCF and the equations of motion describe the same system.

MuJoCo's hinge i > 1 measures the relative angle, so its quantities are compared
after the change of coordinates q_abs = T q_mj: D_mj = T^T D T, forces
tau_mj = T^T tau, accelerations q''_abs = T q''_mj.
"""

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dip_env.model import ChainDynamics, PendulumParams
from dip_env.model.pendulums import load_pendulum
from dip_env.model.mjcf import (asset_path, build_mjcf, main, mujoco_from_state,
                                relative_to_absolute, state_from_mujoco)

N_STATES = 50
TOL = 1e-9


def _random_states(rng, n_links, count):
    nq = n_links + 1
    pos = np.concatenate([rng.uniform(-1.0, 1.0, (count, 1)),
                          rng.uniform(-2 * np.pi, 2 * np.pi, (count, n_links))], axis=1)
    vel = np.concatenate([rng.uniform(-3.0, 3.0, (count, 1)),
                          rng.uniform(-15.0, 15.0, (count, n_links))], axis=1)
    assert pos.shape == (count, nq)
    return np.concatenate([pos, vel], axis=1)


@pytest.fixture(params=[2, 3, "tip"], ids=["N2", "N3", "tip"])
def chain(request):
    # N = 3 twice: a generic chain, and the shipped triple (Jahn et al.'s links, whose
    # joint distances differ from twice the centre-of-mass distances).
    n = request.param
    params = (load_pendulum("tip") if n == "tip" else
              PendulumParams() if n == 2 else PendulumParams.chain(n))
    # A non-zero cart damping checks that it reaches the slider too.
    params = dataclasses.replace(params, cart_damping=0.07)
    model = mujoco.MjModel.from_xml_string(build_mjcf(params))
    return params, ChainDynamics(params), model, mujoco.MjData(model)


def _max_differences(params, dyn, model, data, seed):
    """Largest |MuJoCo - equations| of mass matrix, forces and accelerations over random states."""
    rng = np.random.default_rng(seed)
    n = params.n_links
    T = relative_to_absolute(n)
    mass = np.zeros((model.nv, model.nv))
    worst = {"mass_matrix": 0.0, "forces": 0.0, "accelerations": 0.0}
    for x in _random_states(rng, n, N_STATES):
        u = rng.uniform(-params.force_limit, params.force_limit)
        data.qpos[:], data.qvel[:] = mujoco_from_state(x)
        data.ctrl[0] = u
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, mass)
        D, b, h = dyn.terms(x)
        worst["mass_matrix"] = max(worst["mass_matrix"], np.abs(mass - T.T @ D @ T).max())
        # qfrc_bias is Coriolis + gravity; qfrc_passive is minus the damping force.
        forces_mj = data.qfrc_bias - data.qfrc_passive
        worst["forces"] = max(worst["forces"], np.abs(forces_mj - T.T @ (b + h)).max())
        qdd = dyn.accelerations(x, u)
        worst["accelerations"] = max(worst["accelerations"], np.abs(T @ data.qacc - qdd).max())
    return worst


def test_mujoco_matches_equations(chain):
    params, dyn, model, data = chain
    worst = _max_differences(params, dyn, model, data, seed=params.n_links)
    print(f"N={params.n_links}: max |MuJoCo - equations|: {worst}")
    for name, value in worst.items():
        assert value <= TOL, f"{name} differs by {value:.3g} (N = {params.n_links})"


def test_comparison_detects_a_wrong_model(chain):
    """The agreement test would fail for a slightly wrong MJCF (here I_1 off by 0.1%)."""
    params, dyn, _, _ = chain
    wrong = params.scaled(I1=1.001)
    model = mujoco.MjModel.from_xml_string(build_mjcf(wrong))
    worst = _max_differences(params, dyn, model, mujoco.MjData(model), seed=1)
    assert worst["mass_matrix"] > 1e-6 and worst["accelerations"] > 1e-6


def test_coordinate_round_trip():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3):
        x = _random_states(rng, n, 1)[0]
        qpos, qvel = mujoco_from_state(x)
        assert qpos.shape == qvel.shape == (n + 1,)
        np.testing.assert_allclose(state_from_mujoco(qpos, qvel), x, rtol=0, atol=1e-12)
        T = relative_to_absolute(n)
        np.testing.assert_allclose(T @ qpos, x[:n + 1], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="even length"):
        mujoco_from_state(np.zeros(5))


def test_free_swing_conserves_energy():
    params = dataclasses.replace(PendulumParams(), joint_damping=(0.0, 0.0))
    dyn = ChainDynamics(params)
    x0 = np.array([0.0, 2.5, -1.0, 0.5, 3.0, -4.0])
    sol = solve_ivp(lambda t, x: dyn.f(x, 0.0), (0.0, 5.0), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=False, t_eval=np.linspace(0, 5, 501))
    assert sol.success
    energies = np.array([dyn.energy(x) for x in sol.y.T])
    drift = np.abs(energies - energies[0]).max()
    print(f"energy drift over 5 s: {drift:.3g} J (E0 = {energies[0]:.6g} J)")
    assert drift <= 1e-8
    # The swing is a large one: the links pass through wide angles.
    assert np.ptp(sol.y[1]) > 2.0 and np.ptp(sol.y[2]) > 2.0


def test_damping_dissipates_energy():
    """With the paper's damping the same swing loses energy: the conservation test can fail."""
    dyn = ChainDynamics(PendulumParams())
    x0 = np.array([0.0, 2.5, -1.0, 0.5, 3.0, -4.0])
    sol = solve_ivp(lambda t, x: dyn.f(x, 0.0), (0.0, 5.0), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    assert dyn.energy(sol.y[:, -1]) < dyn.energy(x0) - 1e-3


@pytest.mark.parametrize("field, value", [
    ("cart_mass", 0.0), ("link_masses", (0.853, -0.5)), ("com_distances", (0.0, 0.223)),
    ("joint_distances", (-0.323,)), ("inertias", (0.013, 0.0)), ("link_lengths", (0.3, 0.0)),
])
def test_non_positive_parameter_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PendulumParams(**{field: value})


def test_build_mjcf_validates_arguments():
    with pytest.raises(ValueError, match="timestep"):
        build_mjcf(timestep=0.0)
    with pytest.raises(ValueError, match="cart_frictionloss"):
        build_mjcf(cart_frictionloss=-1.0)
    with pytest.raises(ValueError, match="joint_frictionloss"):
        build_mjcf(joint_frictionloss=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"extra_joint_damping\[1\]"):
        build_mjcf(extra_joint_damping=[0.1, float("nan")])


def test_build_mjcf_sets_friction_and_damping():
    p = PendulumParams()
    model = mujoco.MjModel.from_xml_string(build_mjcf(
        p, timestep=0.002, cart_frictionloss=0.5, joint_frictionloss=[0.01, 0.02],
        extra_cart_damping=0.3, extra_joint_damping=0.001))
    np.testing.assert_array_equal(model.dof_frictionloss, [0.5, 0.01, 0.02])
    np.testing.assert_allclose(model.dof_damping, [0.3, 0.006, 0.006], rtol=0, atol=1e-15)
    assert model.opt.timestep == 0.002
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.nu == 1 and list(model.actuator_ctrlrange[0]) == [-80.0, 80.0]
    assert model.ngeom > 0 and (model.geom_contype == 0).all() and (model.geom_conaffinity == 0).all()
    assert model.camera("track") is not None
    assert model.vis.global_.offwidth >= 640 and model.vis.global_.offheight >= 480


def test_shipped_asset_is_the_generators_output(capsys):
    shipped = asset_path("dip.xml").read_text()
    assert shipped == build_mjcf(PendulumParams())
    assert main([]) == 0
    assert capsys.readouterr().out == shipped
    model = mujoco.MjModel.from_xml_path(str(asset_path("dip.xml")))
    assert [model.joint(i).name for i in range(model.njnt)] == ["cart", "hinge1", "hinge2"]


def test_asset_path_reports_missing_file():
    with pytest.raises(FileNotFoundError, match="no_such.xml"):
        asset_path("no_such.xml")


@pytest.mark.parametrize("physics_timestep", [0.001, 0.002])
def test_env_simulation_matches_tight_integration(physics_timestep):
    """1 s of the env under a zero-order-held sine force vs solve_ivp of the equations."""
    from dip_env.env import DIPSwingUpEnv

    env = DIPSwingUpEnv(reset_noise_scale=0.0, physics_timestep=physics_timestep)
    dyn = ChainDynamics(env.params)
    x = np.array([0.0, 0.3, -0.2, 0.0, 0.0, 0.0])
    env.reset(options={"state": x})
    worst_position, worst_rate = 0.0, 0.0
    peak = np.zeros(6)
    for k in range(round(1.0 / env.dt)):
        u = 25.0 * np.sin(2.0 * np.pi * 2.0 * k * env.dt)
        _, _, terminated, _, info = env.step(np.array([u], dtype=np.float32))
        u = info["applied_force"]
        sol = solve_ivp(lambda t, s: dyn.f(s, u), (0.0, env.dt), x, method="DOP853",
                        rtol=1e-13, atol=1e-13)
        x = sol.y[:, -1]
        assert not terminated
        worst_position = max(worst_position, np.abs(info["state"][:3] - x[:3]).max())
        worst_rate = max(worst_rate, np.abs(info["state"][3:] - x[3:]).max())
        peak = np.maximum(peak, np.abs(x))
    print(f"physics timestep {physics_timestep * 1e3:g} ms: max |env - solve_ivp| over 1 s: "
          f"positions/angles {worst_position:.3g}, rates {worst_rate:.3g}")
    # A swing with large angles and rates, not a small-signal check.
    assert peak[1:3].max() > 1.0 and peak[4:].max() > 5.0, peak
    assert worst_position <= 1e-6
