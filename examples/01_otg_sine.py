"""Reproduce the paper's Figure 7: the event-controlled OTG driven by a sine force.

    python examples/01_otg_sine.py [OUT.png] [--hysteresis H] [--duration S]

Writes OUT.png (default docs/img/fig7_otg_sine.png): the normalised force F_h / ||F_h||∞ (red),
the normalised velocity reference θ̇_d / ||θ̇_d||∞ = v / V_0 (blue), the normalised thresholds
f_th+ (dashed) and f_th− (dot-dashed, brown), and the phases RAMP (rise or fall), CRUISE and STOP.

Values: from the paper, ε_r = 0.6 s, ε_f = 0.3 s, f_th+ = 4.475 N, f_th− = −4.45 N. The paper does
not give the rest; chosen here: V_0 = 0.2 m/s at the interaction point, a sine of 10 N amplitude
and 10 s period (as in examples/penducobot_paper.toml), 1 kHz, two periods. The paper's comparator has
no hysteresis, so the default here is ``--hysteresis 0``; with the library's default (1 N), each
fall starts when the force drops below the off level, 1 N closer to zero.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from comanip.cycle import TaskInput, TaskReference
from comanip.otg import OTG1D, EventKind, OTGParams, Phase, Thresholds, events_of

AMPLITUDE = 10.0  # [N], chosen
PERIOD = 10.0  # [s], chosen
V0 = 0.2  # [m/s], chosen
DT = 1e-3  # [s]


def run(hysteresis: float, duration: float):
    params = OTGParams(
        v0=V0, eps_r=0.6, eps_f=0.3, dt=DT, thresholds=Thresholds(on_pos=4.475, on_neg=-4.45, hysteresis=hysteresis)
    )
    model = OTG1D(params)
    data, inp, out = model.create_data(), TaskInput(1), TaskReference(1)
    n = round(duration / DT) + 1
    t = np.arange(n) * DT
    f = AMPLITUDE * np.sin(2.0 * math.pi * t / PERIOD)
    v = np.empty(n)
    phase = []
    events = []
    for k in range(n):
        inp.t, inp.force[0] = t[k], f[k]
        model.update(data, inp, out)
        v[k] = out.velocity[0]
        phase.append(Phase(out.phase))
        events.extend(events_of(out))
    return params, t, f, v, phase, events


def phase_spans(t, phase):
    """(start, end, label) of consecutive samples with the same displayed phase (RAMP = rise or fall)."""
    label = ["RAMP" if p in (Phase.RISE, Phase.FALL) else p.name for p in phase]
    spans, start = [], 0
    for k in range(1, len(t) + 1):
        if k == len(t) or label[k] != label[start]:
            spans.append((t[start], t[k - 1], label[start]))
            start = k
    return spans


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="docs/img/fig7_otg_sine.png", help="PNG to write")
    ap.add_argument("--hysteresis", type=float, default=0.0, help="band of each threshold [N] (paper: 0)")
    ap.add_argument("--duration", type=float, default=2 * PERIOD, help="simulated time [s]")
    args = ap.parse_args(argv)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("this example needs matplotlib: pip install 'comanip[plot]'", file=sys.stderr)
        return 1

    params, t, f, v, phase, events = run(args.hysteresis, args.duration)
    th = params.thresholds
    fmax = np.max(np.abs(f))
    fig, ax = plt.subplots(figsize=(10, 4.2))
    colours = {"RAMP": "#fde2b8", "CRUISE": "#d5ecd4", "STOP": "#e6e6e6"}
    for a, b, lab in phase_spans(t, phase):
        ax.axvspan(a, b + DT, color=colours[lab], lw=0, zorder=0)
        if b - a > 0.45:
            ax.text((a + b) / 2, 1.13, lab, ha="center", va="center", fontsize=7.5, rotation=90 if b - a < 1.2 else 0)
    ax.plot(t, f / fmax, color="red", lw=1.4, label=r"$\hat F_h = F_h / \|F_h\|_\infty$")
    ax.plot(t, v / np.max(np.abs(v)), color="blue", lw=1.6, label=r"$\dot\theta_d / \|\dot\theta_d\|_\infty$")
    ax.axhline(th.on_pos / fmax, color="saddlebrown", ls="--", lw=1.1, label=r"$f_{th+}$")
    ax.axhline(th.on_neg / fmax, color="saddlebrown", ls="-.", lw=1.1, label=r"$f_{th-}$")
    if args.hysteresis > 0:
        ax.axhline(th.off_pos / fmax, color="saddlebrown", ls=":", lw=0.9, label="off levels")
        ax.axhline(th.off_neg / fmax, color="saddlebrown", ls=":", lw=0.9)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(-1.25, 1.25)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("normalised")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8, ncol=4, framealpha=0.9)
    ax.set_title(
        f"Figure 7: OTG under a sine force ({AMPLITUDE:g} N, {PERIOD:g} s); ε_r = 0.6 s, ε_f = 0.3 s, "
        f"V_0 = {V0:g} m/s, hysteresis {args.hysteresis:g} N",
        fontsize=9.5,
    )
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    for e in events:
        if e.kind is EventKind.PHASE:
            print(f"  t = {e.t:7.3f} s  {e.previous.name:>6} -> {e.phase.name:<6}  v = {e.velocity[0]:+.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
