"""The cart-pendulum model in one place: parameters, equations of motion, MJCF."""

from .angles import upright_error, wrap_angle, wrap_angle_error
from .dynamics import (ChainDynamics, accelerations_from_terms, lumped_parameter_names,
                       lumped_parameters, lumped_terms, params_from_lumped, symbolic_terms)
from .params import PendulumParams
from .pendulums import (DEFAULT_PENDULUM, PendulumFileError, load_pendulum, pendulum_names,
                        resolve_pendulum, save_pendulum)

__all__ = ["ChainDynamics", "PendulumParams", "symbolic_terms", "accelerations_from_terms",
           "lumped_terms", "lumped_parameters", "lumped_parameter_names", "params_from_lumped",
           "wrap_angle", "wrap_angle_error", "upright_error", "load_pendulum", "save_pendulum",
           "pendulum_names", "resolve_pendulum", "DEFAULT_PENDULUM", "PendulumFileError"]
