"""Generated planar chains: ``n`` active revolute joints and a passive load joint at the end.

:func:`planar_chain_urdf` writes a URDF with the penducobot's conventions (``urdf/penducobot.urdf``):
motion in the x–z plane, gravity along −z, every joint axis along −y (a positive angle turns
counter-clockwise seen with x to the right and z up), each link a uniform rod along its x axis.
Joint ``joint1`` sits at the origin, ``joint{i+1}`` at the tip of ``link{i}``; the passive joint
``load_joint`` (``effort="0"``) sits on the last active link at ``pivot`` times its length and carries a
massless bar of length ``bar_length`` with a point load at its end; at ``load_joint = 0`` the bar is
perpendicular to the last link, on its right-hand side (−z of the link frame), so with every active
angle 0 the load hangs straight down at ``load_joint = 0`` and in general it hangs at
``load_joint = −Σ active angles``. The frame ``handle`` (the interaction point) is at the tip of the
last active link. Visuals are primitive shapes only.

Used for the 3-joint arm of the tests and benchmarks and for scaling benchmarks (up to 32 joints).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from comanip.exceptions import InvalidParameter

__all__ = ["planar_chain_urdf"]

_G = 9.81


def _per_joint(name: str, value: float | Sequence[float], n: int, *, positive: bool = True) -> list[float]:
    if isinstance(value, (int, float)):
        values = [float(value)] * n
    else:
        values = [float(v) for v in value]
        if len(values) != n:
            raise InvalidParameter(name, value, f"one number or a sequence of {n} numbers")
    for v in values:
        if not math.isfinite(v) or (v <= 0.0 if positive else v < 0.0):
            raise InvalidParameter(name, value, "finite numbers " + ("> 0" if positive else ">= 0"))
    return values


def _f(x: float) -> str:
    return repr(float(x))


def planar_chain_urdf(
    n_active: int,
    *,
    link_lengths: float | Sequence[float] = 1.0,
    masses: float | Sequence[float] = 5.0,
    load_mass: float = 2.0,
    bar_length: float = 0.5,
    pivot: float = 1.0,
    damping: float | Sequence[float] = 0.8,
    effort: float | Sequence[float] | None = None,
    limit: tuple[float, float] = (-0.5 * math.pi, 0.5 * math.pi),
    velocity: float = 2.0,
    name: str | None = None,
) -> str:
    """URDF text of a planar chain with ``n_active`` active revolute joints and one passive load joint.

    Args:
        n_active: number of active joints (≥ 1); the model has ``n_active + 1`` joints.
        link_lengths: length [m] of each active link (one number for all, or ``n_active`` numbers).
        masses: mass [kg] of each active link, a uniform rod (inertia ``m L²/12`` about its centre).
        load_mass: point load [kg] at the end of the bar.
        bar_length: length [m] of the massless bar from the passive axis to the load.
        pivot: position of the passive axis on the last active link, as a fraction of its length (0, 1].
        damping: viscous friction [N·m·s/rad]: one number for every joint, or ``n_active + 1`` numbers
            (the last for the passive joint).
        effort: torque limit [N·m] of each active joint; ``None`` gives 3× the worst static holding torque
            of that joint (every link and the load stretched out horizontally), rounded up to 10 N·m.
        limit: position limits [rad] ``(lower, upper)`` of every active joint.
        velocity: velocity limit [rad/s] of every active joint.
        name: the robot's name (default ``planar_chain_<n>``).

    Returns:
        The URDF text (load it with ``PlanarArm.from_xml``; ``handle`` is the interaction frame and the
        passive joint is found from its zero effort).
    """
    if isinstance(n_active, bool) or not isinstance(n_active, int) or n_active < 1:
        raise InvalidParameter("n_active", n_active, "an integer >= 1")
    lengths = _per_joint("link_lengths", link_lengths, n_active)
    ms = _per_joint("masses", masses, n_active)
    damp = _per_joint("damping", damping, n_active + 1, positive=False)
    for pname, val in (("load_mass", load_mass), ("bar_length", bar_length), ("velocity", velocity)):
        if not math.isfinite(float(val)) or float(val) <= 0.0:
            raise InvalidParameter(pname, val, "a finite number > 0")
    if not (0.0 < float(pivot) <= 1.0):
        raise InvalidParameter("pivot", pivot, "a fraction of the last link's length in (0, 1]")
    lo, hi = (float(limit[0]), float(limit[1]))
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidParameter("limit", limit, "(lower, upper) [rad] with lower < upper")
    if effort is None:
        eff = []
        for i in range(n_active):
            arm = 0.0  # distance from joint i to the start of link j, stretched out
            moment = 0.0
            for j in range(i, n_active):
                moment += ms[j] * (arm + 0.5 * lengths[j])
                if j < n_active - 1:
                    arm += lengths[j]
            moment += float(load_mass) * (arm + float(pivot) * lengths[-1] + float(bar_length))
            eff.append(10.0 * math.ceil(3.0 * _G * moment / 10.0))
    else:
        eff = _per_joint("effort", effort, n_active)
    robot = name or f"planar_chain_{n_active}"

    out = [
        '<?xml version="1.0"?>',
        f"<!-- generated by comanip.model.chains.planar_chain_urdf({n_active}): {n_active} active joints along -y, "
        "a passive load joint, handle at the tip of the last active link -->",
        f'<robot name="{robot}">',
        '  <material name="steel"><color rgba="0.55 0.58 0.62 1"/></material>',
        '  <material name="orange"><color rgba="0.95 0.55 0.10 1"/></material>',
        '  <material name="dark"><color rgba="0.15 0.15 0.18 1"/></material>',
        '  <material name="handle_blue"><color rgba="0.20 0.45 0.90 1"/></material>',
        '  <link name="base">',
        '    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>'
        '<geometry><cylinder radius="0.1" length="0.2"/></geometry><material name="dark"/></visual>',
        "  </link>",
    ]
    parent = "base"
    x_origin = 0.0
    for i in range(n_active):
        L, m = lengths[i], ms[i]
        iy = m * L * L / 12.0
        out += [
            f'  <joint name="joint{i + 1}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="link{i + 1}"/>',
            f'    <origin xyz="{_f(x_origin)} 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 -1 0"/>',
            f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(eff[i])}" velocity="{_f(velocity)}"/>',
            f'    <dynamics damping="{_f(damp[i])}" friction="0"/>',
            "  </joint>",
            f'  <link name="link{i + 1}">',
            "    <inertial>",
            f'      <origin xyz="{_f(0.5 * L)} 0 0" rpy="0 0 0"/>',
            f'      <mass value="{_f(m)}"/>',
            f'      <inertia ixx="{_f(1e-4 * m)}" ixy="0" ixz="0" iyy="{_f(iy)}" iyz="0" izz="{_f(iy)}"/>',
            "    </inertial>",
            f'    <visual><origin xyz="{_f(0.5 * L)} 0 0" rpy="0 0 0"/>'
            f'<geometry><box size="{_f(L)} 0.06 0.06"/></geometry><material name="steel"/></visual>',
            "  </link>",
        ]
        parent = f"link{i + 1}"
        x_origin = L
    h = float(bar_length)
    out += [
        '  <joint name="load_joint" type="revolute">',
        f'    <parent link="{parent}"/>',
        '    <child link="bar"/>',
        f'    <origin xyz="{_f(float(pivot) * lengths[-1])} 0 0" rpy="0 0 0"/>',
        '    <axis xyz="0 -1 0"/>',
        '    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="0" velocity="10.0"/>',
        f'    <dynamics damping="{_f(damp[-1])}" friction="0"/>',
        "  </joint>",
        '  <link name="bar">',
        f'    <visual><origin xyz="0 0 {_f(-0.5 * h)}" rpy="0 0 0"/>'
        f'<geometry><cylinder radius="0.01" length="{_f(h)}"/></geometry><material name="dark"/></visual>',
        "  </link>",
        '  <joint name="load_fixed" type="fixed">',
        '    <parent link="bar"/>',
        '    <child link="load"/>',
        f'    <origin xyz="0 0 {_f(-h)}" rpy="0 0 0"/>',
        "  </joint>",
        '  <link name="load">',
        "    <inertial>",
        '      <origin xyz="0 0 0" rpy="0 0 0"/>',
        f'      <mass value="{_f(load_mass)}"/>',
        '      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
        "    </inertial>",
        '    <visual><geometry><sphere radius="0.08"/></geometry><material name="orange"/></visual>',
        "  </link>",
        '  <joint name="handle_joint" type="fixed">',
        f'    <parent link="{parent}"/>',
        '    <child link="handle"/>',
        f'    <origin xyz="{_f(lengths[-1])} 0 0" rpy="0 0 0"/>',
        "  </joint>",
        '  <link name="handle">',
        '    <visual><geometry><sphere radius="0.05"/></geometry><material name="handle_blue"/></visual>',
        "  </link>",
        "</robot>",
        "",
    ]
    return "\n".join(out)
