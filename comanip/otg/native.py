"""The trajectory generators compiled (``comanip/native/otg.cpp``), behind the OTG contract.

:class:`NativeOTG1D` and :class:`NativeOTG2D` are the native backend of :class:`~comanip.otg.OTG1D` and
:class:`~comanip.otg.OTG2D`: the same automaton, profile and events, the same numbers to round-off (the C++
repeats the Python's arithmetic in the same order), one compiled call per period::

    model = NativeOTG1D(params)                     # or NativeOTG2D(params)
    data = model.create_data(position=None)         # the compiled generator's state (one data per run)
    inp, out = model.create_input(), model.create_output()
    inp.t, inp.force[:], inp.fresh = t, f, True
    status = model.update(data, inp, out)           # Status.FAULT while a fault is latched, else Status.OK

The input and output are :class:`~comanip.cycle.TaskInput` and
:class:`~comanip.cycle.TaskReference` whose arrays are views of compiled buffers: ``update`` passes
those buffers to C++ and copies nothing. Hence ``update`` takes only the records of ``create_input()`` and
``create_output()`` (any data of the same model accepts them; another record raises
:class:`~comanip.exceptions.InvalidParameter`), ``inp.force`` is written in place (``inp.force[:] = ...``, it
cannot be rebound), and ``out``'s arrays are read-only views that the next ``update`` overwrites (``out.copy()``
keeps a plain record). Events are in ``out.events[:out.n_events]`` (``EVENT_DTYPE``; ``events_of(out)`` turns
them into :class:`~comanip.otg.OTGEvent`).
"""

from __future__ import annotations

import math
from typing import NoReturn

import numpy as np

from comanip.compiled import native_module
from comanip.cycle import EVENT_DTYPE, MAX_EVENTS, Status, TaskInput, TaskReference
from comanip.exceptions import ComanipError, InvalidParameter
from comanip.otg.base import ModelContract
from comanip.otg.events import Fault, MotionState, Phase
from comanip.otg.params import OTGParams

__all__ = [
    "NativeOTG1D",
    "NativeOTG1DData",
    "NativeOTG2D",
    "NativeOTG2DData",
    "NativeTaskInput",
    "NativeTaskReference",
    "NativeUnavailable",
]

_PHASES = tuple(Phase)
_STATES = tuple(MotionState)
_FAULTS = tuple(Fault)
_STATUS = (Status.OK, Status.FAULT)  # by the compiled update's code


class NativeUnavailable(ComanipError):
    """comanip was installed without its compiled module: the native generators do not exist."""

    def __init__(self) -> None:
        super().__init__(
            "the native OTG needs comanip's compiled module, which this installation lacks (installed with "
            "SKBUILD_WHEEL_CMAKE=false or built against another Pinocchio); use comanip.otg.OTG1D / OTG2D (the "
            "Python backend, same results), or reinstall comanip with a C++ compiler: pip install "
            "--force-reinstall --no-deps ."
        )


def _native():
    module = native_module()
    if module is None:
        raise NativeUnavailable
    return module


class NativeTaskInput(TaskInput):
    """A :class:`~comanip.cycle.TaskInput` whose ``force`` views a compiled buffer (write it in place)."""

    __slots__ = ("_buffer", "_force")

    def __init__(self, dim: int) -> None:
        self._buffer = _native().OTGInputBuffer(dim)
        self._force = self._buffer.force
        self.t = 0.0
        self.fresh = True

    @property
    def force(self) -> np.ndarray:
        """The operator's force [N] (dim,), a view of the compiled buffer: write it with ``inp.force[:] = ...``."""
        return self._force

    @force.setter
    def force(self, value: object) -> None:
        raise InvalidParameter(
            "inp.force", value, "cannot be rebound on a native input (the compiled generator reads its buffer): "
            "write the values in place, inp.force[:] = ..."
        )

    def copy(self) -> TaskInput:
        """A plain :class:`~comanip.cycle.TaskInput` with the same values."""
        c = TaskInput(len(self._force))
        c.t, c.fresh = self.t, self.fresh
        c.force[:] = self._force
        return c

    def __repr__(self) -> str:
        return f"NativeTaskInput(t={self.t!r}, force={self._force!r}, fresh={self.fresh!r})"


class NativeTaskReference(TaskReference):
    """A :class:`~comanip.cycle.TaskReference` that views the compiled generator's output buffer.

    ``position``, ``velocity``, ``acceleration`` and ``events`` are read-only views; ``speed``, ``phase``,
    ``state``, ``fault`` and ``n_events`` read the buffer.
    """

    __slots__ = ("_buffer",)

    def __init__(self, dim: int) -> None:
        native = _native()
        if native.OTG_EVENT_SIZE != EVENT_DTYPE.itemsize or native.OTG_MAX_EVENTS != MAX_EVENTS:
            raise ComanipError(
                f"comanip's compiled module has events of {native.OTG_EVENT_SIZE} bytes ({native.OTG_MAX_EVENTS} per "
                f"period) but EVENT_DTYPE has {EVENT_DTYPE.itemsize} ({MAX_EVENTS}): the module is out of date; "
                "rebuild it (pip install --force-reinstall --no-deps .)"
            )
        buffer = native.OTGOutputBuffer(dim)
        self._buffer = buffer
        self.position = buffer.position
        self.velocity = buffer.velocity
        self.acceleration = buffer.acceleration
        self.events = buffer.event_bytes.view(EVENT_DTYPE)

    @property
    def speed(self) -> float:
        """The speed V_p ≥ 0 of the profile [m/s]."""
        return self._buffer.speed

    @property
    def phase(self) -> Phase:
        """The phase of the profile."""
        return _PHASES[self._buffer.phase]

    @property
    def state(self) -> MotionState:
        """The motion state."""
        return _STATES[self._buffer.state]

    @property
    def fault(self) -> Fault:
        """The latched fault (``Fault.NONE`` if none)."""
        return _FAULTS[self._buffer.fault]

    @property
    def n_events(self) -> int:
        """How many of ``events`` are this period's."""
        return self._buffer.n_events

    def copy(self) -> TaskReference:
        """A plain :class:`~comanip.cycle.TaskReference` with the same values (kept by the next update)."""
        c = TaskReference(len(self.position))
        c.position[:] = self.position
        c.velocity[:] = self.velocity
        c.acceleration[:] = self.acceleration
        c.speed, c.phase, c.state, c.fault = self.speed, self.phase, self.state, self.fault
        c.events[:] = self.events
        c.n_events = self.n_events
        return c

    def __repr__(self) -> str:
        return repr(self.copy()).replace("TaskReference(", "NativeTaskReference(", 1)


def _forwarded(name: str, doc: str, codes: tuple | None = None) -> property:
    """A read-only property of a run's data: the compiled generator's ``name`` (an enum member by its code
    in ``codes``, if given)."""
    if codes is None:
        return property(lambda self: getattr(self._otg, name), doc=doc)
    return property(lambda self: codes[getattr(self._otg, name)], doc=doc)


class _NativeData:
    """The compiled generator of one run (created by ``create_data``; read-only from outside)."""

    __slots__ = ("_otg", "_update")

    def __init__(self, otg) -> None:
        self._otg = otg
        self._update = otg.update  # bound once: the per-period call

    def copy(self) -> _NativeData:
        """An independent copy of this run's state (``update`` on either leaves the other as it is)."""
        return type(self)(type(self._otg)(self._otg))

    t = _forwarded("time", "Time of the last update [s] (−inf before the first).")
    phase = _forwarded("phase", "The phase of the speed profile.", _PHASES)
    speed = _forwarded("speed", "The speed V_p ≥ 0 of the reference [m/s].")
    fault = _forwarded("fault", "The latched fault (``Fault.NONE`` if none); cleared by ``reset``.", _FAULTS)
    speed_rate = _forwarded("speed_rate", "dV_p/dt [m/s²].")


class NativeOTG1DData(_NativeData):
    """State of a :class:`NativeOTG1D` run."""

    __slots__ = ()

    force = _forwarded("force", "The filtered force the thresholds compare [N].")
    sense = _forwarded("sense", "+1 / −1: the sense of the current or last motion.")


class NativeOTG2DData(_NativeData):
    """State of a :class:`NativeOTG2D` run."""

    __slots__ = ()

    @property
    def force_xy(self) -> np.ndarray:
        """The filtered force (F_x, F_y) [N] (a read-only copy)."""
        f = np.array(self._otg.force_xy)
        f.flags.writeable = False
        return f

    heading = _forwarded("heading", "The direction ψ of the velocity [rad], in (−π, π].")
    turn_rate = _forwarded("turn_rate", "ψ̇ [rad/s].")
    path_length = _forwarded("path_length", "The path length travelled since the last reset [m].")


class _NativeOTG(ModelContract):
    """What both native generators share: the settings, the records, ``update`` (one compiled call)."""

    _data_type: type[_NativeData]
    _input_type = NativeTaskInput
    _output_type = NativeTaskReference

    def __init__(self, params: OTGParams) -> None:
        super().__init__(params)
        th = params.thresholds
        settings = _native().OTGSettings()
        for name in ("v0", "eps_r", "eps_f", "dt", "filter_tau", "stale_timeout", "force_max", "turn_rate_max",
                     "turn_accel_max", "reverse_angle", "eps_switch"):
            setattr(settings, name, getattr(params, name))
        for name in ("on_pos", "on_neg", "off_pos", "off_neg"):
            setattr(settings, name, getattr(th, name))
        self._settings = settings

    def create_data(self, position=None, heading: float = 0.0) -> _NativeData:
        """A new run at STOP at ``position`` ((s0,) in 1-D, (x0, y0) in 2-D; ``None``: 0), ``heading`` ψ [rad] in 2-D
        (unused in 1-D)."""
        data = self._data_type(_native().OTG(self._settings, self.dim))
        self.reset(data, (0.0,) * self.dim if position is None else position, heading)
        return data

    def reset(self, data: _NativeData, position=None, heading: float | None = None) -> None:
        """Back to STOP at ``position`` (``None``: where the reference is now); clears faults and filters."""
        self._check_data(data)
        if position is None:
            values = []
        else:
            arr = np.asarray(position, dtype=float).reshape(-1)
            if arr.shape != (self.dim,) or not np.all(np.isfinite(arr)):
                what = "(s0,): a finite arc length [m]" if self.dim == 1 else "(x0, y0): a finite position [m]"
                raise InvalidParameter("position", position, f"must be {what}")
            values = arr.tolist()
        if heading is None or self.dim == 1:
            heading = math.nan  # the compiled reset keeps the current heading (1-D: none)
        else:
            heading = float(heading)
            if not math.isfinite(heading):
                raise InvalidParameter("heading", heading, "must be a finite angle [rad]")
        data._otg.reset(values, heading)

    def update(self, data: _NativeData, inp: NativeTaskInput, out: NativeTaskReference) -> Status:
        """One control period: the sample ``inp`` at ``inp.t`` [s]; writes the reference into ``out``."""
        # the compiled call's code indexes the status; a code past the table (OTG_INVALID_TIME) is a refused time
        try:
            return _STATUS[data._update(inp._buffer, out._buffer, inp.t, inp.fresh)]
        except IndexError:
            self._refuse_time(data, inp)
        except (AttributeError, TypeError, ValueError):
            code = self._update_checked(data, inp, out)
            if code >= len(_STATUS):
                self._refuse_time(data, inp)
            return _STATUS[code]

    @staticmethod
    def _refuse_time(data: _NativeData, inp: NativeTaskInput) -> NoReturn:
        """A time that goes backwards or is not finite: the compiled generator changed nothing."""
        raise InvalidParameter(
            "t", inp.t, f"must be finite and ≥ the previous update's t = {data.t!r} (call reset() to restart)"
        )

    def _update_checked(self, data: object, inp: object, out: object) -> int:
        """The compiled call refused its arguments: name the record it cannot use, or call it again with
        ``inp.t`` and ``inp.fresh`` as a Python float and bool (a numpy scalar, an int, ...)."""
        name = type(self).__name__
        self._check_data(data)
        for what, record, kind in (("inp", inp, NativeTaskInput), ("out", out, NativeTaskReference)):
            if not isinstance(record, kind) or record._buffer.dim != self.dim:
                maker = "create_input" if what == "inp" else "create_output"
                raise InvalidParameter(
                    what, f"a {record.__class__.__name__}",
                    f"must come from {name}.{maker}() (a {self.dim}-D record whose arrays view the compiled buffers "
                    "that update reads and writes)",
                )
        try:
            t = float(inp.t)
        except (TypeError, ValueError):
            raise InvalidParameter("inp.t", inp.t, "must be a real number: the time [s]") from None
        return data._update(inp._buffer, out._buffer, t, bool(inp.fresh))

    def _check_data(self, data: object) -> None:
        if not isinstance(data, self._data_type) or data._otg.dim != self.dim:
            name = type(self).__name__
            raise InvalidParameter("data", f"a {data.__class__.__name__}", f"must come from {name}.create_data()")


class NativeOTG1D(_NativeOTG):
    """The compiled :class:`~comanip.otg.OTG1D`: the signed tangential force ``(f,)`` [N] in, the arc length
    ``(s,)``, ``(ṡ,)``, ``(s̈,)`` [m, m/s, m/s²] out.

    Args:
        params: Validated :class:`~comanip.otg.OTGParams`.
    """

    dim = 1
    _data_type = NativeOTG1DData


class NativeOTG2D(_NativeOTG):
    """The compiled :class:`~comanip.otg.OTG2D`: the in-plane force ``(F_x, F_y)`` [N] in, ``(x, y)`` and its
    derivatives [m, m/s, m/s²] out.

    Args:
        params: Validated :class:`~comanip.otg.OTGParams`.
    """

    dim = 2
    _data_type = NativeOTG2DData
