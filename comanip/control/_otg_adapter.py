"""Temporary: the trajectory generator's per-cycle contract over today's :class:`comanip.otg.OTG1D` / ``OTG2D``.

The control package codes against the OTG contract (``model.create_data(position, heading)``,
``model.reset(data, position, heading)``, ``status = model.update(data, TaskInput, TaskReference)``, events as
records, :func:`events_of`) that ``comanip.otg`` is being given; until then this module offers it by wrapping one
of today's generators per data. It is imported in one line (``comanip/control/controller.py``) and is deleted
when ``comanip.otg`` implements the contract.
"""

from __future__ import annotations

import numpy as np

from comanip.control.cycle import Status, TaskInput, TaskReference
from comanip.otg import OTG1D as _Generator1D
from comanip.otg import OTG2D as _Generator2D
from comanip.otg import EventKind, Fault, OTGEvent, OTGParams, Phase

__all__ = ["OTG1D", "OTG2D", "OTGModel", "events_of"]

_KINDS = list(EventKind)  # the record's kind code is the index (EventKind becomes an IntEnum)


class _Data:
    """One generator; the contract's read-only extras are its output's values."""

    def __init__(self, generator: _Generator1D | _Generator2D) -> None:
        self.generator = generator

    force = property(lambda self: self.generator.output.force)
    sense = property(lambda self: self.generator.output.sense)
    force_xy = property(lambda self: np.array([self.generator.output.fx, self.generator.output.fy]))
    heading = property(lambda self: self.generator.output.heading)
    turn_rate = property(lambda self: self.generator.output.turn_rate)
    path_length = property(lambda self: self.generator.output.s)
    speed_rate = property(lambda self: self.generator.output.speed_rate)


class OTGModel:
    """The contract's model: ``params``, ``dim``; ``create_data``, ``reset``, ``update``."""

    dim = 0

    def __init__(self, params: OTGParams) -> None:
        self.params = params

    def _generator(self, position: np.ndarray, heading: float) -> _Generator1D | _Generator2D:
        raise NotImplementedError

    def create_data(self, position=None, heading: float = 0.0) -> _Data:  # noqa: ANN001 - (dim,) or None
        p = np.zeros(self.dim) if position is None else np.asarray(position, dtype=float)
        return _Data(self._generator(p, heading))

    def reset(self, data: _Data, position=None, heading: float | None = None) -> None:  # noqa: ANN001
        g = data.generator
        if self.dim == 1:
            g.reset(None if position is None else float(position[0]))
        else:
            x, y = (None, None) if position is None else (float(position[0]), float(position[1]))
            g.reset(x, y, heading)

    def update(self, data: _Data, inp: TaskInput, out: TaskReference) -> Status:
        g = data.generator
        if self.dim == 1:
            o = g.update(inp.t, float(inp.force[0]), inp.fresh)
            out.position[0], out.velocity[0], out.acceleration[0] = o.s, o.v, o.a
        else:
            o = g.update(inp.t, float(inp.force[0]), float(inp.force[1]), inp.fresh)
            out.position[:] = o.x, o.y
            out.velocity[:] = o.vx, o.vy
            out.acceleration[:] = o.ax, o.ay
        out.speed = o.speed
        out.phase, out.state, out.fault = int(o.phase), int(o.state), int(o.fault)
        out.n_events = min(len(o.events), len(out.events))
        for rec, ev in zip(out.events, o.events):
            k = len(ev.position)
            rec["t"], rec["kind"], rec["phase"], rec["previous"] = ev.t, _KINDS.index(ev.kind), ev.phase, ev.previous
            rec["state"], rec["sense"], rec["fault"] = ev.state, ev.sense, ev.fault
            rec["speed"], rec["speed_rate"], rec["force"] = ev.speed, ev.speed_rate, ev.force
            rec["position"][:k], rec["velocity"][:k], rec["acceleration"][:k] = (ev.position, ev.velocity,
                                                                                 ev.acceleration)
        return Status.FAULT if o.fault else Status.OK


class OTG1D(OTGModel):
    dim = 1

    def _generator(self, position: np.ndarray, heading: float) -> _Generator1D:
        return _Generator1D(self.params, s0=float(position[0]))


class OTG2D(OTGModel):
    dim = 2

    def _generator(self, position: np.ndarray, heading: float) -> _Generator2D:
        return _Generator2D(self.params, x0=float(position[0]), y0=float(position[1]), heading0=heading)


def events_of(out: TaskReference) -> tuple[OTGEvent, ...]:
    """This period's event records as :class:`~comanip.otg.OTGEvent` objects."""
    dim = len(out.position)
    return tuple(
        OTGEvent(t=float(r["t"]), kind=_KINDS[int(r["kind"])], phase=Phase(int(r["phase"])),
                 previous=Phase(int(r["previous"])), speed=float(r["speed"]), speed_rate=float(r["speed_rate"]),
                 position=tuple(float(x) for x in r["position"][:dim]),
                 velocity=tuple(float(x) for x in r["velocity"][:dim]),
                 acceleration=tuple(float(x) for x in r["acceleration"][:dim]), force=float(r["force"]),
                 sense=int(r["sense"]), fault=Fault(int(r["fault"])))
        for r in out.events[: out.n_events]
    )
