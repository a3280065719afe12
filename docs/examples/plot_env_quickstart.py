"""
Environment quickstart
======================

Make ``DIPSwingUp-v0``, reset it, shake the cart for a second and look at a rendered frame.
Importing :mod:`dip_env` registers the environment (and picks MuJoCo's EGL backend when there
is no display, so rendering works headless).
"""

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import dip_env  # noqa: F401  (registers DIPSwingUp-v0 and TIPSwingUp-v0)

env = gym.make("DIPSwingUp-v0", render_mode="rgb_array")
obs, info = env.reset(seed=0)
print("observation", obs.shape, "action space", env.action_space)

# %%
# Step it: a 10 N cosine force at 1 Hz for 100 steps (the control period is 10 ms), which moves
# the cart up to about 0.2 m and back and sets the links swinging. ``info["state"]`` is the
# paper's true state with absolute angles from the downward vertical; an episode ends
# (``terminated``) when the cart leaves the track.
states, rewards = [], []
for k in range(100):
    force = 10.0 * np.cos(2.0 * np.pi * 0.01 * k)
    obs, reward, terminated, truncated, info = env.step(np.array([force], np.float32))
    states.append(info["state"])
    rewards.append(reward)
    if terminated or truncated:
        break
states = np.array(states)
t = 0.01 * np.arange(1, len(states) + 1)

fig, (ax_state, ax_reward) = plt.subplots(2, 1, sharex=True, figsize=(6, 4.5))
ax_state.plot(t, states[:, 0], label="cart x (m)")
ax_state.plot(t, states[:, 1], label="th1 (rad)")
ax_state.plot(t, states[:, 2], label="th2 (rad)")
ax_state.legend(fontsize=8)
ax_reward.plot(t, rewards)
ax_reward.set_ylabel("reward")
ax_reward.set_xlabel("t (s)")
fig.tight_layout()

# %%
# A rendered frame (640 x 480 RGB) at the end.
frame = env.render()
env.close()
fig, ax = plt.subplots(figsize=(6, 4.5))
ax.imshow(frame)
ax.set_axis_off()
ax.set_title(f"t = {t[-1]:.2f} s")
