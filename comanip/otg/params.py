"""Parameters of the event-controlled OTG, validated once, before the control loop.

Every check raises :class:`comanip.exceptions.InvalidParameter` whose message gives the valid
range and how to fix it. Defaults reproduce the paper's scenario (Section 4.5): ε_r = 0.6 s,
ε_f = 0.3 s, thresholds f_th+ = +4.475 N and f_th− = −4.45 N; the paper does not give V_0, for
which the default is 0.2 m/s at the interaction point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from comanip.exceptions import InvalidParameter
from comanip.otg.profile import ProfileBounds, profile_bounds

__all__ = ["ISO_HAND_GUIDING_SPEED", "OTGParams", "Thresholds"]

#: Reduced speed for hand guiding in ISO 10218-1 [m/s]: the default ceiling ``v_max`` of V_0.
ISO_HAND_GUIDING_SPEED = 0.25


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InvalidParameter(name, value, "must be a real number") from None
    if not math.isfinite(x):
        raise InvalidParameter(name, value, "must be finite")
    return x


def _positive(name: str, value: object, expected: str) -> float:
    """``value`` as a finite number > 0; ``expected`` says what it must be when it is not."""
    x = _finite(name, value)
    if x <= 0.0:
        raise InvalidParameter(name, value, expected)
    return x


@dataclass(frozen=True)
class Thresholds:
    """Force thresholds with hysteresis (paper 3.3 a, 4.3 and Remark 4.1) [N].

    One threshold per sense, each with an *on* level (a rising crossing requests motion) and
    an *off* level closer to zero (a falling crossing requests immobility)::

        on_neg ≤ off_neg ≤ 0 ≤ off_pos ≤ on_pos,    on_neg < 0 < on_pos

    Positive sense (1-D): the request turns on when f ≥ on_pos and off when f < off_pos;
    negative sense: on when f ≤ on_neg, off when f > off_neg. With ``off == on`` (hysteresis
    0) this is the paper's plain comparator. The 2-D generator compares the magnitude |F| with
    ``on_pos`` / ``off_pos`` and ignores the negative levels.

    Args:
        on_pos: f_th+ [N], > 0. Default 4.475 N (paper 4.5).
        on_neg: f_th− [N], < 0. Default −4.45 N (paper 4.5).
        hysteresis: Width of each band [N], ≥ 0, used for the off levels not given
            explicitly. Default 1 N: noise of ±0.3 N around a level never chatters.
        off_pos: Off level of the positive sense [N]; default ``on_pos - hysteresis``.
        off_neg: Off level of the negative sense [N]; default ``on_neg + hysteresis``.
    """

    on_pos: float = 4.475
    on_neg: float = -4.45
    hysteresis: float = 1.0
    off_pos: float = None  # type: ignore[assignment]  # None: on_pos − hysteresis, resolved at init
    off_neg: float = None  # type: ignore[assignment]  # None: on_neg + hysteresis

    def __post_init__(self) -> None:
        on_pos = _finite("on_pos", self.on_pos)
        on_neg = _finite("on_neg", self.on_neg)
        hyst = _finite("hysteresis", self.hysteresis)
        if on_pos <= 0.0:
            raise InvalidParameter("on_pos", self.on_pos, "must be > 0 N (the threshold of the positive sense)")
        if on_neg >= 0.0:
            raise InvalidParameter(
                "on_neg", self.on_neg, "must be < 0 N (the threshold of the negative sense is negative)"
            )
        if hyst < 0.0:
            raise InvalidParameter("hysteresis", self.hysteresis, "must be ≥ 0 N (0 = plain comparator)")
        off_pos = on_pos - hyst if self.off_pos is None else _finite("off_pos", self.off_pos)
        off_neg = on_neg + hyst if self.off_neg is None else _finite("off_neg", self.off_neg)
        if not 0.0 <= off_pos <= on_pos:
            hint = (
                f"lower the hysteresis below on_pos = {on_pos} N or give off_pos explicitly"
                if self.off_pos is None
                else "choose an off level between 0 and the on level"
            )
            raise InvalidParameter("off_pos", off_pos, f"must satisfy 0 ≤ off_pos ≤ on_pos = {on_pos} N; {hint}")
        if not on_neg <= off_neg <= 0.0:
            hint = (
                f"lower the hysteresis below |on_neg| = {-on_neg} N or give off_neg explicitly"
                if self.off_neg is None
                else "choose an off level between the on level and 0"
            )
            raise InvalidParameter("off_neg", off_neg, f"must satisfy on_neg = {on_neg} N ≤ off_neg ≤ 0; {hint}")
        for name, value in (
            ("on_pos", on_pos),
            ("on_neg", on_neg),
            ("hysteresis", hyst),
            ("off_pos", off_pos),
            ("off_neg", off_neg),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def symmetric(cls, level: float, hysteresis: float = 1.0) -> Thresholds:
        """Same on level ``level`` [N] in both senses (the natural choice for |F| in 2-D)."""
        return cls(on_pos=level, on_neg=-level, hysteresis=hysteresis)


@dataclass(frozen=True)
class OTGParams:
    """Parameters of the OTG (paper 3.3, Table 1), validated at construction.

    Args:
        v0: Cruise speed V_0 of the interaction point [m/s], 0 < v0 ≤ v_max.
        eps_r: Rise time ε_r [s], > 0 (paper: 0.6 s).
        eps_f: Fall time ε_f [s], > 0 (paper: 0.3 s). A fall, from any state, reaches
            standstill within ε_f.
        dt: Control period [s], 0 < dt ≤ min(ε_r, ε_f).
        thresholds: Force thresholds and hysteresis, see :class:`Thresholds`.
        filter_tau: Time constant of the first-order force filter [s], ≥ 0; 0 = no filter
            (default, as in the paper). Discretised exactly: y += (1 − e^(−dt/τ))·(f − y).
        stale_timeout: A fault is raised when no fresh sample arrived for longer than this [s],
            ≥ dt. Default max(0.05 s, 5·dt).
        force_max: Largest plausible force magnitude [N]; a sample beyond it is a fault.
            Must exceed both on levels. Default 150 N (an order of magnitude above hand-guiding
            forces; set it to your sensor's range).
        v_max: Ceiling on V_0 [m/s], default 0.25 m/s (ISO 10218-1's reduced speed for hand
            guiding). Raise it explicitly to allow a faster cruise speed.
        turn_rate_max: 2-D: bound Ω on the turning rate of the velocity direction [rad/s],
            default π rad/s.
        turn_accel_max: 2-D: bound Ω̇ on its rate of change [rad/s²], default 4·Ω (full rate in
            0.25 s).
        reverse_angle: 2-D: when the force points more than this [rad] away from the motion,
            the generator stops and restarts along the force instead of turning at speed;
            in (0, π], default π/2. (1-D: a reversal of sense always goes through a stop.)
        eps_switch: Longest duration [s] over which the progress rate is reversed at an event
            in mid-transient (see :mod:`comanip.otg.profile`); > 0, default min(ε_r, ε_f)/2.
    """

    v0: float = 0.2
    eps_r: float = 0.6
    eps_f: float = 0.3
    dt: float = 1e-3
    thresholds: Thresholds = field(default_factory=Thresholds)
    filter_tau: float = 0.0
    stale_timeout: float = None  # type: ignore[assignment]  # None: max(0.05 s, 5·dt)
    force_max: float = 150.0
    v_max: float = ISO_HAND_GUIDING_SPEED
    turn_rate_max: float = math.pi
    turn_accel_max: float = None  # type: ignore[assignment]  # None: 4·turn_rate_max
    reverse_angle: float = math.pi / 2
    eps_switch: float = None  # type: ignore[assignment]  # None: min(eps_r, eps_f)/2

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Check every parameter (called by the constructor); raise ``InvalidParameter``.

        Resolves the defaults given as ``None`` in place, so that ``repr`` shows the values used.
        """
        put = object.__setattr__
        v_max = _positive("v_max", self.v_max, "must be > 0 m/s")
        v0 = _positive("v0", self.v0, "must be > 0 m/s (the cruise speed V_0)")
        if v0 > v_max:
            raise InvalidParameter(
                "v0",
                self.v0,
                f"must be ≤ v_max = {v_max:g} m/s"
                + (" (ISO 10218-1 hand-guiding speed)" if v_max == ISO_HAND_GUIDING_SPEED else "")
                + "; raise v_max explicitly to allow faster",
            )
        eps_r = _positive("eps_r", self.eps_r, "must be > 0 s (the rise time ε_r)")
        eps_f = _positive("eps_f", self.eps_f, "must be > 0 s (the fall time ε_f)")
        dt = _positive("dt", self.dt, "must be > 0 s (the control period)")
        if dt > min(eps_r, eps_f):
            raise InvalidParameter(
                "dt",
                self.dt,
                f"must be ≤ min(eps_r, eps_f) = {min(eps_r, eps_f):g} s so that every transient is "
                "sampled; shorten the control period or lengthen the transients",
            )
        if not isinstance(self.thresholds, Thresholds):
            raise InvalidParameter(
                "thresholds", self.thresholds, "must be a comanip.otg.Thresholds(on_pos=..., on_neg=...)"
            )
        th = self.thresholds
        tau = _finite("filter_tau", self.filter_tau)
        if tau < 0.0:
            raise InvalidParameter("filter_tau", self.filter_tau, "must be ≥ 0 s (0 disables the filter)")
        stale = max(0.05, 5.0 * dt) if self.stale_timeout is None else _finite("stale_timeout", self.stale_timeout)
        if stale < dt:
            raise InvalidParameter(
                "stale_timeout", stale, f"must be ≥ dt = {dt:g} s (a fresh sample cannot come more often)"
            )
        fmax = _finite("force_max", self.force_max)
        level = max(th.on_pos, -th.on_neg)
        if fmax <= level:
            raise InvalidParameter(
                "force_max",
                self.force_max,
                f"must be > the largest on level {level:g} N, otherwise no motion can start",
            )
        omega = _positive("turn_rate_max", self.turn_rate_max, "must be > 0 rad/s")
        omega_dot = 4.0 * omega if self.turn_accel_max is None else _finite("turn_accel_max", self.turn_accel_max)
        if omega_dot <= 0.0:
            raise InvalidParameter("turn_accel_max", omega_dot, "must be > 0 rad/s²")
        rev = _finite("reverse_angle", self.reverse_angle)
        if not 0.0 < rev <= math.pi:
            raise InvalidParameter("reverse_angle", self.reverse_angle, "must be in (0, π] rad")
        sw = min(eps_r, eps_f) / 2.0 if self.eps_switch is None else _finite("eps_switch", self.eps_switch)
        if sw <= 0.0:
            raise InvalidParameter("eps_switch", sw, "must be > 0 s")
        for name, value in (
            ("v0", v0),
            ("eps_r", eps_r),
            ("eps_f", eps_f),
            ("dt", dt),
            ("filter_tau", tau),
            ("stale_timeout", stale),
            ("force_max", fmax),
            ("v_max", v_max),
            ("turn_rate_max", omega),
            ("turn_accel_max", omega_dot),
            ("reverse_angle", rev),
            ("eps_switch", sw),
        ):
            put(self, name, value)

    @property
    def bounds(self) -> ProfileBounds:
        """The guaranteed bounds of the generated reference, see :func:`profile_bounds`."""
        return profile_bounds(self.v0, self.eps_r, self.eps_f, self.eps_switch, self.turn_rate_max, self.turn_accel_max)
