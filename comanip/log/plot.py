"""The paper's figures (Jlassi et al. 2014, Figures 7–9), regenerated from a log alone.

- Figure 7: the normalised operator force F̂_h = F_h / ‖F_h‖∞ (red), the normalised reference velocity of the
  first active joint q̇_d / ‖q̇_d‖∞ (blue), the normalised thresholds f_th+ (dashed) and f_th− (dot-dashed)
  from the logged scenario, and the OTG phases as shaded bands. For a one-active-joint arm F_h is the signed
  tangential force (``force_tangential``); with more active joints, |F| and the reference speed are shown.
- Figures 8–9: every joint against its reference (degrees), and the tracking errors.

A log of any length is drawn from one streaming pass (:class:`~comanip.log.reader.LogStream`) with per-pixel
decimation: the time axis is cut into as many bins as the figure is wide in pixels, and each curve keeps, per
bin, its smallest and its largest value with the times they occur (drawn in time order), which is what a line
through every sample would draw at that width; the phase bands take each bin's most frequent phase. Memory is
that of the bins and of one batch of rows, whatever the log's length.

matplotlib is imported only here (``pip install comanip[plot]``); no pyplot, so no display is needed.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from comanip.exceptions import ComanipError, InvalidParameter
from comanip.log.reader import LogData, LogStream
from comanip.otg.events import Phase

__all__ = ["MinMaxBins", "plot_log"]

_PHASE_COLORS = {"STOP": "#eeeeee", "RISE": "#d6f5d6", "CRUISE": "#cfe3ff", "FALL": "#ffe0c2"}
_PHASES = tuple(p.name for p in Phase)  # in code order: the log's phase codes index it
FIG_WIDTH_IN = 11.0  # [in]
DPI_RANGE = (10, 1200)


def _matplotlib() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ComanipError("plotting needs matplotlib, which is not installed: pip install comanip[plot] "
                           "(or pip install matplotlib)") from e
    return Figure


class MinMaxBins:
    """Per-pixel decimation of ``k`` curves sampled at common times: ``bins`` equal slices of
    ``[t_lo, t_hi]`` [s], each keeping per curve the smallest and the largest value and their times, and
    the number of rows of each OTG phase. Rows are added in batches (any order); memory is O(bins · k)."""

    def __init__(self, bins: int, t_lo: float, t_hi: float, k: int) -> None:
        self.bins, self.k = int(bins), int(k)
        self.t_lo = float(t_lo)
        self.width = max(float(t_hi) - self.t_lo, 1e-12) / self.bins
        self.lo = np.full((self.bins, self.k), np.inf)
        self.hi = np.full((self.bins, self.k), -np.inf)
        self.t_at_lo = np.zeros((self.bins, self.k))
        self.t_at_hi = np.zeros((self.bins, self.k))
        self.phase_rows = np.zeros((self.bins, len(_PHASES) + 1), dtype=np.int64)
        self.rows = 0

    def add(self, t: np.ndarray, y: np.ndarray, phase: np.ndarray | None = None) -> None:
        """Add rows: times ``t`` (m,), values ``y`` (m, k), optionally the phase names (m,)."""
        m = len(t)
        if m == 0:
            return
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(m)):
            t, y = t[order], y[order]
            phase = phase[order] if phase is not None else None
        b = np.clip(np.floor((t - self.t_lo) / self.width), 0, self.bins - 1).astype(np.int64)
        starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
        ub = b[starts]
        seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, m]))
        rows = np.arange(m)[:, None]
        for ext, store, t_store, better in ((np.minimum, self.lo, self.t_at_lo, np.less),
                                            (np.maximum, self.hi, self.t_at_hi, np.greater)):
            val = ext.reduceat(y, starts, axis=0)  # (segments, k)
            first = np.minimum.reduceat(np.where(y == val[seg], rows, m), starts, axis=0)  # where it is
            when = t[np.minimum(first, m - 1)]
            take = better(val, store[ub])
            store[ub] = np.where(take, val, store[ub])
            t_store[ub] = np.where(take, when, t_store[ub])
        if phase is not None:
            code = np.full(m, len(_PHASES), dtype=np.int64)
            for i, name in enumerate(_PHASES):
                code[phase == name] = i
            np.add.at(self.phase_rows, (b, code), 1)
        self.rows += m

    def curve(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Curve ``j`` decimated: each bin's extremes at their times, in time order."""
        has = self.hi[:, j] >= self.lo[:, j]
        ta, tb = self.t_at_lo[has, j], self.t_at_hi[has, j]
        ya, yb = self.lo[has, j], self.hi[has, j]
        swap = tb < ta
        first_t, second_t = np.where(swap, tb, ta), np.where(swap, ta, tb)
        first_y, second_y = np.where(swap, yb, ya), np.where(swap, ya, yb)
        return np.column_stack([first_t, second_t]).ravel(), np.column_stack([first_y, second_y]).ravel()

    def peak(self, j: int) -> float:
        """The largest |value| of curve ``j`` (0 without rows)."""
        has = self.hi[:, j] >= self.lo[:, j]
        return float(max(np.max(np.abs(self.lo[has, j]), initial=0.0), np.max(np.abs(self.hi[has, j]), initial=0.0)))

    def bands(self) -> list[tuple[float, float, str]]:
        """The phase bands: runs of bins of one most frequent phase, as (start, end [s], phase)."""
        counted = self.phase_rows.sum(axis=1) > 0
        if not counted.any():
            return []
        idx = np.flatnonzero(counted)
        names = [(*_PHASES, "UNKNOWN")[c] for c in np.argmax(self.phase_rows[idx], axis=1).tolist()]
        out: list[tuple[float, float, str]] = []
        for i, name in zip(idx.tolist(), names):
            a, b = self.t_lo + i * self.width, self.t_lo + (i + 1) * self.width
            if out and out[-1][2] == name:
                out[-1] = (out[-1][0], b, name)
            else:
                out.append((a, b, name))
        return out


def _fields(one: bool) -> list[str]:
    return ["t", "q", "q_ref", "q_err", "phase_name"] + (["force_tangential", "v_ref"] if one else
                                                         ["force_norm", "ref_speed"])


def _columns(batch: dict[str, np.ndarray], one: bool, j: int) -> np.ndarray:
    """The curves of one batch: force, velocity, then q_ref, q and q − q_ref of every joint [deg]."""
    if one:
        force, vel = batch["force_tangential"], batch["v_ref"][:, j]
    else:
        force, vel = batch["force_norm"], batch["ref_speed"]
    return np.column_stack([force, vel, np.degrees(batch["q_ref"]), np.degrees(batch["q"]),
                            np.degrees(batch["q_err"])])


def _binning(names: tuple[str, ...], active: tuple[str, ...], n: int, bins: int, t0: float,
             t1: float) -> tuple[tuple[str, ...], tuple[str, ...], bool, int, MinMaxBins]:
    """For a log of ``n`` joints: its joint names (q0, q1, ... if it has none), its active ones (the first joint
    if none), whether one joint is active, the index of the first active one among the names, and the
    :class:`MinMaxBins` that its state rows from ``t0`` to ``t1`` go into."""
    names = names or tuple(f"q{i}" for i in range(n))
    active = active or names[:1]
    j = names.index(active[0]) if active[0] in names else 0
    return names, active, len(active) == 1, j, MinMaxBins(bins, t0, t1, 2 + 3 * n)


def plot_log(log: LogData | str | os.PathLike[str], out: str | os.PathLike[str], *, dpi: int = 120) -> Path:
    """Draw the Figure 7–9 style plots of a log into ``out`` (PNG, or any format matplotlib knows from the
    extension). ``log``: a log's path, read in one streaming pass (any size), or a :class:`LogData` already in
    memory. Returns the path written."""
    Figure = _matplotlib()
    if isinstance(dpi, bool) or not isinstance(dpi, int | np.integer) or not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise InvalidParameter("--dpi", dpi, f"an integer from {DPI_RANGE[0]} to {DPI_RANGE[1]} (dots per inch)")
    bins = round(FIG_WIDTH_IN * dpi)  # one bin per pixel of the figure's width
    if isinstance(log, LogData):
        st = log.state
        count = len(st.get("t", ()))
        names, active = log.joint_names, log.active_names
        if count >= 2:
            names, active, one, j, dec = _binning(names, active, st["q"].shape[1], bins,
                                                  float(st["t"].min()), float(st["t"].max()))
            dec.add(st["t"], _columns(st, one, j), st["phase_name"])
        info = (log.path, log.scenario or {}, log.status, log.metrics or {})
    else:
        with LogStream(log) as stream:
            count = stream.state_count
            names, active = stream.joint_names, stream.active_names
            if count >= 2:
                dec = None
                for batch in stream.state_batches(_fields(len(active) <= 1)):
                    if dec is None:
                        names, active, one, j, dec = _binning(names, active, batch["q"].shape[1], bins,
                                                              stream.span[0], stream.span[1])
                    dec.add(batch["t"], _columns(batch, one, j), batch["phase_name"])
                count = dec.rows if dec is not None else 0
            info = (stream.path, stream.scenario or {}, stream.status, stream.metrics or {})
    path, scenario, status_rec, metrics = info
    if count < 2:
        raise ComanipError(f"{path} has fewer than two state messages on /comanip/state: nothing to plot")
    return _draw(Figure, dec, names, active, one, scenario, status_rec, metrics, path, out, dpi)


def _draw(Figure: Any, dec: MinMaxBins, names: tuple[str, ...], active: tuple[str, ...], one: bool,
          scenario: dict[str, Any], status_rec: dict[str, str], m: dict[str, Any], log_path: Path,
          out: str | os.PathLike[str], dpi: int) -> Path:
    ctrl = scenario.get("controller", {}) if isinstance(scenario, dict) else {}
    ctrl = ctrl if isinstance(ctrl, dict) else {}
    n = len(names)
    fig = Figure(figsize=(FIG_WIDTH_IN, 3.2 + 2.4 * (n + 1)), dpi=dpi, layout="constrained")
    axes = fig.subplots(n + 2, 1, sharex=True)

    # Figure 7: force, velocity reference, thresholds, phases
    ax = axes[0]
    fmax, vmax = dec.peak(0), dec.peak(1)
    if one:
        flabel, vlabel = r"$\hat F_h$ (tangential force)", rf"$\dot{{{_tex(active[0])}}}_d$ (normalised)"
    else:
        flabel, vlabel = r"$\|F_h\|$ (normalised)", "reference speed (normalised)"
    seen = set()
    for a, b, name in dec.bands():
        ax.axvspan(a, b, color=_PHASE_COLORS.get(name, "#ffffff"), lw=0, zorder=0,
                   label=name.lower() if name not in seen else None)
        seen.add(name)
    tf, yf = dec.curve(0)
    tv, yv = dec.curve(1)
    ax.plot(tf, yf / fmax if fmax > 0 else yf, color="tab:red", lw=1.3, label=flabel)
    ax.plot(tv, yv / vmax if vmax > 0 else yv, color="tab:blue", lw=1.3, label=vlabel)
    for key, style, text in (("threshold_pos", "--", r"$f_{th+}$"), ("threshold_neg", "-.", r"$f_{th-}$")):
        value = ctrl.get(key)
        if (isinstance(value, int | float) and not isinstance(value, bool) and fmax > 0 and math.isfinite(value)
                and (one or value > 0)):
            ax.axhline(value / fmax, color="#8c564b", ls=style, lw=1.0, label=text)
    ax.set_ylabel("normalised")
    ax.set_title("Figure 7 — OTG: the operator's force and the reference velocity it generates"
                 + (f" (‖F_h‖∞ = {fmax:.3g} N)" if fmax > 0 else ""), fontsize=10)
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax.grid(alpha=0.3)

    # Figures 8-9: each joint against its reference
    for i in range(n):
        ax = axes[1 + i]
        sym = _tex(names[i])
        ax.plot(*dec.curve(2 + i), color="black", ls="--", lw=1.1, label=f"${sym}_d$ (reference)")
        ax.plot(*dec.curve(2 + n + i), color="tab:green" if i else "tab:purple", lw=1.2, label=f"${sym}$")
        ax.set_ylabel(f"{names[i]} [deg]")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[1].set_title("Figures 8–9 — trajectory tracking", fontsize=10)
    ax = axes[-1]
    for i in range(n):
        sym = _tex(names[i])
        ax.plot(*dec.curve(2 + 2 * n + i), lw=1.0, label=f"${sym} - {sym}_d$")
    ax.set_ylabel("error [deg]")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.3)

    status = status_rec.get("status", "")
    name = scenario.get("name") if isinstance(scenario, dict) else None
    title = str(name) if isinstance(name, str) and name else log_path.name
    if status and status != "completed":
        title += f" ({status})"
    bits = []
    for key, text, unit in (("collinearity_cruise_mean_deg", "collinearity in cruise", "°"),
                            ("peak_speed", "peak speed", " m/s"), ("sway_max_deg", "max sway", "°")):
        value = m.get(key)
        if isinstance(value, int | float) and not isinstance(value, bool):
            bits.append(f"{text} {value:.3g}{unit}")
    fig.suptitle(title + ("  —  " + ", ".join(bits) if bits else ""), fontsize=11)
    path = Path(out)
    try:
        fig.savefig(path)
    except (OSError, ValueError) as e:
        raise ComanipError(f"cannot write the plot {str(out)!r}: {e}") from e
    return path


def _tex(name: str) -> str:
    greek = {"theta", "phi", "alpha", "beta", "gamma", "psi", "omega"}
    return "\\" + name if name in greek else r"\mathrm{" + name.replace("_", r"\_") + "}"
