"""Topics and JSON Schemas of a comanip MCAP log, and the rules Foxglove-style viewers impose on schemas.

Every channel uses the ``json`` message encoding with a ``jsonschema`` schema. The Foxglove schemas below
(``foxglove.FrameTransforms``, ``foxglove.SceneUpdate``, ``foxglove.Log``) are the published ones, reduced to
the fields comanip writes; the viewers accept partial messages of these types.

Viewer rules (:func:`viewer_rule_violations`): the viewers' JSON-schema parser rejects a whole channel whose
schema has a type list (``["number", "null"]``), a ``$ref``, or an array whose items are arrays. comanip's
schemas also avoid ``anyOf``/``oneOf``/``allOf``/``not`` and give every node one ``type``, so a value that
may be missing is an optional property (absent from the message), never a ``null``.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from typing import Any

__all__ = [
    "ARROWS_TOPIC",
    "EVENTS_TOPIC",
    "METRICS_TOPIC",
    "ROBOT_DESCRIPTION_TOPIC",
    "SCENARIO_TOPIC",
    "SCHEMAS",
    "STATE_TOPIC",
    "TF_TOPIC",
    "TOPICS",
    "metrics_schema",
    "viewer_rule_violations",
]

ROBOT_DESCRIPTION_TOPIC = "/robot_description"
TF_TOPIC = "/tf"
STATE_TOPIC = "/comanip/state"
EVENTS_TOPIC = "/comanip/events"
ARROWS_TOPIC = "/comanip/arrows"
SCENARIO_TOPIC = "/comanip/scenario"
METRICS_TOPIC = "/comanip/metrics"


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

_COLOR = _obj("foxglove.Color", {"r": _num("red 0-1"), "g": _num("green 0-1"), "b": _num("blue 0-1"),
                                  "a": _num("alpha 0-1")})
_ARROW = _obj(
    "foxglove.ArrowPrimitive",
    {
        "pose": _obj("foxglove.Pose", {"position": _vec3("tail of the arrow"),
                                        "orientation": _quat("identity: the arrow points along +x")}),
        "shaft_length": _num("Length of the arrow shaft [m]"),
        "shaft_diameter": _num("Diameter of the arrow shaft [m]"),
        "head_length": _num("Length of the arrow head [m]"),
        "head_diameter": _num("Diameter of the arrow head [m]"),
        "color": _COLOR,
    },
    "A primitive representing an arrow",
)
SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene (the arrows at the handle)",
    "type": "object",
    "properties": {
        "deletions": {
            "type": "array",
            "items": _obj(
                "foxglove.SceneEntityDeletion",
                {"timestamp": _TIME, "type": {"type": "integer", "minimum": 0, "maximum": 1,
                                              "description": "0 MATCHING_ID, 1 ALL"},
                 "id": _str("Identifier which must match if type is MATCHING_ID")},
            ),
            "description": "Scene entities to delete",
        },
        "entities": {
            "type": "array",
            "items": _obj(
                "foxglove.SceneEntity",
                {
                    "timestamp": _TIME,
                    "frame_id": _str("Frame of reference"),
                    "id": _str("Identifier: an entity replaces the previous one with the same id"),
                    "lifetime": {**_DURATION, "description": "0: until replaced"},
                    "frame_locked": _bool("Follow frame_id as it moves"),
                    "metadata": {
                        "type": "array",
                        "items": _obj("foxglove.KeyValuePair", {"key": _str("Key"), "value": _str("Value")}),
                        "description": "Additional metadata",
                    },
                    "arrows": {"type": "array", "items": _ARROW, "description": "Arrow primitives"},
                },
                "A visual element in a 3D scene",
            ),
            "description": "Scene entities to add or replace",
        },
    },
    "required": ["deletions", "entities"],
}

LOG_SCHEMA = _obj(
    "foxglove.Log",
    {
        "timestamp": {**_TIME, "description": "Timestamp of log message"},
        "level": {"type": "integer", "minimum": 0, "maximum": 5,
                  "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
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
    ("phase", "int", "OTG phase code: 0 STOP, 1 RISE, 2 CRUISE, 3 FALL"),
    ("phase_name", "string", "OTG phase: STOP, RISE, CRUISE or FALL"),
    ("state", "int", "motion state code: 0 IMMOBILITY, 1 MOTION"),
    ("state_name", "string", "motion state: IMMOBILITY or MOTION"),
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
    ROBOT_DESCRIPTION_TOPIC: "std_msgs/String",
    TF_TOPIC: "foxglove.FrameTransforms",
    STATE_TOPIC: "comanip.State",
    EVENTS_TOPIC: "foxglove.Log",
    ARROWS_TOPIC: "foxglove.SceneUpdate",
    SCENARIO_TOPIC: "comanip.Scenario",
    METRICS_TOPIC: "comanip.Metrics",
}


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


def metrics_schema(metrics: dict[str, Any]) -> dict[str, Any]:
    """The ``comanip.Metrics`` schema of a metrics dict (``Metrics.to_dict()``): every metric an optional
    property (numbers, arrays of numbers, strings, booleans); a metric that is undefined for the run (NaN,
    None) is left out of the message. Values of other shapes are written as JSON text in ``extra``."""
    props: dict[str, Any] = {}
    for k, v in metrics.items():
        s = _value_schema(v)
        if s is not None:
            props[str(k)] = s
    props["extra"] = _str("metrics of other shapes, as JSON text")
    return {"title": "comanip.Metrics", "type": "object", "properties": props,
            "description": "The run's metrics (SI units, angles in degrees where the name says so)"}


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
