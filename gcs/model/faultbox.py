"""The set of net loop gains a design is asked to hold for, and how it is scaled down.

The plant sees ``theta u + g(u)`` and the controller ``omega y + f(y)`` (camera channel).
Inside the amplitude bounds of the scenario's design section the nonlinearities are
sector-bounded, ``g(u)/u`` in ``[g_lo, g_hi]``, so the linear loop sees net gains

    actuator i:  theta_i + kappa_g,   theta_i in [theta_min_i, theta_max_i], kappa_g in [g_lo, g_hi]
    camera:      omega + kappa_f,     omega in [omega_min, omega_max],       kappa_f in [f_lo, f_hi]

Sectors are widened to contain 0 so that the plant without nonlinearity is inside. When
the whole set cannot be certified, the sectors are scaled toward 0 first (``sector_scale``),
then the fault box toward the healthy end (``fault_scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.model.scenario import Scenario


@dataclass(frozen=True)
class NetGainBox:
    fault_scale: float
    sector_scale: float
    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    omega_min: float
    omega_max: float
    g_sector: tuple[float, float]
    f_sector: tuple[float, float]

    @property
    def actuator_min(self) -> tuple[float, ...]:
        return tuple(t + self.g_sector[0] for t in self.theta_min)

    @property
    def actuator_max(self) -> tuple[float, ...]:
        return tuple(t + self.g_sector[1] for t in self.theta_max)

    @property
    def sensor_min(self) -> float:
        return self.omega_min + self.f_sector[0]

    @property
    def sensor_max(self) -> float:
        return self.omega_max + self.f_sector[1]

    @property
    def actuator_center(self) -> tuple[float, ...]:
        """Geometric centre per input: equal gain margins up and down, as ratios."""
        return tuple(
            math.sqrt(a * b) for a, b in zip(self.actuator_min, self.actuator_max, strict=True)
        )

    @property
    def sensor_center(self) -> float:
        return math.sqrt(self.sensor_min * self.sensor_max)


def requested_box(
    scenario: Scenario, fault_scale: float = 1.0, sector_scale: float = 1.0
) -> NetGainBox:
    """The net gain box of the scenario's design section, scaled (module docstring)."""
    d = scenario.design
    g_lo, g_hi = scenario.faults.actuator_nonlinearity.sector(d.input_bound)
    f_lo, f_hi = scenario.faults.sensor_nonlinearity.sector(d.output_bound_rad)
    g = (sector_scale * min(0.0, g_lo), sector_scale * max(0.0, g_hi))
    f = (sector_scale * min(0.0, f_lo), sector_scale * max(0.0, f_hi))
    theta_min = tuple(
        hi - fault_scale * (hi - lo) for lo, hi in zip(d.theta_min, d.theta_max, strict=True)
    )
    omega_min = d.omega_max - fault_scale * (d.omega_max - d.omega_min)
    return NetGainBox(
        fault_scale, sector_scale, theta_min, d.theta_max, omega_min, d.omega_max, g, f
    )


def camera_bound_rad(scenario: Scenario) -> float | None:
    """The camera-angle amplitude the design's sensor sector holds for (the scenario's
    ``design.output_bound_rad`` when the sector holds everywhere; None: no bound)."""
    box = requested_box(scenario)
    amplitude = scenario.faults.sensor_nonlinearity.sector_amplitude(*box.f_sector)
    if amplitude is None or not math.isfinite(amplitude):
        return scenario.design.output_bound_rad
    return amplitude
