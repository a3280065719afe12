"""Time-varying LQR tracking of a swing-up trajectory, then LQR balance at the upright.

The controller samples at the environment's control period dt and holds the force
in between. Along the reference it uses the exact sampled linearisation: the
variational equations

    dPhi/dt = A(t) Phi,   dGamma/dt = A(t) Gamma + B(t),

integrated by RK4 over each interval with A(t), B(t) the exact Jacobians of the
model along x_ref(t), u_ref(t). The discrete Riccati recursion runs backwards
from the balance LQR's cost-to-go, so the hand-over at t_f is smooth.

Control law (k = round(t / dt)):

    k <  K_steps:  u = u_ff[k] - K[k] wrap(x - x_ref[k])
    k >= K_steps:  u = -K_bal wrap(x - x_up)

saturated at the force limit; u_ff[k] is the reference force averaged over the
interval, which is what a held force should be.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dip_env.model import ChainDynamics, PendulumParams, wrap_angle_error
from dip_env.observation import state_from_observation
from dip_env.protocols import ReferenceTrajectory

from controllers._batched import dot_rows, matvec_rows
from controllers.derived import scaled_excursions, scaling
from controllers.estimation.kalman import Estimator
from controllers.tracking.lqr import (BalanceLQR, balance_lqr, damping_robust_gain,
                                      finite_horizon_dlqr, prepare_compiled_dlqr)
from controllers.tuning import load_settings

__all__ = ["TVLQRResult", "TVLQRSettings", "design_tvlqr", "TVLQRController", "bryson_weights",
           "INITIAL_EXCURSIONS", "with_balance", "with_balance_gain",
           "friction_robust_balance_gain", "REPLAN_DESIGN_SUBSTEPS", "prepare_replan_design"]

_SUBSTEPS = 10
#: RK4 steps per control period of a re-plan's design (``design_tvlqr``'s ``substeps``): its
#: gains then differ from 10 steps' by 1e-6 relative (the DIP's and the triple's swings at
#: 5 ms), far below the identified model's own error, at 0.4 of the linearisation's work.
REPLAN_DESIGN_SUBSTEPS = 4


def bryson_weights(e_x, e_th, e_xd, e_thd, u, n_links: int = 2):
    """Bryson's rule: Q = diag(1 / e_max^2), R = 1 / u_max^2.

    Parameters
    ----------
    e_x, e_xd : float
        Acceptable excursions of the cart (m) and the cart rate (m/s).
    e_th, e_thd : float or sequence of float, length N
        Acceptable excursions of each angle (rad) and each angular rate (rad/s):
        one for all links, or one per link (link 1 first).
    u : float
        Acceptable corrective force (N).
    n_links : int
        N.

    Returns
    -------
    Q : ndarray, shape (2(N+1), 2(N+1))
        State weight density (1/s per unit^2).
    R : float
        Force weight density (1/(N^2 s)).
    """
    def per_link(name, value):
        value = np.atleast_1d(np.asarray(value, float))
        if value.size == 1:
            return np.repeat(value, n_links)
        if value.shape != (n_links,):
            raise ValueError(f"{name} must be one number or one per link ({n_links}), "
                             f"got {value.tolist()}")
        return value

    e_max = np.concatenate([[float(e_x)], per_link("e_th", e_th), [float(e_xd)],
                            per_link("e_thd", e_thd)])
    if not np.all(np.isfinite(e_max) & (e_max > 0)) or not (np.isfinite(u) and u > 0):
        raise ValueError(f"excursions must be positive and finite, got {e_max.tolist()} and u={u}")
    return np.diag(1.0 / e_max ** 2), 1.0 / float(u) ** 2


#: Excursions of the first design, picked by hand: 5 cm, 0.05 rad, 0.5 m/s, 1 rad/s, 10 N.
#: A fixed reference point, not a tuned value: the ``tvlqr-initial`` controller of the
#: benchmark, which shows what the tuning of :class:`TVLQRSettings` gained.
INITIAL_EXCURSIONS = {"e_x": 0.05, "e_th": 0.05, "e_xd": 0.5, "e_thd": 1.0, "u": 10.0}


def _positive(owner: str, name: str, value, per_link: bool = False):
    """``value`` as a float (or, with ``per_link``, a float or a tuple of floats), checked > 0."""
    values = value if per_link and isinstance(value, (tuple, list)) else (value,)
    try:
        checked = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        checked = ()
    if (not checked or any(isinstance(v, bool) for v in values)
            or not all(np.isfinite(v) and v > 0 for v in checked)):
        kind = "a positive number or a list of them, one per link" if per_link else \
            "a positive number"
        raise ValueError(f"{owner}.{name} must be {kind}, got {value!r}")
    return checked if per_link and isinstance(value, (tuple, list)) else checked[0]


@dataclass(frozen=True)
class TVLQRSettings:
    """The tuned choices of the TVLQR design: Bryson excursions and the balance's robustness.

    The defaults are the DIP's; :meth:`for_pendulum` loads the values tuned for a shipped
    pendulum (``controllers/tuned/<pendulum>/tvlqr.yaml``, see :mod:`controllers.tuning`; why
    these values: ``docs/design/tracking_tuning.md``), or :meth:`derived` for any other.

    Attributes
    ----------
    e_x : float
        Acceptable cart excursion (m).
    e_th : float or tuple of float
        Acceptable angle excursion (rad): one for all links, or one per link (link 1 first).
    e_xd : float
        Acceptable cart rate excursion (m/s).
    e_thd : float or tuple of float
        Acceptable angular rate excursion (rad/s), as ``e_th``.
    u : float
        Acceptable corrective force (N).
    friction_robust_joint : int or None
        The joint (1 = the lowest link's) whose Coulomb friction the balance gain after t_f
        is made robust to (:func:`friction_robust_balance_gain`), or None for the balance
        LQR's own gain.
    friction_robust_scale : float
        The added dampings (N m s/rad) that robustness is sought over, as a multiple of
        those chosen on the triple (:data:`controllers.tracking.lqr.DAMPING_TOPS`): 1 there.
    """

    e_x: float = 0.4311
    e_th: float | tuple = 0.1488
    e_xd: float = 0.2307
    e_thd: float | tuple = 18.1308
    u: float = 2.2144
    friction_robust_joint: int | None = None
    friction_robust_scale: float = 1.0

    def __post_init__(self):
        for name in ("e_x", "e_th", "e_xd", "e_thd", "u"):
            checked = _positive("TVLQRSettings", name, getattr(self, name),
                                per_link=name in ("e_th", "e_thd"))
            object.__setattr__(self, name, checked)
        joint = self.friction_robust_joint
        if joint is not None and (isinstance(joint, bool) or not isinstance(joint, int)
                                  or joint < 1):
            raise ValueError(f"TVLQRSettings.friction_robust_joint must be a joint number "
                             f"(1 or more) or None, got {joint!r}")
        object.__setattr__(self, "friction_robust_scale", _positive(
            "TVLQRSettings", "friction_robust_scale", self.friction_robust_scale))

    @classmethod
    def for_pendulum(cls, params: PendulumParams) -> "TVLQRSettings":
        """The settings of a pendulum (:func:`controllers.tuning.load_settings`): its tuned
        file's, or those :meth:`derived` from the reference's."""
        return load_settings(cls, params, "tvlqr")

    @classmethod
    def derived(cls, params: PendulumParams, reference: PendulumParams,
                tuned: "TVLQRSettings") -> "TVLQRSettings":
        """The settings of a pendulum nobody tuned, from those tuned for ``reference``.

        The excursions by :func:`controllers.derived.scaled_excursions` (``e_x`` by the
        track, ``e_th`` unchanged, ``e_xd`` by track x natural frequency, ``e_thd`` by the
        natural frequency, ``u`` by the weight); ``friction_robust_joint`` the same joint
        counted from the top (the triple's 3 is a four-link pendulum's 4);
        ``friction_robust_scale`` by the damping unit, gravity moment / natural frequency
        (a damping in N m s/rad is a moment times a time).
        """
        s = scaling(params, reference)
        joint = tuned.friction_robust_joint
        if joint is not None:
            joint = max(1, joint + params.n_links - reference.n_links)
        return cls(**scaled_excursions(tuned.excursions, s), friction_robust_joint=joint,
                   friction_robust_scale=tuned.friction_robust_scale * s.moment * s.time)

    @property
    def excursions(self) -> dict:
        """The :func:`bryson_weights` keywords ``e_x, e_th, e_xd, e_thd, u`` (a fresh dict)."""
        return {"e_x": self.e_x, "e_th": self.e_th, "e_xd": self.e_xd, "e_thd": self.e_thd,
                "u": self.u}

    def weights(self, n_links: int):
        """Q, R of :func:`bryson_weights` for N links from these excursions."""
        return bryson_weights(**self.excursions, n_links=n_links)


@dataclass(frozen=True)
class TVLQRResult:
    """Finite-horizon LQR along a reference, as Drake's FiniteHorizonLinearQuadraticRegulator.

    Attributes
    ----------
    t : ndarray, shape (K+1,)
        Sample times k dt (s); t[K] = t_f.
    x_ref : ndarray, shape (K+1, n)
        Reference state at the sample times.
    u_ref : ndarray, shape (K,)
        Interval-averaged reference force (N).
    K : ndarray, shape (K, n)
        Feedback gains; u = u_ref[k] - K[k] e_k.
    S : ndarray, shape (K+1, n, n)
        Cost-to-go matrices; S[K] is the balance LQR's.
    Ad, Bd : ndarray, shapes (K, n, n), (K, n, 1)
        Sampled linearisation along the reference.
    Q, R : weights (densities) used.
    dt : float
    balance : BalanceLQR
        The regulator that takes over after t_f.
    """

    t: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    K: np.ndarray
    S: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Q: np.ndarray
    R: float
    dt: float
    balance: BalanceLQR = field(repr=False)

    @property
    def steps(self) -> int:
        """Number of tracking intervals K."""
        return self.K.shape[0]


def _mv(A, v):
    """Batched matrix-vector product: (k, n, n) by (k, n)."""
    return np.einsum("kij,kj->ki", A, v)


def _stage_count(steps: int, substeps: int) -> int:
    """Points at which the sampled linearisation evaluates A and B: every RK4 stage time."""
    return steps * 2 * substeps + 1


def prepare_replan_design(dynamics, x, horizon: float, dt: float) -> None:
    """Build what a re-plan's design (``design_tvlqr(plan, dt=dt, dynamics=dynamics,
    substeps=REPLAN_DESIGN_SUBSTEPS, compiled_riccati=True)`` of a plan ``horizon`` long)
    builds on its first call, so that the first re-plan does not: the model's buffers for
    its linearisations and the compiled Riccati sweep of its length.

    Parameters
    ----------
    dynamics : LumpedDynamics or ChainDynamics
        The kind of model the re-plans design on.
    x : ndarray, shape (2(N+1),)
        Any state (the linearisations are evaluated there and discarded).
    horizon : float
        The plan's duration (s).
    dt : float
        Control period (s).
    """
    steps = int(round(horizon / dt))
    stages = _stage_count(steps, REPLAN_DESIGN_SUBSTEPS)
    dynamics.linearisations(np.repeat(np.asarray(x, float)[None, :], stages, axis=0),
                            np.zeros(stages))
    prepare_compiled_dlqr(dynamics.n_state, steps)


def _sampled_linearisation(dynamics, trajectory, dt, steps, substeps=_SUBSTEPS):
    """Exact ZOH linearisation along the reference; RK4 on the variational equations."""
    n = dynamics.n_state
    h = dt / substeps
    # Jacobians at every RK4 stage time: substep starts, midpoints and the end.
    stage_t = np.arange(_stage_count(steps, substeps)) * (h / 2)
    stage_x = trajectory.state(stage_t)
    stage_u = trajectory.control(stage_t)
    A_all, B_all = dynamics.linearisations(stage_x, stage_u)
    # Every interval starts from Phi = I, Gamma = 0, so all intervals integrate at once.
    phi = np.broadcast_to(np.eye(n), (steps, n, n)).copy()
    gam = np.zeros((steps, n))
    base = np.arange(steps) * 2 * substeps
    for s in range(substeps):
        i = base + 2 * s
        A0, Am, A1 = A_all[i], A_all[i + 1], A_all[i + 2]
        B0, Bm, B1 = B_all[i], B_all[i + 1], B_all[i + 2]
        k1p, k1g = A0 @ phi, _mv(A0, gam) + B0
        k2p, k2g = Am @ (phi + 0.5 * h * k1p), _mv(Am, gam + 0.5 * h * k1g) + Bm
        k3p, k3g = Am @ (phi + 0.5 * h * k2p), _mv(Am, gam + 0.5 * h * k2g) + Bm
        k4p, k4g = A1 @ (phi + h * k3p), _mv(A1, gam + h * k3g) + B1
        phi = phi + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        gam = gam + h / 6 * (k1g + 2 * k2g + 2 * k3g + k4g)
    Ad, Bd = phi, gam[:, :, None]
    seg = stage_u[base[:, None] + np.arange(2 * substeps + 1)[None, :]]
    # Composite Simpson over each interval: the mean of the reference force.
    u_avg = (seg[:, 0] + seg[:, -1] + 4 * seg[:, 1:-1:2].sum(1) + 2 * seg[:, 2:-1:2].sum(1)) / (6 * substeps)
    return Ad, Bd, u_avg


def design_tvlqr(trajectory, *, dt=0.01, Q=None, R=None, dynamics: ChainDynamics | None = None,
                 substeps: int = _SUBSTEPS, settings: TVLQRSettings | None = None,
                 balance_weights=None, compiled_riccati: bool = False) -> TVLQRResult:
    """Design the time-varying LQR along a swing-up trajectory.

    Parameters
    ----------
    trajectory : controllers.optimal.trajectory.Trajectory
        Reference with ``state(t)`` -> (k, n), ``control(t)`` -> (k,), ``tf`` and ``params``.
    dt : float
        Control period (s); t_f must be a whole number of periods (to 1e-9 s).
    Q : ndarray, shape (n, n), optional
        State weight density; default :meth:`TVLQRSettings.weights` of ``settings``.
    R : float, optional
        Force weight density; default :meth:`TVLQRSettings.weights` of ``settings``.
    dynamics : ChainDynamics, optional
        The controller's (nominal) model; default built from ``trajectory.params``.
    substeps : int
        RK4 steps per control period for the sampled linearisation (default 10).
        Fewer make the design faster (a controller that designs in mid-swing may
        take 4) at a small loss of accuracy.
    settings : TVLQRSettings, optional
        The excursions of the default Q and R; default
        :meth:`TVLQRSettings.for_pendulum` of the model's pendulum.
    balance_weights : tuple (Q_b, R_b), optional
        The balance regulator's state weight density, shape (n, n), and force weight
        density, if they are not ``Q`` and ``R``: the gains along the reference then lead
        into that regulator. The same design as :func:`with_balance` after the design,
        to the last bit, with one Riccati sweep instead of two.
    compiled_riccati : bool
        The Riccati sweep in compiled code (``finite_horizon_dlqr``'s ``compiled``): the
        same gains to about 1e-15 relative, not bit for bit, in a twentieth of the time.

    Returns
    -------
    TVLQRResult
    """
    if dynamics is None:
        dynamics = ChainDynamics(trajectory.params)
    if Q is None or R is None:
        settings = (settings if settings is not None
                    else TVLQRSettings.for_pendulum(dynamics.params))
        Q0, R0 = settings.weights(dynamics.params.n_links)
        Q = Q0 if Q is None else Q
        R = R0 if R is None else R
    Q, R = np.asarray(Q, float), float(R)
    if Q.shape != (dynamics.n_state, dynamics.n_state):
        raise ValueError(f"Q must have shape {(dynamics.n_state,) * 2}, got {Q.shape}")
    if not R > 0:
        raise ValueError(f"R must be positive, got {R}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    steps = int(round(trajectory.tf / dt))
    if abs(steps * dt - trajectory.tf) > 1e-9:
        raise ValueError(f"t_f = {trajectory.tf} s is not a whole number of control periods dt = {dt} s")

    balance = (balance_lqr(dynamics, Q, R, dt) if balance_weights is None
               else balance_lqr(dynamics, *balance_weights, dt))
    Ad, Bd, u_avg = _sampled_linearisation(dynamics, trajectory, dt, steps, int(substeps))
    K, S = finite_horizon_dlqr(Ad, Bd, Q * dt, np.array([[R * dt]]), balance.S,
                               compiled=compiled_riccati)
    t = np.arange(steps + 1) * dt
    return TVLQRResult(t=t, x_ref=trajectory.state(t), u_ref=u_avg, K=K[:, 0, :], S=S, Ad=Ad,
                       Bd=Bd, Q=Q, R=R, dt=float(dt), balance=balance)


def friction_robust_balance_gain(design: "TVLQRResult", params: PendulumParams,
                                 settings: TVLQRSettings | None = None):
    """The balance gain robust to Coulomb friction in one joint, or None.

    :func:`controllers.tracking.lqr.damping_robust_gain` from the design's balance LQR, for
    the joint ``settings.friction_robust_joint`` names; None where it names none.

    Parameters
    ----------
    design : TVLQRResult
        Designed for ``params``.
    params : PendulumParams
    settings : TVLQRSettings, optional
        Default: :meth:`TVLQRSettings.for_pendulum` of ``params``.

    Returns
    -------
    ndarray, shape (2(N+1),), or None
    """
    settings = settings if settings is not None else TVLQRSettings.for_pendulum(params)
    joint = settings.friction_robust_joint
    if joint is None:
        return None
    return damping_robust_gain(ChainDynamics(params), design.balance.K, design.dt, joint=joint,
                               damping_scale=settings.friction_robust_scale).K


def with_balance_gain(design: TVLQRResult, K) -> TVLQRResult:
    """The TVLQR ``design`` handing over to its balance regulator with another gain.

    The gains along the reference and the cost-to-go stay those of ``design``: its
    terminal weight is still the LQR's Riccati solution, only the law after t_f changes.

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
    K : ndarray, shape (2(N+1),)
        Balance gain (u = -K (x - x_eq)).

    Returns
    -------
    controllers.tracking.tvlqr.TVLQRResult
    """
    return replace(design, balance=design.balance.with_gain(K))


def with_balance(design: TVLQRResult, dynamics: ChainDynamics, Q, R) -> TVLQRResult:
    """The TVLQR ``design`` handing over to another balance regulator.

    The gains along the reference are recomputed from the new regulator's cost-to-go,
    so the hand-over at t_f stays smooth; the tracking weights stay those of ``design``.

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
    dynamics : ChainDynamics
        The model the balance regulator is designed for.
    Q : ndarray, shape (2(N+1), 2(N+1))
        Balance state weight density (1/s per unit^2).
    R : float
        Balance force weight density (1/(N^2 s)).

    Returns
    -------
    controllers.tracking.tvlqr.TVLQRResult
    """
    balance = balance_lqr(dynamics, Q, R, design.dt)
    K, S = finite_horizon_dlqr(design.Ad, design.Bd, design.Q * design.dt,
                               np.array([[design.R * design.dt]]), balance.S)
    return replace(design, K=K[:, 0, :], S=S, balance=balance)


class TVLQRController:
    """Track a swing-up with TVLQR, then balance with LQR; runs on ``DIPSwingUp-v0``.

    Parameters
    ----------
    trajectory : dip_env.protocols.ReferenceTrajectory
        The reference (optimal or inversion-based).
    dt : float, optional
        Control period of the environment (s); default 0.01. Only without ``design``.
    Q, R : optional
        Weights (see :func:`design_tvlqr`). Only without ``design``.
    settings : TVLQRSettings, optional
        The excursions of the default weights (see :func:`design_tvlqr`). Only without
        ``design``.
    force_limit : float, optional
        Saturation (N); default the trajectory's ``params.force_limit``.
    delay_steps : int
        Known actuation delay in control steps. The controller predicts the
        state that its command will meet, from the sampled linearisation and the
        commands still in flight, and uses the gain and feedforward of that step.
    feedback : bool
        False gives the feedforward alone (for comparison; no balance either).
    estimator : controllers.estimation.kalman.Estimator, optional
        Estimates the tracking error from the measured one: each step the
        controller calls ``update(k, measured_error) -> error estimate`` and then
        ``command(k_apply, du)`` with the force deviation it sent; see
        :mod:`controllers.estimation.kalman`. Default: the measured state is used as is.
    design : TVLQRResult, optional
        A design made earlier by :func:`design_tvlqr` (to share one between
        controllers). It fixes dt, Q and R, so passing any of those (or ``settings``)
        with it is refused.

    Notes
    -----
    ``act(t, observation)`` expects the environment's observation vector and the
    time since reset; call ``reset()`` at the start of every episode.
    """

    def __init__(self, trajectory: ReferenceTrajectory, *, dt: float | None = None, Q=None,
                 R=None, force_limit=None, delay_steps=0, feedback=True,
                 estimator: Estimator | None = None, design: TVLQRResult | None = None,
                 settings: TVLQRSettings | None = None):
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
        if design is not None and any(v is not None for v in (dt, Q, R, settings)):
            raise ValueError("design= already fixes dt, Q and R: pass either a design or "
                             "dt/Q/R/settings to design one, not both")
        self.trajectory = trajectory
        self.params: PendulumParams = trajectory.params
        self.design = design if design is not None else design_tvlqr(
            trajectory, dt=0.01 if dt is None else dt, Q=Q, R=R, settings=settings)
        self.dt = self.design.dt
        self.force_limit = float(self.params.force_limit if force_limit is None else force_limit)
        self.delay_steps = int(delay_steps)
        self.feedback = bool(feedback)
        self.estimator = estimator
        self._n_dof = self.params.n_dof
        self.reset()

    def reset(self):
        """Forget the commands in flight and the estimator's state."""
        self._in_flight = [0.0] * self.delay_steps  # deviations du of the delayed commands
        if self.estimator is not None:
            self.estimator.reset()

    def take_over(self, commands, k: int):
        """Continue from another controller's commands still on their way to the cart.

        Parameters
        ----------
        commands : sequence of float
            The last ``delay_steps`` absolute forces (N) sent, oldest first; fewer
            at the start of an episode (the actuator starts from zero).
        k : int
            This controller's step index at which the next ``act`` is called.
        """
        commands = [0.0] * max(0, self.delay_steps - len(commands)) + list(commands)
        commands = commands[len(commands) - self.delay_steps:] if self.delay_steps else []
        self._in_flight = [float(u) - self._reference(k + j)[1] for j, u in enumerate(commands)]

    def _reference(self, k):
        d = self.design
        if k < d.steps:
            return d.x_ref[k], d.u_ref[k], d.K[k], d.Ad[k], d.Bd[k, :, 0]
        b = d.balance
        return b.x_eq, 0.0, b.K, b.Ad, b.Bd[:, 0]

    def act(self, t, observation) -> float:
        """Cart force (N) to apply now.

        Parameters
        ----------
        t : float
            Time since reset (s).
        observation : ndarray, shape (3N+2,)
            The environment's observation.
        """
        k = int(round(float(t) / self.dt))
        if not self.feedback:
            u = self.design.u_ref[k] if k < self.design.steps else 0.0
            return float(np.clip(u, -self.force_limit, self.force_limit))
        measured = state_from_observation(observation, self.params.n_links)
        x_ref, _, _, _, _ = self._reference(k)
        error = wrap_angle_error(measured - x_ref, self._n_dof)
        if self.estimator is not None:
            error = self.estimator.update(k, error)
        # Roll the error forward over the commands already on their way.
        for j, du in enumerate(self._in_flight):
            _, _, _, Ad, Bd = self._reference(k + j)
            error = Ad @ error + Bd * du
        k_apply = k + self.delay_steps
        _, u_ff, K, _, _ = self._reference(k_apply)
        du = -float(K @ error)
        u = float(np.clip(u_ff + du, -self.force_limit, self.force_limit))
        if self.estimator is not None:
            self.estimator.command(k_apply, u - u_ff)
        if self.delay_steps:
            self._in_flight = self._in_flight[1:] + [u - u_ff]
        return u

    # --- lockstep episodes (dip_env.protocols.BatchController) ------------------------------
    @property
    def batchable(self) -> bool:
        """Whether :meth:`act_batch` can run: always, unless the estimator cannot batch."""
        return self.estimator is None or all(
            hasattr(self.estimator, m) for m in ("reset_batch", "update_batch", "command_batch"))

    def reset_batch(self, n_trials: int):
        """Start ``n_trials`` episodes stepped together by :meth:`act_batch`.

        The batch has its own commands in flight and estimator state, apart from
        those of :meth:`reset`/:meth:`act`.
        """
        if isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 1:
            raise ValueError(f"n_trials must be a positive integer, got {n_trials!r}")
        if not self.batchable:
            raise ValueError(f"the estimator {type(self.estimator).__name__} has no "
                             f"reset_batch/update_batch/command_batch; use reset/act")
        self._batch_size = int(n_trials)
        self._in_flight_batch = np.zeros((self.delay_steps, self._batch_size))
        if self.estimator is not None:
            self.estimator.reset_batch(self._batch_size)

    def act_batch(self, t, observations) -> np.ndarray:
        """Cart forces (N) of B episodes at the same time, row b exactly ``act``'s for episode b.

        Parameters
        ----------
        t : float
            Time since reset (s), the same for every episode.
        observations : ndarray, shape (B, 3N+2)
            The environments' observations, B as given to :meth:`reset_batch`.

        Returns
        -------
        ndarray, shape (B,)

        Raises
        ------
        ValueError
            Before :meth:`reset_batch`, or for observations of the wrong shape.
        """
        batch = getattr(self, "_batch_size", None)
        if batch is None:
            raise ValueError("call reset_batch(n_trials) before act_batch")
        obs = np.asarray(observations, float)
        if obs.ndim != 2 or obs.shape[0] != batch:
            raise ValueError(f"observations must have shape ({batch}, {3 * self.params.n_links + 2}) "
                             f"after reset_batch({batch}), got {obs.shape}")
        k = int(round(float(t) / self.dt))
        if not self.feedback:
            u = self.design.u_ref[k] if k < self.design.steps else 0.0
            return np.full(batch, float(np.clip(u, -self.force_limit, self.force_limit)))
        # The operations of act, row by row (see controllers._batched).
        measured = state_from_observation(obs, self.params.n_links)
        x_ref = self._reference(k)[0]
        error = wrap_angle_error(measured - x_ref, self._n_dof)
        if self.estimator is not None:
            error = self.estimator.update_batch(k, error)
        for j in range(self.delay_steps):
            _, _, _, Ad, Bd = self._reference(k + j)
            error = matvec_rows(Ad, error) + Bd * self._in_flight_batch[j][:, None]
        k_apply = k + self.delay_steps
        _, u_ff, K, _, _ = self._reference(k_apply)
        du = -dot_rows(K, error)
        u = np.clip(u_ff + du, -self.force_limit, self.force_limit)
        if self.estimator is not None:
            self.estimator.command_batch(k_apply, u - u_ff)
        if self.delay_steps:
            self._in_flight_batch = np.concatenate([self._in_flight_batch[1:], (u - u_ff)[None]])
        return u
