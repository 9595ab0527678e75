"""The simulated plant against physics: energy, and an independent closed-form integration (scipy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from comanip.data import penducobot_urdf
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.model import PlanarArm
from comanip.sim import LinearPlant, NonlinearPlant

# the paper's penducobot (§4.2, §4.5), written here independently of the library
m, mu, l, L, h, g0, f_O, f_A = 10.0, 2.0, 4.0, 5.0, 0.5, 9.81, 0.8, 0.8  # noqa: E741
J_th, J_at, J_a = m * L**2 / 3 + mu * l**2, mu * l * h, mu * h**2
gam_th, gam_a = m * L / 2 + mu * l, mu * h


def paper_rhs(x, tau, f_perp, damping=True):
    """(θ, φ, θ̇, φ̇)' under motor torque tau and a force f_perp across the arm at P (C_h = L f)."""
    th, phi, dth, dphi = x
    al, dal = th + phi + 1.5 * np.pi, dth + dphi
    xi, eta = np.cos(th - al), np.sin(th - al)
    M = np.array([[J_th, J_at * xi], [J_at * xi, J_a]])
    rhs = np.array([
        tau + L * f_perp - J_at * dal**2 * eta - gam_th * g0 * np.cos(th),
        J_at * dth**2 * eta - gam_a * g0 * np.cos(al),
    ])
    if damping:
        rhs += np.array([-f_O * dth + f_A * dphi, -f_A * dphi])  # W_f of the paper
    dd_th, dd_al = np.linalg.solve(M, rhs)
    return np.array([dth, dphi, dd_th, dd_al - dd_th])


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def frictionless():
    xml = penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"')
    return PlanarArm.from_xml(xml)


def test_plant_matches_independent_closed_form_integration(arm):
    """Same torque and force signals (held over each period): joints within 1e-6 rad over 5 s."""
    dt, T = 0.005, 5.0
    plant = NonlinearPlant(arm, dt, substeps=5, saturate=False)
    x = np.array([-np.pi / 4, np.pi / 4 + 0.2, 0.05, -0.3])
    plant.reset(x[:2], x[2:])
    worst = 0.0
    for k in range(round(T / dt)):
        t = k * dt
        tau = 228.9 + 30.0 * np.sin(1.3 * t)
        f = 8.0 * np.sin(2 * np.pi * t / 4.0)
        th = plant.q[0]
        plant.step(np.array([tau]), f * np.array([-np.sin(th), np.cos(th)]))
        sol = solve_ivp(lambda _t, y, tau=tau, f=f: paper_rhs(y, tau, f), (t, t + dt), x, method="DOP853",
                        rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        worst = max(worst, float(np.max(np.abs(plant.q - x[:2]))))
    assert worst < 1e-6, worst
    assert abs(plant.t - T) < 1e-9


def test_frictionless_plant_conserves_energy(frictionless):
    plant = NonlinearPlant(frictionless, 1e-3, saturate=False)
    plant.reset(np.array([0.3, -1.0]), np.array([0.0, 1.0]))
    e0 = plant.energy()
    energies, kinetic = [e0], [frictionless.kinetic_energy(plant.q, plant.v)]
    zero = np.zeros(1)
    for _ in range(10_000):  # 10 s
        plant.step(zero)
        energies.append(plant.energy())
        kinetic.append(frictionless.kinetic_energy(plant.q, plant.v))
    scale = max(kinetic)  # energy relative to the motion's own scale (the potential's zero is arbitrary)
    assert scale > 100.0  # the arm really fell and swung
    assert np.max(np.abs(np.array(energies) - e0)) / scale < 1e-6


def test_damped_plant_never_gains_energy(arm):
    plant = NonlinearPlant(arm, 1e-3, saturate=False)
    plant.reset(np.array([0.3, -1.0]), np.array([0.5, 1.0]))
    e_prev = plant.energy()
    zero = np.zeros(1)
    lost = 0.0
    for _ in range(5_000):
        plant.step(zero)
        e = plant.energy()
        assert e <= e_prev + 1e-9
        lost += e_prev - e
        e_prev = e
    assert lost > 1.0


def test_saturation_clips_to_the_effort_limit(arm):
    plant = NonlinearPlant(arm, 1e-3)
    plant.reset(np.array([0.0, 0.0]))
    plant.step(np.array([5000.0]))
    assert plant.saturated and plant.applied_torque[0] == arm.effort_limit[0]
    plant.step(np.array([300.0]))
    assert not plant.saturated


def test_divergence_stops_with_a_clear_error(frictionless):
    plant = NonlinearPlant(frictionless, 1e-3, saturate=False)
    plant.reset(np.array([0.0, 0.0]))
    with pytest.raises(DivergenceError, match=r"joint '(theta|phi)' (turns at|moved).*(unstable|running away)") as info:
        for _ in range(20_000):
            plant.step(np.array([1e5]))
    assert info.value.time > 0 and len(info.value.state) == 4


def test_linear_plant_matches_nonlinear_for_small_motion(arm):
    """The exact ZOH discretisation of the Jacobian linearisation (finite differences here) agrees with
    the nonlinear plant near the equilibrium."""
    dt = 1e-3
    eq = arm.hanging_equilibrium(-np.pi / 4)
    n = arm.n

    def f(x, u, F):
        return np.concatenate([x[n:], arm.forward_dynamics(x[:n], x[n:], u, F)])

    x0, u0, F0 = np.concatenate([eq.q, np.zeros(n)]), eq.active_torque.copy(), np.zeros(2)
    eps = 1e-6
    A = np.column_stack([(f(x0 + e, u0, F0) - f(x0 - e, u0, F0)) / (2 * eps) for e in np.eye(2 * n) * eps])
    B = np.column_stack([(f(x0, u0 + e, F0) - f(x0, u0 - e, F0)) / (2 * eps) for e in np.eye(1) * eps])
    BF = np.column_stack([(f(x0, u0, F0 + e) - f(x0, u0, F0 - e)) / (2 * eps) for e in np.eye(2) * eps])
    lin = LinearPlant(A, B, BF, eq.q, u0, dt)
    non = NonlinearPlant(arm, dt)
    q_start = eq.q + np.array([0.0, 1e-3])
    lin.reset(q_start)
    non.reset(q_start)
    for k in range(2000):
        u = u0 + 0.5 * np.sin(0.01 * k)
        lin.step(u, np.zeros(2))
        non.step(u, np.zeros(2))
    assert np.max(np.abs(lin.q - non.q)) < 2e-5
    assert np.max(np.abs(non.q - eq.q)) > 1e-4  # it did move


def test_bad_plant_parameters(arm):
    with pytest.raises(InvalidParameter, match="dt"):
        NonlinearPlant(arm, 0.0)
    with pytest.raises(InvalidParameter, match="substeps"):
        NonlinearPlant(arm, 1e-3, substeps=0)
    plant = NonlinearPlant(arm, 1e-3)
    with pytest.raises(InvalidParameter, match="2 finite joint angles"):
        plant.reset(np.array([0.0, np.nan]))
