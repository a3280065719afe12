"""The actuator's latency from identifications of one record with different delays.

Identified with each whole delay, the cart equation's residual is smallest near the latency
of the actuator as a whole (delay and lag together): a parabola through the smallest residual
and its neighbours places it between periods.
"""

from __future__ import annotations

__all__ = ["identified_latency", "balance_delay_from_residuals"]


def identified_latency(residuals: dict) -> float:
    """The delay (periods, fractional) at the minimum of the cart row's residual.

    Parameters
    ----------
    residuals : dict of int to float
        The cart equation's residual RMS (N s) identified with each whole delay.

    Returns
    -------
    float
        The vertex of the parabola through the smallest residual and its two
        neighbours; the smallest residual's delay where a neighbour is missing.
    """
    best = min(residuals, key=residuals.get)
    if best - 1 not in residuals or best + 1 not in residuals:
        return float(best)
    r0, r1, r2 = residuals[best - 1], residuals[best], residuals[best + 1]
    curvature = r0 - 2 * r1 + r2
    return float(best + 0.5 * (r0 - r2) / curvature) if curvature > 0 else float(best)


def balance_delay_from_residuals(residuals: dict, assumed: int, *, mismatch: int) -> int | None:
    """The whole delay (periods) to balance with, or None to keep the assumed one.

    The identified delay (:func:`identified_latency`, rounded) when it is shorter
    than the assumed one; when it is at least ``mismatch`` periods longer, one period
    less than it; None otherwise, or when the smallest residual
    is at the longest delay tried (the fit still improves there, so something other
    than the delay is wrong with it). The balance tolerates a delay assumed a period
    short far better than a period long, and the identification reads a lag longer
    than the assumed one as more delay: so it shortens freely and lengthens only for
    a gross mismatch, and then not all the way.

    Parameters
    ----------
    residuals : dict of int to float
        The cart equation's residual RMS (N s) identified with each whole delay (periods).
    assumed : int
        The delay (periods) assumed so far.
    mismatch : int
        How many periods longer than ``assumed`` the identified delay must be to be taken.

    Returns
    -------
    int or None
        The delay (periods) to switch to, or None to keep ``assumed``.
    """
    best = min(residuals, key=residuals.get)
    if best == max(residuals):
        return None
    delay = max(0, int(round(identified_latency(residuals))))
    if delay >= int(assumed) + int(mismatch):
        return delay - 1
    return delay if delay < int(assumed) else None
