"""Physical parameters of a cart carrying a chain of N pendulum links.

The defaults are the paper's Table 1 (a double pendulum, N = 2), completed with
the joint distance l1 = 0.323 m from Graichen, Treuer and Zeitz (2007), whose rig
the paper copies, and g = 9.81 m/s^2.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

__all__ = ["PendulumParams", "SCALABLE_PARAMETERS", "non_negative_float"]

#: Names accepted by :meth:`PendulumParams.scaled`, in the paper's symbols.
#: ``m<i>``, ``a<i>``, ``I<i>``, ``c<i>`` exist for i = 1..N and ``l<i>`` for
#: i = 1..N-1; ``M`` is the cart mass.
SCALABLE_PARAMETERS = ("M", "m", "a", "l", "I", "c")


def non_negative_float(name: str, value) -> float:
    """``value`` as a float, or ValueError naming ``name`` if it is not a finite number >= 0."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not (math.isfinite(out) and out >= 0.0):
        raise ValueError(f"{name} must be finite and non-negative, got {value!r}")
    return out


def _as_float_tuple(name: str, value) -> tuple[float, ...]:
    try:
        items = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from exc
    return items


@dataclass(frozen=True)
class PendulumParams:
    """Immutable, validated parameters of the cart-pendulum.

    Link ``i`` (1-based in the docs, 0-based in the tuples) hangs from joint ``i``;
    joint 1 sits on the cart, joint ``i + 1`` at distance ``joint_distances[i-1]``
    from joint ``i`` along link ``i``. All angles in the model are absolute,
    measured from the downward vertical.

    Parameters
    ----------
    cart_mass : float
        M, cart mass (kg).
    link_masses : tuple of float, shape (N,)
        m_i, link masses (kg).
    com_distances : tuple of float, shape (N,)
        a_i, distance from joint i to the centre of mass of link i (m).
    joint_distances : tuple of float, shape (N-1,)
        l_i, distance from joint i to joint i+1 (m). The paper's Table 1 omits
        l1; 0.323 m is Graichen et al.'s value.
    inertias : tuple of float, shape (N,)
        I_i, moment of inertia of link i about its centre of mass (kg m^2).
    joint_damping : tuple of float, shape (N,)
        c_i, viscous damping of joint i on the *relative* rate
        (th_i' - th_{i-1}') (N m s/rad); joint 1 acts on th_1'.
    link_lengths : tuple of float, shape (N,)
        Drawn length of each link (m), joint to tip. It does not enter the
        dynamics; it sets the tip height used by rewards and the picture. The
        default for the last link is 2 a_N (a link symmetric about its centre of
        mass); inner links are drawn to the next joint.
    cart_damping : float
        Viscous friction of the cart on the rail (N s/m). Zero in the paper.
    gravity : float
        g (m/s^2).
    force_limit : float
        Largest cart force magnitude the actuator delivers (N).
    track_half_length : float
        The cart may move in [-track_half_length, track_half_length] (m).
    """

    cart_mass: float = 0.8
    link_masses: tuple[float, ...] = (0.853, 0.510)
    com_distances: tuple[float, ...] = (0.215, 0.223)
    joint_distances: tuple[float, ...] = (0.323,)
    inertias: tuple[float, ...] = (0.013, 0.019)
    joint_damping: tuple[float, ...] = (0.005, 0.005)
    link_lengths: tuple[float, ...] = field(default=())
    cart_damping: float = 0.0
    gravity: float = 9.81
    force_limit: float = 80.0
    track_half_length: float = 1.0

    def __post_init__(self):
        set_ = object.__setattr__
        for name in ("link_masses", "com_distances", "joint_distances", "inertias",
                     "joint_damping", "link_lengths"):
            set_(self, name, _as_float_tuple(name, getattr(self, name)))
        for name in ("cart_mass", "cart_damping", "gravity", "force_limit",
                     "track_half_length"):
            try:
                set_(self, name, float(getattr(self, name)))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name} must be a number, got {getattr(self, name)!r}") from exc

        n = len(self.link_masses)
        if n < 1:
            raise ValueError("link_masses must name at least one link")
        expected = {"com_distances": n, "inertias": n, "joint_damping": n,
                    "joint_distances": n - 1}
        for name, length in expected.items():
            if len(getattr(self, name)) != length:
                raise ValueError(f"{name} must have {length} entries for {n} links (one link per "
                                 f"entry of link_masses), got {len(getattr(self, name))}")
        if not self.link_lengths:
            set_(self, "link_lengths", self.joint_distances + (2.0 * self.com_distances[-1],))
        elif len(self.link_lengths) != n:
            raise ValueError(f"link_lengths must have {n} entries for {n} links, "
                             f"got {len(self.link_lengths)}")

        positive = [("cart_mass", self.cart_mass), ("gravity", self.gravity),
                    ("force_limit", self.force_limit),
                    ("track_half_length", self.track_half_length)]
        for name in ("link_masses", "com_distances", "joint_distances", "inertias",
                     "link_lengths"):
            positive += [(f"{name}[{i}]", v) for i, v in enumerate(getattr(self, name))]
        non_negative = [("cart_damping", self.cart_damping)]
        non_negative += [(f"joint_damping[{i}]", v) for i, v in enumerate(self.joint_damping)]
        for name, value in positive + non_negative:
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        for name, value in positive:
            if value <= 0.0:
                raise ValueError(f"{name} must be positive, got {value}")
        for name, value in non_negative:
            if value < 0.0:
                raise ValueError(f"{name} must be non-negative, got {value}")

    @property
    def n_links(self) -> int:
        """N, the number of links."""
        return len(self.link_masses)

    @property
    def n_dof(self) -> int:
        """N + 1 generalised coordinates: cart position and N absolute angles."""
        return self.n_links + 1

    @property
    def n_state(self) -> int:
        """2 (N + 1) states: positions, then rates."""
        return 2 * self.n_dof

    def symbols(self) -> dict[str, float]:
        """The physical parameters by the paper's symbol (M, m1, a1, l1, I1, c1, ...)."""
        out = {"M": self.cart_mass}
        for i in range(self.n_links):
            out[f"m{i + 1}"] = self.link_masses[i]
            out[f"a{i + 1}"] = self.com_distances[i]
            out[f"I{i + 1}"] = self.inertias[i]
            out[f"c{i + 1}"] = self.joint_damping[i]
        for i, l in enumerate(self.joint_distances):
            out[f"l{i + 1}"] = l
        return out

    def scaled(self, **factors: float) -> "PendulumParams":
        """A copy with physical parameters multiplied by factors.

        Parameters
        ----------
        **factors : float
            Keyed by the paper's symbols (see :meth:`symbols`), e.g.
            ``scaled(m1=1.1, l1=0.95)``.

        Returns
        -------
        PendulumParams
            The scaled parameters; drawn link lengths follow ``l_i`` and ``a_N``
            so that the picture stays consistent.

        Raises
        ------
        ValueError
            For an unknown symbol or a non-positive or non-finite factor.
        """
        known = self.symbols()
        for key, value in factors.items():
            if key not in known:
                raise ValueError(f"unknown parameter {key!r}; known: {sorted(known)}")
            if not (math.isfinite(float(value)) and float(value) > 0.0):
                raise ValueError(f"scale factor for {key} must be positive and finite, got {value}")
        s = {k: float(factors.get(k, 1.0)) for k in known}
        n = self.n_links
        joint_distances = tuple(self.joint_distances[i] * s[f"l{i + 1}"] for i in range(n - 1))
        lengths = list(self.link_lengths)
        for i in range(n - 1):
            lengths[i] *= s[f"l{i + 1}"]
        lengths[-1] *= s[f"a{n}"]
        return dataclasses.replace(
            self,
            cart_mass=self.cart_mass * s["M"],
            link_masses=tuple(self.link_masses[i] * s[f"m{i + 1}"] for i in range(n)),
            com_distances=tuple(self.com_distances[i] * s[f"a{i + 1}"] for i in range(n)),
            joint_distances=joint_distances,
            inertias=tuple(self.inertias[i] * s[f"I{i + 1}"] for i in range(n)),
            joint_damping=tuple(self.joint_damping[i] * s[f"c{i + 1}"] for i in range(n)),
            link_lengths=tuple(lengths),
        )

    def to_dict(self) -> dict:
        """Plain JSON-serialisable form (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "PendulumParams":
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown PendulumParams fields: {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def chain(cls, n_links: int, **overrides) -> "PendulumParams":
        """Parameters for an N-link chain built from the paper's links.

        Links beyond the second repeat link 2 (an example triple pendulum, not an
        identified rig); pass explicit fields in ``overrides`` for a real one.
        """
        if int(n_links) != n_links or n_links < 1:
            raise ValueError(f"n_links must be a positive integer, got {n_links!r}")
        base = cls()
        n = int(n_links)

        def extend(values, length):
            values = list(values)
            while len(values) < length:
                values.append(values[-1])
            return tuple(values[:length])

        fields = dict(
            link_masses=extend(base.link_masses, n),
            com_distances=extend(base.com_distances, n),
            inertias=extend(base.inertias, n),
            joint_damping=extend(base.joint_damping, n),
            joint_distances=extend(base.joint_distances + (2 * base.com_distances[1],), n - 1),
        )
        fields.update(overrides)
        return cls(**fields)
