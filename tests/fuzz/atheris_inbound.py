"""Coverage-guided fuzzing of the inbound paths with atheris (optional: ``pip install
atheris``; the seeded fuzzer ``fuzz_inbound.py`` needs nothing).

``python tests/fuzz/atheris_inbound.py -atheris_runs=200000 [-max_len=600] [CORPUS_DIR]``

Each input picks a path (vehicle, link emulator, ground station) and either uses its bytes as
a datagram, or builds a frame with a valid CRC from them (a message id of the dialect, the
sender's ids, the payload from the input) so that the bytes reach the handler. The vehicle
and the station live across inputs (the station is synchronised on a virtual clock first),
so their state is fuzzed too. Any exception is a crash: the cores must not raise.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import atheris

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

with atheris.instrument_imports():
    from pymavlink.dialects.v20 import common as mavlink2

    from gcs.model.scenario import load_scenario
    from gcs.wire import protocol
    from sim_vehicle.emulator import EmulatorCore
    from sim_vehicle.vehicle import VehicleCore
    from tests.fuzz import fuzz_inbound as fz

MSG_IDS = sorted(mavlink2.mavlink_map)
SCENARIO = load_scenario(fz.DEVICE)


def frame(fdp: Any, system: int, component: int) -> bytes:
    """A MAVLink 2 frame with a valid CRC holding bytes of the input."""
    msg_id = MSG_IDS[fdp.ConsumeIntInRange(0, len(MSG_IDS) - 1)]
    payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(1, 255))
    header = bytes(
        [0xFD, len(payload), 0, 0, fdp.ConsumeIntInRange(0, 255), system, component]
    ) + msg_id.to_bytes(3, "little")
    body = header + payload
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes([mavlink2.mavlink_map[msg_id].crc_extra]))
    return body + crc.crc.to_bytes(2, "little")


class Paths:
    def __init__(self) -> None:
        self.vehicle = VehicleCore(SCENARIO)
        self.vehicle_codec = protocol.MavlinkCodec(
            protocol.VEHICLE_SYSTEM_ID, protocol.VEHICLE_COMPONENT_ID
        )
        self.emulator = EmulatorCore(SCENARIO.sc, SCENARIO.ca, 1)
        self.emulator_s = 0.0
        loop = fz.VirtualLoop(SCENARIO, fz.remote_controller(SCENARIO), seed=1)
        loop.run(1.5)
        self.station = loop.station
        self.station_codec = protocol.MavlinkCodec(
            protocol.GCS_SYSTEM_ID, protocol.GCS_COMPONENT_ID
        )
        last = self.station.last_tick_sample
        assert last is not None
        self.sample = last + 1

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
            st = self.station
            now = st.tick_due_ns(self.sample)
            assert now is not None
            for m in self.station_codec.decode(datagram):
                st.on_message(m, now - 1_000_000)
            st.poll(now)
            st.tick(self.sample, now)
            st.drain()
            self.sample += 1


def main() -> None:
    paths = Paths()
    atheris.Setup(sys.argv, paths.one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
