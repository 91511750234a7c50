"""The protocol: typed values <-> frames through the DBC. Pure, no bus."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cantools
from cantools.database import Database, Message

from mus_hil.errors import CrcError, DlcError, ProtocolError, UnknownFrameError
from mus_hil.protocol import definition as d
from mus_hil.protocol.crc import command_crc
from mus_hil.protocol.messages import (
    Emcy, Frame, Heartbeat, JointCommand, JointState, JointStatus, Nmt, NmtCommand, Sync)

DBC_NAME = "mus_joint.dbc"

# The signals each message kind must carry (the codec functions below use these names).
_ORDER = {
    "NMT": ("Command", "NodeId"),
    "SYNC": ("Counter",),
    "EMCY": ("ErrorCode", "ErrorRegister", "FaultCode", "Detail"),
    "JointState": ("Position", "Velocity", "JointTorque", "Counter", "Status"),
    "JointCommand": ("Torque", "Mode", "Counter", "CRC"),
    "JointStatus": ("MotorCurrent", "Temperature", "SupplyVoltage", "FaultBits", "ProtocolVersion"),
    "Heartbeat": ("State",),
}
_SPECS = {spec.name: spec for spec in d.MESSAGES}


def default_dbc_path() -> Path:
    """The DBC shipped in the wheel (mus_hil/dbc), or the checkout's dbc/ in a source tree."""
    packaged = resources.files("mus_hil") / "dbc" / DBC_NAME
    if packaged.is_file():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[2] / "dbc" / DBC_NAME


@dataclass(frozen=True)
class DbcSource:
    path: str
    text: str
    sha256: str


def load_dbc_text(path: Path | str | None = None) -> DbcSource:
    """Read a DBC file; a missing or unreadable file is a ProtocolError."""
    path = Path(path) if path is not None else default_dbc_path()
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProtocolError(f"DBC file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"cannot read DBC file {path}: {exc}") from None
    return DbcSource(str(path), text, hashlib.sha256(text.encode()).hexdigest())


class Protocol:
    """Encoders and decoders for one rig's node ids, compiled from a DBC."""

    def __init__(self, database: Database, node_ids: tuple[int, ...], source: DbcSource | None = None):
        self.database = database
        self.node_ids = tuple(node_ids)
        self.source = source
        self._codecs: dict[tuple[str, int | None], Message] = {}
        self._by_id: dict[int, tuple[str, int | None, Message]] = {}
        missing = []
        for spec in d.MESSAGES:
            for node_id in (self.node_ids if spec.per_node else (None,)):
                name = d.message_name(spec, node_id)
                codec = self._compile(name, spec, node_id, missing)
                if codec is not None:
                    self._codecs[(spec.name, node_id)] = codec
                    self._by_id[codec.frame_id] = (spec.name, node_id, codec)
        if missing:
            where = source.path if source else "the DBC"
            raise ProtocolError(f"{where} lacks what protocol v{d.PROTOCOL_VERSION} needs: "
                                + "; ".join(missing[:4]) + (" ..." if len(missing) > 4 else ""))
        self._command = {n: self._codecs[("JointCommand", n)] for n in self.node_ids}

    def _compile(self, name, spec, node_id, missing) -> Message | None:
        try:
            message = self.database.get_message_by_name(name)
        except KeyError:
            missing.append(f"message {name}")
            return None
        expected_id = spec.base_id + (node_id or 0)
        if message.frame_id != expected_id or message.is_extended_frame:
            missing.append(f"{name} must have standard id 0x{expected_id:03X}")
            return None
        if message.length != spec.length:
            missing.append(f"{name} must be {spec.length} bytes")
            return None
        names = {s.name for s in message.signals}
        absent = [s for s in _ORDER[spec.name] if s not in names]
        if absent:
            missing.append(f"{name} lacks signal(s) {', '.join(absent)}")
            return None
        return message

    @classmethod
    def load(cls, path: Path | str | None = None, node_ids: tuple[int, ...] = (1, 2)) -> "Protocol":
        """Load and validate a DBC file (the packaged one by default)."""
        source = load_dbc_text(path)
        try:
            database = cantools.database.load_string(source.text, database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises several unrelated types for bad input
            first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ProtocolError(f"malformed DBC {source.path}: {first_line[:200]}") from None
        return cls(database, node_ids, source)

    # ---- encoding (cantools, strict: an out-of-range value is an error, never clipped) ----
    def nmt(self, command: NmtCommand, node_id: int = 0) -> Frame:
        return self._encode(("NMT", None), {"Command": int(command), "NodeId": node_id})

    def sync(self, counter: int) -> Frame:
        return self._encode(("SYNC", None), {"Counter": counter})

    def command(self, node_id: int, torque: float, mode: int, counter: int) -> Frame:
        """RPDO1 with alive counter and CRC-8 (over the COB-ID and bytes 0..2)."""
        message = self._command[node_id]
        body = message.encode({"Torque": torque, "Mode": mode, "Counter": counter & 0xF, "CRC": 0},
                              strict=True)[:3]
        return Frame(message.frame_id, body + bytes((command_crc(message.frame_id, body),)))

    def joint_state(self, state: JointState) -> Frame:
        return self._encode(("JointState", state.node_id), {
            "Position": state.position, "Velocity": state.velocity,
            "JointTorque": state.joint_torque, "Counter": state.counter & 0xF, "Status": state.status})

    def joint_status(self, status: JointStatus) -> Frame:
        return self._encode(("JointStatus", status.node_id), {
            "MotorCurrent": status.motor_current, "Temperature": status.temperature,
            "SupplyVoltage": status.supply_voltage, "FaultBits": status.fault_bits,
            "ProtocolVersion": status.protocol_version})

    def heartbeat(self, node_id: int, state: int) -> Frame:
        return self._encode(("Heartbeat", node_id), {"State": int(state)})

    def emcy(self, emcy: Emcy) -> Frame:
        return self._encode(("EMCY", emcy.node_id), {
            "ErrorCode": emcy.error_code, "ErrorRegister": emcy.error_register,
            "FaultCode": emcy.fault_code, "Detail": emcy.detail})

    def _encode(self, key: tuple[str, int | None], values: dict) -> Frame:
        message = self._codecs[key]
        return Frame(message.frame_id, message.encode(values, strict=True))

    # ---- decoding ------------------------------------------------------------------------
    def kind_of(self, arbitration_id: int) -> tuple[str, int | None] | None:
        """(message kind, node id) for a known id, else None."""
        entry = self._by_id.get(arbitration_id)
        return (entry[0], entry[1]) if entry else None

    def decode(self, arbitration_id: int, data: bytes):
        """Frame -> typed value. Raises UnknownFrameError, DlcError or CrcError (all FrameError)."""
        entry = self._by_id.get(arbitration_id)
        if entry is None:
            raise UnknownFrameError(f"unknown id 0x{arbitration_id:03X}")
        kind, node_id, message = entry
        if len(data) != message.length:
            raise DlcError(f"{message.name}: {len(data)} data bytes, expected {message.length}")
        v = message.decode(data, decode_choices=False)
        if kind == "JointState":
            return JointState(node_id, v["Position"], v["Velocity"], v["JointTorque"],
                              v["Counter"], v["Status"])
        if kind == "JointCommand":
            if v["CRC"] != command_crc(arbitration_id, data[:3]):
                raise CrcError(f"{message.name}: CRC mismatch")
            return JointCommand(node_id, v["Torque"], v["Mode"], v["Counter"])
        if kind == "SYNC":
            return Sync(v["Counter"])
        if kind == "NMT":
            return Nmt(v["Command"], v["NodeId"])
        if kind == "Heartbeat":
            return Heartbeat(node_id, v["State"])
        if kind == "EMCY":
            return Emcy(node_id, v["ErrorCode"], v["ErrorRegister"], v["FaultCode"], v["Detail"])
        return JointStatus(node_id, v["MotorCurrent"], v["Temperature"], v["SupplyVoltage"],
                           v["FaultBits"], v["ProtocolVersion"])

    def decode_signals(self, arbitration_id: int, data: bytes) -> tuple[str, dict[str, float]]:
        """Message name and {signal: physical value} through cantools (for logs and tools)."""
        message = self.database.get_message_by_frame_id(arbitration_id)
        return message.name, message.decode(data, decode_choices=False)
