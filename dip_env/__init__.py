"""Optimal swing-up of a double inverted pendulum on a cart.

Importing the package registers the Gymnasium environments ``DIPSwingUp-v0``
(:class:`dip_env.env.DIPSwingUpEnv`, the paper's double pendulum, or any pendulum with
``pendulum=NAME|FILE|PendulumParams``) and ``TIPSwingUp-v0`` (the same with the shipped
triple pendulum): ``gymnasium.make("DIPSwingUp-v0")`` after ``import dip_env``, or
``gymnasium.make("dip_env:DIPSwingUp-v0")`` without it.
"""

import os as _os
import sys as _sys

# MuJoCo picks its OpenGL backend when it is first imported: without a display,
# use EGL so that render_mode="rgb_array" works headless.
if _sys.platform.startswith("linux") and not (_os.environ.get("DISPLAY")
                                               or _os.environ.get("WAYLAND_DISPLAY")):
    _os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register as _register  # noqa: E402

#: Steps of one episode: 10 s at the default control period of 0.01 s.
MAX_EPISODE_STEPS = 1000

_register(
    id="DIPSwingUp-v0",
    entry_point="dip_env.env:DIPSwingUpEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)
# The triple pendulum of dip_env/pendulums/tip.yaml on the same environment.
_register(
    id="TIPSwingUp-v0",
    entry_point="dip_env.env:DIPSwingUpEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
    kwargs={"pendulum": "tip"},
)

__all__ = ["MAX_EPISODE_STEPS"]
