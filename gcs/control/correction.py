"""The static maps of accommodation: a faulted reading turned back into the angle, and a
wanted torque turned into the command that produces it on faulted motors.

The sensor reports ``y = h(v) = omega v + f(v)`` for the true camera angle ``v``, the motor
produces ``tau = theta u + g(u)`` for the command ``u`` (:mod:`gcs.model.faults`). With
estimates of ``omega`` and ``theta`` and the known nonlinearities, both are inverted
sample by sample:

    v_hat = h_hat^{-1}(y),        u = (theta_hat u + g)^{-1}(tau_wanted).

``n(v) = a v cos v`` makes both maps increasing only up to the first ``v`` where
``c + n'(v) = 0`` (``c`` the effectiveness): beyond it a larger reading or torque has no
preimage. :func:`invert` stops there (the largest torque the faulted motor can give is
asked for; a reading beyond the sensor's range reads as the end of its range).
"""

from __future__ import annotations

import math

from gcs.model.faults import Nonlinearity

#: Newton steps of :func:`invert` (quadratic convergence: 1e-12 from a secant start in 4-6).
NEWTON_STEPS = 8


def forward(value: float, gain: float, n: Nonlinearity) -> float:
    """``gain * value + n(value)``: the faulted map of :mod:`gcs.model.faults`."""
    if not n.active:
        return gain * value
    return gain * value + n.gain * value * math.cos(value)


def _slope(value: float, gain: float, n: Nonlinearity) -> float:
    if not n.active:
        return gain
    return gain + n.gain * (math.cos(value) - value * math.sin(value))


#: Where ``cos v - v sin v`` is least on ``[0, pi]`` (``2 sin v + v cos v = 0``).
_TURN = 2.288929728


def monotone_limit(gain: float, n: Nonlinearity) -> float:
    """The first ``v > 0`` where the map stops increasing (inf: not before ``pi``).

    The slope is ``gain + a (cos v - v sin v)``. For ``a > 0`` it falls from ``gain + a`` at 0
    to its least at :data:`_TURN` and rises after, so the branch ends at its zero in
    ``[0, _TURN]`` when there is one (bisection); for ``a < 0`` it only rises there.
    """
    if not n.active:
        return math.inf
    if gain + n.gain <= 0.0:
        return 0.0
    if n.gain < 0.0 or _slope(_TURN, gain, n) > 0.0:
        return math.inf
    lo, hi = 0.0, _TURN
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if _slope(mid, gain, n) > 0.0:
            lo = mid
        else:
            hi = mid
    return lo


def invert(target: float, gain: float, n: Nonlinearity, limit: float | None = None) -> float:
    """``v`` with ``gain * v + n(v) = target`` on the increasing branch through 0.

    ``limit`` caps ``|v|`` (the actuator's full scale); past the branch's end, or the cap,
    the end is returned.
    """
    if not n.active:
        v = target / gain
        return v if limit is None else max(-limit, min(limit, v))
    sign = 1.0 if target >= 0.0 else -1.0
    t = abs(target)
    # below this the slope is positive (cos v - v sin v >= 1 - 1.5 v^2): no need to find
    # where the branch ends, which takes a bisection
    safe = math.sqrt((gain + n.gain) / (1.5 * n.gain)) if n.gain > 0.0 else math.inf
    if limit is not None:
        safe = min(safe, limit)
    end = safe
    if t > forward(safe, gain, n):
        end = monotone_limit(gain, n)
        if limit is not None:
            end = min(end, limit)
        if math.isfinite(end) and t >= forward(end, gain, n):
            return sign * end
    v = t / (gain + n.gain)  # the secant at 0: Newton from it stays on the branch
    for _ in range(NEWTON_STEPS):
        slope = _slope(v, gain, n)
        if slope <= 0.0:
            break
        step = (forward(v, gain, n) - t) / slope
        v -= step
        if v < 0.0:
            v = 0.0
        if math.isfinite(end) and v > end:
            v = end
        if abs(step) < 1e-13:
            break
    return sign * v
