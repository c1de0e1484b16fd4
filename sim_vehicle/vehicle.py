"""The simulated gimbal as a MAVLink device, sans-IO.

:class:`VehicleCore` owns the true plant (:class:`gcs.model.physics.GimbalPhysics`), the command
selector (:class:`gcs.model.actuator.AgeSelector`) and the onboard pointing loop. It never reads a
clock or a socket: the shell calls :meth:`VehicleCore.tick` once per sample, in order, and
:meth:`VehicleCore.on_message` for every message received, passing the vehicle time.

At sample ``k`` the vehicle (1) measures ``y(k)``, (2) chooses the command for ``k``, (3)
emits GIMBAL_DEVICE_ATTITUDE_STATUS (``time_boot_ms = k dt``) and the echo
ACTUATOR_CONTROL_TARGET, (4) advances the physics one sample (exact zero-order hold).

Failsafe: when no usable command came within the command timeout the actuator is in its
safe state (apply mode ``safe``, COMMS_ERROR set). ``failsafe="zero"`` applies zero torque
(the gimbal is open-loop unstable: it falls within a second or two; the core's default,
as the virtual-clock loop models it); ``failsafe="hold"`` (``sim-vehicle``'s default, as a
device would)
brings the camera angle (angle 2) back to where it was at the last sample a command was
used, levels angle 1, and holds that with the device's own encoder loop
(:class:`sim_vehicle.onboard.OnboardLoop`) until a command is usable again. (The held last
command lets the unstable plant drift for the whole timeout; holding angle 1 anywhere but
level costs a torque beyond what the remote design expects.)

Clock faults for tests: ``clock_jumps`` shift the vehicle's clock (``time_boot_ms``, the
echo's ``time_usec``, TIMESYNC, command ages) by whole samples at given true times, as a
device whose clock is reset or stepped would; the physics keeps its own time. Commands
held from before a jump are forgotten (their stamps belong to the old clock).

A vehicle already running when a simulation starts begins at ``start_sample`` (its clock
and its physics' time both read that sample at the first :meth:`VehicleCore.tick`);
``receipts=False`` makes a device that does not report its command receipts (``CMD_RX``),
as a gimbal speaking only the standard messages would: the ground station then infers the
C/A loss from the echoes alone.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink2

from gcs.model.actuator import AgeSelector, ApplyMode
from gcs.model.physics import GimbalPhysics
from gcs.model.scenario import Scenario
from gcs.model.sensors import SensorErrorModel
from gcs.wire import protocol
from sim_vehicle.onboard import OnboardLoop, Setpoint

#: A command stamped further ahead than this is refused: it would block newer ones.
MAX_FUTURE_S = 1.0
#: What the actuator does in its safe state (see the module docstring).
FAILSAFES = ("zero", "hold")

VENDOR_NAME = b"gimbal-ftc"
MODEL_NAME = b"sim-gimbal"


@dataclass
class VehicleCounters:
    """Everything the vehicle received and did not use is counted here."""

    commands: int = 0
    commands_stale: int = 0  # not newer than the packet held
    commands_invalid: int = 0  # other group, no usable pair
    commands_future: int = 0  # stamped too far ahead
    timesync_answered: int = 0
    command_long: int = 0
    command_unsupported: int = 0
    set_attitude: int = 0
    heartbeats_received: int = 0
    ignored: int = 0  # valid messages we have no use for
    fresh: int = 0
    hold: int = 0
    safe: int = 0
    onboard: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class ClockJump:
    """At true time ``at_s`` the vehicle's clock steps by ``jump_samples`` samples."""

    at_s: float
    jump_samples: int


@dataclass(frozen=True)
class TruthSample:
    """Ground truth of one sample (what the log records)."""

    sample: int  # true sample index (the physics' time)
    time_s: float
    x: tuple[float, ...]  # true state before the step
    y: tuple[float, ...]  # what the sensors reported
    mode: ApplyMode
    stamp: int | None
    age: int | None
    u: tuple[float, ...]  # command applied (plant units)
    torque: tuple[float, ...]  # what the plant received (saturation, Theta u + g(u))
    theta: tuple[float, ...]
    omega: tuple[float, ...]
    failure_flags: int
    clock_sample: int = -1  # the sample on the vehicle's clock (as sent); -1: same as sample


@dataclass(frozen=True)
class TickOutput:
    messages: list[Any]
    truth: TruthSample
    faults_changed: bool
    clock_jump: int = 0  # samples the clock stepped by just before this sample


@dataclass
class VehicleCore:
    """The gimbal device: physics, command by age, safe state, onboard loop, MAVLink replies."""

    scenario: Scenario
    x0: NDArray[np.float64] | None = None
    counters: VehicleCounters = field(default_factory=VehicleCounters)
    failsafe: str = "zero"
    clock_jumps: tuple[ClockJump, ...] = ()
    start_sample: int = 0
    receipts: bool = True
    #: Seed of the sensors' noise and bias drift (``[sensor_errors]`` of the scenario).
    seed: int = 0

    def __post_init__(self) -> None:
        if self.failsafe not in FAILSAFES:
            raise ValueError(f"failsafe must be one of {FAILSAFES}, got {self.failsafe!r}")
        sc = self.scenario
        self.dt_s = sc.dt_s
        self.full_scale = tuple(sc.vehicle.input_full_scale)
        limit = np.asarray(self.full_scale, dtype=float)
        errors = sc.errors
        self.physics = GimbalPhysics(
            sc.plant,
            sc.faults,
            input_limit=limit,
            x0=self.x0,
            sensor_errors=SensorErrorModel(errors, sc.dt_s, self.seed) if errors.active else None,
        )
        self.physics.sample = self.start_sample
        self.timeout_samples = max(1, round(sc.vehicle.command_timeout_s / self.dt_s))
        self.selector = AgeSelector(sc.plant.n_inputs, protocol.N_AGES, self.timeout_samples)
        self.onboard = OnboardLoop(sc.plant, limit)
        self.heartbeat_every = max(1, round(1.0 / self.dt_s))
        self._last_faults: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self._recent_use: deque[int | None] = deque(maxlen=protocol.ECHO_HISTORY)
        self._hold_loop = OnboardLoop(sc.plant, limit)  # the "hold" failsafe's loop
        self._holding = False
        #: Camera angle at the last sample a command was used (None: none used yet).
        self._last_used_pitch: float | None = None
        self._pending_jumps = sorted(self.clock_jumps, key=lambda j: j.at_s)
        #: Vehicle clock minus true time, in samples (changed by clock jumps).
        self.clock_shift = 0
        #: Distinct command stamps received in time to be used, since boot, among those
        #: whose time to arrive has passed (``CMD_RX``; see :mod:`gcs.station.receipts`).
        self.commands_received = 0
        self._rx_stamps: set[int] = set()
        self._unsettled: set[int] = set()

    @property
    def next_sample(self) -> int:
        """The sample the next :meth:`tick` must be given (true time)."""
        return self.physics.sample

    @property
    def clock_sample(self) -> int:
        """The current sample on the vehicle's clock (what its messages are stamped with)."""
        return self.physics.sample + self.clock_shift

    def _apply_clock_jumps(self, sample: int) -> int:
        jumped = 0
        while self._pending_jumps and self._pending_jumps[0].at_s <= sample * self.dt_s + 1e-9:
            jumped += self._pending_jumps.pop(0).jump_samples
        if jumped:
            self.clock_shift += jumped
            # packets held are stamped in the old clock: their ages no longer mean anything
            self.selector = AgeSelector(
                self.scenario.plant.n_inputs, protocol.N_AGES, self.timeout_samples
            )
            self._recent_use.clear()
            self._rx_stamps.clear()
            self._unsettled.clear()
        return jumped

    # ------------------------------------------------------------------ per sample
    def tick(self, sample: int) -> TickOutput:
        """Run sample ``sample`` (must be :attr:`next_sample`); returns what to send."""
        if sample != self.physics.sample:
            raise ValueError(f"tick({sample}) out of order; expected {self.physics.sample}")
        jumped = self._apply_clock_jumps(sample)
        clock = sample + self.clock_shift
        now_s = sample * self.dt_s
        x = self.physics.x.copy()
        y = self.physics.measure()
        applied = self.selector.apply(clock)
        mode = applied.mode
        age = applied.age
        u = applied.u
        if applied.mode is ApplyMode.SAFE and self.onboard.engaged:
            mode = ApplyMode.ONBOARD
            age = None
            u = self.onboard.command(x)
        elif applied.mode is ApplyMode.SAFE:
            age = None
            if self.failsafe == "hold":
                u = self._hold(x)
        if applied.mode is not ApplyMode.SAFE:
            self._holding = False
        if applied.mode is ApplyMode.FRESH and np.isfinite(x[2]):
            self._last_used_pitch = float(x[2])
        setattr(self.counters, mode.value, getattr(self.counters, mode.value) + 1)
        faults = self.scenario.faults.at(now_s)
        flags = protocol.failure_flags_for(faults.theta, faults.omega, mode is ApplyMode.SAFE)
        torque = self.physics.torque(u)
        messages: list[Any] = []
        if sample % self.heartbeat_every == 0:
            messages.append(protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL))
        messages.append(protocol.build_status(clock, self.dt_s, y, self.scenario.sensor_set, flags))
        messages.append(
            protocol.build_echo(
                clock, age, mode, u, self.full_scale, self.dt_s, tuple(self._recent_use)
            )
        )
        if sample % protocol.RECEIPTS_EVERY == 0:
            # stamps up to clock - N_AGES can no longer arrive in time: settled, exact
            settled = {t for t in self._unsettled if t <= clock - protocol.N_AGES}
            self._unsettled -= settled
            self.commands_received += len(settled)
            if self.receipts:
                messages.append(protocol.build_receipts(clock, self.dt_s, self.commands_received))
            # a stamp further back than the selector's reach is not coming again as new
            floor = clock - 100 * protocol.RECEIPTS_EVERY
            self._rx_stamps = {t for t in self._rx_stamps if t >= floor}
        self._recent_use.appendleft(
            age if mode is ApplyMode.FRESH else protocol.HELD if mode is ApplyMode.HOLD else None
        )
        self.physics.step(u)
        key = (faults.theta, faults.omega)
        changed = key != self._last_faults
        self._last_faults = key
        truth = TruthSample(
            sample=sample,
            time_s=now_s,
            x=tuple(float(v) for v in x),
            y=tuple(float(v) for v in y),
            mode=mode,
            stamp=applied.stamp if age is not None else None,
            age=age,
            u=tuple(float(v) for v in u),
            torque=tuple(float(v) for v in torque),
            theta=faults.theta,
            omega=faults.omega,
            failure_flags=flags,
            clock_sample=clock,
        )
        return TickOutput(messages, truth, changed, jumped)

    def _hold(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The "hold" failsafe's torque: the camera angle of the last used command, level."""
        if not self._holding:
            self._holding = True
            pitch = self._last_used_pitch
            if pitch is None:  # no command used yet: where it is
                pitch = float(x[2]) if np.isfinite(x[2]) else 0.0
            self._hold_loop.set(Setpoint(0.0, pitch))
        return self._hold_loop.command(x)

    # ------------------------------------------------------------------ incoming
    def on_message(self, msg: Any, now_s: float) -> list[Any]:
        """Handle one received message (already checked to be for us); returns replies.

        ``now_s`` is the vehicle's time (seconds since sample 0), used for TIMESYNC.
        """
        mid = msg.get_msgId()
        if mid == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
            self._on_command(msg)
            return []
        if mid == protocol.MSG_ID_TIMESYNC:
            if int(msg.tc1) == 0:
                self.counters.timesync_answered += 1
                clock_s = now_s + self.clock_shift * self.dt_s
                return [protocol.build_timesync_reply(msg, round(clock_s * 1e9))]
            return []  # a reply to someone else's request
        if mid in (mavlink2.MAVLINK_MSG_ID_COMMAND_LONG, mavlink2.MAVLINK_MSG_ID_COMMAND_INT):
            return self._on_command_long(msg, now_s)
        if mid == protocol.MSG_ID_GIMBAL_DEVICE_SET_ATTITUDE:
            self._on_set_attitude(msg)
            return []
        if mid == protocol.MSG_ID_HEARTBEAT:
            self.counters.heartbeats_received += 1
            return []
        self.counters.ignored += 1
        return []

    def _on_command(self, msg: Any) -> None:
        command = protocol.parse_command(msg, self.full_scale, self.dt_s)
        if command is None:
            self.counters.commands_invalid += 1
            return
        if command.stamp > self.clock_sample + round(MAX_FUTURE_S / self.dt_s):
            self.counters.commands_future += 1
            return
        if (
            command.stamp not in self._rx_stamps
            and self.clock_sample - command.stamp < protocol.N_AGES
        ):
            # what the receipts report counts: distinct stamps that came in time to be used
            # at some age (overtaken ones included); later ones are as good as lost
            self._rx_stamps.add(command.stamp)
            self._unsettled.add(command.stamp)
        if self.selector.receive(command.stamp, command.u_by_age):
            self.counters.commands += 1
            self.onboard.engaged = False  # a remote loop takes over from the onboard one
        else:
            self.counters.commands_stale += 1

    def _on_command_long(self, msg: Any, now_s: float) -> list[Any]:
        self.counters.command_long += 1
        command = int(msg.command)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        replies: list[Any] = []
        result = mavlink2.MAV_RESULT_UNSUPPORTED
        if command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            wanted = float(msg.param1)
            if wanted == protocol.MSG_ID_GIMBAL_DEVICE_INFORMATION:
                replies.append(self.information(now_s))
                result = mavlink2.MAV_RESULT_ACCEPTED
            elif wanted == protocol.MSG_ID_HEARTBEAT:
                replies.append(protocol.build_heartbeat(mavlink2.MAV_TYPE_GIMBAL))
                result = mavlink2.MAV_RESULT_ACCEPTED
        if result != mavlink2.MAV_RESULT_ACCEPTED:
            self.counters.command_unsupported += 1
        ack = mavlink2.MAVLink_command_ack_message(command, result, 0, 0, src[0], src[1])
        return [*replies, ack]

    def _on_set_attitude(self, msg: Any) -> None:
        self.counters.set_attitude += 1
        flags = int(msg.flags)
        if flags & (mavlink2.GIMBAL_DEVICE_FLAGS_RETRACT | mavlink2.GIMBAL_DEVICE_FLAGS_NEUTRAL):
            self.onboard.set(Setpoint(0.0, 0.0))
            return
        q = [float(v) for v in msg.q]
        roll: float | None = None
        pitch: float | None = None
        if all(math.isfinite(v) for v in q) and any(v != 0.0 for v in q):
            roll, pitch, _ = protocol.quaternion_to_euler(q)
        self.onboard.set(
            Setpoint(
                roll,
                pitch,
                protocol.from_wire(msg.angular_velocity_x),
                protocol.from_wire(msg.angular_velocity_y),
            )
        )

    def information(self, now_s: float) -> Any:
        """GIMBAL_DEVICE_INFORMATION of this device."""
        cap = (
            mavlink2.GIMBAL_DEVICE_CAP_FLAGS_HAS_ROLL_AXIS
            | mavlink2.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS
            | mavlink2.GIMBAL_DEVICE_CAP_FLAGS_HAS_NEUTRAL
        )
        half_pi = math.pi / 2
        return mavlink2.MAVLink_gimbal_device_information_message(
            round(now_s * 1e3),
            VENDOR_NAME,
            MODEL_NAME,
            self.scenario.name.encode()[:32],
            1,
            1,
            0,
            cap,
            0,
            -half_pi,
            half_pi,
            -half_pi,
            half_pi,
            math.nan,
            math.nan,
            0,
            0,
        )
