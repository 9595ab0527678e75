"""Topics and JSON Schemas of a comanip MCAP log, and the rules Foxglove-style viewers impose on schemas.

Every channel uses the ``json`` message encoding with a ``jsonschema`` schema. The Foxglove schemas below
(``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``, ``foxglove.Log``) are the published ones
(``@foxglove/schemas`` 2.1.0) with the same properties, types and required fields, their enumerations
(``oneOf`` constants) written as bounded integers; every message comanip writes on them validates against the
published schemas themselves (``tests/test_log_schemas.py``, with the vendored files of ``tests/schemas/``).

Viewer rules (:func:`viewer_rule_violations`): the viewers' JSON-schema parser rejects a whole channel whose
schema has a type list (``["number", "null"]``), a ``$ref``, or an array whose items are arrays. comanip's
schemas also avoid ``anyOf``/``oneOf``/``allOf``/``not`` and give every node one ``type``, so a value that
may be missing is an optional property (absent from the message), never a ``null``.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from typing import Any

from comanip.otg.events import MotionState, Phase

__all__ = [
    "RUNNING_METRICS_FIELDS",
    "SCHEMAS",
    "TOPICS",
    "Topic",
    "metrics_schema",
    "viewer_rule_violations",
]

class Topic:
    """The log's topics (also the live server's), one name each."""

    ROBOT_DESCRIPTION = "/robot_description"
    TF = "/tf"
    STATE = "/comanip/state"
    EVENTS = "/comanip/events"
    ARROWS = "/comanip/arrows"
    SCENARIO = "/comanip/scenario"
    METRICS = "/comanip/metrics"
    MESHES = "/comanip/meshes"  # written only for a robot with mesh visuals (comanip.log.meshes)


def _num(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _nums(description: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "number"}, "description": description}


def _bool(description: str) -> dict[str, Any]:
    return {"type": "boolean", "description": description}


def _str(description: str) -> dict[str, Any]:
    return {"type": "string", "description": description}


def _obj(title: str, props: dict[str, Any], description: str = "", required: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    if description:
        out["description"] = description
    if required:
        out["required"] = list(props)
    return out


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}
_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
    "required": ["sec", "nsec"],
}


def _vec3(description: str) -> dict[str, Any]:
    return _obj("foxglove.Vector3", {"x": _num("x"), "y": _num("y"), "z": _num("z")}, description)


def _quat(description: str) -> dict[str, Any]:
    return _obj("foxglove.Quaternion", {"x": _num("x"), "y": _num("y"), "z": _num("z"), "w": _num("w")}, description)


STRING_SCHEMA = _obj("std_msgs/String", {"data": _str("the robot's URDF (XML text)")})

FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": _obj(
                "foxglove.FrameTransform",
                {
                    "timestamp": {**_TIME, "description": "Timestamp of transform (equal to the log time)"},
                    "parent_frame_id": _str("Name of the parent frame"),
                    "child_frame_id": _str("Name of the child frame"),
                    "translation": _vec3("Position of the child frame's origin in the parent frame [m]"),
                    "rotation": _quat("Orientation of the child frame in the parent frame"),
                },
                "A transform between two reference frames in 3D space",
            ),
            "description": "Array of transforms",
        }
    },
    "required": ["transforms"],
}

def _color(description: str) -> dict[str, Any]:
    return _obj("foxglove.Color", {"r": _num("Red value between 0 and 1"), "g": _num("Green value between 0 and 1"),
                                   "b": _num("Blue value between 0 and 1"),
                                   "a": _num("Alpha value between 0 and 1")}, description)


def _pose(description: str) -> dict[str, Any]:
    return _obj("foxglove.Pose", {"position": _vec3("Point denoting position in 3D space"),
                                  "orientation": _quat("Quaternion denoting orientation in 3D space")}, description)


def _point3() -> dict[str, Any]:
    return _obj("foxglove.Point3", {"x": _num("x coordinate position"), "y": _num("y coordinate position"),
                                    "z": _num("z coordinate position")}, "A point representing a position in 3D space")


def _array(items: dict[str, Any], description: str) -> dict[str, Any]:
    return {"type": "array", "items": items, "description": description}


def _enum(description: str, *names: str) -> dict[str, Any]:
    """An enumeration as the published schemas' ``oneOf`` of constants 0..k-1, written as a bounded integer
    (the viewer rules forbid ``oneOf``; the accepted values are the same)."""
    codes = ", ".join(f"{i} {n}" for i, n in enumerate(names))
    return {"type": "integer", "minimum": 0, "maximum": len(names) - 1, "description": f"{description}: {codes}"}


# The primitives of a foxglove.SceneEntity, as published (@foxglove/schemas 2.1.0); comanip writes arrows (and
# models on its mesh topic), the others as the empty arrays the published schema requires.
_PRIMITIVES: dict[str, dict[str, Any]] = {
    "arrows": _obj("foxglove.ArrowPrimitive", {
        "pose": _pose("Position of the arrow's tail and orientation of the arrow (identity: along +x)"),
        "shaft_length": _num("Length of the arrow shaft [m]"),
        "shaft_diameter": _num("Diameter of the arrow shaft [m]"),
        "head_length": _num("Length of the arrow head [m]"),
        "head_diameter": _num("Diameter of the arrow head [m]"),
        "color": _color("Color of the arrow"),
    }, "A primitive representing an arrow"),
    "cubes": _obj("foxglove.CubePrimitive", {
        "pose": _pose("Position of the center of the cube and orientation of the cube"),
        "size": _vec3("Size of the cube along each axis [m]"), "color": _color("Color of the cube"),
    }, "A primitive representing a cube or rectangular prism"),
    "spheres": _obj("foxglove.SpherePrimitive", {
        "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
        "size": _vec3("Size (diameter) of the sphere along each axis [m]"), "color": _color("Color of the sphere"),
    }, "A primitive representing a sphere or ellipsoid"),
    "cylinders": _obj("foxglove.CylinderPrimitive", {
        "pose": _pose("Position of the center of the cylinder and orientation of the cylinder"),
        "size": _vec3("Size of the cylinder's bounding box [m]"),
        "bottom_scale": _num("0-1, ratio of the diameter of the cylinder's bottom face to the bounding box"),
        "top_scale": _num("0-1, ratio of the diameter of the cylinder's top face to the bounding box"),
        "color": _color("Color of the cylinder"),
    }, "A primitive representing a cylinder, elliptic cylinder, or truncated cone"),
    "lines": _obj("foxglove.LinePrimitive", {
        "type": _enum("Drawing primitive to use for lines", "LINE_STRIP", "LINE_LOOP", "LINE_LIST"),
        "pose": _pose("Origin of lines relative to reference frame"),
        "thickness": _num("Width of the line [m or pixels]"),
        "scale_invariant": _bool("thickness in pixels (true) or meters (false)"),
        "points": _array(_point3(), "Points along the line"),
        "color": _color("Solid color to use for the whole line"),
        "colors": _array(_color("Color"), "Per-point colors"),
        "indices": _array({"type": "integer", "minimum": 0}, "Indices into points and colors"),
    }, "A primitive representing a series of points connected by lines"),
    "triangles": _obj("foxglove.TriangleListPrimitive", {
        "pose": _pose("Origin of triangles relative to reference frame"),
        "points": _array(_point3(), "Vertices to use for triangles, interpreted as a list of triples"),
        "color": _color("Solid color to use for the whole shape"),
        "colors": _array(_color("Color"), "Per-vertex colors"),
        "indices": _array({"type": "integer", "minimum": 0}, "Indices into points and colors"),
    }, "A primitive representing a set of triangles or a surface tiled by triangles"),
    "texts": _obj("foxglove.TextPrimitive", {
        "pose": _pose("Position of the center of the text box and orientation of the text"),
        "billboard": _bool("Whether the text should respect pose.orientation (false) or face the camera (true)"),
        "font_size": _num("Font size (height of one line of text)"),
        "scale_invariant": _bool("font_size in pixels (true) or meters (false)"),
        "color": _color("Color of the text"), "text": _str("Text"),
    }, "A primitive representing a text label"),
    "models": _obj("foxglove.ModelPrimitive", {
        "pose": _pose("Origin of model relative to reference frame"),
        "scale": _vec3("Scale factor to apply to the model along each axis"),
        "color": _color("Solid color to use for the whole model if override_color is true"),
        "override_color": _bool("Use color instead of the materials embedded in the model"),
        "url": _str("URL pointing to model file (or empty when data is given)"),
        "media_type": _str("Media type of the embedded model, e.g. model/gltf-binary or model/stl"),
        "data": {"type": "string", "contentEncoding": "base64", "description": "Embedded model (base64)"},
    }, "A primitive representing a 3D model file loaded from an external URL or embedded data"),
}

SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": _array(_obj("foxglove.SceneEntityDeletion", {
            "timestamp": {**_TIME, "description": "Timestamp of the deletion"},
            "type": _enum("Type of deletion action to perform", "MATCHING_ID", "ALL"),
            "id": _str("Identifier which must match if type is MATCHING_ID"),
        }, "Command to remove previously published entities"), "Scene entities to delete"),
        "entities": _array(_obj("foxglove.SceneEntity", {
            "timestamp": {**_TIME, "description": "Timestamp of the entity"},
            "frame_id": _str("Frame of reference"),
            "id": _str("Identifier: an entity replaces the previous one with the same id"),
            "lifetime": {**_DURATION, "description": "Length of time before the entity is deleted (0: never)"},
            "frame_locked": _bool("Follow frame_id as it moves"),
            "metadata": _array(_obj("foxglove.KeyValuePair", {"key": _str("Key"), "value": _str("Value")},
                                    "A key with its associated value"), "Additional user-provided metadata"),
            **{name: _array(prim, f"{prim['title'].split('.')[1]}s") for name, prim in _PRIMITIVES.items()},
        }, "A visual element in a 3D scene (every primitive array is required, empty when unused)"),
            "Scene entities to add or replace"),
    },
    "required": ["deletions", "entities"],
}

LOG_SCHEMA = _obj(
    "foxglove.Log",
    {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": _enum("Log level", "UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"),
        "message": _str("Log message"),
        "name": _str("What happened (the event's name: an OTG event, a fault, a saturation, ...)"),
        "file": _str("Filename (empty)"),
        "line": {"type": "integer", "minimum": 0, "description": "Line number (0)"},
    },
    "An OTG event, fault or run event",
)

#: The fields of one state message, in the order they are written; (name, kind, description).
#: kinds: "number", "joints" (n numbers, model order), "active" (active-joint numbers), "plane" (2 numbers in the
#: plane's basis e1, e2), "bool", "int", "string".
def _one_of(codes: type[Phase] | type[MotionState]) -> str:
    """``A, B or C``: the names of an enum's members, in code order."""
    names = [c.name for c in codes]
    return ", ".join(names[:-1]) + " or " + names[-1]


STATE_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("t", "number", "time [s]"),
    ("q", "joints", "measured joint angles [rad], model order"),
    ("v", "joints", "measured joint velocities [rad/s]"),
    ("q_ref", "joints", "reference joint angles [rad]"),
    ("v_ref", "joints", "reference joint velocities [rad/s]"),
    ("q_err", "joints", "tracking error q - q_ref [rad]"),
    ("v_err", "joints", "tracking error v - v_ref [rad/s]"),
    ("u_ff", "active", "feedforward torque [N m], active joints"),
    ("tau_cmd", "active", "controller's torque command [N m]"),
    ("tau", "active", "torque applied, after saturation [N m]"),
    ("force", "plane", "operator's true force at the handle [N], in the plane's basis (e1, e2)"),
    ("force_meas", "plane", "force the sensor reported [N]; 0 when force_valid is false"),
    ("handle_pos", "plane", "handle position [m], in-plane"),
    ("handle_vel", "plane", "handle velocity [m/s], in-plane"),
    ("speed", "number", "handle speed |handle_vel| [m/s]"),
    ("ref_speed", "number", "OTG reference speed [m/s]"),
    ("force_norm", "number", "|force| [N]"),
    ("force_tangential", "number",
     "component of force along the handle's motion when the first joint turns positively [N] "
     "(the signed F_h of the paper's Figure 7 for a one-active-joint arm)"),
    ("force_valid", "bool", "the sensor's sample was finite (false during a NaN fault: force_meas written as 0)"),
    ("phase", "int", "OTG phase code: " + ", ".join(f"{int(p)} {p.name}" for p in Phase)),
    ("phase_name", "string", "OTG phase: " + _one_of(Phase)),
    ("state", "int", "motion state code: " + ", ".join(f"{int(m)} {m.name}" for m in MotionState)),
    ("state_name", "string", "motion state: " + _one_of(MotionState)),
    ("saturated", "bool", "a torque was clipped"),
    ("fault", "bool", "the OTG's fault flag"),
    ("fresh", "bool", "a new force sample arrived this period"),
    ("finite", "bool",
     "every other number of the row was finite (if false: NaN written as 0, +-inf as +-1e308)"),
)

_KIND_SCHEMA = {
    "number": lambda d: _num(d),
    "joints": lambda d: _nums(d),
    "active": lambda d: _nums(d),
    "plane": lambda d: _nums(d),
    "bool": lambda d: _bool(d),
    "int": lambda d: {"type": "integer", "description": d},
    "string": lambda d: _str(d),
}

STATE_SCHEMA = _obj(
    "comanip.State",
    {name: _KIND_SCHEMA[kind](desc) for name, kind, desc in STATE_FIELDS},
    "One control period of a co-manipulation run (SI units; joint arrays in the model's joint order, "
    "listed in the channel's metadata 'joint_names'; active arrays in 'active_names').",
)

SCENARIO_SCHEMA = _obj(
    "comanip.Scenario",
    {
        "name": _str("scenario name"),
        "description": _str("scenario description"),
        "json": _str("the whole scenario as JSON text (non-finite numbers written as the strings "
                     "\"inf\", \"-inf\", \"nan\")"),
    },
    "The scenario of the run",
)

#: Schema name -> schema, for every schema registered at the start of a log.
SCHEMAS: dict[str, dict[str, Any]] = {
    "std_msgs/String": STRING_SCHEMA,
    "foxglove.FrameTransforms": FRAME_TRANSFORMS_SCHEMA,
    "foxglove.SceneUpdate": SCENE_UPDATE_SCHEMA,
    "foxglove.Log": LOG_SCHEMA,
    "comanip.State": STATE_SCHEMA,
    "comanip.Scenario": SCENARIO_SCHEMA,
}

#: Topic -> schema name of every topic a log may hold (metrics: schema built from the metric names).
TOPICS: dict[str, str] = {
    Topic.ROBOT_DESCRIPTION: "std_msgs/String",
    Topic.TF: "foxglove.FrameTransforms",
    Topic.STATE: "comanip.State",
    Topic.EVENTS: "foxglove.Log",
    Topic.ARROWS: "foxglove.SceneUpdate",
    Topic.MESHES: "foxglove.SceneUpdate",
    Topic.SCENARIO: "comanip.Scenario",
    Topic.METRICS: "comanip.Metrics",
}


#: The running metrics: while a run is logged, about ``metrics_rate`` times per simulated second, a
#: ``/comanip/metrics`` message with these figures over the rows written so far (``running: true``); the
#: last message is the run's full metrics (:class:`comanip.sim.metrics.Metrics`, without ``running``).
#: The names shared with ``Metrics`` mean the same (so a plot of one of them runs on into the final value).
RUNNING_METRICS_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("running", "bool", "true: figures so far, while the run is logged (absent from the final metrics)"),
    ("t", "number", "time of the last row counted [s], from the run's start"),
    ("duration_s", "number", "simulated time counted so far [s]"),
    ("tracking_rms_rad", "joints", "RMS of q - q_ref so far, per joint (model order) [rad]"),
    ("tracking_max_rad", "joints", "largest |q - q_ref| so far, per joint [rad]"),
    ("peak_speed", "number", "largest handle speed so far [m/s]"),
    ("peak_torque", "active", "largest |torque applied| so far, per active joint [N m]"),
    ("saturation_time_s", "number", "time with a torque clipped so far [s]"),
    ("operator_work", "number", "work of the operator's force on the handle so far, sum of F.v dt [J]"),
    ("events", "int", "events logged so far on /comanip/events"),
)


def _value_schema(value: Any) -> dict[str, Any] | None:
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int | float) or value is None:
        return {"type": "number"}  # None: a number that is undefined (NaN) for this run, left out
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, list | tuple):
        if all((isinstance(x, int | float) and not isinstance(x, bool)) or x is None for x in value):
            return {"type": "array", "items": {"type": "number"}}
        if all(isinstance(x, str) for x in value):
            return {"type": "array", "items": {"type": "string"}}
        return None
    if isinstance(value, dict):
        props = {}
        for k, v in value.items():
            s = _value_schema(v)
            if s is not None:
                props[str(k)] = s
        return {"type": "object", "properties": props}
    return None


def _final_metrics_properties() -> dict[str, Any]:
    """The fields of :class:`comanip.sim.metrics.Metrics`: numbers, and arrays of numbers for the per-joint
    tuples."""
    import dataclasses

    from comanip.sim.metrics import Metrics

    doc = "a figure of the run's final metrics (comanip.sim.metrics.Metrics)"
    return {f.name: (_nums(doc) if "tuple" in str(f.type) else _num(doc)) for f in dataclasses.fields(Metrics)}


def metrics_schema(metrics: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``comanip.Metrics`` schema: the running metrics (:data:`RUNNING_METRICS_FIELDS`), the fields of
    :class:`comanip.sim.metrics.Metrics` and those of ``metrics`` (a ``Metrics.to_dict()`` or any dict of
    numbers, arrays of numbers, strings, booleans), every one an optional property: a metric that is undefined
    for the run (NaN, None) is left out of the message. Values of other shapes are written as JSON text in
    ``extra``."""
    props: dict[str, Any] = {}
    for name, kind, desc in RUNNING_METRICS_FIELDS:
        props[name] = _KIND_SCHEMA[kind](desc)
    for k, v in _final_metrics_properties().items():
        props.setdefault(k, v)
    for k, v in (metrics or {}).items():
        s = _value_schema(v)
        if s is not None:
            props[str(k)] = s
    props["extra"] = _str("metrics of other shapes, as JSON text")
    return {"title": "comanip.Metrics", "type": "object", "properties": props,
            "description": "The run's metrics (SI units, angles in degrees where the name says so): running "
                           "figures during the run (running: true), the full metrics last"}


# --------------------------------------------------------------------------- #
# viewer rules                                                                 #
# --------------------------------------------------------------------------- #
_FORBIDDEN_KEYS = ("$ref", "$defs", "definitions", "anyOf", "oneOf", "allOf", "not", "patternProperties")
_TYPES = ("object", "array", "number", "integer", "string", "boolean")


def _walk(node: Any, path: str) -> Iterator[str]:
    if not isinstance(node, dict):
        yield f"{path}: a schema node must be an object, not {type(node).__name__}"
        return
    for key in _FORBIDDEN_KEYS:
        if key in node:
            yield f"{path}: uses {key!r}"
    tp = node.get("type")
    if isinstance(tp, list):
        yield f"{path}: a type list {tp!r}"
        return
    if tp not in _TYPES:
        yield f"{path}: type {tp!r} is not one of {', '.join(_TYPES)}"
        return
    if tp == "object":
        props = node.get("properties", {})
        if not isinstance(props, dict):
            yield f"{path}.properties: not an object"
            return
        for req in node.get("required", []):
            if req not in props:
                yield f"{path}: required {req!r} is not a property"
        for name, sub in props.items():
            yield from _walk(sub, f"{path}.{name}")
    elif tp == "array":
        items = node.get("items")
        if not isinstance(items, dict):
            yield f"{path}: an array without a single 'items' schema"
            return
        if items.get("type") == "array" or (isinstance(items.get("type"), list) and "array" in items["type"]):
            yield f"{path}: nested arrays (an array of arrays)"
        yield from _walk(items, f"{path}[]")


def viewer_rule_violations(schema: dict[str, Any], name: str = "$") -> list[str]:
    """What in ``schema`` a Foxglove-style viewer would reject (an empty list: nothing)."""
    return list(_walk(copy.deepcopy(schema), name))
