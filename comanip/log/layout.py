"""Foxglove / Lichtblick layouts for a run's robot, from the joint names a log records.

A layout is the classic ``{"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}`` JSON that
both viewers import (*Layouts → Import from file*). :func:`robot_layout` builds it for any arm:

- ``3D!comanip``: the robot (URDF layer from ``/robot_description``), ``/tf`` with preloading on
  (``scene.transforms.enablePreloading``), the force and velocity arrows and every other ``foxglove.SceneUpdate``
  topic of the log;
- ``Plot!force``, ``Plot!speed``: the operator's force, the handle's speed and the OTG's reference;
- ``StateTransitions!phase``: OTG phase, motion state, force valid, saturated (one row each: a quarter of the
  window's height, so that none is cut);
- ``Plot!joints``: every joint's angle and reference; ``Plot!errors``: every active joint's tracking error;
  ``Plot!load``: the passive joint's error; ``Plot!torque``: every active joint's applied and feedforward torque;
- ``RawMessages!metrics`` (``/comanip/metrics``: running figures while replaying, the full metrics at the end)
  and ``RosOut!events`` (``/comanip/events``).

:func:`log_layout` reads the names (the ``comanip`` metadata record) and the 3D camera's target (the robot's
links in the first ``/tf`` message) from a log; ``comanip layout RUN.mcap`` writes it. The shipped
``comanip/log/layout.json`` is :func:`robot_layout` of the penducobot (``tests/test_log_layout.py`` keeps them equal).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from comanip.log.files import LogError
from comanip.log.schemas import Topic

__all__ = ["LIVE_FORCE_TOPIC", "PENDUCOBOT_LAYOUT", "layout_text", "live_layout", "log_layout", "robot_layout",
           "write_layout"]

#: The penducobot's joints (the shipped layout): (joint names, active names, passive name).
PENDUCOBOT_LAYOUT = (("theta", "phi"), ("theta",), "phi")

_S = Topic.STATE

#: the client topic of the operator's force in a live session (:mod:`comanip.live`)
LIVE_FORCE_TOPIC = "/comanip/operator_force"


def _path(value: str, label: str) -> dict[str, Any]:
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(title: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title, "lichtblickPanelTitle": title, "paths": paths,
        "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
        "showPlotValuesInLegend": False, "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240,
    }


def _titled(title: str, cfg: dict[str, Any]) -> dict[str, Any]:
    return {"foxglovePanelTitle": title, "lichtblickPanelTitle": title, **cfg}


def _split(direction: str, items: Sequence[Any], shares: Sequence[float] | None = None) -> Any:
    """A binary tree of ``items`` side by side (``row``) or stacked (``column``), with relative sizes."""
    shares = list(shares) if shares is not None else [1.0] * len(items)
    if len(items) == 1:
        return items[0]
    first = shares[0] / sum(shares)
    return {"direction": direction, "first": items[0], "second": _split(direction, items[1:], shares[1:]),
            "splitPercentage": round(100 * first, 1)}


def _three_d(scene_topics: Sequence[str], target: Sequence[float], distance: float) -> dict[str, Any]:
    # the meshes' topic is listed for every robot (a log without mesh visuals has none: nothing is drawn)
    topics = {t: {"visible": True} for t in sorted({Topic.ARROWS, Topic.MESHES, *scene_topics})}
    topics[Topic.ROBOT_DESCRIPTION] = {"visible": False}  # drawn by the URDF layer
    topics[Topic.TF] = {"visible": True}
    return _titled("robot; red thin: operator force (its head at the handle); blue wide: handle velocity", {
        "cameraState": {
            "distance": float(distance), "perspective": True, "phi": 80, "thetaOffset": 0,
            "target": [float(x) for x in target], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
            "fovy": 45, "near": 0.05, "far": 500,
        },
        "followMode": "follow-none",
        "followTf": "world",
        "scene": {"transforms": {"showLabel": False, "axisScale": 0.4, "enablePreloading": True}},
        "transforms": {},
        "topics": topics,
        "layers": {
            "comanip-grid": {
                "layerId": "foxglove.Grid", "instanceId": "comanip-grid", "label": "grid (x-z plane)",
                "visible": True, "frameLocked": True, "frameId": "world", "size": 20, "divisions": 20,
                "lineWidth": 1, "color": "#248eff", "position": [0, 0, 0], "rotation": [90, 0, 0], "order": 1,
            },
            "comanip-urdf": {
                "layerId": "foxglove.Urdf", "instanceId": "comanip-urdf", "label": "robot (/robot_description)",
                "visible": True, "frameLocked": True, "sourceType": "topic", "topic": Topic.ROBOT_DESCRIPTION,
                "url": "", "filePath": "", "parameter": "", "framePrefix": "", "displayMode": "auto",
                "fallbackColor": "#c0c0c0", "order": 2,
            },
        },
        "publish": {
            "type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
            "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5, "poseEstimateYDeviation": 0.5,
            "poseEstimateThetaDeviation": 0.26179939,
        },
        "imageMode": {},
    })


def robot_layout(
    joint_names: Sequence[str],
    active_names: Sequence[str],
    passive_name: str | None = None,
    *,
    scene_topics: Sequence[str] = (),
    camera_target: Sequence[float] = (2.5, 0.0, -1.5),
    camera_distance: float = 14.0,
) -> dict[str, Any]:
    """The layout of a run of an arm with these joints (model order), active joints and passive joint.

    Args:
        joint_names: every joint, in the order of the state's joint arrays (``q``, ``q_ref``, ``q_err``).
        active_names: the active joints, in the order of the torque arrays (``tau``, ``u_ff``).
        passive_name: the passive joint (default: the one joint that is not active).
        scene_topics: ``foxglove.SceneUpdate`` topics shown in the 3D panel besides the arrows.
        camera_target: the point [m] the 3D camera looks at; camera_distance: its distance [m].
    """
    joints, active = list(joint_names), list(active_names)
    unknown = [a for a in active if a not in joints]
    if not joints or not active or unknown:
        raise LogError(f"no layout for joints {joints} with active joints {active}: every active joint must be "
                       "one of the joints")
    if passive_name is None:
        rest = [j for j in joints if j not in active]
        passive_name = rest[0] if len(rest) == 1 else None
    if passive_name is not None and passive_name not in joints:
        raise LogError(f"the passive joint {passive_name!r} is not one of the joints {joints}")
    jx = {name: i for i, name in enumerate(joints)}
    ax = {name: i for i, name in enumerate(active)}

    panels: dict[str, Any] = {"3D!comanip": _three_d(scene_topics, camera_target, camera_distance)}
    panels["Plot!force"] = _plot("operator force [N]", [
        _path(f"{_S}.force_tangential", "F tangential (true)"), _path(f"{_S}.force_norm", "|F| (true)"),
        _path(f"{_S}.force_meas[0]", "F measured e1"), _path(f"{_S}.force_meas[1]", "F measured e2"),
    ])
    panels["Plot!speed"] = _plot("handle speed [m/s]", [
        _path(f"{_S}.speed", "|handle velocity|"), _path(f"{_S}.ref_speed", "OTG reference"),
    ])
    panels["StateTransitions!phase"] = _titled("OTG phase, motion state, force valid, saturated", {
        "paths": [{"value": f"{_S}.{field}", "timestampMethod": "receiveTime", "label": label}
                  for field, label in (("phase_name", "phase"), ("state_name", "state"),
                                       ("force_valid", "force valid"), ("saturated", "saturated"))],
        "isSynced": True,
    })
    panels["Plot!joints"] = _plot("joint angles and references [rad]", [
        p for name in joints for p in (_path(f"{_S}.q[{jx[name]}]", name),
                                       _path(f"{_S}.q_ref[{jx[name]}]", f"{name} reference"))
    ])
    panels["Plot!errors"] = _plot("tracking errors of the active joints, q - q_ref [rad]", [
        _path(f"{_S}.q_err[{jx[name]}]", f"{name} - {name}_ref") for name in active
    ])
    right = ["Plot!force", "Plot!speed", "Plot!joints", "Plot!errors"]
    if passive_name is not None:
        panels["Plot!load"] = _plot(f"load: passive joint {passive_name} - its reference [rad]", [
            _path(f"{_S}.q_err[{jx[passive_name]}]", f"{passive_name} - {passive_name}_ref"),
        ])
        right.append("Plot!load")
    panels["Plot!torque"] = _plot("active torques [N m]", [
        p for name in active for p in (_path(f"{_S}.tau[{ax[name]}]", f"{name} applied"),
                                       _path(f"{_S}.u_ff[{ax[name]}]", f"{name} feedforward"))
    ])
    right.append("Plot!torque")
    panels["RosOut!events"] = _titled("OTG events and faults", {
        "searchTerms": [], "minLogLevel": 1, "topicToRender": Topic.EVENTS,
    })
    panels["RawMessages!metrics"] = _titled("metrics (running while replaying; the full set at the end)", {
        "topicPath": Topic.METRICS, "diffTopicPath": "", "diffMethod": "custom", "diffEnabled": False,
        "showFullMessageForDiff": False, "expansion": "all",
    })
    left = _split("column", ["3D!comanip", "StateTransitions!phase",
                             _split("row", ["RosOut!events", "RawMessages!metrics"], [55, 45])], [48, 27, 25])
    tree = _split("row", [left, _split("column", right)], [45, 55])
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": tree}


def live_layout(joint_names: Sequence[str], active_names: Sequence[str], passive_name: str | None = None, *,
                teleop_gain: float = 10.0, **kwargs: Any) -> dict[str, Any]:
    """The layout of a live session (``comanip live``): :func:`robot_layout`'s 3D view, force and speed plots,
    phases and events, with a Teleop panel publishing on :data:`LIVE_FORCE_TOPIC` at 20 Hz (arrows: ±1 on the
    Twist's linear x / y, ``teleop_gain`` newtons along e1 / e2), a Publish panel sending ``{"x": N, "y": N}``
    there, and the Parameters panel (the live parameters). ``kwargs`` go to :func:`robot_layout`."""
    base = robot_layout(joint_names, active_names, passive_name, **kwargs)
    panels = {k: base["configById"][k] for k in ("3D!comanip", "Plot!force", "Plot!speed", "StateTransitions!phase",
                                                  "Plot!joints", "RosOut!events")}
    for k in ("Plot!force", "Plot!speed", "Plot!joints"):  # live: a sliding window of 10 s
        panels[k] = {**panels[k], "followingViewWidth": 10, "xAxisVal": "timestamp"}
    push = f"push: arrows = {teleop_gain:g} N along e1 / e2 (hold a button; none for 0.1 s = no force)"
    panels["Teleop!push"] = _titled(push, {
        "topic": LIVE_FORCE_TOPIC, "publishRate": 20,
        "upButton": {"field": "linear-x", "value": 1}, "downButton": {"field": "linear-x", "value": -1},
        "leftButton": {"field": "linear-y", "value": 1}, "rightButton": {"field": "linear-y", "value": -1},
    })
    panels["Publish!force"] = _titled("publish a force [N] in the plane's basis (e1, e2), once", {
        "topicName": LIVE_FORCE_TOPIC, "datatype": "comanip.Force", "buttonText": "push",
        "buttonTooltip": "one sample: it holds 0.1 s", "advancedView": True, "value": '{"x": 10.0, "y": 0.0}',
    })
    panels["Parameters!live"] = _titled("live parameters (taken at the next stop)", {"title": "parameters"})
    left = _split("column", ["3D!comanip", _split("row", ["Teleop!push", "Parameters!live"], [50, 50]),
                             "Publish!force"], [58, 30, 12])
    right = _split("column", ["Plot!force", "Plot!speed", "StateTransitions!phase", "Plot!joints", "RosOut!events"],
                   [22, 22, 16, 22, 18])
    return {**base, "configById": panels, "layout": _split("row", [left, right], [50, 50])}


def _frame_positions(msg: dict[str, Any]) -> list[np.ndarray]:
    """The world position of every frame of one ``foxglove.FrameTransforms`` message."""
    local: dict[str, tuple[str, np.ndarray]] = {}
    for tr in msg.get("transforms", []):
        t = tr["translation"]
        q = tr["rotation"]
        x, y, z, w = (float(q[k]) for k in "xyzw")
        rot = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
        m = np.eye(4)
        m[:3, :3] = rot
        m[:3, 3] = [float(t[k]) for k in "xyz"]
        local[tr["child_frame_id"]] = (tr["parent_frame_id"], m)

    def world(frame: str, depth: int = 0) -> np.ndarray:
        if frame not in local or depth > len(local):
            return np.eye(4)
        parent, m = local[frame]
        return world(parent, depth + 1) @ m

    return [world(f)[:3, 3] for f in local]


def _camera_from_tf(path: str | os.PathLike[str], samples: int = 200) -> tuple[list[float], float] | None:
    """The centre of the box the robot's frames sweep over the run (``samples`` of the log's ``/tf``
    messages) and a distance [m] from which the camera (45° field of view) shows all of it."""
    from comanip.log.reader import read_log

    msgs = read_log(path, topics=[Topic.TF]).topic(Topic.TF)
    if not msgs:
        return None
    step = max(1, len(msgs) // samples)
    points = np.array([p for m in msgs[::step] + msgs[-1:] for p in _frame_positions(m)] + [[0.0, 0.0, 0.0]])
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    size = float(np.max(hi - lo))
    return [round(float(c), 3) for c in centre], round(max(2.0, 1.8 * size), 2)


def log_layout(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The layout for the robot of a finished log: its joint names from the ``comanip`` metadata record, its
    ``foxglove.SceneUpdate`` topics, and the camera aimed at the robot's links in the first ``/tf``."""
    from comanip.log.reader import summarize_log

    s = summarize_log(path)
    info = s.info
    if "joint_names" not in info or "active_names" not in info:
        raise LogError(f"{str(path)!r} has no comanip metadata record with the joint names (it was not written "
                       "by comanip, or by a version before 0.1): use the shipped layout, "
                       "`python -c \"import comanip.log; print(comanip.log.layout_path())\"`")
    joints = json.loads(info["joint_names"])
    active = json.loads(info["active_names"])
    scene = [t.topic for t in s.topics if t.schema == "foxglove.SceneUpdate"]
    camera = _camera_from_tf(path)
    kwargs: dict[str, Any] = {}
    if camera is not None:
        kwargs = {"camera_target": camera[0], "camera_distance": camera[1]}
    return robot_layout(joints, active, info.get("passive_name") or None, scene_topics=scene, **kwargs)


def layout_text(layout: dict[str, Any]) -> str:
    """The layout as the JSON text of ``comanip/log/layout.json`` (2-space indent, a final newline)."""
    return json.dumps(layout, indent=2, allow_nan=False) + "\n"


def write_layout(log: str | os.PathLike[str], out: str | os.PathLike[str]) -> Path:
    """Write :func:`log_layout` of ``log`` to ``out``; returns ``out``."""
    text = layout_text(log_layout(log))
    p = Path(out)
    try:
        p.write_text(text)
    except OSError as e:
        raise LogError(f"cannot write the layout {str(out)!r}: {e.strerror or e}") from e
    return p
