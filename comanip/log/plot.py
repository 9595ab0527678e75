"""The paper's figures (Jlassi et al. 2014, Figures 7–9), regenerated from a log alone.

- Figure 7: the normalised operator force F̂_h = F_h / ‖F_h‖∞ (red), the normalised reference velocity of the
  first active joint q̇_d / ‖q̇_d‖∞ (blue), the normalised thresholds f_th+ (dashed) and f_th− (dot-dashed)
  from the logged scenario, and the OTG phases as shaded bands. For a one-active-joint arm F_h is the signed
  tangential force (``force_tangential``); with more active joints, |F| and the reference speed are shown.
- Figures 8–9: every joint against its reference (degrees), and the tracking errors.

matplotlib is imported only here (``pip install comanip[plot]``); no pyplot, so no display is needed.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from comanip.exceptions import ComanipError
from comanip.log.reader import LogData

__all__ = ["plot_log"]

_PHASE_COLORS = {"STOP": "#eeeeee", "RISE": "#d6f5d6", "CRUISE": "#cfe3ff", "FALL": "#ffe0c2"}


def _matplotlib() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ComanipError("plotting needs matplotlib, which is not installed: pip install comanip[plot] "
                           "(or pip install matplotlib)") from e
    return Figure


def _normalise(x: np.ndarray) -> tuple[np.ndarray, float]:
    m = float(np.max(np.abs(x))) if len(x) else 0.0
    return (x / m if m > 0 else x), m


def _phase_bands(ax: Any, t: np.ndarray, names: np.ndarray, label: bool) -> None:
    if len(t) == 0:
        return
    change = np.flatnonzero(names[1:] != names[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(t) - 1]])
    seen = set()
    for a, b in zip(starts, ends):
        name = str(names[a])
        ax.axvspan(t[a], t[b], color=_PHASE_COLORS.get(name, "#ffffff"), lw=0, zorder=0,
                   label=name.lower() if label and name not in seen else None)
        seen.add(name)


def plot_log(log: LogData, out: str | os.PathLike[str], *, dpi: int = 120) -> Path:
    """Draw the Figure 7–9 style plots of ``log`` into ``out`` (PNG, or any format matplotlib knows from the
    extension). Returns the path written."""
    Figure = _matplotlib()
    st = log.state
    if not st or len(st.get("t", ())) < 2:
        raise ComanipError(f"{log.path} has fewer than two state messages on /comanip/state: nothing to plot")
    t = st["t"]
    names = log.joint_names or tuple(f"q{i}" for i in range(st["q"].shape[1]))
    active = log.active_names or names[:1]
    scenario = log.scenario or {}
    ctrl = scenario.get("controller", {}) if isinstance(scenario, dict) else {}
    n = st["q"].shape[1]

    fig = Figure(figsize=(11, 3.2 + 2.4 * (n + 1)), dpi=dpi, layout="constrained")
    axes = fig.subplots(n + 2, 1, sharex=True)

    # Figure 7: force, velocity reference, thresholds, phases
    ax = axes[0]
    one = len(active) == 1
    if one:
        force, fmax = _normalise(st["force_tangential"])
        j = names.index(active[0]) if active[0] in names else 0
        vel, _ = _normalise(st["v_ref"][:, j])
        flabel, vlabel = r"$\hat F_h$ (tangential force)", rf"$\dot{{{_tex(active[0])}}}_d$ (normalised)"
    else:
        force, fmax = _normalise(st["force_norm"])
        vel, _ = _normalise(st["ref_speed"])
        flabel, vlabel = r"$\|F_h\|$ (normalised)", "reference speed (normalised)"
    _phase_bands(ax, t, st["phase_name"], label=True)
    ax.plot(t, force, color="tab:red", lw=1.3, label=flabel)
    ax.plot(t, vel, color="tab:blue", lw=1.3, label=vlabel)
    for key, style, text in (("threshold_pos", "--", r"$f_{th+}$"), ("threshold_neg", "-.", r"$f_{th-}$")):
        value = ctrl.get(key)
        if isinstance(value, int | float) and fmax > 0 and math.isfinite(value) and (one or value > 0):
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
        ax.plot(t, np.degrees(st["q_ref"][:, i]), color="black", ls="--", lw=1.1, label=f"${sym}_d$ (reference)")
        ax.plot(t, np.degrees(st["q"][:, i]), color="tab:green" if i else "tab:purple", lw=1.2, label=f"${sym}$")
        ax.set_ylabel(f"{names[i]} [deg]")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[1].set_title("Figures 8–9 — trajectory tracking", fontsize=10)
    ax = axes[-1]
    for i in range(n):
        sym = _tex(names[i])
        ax.plot(t, np.degrees(st["q_err"][:, i]), lw=1.0, label=f"${sym} - {sym}_d$")
    ax.set_ylabel("error [deg]")
    ax.set_xlabel("t [s]")
    ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.3)

    status = log.status.get("status", "")
    title = f"{scenario.get('name', log.path.name) if isinstance(scenario, dict) else log.path.name}"
    if status and status != "completed":
        title += f" ({status})"
    m = log.metrics or {}
    bits = []
    if "collinearity_cruise_mean_deg" in m:
        bits.append(f"collinearity in cruise {m['collinearity_cruise_mean_deg']:.3g}°")
    if "peak_speed" in m:
        bits.append(f"peak speed {m['peak_speed']:.3g} m/s")
    if "sway_max_deg" in m:
        bits.append(f"max sway {m['sway_max_deg']:.3g}°")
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
