"""The recorder: a FrameTap and SessionObserver that never blocks a realtime control loop.

The control thread only appends small tuples to a bounded deque (one C call under the GIL, no
lock: a `queue.Queue` put and get cost ~3 µs of the control process a frame). A shipper thread
drains the queue and hands the batch to the log-writer process (`log_process`), which does the
decoding, JSON and MCAP work on its own interpreter and flushes a complete chunk every
`flush_interval`, so a killed run loses at most that much.

When the shipper works matters in a realtime run: it shares the control loop's interpreter, and
what it does under the GIL (building cycle payloads, pickling) the loop waits for. Woken by a
timer it lands anywhere in the period, a SYNC included (a 20 ms batch held the GIL ~0.7 ms);
so in wall-clock runs the end of every SHIP_EVERY_CYCLES-th cycle wakes it: it ships a small
batch in the slack after the commands, before the next SYNC. The timer (`ship_interval`) stays
for runs without cycles (passive recording) and as the fallback.

A full queue drops the item and counts it; drops are logged as events and in the end record.
Frames are never waited for: they are put from inside the cycle, where the session's feedback
deadline runs. In simulated time (`lossless=True`: lockstep and direct runs, where waiting only
slows the run down) the end of each cycle (on_cycle: commands sent, next SYNC not yet) waits
while the queue is above its high-water mark until the shipper has drained it to half, at most
LOSSLESS_WAIT, and counts the waits; so those runs do not drop. In wall-clock time (realtime
runs, passive recording) nothing ever waits.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mus_hil.errors import LogFileError
from mus_hil.protocol.messages import Frame
from mus_hil.recording.format.internals import cycle_payload, cycle_schema, snapshot
from mus_hil.recording.format.log_writer import DEFAULT_CHUNK_SIZE
from mus_hil.recording.format.raw_frame import RawFrame
from mus_hil.recording.live.log_process import pack, read_message
from mus_hil.recording.live.log_sink import CYCLE, DROPS, EVENT, FRAME, RAW

# Assumption: 2^16 queued items is ~6 s of a 2-joint 1 kHz run (about 11 items per cycle) if the
# writer stalls completely (slow disk), at ~10 MB of memory.
DEFAULT_QUEUE_SIZE = 65536
DEFAULT_FLUSH_INTERVAL = 1.0      # s: the most a SIGKILL can lose -- assumption
SHIP_INTERVAL = 0.02              # s: the shipper wakes 50 times a second, not once per frame
# Wall-clock runs: the shipper wakes after every 2nd cycle (~22 items of a 2-joint run, ~0.1 ms of
# its work in the slack of the period) -- assumption, measured on the reference machine.
SHIP_EVERY_CYCLES = 2
MAX_BATCH = 1024                  # items per message to the writer: each pickle holds the GIL < ~1 ms
# s: the longest a lossless run waits between two cycles; well under the simulated firmware's
# 1 s idle watchdog, which a longer stall of the loop would trip.
LOSSLESS_WAIT = 0.25
_STOP = object()


@dataclass
class RecordingStats:
    path: str = ""
    frames: int = 0
    decoded: int = 0
    undecodable: int = 0          # id in the DBC but the data does not fit the message
    unknown_ids: int = 0          # id not in the DBC: raw frame only
    cycles: int = 0
    events: int = 0
    dropped: int = 0              # queue full: never written
    waits: int = 0                # lossless mode: the loop waited for the writer (simulated time only)
    error: str | None = None      # the writer failed (e.g. disk full); what came after is lost

    def summary(self) -> str:
        if self.path:
            text = (f"recorded {self.path}: {self.frames} frames, {self.cycles} controller cycles, "
                    f"{self.dropped} dropped")
        else:
            text = f"live view: {self.frames} frames, {self.cycles} controller cycles published, {self.dropped} dropped"
        if self.waits:
            text += f" (the run waited {self.waits} times for the log writer: frame gaps, not lost data)"
        if self.error:
            text += f"; RECORDING FAILED: {self.error}"
        return text


class Recorder:
    """Records one run or one bus into one MCAP file. Use `Recorder.open(...)`, then `close()`."""

    def __init__(self, process: subprocess.Popen, path: str, *, queue_size: int, lossless: bool,
                 ship_interval: float, clock: Callable[[], float], live_url: str | None = None) -> None:
        self.process = process
        self.path = path
        self.live_url = live_url          # where the live view serves (None: no live view)
        self.lossless = lossless
        self.ship_interval = ship_interval
        self._cycles_unshipped = 0
        self.clock = clock
        self.stats = RecordingStats(path=path)
        self.accepted = 0                 # items queued (each will be written unless the writer fails)
        self._queue: deque = deque()
        self._queue_size = queue_size
        # Room above the high-water mark for the frames of several cycles (~11 items each).
        self._high_water = queue_size - min(4096, max(1, queue_size // 4))
        self._low_water = queue_size // 2
        self._last_time: float | None = None
        self._schema_sent = False
        self._shipped_drops = 0
        self._closed = False
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._ship_loop, name="mcap-recorder", daemon=True)

    @classmethod
    def open(cls, path: Path | str | None, dbc_text: str | None, *, bus: str = "",
             attachments: list[tuple[str, str, bytes]] = (), run_metadata: dict | None = None,
             compression: str = "zstd", chunk_size: int = DEFAULT_CHUNK_SIZE,
             flush_interval: float = DEFAULT_FLUSH_INTERVAL, queue_size: int = DEFAULT_QUEUE_SIZE,
             lossless: bool = False, ship_interval: float = SHIP_INTERVAL,
             clock: Callable[[], float] = time.time, live=None) -> Recorder:
        """Start the log-writer process and have it create the file (attachments and run metadata
        first) and/or start the live view (`live`: a LiveOptions). A file that cannot be created
        or a port that cannot be served is a LogFileError here, before any run starts."""
        process = subprocess.Popen([sys.executable, "-m", "mus_hil.recording.live.log_process"],
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        config = {"path": None if path is None else str(path), "live": live, "bus": bus, "dbc_text": dbc_text,
                  "attachments": list(attachments),
                  "run_metadata": run_metadata, "compression": compression, "chunk_size": chunk_size,
                  "flush_interval": flush_interval}
        try:
            process.stdin.write(pack(("open", config)))
            process.stdin.flush()
            reply = read_message(process.stdout)
        except OSError:
            reply = None
        if reply is None or reply[0] != "ready":
            cls._reap(process)
            detail = reply[1] if reply else "the log-writer process did not start"
            if detail.startswith(("cannot serve", "--live")):
                raise LogFileError(detail)
            raise LogFileError(f"cannot record to {path}: {detail}" if path is not None
                               else f"cannot start the live view: {detail}")
        recorder = cls(process, "" if path is None else str(path), queue_size=queue_size, lossless=lossless,
                       ship_interval=ship_interval, clock=clock, live_url=(reply[1] or {}).get("live_url"))
        recorder._thread.start()
        return recorder

    # ---- producer side: the control thread; cheap, and never waits inside a cycle ----
    def _put(self, item) -> None:
        # len() then append() is not atomic: two producer threads may overfill by an item, harmless
        if len(self._queue) >= self._queue_size:
            self.stats.dropped += 1
            return
        self._queue.append(item)
        self.accepted += 1

    def _let_the_writer_catch_up(self) -> None:
        """Lossless mode, between cycles: wait for the shipper to drain a nearly full queue."""
        if len(self._queue) <= self._high_water:
            return
        self.stats.waits += 1
        deadline = time.monotonic() + LOSSLESS_WAIT
        while len(self._queue) > self._low_water and time.monotonic() < deadline:
            time.sleep(0.002)

    def on_frame(self, frame: Frame, direction: str, timestamp: float) -> None:
        """FrameTap hook (TappedPort)."""
        self._last_time = timestamp
        self._put((FRAME, timestamp, frame[0], frame[1], direction))

    def on_raw(self, raw: RawFrame) -> None:
        """A frame already in log form (passive recording)."""
        self._last_time = raw.log_time / 1e9
        self._put((RAW, raw))

    def on_cycle(self, record) -> None:
        """SessionObserver hook: stamped with the time of the last frame, i.e. the tap's clock.
        Mutable internals (critic weights) are copied now; the rest is built on the shipper."""
        stamp = self._last_time if self._last_time is not None else self.clock()
        self._put((CYCLE, stamp, record, snapshot(record.output.internals)))
        if self.lossless:
            self._let_the_writer_catch_up()
            return
        self._cycles_unshipped += 1
        if self._cycles_unshipped >= SHIP_EVERY_CYCLES:     # the slack before the next SYNC
            self._cycles_unshipped = 0
            self._wake.set()

    def on_event(self, kind: str, message: str) -> None:
        stamp = self._last_time if self._last_time is not None else self.clock()
        self._put((EVENT, stamp, kind, message))

    # ---- shipper thread -----------------------------------------------------------------
    def _ship_loop(self) -> None:
        backlog = False
        while True:
            if not backlog:
                self._wake.wait(self.ship_interval)
                self._wake.clear()      # close() queues its stop before it sets: the drain finds it
            batch, stop = self._drain()
            if batch:
                self._ship(batch)
            if stop:
                return
            backlog = len(batch) >= MAX_BATCH

    def _drain(self) -> tuple[list, bool]:
        batch = []
        get = self._queue.popleft
        for _ in range(min(MAX_BATCH, len(self._queue))):
            item = get()
            if item is _STOP:
                return self._with_drops(batch), True
            if item[0] == CYCLE:
                _, stamp, record, internals = item
                schema = None
                if not self._schema_sent:       # the channel's schema follows the first cycle's keys
                    schema, self._schema_sent = cycle_schema(record, internals), True
                item = (CYCLE, stamp, cycle_payload(record, internals), schema)
            batch.append(item)
        return self._with_drops(batch), False

    def _with_drops(self, batch: list) -> list:
        dropped = self.stats.dropped
        if dropped != self._shipped_drops:
            self._shipped_drops = dropped
            stamp = self._last_time if self._last_time is not None else self.clock()
            batch.append((DROPS, stamp, dropped))
        return batch

    def _ship(self, batch: list) -> None:
        if self.stats.error is not None:
            return
        try:
            self.process.stdin.write(pack(("items", batch)))
            self.process.stdin.flush()
        except (OSError, ValueError) as exc:  # the writer process died: keep the run going
            self.stats.error = f"the log-writer process failed ({exc})"

    # ---- closing ------------------------------------------------------------------------
    def close(self, result: dict | None = None) -> RecordingStats:
        """Ship what is queued, then have the writer finish the file: a complete log."""
        if self._closed:
            return self.stats
        self._closed = True
        self._queue.append(_STOP)         # past the size limit: the run is over
        self._wake.set()
        self._thread.join()
        reply = None
        if self.stats.error is None:
            try:
                producer = {"dropped": self.stats.dropped, "waits": self.stats.waits}
                self.process.stdin.write(pack(("close", result, producer)))
                self.process.stdin.flush()
                reply = read_message(self.process.stdout)
            except OSError as exc:
                self.stats.error = f"the log-writer process failed ({exc})"
        self._reap(self.process)
        if reply is not None and reply[0] == "closed":
            counts = reply[1]
            for name in ("frames", "decoded", "undecodable", "unknown_ids", "cycles", "events"):
                setattr(self.stats, name, counts.get(name, 0))
            self.stats.error = self.stats.error or counts.get("error")
        elif self.stats.error is None:
            self.stats.error = "the log-writer process ended without finishing the file"
        return self.stats

    @staticmethod
    def _reap(process: subprocess.Popen) -> None:
        for stream in (process.stdin, process.stdout):
            try:
                stream.close()
            except OSError:
                pass
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5)
