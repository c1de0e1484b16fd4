"""Coverage-guided fuzzing of the inbound paths with atheris (optional: ``pip install
atheris``; the seeded fuzzer ``fuzz_inbound.py`` needs nothing).

``python tests/fuzz/atheris_inbound.py -atheris_runs=200000 [-max_len=600] [CORPUS_DIR]``

Each input picks a path (vehicle, link emulator, ground station) and either uses its bytes as
a datagram, or builds a frame with a valid CRC from them (a message id of the dialect, the
sender's ids, the payload from the input) so that the bytes reach the handler. The vehicle
and the station live across inputs, so their state is fuzzed too: the station runs in the
virtual loop of ``tests/harness.py`` with the simulated vehicle, each of its inputs put
between the vehicle's own packets and followed by one sample of the loop. Any exception is
a crash: the cores must not raise.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import atheris

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

with atheris.instrument_imports():
    from gcs.model.scenario import load_scenario
    from gcs.wire import protocol
    from sim_vehicle.emulator import EmulatorCore
    from sim_vehicle.vehicle import VehicleCore
    from tests.fuzz import fuzz_inbound as fz
    from tests.harness import Setup, VirtualLoop

SCENARIO = load_scenario(fz.DEVICE)
#: Virtual time the station's loop runs before the first input (it is synchronised then).
WARM_UP_S = 1.5


def frame(fdp: Any, system: int, component: int) -> bytes:
    """A MAVLink 2 frame with a valid CRC holding bytes of the input."""
    msg_id = fz.MSG_IDS[fdp.ConsumeIntInRange(0, len(fz.MSG_IDS) - 1)]
    payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(1, 255))
    return fz.random_frame(msg_id, payload, (system, component), seq=fdp.ConsumeIntInRange(0, 255))


class Paths:
    def __init__(self) -> None:
        self.vehicle = VehicleCore(SCENARIO)
        self.vehicle_codec = protocol.MavlinkCodec(
            protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID
        )
        self.emulator = EmulatorCore(SCENARIO.sc, SCENARIO.ca, 1)
        self.emulator_s = 0.0
        self.loop = VirtualLoop(
            SCENARIO, fz.remote_controller(SCENARIO), Setup(seed=1, keep_all=False)
        )
        self.until_s = WARM_UP_S
        self.loop.run(self.until_s)
        assert self.loop.station.synced

    def one(self, data: bytes) -> None:
        fdp = atheris.FuzzedDataProvider(data)
        path = fdp.ConsumeIntInRange(0, 2)
        valid = fdp.ConsumeBool()
        if path == 0:
            datagram = frame(fdp, 255, 190) if valid else fdp.ConsumeBytes(600)
            now_s = self.vehicle.next_sample * SCENARIO.dt_s
            for m in self.vehicle_codec.decode(datagram):
                for reply in self.vehicle.on_message(m, now_s):
                    self.vehicle_codec.encode(reply)
            self.vehicle.tick(self.vehicle.next_sample)
        elif path == 1:
            datagram = frame(fdp, 1, 154) if valid else fdp.ConsumeBytes(600)
            self.emulator_s += 0.001
            self.emulator.offer("sc" if fdp.ConsumeBool() else "ca", datagram, self.emulator_s)
            self.emulator.pop_due(self.emulator_s)
        else:
            datagram = frame(fdp, 1, 154) if valid else fdp.ConsumeBytes(600)
            loop = self.loop
            loop.inject(loop.now_ns + 1, datagram)
            self.until_s += SCENARIO.dt_s
            loop.run(self.until_s)
            # a campaign runs for hours of virtual time: no history kept
            for history in (loop.result.truth, loop.result.ticks, loop.result.commands_received):
                history.clear()
            for fate in (loop.result.sc_fate, loop.result.ca_fate):
                fate.clear()
            loop.result.injected.clear()


def main() -> None:
    paths = Paths()
    atheris.Setup(sys.argv, paths.one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
