"""Model mismatch: a plant whose URDF differs from the controller's (scaled masses, other damping)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping

from comanip.exceptions import InvalidParameter, JointNotFound, MalformedURDF

__all__ = ["perturbed_urdf"]


def perturbed_urdf(xml: str, *, mass_scale: Mapping[str, float] | None = None,
                   damping: Mapping[str, float] | None = None) -> str:
    """The URDF text with the named links' mass and inertia scaled and the named joints' damping replaced.

    Scaling a link's mass by ``s`` scales its whole inertia by ``s`` (same shape, denser material), so its
    centre of mass stays where it is.

    Args:
        mass_scale: link name → factor (> 0).
        damping: joint name → viscous damping [N·m·s/rad] (≥ 0).
    """
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise MalformedURDF("(plant model)", f"XML syntax error: {e}") from e
    links = {el.get("name"): el for el in root.iter("link")}
    joints = {el.get("name"): el for el in root.iter("joint")}
    for name, factor in (mass_scale or {}).items():
        if name not in links:
            raise JointNotFound(name, sorted(n for n in links if n), role="link for plant.mass_scale")
        if not factor > 0:
            raise InvalidParameter(f"plant.mass_scale.{name}", factor, "a factor > 0")
        inertial = links[name].find("inertial")
        if inertial is None or inertial.find("mass") is None:
            raise InvalidParameter(f"plant.mass_scale.{name}", factor, f"link {name!r} has no <inertial> to scale")
        mass = inertial.find("mass")
        assert mass is not None  # checked above
        mass.set("value", repr(float(mass.get("value", "0")) * factor))
        inertia = inertial.find("inertia")
        if inertia is not None:
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                text = inertia.get(key)
                if text is not None:
                    inertia.set(key, repr(float(text) * factor))
    for name, value in (damping or {}).items():
        if name not in joints:
            raise JointNotFound(name, sorted(n for n in joints if n), role="joint for plant.damping")
        if not value >= 0:
            raise InvalidParameter(f"plant.damping.{name}", value, "a damping ≥ 0 [N·m·s/rad]")
        dyn = joints[name].find("dynamics")
        if dyn is None:
            dyn = ET.SubElement(joints[name], "dynamics")
        dyn.set("damping", repr(float(value)))
    return ET.tostring(root, encoding="unicode")
