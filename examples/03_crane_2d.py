"""The two-joint planar crane (urdf/crane_2dof.urdf) in the plane: the handle goes where the force points.

    python examples/03_crane_2d.py [OUT.png] [--rate W] [--duration S]

Two runs of comanip's default scenario for that URDF (``comanip.scenario.defaults.default_scenario``: hanging
equilibrium, gain schedule over the joint limits, LQR weights scaled to the crane's inertia, thresholds and
speeds of the scenario defaults), each with a different operator:

* **rotating force** — a 12 N push from t = 0.5 s to 9 s whose direction turns at ``--rate`` rad/s
  (default 0.5): the handle should draw an arc of radius V0 / rate with its velocity along the force;
* **virtual operator** — a person who pushes the handle towards a goal, watching it with a 0.2 s delay,
  and lets go near it.

Writes OUT.png (default docs/img/crane_2d.png): left, the plane with the crane at the start and at the end,
the handle's path and the force (arrows) along it for both runs; right, the angle between the handle's
velocity and the force while moving (collinearity; cruise in bold) and the load's sway. Prints each run's
metrics.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from comanip.scenario.defaults import default_scenario
from comanip.sim.metrics import CRUISE, MOTION
from comanip.sim.simulate import SimulationResult, simulate


def run_rotating(rate: float, duration: float) -> SimulationResult:
    sc = default_scenario("crane_2dof", duration=duration).with_values({
        "operator.kind": "step", "operator.level": 12.0, "operator.t_on": 0.5, "operator.t_off": 9.0,
        "operator.direction": "rotating", "operator.direction_angle": math.pi / 2, "operator.direction_rate": rate,
    })
    return simulate(sc, progress=False)


def run_goal(duration: float) -> SimulationResult:
    return simulate(default_scenario("crane_2dof", operator="goal", duration=duration), progress=False)


def crane_points(res: SimulationResult, k: int) -> np.ndarray:
    """In-plane points base → boom tip → hook → load at row ``k`` (from Pinocchio's joint placements)."""
    import pinocchio as pin

    arm = res.arm
    model, data = arm.model, arm.model.createData()
    q = res.recording.q[k]
    pin.forwardKinematics(model, data, q)
    pts = [arm.plane.to_plane(data.oMi[j].translation) for j in range(1, model.njoints)]
    load = next(f for f in model.frames if f.name == "load")
    pin.updateFramePlacements(model, data)
    pts.append(arm.plane.to_plane(data.oMf[model.getFrameId(load.name)].translation))
    return np.array(pts)


def angles_deg(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    cross = v[:, 0] * f[:, 1] - v[:, 1] * f[:, 0]
    return np.degrees(np.abs(np.arctan2(cross, np.einsum("ij,ij->i", v, f))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="docs/img/crane_2d.png")
    ap.add_argument("--rate", type=float, default=0.5, help="turning rate of the force [rad/s] (default 0.5)")
    ap.add_argument("--duration", type=float, default=12.0, help="simulated time of each run [s] (default 12)")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = {"rotating force": run_rotating(args.rate, args.duration), "virtual operator": run_goal(args.duration)}

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.2, 1]})
    colours = {"rotating force": "tab:blue", "virtual operator": "tab:green"}
    first = next(iter(runs.values()))
    for k, style in ((0, dict(color="0.55", lw=3)),):
        p = crane_points(first, k)
        ax.plot(p[:3, 0], p[:3, 1], "-o", ms=4, **style, label="crane at t = 0")
        ax.plot(p[2:, 0], p[2:, 1], "-", color="0.4", lw=1)
        ax.plot(*p[-1], "s", color="tab:orange", ms=9)
    for name, res in runs.items():
        rec = res.recording
        c = colours[name]
        p = crane_points(res, rec.count - 1)
        ax.plot(p[:3, 0], p[:3, 1], "-o", ms=3, color=c, lw=1.5, alpha=0.5)
        ax.plot(p[2:, 0], p[2:, 1], "-", color=c, lw=1, alpha=0.5)
        ax.plot(*p[-1], "s", color="tab:orange", ms=7, alpha=0.6)
        ax.plot(rec.handle_pos[:, 0], rec.handle_pos[:, 1], "-", color=c, lw=2, label=f"handle path: {name}")
        idx = np.arange(0, rec.count, 500)
        idx = idx[np.hypot(rec.force[idx, 0], rec.force[idx, 1]) > 0]
        ax.quiver(rec.handle_pos[idx, 0], rec.handle_pos[idx, 1], rec.force[idx, 0], rec.force[idx, 1],
                  color=c, angles="xy", scale_units="xy", scale=80, width=0.004, alpha=0.8)
        if name == "virtual operator":
            arm = res.arm
            goal = arm.handle_position(arm.configuration(res.scenario.operator.goal_active, 0.0))
            ax.plot(*goal, "*", color=c, ms=14, label="operator's goal")
        moving = (rec.state == MOTION) & (np.hypot(rec.handle_vel[:, 0], rec.handle_vel[:, 1]) > 0.002)
        ang = np.where(moving, angles_deg(rec.handle_vel, rec.force), np.nan)
        cruise = np.where(rec.phase == CRUISE, ang, np.nan)
        ax2.plot(rec.t, ang, color=c, lw=0.8, alpha=0.6)
        ax2.plot(rec.t, cruise, color=c, lw=2.2, label=f"{name}: collinearity (bold: cruise)")
        m = res.metrics
        print(f"{name}: {res.status}, collinearity in cruise mean {m.collinearity_cruise_mean_deg:.3f}° max "
              f"{m.collinearity_cruise_max_deg:.3f}°, while moving max {m.collinearity_moving_max_deg:.3f}°; "
              f"sway max {m.sway_max_deg:.2f}°, residual {m.sway_residual_deg:.2f}°; tracking RMS "
              + ", ".join(f"{x:.2e}" for x in m.tracking_rms_rad) + " rad; "
              f"real-time factor {res.real_time_factor:.1f}")
    ax.set_aspect("equal")
    ax.set_xlabel("e1 [m]")
    ax.set_ylabel("e2 [m] (up)")
    ax.set_title("crane_2dof: handle path and force (arrows, every 0.5 s)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax2.axhline(5.0, color="tab:red", ls="--", lw=1, label="acceptance: 5° in cruise")
    sway = ax2.twinx()
    for name, res in runs.items():
        from comanip.sim.metrics import hanging_angles

        rec = res.recording
        s = np.degrees(rec.q[:, res.arm.passive_index] - hanging_angles(res.arm, rec.q, stride=20))
        sway.plot(rec.t, s, color=colours[name], ls=":", lw=1)
    sway.set_ylabel("load sway from hanging [deg] (dotted)")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("angle between handle velocity and force [deg]")
    ax2.set_ylim(0, 8)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper right", fontsize=8)
    ax2.set_title("transparency: velocity collinear with the force")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
