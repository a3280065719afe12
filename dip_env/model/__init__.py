"""The cart-pendulum model in one place: parameters, equations of motion, MJCF."""

from .dynamics import ChainDynamics, symbolic_terms
from .params import PendulumParams

__all__ = ["ChainDynamics", "PendulumParams", "symbolic_terms"]
