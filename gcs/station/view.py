"""The operator's view of one station: an immutable :class:`VehicleSnapshot`, built from
the station's parts (the screen renders it in another thread, so nothing in it is shared)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from gcs.station.snapshot import (
    ControllerSnapshot,
    EventSnapshot,
    FaultSnapshot,
    GimbalSnapshot,
    PointingSnapshot,
    SupervisorSnapshot,
    TimeSyncSnapshot,
    TimingSnapshot,
    VehicleSnapshot,
)
from gcs.units import NS_PER_S
from gcs.wire.protocol import flag_names

if TYPE_CHECKING:
    from gcs.station.core import Station


def _ms(value_ns: float | None) -> float | None:
    return None if value_ns is None else value_ns / 1e6


def controller_snapshot(station: Station) -> ControllerSnapshot:
    state = station.controller.state
    cmd = station.last_command
    estimate = tuple(float(v) for v in np.asarray(state.estimate, dtype=float))
    rows = () if cmd is None else np.asarray(cmd.u_by_age, dtype=float).tolist()
    return ControllerSnapshot(
        kind=station.config.kind,
        gain_modes=() if cmd is None else tuple(int(g) for g in cmd.gain_modes),
        last_stamp=None if cmd is None else int(cmd.stamp),
        u_by_age=tuple(tuple(row) for row in rows),
        estimate=estimate,
        sc_age=state.sc_age,
        fused_stamp=state.fused_stamp,
        innovation_rad=state.innovation_rad,
        estimate_finite=all(math.isfinite(v) for v in estimate),
        commands_sent=station.commands_sent,
        gain_in_use=station.ledger.gain_in_use,
    )


def gimbal_snapshot(station: Station) -> GimbalSnapshot:
    report, y = station.newest_status, station.newest_measurement
    echo = station.ledger.newest
    camera = station.scenario.plant.camera_output_index
    output = None if y is None else float(y[camera])
    return GimbalSnapshot(
        reference_rad=station.tracking.reference_rad,
        output_rad=output,
        output_stamp=None if report is None else report.sample,
        tracking_error_rad=(
            None
            if output is None or report is None
            else station.tracking.error_of(output, report.sample)
        ),
        rms_error_rad=station.tracking.rms_error_rad,
        applied_u=None if echo is None else tuple(float(v) for v in echo.u),
        applied_sample=None if echo is None else echo.sample,
        applied_age=None if echo is None else echo.age,
        apply_mode=None if echo is None else echo.mode,
        measured=None if y is None else tuple(float(v) for v in y),
    )


def fault_snapshot(station: Station) -> FaultSnapshot:
    design = station.scenario.design
    report = station.newest_status
    flags = None if report is None else report.failure_flags
    active = station.controller.state.active
    return FaultSnapshot(
        failure_flags=flags,
        reported=() if flags is None else flag_names(flags),
        theta_range=tuple(zip(design.theta_min, design.theta_max, strict=True)),
        omega_range=(design.omega_min, design.omega_max),
        sensor_set=station.scenario.sensor_set,
        estimate=None if active is None else active.estimate,
        schedule=None if active is None else active.schedule,
        bank_size=0 if active is None else active.bank_size,
        alarms=station.fault_alarms,
    )


def supervisor_snapshot(station: Station) -> SupervisorSnapshot:
    sup = station.supervisor
    return SupervisorSnapshot(
        state=sup.state.value,
        since_s=sup.since_s,
        recent_events=tuple(
            EventSnapshot(e.at_s, e.kind, (e.target or sup.state).value, e.reason)
            for e in station.events
        ),
    )


def timesync_snapshot(station: Station) -> TimeSyncSnapshot:
    sync = station.clock.sync
    return TimeSyncSnapshot(
        synced=sync.synced,
        offset_ms=_ms(sync.offset_ns),
        rtt_ms=_ms(sync.last_rtt_ns),
        min_rtt_ms=_ms(sync.min_rtt_ns),
        accepted=sync.accepted,
        rejected=sync.rejected,
        sample_offset_ms=_ms(station.clock.offset_ns),
    )


def pointing_snapshot(station: Station) -> PointingSnapshot:
    ref = station.reference
    last = ref.last_decision
    return PointingSnapshot(
        source=ref.source.label,
        target_rad=ref.target_rad,
        rate_rad_s=ref.rate_rad_s,
        range_rad=ref.limits.range_rad,
        last=None if last is None else last.describe(),
        last_source=None if last is None else last.source.label,
    )


def timing_snapshot(station: Station) -> TimingSnapshot:
    timing = station.timing
    return TimingSnapshot(
        tick_sample=station.last_tick_sample,
        processing_ms_last=timing.last_ms,
        processing_ms_median=timing.median_ms,
        processing_ms_p99=timing.p99_ms,
        lateness_ms_last=timing.last_lateness_ms,
        skipped_ticks=timing.skipped,
    )


def vehicle_snapshot(station: Station, now_ns: int) -> VehicleSnapshot:
    """Everything the operator screen shows for this vehicle at ``now_ns``."""
    report = station.newest_status
    heartbeat = station.last_heartbeat_ns
    return VehicleSnapshot(
        name=station.config.name,
        system_id=station.system_id,
        address=station.address,
        vehicle_sample=None if report is None else report.sample,
        heartbeat_age_s=None if heartbeat is None else (now_ns - heartbeat) / NS_PER_S,
        sc=station.links.sc_snapshot,
        ca=station.links.ca_snapshot,
        controller=controller_snapshot(station),
        gimbal=gimbal_snapshot(station),
        faults=fault_snapshot(station),
        supervisor=supervisor_snapshot(station),
        timesync=timesync_snapshot(station),
        timing=timing_snapshot(station),
        pointing=pointing_snapshot(station),
    )
