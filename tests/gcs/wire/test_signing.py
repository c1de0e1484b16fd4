"""MAVLink 2 signing: key files, signatures, the replay window, and the codec's counters."""

from __future__ import annotations

import io
import os
import stat
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2
from rich.console import Console

from gcs.cli.main import main as gcs_main
from gcs.errors import UsageError
from gcs.wire import protocol, signing
from gcs.wire.signing import ReplayWindow, SigningConfig, SigningState
from sim_vehicle.cli import vehicle_main
from sim_vehicle.emulator import EmulatorCore
from tests.helpers import PROJECT_ROOT

ROOT = PROJECT_ROOT
KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
T0_NS = 1_700_000_000 * 1_000_000_000  # a wall-clock instant (2023)


def gcs_codec(key: bytes | None = KEY, link_id: int = 0) -> protocol.MavlinkCodec:
    return protocol.MavlinkCodec(
        protocol.GCS_SYSTEM_ID,
        protocol.GCS_COMPONENT_ID,
        signing=None if key is None else SigningConfig(key, link_id),
    )


def vehicle_codec(key: bytes | None = KEY) -> protocol.MavlinkCodec:
    return protocol.MavlinkCodec(
        protocol.VEHICLE_SYSTEM_ID,
        protocol.VEHICLE_COMPONENT_ID,
        signing=None if key is None else SigningConfig(key, signing.VEHICLE_LINK_ID),
    )


def command(stamp: int = 10) -> mavlink2.MAVLink_set_actuator_control_target_message:
    return protocol.build_command(stamp, [[1.0, 0.1]] * 4, (20.0, 2.0), 0.01)


# --------------------------------------------------------------------------- key files


def test_key_file_formats(tmp_path: Path) -> None:
    hex_file = tmp_path / "hex.key"
    hex_file.write_text("  " + KEY.hex().upper() + "\n\n")
    assert signing.load_key(hex_file) == KEY
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert signing.load_key(raw) == KEY
    # a raw key that happens to end in whitespace bytes is still 32 raw bytes
    raw_ws = bytes([0x80] * 31) + b"\n"
    raw2 = tmp_path / "raw2.key"
    raw2.write_bytes(raw_ws)
    assert signing.load_key(raw2) == raw_ws


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "file is empty"),
        (b"\n", "file is empty"),
        (b"abcd" * 8, "expected 64 hex characters, found 32"),
        (KEY.hex().encode() + b"00", "expected 64 hex characters, found 66"),
        (b"z" * 64, "or 32 raw bytes, found 64 bytes"),
        (bytes(31), "found 31 bytes"),
        (bytes(32), "all zeros"),
        (b"0" * 64, "all zeros"),
    ],
)
def test_bad_key_files_name_the_file(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(UsageError) as info:
        signing.load_key(path)
    assert str(path) in str(info.value) and message in str(info.value), str(info.value)


def test_missing_and_unreadable_key_files(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"missing\.key: signing key: no such file"):
        signing.load_key(tmp_path / "missing.key")
    with pytest.raises(UsageError, match="is a directory"):
        signing.load_key(tmp_path)


def test_keygen_writes_a_private_key_and_refuses_to_overwrite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "link.key"
    assert gcs_main(["keygen", "-o", str(path)]) == 0
    out = capsys.readouterr().out
    key = signing.load_key(path)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert path.read_text() == key.hex() + "\n"
    assert f"id={signing.key_id(key)}" in out
    before = path.read_bytes()
    assert gcs_main(["keygen", "-o", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "not overwritten" in err[0]
    assert path.read_bytes() == before
    other = tmp_path / "other.key"
    assert gcs_main(["keygen", "-o", str(other)]) == 0
    assert signing.load_key(other) != key


def test_cli_bad_key_file_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = tmp_path / "short.key"
    short.write_text("abc\n")
    scenario = str(ROOT / "scenarios" / "device.toml")
    assert (
        gcs_main(
            [
                "run",
                "--scenario",
                scenario,
                "--master",
                "udpin:127.0.0.1:0",
                "--controller",
                "conventional",
                "--signing-key-file",
                str(short),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gcs run: {short}: signing key: expected 64 hex characters, found 3"]
    missing = tmp_path / "nope.key"
    assert (
        vehicle_main(
            [
                "--scenario",
                scenario,
                "--out",
                "udpin:127.0.0.1:0",
                "--signing-key-file",
                str(missing),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sim-vehicle: {missing}: signing key: no such file"]
    assert gcs_main(["demo", "--signing-key-file", str(missing), "--headless"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gcs demo: {missing}: signing key: no such file"]


def test_key_id_is_short_and_does_not_show_the_key() -> None:
    kid = signing.key_id(KEY)
    assert len(kid) == 8 and kid not in KEY.hex() and kid != signing.key_id(OTHER_KEY)


# --------------------------------------------------------------------------- frames


def test_timestamp_units_and_epoch() -> None:
    epoch_ns = signing.MAVLINK_EPOCH_UNIX_S * 1_000_000_000
    assert signing.timestamp_of(epoch_ns) == 0
    assert signing.timestamp_of(epoch_ns + 1_000_000_000) == 100_000
    assert signing.timestamp_of(0) == 0  # before 2015: clamped, never negative


def test_signed_frame_layout_follows_the_spec() -> None:
    tx = gcs_codec()
    frame = tx.encode(protocol.build_heartbeat(mavlink2.MAV_TYPE_GCS), T0_NS)
    assert frame[0] == 0xFD and frame[2] & signing.IFLAG_SIGNED
    assert len(frame) == 10 + frame[1] + 2 + 13
    block = signing.signature_block(frame)
    assert block is not None
    assert block.link_id == 0 and block.timestamp == signing.timestamp_of(T0_NS)
    assert block.signature == signing.signature(KEY, frame[:-6])
    import hashlib

    assert block.signature == hashlib.sha256(KEY + frame[:-6]).digest()[:6]


def test_signed_roundtrip_and_every_rejection_is_counted() -> None:
    tx, rx = gcs_codec(), vehicle_codec()
    good = tx.encode(command(), T0_NS)
    [msg] = rx.decode(good, T0_NS)
    assert msg.get_msgId() == protocol.MSG_ID_SET_ACTUATOR_CONTROL_TARGET
    assert rx.decode(good, T0_NS) == []  # the same frame again: a duplicate or a replay
    unsigned = gcs_codec(None).encode(command(11))
    assert rx.decode(unsigned, T0_NS) == []
    forged = gcs_codec(OTHER_KEY).encode(command(12), T0_NS + 1)
    assert rx.decode(forged, T0_NS) == []
    # altered on the way: the timestamp is outside the CRC, the signature covers it
    later = tx.encode(command(13), T0_NS + 2)
    altered = (
        later[:-12]
        + (int.from_bytes(later[-12:-6], "little") + 1).to_bytes(6, "little")
        + later[-6:]
    )
    assert rx.decode(altered, T0_NS) == []
    assert rx.decode(later, T0_NS) != []  # the real one still gets through
    c = rx.counters
    assert (c.messages, c.unsigned, c.bad_signature, c.replayed, c.rejected) == (2, 1, 2, 1, 4)
    assert c.bad_crc == 0 and c.garbage == 0


def test_a_forged_frame_does_not_move_the_window() -> None:
    """pymavlink stores a stream's timestamp before checking the signature, so one forged
    frame with a huge timestamp would block the real sender; here it changes nothing."""
    tx, rx = gcs_codec(), vehicle_codec()
    assert rx.decode(tx.encode(command(1), T0_NS), T0_NS)
    forger = gcs_codec(OTHER_KEY)
    forger.signing_state._timestamp = 2**47  # type: ignore[union-attr]
    assert rx.decode(forger.encode(command(2), T0_NS), T0_NS) == []
    assert rx.decode(tx.encode(command(3), T0_NS + 10_000), T0_NS) != []
    assert rx.counters.bad_signature == 1 and rx.counters.replayed == 0


def test_interoperates_with_pymavlink_signing() -> None:
    tx = gcs_codec()
    theirs = mavlink2.MAVLink(None, srcSystem=1, srcComponent=154)
    theirs.robust_parsing = True
    theirs.signing.secret_key = KEY
    got = theirs.parse_buffer(tx.encode(command(), T0_NS))
    assert got is not None and got[0].get_signed() and got[0].get_link_id() == 0
    assert theirs.signing.goodsig_count == 1
    # and what pymavlink signs, we accept
    sender = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    sender.signing.secret_key = KEY
    sender.signing.link_id = 7
    sender.signing.sign_outgoing = True
    sender.signing.timestamp = signing.timestamp_of(T0_NS)
    rx = vehicle_codec()
    assert len(rx.decode(bytes(command().pack(sender)), T0_NS)) == 1


def test_encode_needs_the_time_when_signing() -> None:
    with pytest.raises(ValueError, match="now_unix_ns"):
        gcs_codec().encode(command())
    assert gcs_codec(None).encode(command())  # unsigned codecs need no time


def test_our_timestamps_never_go_back() -> None:
    state = SigningState(SigningConfig(KEY))
    a = state.next_timestamp(T0_NS)
    b = state.next_timestamp(T0_NS)  # same instant
    c = state.next_timestamp(T0_NS - 10**12)  # the wall clock stepped back
    assert a < b < c
    assert state.next_timestamp(T0_NS + 10**9) == signing.timestamp_of(T0_NS + 10**9)


def test_new_stream_older_than_a_minute_is_refused() -> None:
    tx, rx = gcs_codec(), vehicle_codec()
    old = tx.encode(command(1), T0_NS - 61 * 10**9)
    assert rx.decode(old, T0_NS) == [] and rx.counters.replayed == 1
    tx2 = gcs_codec(link_id=5)
    recent = tx2.encode(command(2), T0_NS - 59 * 10**9)
    assert len(rx.decode(recent, T0_NS)) == 1
    # once the stream is known, the window decides (not the minute)
    assert len(rx.decode(tx2.encode(command(3), T0_NS - 59 * 10**9), T0_NS)) == 1


def test_unsigned_codec_accepts_signed_frames_and_signing_is_off_by_default() -> None:
    rx = protocol.MavlinkCodec(1, 154)
    assert rx.signing is None
    assert len(rx.decode(gcs_codec().encode(command(), T0_NS))) == 1
    assert len(rx.decode(gcs_codec(None).encode(command()))) == 1
    assert rx.counters.rejected == 0


def test_link_emulator_forwards_and_parses_signed_frames() -> None:
    from gcs.model.scenario import load_scenario

    sc = load_scenario(ROOT / "tests" / "data" / "device_ideal.toml")
    core = EmulatorCore(sc.sc, sc.ca, seed=1)
    frame = vehicle_codec().encode(
        protocol.build_status(7, 0.01, [0.1, 0.0, 0.2, 0.0], "full", 0), T0_NS
    )
    fate = core.offer("sc", frame, 0.0)
    assert fate.info.parsed and fate.info.msg_ids == (285,) and fate.info.stamps == (70,)
    [delivery] = core.pop_due(1.0)
    assert delivery.datagram == frame
    assert core.garbage_count() == 0


# --------------------------------------------------------------------------- replay window

W = 16


@settings(max_examples=200, derandomize=True, deadline=None)
@given(
    st.lists(st.integers(0, 2**40), min_size=1, max_size=W, unique=True),
    st.randoms(use_true_random=False),
)
def test_window_accepts_any_order_of_distinct_timestamps_once(
    stamps: list[int], rnd: object
) -> None:
    window = ReplayWindow(W)
    for ts in stamps:  # any order: hypothesis draws the list in any order
        assert not window.seen(ts)
        window.add(ts)
    repeats = list(stamps)
    rnd.shuffle(repeats)  # type: ignore[attr-defined]
    assert all(window.seen(ts) for ts in repeats)


@settings(max_examples=100, derandomize=True, deadline=None)
@given(st.integers(W + 1, 6 * W), st.randoms(use_true_random=False), st.integers(1, 1000))
def test_window_accepts_reordering_up_to_half_the_window(n: int, rnd: object, step: int) -> None:
    """Each timestamp arrives at most W/2 places from its place in order: all accepted once,
    and a repeat of any of them is refused, however late."""
    order = list(range(n))
    # a permutation of bounded displacement: shuffle inside consecutive blocks of W/2
    half = W // 2
    arrival: list[int] = []
    for i in range(0, n, half):
        block = order[i : i + half]
        rnd.shuffle(block)  # type: ignore[attr-defined]
        arrival += block
    window = ReplayWindow(W)
    for i in arrival:
        ts = 1000 + i * step
        assert not window.seen(ts), (i, arrival)
        window.add(ts)
    for i in arrival:
        assert window.seen(1000 + i * step)


def test_window_refuses_what_fell_out_of_it() -> None:
    window = ReplayWindow(4)
    for ts in (10, 20, 30, 40, 50):
        window.add(ts)
    assert window.floor == 10 and window.newest == 50
    assert window.seen(5) and window.seen(10)  # older than the window: refused
    assert not window.seen(15) and not window.seen(45)  # never seen, inside: accepted
    assert window.seen(30)


@settings(max_examples=50, derandomize=True, deadline=None)
@given(st.permutations(list(range(24))), st.lists(st.integers(0, 23), max_size=10))
def test_codec_accepts_reordered_signed_frames_once(order: list[int], repeats: list[int]) -> None:
    """Through the whole codec: frames signed in order, delivered in any order (24 frames,
    a window of 128) are all accepted; every duplicate is refused as replayed."""
    tx, rx = gcs_codec(), vehicle_codec()
    frames = [tx.encode(command(i), T0_NS + i * 10_000_000) for i in range(24)]
    got = []
    for i in order:
        got += [protocol.usec_to_sample(m.time_usec, 0.01) for m in rx.decode(frames[i], T0_NS)]
    assert sorted(got) == list(range(24))
    for i in repeats:
        assert rx.decode(frames[i], T0_NS) == []
    assert rx.counters.replayed == len(repeats) and rx.counters.messages == 24


def test_signed_loop_over_a_reordering_link_loses_no_frame() -> None:
    """The paper's links reorder the vehicle's frames: the spec's "timestamp must increase"
    rule would refuse every overtaken one; the window accepts them all (once)."""
    from gcs.model.scenario import load_scenario
    from tests.fuzz.fuzz_inbound import KEY as FUZZ_KEY
    from tests.fuzz.fuzz_inbound import remote_controller
    from tests.harness import Setup, VirtualLoop

    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    loop = VirtualLoop(sc, remote_controller(sc), Setup(seed=3, key=FUZZ_KEY))
    run = loop.run(10.0)
    stamps: list[int] = []
    for _, data in run.delivered:
        block = signing.signature_block(data)
        assert block is not None
        stamps.append(block.timestamp)
    newest, overtaken = -1, 0
    for ts in stamps:
        overtaken += ts <= newest
        newest = max(newest, ts)
    c = loop.station_codec.counters
    print(f"{len(stamps)} frames, {overtaken} overtaken, replayed {c.replayed}")
    assert overtaken > 0.15 * len(stamps)  # what a strict rule would have refused
    assert c.messages == len(stamps) and c.rejected == 0
    assert len(run.ticks) > 800
    # the paper's nominal loop falls with the paper's faults (docs/paper-notes.md), which the
    # supervisor may show as DEGRADED for the loop; the links themselves stay inside
    station = loop.station
    assert station.supervisor.state.value in ("ACTIVE", "DEGRADED")
    assert station.sc.snapshot().inside_certified_set is not False


# --------------------------------------------------------------------------- operator view


def test_screen_and_log_show_rejections() -> None:
    import json

    import jsonschema

    from gcs.log.record import encode, json_schema
    from gcs.model.scenario import load_scenario
    from gcs.shell.runtime import codec_record, codec_snapshot
    from gcs.station.records import CodecRecord, record_type_of
    from gcs.station.snapshot import StationSnapshot
    from gcs.ui.tui import render
    from tests.harness import Setup, VirtualLoop
    from tests.standin import StandInController

    rx = vehicle_codec()
    rx.counters.unsigned, rx.counters.bad_signature, rx.counters.replayed = 10, 1, 1
    scenario = load_scenario(ROOT / "scenarios" / "device.toml")
    run = VirtualLoop(scenario, StandInController(), Setup(seed=1)).run(1.0)
    v = replace(run.station.snapshot(10**9), codec=codec_snapshot(rx))
    snap = StationSnapshot(
        now_s=1.0, scenario=scenario.name, rate_hz=scenario.rate_hz, vehicles=(v,)
    )
    for width, height in ((80, 24), (160, 48)):
        console = Console(
            record=True, width=width, height=height, file=io.StringIO(), color_system=None
        )
        console.print(render(snap, width, height))
        text = console.export_text()
        assert "v1 rejected 12: unsigned" in text, text
        if width >= 160:
            assert "rejected 12 (unsigned 10, bad sig 1, replay 1)" in text, text
    record = codec_record(rx, {"future_stamp": 2})
    assert record_type_of("/v1/codec") is CodecRecord
    jsonschema.validate(json.loads(encode(record)), json_schema(CodecRecord))
    assert record["rejected"] == 12 and record["signing"] is True
    assert record["station_rejected"] == {"future_stamp": 2}
