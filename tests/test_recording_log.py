"""The log format itself: raw frames, the recorder (queue, drops), reading complete, cut-short,
damaged and garbage files, frame statistics and bus cycles."""

from __future__ import annotations

import json
import random
import struct
import threading
import time

import jsonschema
import pytest
from conftest import cli
from mcap.reader import make_reader

from mus_hil.control.base import ControlOutput, Measurement
from mus_hil.errors import LogFileError
from mus_hil.protocol import CommandMode, Frame, JointState, NmtCommand, Protocol
from mus_hil.recording.format import raw_frame
from mus_hil.recording.format.decoding import FrameDecoder
from mus_hil.recording.format.layout import RAW_TOPIC, RECORDING_METADATA
from mus_hil.recording.format.log_reader import RunLog
from mus_hil.recording.format.raw_frame import RawFrame
from mus_hil.recording.format.run_info import RunInfo
from mus_hil.recording.live.recorder import Recorder
from mus_hil.recording.tools.cycles import bus_cycles
from mus_hil.recording.tools.frame_stats import frame_statistics
from mus_hil.session import CycleRecord
from mus_hil.trajectory import Reference


@pytest.fixture(scope="module")
def protocol():
    return Protocol.load(None, (1, 2))


def cycle_frames(protocol: Protocol, cycles: int, start_ns: int = 0) -> list[tuple[int, Frame, str]]:
    """(log time ns, frame, direction) of a run: NMT start, then SYNC, 2 JointState, 2 JointCommand."""
    out = [(start_ns, protocol.nmt(NmtCommand.START, 0), "tx")]
    for k in range(cycles):
        t = start_ns + (k + 1) * 1_000_000
        out += [(t, protocol.sync(k % 240 + 1), "tx"),
                (t + 50_000, protocol.joint_state(JointState(1, 0.001 * k, 0.1, 0.2, k & 0xF, 1)), "rx"),
                (t + 60_000, protocol.joint_state(JointState(2, -0.001 * k, -0.1, 0.3, k & 0xF, 1)), "rx"),
                (t + 300_000, protocol.command(1, 0.01 * (k % 50), CommandMode.TORQUE, (k + 1) & 0xF), "tx"),
                (t + 310_000, protocol.command(2, -0.01 * (k % 50), CommandMode.TORQUE, (k + 1) & 0xF), "tx")]
    return out


def record(path, protocol, frames, **options) -> Recorder:
    info = RunInfo(recorded_by="test", node_ids=protocol.node_ids, dbc_attachment="mus_joint.dbc",
                   dbc_sha256=protocol.source.sha256)
    recorder = Recorder.open(path, protocol.source.text, bus="virtual:test",
                             attachments=[("mus_joint.dbc", "text/x-dbc", protocol.source.text.encode())],
                             run_metadata=info.to_metadata(), **options)
    for t, frame, direction in frames:
        recorder.on_frame(frame, direction, t / 1e9)
    return recorder


# ---- raw frames --------------------------------------------------------------------------
@pytest.mark.parametrize("raw", [
    RawFrame(1_234_567_891, 0x181, bytes(range(8)), "rx", "node", "virtual:x"),
    RawFrame(5, 0x1ABCDEF0, bytes(range(64)), "tx", "unknown", 'odd "bus"\\name', is_extended=True, is_fd=True,
             bitrate_switch=True, error_state_indicator=True),
    RawFrame(7, 0x123, b"", "rx", is_remote=True),
    RawFrame(9, 0, b"", "rx", is_error=True),
])
def test_raw_frame_json_round_trip_and_schema(raw):
    payload = raw_frame.encode(raw)
    document = json.loads(payload)
    jsonschema.validate(document, raw_frame.SCHEMA)
    assert document["header"]["stamp"] == {"sec": raw.log_time // 10**9, "nsec": raw.log_time % 10**9}
    assert raw_frame.decode(payload, raw.log_time) == raw


def test_extended_ids_keep_the_port_flag(protocol):
    raw = raw_frame.from_frame(Frame(0x8000_0000 | 0x1234567, b"\x01", 0.5), "rx", 500, "b", "unknown")
    assert raw.is_extended and raw.arbitration_id == 0x1234567
    assert raw.to_frame() == Frame(0x8000_0000 | 0x1234567, b"\x01", 500 / 1e9)
    assert raw_frame.from_frame(Frame(-1, b"", 0.0), "rx", 1, "b", "unknown").is_error


# ---- recorder round trip -----------------------------------------------------------------
def test_recorder_round_trip_with_the_mcap_reader(tmp_path, protocol):
    frames = cycle_frames(protocol, 300)
    recorder = record(tmp_path / "run.mcap", protocol, frames)
    recorder.on_event("stop", "run complete")
    stats = recorder.close({"completed": True})
    assert (stats.frames, stats.decoded, stats.dropped, stats.error) == (len(frames), len(frames), 0, None)

    log = RunLog(tmp_path / "run.mcap")
    assert log.complete and log.problem is None
    got = list(log.raw_frames())
    assert [(r.log_time, r.arbitration_id, r.data, r.direction) for r in got] == \
           [(t, f.arbitration_id, f.data, d) for t, f, d in frames]
    assert {r.sender for r in got if r.arbitration_id in (0x080, 0x201)} == {"controller"}
    assert {r.sender for r in got if r.arbitration_id == 0x181} == {"node"}
    assert log.recording["frames"] == len(frames) and log.recording["dropped"] == 0
    assert list(log.events())[-1][1:] == ("stop", "run complete")

    # The official reader sees the same, with every message valid against its channel's schema.
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert {"/can/raw", "/can/node1/JointState", "/can/node2/JointState", "/can/node1/JointCommand",
                "/can/node2/JointCommand", "/can/SYNC", "/can/NMT"} <= topics
        seen = set()
        for schema, channel, message in reader.iter_messages():
            if channel.topic not in seen:
                seen.add(channel.topic)
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
        assert seen == topics


def test_decoded_channels_hold_the_signal_values(tmp_path, protocol):
    record(tmp_path / "run.mcap", protocol, cycle_frames(protocol, 20)).close()
    log = RunLog(tmp_path / "run.mcap")
    states = [json.loads(m.data) for m in log.messages(["/can/node1/JointState"])]
    assert len(states) == 20
    assert states[7] == protocol.database.get_message_by_name("JointState_1").decode(
        protocol.joint_state(JointState(1, 0.007, 0.1, 0.2, 7, 1)).data, decode_choices=False)


def test_full_queue_counts_drops_and_logs_them(tmp_path, protocol):
    recorder = Recorder.open(tmp_path / "drops.mcap", protocol.source.text, queue_size=4)
    gate = threading.Event()
    ship = recorder._ship

    def stalled_ship(batch):          # the writer stalls on its first batch (a slow disk)
        gate.wait(10)
        ship(batch)

    recorder._ship = stalled_ship
    frames = cycle_frames(protocol, 40)
    for t, frame, direction in frames:
        recorder.on_frame(frame, direction, t / 1e9)     # must never block
    gate.set()
    stats = recorder.close()
    assert stats.dropped > 0
    assert stats.frames + stats.dropped == len(frames)
    log = RunLog(tmp_path / "drops.mcap")
    assert log.recording["dropped"] == stats.dropped
    assert any(kind == "recorder_drop" and str(stats.dropped) in message for _, kind, message in log.events())


def test_lossless_recorder_waits_between_cycles_instead_of_dropping(tmp_path, protocol):
    recorder = Recorder.open(tmp_path / "lossless.mcap", protocol.source.text, queue_size=32, lossless=True)
    gate = threading.Event()
    ship = recorder._ship

    def slow_ship(batch):             # the first batch waits: the queue fills up
        gate.wait(0.1)
        ship(batch)

    recorder._ship = slow_ship
    frames = cycle_frames(protocol, 30)
    record = CycleRecord(0, 0.0, True, Measurement((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
                         Reference((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), ControlOutput((0.1, 0.2), {"u1": [0.1, 0.2]}),
                         (0.1, 0.2))
    for t, frame, direction in frames:
        recorder.on_frame(frame, direction, t / 1e9)      # frames never wait...
        if frame.arbitration_id == 0x202:
            recorder.on_cycle(record)                     # ...the end of a cycle may
    stats = recorder.close()
    assert (stats.frames, stats.cycles, stats.dropped) == (len(frames), 30, 0)
    assert stats.waits > 0


def _cycle_record() -> CycleRecord:
    return CycleRecord(0, 0.0, True, Measurement((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
                       Reference((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)), ControlOutput((0.1, 0.2), {"u1": [0.1, 0.2]}),
                       (0.1, 0.2))


@pytest.mark.parametrize("lossless", [False, True])
def test_a_wall_clock_recorder_ships_after_every_second_cycle_not_on_its_timer(tmp_path, protocol, lossless):
    """Realtime: the shipper works in the slack after a cycle's commands, not when its timer falls
    (which may be a SYNC). Simulated time keeps the timer: there the loop has no slack."""
    recorder = Recorder.open(tmp_path / "paced.mcap", protocol.source.text, lossless=lossless, ship_interval=30.0)
    shipped = []
    ship = recorder._ship
    recorder._ship = lambda batch: (shipped.append(len(batch)), ship(batch))
    try:
        time.sleep(0.2)                    # the shipper is waiting on its (long) timer
        frames = cycle_frames(protocol, 2)
        recorder.on_frame(*frames[0][1:], frames[0][0] / 1e9)
        recorder.on_cycle(_cycle_record())
        time.sleep(0.3)
        assert shipped == []               # one cycle: not yet
        recorder.on_cycle(_cycle_record())
        deadline = time.monotonic() + 10
        while not shipped and time.monotonic() < deadline and not lossless:
            time.sleep(0.01)
        if lossless:
            time.sleep(0.3)
            assert shipped == []
        else:
            assert shipped == [3]          # the frame and both cycles, at the second cycle's end
    finally:
        stats = recorder.close()
    assert (stats.frames, stats.cycles, stats.dropped) == (1, 2, 0)


def test_writer_process_failure_is_reported_not_raised(tmp_path, protocol):
    recorder = record(tmp_path / "fail.mcap", protocol, cycle_frames(protocol, 5))
    time.sleep(0.1)
    recorder.process.kill()                            # the log writer dies mid-run
    recorder.process.wait(5)
    for t, frame, direction in cycle_frames(protocol, 50, start_ns=10**9):
        recorder.on_frame(frame, direction, t / 1e9)   # the run goes on
    time.sleep(0.1)
    stats = recorder.close()
    assert stats.error and "log-writer process" in stats.error
    assert RunLog(tmp_path / "fail.mcap").cut_short   # what it had flushed is still readable


def test_unwritable_log_fails_before_the_run(tmp_path, protocol):
    with pytest.raises(LogFileError, match="cannot record"):
        Recorder.open("/dev/full", protocol.source.text)
    (tmp_path / "dir.mcap").mkdir()
    with pytest.raises(LogFileError, match="cannot"):
        Recorder.open(tmp_path / "dir.mcap", protocol.source.text)


# ---- cut short, damaged, garbage ---------------------------------------------------------
@pytest.fixture
def chunked_log(tmp_path, protocol):
    """A complete log in many small chunks, and its frames."""
    path = tmp_path / "chunked.mcap"
    frames = cycle_frames(protocol, 400)
    record(path, protocol, frames, chunk_size=4096).close()
    return path, [(t, f.arbitration_id, f.data) for t, f, _ in frames]


def test_truncated_logs_read_up_to_the_last_complete_chunk(tmp_path, chunked_log):
    path, frames = chunked_log
    data = path.read_bytes()
    # The footer (before the closing magic) holds where the summary starts, i.e. where data ends.
    summary_start = struct.unpack("<Q", data[-8 - 20:-8 - 12])[0]
    counts = []
    for fraction in (0.15, 0.4, 0.7, 0.97):
        cut = tmp_path / f"cut{fraction}.mcap"
        cut.write_bytes(data[:int(summary_start * fraction)])
        log = RunLog(cut)
        assert log.cut_short and "cut short" in log.problem
        assert log.recording is None              # the end record is gone...
        assert log.run is not None and log.attachments      # ...the start is not
        got = [(r.log_time, r.arbitration_id, r.data) for r in log.raw_frames()]
        assert got == frames[:len(got)]
        counts.append(len(got))
    assert 0 < counts[0] < counts[1] < counts[2] < counts[3] < len(frames)


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an MCAP file."""
    out, offset = [], 8
    while offset + 9 <= len(data) - 8:
        opcode, length = data[offset], struct.unpack_from("<Q", data, offset + 1)[0]
        out.append((offset, opcode, length))
        offset += 9 + length
    return out


def test_damaged_chunk_stops_reading_there(tmp_path, chunked_log):
    path, frames = chunked_log
    data = bytearray(path.read_bytes())
    chunks = [offset for offset, opcode, _ in records(bytes(data)) if opcode == 0x06]   # MCAP Chunk
    middle = chunks[len(chunks) // 2] + 9 + 60       # inside the compressed records
    data[middle:middle + 64] = bytes(64)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    log = RunLog(damaged)
    got = [(r.log_time, r.arbitration_id, r.data) for r in log.raw_frames()]
    assert log.problem and ("damaged" in log.problem or "cut short" in log.problem)
    assert 0 < len(got) < len(frames) and got == frames[:len(got)]


@pytest.mark.parametrize("content", [b"", b"hello, not a log\n" * 40, bytes(random.Random(4).randbytes(5000)),
                                     b"\x89MCAP0\r\n" + bytes(random.Random(5).randbytes(300))])
def test_garbage_is_a_clear_error(tmp_path, content):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFileError):
        log = RunLog(path)
        list(log.raw_frames())
        if log.problem is None:
            pytest.fail("garbage read as a valid log")
        raise LogFileError(log.problem)


@pytest.mark.parametrize("command", ["report", "resim", "replay"])
def test_cli_on_garbage_prints_one_line_and_exits_2(tmp_path, command):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(b"definitely not MCAP" * 10)
    extra = ["--bus", "virtual:garbage"] if command == "replay" else []
    result = cli(command, str(path), *extra)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().count("\n") == 0 and "not an MCAP file" in result.stderr


def test_missing_log_is_a_clear_error(tmp_path):
    result = cli("report", str(tmp_path / "nothing.mcap"))
    assert result.returncode == 2 and "not found" in result.stderr


# ---- frame statistics and cycles ---------------------------------------------------------
def raws(protocol, frames):
    return [raw_frame.from_frame(f, d, t, "b", "unknown") for t, f, d in frames]


def test_frame_statistics_count_rates_gaps_and_errors(protocol):
    frames = cycle_frames(protocol, 100)
    frames = [x for x in frames if not (x[1].arbitration_id == 0x181 and x[0] // 1_000_000 == 50)]  # lose one
    bad_crc = protocol.command(1, 0.1, CommandMode.TORQUE, 3)
    frames.append((200_000_000, Frame(bad_crc.arbitration_id, bad_crc.data[:3] + bytes([bad_crc.data[3] ^ 1])), "tx"))
    frames.append((201_000_000, Frame(0x182, b"\x00\x01"), "rx"))          # bad length
    frames.append((202_000_000, Frame(0x555, b"\x01"), "rx"))              # not in the DBC
    stats = {s.arbitration_id: s for s in frame_statistics(raws(protocol, frames),
                                                           FrameDecoder(protocol.database)).ids}
    sync = stats[0x080]
    assert sync.count == 100 and sync.counter_errors == 0
    assert sync.rate_hz == pytest.approx(1000.0) and sync.max_gap == 1_000_000
    state = stats[0x181]
    assert state.count == 99 and state.counter_errors == 1 and state.max_gap == 2_000_000
    assert stats[0x201].crc_errors == 1 and stats[0x201].counter_errors == 1
    assert stats[0x182].bad_length == 1
    assert stats[0x555].sender == "unknown" and stats[0x555].name == "0x555"


def test_sync_counter_wraps_240_to_1(protocol):
    frames = [(k * 1_000_000, protocol.sync(k % 240 + 1), "tx") for k in range(500)]
    (sync,) = frame_statistics(raws(protocol, frames), FrameDecoder(protocol.database)).ids
    assert sync.counter_errors == 0


def test_bus_cycles_skip_preflight_and_keep_safe_stop_apart(protocol):
    preflight = [(0, protocol.sync(1), "tx"),
                 (10, protocol.joint_state(JointState(1, 9.0, 0, 0, 0, 0)), "rx"),
                 (20, protocol.joint_state(JointState(2, 9.0, 0, 0, 0, 0)), "rx")]
    run = cycle_frames(protocol, 3, start_ns=1_000)
    stop = [(9_000_000, protocol.command(1, 0.0, CommandMode.IDLE, 5), "tx"),
            (9_000_100, protocol.command(2, 0.0, CommandMode.IDLE, 5), "tx")]
    cycles = list(bus_cycles(raws(protocol, preflight + run + stop), protocol))
    assert [c.index for c in cycles] == [0, 1, 2]
    assert all(set(c.states) == {1, 2} and set(c.commands) == {1, 2} for c in cycles)
    assert cycles[1].states[1].position == pytest.approx(0.001)
    assert [m.mode for _, m in cycles[-1].other_commands] == [CommandMode.IDLE, CommandMode.IDLE]


def test_log_written_by_the_recorder_names_its_raw_topic(tmp_path, protocol):
    record(tmp_path / "a.mcap", protocol, cycle_frames(protocol, 2)).close()
    log = RunLog(tmp_path / "a.mcap")
    assert log.topics()[RAW_TOPIC] == 11 and RECORDING_METADATA in log.metadata
