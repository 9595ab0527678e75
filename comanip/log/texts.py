"""The texts of the log's messages: JSON a viewer accepts, /tf transforms, the arrows, the state messages.

:class:`MessageTexts` builds, for one arm, the bodies of ``/tf`` (the link tree from Pinocchio's kinematics, a
revolute pair as ``A · Rot(axis, q) · B`` evaluated for a block of rows at once), of ``/comanip/arrows`` and of
``/comanip/state`` (a template filled with each row's numbers, by the compiled formatter when it is built).
"""

from __future__ import annotations

import datetime
import json
import math
from collections.abc import Iterator, Mapping
from typing import Any

import foxglove
import numpy as np
import pinocchio as pin

from comanip.compiled import native_module
from comanip.log.schemas import SCHEMAS, STATE_FIELDS, TOPICS, Topic, metrics_schema
from comanip.model import PlanarArm
from comanip.otg.events import MotionState, Phase
from comanip.sim.recording import Recording

__all__ = [
    "EXACT_NUMBER_FORMAT",
    "HUGE",
    "STATE_NUMBER_FORMAT",
    "TF_HEAD",
    "MessageTexts",
    "clean",
    "finite_numbers",
    "iso_time",
    "json_channels",
    "json_text",
    "metrics_message",
]

_native = native_module()  # None when comanip was installed without its compiled part

STATE_NUMBER_FORMAT = "%.10g"  # 10 significant digits: 5e-11 relative
EXACT_NUMBER_FORMAT = "%.17g"  # round-trips every double exactly
HUGE = 1e308  # stands for ±inf: exact in 10 digits, unlike the largest double (which would round up to inf)


_ROOT = "world"
_FORCE_COLOR = b'{"r":0.9,"g":0.15,"b":0.15,"a":1}'
_VELOCITY_COLOR = b'{"r":0.15,"g":0.45,"b":1,"a":0.45}'
# arrow (shaft, head) diameters [m]: the force thin inside the wider, translucent velocity
_FORCE_WIDTH = (0.03, 0.09)
_VELOCITY_WIDTH = (0.09, 0.2)
TF_HEAD = b'{"timestamp":{"sec":%d,"nsec":%d},'
# one transform after its TF_HEAD: parent, child (JSON strings), translation, quaternion x y z w
_TF_BODY = (
    b'"parent_frame_id":%s,"child_frame_id":%s,'
    b'"translation":{"x":%.17g,"y":%.17g,"z":%.17g},"rotation":{"x":%.17g,"y":%.17g,"z":%.17g,"w":%.17g}}'
)
# one arrow: tail position, orientation x y z w, shaft length and diameter, head length and diameter, color
_ARROW = (
    b'{"pose":{"position":{"x":%.9g,"y":%.9g,"z":%.9g},"orientation":{"x":%.9g,"y":%.9g,"z":%.9g,"w":%.9g}},'
    b'"shaft_length":%.9g,"shaft_diameter":%.9g,"head_length":%.9g,"head_diameter":%.9g,"color":%s}'
)
# one scene entity after its TF_HEAD: id, what it shows, magnitude, arrow (or nothing); the published
# foxglove.SceneEntity requires every primitive array
_ENTITY = (
    b'"frame_id":"world","id":"%s","lifetime":{"sec":0,"nsec":0},"frame_locked":false,'
    b'"metadata":[{"key":"shows","value":"%s"},{"key":"magnitude","value":"%.4g"}],"arrows":[%s],'
    b'"cubes":[],"spheres":[],"cylinders":[],"lines":[],"triangles":[],"texts":[],"models":[]}'
)
_FORCE_SHOWS = b"operator force [N] (red, thin; its head at the handle)"
_VELOCITY_SHOWS = b"handle velocity [m/s] (blue, wide, translucent; from the handle)"



def clean(value: Any) -> Any:
    """JSON-ready data: non-finite floats become the strings "inf", "-inf", "nan"; tuples lists; others str."""
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    if isinstance(value, float | np.floating):
        x = float(value)
        if math.isfinite(x):
            return x
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [clean(v) for v in value]
    return str(value)


def iso_time(ns: int) -> str:
    """``ns`` [ns since the Unix epoch] as an ISO 8601 UTC time, to the microsecond."""
    t = datetime.datetime.fromtimestamp(ns // 1000 / 1e6, tz=datetime.timezone.utc)
    return t.isoformat(timespec="microseconds").replace("+00:00", "Z")


def json_text(value: Any) -> str:
    """Compact JSON that a viewer accepts (raises ValueError on NaN/Infinity rather than writing them)."""
    return json.dumps(value, allow_nan=False, separators=(",", ":"), ensure_ascii=False)


def finite_numbers(msg: dict[str, Any]) -> dict[str, Any]:
    """Non-finite numbers of a running-metrics message as numbers a viewer accepts (NaN 0, ±inf ±1e308)."""

    def fix(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return 0.0 if math.isnan(x) else math.copysign(HUGE, x)
        if isinstance(x, list):
            return [fix(v) for v in x]
        return x

    return {k: fix(v) for k, v in msg.items()}


def metrics_message(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as a message of :func:`metrics_schema`: undefined values left out, odd shapes in ``extra``."""
    out: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for k, v in metrics.items():
        c = clean(v)
        if c is None or (c in ("nan", "inf", "-inf") and isinstance(v, float)):
            continue
        if isinstance(c, list) and any(not isinstance(x, int | float) or isinstance(x, bool) for x in c) and not all(
            isinstance(x, str) for x in c
        ):
            extra[str(k)] = c
            continue
        if isinstance(c, dict):
            extra[str(k)] = c
            continue
        out[str(k)] = c
    if extra:
        out["extra"] = json_text(extra)
    return out



def _quat(r: Any) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    qu = pin.Quaternion(np.asarray(r, dtype=float))
    return float(qu.x), float(qu.y), float(qu.z), float(qu.w)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of quaternions stored (x, y, z, w)."""
    av, aw = a[:, :3], a[:, 3:4]
    bv, bw = b[:, :3], b[:, 3:4]
    v = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.einsum("ij,ij->i", av, bv)[:, None]
    return np.hstack([v, w])



class MessageTexts:
    """The message bodies of one arm's log (after each message's timestamp head, :data:`TF_HEAD`).

    Args:
        arm: the logged arm (its Pinocchio model, links and plane).
        force_scale: arrow length per newton [m/N]; velocity_scale: arrow length per m/s [m·s/m].

    Attributes:
        link_names: the links of ``/tf``, in the order of the transforms.
        state_format: the state message's ``%`` template (numbers, then the flags' text).
    """

    def __init__(self, arm: PlanarArm, force_scale: float, velocity_scale: float) -> None:
        self.arm = arm
        self.force_scale = float(force_scale)
        self.velocity_scale = float(velocity_scale)
        self._pieces: dict[tuple[bytes, tuple[bytes, ...], tuple[bytes, ...]], list[str]] = {}  # see _fill
        self._suffix: dict[int, bytes] = {}
        # the same texts by code (phase << 8 | flags), for the compiled formatter
        self._suffix_table: list[bytes] = [b""] * 1024
        self._prepare_kinematics()
        self.state_format = self._build_state_format()

    def _prepare_kinematics(self) -> None:
        """The link tree (world -> URDF root link -> ... every link) and, for each parent -> child pair, either
        the constant transform (both on one joint) or the constants of ``A · Rot(axis, q_j) · B`` across the one
        revolute joint ``j`` between them (A = parent frame⁻¹ · joint placement, B = child frame in joint j)."""
        arm = self.arm
        model = arm.model
        self._model = model
        self._data = model.createData()  # our own: the simulator's arm.data is its scratch space
        body = pin.FrameType.BODY
        frames = model.frames
        links = [i for i in range(len(frames)) if frames[i].type == body]

        def parent_link(fid: int) -> int | None:
            p = frames[fid].parentFrame
            seen = 0
            while p != 0 and frames[p].type != body and seen < len(frames):
                p = frames[p].parentFrame
                seen += 1
            return None if p == 0 or frames[p].type != body else p

        data = self._data
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        # pairs: ("const", tail) or ("rev", pj, cj, idx_q, axis, qA, RA, tA, qB, tB) or ("fk", par, fid, pj, cj)
        self._pairs: list[tuple[Any, ...]] = []
        self._links: list[tuple[int | None, int]] = []
        names = {fid: frames[fid].name for fid in links}
        for fid in links:
            par = parent_link(fid)
            child_name = names[fid]
            if par is None and child_name == _ROOT:
                continue  # the URDF's root link is itself called "world"
            parent_name = names[par] if par is not None else _ROOT
            self._links.append((par, fid))
            pj = json.dumps(parent_name).encode()
            cj = json.dumps(child_name).encode()
            pjoint = frames[par].parentJoint if par is not None else 0
            j = frames[fid].parentJoint
            if j == pjoint:
                o = data.oMf
                m = o[fid] if par is None else o[par].actInv(o[fid])
                self._pairs.append(("const", _TF_BODY % (pj, cj, *m.translation, *_quat(m.rotation))))
            elif model.parents[j] == pjoint and model.joints[j].nq == 1:
                pa = frames[par].placement if par is not None else pin.SE3.Identity()
                a_ = pa.inverse() * model.jointPlacements[j]
                b_ = frames[fid].placement
                axis = np.asarray(data.joints[j].S, dtype=float).ravel()[3:6]
                linear = np.asarray(data.joints[j].S, dtype=float).ravel()[:3]
                if np.linalg.norm(linear) > 0 or abs(np.linalg.norm(axis) - 1) > 1e-12:
                    self._pairs.append(("fk", par, fid, pj, cj))
                    continue
                self._pairs.append(("rev", pj, cj, model.joints[j].idx_q, axis, np.array(_quat(a_.rotation)),
                                    np.array(a_.rotation), np.array(a_.translation), np.array(_quat(b_.rotation)),
                                    np.array(b_.translation)))
            else:
                self._pairs.append(("fk", par, fid, pj, cj))
        self.link_names = [names[f] for _, f in self._links]
        pl = arm.plane
        self._basis = np.asarray(pl.basis, dtype=float)
        self._origin = np.asarray(pl.origin, dtype=float)
        self._normal = np.asarray(pl.normal, dtype=float)
        self.origin2 = (0.0, 0.0)  # the first joint's axis is the plane's origin (in-plane coordinates)

    def transforms(self, q: np.ndarray) -> list[list[bytes]]:
        """For each row of ``q`` (K × n), the transform bodies (after their timestamp head) of every link."""
        k = q.shape[0]
        cols: list[list[bytes]] = []
        for pair in self._pairs:
            kind = pair[0]
            if kind == "const":
                cols.append([pair[1]] * k)
            elif kind == "rev":
                _, pj, cj, iq, ax, qa, ra, ta, qb, tb = pair
                th = q[:, iq]
                c, s_ = np.cos(th), np.sin(th)
                h_c, h_s = np.cos(0.5 * th), np.sin(0.5 * th)
                qj = np.column_stack([ax[0] * h_s, ax[1] * h_s, ax[2] * h_s, h_c])
                quat = _qmul(_qmul(np.broadcast_to(qa, (k, 4)), qj), np.broadcast_to(qb, (k, 4)))
                rtb = (np.outer(c, tb) + np.outer(s_, np.cross(ax, tb)) + np.outer((1.0 - c) * float(ax @ tb), ax))
                tr = ta + rtb @ ra.T
                cols.append(self._fill(_TF_BODY, np.hstack([tr, quat]), 17, head=(pj, cj)))
            else:
                _, par, fid, pj, cj = pair
                col = []
                model, data = self._model, self._data
                for row in q:
                    pin.framesForwardKinematics(model, data, row)
                    o = data.oMf
                    m = o[fid] if par is None else o[par].actInv(o[fid])
                    col.append(_TF_BODY % (pj, cj, *m.translation, *_quat(m.rotation)))
                cols.append(col)
        return [list(r) for r in zip(*cols)]

    def arrows(self, hp: np.ndarray, f: np.ndarray, hv: np.ndarray) -> list[tuple[bytes, bytes]]:
        """For each row, the force and velocity scene entities (after their timestamp head): the force's arrow
        ends at the handle (tail at ``handle − force_scale·F``), the velocity's starts there."""
        pos = self._origin + hp @ self._basis.T
        out = []
        ents = []
        for vec, scale, name, shows, color, width, into in (
            (f, self.force_scale, b"force", _FORCE_SHOWS, _FORCE_COLOR, _FORCE_WIDTH, True),
            (hv, self.velocity_scale, b"velocity", _VELOCITY_SHOWS, _VELOCITY_COLOR, _VELOCITY_WIDTH, False),
        ):
            w = vec @ self._basis.T
            mag = np.sqrt(np.einsum("ij,ij->i", w, w))
            length = mag * scale
            show = np.isfinite(length) & (length > 1e-6) & np.isfinite(pos).all(axis=1)
            d = w / np.where(show, mag, 1.0)[:, None]
            tails = pos - d * length[:, None] if into else pos
            qw = 1.0 + d[:, 0]
            qv = np.column_stack([np.zeros_like(qw), -d[:, 2], d[:, 1], qw])
            flip = qw < 1e-12
            if flip.any():  # d = -x: half a turn about an axis orthogonal to x
                ax = self._normal.copy()
                ax[0] = 0.0
                ax = ax / np.linalg.norm(ax) if np.linalg.norm(ax) > 1e-9 else np.array([0.0, 0.0, 1.0])
                qv[flip] = [ax[0], ax[1], ax[2], 0.0]
            qv /= np.linalg.norm(qv, axis=1)[:, None]
            head_len = np.minimum(0.2, 0.4 * length)
            k = len(length)
            vals = np.nan_to_num(np.column_stack([tails, qv, length - head_len, np.full(k, width[0]), head_len,
                                                  np.full(k, width[1])]))
            mags = np.nan_to_num(mag, nan=0.0, posinf=0.0, neginf=0.0).tolist()
            visible = show.tolist()
            arrows = self._fill(_ARROW, vals, 9, tail=(color,))
            ents.append([_ENTITY % (name, shows, mags[i], arrows[i] if visible[i] else b"") for i in range(k)])
        out = list(zip(ents[0], ents[1]))
        return out

    def _fill(self, template: bytes, vals: np.ndarray, digits: int, head: tuple[bytes, ...] = (),
              tail: tuple[bytes, ...] = ()) -> list[bytes]:
        """``template % (*head, *row, *tail)`` for each row of ``vals``, the numbers as ``%.<digits>g`` (the
        template's ``%s`` fields all before or all after them): in compiled code when it is built."""
        if _native is None:
            return [template % (*head, *v, *tail) for v in vals.tolist()]
        key = (template, head, tail)
        pieces = self._pieces.get(key)
        if pieces is None:  # the template cut at its numbers, the %s fields filled in
            parts = template.split(b"%%.%dg" % digits)
            parts[0] = parts[0] % head if head else parts[0]
            parts[-1] = parts[-1] % tail if tail else parts[-1]
            pieces = self._pieces[key] = [x.decode() for x in parts]
        return _native.format_rows(np.ascontiguousarray(vals), pieces, digits, np.zeros(len(vals), dtype=np.int64),
                                   [b""], "")

    def _build_state_format(self) -> bytes:
        n, na = self.arm.n, len(self.arm.active_indices)
        f = STATE_NUMBER_FORMAT
        sizes = {"number": 0, "joints": n, "active": na, "plane": 2}
        parts = []
        for name, kind, _ in STATE_FIELDS:
            if kind not in sizes:
                continue
            k = sizes[kind]
            parts.append(f'"{name}":{f}' if k == 0 else f'"{name}":[' + ",".join([f] * k) + "]")
        fmt = "{" + ",".join(parts) + ",%s}"
        # the same template cut at its numbers, for the compiled formatter: pieces, then the flags, then tail
        pieces = fmt.split(f)
        last, self._state_tail = pieces[-1].split("%s")
        self._state_pieces = [*pieces[:-1], last]
        return fmt.encode()

    def state_messages(self, rec: Recording, a: int, b: int) -> tuple[list[bytes], np.ndarray]:
        """The ``/comanip/state`` messages of rows ``[a, b)`` of ``rec``, and which rows had every number finite
        (the others are written with NaN as 0 and ±inf as ±1e308, ``finite: false``; a non-finite measured force
        as 0 with ``force_valid: false``)."""
        t = rec.t[a:b]
        q, v, qr, vr = rec.q[a:b], rec.v[a:b], rec.q_ref[a:b], rec.v_ref[a:b]
        f, fm = rec.force[a:b], rec.force_meas[a:b]
        hp, hv = rec.handle_pos[a:b], rec.handle_vel[a:b]
        fvalid = np.isfinite(fm).all(axis=1)
        if not fvalid.all():
            fm = np.where(fvalid[:, None], fm, 0.0)
        # the force along the handle's circle about the plane's origin (the first joint's axis)
        rx, ry = hp[:, 0] - self.origin2[0], hp[:, 1] - self.origin2[1]
        r = np.hypot(rx, ry)
        with np.errstate(invalid="ignore", divide="ignore"):
            ft = np.where(r > 0, (rx * f[:, 1] - ry * f[:, 0]) / np.where(r > 0, r, 1.0), 0.0)
        block = np.column_stack([
            t, q, v, qr, vr, q - qr, v - vr, rec.u_ff[a:b], rec.tau_cmd[a:b], rec.tau[a:b], f, fm, hp, hv,
            np.hypot(hv[:, 0], hv[:, 1]), rec.ref_speed[a:b], np.hypot(f[:, 0], f[:, 1]), ft,
        ])
        finite = np.isfinite(block).all(axis=1)
        if not finite.all():
            block = np.nan_to_num(block, nan=0.0, posinf=HUGE, neginf=-HUGE)
        codes = ((rec.phase[a:b].astype(np.int64) << 8) | (rec.state[a:b].astype(np.int64) & 0x3)
                 | (rec.saturated[a:b].astype(np.int64) << 2) | (rec.fault[a:b].astype(np.int64) << 3)
                 | (rec.fresh[a:b].astype(np.int64) << 4) | (finite.astype(np.int64) << 5)
                 | (fvalid.astype(np.int64) << 6))
        return self.state_texts(block, codes), finite

    def state_texts(self, block: np.ndarray, codes: np.ndarray) -> list[bytes]:
        """The state messages of a block of rows: the template filled with each row's numbers (``%.10g``)
        and the flags of its code. The hot loop of the log: in compiled code (``std::to_chars``, the same
        text as printf's ``%.10g``, ~3× cheaper) when comanip was built with it, else one ``%`` per row."""
        table = self._suffix_table
        for c in np.unique(codes).tolist():
            if c not in self._suffix:
                s = self._make_suffix(c)
                if 0 <= c < len(table):
                    table[c] = s
        if _native is not None and 0 <= int(codes.min()) and int(codes.max()) < len(table):
            return _native.format_rows(np.ascontiguousarray(block), self._state_pieces, 10, codes, table,
                                       self._state_tail)
        fmt, suffix = self.state_format, self._suffix
        return [fmt % r for r in zip(*block.T.tolist(), [suffix[c] for c in codes.tolist()])]

    def _make_suffix(self, code: int) -> bytes:
        phase, flags = code >> 8, code & 0xFF
        pname = Phase(phase).name if 0 <= phase < len(Phase) else "UNKNOWN"
        state = flags & 0x3
        sname = MotionState(state).name if state < len(MotionState) else "UNKNOWN"

        def b(bit: int) -> str:
            return "true" if flags & bit else "false"

        s = (f'"force_valid":{b(64)},"phase":{phase},"phase_name":"{pname}","state":{state},'
             f'"state_name":"{sname}","saturated":{b(4)},"fault":{b(8)},"fresh":{b(16)},"finite":{b(32)}').encode()
        self._suffix[code] = s
        return s


def json_channels(context: foxglove.Context, topics: Iterator[str] | list[str] | tuple[str, ...],
                  arm: PlanarArm) -> dict[str, foxglove.Channel]:
    """One JSON channel per topic of ``topics`` on ``context`` (an MCAP file, a WebSocket server), each with its
    schema (:data:`~comanip.log.schemas.TOPICS`); the state's channel carries the joint names as metadata."""
    schemas = {**SCHEMAS, "comanip.Metrics": metrics_schema()}
    names = {"joint_names": json_text(list(arm.joint_names)), "active_names": json_text(list(arm.active_names))}
    channels = {}
    for topic in topics:
        name = TOPICS[topic]
        schema = foxglove.Schema(name=name, encoding="jsonschema", data=json_text(schemas[name]).encode())
        channels[topic] = foxglove.Channel(topic, message_encoding="json", schema=schema, context=context,
                                           metadata=names if topic == Topic.STATE else {})
    return channels
