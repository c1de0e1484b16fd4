"""How fast the camera can move on this plant: the least torque a rest-to-rest move of the
camera needs, by the move's length, against what the planner's unit moves ask for.

For each duration T, a linear program over the discrete model (the scenario's plant, dt)
finds the command sequence that takes the model from rest at 0 to rest at the equilibrium
of a camera angle of 1 rad in T, with the camera never below 0 nor above 1, minimising the
largest torque on either motor; then the same with the camera free to swing. Torques are
per radian of move (linear: multiply by the move's size). Beside them, the peak torques of
the planner's unit moves (``gcs.control.moves``), the plain law's step on the model
(settling time, 5 % band) and the feedforward budget of ``gcs.control.active``.

Usage: ``python benchmarks/move_frontier.py [SCENARIO] [--gains G.json]`` (default
scenarios/device.toml and its designed gains, cached as ``gcs demo`` caches them)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import machine, required_gains, table  # noqa: E402
from gcs.control.active import design_box, feedforward_budget  # noqa: E402
from gcs.control.moves import DURATIONS_S, move_family  # noqa: E402
from gcs.control.remote import steady_state  # noqa: E402
from gcs.model.plant import CAMERA_STATE_INDEX  # noqa: E402
from gcs.model.scenario import load_scenario  # noqa: E402


def least_torque(
    ad: np.ndarray, bd: np.ndarray, dt_s: float, duration_s: float, bounded: bool
) -> tuple[np.ndarray, float]:
    """The least peak torque per motor for a unit move of ``duration_s`` (the camera kept
    within [0, 1] when ``bounded``), and the lowest the camera goes."""
    n, m = bd.shape
    x_ss, u_ss = steady_state(ad, bd, 1.0)
    steps = round(duration_s / dt_s)
    total = steps + 20
    x = cp.Variable((n, total + 1))
    u = cp.Variable((m, total))
    rest_x = np.outer(x_ss, np.ones(total + 1 - steps))
    rest_u = np.outer(u_ss, np.ones(total - steps))
    constraints = [
        x[:, 0] == 0,
        x[:, 1:] == ad @ x[:, :-1] + bd @ u,
        x[:, steps:] == rest_x,
        u[:, steps:] == rest_u,
    ]
    if bounded:
        constraints += [x[CAMERA_STATE_INDEX] >= 0, x[CAMERA_STATE_INDEX] <= 1]
    problem = cp.Problem(cp.Minimize(cp.max(cp.abs(u))), constraints)
    problem.solve(solver=cp.CLARABEL)
    assert u.value is not None and x.value is not None
    peaks = np.max(np.abs(u.value), axis=1)
    return peaks, float(np.min(x.value[CAMERA_STATE_INDEX]))


def plain_settling(schedule, dt_s: float) -> float:
    """The plain law's age-0 loop on the model, a unit step from rest: 5 % settling (s)."""
    a, b = schedule.a, schedule.b
    n, m = b.shape
    k0 = schedule.gain_matrices()[0]
    x_ss, u_ss = steady_state(a, b, 1.0)
    x, u = np.zeros(n), np.zeros(m)
    camera = []
    for _ in range(round(6.0 / dt_s)):
        camera.append(x[CAMERA_STATE_INDEX])
        x_next = a @ x + b @ u
        u = u_ss + k0 @ np.concatenate([x_next - x_ss, u - u_ss, [0.0]])
        x = x_next
    outside = np.flatnonzero(np.abs(np.array(camera) - 1.0) > 0.05)
    return float((outside[-1] + 1) * dt_s)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "device.toml"))
    parser.add_argument("--gains", help="gain schedule (default: designed and cached)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    schedule, where = required_gains(scenario, args.scenario, args.gains)
    ad, bd, dt = schedule.a, schedule.b, schedule.dt_s
    family = {m.duration_s: m for m in move_family(ad, bd, dt)}
    rows = []
    for duration in (0.6, 0.8, 1.0, 1.2, 1.4, 2.0, 3.0):
        bounded, _ = least_torque(ad, bd, dt, duration, True)
        free, lowest = least_torque(ad, bd, dt, duration, False)
        unit = family.get(duration)
        rows.append(
            [
                f"{duration:.1f}",
                f"{bounded.max():.2f}",
                f"{free.max():.2f} (camera to {lowest:+.2f})",
                "" if unit is None else f"{unit.peak_input[0]:.2f} / {unit.peak_input[1]:.2f}",
            ]
        )
    print(f"# {scenario.name}: least torque for a rest-to-rest camera move, N m per rad")
    print(f"# gains: {where}; {machine()}")
    print(
        table(
            [
                "move (s)",
                "camera within [0, 1]",
                "camera free to swing",
                "planner's unit move, motor 1 / 2",
            ],
            rows,
        )
    )
    plant = scenario.plant
    gain, _ = schedule.model_gains(plant.discrete()[1], plant.c, plant.camera_output_index)
    budget = feedforward_budget(scenario, design_box(scenario), gain)
    settling = plain_settling(schedule, dt)
    print(f"\nplain law (age 0) on the model: a step settles (5 %) in {settling:.2f} s")
    print("feedforward budget: " + ", ".join(f"{b:.3f}" for b in budget) + " N m")
    print(f"planner's durations: {', '.join(str(d) for d in DURATIONS_S)} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
