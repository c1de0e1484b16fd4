"""What an active controller knows of the faults and which schedule it flies: values for
logs, screens and alarms (frozen, plain numbers)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FaultBox:
    """A box of fault values: actuator effectiveness per input and camera-sensor
    effectiveness (the design's ``theta_min .. theta_max``, ``omega_min .. omega_max``)."""

    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    omega_min: float
    omega_max: float

    def contains(
        self, theta: tuple[tuple[float, float], ...], omega: tuple[float, float] | None
    ) -> bool:
        """Whether intervals ``(lo, hi)`` of each theta and of omega (None: not estimated,
        any value the box allows) lie inside the box."""
        inside = all(
            lo >= t_lo and hi <= t_hi
            for (lo, hi), t_lo, t_hi in zip(theta, self.theta_min, self.theta_max, strict=True)
        )
        if omega is not None:
            inside = inside and omega[0] >= self.omega_min and omega[1] <= self.omega_max
        return inside

    @property
    def volume(self) -> float:
        """Product of the widths (which box is narrower)."""
        v = self.omega_max - self.omega_min
        for lo, hi in zip(self.theta_min, self.theta_max, strict=True):
            v *= hi - lo
        return v

    def label(self) -> str:
        """``theta 0.5-1 x 0.7-1, omega 0.5-0.8`` (for screens and logs)."""
        thetas = " x ".join(
            f"{lo:g}-{hi:g}" for lo, hi in zip(self.theta_min, self.theta_max, strict=True)
        )
        return f"theta {thetas}, omega {self.omega_min:g}-{self.omega_max:g}"


@dataclass(frozen=True)
class FaultEstimate:
    """The fault estimator's belief at ``stamp`` (a vehicle sample), with one standard
    deviation per value."""

    stamp: int
    omega: float
    omega_std: float
    #: False with one sensor: omega is held at its prior and theta stands for the loop-gain
    #: products (the only thing one sensor can identify).
    omega_estimated: bool
    theta: tuple[float, ...]
    theta_std: tuple[float, ...]
    gyro_bias_rad_s: tuple[float, ...]
    gyro_bias_std_rad_s: tuple[float, ...]
    #: Every estimated value's standard deviation is small: the loop moved enough to tell.
    identified: bool
    changes: int  #: times the faults were found to have changed
    last_change: int | None  #: stamp of the last time
    unknown_commands: int  #: samples predicted without knowing the applied command


@dataclass(frozen=True)
class ScheduleInUse:
    """The gain schedule the controller flies: its index in the bank (0: the whole-box
    fallback), the fault box it is certified for, since when, and why."""

    index: int
    box: FaultBox
    since_sample: int
    reason: str
    switches: int  #: schedule changes so far


@dataclass(frozen=True)
class ActiveState:
    """What :class:`gcs.control.active.ActiveController` adds to the controller's state."""

    estimate: FaultEstimate | None
    schedule: ScheduleInUse
    #: The fault values the accommodation uses now (the estimate clamped to the box).
    theta_used: tuple[float, ...]
    omega_used: float
    #: The certified box of the whole bank (the fallback's): estimates outside it alarm.
    certified: FaultBox
    bank_size: int = 1  #: schedules in the bank
    #: The camera angle the planned move has now (:mod:`gcs.control.moves`).
    planned_rad: float | None = None
