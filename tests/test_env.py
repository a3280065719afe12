"""The ``DIPSwingUp-v0`` environment: API conformance, seeding, realism options, rendering."""

import math
import pickle
import warnings

import dip_env  # noqa: F401,I001  (first: registers the env and picks EGL before mujoco loads)
import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

from dip_env.env import DIPSwingUpEnv
from dip_env.model import PendulumParams
from dip_env.rewards import tolerance

ALL_NOISE = dict(reset_noise_scale=0.05, obs_noise=0.01, obs_quantization=0.001,
                 action_noise=0.5, action_delay=2, cart_friction=0.05, joint_friction=0.001)

# Warnings that follow from the design, not from a defect: the action is a force in
# newtons (RL users rescale it with a wrapper), and the cart position and the rates
# have no physical bound.
_DESIGN_WARNINGS = (
    "For Box action spaces, we recommend using a symmetric and normalized space",
    "We recommend you to use a symmetric and normalized Box action space",
    "A Box observation space minimum value is -infinity",
    "A Box observation space maximum value is infinity",
)


def _unexpected(records):
    return [str(r.message) for r in records
            if not any(text in str(r.message) for text in _DESIGN_WARNINGS)]


def _rollout(env, seed, steps=40):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(
            np.array([30.0 * math.sin(0.3 * k)], dtype=np.float32))
        out += [obs, np.array([reward]), info["state"], info["measured_state"],
                np.array([info["applied_force"]])]
        if terminated or truncated:
            break
    return out


def _identical(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.fixture(scope="module")
def gl_works():
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        with mujoco.Renderer(model, 8, 8) as renderer:
            renderer.render()
    except Exception as exc:  # any backend failure means: no rendering here
        pytest.skip(f"no working OpenGL backend for MuJoCo: {exc}")
    return True


# --- API conformance -------------------------------------------------------------------
def test_gymnasium_check_env_passes_without_avoidable_warnings():
    env = gym.make("DIPSwingUp-v0")
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert _unexpected(records) == []
    env.close()


def test_gymnasium_check_env_with_all_realism_on():
    env = gym.make("DIPSwingUp-v0", **ALL_NOISE)
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert _unexpected(records) == []


def test_sb3_check_env_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = DIPSwingUpEnv()
    with warnings.catch_warnings(record=True) as records:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    assert _unexpected(records) == []


def test_registration_and_attributes():
    env = gym.make("dip_env:DIPSwingUp-v0")
    assert env.spec.max_episode_steps == 1000
    base = env.unwrapped
    assert isinstance(base.model, mujoco.MjModel) and isinstance(base.data, mujoco.MjData)
    assert base.dt == pytest.approx(0.01) and base.n_substeps == 10
    assert base.model.opt.timestep == 0.001
    assert base.metadata["render_fps"] == 100
    assert base.params == PendulumParams() == base.nominal_params
    assert env.action_space == gym.spaces.Box(-80.0, 80.0, (1,), np.float32)
    assert env.observation_space.shape == (8,)
    obs, info = env.reset(seed=1)
    assert set(info) >= {"state", "measured_state", "time", "applied_force", "reward_terms"}
    steps = 0
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        steps += 1
    assert truncated and not terminated and steps == 1000
    assert info["time"] == pytest.approx(10.0)


def test_make_vec():
    envs = gym.make_vec("DIPSwingUp-v0", num_envs=4)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (4, 8)
    obs, reward, terminated, truncated, info = envs.step(np.full((4, 1), 5.0, np.float32))
    assert obs.shape == (4, 8) and reward.shape == (4,)
    assert not np.array_equal(obs[0], obs[1])  # each sub-environment has its own seed
    envs.close()


def test_n_links_three():
    env = DIPSwingUpEnv(n_links=3)
    obs, info = env.reset(seed=0)
    assert obs.shape == (11,) and info["state"].shape == (8,)
    assert env.params == PendulumParams.chain(3) and env.model.nq == 4
    with pytest.raises(ValueError, match="contradicts"):
        DIPSwingUpEnv(params=PendulumParams(), n_links=3)


# --- observation, state, reward --------------------------------------------------------
def test_observation_state_and_accessors_agree():
    env = DIPSwingUpEnv()
    obs, info = env.reset(seed=3)
    for _ in range(20):
        obs, reward, _, _, info = env.step(np.array([20.0], np.float32))
    x = info["state"]
    np.testing.assert_array_equal(x, env.state())
    np.testing.assert_array_equal(info["measured_state"], x)  # no noise configured
    expected = np.concatenate([[x[0]], np.sin(x[1:3]), np.cos(x[1:3]), x[3:]])
    np.testing.assert_allclose(obs, expected, rtol=0, atol=1e-15)
    assert info["time"] == pytest.approx(0.2, abs=1e-12)
    terms = info["reward_terms"]
    assert reward == pytest.approx(math.prod(terms.values()), rel=1e-15)
    assert 0.0 <= reward <= 1.0


def test_reward_terms_follow_their_definition():
    env = DIPSwingUpEnv()
    x0 = np.array([0.3, 2.0, 3.5, 0.1, 1.0, -7.0])
    env.reset(options={"state": x0})
    _, reward, _, _, info = env.step(np.array([40.0], np.float32))
    x, u = info["state"], info["applied_force"]
    terms = info["reward_terms"]
    assert terms["upright"] == pytest.approx(np.mean((1 - np.cos(x[1:3])) / 2), rel=1e-12)
    assert terms["centered"] == pytest.approx((1 + tolerance(x[0], margin=1.0)) / 2, rel=1e-12)
    assert terms["small_control"] == pytest.approx(
        (4 + tolerance(u / 80.0, margin=1.0, value_at_margin=0.0, sigmoid="quadratic")) / 5, rel=1e-12)
    assert terms["small_velocity"] == pytest.approx(
        (1 + tolerance(np.abs(x[4:]), margin=5.0).min()) / 2, rel=1e-12)


def test_reward_is_near_one_upright_and_near_zero_hanging():
    env = DIPSwingUpEnv(reset_noise_scale=0.0)
    env.reset(options={"state": [0, np.pi, np.pi, 0, 0, 0]})
    assert env.tip_height() == pytest.approx(0.323 + 0.446, abs=1e-12)
    _, reward_up, _, _, _ = env.step(np.zeros(1, np.float32))
    assert reward_up > 0.99
    env.reset()
    assert env.tip_height() == pytest.approx(-(0.323 + 0.446), abs=1e-12)
    _, reward_down, _, _, _ = env.step(np.zeros(1, np.float32))
    assert reward_down < 1e-6


def test_tolerance_matches_dm_control_definition():
    assert tolerance(0.0, margin=1.0) == 1.0
    assert tolerance(1.0, margin=1.0) == pytest.approx(0.1)
    assert tolerance(-2.0, margin=2.0, value_at_margin=0.3) == pytest.approx(0.3)
    assert tolerance(0.5, bounds=(0.0, 1.0), margin=1.0) == 1.0
    assert tolerance(1.0, margin=1.0, sigmoid="quadratic", value_at_margin=0.0) == 0.0
    np.testing.assert_allclose(tolerance(np.array([0.0, 1.0, 3.0]), margin=1.0, sigmoid="linear",
                                         value_at_margin=0.5), [1.0, 0.5, 0.0])
    with pytest.raises(ValueError, match="sigmoid"):
        tolerance(0.0, margin=1.0, sigmoid="cosine")


# --- seeding -----------------------------------------------------------------------------
def test_same_seed_gives_bit_identical_episodes_with_all_noise():
    env_a, env_b = DIPSwingUpEnv(**ALL_NOISE), DIPSwingUpEnv(**ALL_NOISE)
    first = _rollout(env_a, seed=7)
    assert _identical(first, _rollout(env_b, seed=7))
    assert _identical(first, _rollout(env_a, seed=7))  # and on re-reset of the same env
    assert not _identical(first, _rollout(env_b, seed=8))


def test_textures_of_a_rendering_env_leave_the_physics_bit_identical():
    # Without a render mode the model is built without textures (a faster compile).
    plain = DIPSwingUpEnv(**ALL_NOISE, force_lag=0.01, extra_joint_damping=0.002)
    drawn = DIPSwingUpEnv(**ALL_NOISE, force_lag=0.01, extra_joint_damping=0.002,
                          render_mode="rgb_array")
    assert plain.model.ntex == 0 and drawn.model.ntex == 2
    assert _identical(_rollout(plain, seed=3, steps=200), _rollout(drawn, seed=3, steps=200))


def test_noise_is_actually_applied():
    env = DIPSwingUpEnv(**ALL_NOISE)
    _, info = env.reset(seed=0)
    measured, state = info["measured_state"], info["state"]
    assert not np.array_equal(measured, state)
    np.testing.assert_allclose(np.round(measured[:3] / 0.001) * 0.001, measured[:3], rtol=0, atol=1e-15)
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    _, _, _, _, info = env.step(np.zeros(1, np.float32))
    assert info["applied_force"] != 0.0  # delayed zero plus actuator noise


def test_reset_noise_is_within_scale():
    for scale in (0.0, 0.01, 0.2):
        env = DIPSwingUpEnv(reset_noise_scale=scale)
        starts = np.array([env.reset(seed=s)[1]["state"] for s in range(20)])
        assert np.abs(starts).max() <= scale
        if scale:
            assert np.abs(starts).max() > 0.5 * scale
            assert len({tuple(s) for s in starts}) == 20
        else:
            assert not starts.any()


def test_pickle_round_trip_rebuilds_configuration_and_rollout():
    kwargs = dict(ALL_NOISE, param_scales={"m1": 1.1}, control_period=0.02, physics_timestep=0.0005)
    env = DIPSwingUpEnv(**kwargs)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.params == env.params and clone.nominal_params == env.nominal_params
    assert clone.dt == env.dt and clone.n_substeps == env.n_substeps == 40
    np.testing.assert_array_equal(clone.model.dof_frictionloss, env.model.dof_frictionloss)
    np.testing.assert_array_equal(clone.obs_noise, env.obs_noise)
    assert clone.action_delay == env.action_delay
    assert _identical(_rollout(env, seed=3), _rollout(clone, seed=3))
    wrapped = gym.make("DIPSwingUp-v0", **kwargs)
    wrapped_clone = pickle.loads(pickle.dumps(wrapped))
    assert wrapped_clone.unwrapped.params == env.params
    assert _identical(_rollout(wrapped, seed=5), _rollout(wrapped_clone, seed=5))


# --- actions -------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(bad):
    env = DIPSwingUpEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite.*(nan|inf)"):
        env.step(np.array([bad], np.float32))


def test_action_forms_and_shapes():
    env = DIPSwingUpEnv(reset_noise_scale=0.0)
    results = []
    for action in (12.5, np.array(12.5), np.array([12.5], np.float32), [12.5]):
        env.reset()
        results.append(env.step(action)[4]["state"])
    assert all(np.array_equal(results[0], r) for r in results[1:])
    env.reset()
    with pytest.raises(ValueError, match="one cart force"):
        env.step(np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="one cart force"):
        env.step([1.0, 2.0])
    with pytest.raises(ValueError, match="one cart force"):
        env.step("push")


def test_out_of_range_action_is_clipped():
    env = DIPSwingUpEnv(reset_noise_scale=0.0)
    env.reset()
    _, _, _, _, info = env.step(np.array([1000.0], np.float32))
    assert info["applied_force"] == 80.0 == info["commanded_force"]
    clipped = info["state"]
    env.reset()
    _, _, _, _, info = env.step(np.array([80.0], np.float32))
    np.testing.assert_array_equal(clipped, info["state"])
    env.reset()
    assert env.step(-1e9)[4]["applied_force"] == -80.0


def test_action_delay_shifts_the_applied_force_by_k_steps():
    k = 3
    actions = [float(a) for a in np.linspace(-30.0, 30.0, 12)]
    delayed = DIPSwingUpEnv(action_delay=k, reset_noise_scale=0.0)
    direct = DIPSwingUpEnv(reset_noise_scale=0.0)
    delayed.reset()
    direct.reset()
    shifted = [0.0] * k + actions[:-k]
    for action, expected in zip(actions, shifted):
        info = delayed.step(action)[4]
        assert info["commanded_force"] == action
        assert info["applied_force"] == expected
        np.testing.assert_array_equal(info["state"], direct.step(expected)[4]["state"])
    # reset clears the queue
    delayed.reset()
    assert delayed.step(5.0)[4]["applied_force"] == 0.0


# --- episode end ------------------------------------------------------------------------------
def test_terminates_only_when_the_cart_leaves_the_track():
    env = gym.make("DIPSwingUp-v0", reset_noise_scale=0.0)
    env.reset(options={"state": [0.95, 0.0, 0.0, 1.0, 0.0, 0.0]})
    for _ in range(100):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        assert terminated == (abs(info["state"][0]) > 1.0)
        if terminated:
            break
    assert terminated and not truncated


# --- argument validation -------------------------------------------------------------------
def test_unknown_argument_raises_type_error():
    with pytest.raises(TypeError):
        DIPSwingUpEnv(frame_skip=5)
    with pytest.raises(TypeError):
        gym.make("DIPSwingUp-v0", obs_nosie=0.1)


@pytest.mark.parametrize("kwargs, match", [
    (dict(obs_noise=-0.1), "obs_noise"),
    (dict(obs_noise=[0.1, 0.1]), "obs_noise"),
    (dict(action_noise=-1.0), "action_noise"),
    (dict(obs_quantization=np.nan), "obs_quantization"),
    (dict(cart_friction=-0.5), "cart_friction"),
    (dict(joint_friction=[0.1, 0.1, 0.1]), "joint_friction"),
    (dict(extra_joint_damping=-1.0), "extra_joint_damping"),
    (dict(reset_noise_scale=-0.01), "reset_noise_scale"),
    (dict(action_delay=1.5), "action_delay"),
    (dict(action_delay=-1), "action_delay"),
    (dict(action_delay=True), "action_delay"),
    (dict(physics_timestep=0.003), "divide"),
    (dict(control_period=0.0), "control_period"),
    (dict(param_scales={"m9": 1.1}), "m9"),
    (dict(param_scales={"m1": -1.0}), "m1"),
    (dict(params="dip"), "params"),
    (dict(render_mode="video"), "render_mode"),
    (dict(width=0), "width"),
])
def test_invalid_settings_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DIPSwingUpEnv(**kwargs)


def test_reset_options_are_validated():
    env = DIPSwingUpEnv()
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"start": [0] * 6})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"state": [0.0] * 5})


# --- realism -----------------------------------------------------------------------------------
def test_friction_changes_the_model_and_the_dynamics():
    plain = DIPSwingUpEnv(reset_noise_scale=0.0)
    rough = DIPSwingUpEnv(reset_noise_scale=0.0, cart_friction=3.0, joint_friction=[0.05, 0.02])
    np.testing.assert_array_equal(rough.model.dof_frictionloss, [3.0, 0.05, 0.02])
    assert not plain.model.dof_frictionloss.any()
    # A 2 N push against 3 N of Coulomb friction barely moves the cart.
    for env in (plain, rough):
        env.reset()
        for _ in range(50):
            info = env.step(2.0)[4]
        env.final = info["state"]
    assert abs(plain.final[0]) > 0.05
    assert abs(rough.final[0]) < 0.05 * abs(plain.final[0])
    # Joint friction takes energy out of a free swing: smaller swings in the third second.
    start = [0.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    swings = []
    for env in (plain, DIPSwingUpEnv(joint_friction=0.05)):
        env.reset(options={"state": start})
        angles = [env.step(0.0)[4]["state"][1] for _ in range(300)]
        swings.append(np.abs(angles[200:]).max())
    assert swings[1] < swings[0] - 0.05, swings


def test_extra_damping_changes_the_model():
    env = DIPSwingUpEnv(extra_cart_damping=0.4, extra_joint_damping=[0.01, 0.02])
    np.testing.assert_allclose(env.model.dof_damping, [0.4, 0.015, 0.025], rtol=0, atol=1e-15)


def test_param_scales_change_the_simulator_not_the_nominal_model():
    env = DIPSwingUpEnv(param_scales={"m1": 1.05, "l1": 0.9})
    assert env.nominal_params == PendulumParams()
    assert env.params.link_masses[0] == pytest.approx(0.853 * 1.05, rel=1e-15)
    assert env.model.body("link1").mass[0] == pytest.approx(0.853 * 1.05, rel=1e-15)
    assert env.model.body("link2").pos[2] == pytest.approx(-0.323 * 0.9, rel=1e-15)
    assert env.model.body("link2").mass[0] == 0.51


# --- rendering --------------------------------------------------------------------------------
def test_rgb_array_render(gl_works):
    env = gym.make("DIPSwingUp-v0", render_mode="rgb_array", width=320, height=240)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # the picture has content, not a blank buffer
    env_render_passive_checker(env.unwrapped)
    env.close()
    env.close()  # closing twice is allowed


def test_record_episode_writes_an_mp4(gl_works, tmp_path):
    from dip_env.video import record_episode

    env = gym.make("DIPSwingUp-v0", render_mode="rgb_array")
    result = record_episode(env, lambda obs, info: [10.0], tmp_path / "clip.mp4", seed=0,
                            max_steps=10)
    assert result["steps"] == 10 and result["path"].stat().st_size > 1000
    env.close()


def test_human_mode_without_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    import sys
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is Linux-only")
    env = DIPSwingUpEnv(render_mode="human")
    with pytest.raises(RuntimeError, match="display"):
        env.reset(seed=0)


# --- the step core and the push ------------------------------------------------------------
def _pushed_by_hand(env, seed, push, steps):
    """The old way of pushing: qfrc_applied written from outside before every step."""
    force, start, end = push
    env.reset(seed=seed)
    out = []
    for k in range(steps):
        t = k * env.dt
        env.data.qfrc_applied[0] = force if force and start <= t < end else 0.0
        out.append(env.step(20.0 * math.sin(0.2 * k))[4]["state"])
    return out


def _pushed_by_option(env, seed, push, steps):
    env.reset(seed=seed, options={"push": push})
    return [env.step(20.0 * math.sin(0.2 * k))[4]["state"] for k in range(steps)]


@pytest.mark.parametrize("push", [(30.0, 0.05, 0.15), (-12.5, 0.0, 0.003), (0.0, 0.0, 1.0),
                                  (-0.0, 0.0, 1.0)])
def test_a_push_through_the_reset_option_acts_exactly_as_before(push):
    kwargs = dict(ALL_NOISE, control_period=0.005)
    by_hand = _pushed_by_hand(DIPSwingUpEnv(**kwargs), 3, push, 60)
    by_option = _pushed_by_option(DIPSwingUpEnv(**kwargs), 3, push, 60)
    assert _identical(by_hand, by_option)
    quiet = _pushed_by_option(DIPSwingUpEnv(**kwargs), 3, (0.0, 0.0, 0.0), 60)
    assert _identical(quiet, by_option) == (push[0] == 0.0)


def test_a_reset_without_the_push_removes_it_and_bad_pushes_are_refused():
    env = DIPSwingUpEnv(reset_noise_scale=0.0)
    env.reset(options={"push": (50.0, 0.0, 1.0)})
    pushed = env.step(0.0)[4]["state"]
    assert env.push == (50.0, 0.0, 1.0)
    env.reset()
    assert env.push is None
    plain = env.step(0.0)[4]["state"]
    assert pushed[2] > 0.0 and np.all(plain == 0.0)
    for bad in [(1.0, 2.0), (1.0, 0.5, 0.1), (np.nan, 0.0, 1.0), "push"]:
        with pytest.raises(ValueError, match="push"):
            env.reset(options={"push": bad})


def test_step_is_the_step_core_plus_the_reward():
    a, b = DIPSwingUpEnv(**ALL_NOISE), DIPSwingUpEnv(**ALL_NOISE)
    a.reset(seed=5, options={"push": (20.0, 0.02, 0.05)})
    b.reset(seed=5, options={"push": (20.0, 0.02, 0.05)})
    for k in range(30):
        action = np.array([25.0 * math.cos(0.4 * k)], np.float32)
        obs, reward, terminated, truncated, info = a.step(action)
        core = b.advance(action)
        assert np.array_equal(obs, core[0]) and np.array_equal(info["state"], core[1])
        assert np.array_equal(info["measured_state"], core[2])
        assert (info["applied_force"], info["commanded_force"], terminated) == core[3:]
        assert not truncated


def test_a_spawned_env_shares_the_model_and_nothing_else():
    env = DIPSwingUpEnv(**ALL_NOISE, param_scales={"m1": 1.1})
    twin = env.spawn()
    assert twin.model is env.model and twin.data is not env.data
    first = _rollout(env, seed=4)
    twin.reset(seed=9)
    twin.step(10.0)  # stepping the twin leaves the original's episode alone
    assert _identical(first, _rollout(twin, seed=4))
    env.reset(seed=4)
    twin.reset(seed=4)
    for k in range(20):
        assert np.array_equal(env.step(5.0)[0], twin.step(5.0)[0])
