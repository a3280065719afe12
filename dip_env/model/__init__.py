"""The cart-pendulum model in one place: parameters, equations of motion, MJCF."""

from .angles import upright_error, wrap_angle, wrap_angle_error
from .dynamics import (ChainDynamics, accelerations_from_terms, lumped_parameter_names,
                       lumped_parameters, lumped_terms, params_from_lumped, symbolic_terms)
from .params import PendulumParams
from .pendulums import (DEFAULT_PENDULUM, PendulumFileError, is_shipped, load_pendulum,
                        pendulum_names, pendulum_record, resolve_pendulum, save_pendulum,
                        shipped_pendulums)

__all__ = ["ChainDynamics", "PendulumParams", "symbolic_terms", "accelerations_from_terms",
           "lumped_terms", "lumped_parameters", "lumped_parameter_names", "params_from_lumped",
           "wrap_angle", "wrap_angle_error", "upright_error", "load_pendulum", "save_pendulum",
           "pendulum_names", "shipped_pendulums", "is_shipped", "resolve_pendulum",
           "pendulum_record", "DEFAULT_PENDULUM", "PendulumFileError"]
