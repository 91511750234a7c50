"""The only place python-can types appear: bus specs, opening buses, Frame <-> can.Message."""

from __future__ import annotations

import ipaddress
import socket
import sys
import threading
from collections.abc import Iterable
from copy import deepcopy
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

import can
from can.interfaces.virtual import VirtualBus

from mus_hil.errors import BusError, BusOpenError
from mus_hil.fault_injection import FaultInjectingBus, FaultSettings
from mus_hil.protocol.messages import EXTENDED_FLAG, REMOTE_FLAG, Frame


@dataclass(frozen=True)
class BusSpec:
    """`INTERFACE:CHANNEL[?key=value&...]`, e.g. `socketcan:can0?bitrate=1000000`."""

    interface: str
    channel: str
    options: dict[str, object] = field(default_factory=dict)
    text: str = ""
    host: str | None = None       # remote: the host the connection goes to (parsed once, no userinfo)

    def without_faults(self) -> BusSpec:
        """The same bus without fault-injection options (e.g. the simulator's side of a demo)."""
        options = {k: v for k, v in self.options.items() if k not in FAULT_OPTIONS}
        return BusSpec(self.interface, self.channel, options, self.text.split("?", 1)[0] + (
            "?" + "&".join(f"{k}={v}" for k, v in options.items()) if options else ""), self.host)

    @property
    def is_virtual(self) -> bool:
        """True when frames on this bus cannot reach a real arm."""
        if self.interface == "virtual":
            return True
        if self.interface == "socketcan":
            return self.channel.startswith("vcan")
        if self.interface == "remote":
            return _is_loopback(self.host)
        return False


def _is_loopback(host: str | None) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host or "").is_loopback
    except ValueError:
        return False


def _value(text: str) -> object:
    lowered = text.lower()
    if lowered in ("true", "yes", "on"):
        return True
    if lowered in ("false", "no", "off"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_bus_spec(text: str) -> BusSpec:
    """Parse a bus spec; raises BusOpenError with the expected form on anything else."""
    if ":" not in text:
        raise BusOpenError(f"bad bus spec {text!r}: expected INTERFACE:CHANNEL[?key=value&...], "
                           "e.g. virtual:demo, socketcan:vcan0, remote:ws://127.0.0.1:54701/")
    interface, rest = text.split(":", 1)
    channel, _, query = rest.partition("?")
    if not interface or not channel:
        raise BusOpenError(f"bad bus spec {text!r}: interface and channel are both required")
    if interface not in can.interfaces.VALID_INTERFACES:
        raise BusOpenError(f"unknown bus interface {interface!r} in {text!r}; "
                           f"known: {', '.join(sorted(can.interfaces.VALID_INTERFACES))}")
    pairs = parse_qsl(query, keep_blank_values=True)
    options = {k: _value(v) for k, v in pairs}
    if len(options) != len(pairs):
        twice = sorted({k for k, _ in pairs if sum(1 for key, _ in pairs if key == k) > 1})
        raise BusOpenError(f"bad bus spec {text!r}: option {twice[0]!r} given more than once")
    known = BUS_OPTIONS.get(interface)
    unknown = sorted(k for k in options if k not in FAULT_OPTIONS and known is not None and k not in known)
    if unknown:
        raise BusOpenError(f"unknown bus option {unknown[0]!r} in {text!r}; {interface} takes "
                           + ", ".join(sorted(known) + list(FAULT_OPTIONS)))
    if any(k in options for k in FAULT_OPTIONS):
        FaultSettings.from_options(options)     # a bad value fails here, before anything opens
    host = None
    if interface == "remote":
        channel, host = _remote_address(channel, text)
    return BusSpec(interface, channel, options, text, host)


def _remote_address(channel: str, text: str) -> tuple[str, str]:
    """The remote bus's URL rebuilt from its parsed parts (scheme, host, port, path), and its host:
    what the loopback check judges is exactly where the connection goes."""
    try:
        url = urlsplit(channel if "://" in channel else "ws://" + channel)
    except ValueError as exc:        # e.g. an unbalanced IPv6 bracket
        raise BusOpenError(f"bad bus spec {text!r}: not a ws://HOST:PORT/ address ({exc})") from None
    try:
        port = url.port
    except ValueError:
        raise BusOpenError(f"bad bus spec {text!r}: the port is not a number in 0..65535") from None
    if url.scheme not in ("ws", "wss"):
        raise BusOpenError(f"bad bus spec {text!r}: a remote bus is ws://HOST:PORT/ or wss://HOST:PORT/")
    if url.username is not None or url.password is not None or "@" in url.netloc:
        raise BusOpenError(f"bad bus spec {text!r}: no user name in a remote bus address (HOST:PORT only)")
    if not url.hostname:
        raise BusOpenError(f"bad bus spec {text!r}: the remote bus address has no host")
    host = url.hostname
    netloc = f"[{host}]" if ":" in host else host
    if port is not None:
        netloc += f":{port}"
    return f"{url.scheme}://{netloc}{url.path or '/'}", host


# Options consumed by the fault-injection wrapper rather than passed to python-can.
FAULT_OPTIONS = ("drop", "delay_ms", "duplicate", "reorder", "corrupt", "seed")
# python-can options each interface the project uses takes (a typo must not pass silently as an
# unused keyword); other interfaces get their options passed through unchecked.
_GENERAL_OPTIONS = frozenset({"bitrate", "data_bitrate", "fd"})      # python-can's own bus settings
BUS_OPTIONS: dict[str, frozenset[str]] = {
    "virtual": _GENERAL_OPTIONS | {"receive_own_messages", "rx_queue_size", "preserve_timestamps", "protocol"},
    "socketcan": _GENERAL_OPTIONS | {"receive_own_messages", "local_loopback", "ignore_rx_error_frames"},
    "remote": _GENERAL_OPTIONS | {"receive_own_messages"},
}


def receive_filters(ids: Iterable[int]) -> list[dict[str, int | bool]]:
    """python-can `can_filters` passing exactly these standard (11-bit) ids. SocketCAN applies
    them in the kernel (foreign frames never reach Python; error frames still do, through their
    own mask); other interfaces filter in python-can, the remote one in the bridge's server."""
    return [{"can_id": i, "can_mask": STANDARD_ID_MASK, "extended": False} for i in sorted(ids)]


STANDARD_ID_MASK = 0x7FF


def open_bus(spec: BusSpec | str, *, receive_own_messages: bool = False,
             receive_ids: Iterable[int] | None = None) -> can.BusABC:
    """Open a python-can bus with explicit arguments only (no python-can config files).
    `receive_ids`: receive only these standard ids (None: everything, e.g. a passive recorder)."""
    if isinstance(spec, str):
        spec = parse_bus_spec(spec)
    faults = FaultSettings.from_options(spec.options) if any(k in spec.options for k in FAULT_OPTIONS) else None
    kwargs = {k: v for k, v in spec.options.items() if k not in FAULT_OPTIONS}
    if receive_own_messages:
        kwargs["receive_own_messages"] = True
    if receive_ids is not None:
        kwargs["can_filters"] = receive_filters(receive_ids)
    try:
        bus = can.Bus(interface=spec.interface, channel=spec.channel, ignore_config=True, **kwargs)
    except Exception as exc:  # backends raise OSError, CanError, ImportError, ValueError...
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BusOpenError(f"cannot open bus {spec.text!r}: {detail}") from None
    if receive_ids is not None:
        drain_unfiltered(bus)
    if faults is not None:
        bus = FaultInjectingBus(bus, faults)
    return bus


def _can_socket(bus: can.BusABC) -> socket.socket | None:
    """The bus's SocketCAN socket, None where it has none."""
    sock = getattr(bus, "socket", None)
    if not isinstance(sock, socket.socket) or sock.family != getattr(socket, "AF_CAN", None):
        return None
    return sock


def drain_unfiltered(bus: can.BusABC) -> int:
    """Discard what a SocketCAN socket took in before its kernel filters applied: python-can binds
    the socket first and sets the filters after, so a busy bus's foreign frames can slip in between.
    Returns how many frames were discarded (0 where the bus has no socket)."""
    sock = _can_socket(bus)
    if sock is None:
        return 0
    discarded = 0
    timeout = sock.gettimeout()
    sock.setblocking(False)
    try:
        while True:
            try:
                sock.recv(128)
            except OSError:             # BlockingIOError: the queue is empty
                break
            discarded += 1
    finally:
        sock.settimeout(timeout)
    return discarded


# SO_RCVBUFFORCE (Linux, CAP_NET_ADMIN): past net.core.rmem_max; Python's socket module lacks it.
_SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33 if sys.platform == "linux" else None)


def enlarge_receive_buffer(bus: can.BusABC, size: int = 16 << 20) -> int | None:
    """Ask the kernel for a larger receive queue on a SocketCAN bus: a socket whose queue
    overflows loses frames silently, so a reader that may fall behind for a moment (a passive
    recorder) rides it out. Returns the queue size granted, None where the bus has no socket."""
    sock = _can_socket(bus)
    if sock is None:
        return None
    for option in (_SO_RCVBUFFORCE, socket.SO_RCVBUF):     # the second is capped at rmem_max
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, size)
            break
        except OSError:
            continue
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def reported_bus_state(bus: can.BusABC) -> str | None:
    """bus.state where the interface really reports it (the base class always says ACTIVE)."""
    if type(bus).state is can.BusABC.state:
        return None
    try:
        return bus.state.name
    except (NotImplementedError, AttributeError, can.CanError):
        return None


class OutgoingMessage(can.Message):
    """A can.Message whose deep copy costs what building one does. python-can's virtual bus
    deep-copies every message it delivers, and `copy.deepcopy` of the data bytearray goes through
    copy's generic reduce path: 6.5 against 2.3 µs a frame (measured side by side). The copy is
    the same: a new plain Message, every field equal, its data a bytearray of its own."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict | None) -> can.Message:
        channel = self.channel
        return can.Message(
            timestamp=self.timestamp, arbitration_id=self.arbitration_id, is_extended_id=self.is_extended_id,
            is_remote_frame=self.is_remote_frame, is_error_frame=self.is_error_frame,
            channel=channel if channel is None or type(channel) in (str, int) else deepcopy(channel, memo),
            dlc=self.dlc, data=bytearray(self.data), is_fd=self.is_fd, is_rx=self.is_rx,
            bitrate_switch=self.bitrate_switch, error_state_indicator=self.error_state_indicator, check=False)


def to_message(frame: Frame) -> can.Message:
    return OutgoingMessage(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False,
                           check=False)


# SocketCAN error-frame class bit (linux/can/error.h): the controller went bus-off.
CAN_ERR_BUSOFF = 0x40


class BusPort:
    """A Port over a python-can bus: send/recv Frames. Error frames are skipped (and counted);
    remote frames (flagged REMOTE_FLAG, counted) and extended ids are passed as frames that the
    protocol layer does not know. A bus that
    fails (send refused, bus-off error frame, connection lost, interface down) raises BusError,
    naming the bus when `name` (its spec) is given."""

    def __init__(self, bus: can.BusABC, name: str | None = None) -> None:
        self.bus = bus
        self.name = name or str(getattr(bus, "channel_info", "") or "the bus")
        self._on = f" on {name}" if name else ""
        self.error_frames = 0
        self.remote_frames = 0
        # SocketCAN's send_periodic is the kernel's broadcast manager: timed without Python.
        self.periodic_in_kernel = type(bus).__name__ == "SocketcanBus"
        # python-can's virtual bus hands a bus its own frames only when asked to (its periodic tasks
        # send through the bus itself): without that, every frame on the controller's ids is another
        # sender's, and the own frames need not be remembered. Other buses may echo (SocketCAN
        # brings back what its broadcast manager sends).
        if isinstance(bus, VirtualBus) and not bus.receive_own_messages:
            self.echoes = False

    def start_periodic(self, frames: list[Frame], period: float):
        """Send `frames` one per `period`, cycling, until the returned task's stop() (or shutdown)."""
        return self.bus.send_periodic([to_message(f) for f in frames], period)

    def send(self, frame: Frame) -> None:
        try:
            self.bus.send(to_message(frame))
        except (can.CanError, OSError) as exc:
            raise BusError(f"send of 0x{frame.arbitration_id:03X}{self._on} failed: {_first_line(exc)}") from None

    def recv(self, timeout: float | None) -> Frame | None:
        try:
            message = self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:
            raise BusError(f"receive{self._on} failed: {_first_line(exc)}") from None
        except Exception as exc:  # e.g. can_remote's WebsocketClosed: the bridge went away
            if type(exc).__module__.split(".")[0] != "can_remote":
                raise
            raise BusError(f"connection to the bus{self._on} lost: {_first_line(exc)}") from None
        if message is None:
            return None
        if message.is_error_frame:
            if message.arbitration_id & CAN_ERR_BUSOFF:
                raise BusError(f"the CAN controller reported bus-off (error frame){self._on}")
            self.error_frames += 1
            return Frame(-1, bytes(message.data), message.timestamp)
        arbitration_id = message.arbitration_id | (EXTENDED_FLAG if message.is_extended_id else 0)
        if message.is_remote_frame:
            self.remote_frames += 1
            return Frame(arbitration_id | REMOTE_FLAG, b"", message.timestamp)
        return Frame(arbitration_id, bytes(message.data), message.timestamp)

    def close(self) -> None:
        self.bus.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# How long closing a bus may take before the connection is abandoned: a peer that stopped
# answering (a stalled bridge) would otherwise hold the close handshake for as long as it is
# stopped -- assumption (a healthy close takes milliseconds).
SHUTDOWN_BOUND_S = 0.25


def shutdown_quietly(bus: can.BusABC, bound: float = SHUTDOWN_BOUND_S) -> str | None:
    """Shut a bus down even when its connection is already gone (e.g. the bridge died: the
    remote backend's close raises) or hangs (the bridge is stopped: its close waits for an
    answer), within `bound` seconds; returns what went wrong, if anything. Used on the way out,
    where a second error must not hide the first or the run's result."""
    problems: list[str] = []

    def close() -> None:
        try:
            bus.shutdown()
        except Exception as exc:  # any backend, any failure: the bus is being abandoned anyway
            problems.append(_first_line(exc))

    closer = threading.Thread(target=close, name="bus-shutdown", daemon=True)
    closer.start()
    closer.join(bound)
    if closer.is_alive():
        _abandon_connection(bus)        # wakes the close out of its wait on the peer
        closer.join(bound)
        problems.insert(0, f"the bus did not close within {bound:g} s: connection abandoned")
    if problems:
        for layer in (bus, getattr(bus, "bus", None)):
            if isinstance(layer, can.BusABC) and not layer._is_shutdown:
                can.BusABC.shutdown(layer)      # the base class's part: periodic tasks, the flag
        return "; ".join(problems)
    return None


def _abandon_connection(bus: can.BusABC) -> None:
    """Shut the socket under a bus (and under a wrapper's bus) in both directions."""
    for layer in (bus, getattr(bus, "bus", None)):
        sock = getattr(layer, "socket", None)
        if isinstance(sock, socket.socket):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
