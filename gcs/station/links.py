"""Both links of one vehicle, measured (sans-IO): S/C from the sensor packets' stamps and
arrival times, C/A from the first use of each command stamp (told by the echoes) and from
the vehicle's count of commands received (exact loss, whatever the link reorders); and
their test against the set the gains were certified for."""

from __future__ import annotations

from dataclasses import dataclass, replace

from gcs.station.linkstats import (
    CommandUseTracker,
    LinkDesign,
    LinkStats,
    LinkStatsConfig,
    PacketKind,
)
from gcs.station.receipts import CommandReceipts
from gcs.station.snapshot import LinkSnapshot
from gcs.wire import protocol


@dataclass(frozen=True)
class LinkVerdict:
    """Both links against the certified set: inside (None: not enough data yet), why not."""

    sc: LinkSnapshot
    ca: LinkSnapshot
    inside: bool | None
    reasons: tuple[str, ...]


class LinkMonitor:
    """The statistics of both links, counted on one vehicle clock."""

    def __init__(
        self,
        sc_design: LinkDesign,
        ca_design: LinkDesign,
        config: LinkStatsConfig,
        sc_tau_max: int,
        ca_tau_max: int,
    ) -> None:
        self.sc = LinkStats(sc_design, config)
        self.ca = LinkStats(ca_design, replace(config, overtaking=True, check_transitions=False))
        self.uses = CommandUseTracker(ca_tau_max, sc_tau_max)
        self.receipts = CommandReceipts(
            config.window_samples,
            report_every=protocol.RECEIPTS_EVERY,
            settle_samples=protocol.N_AGES,
        )
        self.sc_snapshot = self.sc.snapshot()
        self.ca_snapshot = self.ca.snapshot()

    def on_sensor_packet(self, stamp: int, delay_samples: int) -> PacketKind:
        return self.sc.on_packet(stamp, delay_samples)

    def on_applied(self, sample: int, age: int | None, fresh: bool) -> None:
        """What the actuator applied at ``sample`` (from an echo)."""
        self.uses.on_echo(sample, age, fresh)

    def on_command_sent(self, stamp: int) -> None:
        self.receipts.on_sent(stamp)

    def on_receipts(self, sample: int, received: int) -> None:
        """The vehicle's count of distinct commands received, as of ``sample``."""
        self.receipts.on_report(sample, received)

    def settle(self, sample: int) -> list[tuple[int, int]]:
        """Command stamps whose first use is now known, with its delay, into the C/A
        statistics."""
        return self.uses.settle_into(sample, self.ca)

    def assess(self) -> LinkVerdict:
        """Both links now, against the certified set."""
        self.sc_snapshot = self.sc.snapshot()
        self.ca.use_receipts(self.receipts.total(), self.receipts.window())
        self.ca_snapshot = self.ca.snapshot()
        snaps = (self.sc_snapshot, self.ca_snapshot)
        verdicts = [s.inside_certified_set for s in snaps]
        inside = False if False in verdicts else None if None in verdicts else True
        reasons = tuple(f"{s.name.upper()}: {v}" for s in snaps for v in s.violations)
        return LinkVerdict(self.sc_snapshot, self.ca_snapshot, inside, reasons)
