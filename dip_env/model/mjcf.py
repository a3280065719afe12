"""MJCF (MuJoCo XML) of the cart with an N-link pendulum, generated from the parameters.

The model is the one of :mod:`dip_env.model.dynamics`, written for MuJoCo:

* a slider joint ``cart`` along world x (unlimited: the environment ends the
  episode when the cart leaves the track) carrying the cart of mass M;
* hinge joints ``hinge1`` .. ``hingeN`` about the axis (0, -1, 0), so that a
  positive angle moves a link towards +x, as in the paper. ``hinge1`` sits on
  the cart and measures the absolute angle th_1; ``hinge<i>`` for i > 1 measures
  the *relative* angle th_i - th_{i-1}, the coordinate on which the paper's
  damping c_i acts, so the MuJoCo joint damping of ``hinge<i>`` is exactly c_i;
* links hanging down at ``qpos = 0``, each with an explicit ``<inertial>``: mass
  m_i at (0, 0, -a_i) and I_i about the hinge axis; the next joint at
  (0, 0, -l_i);
* the RK4 integrator (with a timestep of 1 ms or less it follows the equations
  closely), gravity g, no contacts at all (the links of the planar model pass
  through each other), and a motor ``force`` on the slider with gear 1 and
  ``ctrlrange`` = +-force_limit (N).

Visual elements (rail with end stops, cart, capsule links, tip marker, floor,
sky, light and the side camera ``track``) carry no mass.

Run ``python -m dip_env.model.mjcf > assets/dip.xml`` to regenerate the shipped
file (``--links N`` for the example N-link chain of :meth:`PendulumParams.chain`).
"""

from __future__ import annotations

import argparse
import math
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from .params import PendulumParams, non_negative_float

__all__ = ["build_mjcf", "asset_path", "state_from_mujoco", "mujoco_from_state",
           "relative_to_absolute"]

#: Vertical field of view of the ``track`` camera (degrees) and the frame's aspect ratio
#: it is framed for (640 x 480).
_CAMERA_FOVY = 45.0
_FRAME_ASPECT = 4.0 / 3.0
_CART_HALF_SIZE = (0.1, 0.03, 0.04)
_LINK_RADIUS = 0.018


def _num(value: float) -> str:
    """Shortest text that reads back as the same double (keeps parameters exact)."""
    return repr(float(value))


def _vec(*values: float) -> str:
    return " ".join(_num(v) for v in values)


def _vis(value: float) -> str:
    """A purely visual length, rounded to 0.1 mm so the file stays readable."""
    return _num(round(float(value), 4))


def _per_joint(name: str, value, n_links: int) -> tuple[float, ...]:
    """A scalar broadcast to all N hinges, or a sequence of N non-negative values."""
    if np.ndim(value) == 0:
        return (non_negative_float(name, value),) * n_links
    items = list(np.asarray(value, dtype=object).ravel())
    if len(items) != n_links:
        raise ValueError(f"{name} must be a scalar or have {n_links} entries (one per joint), "
                         f"got {len(items)}: {value!r}")
    return tuple(non_negative_float(f"{name}[{i}]", v) for i, v in enumerate(items))


def build_mjcf(params: PendulumParams | None = None, *, timestep: float = 0.001,
               cart_frictionloss: float = 0.0, joint_frictionloss=0.0,
               extra_cart_damping: float = 0.0, extra_joint_damping=0.0,
               force_lag: float = 0.0, textures: bool = True) -> str:
    """MJCF text of the cart with N pendulum links.

    Parameters
    ----------
    params : PendulumParams, optional
        Physical parameters; the paper's DIP by default.
    timestep : float
        Physics timestep of the RK4 integrator (s).
    cart_frictionloss : float
        Coulomb friction of the cart on the rail (N), MuJoCo ``frictionloss``.
    joint_frictionloss : float or sequence of float, shape (N,)
        Coulomb friction of each hinge (N m), on the joint's own (relative) rate.
    extra_cart_damping : float
        Viscous damping added to ``params.cart_damping`` (N s/m).
    extra_joint_damping : float or sequence of float, shape (N,)
        Viscous damping added to each c_i (N m s/rad).
    force_lag : float
        Time constant (s) of a first-order lag between the commanded and the
        applied force (MuJoCo ``filterexact`` actuator dynamics, integrated with
        the rest of the state); 0 applies the command at once.
    textures : bool
        Whether to include the sky and floor textures. They only matter to a
        picture, and generating them is most of MuJoCo's compile time (about 5 of
        7 ms); without them the floor is plain and the physics the same to the bit.

    Returns
    -------
    str
        The MJCF document; load it with ``mujoco.MjModel.from_xml_string``.

    Raises
    ------
    ValueError
        For a non-positive or non-finite timestep, a negative or non-finite
        friction or damping, or a per-joint sequence of the wrong length.
    """
    p = params if params is not None else PendulumParams()
    if not isinstance(p, PendulumParams):
        raise TypeError(f"params must be a PendulumParams, got {type(p).__name__}")
    try:
        timestep = float(timestep)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"timestep must be a number, got {timestep!r}") from exc
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ValueError(f"timestep must be positive and finite, got {timestep}")
    force_lag = non_negative_float("force_lag", force_lag)
    n = p.n_links
    cart_friction = non_negative_float("cart_frictionloss", cart_frictionloss)
    cart_damping = p.cart_damping + non_negative_float("extra_cart_damping", extra_cart_damping)
    joint_friction = _per_joint("joint_frictionloss", joint_frictionloss, n)
    extra_damping = _per_joint("extra_joint_damping", extra_joint_damping, n)
    joint_damping = [c + e for c, e in zip(p.joint_damping, extra_damping)]

    track = p.track_half_length
    reach = sum(p.joint_distances) + p.link_lengths[-1]
    cx, cy, cz = _CART_HALF_SIZE
    floor_z = -(reach + 0.25)
    # Frame the rail with its stops (horizontally) and the links swung fully up or
    # down (vertically) in a 4:3 picture.
    half_width = track + cx + 0.15
    half_height = reach + 0.15
    tan_half = math.tan(math.radians(_CAMERA_FOVY) / 2.0)
    camera_distance = max(half_width / (tan_half * _FRAME_ASPECT), half_height / tan_half)

    out = [
        f'<mujoco model="cart_pendulum_{n}link">',
        "  <!-- Generated by dip_env.model.mjcf.build_mjcf; do not edit by hand.",
        "       Joints: cart (slide, m), hinge1 (absolute angle th1 from the downward",
        "       vertical, rad), hinge<i> for i > 1 (relative angle th_i - th_{i-1}, rad).",
        "       Actuator: force (N) on the cart. -->",
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_num(timestep)}" integrator="RK4" '
        f'gravity="0 0 {_num(-p.gravity)}">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <visual>",
        '    <global offwidth="1280" offheight="960"/>',
        '    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>',
        '    <quality shadowsize="2048"/>',
        "  </visual>",
        f'  <statistic center="0 0 0" extent="{_vis(2.0 * half_width)}"/>',
        "  <default>",
        '    <geom contype="0" conaffinity="0"/>',
        "  </default>",
        "  <asset>",
        *([
            '    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" '
            'rgb2="0.95 0.97 1" width="256" height="256"/>',
            '    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.8" '
            'rgb2="0.72 0.72 0.7" width="256" height="256"/>',
            '    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.05"/>',
        ] if textures else ['    <material name="floor" rgba="0.77 0.77 0.75 1" reflectance="0.05"/>']),
        '    <material name="rail" rgba="0.45 0.45 0.5 1"/>',
        '    <material name="stop" rgba="0.75 0.15 0.15 1"/>',
        '    <material name="cart" rgba="0.2 0.35 0.6 1"/>',
        '    <material name="link" rgba="0.9 0.55 0.1 1"/>',
        '    <material name="tip" rgba="0.8 0.1 0.1 1"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light name="key" pos="0 -2 3" dir="0 0.6 -1" directional="true" '
        'diffuse="0.6 0.6 0.6" castshadow="false"/>',
        f'    <geom name="floor" type="plane" pos="0 0 {_vis(floor_z)}" size="6 6 0.1" '
        'material="floor"/>',
        f'    <camera name="track" pos="0 {_vis(-camera_distance)} 0" xyaxes="1 0 0 0 0 1" '
        f'fovy="{_num(_CAMERA_FOVY)}"/>',
        f'    <geom name="rail" type="box" pos="0 {_num(cy + 0.01)} 0" '
        f'size="{_vec(track, 0.01, 0.012)}" material="rail"/>',
    ]
    for side, sign in (("left", -1.0), ("right", 1.0)):
        out.append(f'    <geom name="stop_{side}" type="box" '
                   f'pos="{_vec(sign * (track + 0.01), cy + 0.01, 0.0)}" '
                   f'size="{_vec(0.01, 0.02, 0.06)}" material="stop"/>')
    out += [
        '    <body name="cart" pos="0 0 0">',
        '      <joint name="cart" type="slide" axis="1 0 0" '
        f'damping="{_num(cart_damping)}" frictionloss="{_num(cart_friction)}"/>',
        f'      <inertial pos="0 0 0" mass="{_num(p.cart_mass)}" '
        f'diaginertia="{_vec(0.01, 0.01, 0.01)}"/>',
        f'      <geom name="cart" type="box" size="{_vec(cx, cy, cz)}" material="cart"/>',
    ]
    indent = "      "
    for i in range(n):
        link_length = p.link_lengths[i]
        inertia = p.inertias[i]
        # Drawn in front of the cart (towards the camera), each link a little further,
        # so that the picture shows which link is which when they overlap.
        y_draw = round(-(cy + 0.03 * (i + 1)), 4)
        out += [
            f'{indent}<body name="link{i + 1}" pos="0 0 0">' if i == 0 else
            f'{indent}<body name="link{i + 1}" pos="0 0 {_num(-p.joint_distances[i - 1])}">',
            f'{indent}  <joint name="hinge{i + 1}" type="hinge" axis="0 -1 0" '
            f'damping="{_num(joint_damping[i])}" frictionloss="{_num(joint_friction[i])}"/>',
            # Only the inertia about the hinge axis (y) enters the planar motion; the
            # other two are chosen to satisfy the triangle inequality.
            f'{indent}  <inertial pos="0 0 {_num(-p.com_distances[i])}" '
            f'mass="{_num(p.link_masses[i])}" diaginertia="{_vec(inertia, inertia, 0.1 * inertia)}"/>',
            f'{indent}  <geom name="link{i + 1}" type="capsule" size="{_num(_LINK_RADIUS)}" '
            f'fromto="{_vec(0.0, y_draw, 0.0, 0.0, y_draw, -link_length)}" material="link"/>',
        ]
        if i == n - 1:
            out += [f'{indent}  <site name="tip" type="sphere" size="0.03" '
                    f'pos="{_vec(0.0, y_draw, -link_length)}" material="tip"/>']
        indent += "  "
    for i in reversed(range(n)):
        indent = indent[:-2]
        out.append(f"{indent}</body>")
    out += [
        "    </body>",
        "  </worldbody>",
        "  <actuator>",
        (f'    <motor name="force" joint="cart" gear="1" ctrllimited="true" '
         f'ctrlrange="{_vec(-p.force_limit, p.force_limit)}"/>') if force_lag == 0.0 else
        (f'    <general name="force" joint="cart" gear="1" ctrllimited="true" '
         f'ctrlrange="{_vec(-p.force_limit, p.force_limit)}" dyntype="filterexact" '
         f'dynprm="{_num(force_lag)}" gaintype="fixed" gainprm="1" biastype="none"/>'),
        "  </actuator>",
        "</mujoco>",
    ]
    return "\n".join(out) + "\n"


def asset_path(name: str = "dip.xml") -> Path:
    """Path of a shipped asset file.

    Resolves the installed package data ``dip_env.assets`` and falls back to the
    repository's top-level ``assets/`` when running from a source tree.

    Raises
    ------
    FileNotFoundError
        If neither location has the file.
    """
    candidates = []
    try:
        candidates.append(Path(str(resources.files("dip_env.assets") / name)))
    except ModuleNotFoundError:
        pass
    candidates.append(Path(__file__).resolve().parents[2] / "assets" / name)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f"asset {name!r} not found; looked in "
                            f"{', '.join(str(c) for c in candidates)}")


# --- coordinates ------------------------------------------------------------------------
def relative_to_absolute(n_links: int) -> np.ndarray:
    """T of shape (N+1, N+1) with q_abs = T q_mujoco (and q_abs' = T q_mujoco').

    MuJoCo's coordinates are [x, th_1, th_2 - th_1, ..., th_N - th_{N-1}]; T is
    lower triangular with ones below the cart entry. Generalised forces map as
    tau_mujoco = T^T tau_abs and the mass matrix as D_mujoco = T^T D T.
    """
    T = np.zeros((n_links + 1, n_links + 1))
    T[0, 0] = 1.0
    T[1:, 1:] = np.tril(np.ones((n_links, n_links)))
    return T


def state_from_mujoco(qpos, qvel) -> np.ndarray:
    """The paper's state from MuJoCo's joint coordinates.

    Parameters
    ----------
    qpos, qvel : array_like, shape (N+1,)
        [x, th_1, th_2 - th_1, ...] (m, rad) and their rates (m/s, rad/s).

    Returns
    -------
    ndarray, shape (2(N+1),)
        [x, th_1..th_N, x', th_1'..th_N'] with absolute angles.
    """
    qpos = np.asarray(qpos, dtype=float)
    qvel = np.asarray(qvel, dtype=float)
    if qpos.ndim != 1 or qpos.shape != qvel.shape or qpos.size < 2:
        raise ValueError(f"qpos and qvel must be 1-D of equal length N+1 >= 2, got shapes "
                         f"{qpos.shape} and {qvel.shape}")
    nq = qpos.size
    out = np.empty(2 * nq)
    out[0] = qpos[0]
    np.cumsum(qpos[1:], out=out[1:nq])
    out[nq] = qvel[0]
    np.cumsum(qvel[1:], out=out[nq + 1:])
    return out


def mujoco_from_state(x) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's ``(qpos, qvel)``, each of shape (N+1,), from the paper's state of shape (2(N+1),)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 4 or x.size % 2:
        raise ValueError(f"state must be 1-D of even length 2(N+1) >= 4, got shape {x.shape}")
    nq = x.size // 2
    qpos = np.concatenate((x[:2], np.diff(x[1:nq])))
    qvel = np.concatenate((x[nq:nq + 2], np.diff(x[nq + 1:])))
    return qpos, qvel


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dip_env.model.mjcf",
                                     description="Print the MJCF of the cart-pendulum.")
    parser.add_argument("--links", type=int, default=2,
                        help="number of links N (default 2: the paper's DIP; other N use "
                             "PendulumParams.chain(N))")
    parser.add_argument("--timestep", type=float, default=0.001, help="physics timestep (s)")
    args = parser.parse_args(argv)
    params = PendulumParams() if args.links == 2 else PendulumParams.chain(args.links)
    sys.stdout.write(build_mjcf(params, timestep=args.timestep))
    return 0


if __name__ == "__main__":
    sys.exit(main())
