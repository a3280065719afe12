"""The rig's actuator as the controller models it: a delay, then the motor's first-order lag.

The force on the cart follows the command ``delay_steps`` periods late through
f' = (c - f) / lag. :func:`actuator_forces` gives the mean force over each period, what the
sampled equations of identification need; :class:`FirstOrderLag` advances the same lag one
period at a time in the loop; :func:`dither_command` and :class:`Dither` size a square wave
that moves the cart through the lag as much as it would without it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["actuator_forces", "FirstOrderLag", "dither_command", "Dither"]


def actuator_forces(commands, delay_steps: int, lag: float, dt: float, *, initial: float = 0.0):
    """Mean force on the cart over each period, for commands held over the periods.

    The actuator applies command k at period k + ``delay_steps`` (zero before) through a
    first-order lag f' = (c - f) / lag.

    Parameters
    ----------
    commands : array_like, shape (m,)
        Commanded forces (N), one per control period.
    delay_steps : int
        Delay in periods.
    lag : float
        Time constant (s); 0 for none.
    dt : float
        Period (s).
    initial : float
        Lagged force at the start (N).

    Returns
    -------
    mean : ndarray, shape (m,)
        Mean force over each period (N), what the sampled equations of motion need.
    final : float
        The lagged force at the end of the last period (N).
    """
    commands = np.asarray(commands, float).reshape(-1)
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
    if not (np.isfinite(lag) and lag >= 0):
        raise ValueError(f"lag must be a non-negative time (s), got {lag}")
    m = commands.size
    held = np.concatenate([np.zeros(min(m, int(delay_steps))), commands])[:m]
    if lag == 0:
        return held, (float(held[-1]) if held.size else float(initial))
    a = np.exp(-dt / lag)
    # Mean of c + (f0 - c) exp(-s / lag) over one period.
    w = lag / dt * (1.0 - a)
    mean = np.empty_like(held)
    f = float(initial)
    for k, c in enumerate(held):
        mean[k] = c + (f - c) * w
        f = c + (f - c) * a
    return mean, f


class FirstOrderLag:
    """The lag f' = (c - f) / tau advanced by one period of a held command.

    Parameters
    ----------
    lag : float
        tau (s); 0 for none (the force is the command).
    dt : float
        Period (s).

    Attributes
    ----------
    decay : float
        exp(-dt / tau): what is left of the force's distance to the command after a period.
    mean_weight : float
        tau / dt (1 - decay): the weight of that distance at the start in the period's mean.
    """

    def __init__(self, lag: float, dt: float):
        self.decay = np.exp(-dt / lag) if lag > 0 else 0.0
        self.mean_weight = lag / dt * (1.0 - self.decay) if lag > 0 else 0.0

    def step(self, force: float, command: float) -> tuple[float, float]:
        """The mean force (N) over the period and the force at its end, from ``force`` (N)."""
        return (command + (force - command) * self.mean_weight,
                command + (force - command) * self.decay)

    def end(self, force: float, command: float) -> float:
        """The force (N) at the end of the period, from ``force`` (N) at its start."""
        return command + (force - command) * self.decay


def dither_command(amplitude: float, half_period: float, lag: float) -> float:
    """Command (N) of a square wave that, through a first-order lag, moves the cart as much
    as a square wave of ``amplitude`` applied directly.

    What keeps a joint slipping is the rate the dither gives it, and a rate swing is the
    area of one lobe of the force. In steady state a command square of +-c through the lag
    f' = (c - f) / lag swings between +-c T, T = tanh(h / (2 lag)); each lobe (between two
    zero crossings) has the area c (h - 2 lag ln(1 + T) - lag + lag (1 + T) exp(-h / lag)
    + lag T), against c h without the lag.

    Parameters
    ----------
    amplitude : float
        Amplitude (N) of the equivalent square wave on the cart.
    half_period : float
        h (s).
    lag : float
        Time constant (s) of the lag; 0 for none.

    Returns
    -------
    float
        The command's amplitude c (N).
    """
    if lag == 0:
        return float(amplitude)
    h, T = half_period, np.tanh(half_period / (2 * lag))
    lobe = (h - 2 * lag * np.log1p(T) - lag + lag * (1 + T) * np.exp(-h / lag) + lag * T)
    return float(amplitude) * h / lobe


class Dither:
    """The dither's command: a square wave of :func:`dither_command`'s amplitude.

    Parameters
    ----------
    amplitude : float
        Amplitude (N) of the equivalent square wave on the cart; 0 for none.
    period : int
        Period in control periods, even.
    dt : float
        Control period (s).
    lag : float
        Time constant (s) of the modelled lag.

    Attributes
    ----------
    command_amplitude : float
        The command's amplitude (N); 0 for no dither.
    """

    def __init__(self, amplitude: float, period: int, dt: float, lag: float):
        self.half = int(period) // 2
        self.command_amplitude = dither_command(amplitude, self.half * dt, lag)

    def command(self, k: int) -> float:
        """The command (N) k periods after the dither's start: + for the first half period."""
        return self.command_amplitude * (1.0 if k % (2 * self.half) < self.half else -1.0)
