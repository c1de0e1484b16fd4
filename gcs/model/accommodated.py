"""The net loop gains the linear loop sees once the faults are accommodated.

Accommodation (:mod:`gcs.control.active`) inverts the known nonlinearities at estimates
``theta_hat``, ``omega_hat`` held inside a fault box ``B``: the motor gives
``theta u + g(u)`` where ``theta_hat u + g(u) = c_a u_c`` was asked for, and the controller
reads ``c_s v_hat`` where ``omega_hat v_hat + f(v_hat) = omega v + f(v)``. With ``k = g(u)/u``
in the actuator's sector and ``k_f = f(v)/v`` in the sensor's (over the design's amplitude
bounds), the net gains relative to the plant's ``Bd`` and ``C`` are

    actuator i:  c_a,i (theta_i + k) / (theta_hat_i + k)
                 in c_a,i [(t_lo + k_lo) / (t_hi + k_lo), (t_hi + k_lo) / (t_lo + k_lo)]
    camera:      c_s (omega + k_f(v)) / (omega_hat + k_f(v_hat))
                 in c_s [(w_lo + kf_lo) / (w_hi + kf_hi), (w_hi + kf_hi) / (w_lo + kf_lo)]

for every truth and estimate in ``B`` (the actuator's ``k`` is the same on both sides: the
motor and the inversion see the same command). Both intervals are symmetric in logarithm
about ``c_a`` and ``c_s``, so the box's geometric centre is the model's gain: a schedule
designed for it models the accommodated plant at its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.model.faultbox import NetGainBox
from gcs.model.faults import Nonlinearity


@dataclass(frozen=True)
class Bounds:
    """Amplitudes within which the sectors of the nonlinearities are taken (None: any)."""

    input_bound: float | None
    output_bound_rad: float | None


def accommodated_box(
    theta_min: tuple[float, ...],
    theta_max: tuple[float, ...],
    omega_min: float,
    omega_max: float,
    g: Nonlinearity,
    f: Nonlinearity,
    bounds: Bounds,
    torque_gain: tuple[float, ...],
    sensor_gain: float,
) -> NetGainBox:
    """The net gain box of the module docstring, as a :class:`NetGainBox` whose sectors are
    already in its gains (``g_sector = f_sector = (0, 0)``)."""
    k_lo = g.sector(bounds.input_bound)[0] if g.active else 0.0
    kf_lo, kf_hi = f.sector(bounds.output_bound_rad) if f.active else (0.0, 0.0)
    act_lo, act_hi = [], []
    for lo, hi, c in zip(theta_min, theta_max, torque_gain, strict=True):
        ratio = (lo + k_lo) / (hi + k_lo)
        act_lo.append(c * ratio)
        act_hi.append(c / ratio)
    ratio_s = (omega_min + kf_lo) / (omega_max + kf_hi)
    return NetGainBox(
        fault_scale=1.0,
        sector_scale=1.0,
        theta_min=tuple(act_lo),
        theta_max=tuple(act_hi),
        omega_min=sensor_gain * ratio_s,
        omega_max=sensor_gain / ratio_s,
        g_sector=(0.0, 0.0),
        f_sector=(0.0, 0.0),
    )


def within(inner: NetGainBox, outer: NetGainBox, tol: float = 1e-12) -> bool:
    """Whether every net gain of ``inner`` is one of ``outer``'s."""
    return (
        all(
            o_lo - tol <= i_lo and i_hi <= o_hi + tol
            for i_lo, i_hi, o_lo, o_hi in zip(
                inner.actuator_min,
                inner.actuator_max,
                outer.actuator_min,
                outer.actuator_max,
                strict=True,
            )
        )
        and outer.sensor_min - tol <= inner.sensor_min
        and inner.sensor_max <= outer.sensor_max + tol
    )
