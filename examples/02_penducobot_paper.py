"""Reproduce the paper's Figures 8 and 9: θ and φ tracking on the linearised and the nonlinear penducobot,
for the weights (Q1, R1) and (Q2, R2), under the sine force of Figure 7.

    python examples/02_penducobot_paper.py [--outdir docs/img] [--duration 20]

Writes fig8_tracking_Q1R1.png and fig9_tracking_Q2R2.png: for each plant (left: linearised, right:
nonlinear), θ_d and θ on top, φ_d and φ below. The runs use examples/penducobot_paper.toml with the
uncertainties of the paper's §3.4 b that make the weighting matter: the plant's load is 50 % heavier than
the controller's model (3 kg for 2 kg) and the load starts 5° away from its reference. Without them the
feedforward alone tracks the nonlinear plant to 1e-7 rad and both weightings look the same.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sim.simulate import simulate

WEIGHTS = {
    "Q1R1": ([1.0, 1e-11, 1e-8, 1e-1], [1e-9]),
    "Q2R2": ([1e4, 1e-6, 1e-3, 1e-3], [1e-9]),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--outdir", default="docs/img")
    ap.add_argument("--duration", type=float, default=None)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = load_scenario(paper_scenario_path())
    outdir = Path(args.outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    for fig_no, (label, (Q, R)) in zip((8, 9), WEIGHTS.items()):
        fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
        for col, model in enumerate(("linear", "nonlinear")):
            sc = base.with_values({
                "controller.Q": Q, "controller.R": R, "plant.model": model,
                "plant.mass_scale": {"load": 1.5}, "plant.initial_error": [0.0, "5deg"],
            })
            res = simulate(sc, duration=args.duration, progress=False)
            rec = res.recording
            for row, (j, name) in enumerate(((0, "θ"), (1, "φ"))):
                ax = axes[row, col]
                ax.plot(rec.t, np.degrees(rec.q_ref[:, j]), "r--", lw=1.5, label=f"{name}_d")
                ax.plot(rec.t, np.degrees(rec.q[:, j]), "b-", lw=1.0, label=name)
                ax.set_ylabel(f"{name} [deg]")
                ax.grid(alpha=0.3)
                ax.legend(loc="best", fontsize=8)
            axes[0, col].set_title(f"{model} plant — ({label[:2]}, {label[2:]})")
            axes[1, col].set_xlabel("t [s]")
            m = res.metrics
            print(f"Figure {fig_no} {label} {model:9s}: tracking RMS θ {m.tracking_rms_rad[0]:.2e} rad, "
                  f"φ {m.tracking_rms_rad[1]:.2e} rad; status {res.status}")
        fig.suptitle(f"Figure {fig_no}: trajectory tracking, linearised (left) and nonlinear (right) plant")
        fig.tight_layout()
        path = outdir / f"fig{fig_no}_tracking_{label}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
