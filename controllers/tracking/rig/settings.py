"""The settings of the rig controller (``tvlqr-rig``): every lever as a field, checked.

:class:`RigSettings` groups them by mechanism: the identifications and re-plans
(:class:`ReplanSettings`), the disturbance filter of the swing (:class:`EstimationSettings`),
the cart friction compensation (:class:`FrictionSettings`), the balance after t_f
(:class:`BalanceSettings`) and its dither (:class:`DitherSettings`). The defaults are the
settings of a shipped pendulum without a file; the values tuned for a shipped pendulum are
data, ``controllers/tuned/<pendulum>/rig.yaml`` (read by
:func:`controllers.tuning.load_settings`; the tuning itself is told in
``docs/design/rig_tuning.md``); any other pendulum's are :meth:`RigSettings.derived` from
them (``docs/design/derived_settings.md``). :meth:`RigSettings.for_pendulum` is the settings
of a pendulum for a swing of a given t_f.

What a rig is (its delay, motor lag and encoders) is not a setting: those are arguments of
:class:`controllers.tracking.rig.controller.RigController`.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from dip_env.model import PendulumParams

from controllers.derived import scaled_excursions, scaled_replan_interval, scaling
from controllers.estimation.identification import identify_lumped
from controllers.tuning import load_settings

__all__ = ["ReplanSettings", "EstimationSettings", "FrictionSettings", "BalanceSettings",
           "DitherSettings", "RigSettings"]

#: Control periods between the last switch of a re-plan and t_f (see
#: :meth:`RigSettings.fitted`): the re-planned remainder needs a few nodes.
_SWITCH_MARGIN_PERIODS = 10

#: The Bryson excursions (:func:`controllers.tracking.tvlqr.bryson_weights`) a balance needs.
_EXCURSIONS = ("e_x", "e_th", "e_xd", "e_thd", "u")

#: What ``identification`` may set: keywords of identify_lumped that are not the rig's own.
_IDENTIFICATION_KEYS = tuple(
    name for name, p in inspect.signature(identify_lumped).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY and name not in ("instruments", "pulse_duration"))

#: The identification's priors in N (scaled by the weight in :meth:`RigSettings.derived`)
#: and identify_lumped's defaults for them.
_FORCE_PRIORS = {name: p.default
                 for name, p in inspect.signature(identify_lumped).parameters.items()
                 if name in ("coulomb_prior_std", "pulse_prior_std")}


def _number(owner: str, name: str, value, *, low: float = 0.0, strict: bool = False,
            optional: bool = False, what: str = "number"):
    """Refuse a value that is not a finite number >= low (> low if strict), naming the field."""
    if optional and value is None:
        return
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and (value > low if strict else value >= low))
    if not ok:
        bound = f"> {low}" if strict else f">= {low}"
        none = " or None" if optional else ""
        raise ValueError(f"{owner}.{name} must be a finite {what} {bound}{none}, got {value!r}")


def _flag(owner: str, name: str, value):
    if not isinstance(value, bool):
        raise ValueError(f"{owner}.{name} must be true or false, got {value!r}")


@dataclass(frozen=True)
class ReplanSettings:
    """When and how the pendulum is identified and the rest of the swing re-planned.

    Attributes
    ----------
    identify_at : tuple of float
        Times (s) of the identifications, increasing; each re-plan switches ``lead`` later,
        before the next identification.
    lead : float
        Time (s) from an identification to its switch: what the computation may take.
    push_duration : float or None
        Identification also fits one push on the cart of this duration (s), of unknown
        force and start (``pulse_duration`` of
        :func:`controllers.estimation.identification.identify_lumped`); None for none. A push
        inside the record otherwise puts the identified masses up to 25% off.
    smoother : {"savgol", "difference"}
        What identification sees: Savitzky-Golay states from the encoder record
        (:func:`controllers.estimation.smoothing.smoothed_states`), or the observation's
        differenced rates.
    cart_limit : float or None
        ``|x|`` bound (m) of the re-planned cart path; None for 0.8 of the track.
    interval : float or None
        Length (s) of the re-planning mesh's collocation intervals; None for
        :func:`controllers.optimal.replan.default_interval` of the pendulum's N (10 ms for
        two links, 23.7 ms for three), on which a re-plan costs about what the DIP's does.
    identification : mapping
        Other keyword arguments of
        :func:`controllers.estimation.identification.identify_lumped` (``window``,
        ``stride``, the priors).
    """

    identify_at: tuple = (0.5,)
    lead: float = 0.25
    push_duration: float | None = 0.05
    smoother: str = "savgol"
    cart_limit: float | None = None
    interval: float | None = None
    identification: Mapping = field(default_factory=dict)

    def __post_init__(self):
        owner = type(self).__name__
        times = self.identify_at
        if not isinstance(times, (tuple, list)) or not times:
            raise ValueError(f"{owner}.identify_at must be a non-empty sequence of times (s), "
                             f"got {times!r}")
        object.__setattr__(self, "identify_at", tuple(times))
        for t in times:
            _number(owner, "identify_at", t, strict=True, what="time (s) of each identification")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"{owner}.identify_at must be increasing, got {tuple(times)}")
        _number(owner, "lead", self.lead, strict=True, what="time (s)")
        _number(owner, "push_duration", self.push_duration, strict=True, optional=True,
                what="time (s)")
        if self.smoother not in ("savgol", "difference"):
            raise ValueError(f"{owner}.smoother must be 'savgol' or 'difference', "
                             f"got {self.smoother!r}")
        _number(owner, "cart_limit", self.cart_limit, strict=True, optional=True,
                what="distance (m)")
        _number(owner, "interval", self.interval, strict=True, optional=True, what="time (s)")
        if not isinstance(self.identification, Mapping):
            raise ValueError(f"{owner}.identification must be a mapping of identify_lumped "
                             f"keywords, got {self.identification!r}")
        unknown = sorted(set(self.identification) - set(_IDENTIFICATION_KEYS))
        if unknown:
            raise ValueError(f"{owner}.identification: unknown keys {unknown}; known: "
                             f"{list(_IDENTIFICATION_KEYS)} (the push is push_duration)")


@dataclass(frozen=True)
class EstimationSettings:
    """The Kalman filter on the encoders and the disturbance observer during the swing.

    Attributes
    ----------
    filter : bool
        Feedback from the filter
        (:class:`controllers.estimation.disturbance.DisturbanceKalmanEstimator`) or from the
        observation's rates, i.e. the driver's differenced encoder readings.
    disturbance_compensation : bool
        Subtract the filter's estimate of the cart force disturbance (needs ``filter``).
    disturbance_std : float
        Random-walk intensity of the cart disturbance (N / sqrt(s)).
    joint_disturbance_std : float
        Random-walk intensity of the links' unmodelled accelerations (rad/s^2 / sqrt(s));
        0 leaves them out of the filter.
    accel_std : float
        The filter's unmodelled accelerations (m/s^2, rad/s^2).
    initial_rate_variance : float
        The filter's prior variance ((m/s)^2, (rad/s)^2) of each rate's error at the start.
    initial_disturbance_variance : float
        Its prior variance (N^2) of the cart disturbance at the start.
    initial_joint_accel_variance : float
        Its prior variance ((rad/s^2)^2) of each link's unmodelled acceleration at the start.
    """

    filter: bool = True
    disturbance_compensation: bool = True
    disturbance_std: float = 100.0
    joint_disturbance_std: float = 0.0
    accel_std: float = 30.0
    initial_rate_variance: float = 1e-2
    initial_disturbance_variance: float = 4.0
    initial_joint_accel_variance: float = 4.0

    def __post_init__(self):
        owner = type(self).__name__
        _flag(owner, "filter", self.filter)
        _flag(owner, "disturbance_compensation", self.disturbance_compensation)
        if self.disturbance_compensation and not self.filter:
            raise ValueError(f"{owner}.disturbance_compensation needs the filter "
                             f"({owner}.filter)")
        _number(owner, "disturbance_std", self.disturbance_std, what="intensity (N / sqrt(s))")
        _number(owner, "joint_disturbance_std", self.joint_disturbance_std,
                what="intensity (rad/s^2 / sqrt(s))")
        _number(owner, "accel_std", self.accel_std, what="acceleration (m/s^2, rad/s^2)")
        _number(owner, "initial_rate_variance", self.initial_rate_variance,
                what="variance ((m/s)^2, (rad/s)^2)")
        _number(owner, "initial_disturbance_variance", self.initial_disturbance_variance,
                what="variance (N^2)")
        _number(owner, "initial_joint_accel_variance", self.initial_joint_accel_variance,
                what="variance ((rad/s^2)^2)")


@dataclass(frozen=True)
class FrictionSettings:
    """Compensation of the cart's Coulomb friction, F tanh(x' / v_s), during the swing.

    With the disturbance observer it over-compensates (the identified F runs above the true
    one) and drives a limit cycle, so it is off by default.

    Attributes
    ----------
    compensation : bool
        Add the identified cart Coulomb friction after a re-plan, with x' from the filter
        (or the observation without one).
    smoothing : float
        v_s (m/s).
    scale : float
        The fraction of the Coulomb level that is compensated (under-compensation leaves the
        observer a remainder of one sign rather than an overshoot).
    level : float or None
        The Coulomb level (N) to compensate, e.g. the nominal one of the rig's family; None
        for the one identified at the re-plan.
    before_replan : bool
        With ``level``, compensate from the start, not only after the re-plan.
    """

    compensation: bool = False
    smoothing: float = 0.05
    scale: float = 1.0
    level: float | None = None
    before_replan: bool = False

    def __post_init__(self):
        owner = type(self).__name__
        _flag(owner, "compensation", self.compensation)
        _number(owner, "smoothing", self.smoothing, strict=True, what="rate (m/s)")
        _number(owner, "scale", self.scale, what="fraction")
        _number(owner, "level", self.level, optional=True, what="force (N)")
        _flag(owner, "before_replan", self.before_replan)


@dataclass(frozen=True)
class BalanceSettings:
    """The balance after t_f: designed with the motor, and its delay identified after the catch.

    Attributes
    ----------
    actuator : bool
        Balance with :func:`controllers.tracking.lqr.actuated_balance_lqr`: the regulator
        designed on the model with the assumed delay and motor lag (its state holds the
        commands in flight and the lagged force), instead of the plain balance gain behind a
        prediction that treats the lag as more delay.
    excursions : mapping or None
        Bryson excursions (:func:`controllers.tracking.tvlqr.bryson_weights` keywords
        ``e_x, e_th, e_xd, e_thd, u``) of the balance regulator; None for the design's.
    filter_lag : bool
        Tell the filter the force each command puts on the cart through the assumed delay and
        lag (its mean over each period), instead of the command at
        ``delay_steps + round(force_lag / dt)`` periods.
    accel_std, disturbance_std : float or None
        The filter's ``accel_std`` (m/s^2, rad/s^2) and ``disturbance_std`` (N / sqrt(s)) on
        the upright linearisation, which is far more accurate than the swing's; None for the
        swing's.
    command_rate : float or None
        With ``actuator``, the Bryson excursion (N/s) of the command's rate in the
        regulator's cost (``command_rate`` of
        :func:`controllers.tracking.lqr.actuated_balance_lqr`); None for none.
    compensation_lag : float
        The disturbance compensation subtracts the filter's estimate passed through a
        first-order low-pass of this time constant (s); 0 for none.
    friction : float
        With ``actuator``: add F tanh(v / v_s) with this F (N) and v the cart rate (m/s) the
        actuated model predicts for when the command has arrived; 0 for none. The filter is
        told the force, so its disturbance takes the remainder.
    friction_smoothing : float
        v_s (m/s) of ``friction``.
    delay : int, "identified" or None
        With ``actuator``, the delay (periods) the regulator is designed for: None for the
        rig's assumed one, a number for another, or "identified" to pick it from the record
        ``delay_after`` past t_f (:class:`controllers.tracking.rig.balance.CatchBalance`).
        The swing keeps the assumed delay.
    delay_after : float
        Time (s) after t_f of that identification: the catch at the top, whose large and
        fast forces show the actuator's latency best, is then in the record.
    delay_mismatch : int
        How many periods longer than the assumed delay the identified one must be for the
        balance to lengthen its delay
        (:func:`controllers.estimation.latency.balance_delay_from_residuals`; a shorter one is
        always taken).
    """

    actuator: bool = False
    excursions: Mapping | None = None
    filter_lag: bool = False
    accel_std: float | None = None
    disturbance_std: float | None = None
    command_rate: float | None = None
    compensation_lag: float = 0.0
    friction: float = 0.0
    friction_smoothing: float = 0.05
    delay: int | str | None = None
    delay_after: float = 0.25
    delay_mismatch: int = 2

    def __post_init__(self):
        owner = type(self).__name__
        _flag(owner, "actuator", self.actuator)
        if self.excursions is not None:
            if (not isinstance(self.excursions, Mapping)
                    or sorted(self.excursions) != sorted(_EXCURSIONS)):
                raise ValueError(f"{owner}.excursions must be None or a mapping of exactly "
                                 f"{list(_EXCURSIONS)}, got {self.excursions!r}")
            for name, value in self.excursions.items():
                for v in (value if isinstance(value, (tuple, list)) else (value,)):
                    _number(owner, f"excursions.{name}", v, strict=True, what="excursion")
        _flag(owner, "filter_lag", self.filter_lag)
        _number(owner, "accel_std", self.accel_std, optional=True,
                what="acceleration (m/s^2, rad/s^2)")
        _number(owner, "disturbance_std", self.disturbance_std, optional=True,
                what="intensity (N / sqrt(s))")
        _number(owner, "command_rate", self.command_rate, strict=True, optional=True,
                what="rate (N/s)")
        _number(owner, "compensation_lag", self.compensation_lag, what="time (s)")
        _number(owner, "friction", self.friction, what="force (N)")
        if self.friction and not self.actuator:
            raise ValueError(f"{owner}.friction needs {owner}.actuator (its model predicts the "
                             f"cart's rate at the command's arrival)")
        _number(owner, "friction_smoothing", self.friction_smoothing, strict=True,
                what="rate (m/s)")
        delay = self.delay
        whole = isinstance(delay, int) and not isinstance(delay, bool) and delay >= 0
        if not (delay is None or delay == "identified" or whole):
            raise ValueError(f"{owner}.delay must be None, a non-negative whole number of "
                             f"periods or 'identified', got {delay!r}")
        if delay is not None and not self.actuator:
            raise ValueError(f"{owner}.delay needs {owner}.actuator (the regulator designed "
                             f"with the delay)")
        _number(owner, "delay_after", self.delay_after, what="time (s)")
        if (not isinstance(self.delay_mismatch, int) or isinstance(self.delay_mismatch, bool)
                or self.delay_mismatch < 1):
            raise ValueError(f"{owner}.delay_mismatch must be a whole number of periods >= 1, "
                             f"got {self.delay_mismatch!r}")


@dataclass(frozen=True)
class DitherSettings:
    """A square wave after t_f against the joints' Coulomb friction.

    Coulomb friction in the unactuated joints holds the plain balance in a limit cycle near
    1 Hz (a describing-function crossing of the loop from joint torque to joint rate); a
    fast dither keeps the joints slipping, so their friction acts as a small viscous damping.
    The filter is told the force, so the dither is not fed back.

    Attributes
    ----------
    amplitude : float
        The dither moves the cart, through the assumed lag, as a square wave of this
        amplitude (N) applied directly would
        (:func:`controllers.tracking.rig.actuator.dither_command`); 0 for none.
    period : int
        Period in control periods, even (4 is 50 Hz at 5 ms: fast enough to add little to
        the link rates, slow enough to pass the lag).
    """

    amplitude: float = 0.0
    period: int = 4

    def __post_init__(self):
        owner = type(self).__name__
        _number(owner, "amplitude", self.amplitude, what="force (N)")
        if (not isinstance(self.period, int) or isinstance(self.period, bool)
                or self.period < 2 or self.period % 2):
            raise ValueError(f"{owner}.period must be an even number of control periods >= 2, "
                             f"got {self.period!r}")


_GROUPS = {"replan": ReplanSettings, "estimation": EstimationSettings,
           "friction": FrictionSettings, "balance": BalanceSettings, "dither": DitherSettings}


@dataclass(frozen=True)
class RigSettings:
    """Every setting of the rig controller, by mechanism.

    A group may be given as a mapping of its fields (as a settings file has it); the
    defaults are those of a shipped pendulum without a file (:meth:`derived` gives any other
    pendulum's).

    Attributes
    ----------
    replan : ReplanSettings
        Identifications and re-plans.
    estimation : EstimationSettings
        The filter and disturbance observer of the swing.
    friction : FrictionSettings
        Cart friction compensation.
    balance : BalanceSettings
        The balance after t_f.
    dither : DitherSettings
        Its dither.
    lag_model : bool
        Whether identification, prediction, trackers, balance and dither know the motor lag.
    """

    replan: ReplanSettings = field(default_factory=ReplanSettings)
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    friction: FrictionSettings = field(default_factory=FrictionSettings)
    balance: BalanceSettings = field(default_factory=BalanceSettings)
    dither: DitherSettings = field(default_factory=DitherSettings)
    lag_model: bool = True

    def __post_init__(self):
        for name, cls in _GROUPS.items():
            value = getattr(self, name)
            if isinstance(value, Mapping):
                known = [f.name for f in dataclasses.fields(cls)]
                unknown = sorted(set(value) - set(known))
                if unknown:
                    raise ValueError(f"RigSettings.{name}: unknown {cls.__name__} keys "
                                     f"{unknown}; known: {known}")
                value = cls(**value)
                object.__setattr__(self, name, value)
            if not isinstance(value, cls):
                raise ValueError(f"RigSettings.{name} must be a {cls.__name__} or a mapping of "
                                 f"its fields, got {value!r}")
        _flag("RigSettings", "lag_model", self.lag_model)

    @classmethod
    def for_pendulum(cls, params: PendulumParams, *, tf: float, dt: float) -> RigSettings:
        """The settings of ``tvlqr-rig`` for a pendulum and a swing of t_f.

        Those of :func:`controllers.tuning.load_settings`, topic ``"rig"`` (a shipped
        pendulum's own file or the defaults; any other's :meth:`derived` from the reference
        pendulum's), :meth:`fitted` to the swing.

        Parameters
        ----------
        params : PendulumParams
            The pendulum the controller is designed for.
        tf : float
            Duration (s) of the swing-up.
        dt : float
            Control period (s).
        """
        return load_settings(cls, params, "rig").fitted(tf, dt)

    @classmethod
    def derived(cls, params: PendulumParams, reference: PendulumParams,
                tuned: RigSettings) -> RigSettings:
        """The settings of a pendulum nobody tuned, from those tuned for ``reference``.

        Each value in N, s, m or rad/s times the ratio of the pendulum's scale to the
        reference's (:mod:`controllers.derived`: force = weight, time = 1 / natural
        frequency, length = track); switches, counts of periods and angles unchanged:

        - times by the time scale: ``replan.identify_at``, ``lead``, ``push_duration``,
          ``balance.compensation_lag``, ``delay_after``;
        - forces by the weight: ``dither.amplitude`` (a joint's friction grows with the
          link's m a g and the torque the cart's acceleration puts on it with m a, so the
          dither must give the cart the same acceleration), ``friction.level``,
          ``balance.friction``, the identification's ``coulomb_prior_std`` and
          ``pulse_prior_std`` (identify_lumped's 2 and 20 N where not set);
        - the observers' ``disturbance_std`` (N / sqrt(s)) by weight / sqrt(time);
          ``accel_std`` by the frequency squared, ``joint_disturbance_std`` by its power 2.5;
          the filter's prior variances by the squares of the frequency (rates), the weight
          (the cart disturbance) and the frequency squared (the links' accelerations);
          ``command_rate`` (N/s) by weight x frequency;
        - cart rates (m/s: ``friction_smoothing``) by track x frequency, ``cart_limit`` by
          the track;
        - ``replan.interval`` by the re-plan's work per node
          (:func:`controllers.derived.scaled_replan_interval`);
        - the balance's excursions by :func:`controllers.derived.scaled_excursions`.
        """
        s = scaling(params, reference)

        def times(value):
            return None if value is None else value * s.time

        def forces(value):
            return None if value is None else value * s.force

        replan = tuned.replan
        identification = dict(replan.identification)
        for name, default in _FORCE_PRIORS.items():
            identification[name] = identification.get(name, default) * s.force
        est, fr, bal = tuned.estimation, tuned.friction, tuned.balance
        return dataclasses.replace(
            tuned,
            replan=dataclasses.replace(
                replan, identify_at=tuple(t * s.time for t in replan.identify_at),
                lead=replan.lead * s.time, push_duration=times(replan.push_duration),
                cart_limit=None if replan.cart_limit is None else replan.cart_limit * s.length,
                interval=scaled_replan_interval(replan.interval, s),
                identification=identification),
            estimation=dataclasses.replace(
                est, disturbance_std=est.disturbance_std * s.force_intensity,
                joint_disturbance_std=est.joint_disturbance_std * s.rate ** 2.5,
                accel_std=est.accel_std * s.acceleration,
                initial_rate_variance=est.initial_rate_variance * s.rate ** 2,
                initial_disturbance_variance=est.initial_disturbance_variance * s.force ** 2,
                initial_joint_accel_variance=(est.initial_joint_accel_variance
                                              * s.acceleration ** 2)),
            friction=dataclasses.replace(fr, smoothing=fr.smoothing * s.speed,
                                         level=forces(fr.level)),
            balance=dataclasses.replace(
                bal, excursions=(None if bal.excursions is None
                                 else scaled_excursions(bal.excursions, s)),
                accel_std=None if bal.accel_std is None else bal.accel_std * s.acceleration,
                disturbance_std=(None if bal.disturbance_std is None
                                 else bal.disturbance_std * s.force_intensity),
                command_rate=(None if bal.command_rate is None
                              else bal.command_rate * s.force_rate),
                compensation_lag=bal.compensation_lag * s.time, friction=bal.friction * s.force,
                friction_smoothing=bal.friction_smoothing * s.speed,
                delay_after=bal.delay_after * s.time),
            dither=dataclasses.replace(tuned.dither,
                                       amplitude=tuned.dither.amplitude * s.force))

    def fitted(self, tf: float, dt: float) -> RigSettings:
        """These settings with only the identifications whose switch fits a swing of t_f.

        An identification at t is kept when its switch, ``lead`` later, comes more than 10
        control periods of ``dt`` (s) before ``tf`` (s); if none does, the first is kept
        (and the controller refuses it).
        """
        times, lead = self.replan.identify_at, self.replan.lead
        fit = tuple(t for t in times if t + lead < tf - _SWITCH_MARGIN_PERIODS * dt)
        return dataclasses.replace(
            self, replan=dataclasses.replace(self.replan, identify_at=fit or times[:1]))

    def replaced(self, changes: Mapping[str, Any]) -> RigSettings:
        """These settings with some fields changed (:func:`dataclasses.replace`).

        Parameters
        ----------
        changes : mapping
            Field name to new value; for a group, a mapping of its fields to change
            (``{"dither": {"amplitude": 0.0}}``).

        Raises
        ------
        ValueError
            For an unknown field, or settings the dataclasses refuse.
        """
        top = {}
        for name, value in changes.items():
            if name in _GROUPS and isinstance(value, Mapping):
                group = getattr(self, name)
                known = [f.name for f in dataclasses.fields(group)]
                unknown = sorted(set(value) - set(known))
                if unknown:
                    raise ValueError(f"RigSettings.{name}: unknown keys {unknown}; "
                                     f"known: {known}")
                value = dataclasses.replace(group, **value)
            elif name not in [f.name for f in dataclasses.fields(self)]:
                raise ValueError(f"RigSettings: unknown field {name!r}; known: "
                                 f"{[f.name for f in dataclasses.fields(self)]}")
            top[name] = value
        return dataclasses.replace(self, **top)
