"""The recorder: a FrameTap and SessionObserver that never blocks the control loop.

The control thread only puts small tuples on a bounded queue (put_nowait; a full queue counts a
drop instead of waiting). A writer thread decodes, encodes JSON and writes MCAP, flushing a
complete chunk every `flush_interval` so a killed process loses at most that much.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from mus_hil.protocol.messages import Frame
from mus_hil.recording import raw_frame
from mus_hil.recording.decoding import FrameDecoder
from mus_hil.recording.frame_logging import FrameChannels, FrameCounts
from mus_hil.recording.internals import cycle_payload, cycle_schema, snapshot
from mus_hil.recording.layout import (
    EVENTS_SCHEMA_NAME, EVENTS_TOPIC, INTERNALS_SCHEMA_NAME, INTERNALS_TOPIC, RECORDING_METADATA, RESULT_METADATA,
    RUN_METADATA)
from mus_hil.recording.log_writer import DEFAULT_CHUNK_SIZE, LogWriter, to_json
from mus_hil.recording.raw_frame import RawFrame

# Assumption: 2^16 queued items is ~6 s of a 2-joint 1 kHz run (about 11 items per cycle) if the
# writer stalls completely (slow disk), at ~10 MB of memory.
DEFAULT_QUEUE_SIZE = 65536
DEFAULT_FLUSH_INTERVAL = 1.0      # s: the most a SIGKILL can lose -- assumption

_FRAME, _RAW, _CYCLE, _EVENT = range(4)
_STOP = None

EVENT_SCHEMA = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "event",
                "type": "object", "properties": {"kind": {"type": "string"}, "message": {"type": "string"}},
                "required": ["kind", "message"]}


@dataclass
class RecordingStats(FrameCounts):
    path: str = ""
    cycles: int = 0
    events: int = 0
    dropped: int = 0              # queue full: never written
    error: str | None = None      # the writer failed (e.g. disk full); what came after is lost

    def summary(self) -> str:
        text = (f"recorded {self.path}: {self.frames} frames, {self.cycles} controller cycles, "
                f"{self.dropped} dropped")
        if self.error:
            text += f"; RECORDING FAILED: {self.error}"
        return text


class Recorder:
    """Records one run or one bus into one MCAP file. Use `Recorder.open(...)` then `close()`."""

    def __init__(self, writer: LogWriter, decoder: FrameDecoder, *, bus: str = "",
                 queue_size: int = DEFAULT_QUEUE_SIZE, flush_interval: float = DEFAULT_FLUSH_INTERVAL,
                 clock: Callable[[], float] = time.time) -> None:
        self.writer = writer
        self.decoder = decoder
        self.bus = bus
        self.flush_interval = flush_interval
        self.clock = clock
        self.stats = RecordingStats(path=writer.path)
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._last_time: float | None = None
        self._reported_drops = 0
        self.channels = FrameChannels(writer, decoder)
        self._internals_channel: int | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-recorder", daemon=True)
        self._closed = False

    @classmethod
    def open(cls, path: Path | str, decoder: FrameDecoder, *, bus: str = "",
             attachments: list[tuple[str, str, bytes]] = (), run_metadata: dict | None = None,
             compression: str = "zstd", chunk_size: int = DEFAULT_CHUNK_SIZE, **options) -> "Recorder":
        """Create the file, write attachments and run metadata first (so a cut-short log has them),
        and start the writer thread."""
        writer = LogWriter(path, compression=compression, chunk_size=chunk_size)
        now = time.time_ns()
        for name, media_type, data in attachments:
            writer.attach(name, media_type, data, now)
        if run_metadata is not None:
            writer.metadata(RUN_METADATA, run_metadata)
        writer.flush()
        recorder = cls(writer, decoder, bus=bus, **options)
        recorder._thread.start()
        return recorder

    # ---- producer side: called on the control thread; must stay cheap and never block ----
    def _put(self, item) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.stats.dropped += 1

    def on_frame(self, frame: Frame, direction: str, timestamp: float) -> None:
        """FrameTap hook (TappedPort)."""
        self._last_time = timestamp
        self._put((_FRAME, timestamp, frame, direction))

    def on_raw(self, raw: RawFrame) -> None:
        """A frame already in log form (passive recording, python-can listeners)."""
        self._last_time = raw.log_time / 1e9
        self._put((_RAW, raw))

    def on_cycle(self, record) -> None:
        """SessionObserver hook: stamped with the time of the last frame, i.e. the tap's clock."""
        stamp = self._last_time if self._last_time is not None else self.clock()
        self._put((_CYCLE, stamp, record, snapshot(record.output.internals)))

    def on_event(self, kind: str, message: str) -> None:
        stamp = self._last_time if self._last_time is not None else self.clock()
        self._put((_EVENT, stamp, kind, message))

    # ---- writer thread ------------------------------------------------------------------
    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval
        get = self._queue.get
        while True:
            try:
                item = get(timeout=max(0.0, next_flush - time.monotonic()))
            except queue.Empty:
                item = ()
            if item is _STOP:
                return
            if item and self.stats.error is None:
                try:
                    self._write(item)
                except Exception as exc:  # noqa: BLE001 - disk full etc.: stop writing, keep draining
                    self.stats.error = f"{type(exc).__name__}: {exc}"
            if time.monotonic() >= next_flush:
                next_flush = time.monotonic() + self.flush_interval
                if self.stats.error is None:
                    try:
                        self._note_drops()
                        self.writer.flush()
                    except Exception as exc:  # noqa: BLE001
                        self.stats.error = f"{type(exc).__name__}: {exc}"

    def _write(self, item) -> None:
        tag = item[0]
        if tag == _FRAME:
            _, timestamp, frame, direction = item
            log_time = round(timestamp * 1e9)
            self.channels.write(raw_frame.from_frame(frame, direction, log_time, self.bus, "unknown"))
        elif tag == _RAW:
            self.channels.write(item[1])
        elif tag == _CYCLE:
            _, timestamp, record, internals = item
            if self._internals_channel is None:      # schema from the first cycle: the law's own keys
                self._internals_channel = self.writer.channel(
                    INTERNALS_TOPIC, INTERNALS_SCHEMA_NAME, cycle_schema(record, internals))
            self._emit(self._internals_channel, round(timestamp * 1e9), to_json(cycle_payload(record, internals)))
            self.stats.cycles += 1
        else:
            _, timestamp, kind, message = item
            self._write_event(round(timestamp * 1e9), kind, message)

    def _emit(self, channel: int, log_time: int, payload: bytes) -> None:
        self.channels.emit(channel, log_time, payload)

    def _note_drops(self) -> None:
        """Drops go into the log as events too, when they happen: never silent."""
        dropped = self.stats.dropped
        if dropped != self._reported_drops:
            self._reported_drops = dropped
            stamp = round((self._last_time if self._last_time is not None else self.clock()) * 1e9)
            self._write_event(stamp, "recorder_drop", f"{dropped} items dropped so far: recorder queue full")

    def _write_event(self, log_time: int, kind: str, message: str) -> None:
        channel = self.writer.channel(EVENTS_TOPIC, EVENTS_SCHEMA_NAME, EVENT_SCHEMA)
        self._emit(channel, log_time, to_json({"kind": kind, "message": message}))
        self.stats.events += 1

    def _sync_counts(self) -> None:
        for name, value in self.channels.counts.__dict__.items():
            setattr(self.stats, name, value)

    # ---- closing ------------------------------------------------------------------------
    def close(self, result: dict | None = None) -> RecordingStats:
        """Drain the queue, write the end metadata and the summary: a complete file."""
        if self._closed:
            return self.stats
        self._closed = True
        self._queue.put(_STOP)            # blocking is fine here: the run is over
        self._thread.join()
        self._sync_counts()
        try:
            if self.stats.error is None:
                self._note_drops()
            if result is not None:
                self.writer.metadata(RESULT_METADATA, result, json_values=True)
            recording = asdict(self.stats)
            self.writer.metadata(RECORDING_METADATA, recording, json_values=True)
        except Exception as exc:  # noqa: BLE001 - still try to finish the file below
            self.stats.error = self.stats.error or f"{type(exc).__name__}: {exc}"
        try:
            self.writer.close()
        except Exception as exc:  # noqa: BLE001
            self.stats.error = self.stats.error or f"{type(exc).__name__}: {exc}"
        return self.stats
