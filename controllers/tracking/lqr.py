"""Linear-quadratic regulators on the sampled (zero-order-hold) cart-pendulum.

Three pieces:

* :func:`finite_horizon_dlqr`, the backward Riccati recursion for a time-varying
  discrete system (python-control has no time-varying LQR);
* :func:`balance_lqr`, the infinite-horizon regulator at the upright, from
  python-control's ``dlqr``;
* :func:`damping_robust_gain`, a balance gain that stays stable when one joint is
  damped far more than the model says: what Coulomb friction in that joint looks like
  to the loop (README, "What limits the triple's tracking").

Why discrete: the controllers run at the environment's control period with the
force held constant in between, so the exact sampled linearisation is the system
the gains act on; a continuous Riccati ODE would be right only as dt -> 0.

The weights are continuous-time densities: the cost is

    J = sum_k (e_k' Q e_k + du_k' R du_k) dt + e_N' S_f e_N,

so ``dlqr(A_d, B_d, Q dt, R dt)`` and the gains barely change with dt.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import control
import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize

from dip_env.model import ChainDynamics, wrap_angle_error

from controllers.optimal.jit import array_evaluator, compiled_function

__all__ = ["discretize", "finite_horizon_dlqr", "prepare_compiled_dlqr", "balance_lqr",
           "BalanceLQR", "actuated_balance_lqr", "ActuatedBalanceLQR", "damping_robust_gain",
           "DampingRobustGain", "DAMPING_TOPS", "DAMPING_RADIUS_BOUND", "damped_upright",
           "closed_loop_radii"]


def discretize(A, B, dt):
    """Zero-order-hold discretisation of a linear time-invariant system.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,) or (n, 1)
    dt : float
        Sample period (s).

    Returns
    -------
    Ad : ndarray, shape (n, n)
    Bd : ndarray, shape (n, 1)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


def finite_horizon_dlqr(Ad, Bd, Q, R, S_final, *, compiled: bool = False):
    """Backward Riccati recursion of the time-varying discrete LQR.

    Minimises ``sum_{k<N} (x_k' Q x_k + u_k' R u_k) + x_N' S_final x_N`` subject to
    ``x_{k+1} = Ad[k] x_k + Bd[k] u_k``, with the law ``u_k = -K[k] x_k``.

    Parameters
    ----------
    Ad : ndarray, shape (N, n, n)
    Bd : ndarray, shape (N, n, m)
    Q : ndarray, shape (n, n)
        Stage state weight (already multiplied by dt if it is a density).
    R : ndarray, shape (m, m)
        Stage input weight, positive definite.
    S_final : ndarray, shape (n, n)
        Terminal cost.
    compiled : bool
        For one input (m = 1): the whole sweep in one call of compiled code (the step
        below, compiled once per n and cached between processes, run N times by CasADi's
        ``mapaccum``), 20 times faster than the NumPy loop for n = 6 and N = 310. The
        same arithmetic, summed in another order: it agrees with the loop to about 1e-15
        relative, not bit for bit, so the default keeps the loop (every committed design
        is its bits); the re-planning controllers, whose design counts against the lead,
        take this.

    Returns
    -------
    K : ndarray, shape (N, m, n)
        Feedback gains.
    S : ndarray, shape (N + 1, n, n)
        Cost-to-go matrices, ``S[N] = S_final``; the optimal cost from x_0 is
        ``x_0' S[0] x_0``.
    """
    Ad = np.asarray(Ad, float)
    Bd = np.asarray(Bd, float)
    steps, n, _ = Ad.shape
    m = Bd.shape[2]
    Q = np.asarray(Q, float)
    R = np.asarray(R, float).reshape(m, m)
    if compiled and m == 1 and steps > 0:
        return _compiled_dlqr(Ad, Bd, Q, R, np.asarray(S_final, float))
    K = np.empty((steps, m, n))
    S = np.empty((steps + 1, n, n))
    S[steps] = S_final
    Ad_T = Ad.transpose(0, 2, 1)
    for k in range(steps - 1, -1, -1):
        A, A_T, B, Sn = Ad[k], Ad_T[k], Bd[k], S[k + 1]
        SB = Sn @ B
        if m == 1:
            # What numpy's solve (OpenBLAS's LAPACK) computes for the 1 x 1 system, times the
            # pivot's reciprocal, without the call's overhead, a third of the sweep's time.
            K[k] = (SB.T @ A) * (1.0 / (R + B.T @ SB)[0, 0])
        else:
            K[k] = np.linalg.solve(R + B.T @ SB, SB.T @ A)
        Sk = Q + A_T @ Sn @ A - A_T @ SB @ K[k]
        S[k] = 0.5 * (Sk + Sk.T)
    return K, S


@lru_cache(maxsize=16)
def _riccati_step(n: int) -> ca.Function:
    """One step of the single-input sweep, (S_{k+1}, A_k, B_k, Q, R) -> (S_k, K_k), compiled;
    matrices as column-major vectors."""
    S_next, A_vec = ca.SX.sym("S_next", n * n), ca.SX.sym("A", n * n)
    B, Q_vec, R = ca.SX.sym("B", n), ca.SX.sym("Q", n * n), ca.SX.sym("R", 1)
    S, A, Q = ca.reshape(S_next, n, n), ca.reshape(A_vec, n, n), ca.reshape(Q_vec, n, n)
    SB = ca.mtimes(S, B)
    K = ca.mtimes(SB.T, A) * (1.0 / (R + ca.mtimes(B.T, SB)))
    Sk = Q + ca.mtimes(ca.mtimes(A.T, S), A) - ca.mtimes(ca.mtimes(A.T, SB), K)
    step = ca.Function(f"riccati_step_n{n}", [S_next, A_vec, B, Q_vec, R],
                       [ca.vec(0.5 * (Sk + Sk.T)), K.T])
    return compiled_function(step)


@lru_cache(maxsize=64)
def _riccati_sweep(n: int, steps: int):
    """The step run ``steps`` times (last step first), on flat column inputs."""
    sweep = _riccati_step(n).mapaccum(f"riccati_sweep_n{n}_{steps}", steps, [0], [0])
    S_final, A = ca.MX.sym("S_final", n * n), ca.MX.sym("A", n * n * steps)
    B, Q, R = ca.MX.sym("B", n * steps), ca.MX.sym("Q", n * n), ca.MX.sym("R", 1)
    S, K = sweep(S_final, ca.reshape(A, n * n, steps), ca.reshape(B, n, steps), Q, R)
    return array_evaluator(ca.Function(f"riccati_n{n}_{steps}", [S_final, A, B, Q, R],
                                       [ca.vec(S), ca.vec(K)]))


def prepare_compiled_dlqr(n_state: int, steps: int) -> None:
    """Build (or load) the compiled sweep of ``finite_horizon_dlqr(..., compiled=True)`` for
    ``steps`` steps of an ``n_state``-dimensional system, so that its first call does not
    (6-10 ms per length, once per process, and the step's compilation once per machine)."""
    _riccati_sweep(int(n_state), int(steps))


def _compiled_dlqr(Ad, Bd, Q, R, S_final):
    steps, n, _ = Ad.shape
    column = lambda M: np.ascontiguousarray(M.T).reshape(-1, 1)  # noqa: E731 - column-major
    S, K = _riccati_sweep(n, steps)(
        column(S_final), Ad[::-1].transpose(0, 2, 1).reshape(-1, 1),
        Bd[::-1, :, 0].reshape(-1, 1), column(Q), R.reshape(1, 1))
    S_all = np.empty((steps + 1, n, n))
    S_all[:steps] = np.asarray(S).reshape(steps, n, n).transpose(0, 2, 1)[::-1]
    S_all[steps] = S_final
    return np.asarray(K).reshape(steps, 1, n)[::-1].copy(), S_all


@dataclass(frozen=True)
class BalanceLQR:
    """Infinite-horizon regulator about a fixed operating point.

    The law is ``u = u_eq - K @ wrap(x - x_eq)``, saturated by the caller.

    Attributes
    ----------
    K : ndarray, shape (n,)
        Gain (N per unit of state).
    S : ndarray, shape (n, n)
        Riccati solution of ``dlqr(Ad, Bd, Q dt, R dt)``; the cost-to-go of the
        linear closed loop is ``e' S e``.
    x_eq : ndarray, shape (n,)
        Operating point (the upright, cart at the centre).
    Ad, Bd : ndarray, shapes (n, n), (n, 1)
        The sampled linearisation the gain was designed on.
    dt : float
        Sample period (s).
    closed_loop_poles : ndarray, shape (n,)
        Eigenvalues of ``Ad - Bd K`` (inside the unit circle).
    """

    K: np.ndarray
    S: np.ndarray
    x_eq: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float
    closed_loop_poles: np.ndarray

    def __call__(self, x):
        """Force (N) for state x of shape (n,), before saturation."""
        return float(-self.K @ wrap_angle_error(np.asarray(x, float) - self.x_eq, self.x_eq.size // 2))

    def with_gain(self, K) -> "BalanceLQR":
        """The same regulator with another gain K of shape (n,); ``S`` stays the LQR's.

        Raises
        ------
        ValueError
            For a gain of the wrong shape or with a non-finite entry.
        """
        K = np.asarray(K, float)
        if K.shape != self.K.shape or not np.all(np.isfinite(K)):
            raise ValueError(f"the gain must be finite with shape {self.K.shape}, got {K!r}")
        poles = np.linalg.eigvals(self.Ad - self.Bd @ K.reshape(1, -1))
        return replace(self, K=K.copy(), closed_loop_poles=poles)


def balance_lqr(dynamics: ChainDynamics, Q, R, dt) -> BalanceLQR:
    """The upright balance LQR from python-control's ``dlqr``.

    Parameters
    ----------
    dynamics : ChainDynamics
        Nominal model.
    Q : ndarray, shape (n, n)
        State weight density (per second).
    R : float
        Input weight density (per second, 1/N^2).
    dt : float
        Control period (s).

    Returns
    -------
    BalanceLQR
    """
    x_eq = dynamics.upright_state.copy()
    A, B = dynamics.jacobians(x_eq, 0.0)
    Ad, Bd = discretize(A, B, dt)
    K, S, poles = control.dlqr(Ad, Bd, np.asarray(Q, float) * dt, np.atleast_2d(R) * dt)
    return BalanceLQR(K=np.asarray(K).ravel(), S=np.asarray(S), x_eq=x_eq, Ad=Ad, Bd=Bd,
                      dt=float(dt), closed_loop_poles=np.asarray(poles))


@dataclass(frozen=True)
class ActuatedBalanceLQR:
    """Balance regulator designed with the actuator: a delay and a first-order lag.

    The commands c_k act on the cart ``delay_steps`` periods later, through the
    lag f' = (c - f) / lag. The regulator's state is the augmented

        z_k = [x_k - x_eq, f_k, c_{k-D}, ..., c_{k-1}],

    with f_k the lagged force at the start of period k (left out without a lag)
    and the D = ``delay_steps`` commands still in flight (oldest first); with a
    weight on the command's rate and D = 0 the last command c_{k-1} is one more
    state (``memory``). The law
    is ``c_k = -K @ z_k``; the plain :class:`BalanceLQR` is the case D = 0 and
    lag = 0. Designed on the sampled augmented system, its gains know the phase
    the actuator costs, which a regulator designed without it (and a prediction
    over a pure delay) does not.

    Attributes
    ----------
    K : ndarray, shape (n + n_lag + D,)
        Gain on z (N per unit of state, N per N of lagged force or command).
    S : ndarray, shape (n + n_lag + D, n + n_lag + D)
        Riccati solution on z.
    x_eq : ndarray, shape (n,)
        Operating point (the upright, cart at the centre).
    Ad, Bd : ndarray, shapes (m, m), (m, 1)
        The sampled augmented system, m = n + n_lag + D.
    dt : float
        Sample period (s).
    delay_steps : int
        D.
    lag : float
        Time constant (s) of the lag; 0 for none.
    closed_loop_poles : ndarray, shape (m,)
        Eigenvalues of ``Ad - Bd K``.
    memory : bool
        Whether z ends with the last command (D = 0 and a rate weight).
    """

    K: np.ndarray
    S: np.ndarray
    x_eq: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float
    delay_steps: int
    lag: float
    closed_loop_poles: np.ndarray
    memory: bool = False

    @property
    def n_lag(self) -> int:
        """1 with a lag state, 0 without."""
        return 1 if self.lag > 0 else 0

    def command(self, error, lagged_force: float, in_flight, previous: float = 0.0) -> float:
        """Command (N) for the state error, lagged force and commands in flight.

        Parameters
        ----------
        error : ndarray, shape (n,)
            x - x_eq, angles wrapped.
        lagged_force : float
            f_k (N); ignored without a lag.
        in_flight : sequence of float, length D
            c_{k-D}, ..., c_{k-1} (N), oldest first.
        previous : float
            c_{k-1} (N); read only with ``memory``.

        Returns
        -------
        float
            c_k before saturation.
        """
        in_flight = np.asarray(in_flight, float).reshape(-1)
        if in_flight.size != self.delay_steps:
            raise ValueError(f"need {self.delay_steps} commands in flight, got {in_flight.size}")
        z = np.concatenate([np.asarray(error, float), [lagged_force][:self.n_lag], in_flight,
                            [previous][:int(self.memory)]])
        return float(-self.K @ z)


def actuated_balance_lqr(dynamics: ChainDynamics, Q, R, dt, *, delay_steps: int = 0,
                         lag: float = 0.0, command_rate: float | None = None
                         ) -> ActuatedBalanceLQR:
    """The upright balance LQR designed on the model with the actuator's delay and lag.

    Parameters
    ----------
    dynamics : ChainDynamics
        Nominal model.
    Q : ndarray, shape (n, n)
        State weight density (per second); the lagged force and the commands in
        flight are not weighted.
    R : float
        Command weight density (per second, 1/N^2).
    dt : float
        Control period (s).
    delay_steps : int
        Whole periods between a command and the start of its action (D >= 0).
    lag : float
        Time constant (s) of the first-order lag after the delay (>= 0).
    command_rate : float, optional
        Bryson excursion of the command's rate (N/s): adds the cost
        (dc/dt)^2 / command_rate^2 per second, so the regulator sends less of
        its estimate's high-frequency noise on to the cart. None: no such cost.

    Returns
    -------
    ActuatedBalanceLQR
        With D = 0 and lag = 0 its K and S are those of :func:`balance_lqr`.
    """
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
    if not (np.isfinite(lag) and lag >= 0):
        raise ValueError(f"lag must be a non-negative time (s), got {lag}")
    D = int(delay_steps)
    x_eq = dynamics.upright_state.copy()
    A, B = dynamics.jacobians(x_eq, 0.0)
    n = A.shape[0]
    B = np.asarray(B, float).reshape(n)
    if lag > 0:
        # [x; f]' = [[A, B], [0, -1/lag]] [x; f] + [0; 1/lag] c, c held over the period.
        Ac = np.zeros((n + 1, n + 1))
        Ac[:n, :n], Ac[:n, n], Ac[n, n] = A, B, -1.0 / lag
        Bc = np.zeros(n + 1)
        Bc[n] = 1.0 / lag
        Phi, Gam = discretize(Ac, Bc, dt)
    else:
        Phi, Gam = discretize(A, B, dt)
    p = Phi.shape[0]
    memory = command_rate is not None and D == 0
    m = p + D + int(memory)
    Ad = np.zeros((m, m))
    Bd = np.zeros((m, 1))
    Ad[:p, :p] = Phi
    if D:
        # The oldest command in flight reaches the actuator; the rest shift on.
        Ad[:p, p] = Gam[:, 0]
        Ad[p:m - 1, p + 1:m] = np.eye(D - 1)
        Bd[m - 1, 0] = 1.0
    else:
        Bd[:p, 0] = Gam[:, 0]
        if memory:
            Bd[m - 1, 0] = 1.0
    Qz = np.zeros((m, m))
    Qz[:n, :n] = np.asarray(Q, float) * dt
    Rz = np.atleast_2d(R) * dt
    Nz = np.zeros((m, 1))
    if command_rate is not None:
        if not (np.isfinite(command_rate) and command_rate > 0):
            raise ValueError(f"command_rate must be a positive rate (N/s), got {command_rate}")
        # dt ((c_k - c_{k-1}) / dt)^2 / rate^2, with c_{k-1} the last state of z.
        r = 1.0 / (command_rate ** 2 * dt)
        e = np.zeros(m)
        e[m - 1] = 1.0
        Qz += r * np.outer(e, e)
        Rz = Rz + r
        Nz[:, 0] = -r * e
    K, S, poles = control.dlqr(Ad, Bd, Qz, Rz, Nz)
    return ActuatedBalanceLQR(K=np.asarray(K).ravel(), S=np.asarray(S), x_eq=x_eq, Ad=Ad, Bd=Bd,
                              dt=float(dt), delay_steps=D, lag=float(lag),
                              closed_loop_poles=np.asarray(poles), memory=memory)


#: Continuation of :func:`damping_robust_gain`: the largest added damping (N m s/rad) of
#: the family, raised step by step while a gain meets the bound.
DAMPING_TOPS = (0.02, 0.05, 0.075, 0.1, 0.125, 0.15, 0.2, 0.3, 0.5)
#: Largest spectral radius (per control period) every member of the family must keep:
#: at 5 ms, 0.998 is a decay time constant of 2.5 s, against the triple's LQR's 1.4 s.
DAMPING_RADIUS_BOUND = 0.998
_SMALLEST_ADDED_DAMPING = 0.01  # N m s/rad, the family's smallest non-zero member
_FAMILY_LEVELS = 6              # non-zero members of the family, geometrically spaced


@dataclass(frozen=True)
class DampingRobustGain:
    """A balance gain stable with extra damping in one joint (:func:`damping_robust_gain`).

    Attributes
    ----------
    K : ndarray, shape (n,)
        The gain (law u = -K (x - x_eq)).
    joint : int
        The joint (1-based, joint 1 on the cart) whose damping the family varies.
    added_damping : float
        Largest added damping (N m s/rad) for which the gain meets the bound; 0 when
        no step of the continuation did (then ``K`` is the LQR's).
    spectral_radius : float
        Largest spectral radius of the closed loop over that family.
    lqr_spectral_radius : float
        The same for the LQR's gain, over the same family.
    """

    K: np.ndarray
    joint: int
    added_damping: float
    spectral_radius: float
    lqr_spectral_radius: float


def damped_upright(dynamics: ChainDynamics, added_damping, dt: float):
    """The sampled (zero-order-hold) upright linearisation with more joint damping.

    Parameters
    ----------
    dynamics : ChainDynamics
    added_damping : sequence of float, length N
        Viscous damping (N m s/rad) added to each joint's ``joint_damping``.
    dt : float
        Sample period (s).

    Returns
    -------
    Ad : ndarray, shape (n, n)
    Bd : ndarray, shape (n, 1)
    """
    params = dynamics.params
    damping = np.asarray(params.joint_damping, float) + np.asarray(added_damping, float)
    damped = ChainDynamics(replace(params, joint_damping=tuple(damping)))
    A, B = damped.jacobians(damped.upright_state, 0.0)
    return discretize(A, B, dt)


def closed_loop_radii(K, Ads, Bds) -> np.ndarray:
    """Spectral radius of ``Ad - Bd K`` for each system of a stack.

    Parameters
    ----------
    K : ndarray, shape (n,)
    Ads : ndarray, shape (M, n, n)
    Bds : ndarray, shape (M, n, 1)

    Returns
    -------
    ndarray, shape (M,)
    """
    K = np.asarray(K, float)
    return np.abs(np.linalg.eigvals(Ads - Bds @ K.reshape(1, 1, -1))).max(axis=1)


def _joint_family(dynamics: ChainDynamics, joint: int, smallest: float, top: float, dt: float):
    """Stacked ``damped_upright`` with 0 and ``_FAMILY_LEVELS`` added dampings from smallest
    to top in joint."""
    systems = []
    for added in [0.0, *np.geomspace(smallest, top, _FAMILY_LEVELS)]:
        extra = np.zeros(dynamics.params.n_links)
        extra[joint - 1] = added
        systems.append(damped_upright(dynamics, extra, dt))
    return np.array([a for a, _ in systems]), np.array([b for _, b in systems])


def damping_robust_gain(dynamics: ChainDynamics, K, dt: float, *, joint: int,
                        tops=DAMPING_TOPS, radius_bound: float = DAMPING_RADIUS_BOUND,
                        damping_scale: float = 1.0) -> DampingRobustGain:
    """A static balance gain that stays stable with one joint damped far beyond the model.

    Coulomb friction F in a joint acts on a loop oscillating at amplitude A and
    frequency omega like viscous damping 4 F / (pi A omega) (its describing function):
    large for small motion, small for large. A limit cycle settles at the amplitude
    whose equivalent damping turns the loop unstable, so a gain that stays stable up to
    more damping holds a smaller cycle. The LQR's gain, tuned to the model's light
    damping, does not: for the triple of ``tip.yaml``, 0.1 N m s/rad more in joint 3
    makes it unstable, and 0.005 N m of friction there holds it in a 0.06 rad cycle.

    The family is the upright linearisation of ``dynamics`` sampled at ``dt`` (zero-order
    hold) with 0 and six added dampings from 0.01 N m s/rad up to a top value (geometric)
    in ``joint``. Starting from ``K``, a local search (BFGS on the gain, each entry
    scaled by its LQR magnitude) minimises the largest spectral radius over the family;
    the top is raised through ``tops``, each search starting from the last gain, until
    the radius no longer stays below ``radius_bound``. The gain of the last top that met
    it is returned. A local search: a gain robust to more may exist.

    Parameters
    ----------
    dynamics : ChainDynamics
        The design model.
    K : ndarray, shape (2(N+1),)
        The starting gain, usually the balance LQR's (:func:`balance_lqr`).
    dt : float
        Control period (s).
    joint : int
        1-based joint (1 is the cart's) whose damping the family varies.
    tops : sequence of float
        Increasing largest added dampings (N m s/rad, each above 0.01) of the continuation.
    radius_bound : float
        In (0, 1): the largest spectral radius per period allowed over the family.
    damping_scale : float
        Every added damping of the family (its smallest member and ``tops``) times this:
        1 for the triple the family was chosen on, the ratio of another pendulum's damping
        unit (gravity moment / natural frequency) to the triple's for that pendulum
        (:attr:`controllers.tracking.tvlqr.TVLQRSettings.friction_robust_scale`).

    Returns
    -------
    DampingRobustGain

    Raises
    ------
    ValueError
        For a joint outside 1..N, a gain of the wrong shape, tops that are not increasing
        and above 0.01, or a bound outside (0, 1).
    """
    n_links = dynamics.params.n_links
    K = np.asarray(K, float).ravel()
    if K.shape != (dynamics.n_state,) or not np.all(np.isfinite(K)):
        raise ValueError(f"K must be a finite gain of shape ({dynamics.n_state},), got {K!r}")
    if int(joint) != joint or not 1 <= joint <= n_links:
        raise ValueError(f"joint must be one of 1..{n_links}, got {joint!r}")
    tops = [float(t) for t in tops]
    if not tops or tops[0] <= _SMALLEST_ADDED_DAMPING or np.any(np.diff(tops) <= 0):
        raise ValueError(f"tops must increase from above {_SMALLEST_ADDED_DAMPING} N m s/rad, "
                         f"got {tops}")
    if not 0 < radius_bound < 1:
        raise ValueError(f"radius_bound must lie in (0, 1), got {radius_bound}")
    if not (np.isfinite(damping_scale) and damping_scale > 0):
        raise ValueError(f"damping_scale must be positive and finite, got {damping_scale!r}")
    scale = np.abs(K)
    z = np.zeros_like(K)
    best = None  # (gain, top, radius, family) of the last top that met the bound
    smallest = _SMALLEST_ADDED_DAMPING * damping_scale
    for top in (t * damping_scale for t in tops):
        family = _joint_family(dynamics, int(joint), smallest, top, dt)

        def largest(z, family=family):
            return float(closed_loop_radii(K + z * scale, *family).max())

        # Two rounds: BFGS on this non-smooth maximum often stops early the first time.
        for _ in range(2):
            z = minimize(largest, z, method="BFGS", options={"maxiter": 600, "gtol": 1e-12}).x
        radius = largest(z)
        if radius >= radius_bound:
            break
        best = (K + z * scale, top, radius, family)
    if best is None:  # the first top failed (``family`` is its): the LQR's gain stays
        best = (K.copy(), 0.0, float(closed_loop_radii(K, *family).max()), family)
    gain, top, radius, family = best
    return DampingRobustGain(K=gain, joint=int(joint), added_damping=top, spectral_radius=radius,
                             lqr_spectral_radius=float(closed_loop_radii(K, *family).max()))
