"""Numbers behind docs/paper-notes.md: what in the paper's example does not hold.

Run: python benchmarks/paper_checks.py   (prints a table per check; seeded, about 1 min)
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import scipy.optimize

from gcs.model.markov import parse_entries
from gcs.model.plant import continuous_poles
from gcs.model.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]

PRINTED_RHO1 = [
    [0.3, 0.4, "?", 0.3],
    ["?", 0.8, 0.8, "?"],
    [0.5, 0.1, "?", 0.7],
    [0.9, "?", 0.5, "?"],
]
PRINTED_RHO2 = [
    [0.3, 0.4, "?", 0.3],
    ["?", 0.7, 0.4, "?"],
    [0.5, 0.6, "?", 0.7],
    [0.1, "?", 0.5, "?"],
]
PRINTED_F = {
    "F1": [-0.2169, -0.5682, 0.0217, 0.0284],
    "F2": [-0.9865, -2.5846, 0.0987, 0.1292],
    "F3": [0.7612, -1.9943, 0.0761, 0.0997],
    "F4": [-0.2473, -0.6479, 0.0247, 0.0324],
}


def spectral_radius(m: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def main() -> None:
    s = load_scenario(ROOT / "scenarios" / "paper.toml")
    a, b, c = s.plant.a, s.plant.b, s.plant.c
    ad, bd = s.plant.discrete()
    print("## Plant (eq. 33)")
    print("continuous poles:", ", ".join(f"{p.real:+.3f}" for p in continuous_poles(s.plant)))
    print(
        "discrete poles |z| at dt = 0.01 s:",
        ", ".join(f"{v:.4f}" for v in sorted(np.abs(np.linalg.eigvals(ad)), reverse=True)),
    )
    rho = spectral_radius(ad)
    print(f"critical arrival for any controller (1 - 1/rho^2): {1 - 1 / rho**2:.4f}")

    print("\n## Transition matrices as printed (eq. 34): known entries per row")
    for name, rows in (("rho_1 (S/C)", PRINTED_RHO1), ("rho_2 (C/A)", PRINTED_RHO2)):
        for i, row in enumerate(parse_entries(rows)):
            total = sum(v for v in row if v is not None)
            flag = "  > 1: no completion" if total > 1 + 1e-12 else ""
            print(f"{name} row {i + 1}: sum of known = {total:.1f}{flag}")

    print("\n## Static output feedback u = F y (F is 2x1): best spectral radius found")
    rng = np.random.default_rng(0)
    best = np.inf
    for _ in range(400):
        f0 = rng.normal(scale=rng.choice([0.1, 1.0, 10.0, 100.0]), size=2)
        res = scipy.optimize.minimize(
            lambda f: spectral_radius(ad + bd @ f.reshape(2, 1) @ c),
            f0,
            method="Nelder-Mead",
            options={"xatol": 1e-8, "fatol": 1e-10, "maxiter": 4000},
        )
        best = min(best, float(res.fun))
    grid = np.concatenate([-np.logspace(-3, 3, 61), [0.0], np.logspace(-3, 3, 61)])
    grid_best = min(
        spectral_radius(ad + bd @ np.array([[f1], [f2]]) @ c)
        for f1, f2 in itertools.product(grid, grid)
    )
    print(
        f"400 local searches: {best:.5f}; 123 x 123 log grid over |F| <= 1000: {grid_best:.5f}"
        f"  (open loop {rho:.5f}; stable needs < 1)"
    )
    cont_best = min(
        float(np.max(np.linalg.eigvals(a + b @ np.array([[f1], [f2]]) @ c).real))
        for f1, f2 in itertools.product(grid, grid)
    )
    print(f"continuous time, same grid: largest real part at best {cont_best:+.4f}")

    print("\n## Printed gains F1..F4 (4x1) read every way that fits the dimensions")
    for name, f in PRINTED_F.items():
        fv = np.array(f)
        rows = []
        for label, k in (
            ("u1 = F^T x", np.vstack([fv, np.zeros(4)])),
            ("u2 = F^T x", np.vstack([np.zeros(4), fv])),
            ("u1 = u2 = F^T x", np.vstack([fv, fv])),
            ("u = -[F^T x; F^T x]", -np.vstack([fv, fv])),
        ):
            rows.append(f"{label}: {spectral_radius(ad + bd @ k):.4f}")
        print(f"{name}: " + "; ".join(rows))

    print("\n## Sectors of the nonlinearities as printed")
    f_lo, f_hi = s.faults.sensor_nonlinearity.sector(None)
    g_lo, g_hi = s.faults.actuator_nonlinearity.sector(None)
    print(
        f"f(y) = 0.7 y cos y: f/y in [{f_lo}, {f_hi}] -> net sensor gain Omega + f/y in "
        f"[{0.6 + f_lo:.1f}, {0.6 + f_hi:.1f}] (contains 0)"
    )
    for i, th in enumerate(s.faults.at(0.0).theta):
        print(
            f"g(u) = 0.6 u cos u on input {i + 1}: net gain theta + g/u in "
            f"[{th + g_lo:.1f}, {th + g_hi:.1f}]"
        )
    for bound in (0.1, 0.3, 0.5):
        lo, hi = s.faults.sensor_nonlinearity.sector(bound)
        print(f"  for |y| <= {bound} rad: f/y in [{lo:.3f}, {hi:.3f}]")


if __name__ == "__main__":
    main()
