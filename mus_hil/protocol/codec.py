"""Per-message codecs compiled from the DBC's signal definitions (the hot path).

cantools' `Message.encode(strict=True)` / `decode` cost 5–9 µs a frame, most of it building
and checking signal dicts and going through bitstruct's format strings. A 1 kHz loop with two
joints moves ~5 frames a cycle each way, so the loop spent more time in the codec than in the
plant. `compile_codec` reads the layout of every signal from the cantools `Message` (start
bit, length, byte order, signedness, scale, offset, minimum, maximum, value table) and
generates one straight-line encoder and one decoder over a Python int: positional values in,
bytes out, no dict. Nothing about the layout is written by hand here: change the DBC and the
codec follows.

The semantics are cantools' own, strict mode: a value below `minimum - |scale|·1e-6` or above
`maximum + |scale|·1e-6` raises `EncodeError` unless its raw value is in the value table; raw
values are computed by the same conversion arithmetic (`round((v - offset) / scale)`, the
conversion's own method otherwise); a raw value that does not fit the bits raises
`OverflowError` (as bitstruct does); decoding gives `raw * scale + offset`, or the raw int
for identity conversions, as `decode(data, decode_choices=False)` does. Tests compare both on
random values. Messages the generator does not cover (float or multiplexed signals) fall back
to cantools itself, so any DBC works.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cantools.database import Message
from cantools.database.conversion import IdentityConversion, LinearConversion, NamedSignalConversion
from cantools.database.errors import DecodeError, EncodeError


@dataclass(frozen=True)
class FrameCodec:
    """Strict encoder and decoder of one message, signals in a fixed order."""

    frame_id: int
    name: str
    length: int
    signal_names: tuple[str, ...]
    encode: Callable[..., bytes]                  # encode(*values) -> payload
    decode: Callable[[bytes], tuple]              # decode(payload) -> values, same order
    compiled: bool                                # False: cantools does the work


def _range_error(message: str, signal, value) -> EncodeError:
    if value < signal.minimum - abs(signal.conversion.scale) * 1e-6:
        return EncodeError(f'Expected signal "{signal.name}" value greater than or equal to '
                           f'{signal.minimum} in message "{message}", but got {value}.')
    return EncodeError(f'Expected signal "{signal.name}" value smaller than or equal to '
                       f'{signal.maximum} in message "{message}", but got {value}.')


def _bits_error(signal, raw) -> OverflowError:
    kind = "Signed" if signal.is_signed else "Unsigned"
    return OverflowError(f"{kind} integer value {raw} out of range (signal {signal.name}).")


def _network_start(signal) -> int:
    """Network-order bit number of a big-endian signal's most significant bit (cantools' rule)."""
    return 8 * (signal.start // 8) + (7 - signal.start % 8)


def _compilable(message: Message) -> bool:
    return not message.is_container and not message.is_multiplexed() and all(
        not s.conversion.is_float and not s.is_multiplexer and s.multiplexer_ids is None
        for s in message.signals)


def _inner_conversion(conversion):
    """The numeric conversion under a value table (decoding never maps choices here)."""
    return conversion._conversion if isinstance(conversion, NamedSignalConversion) else conversion


def compile_codec(message: Message, signal_names: Sequence[str]) -> FrameCodec:
    """Codec of `message` taking and giving the signals `signal_names` (all of them, in order)."""
    names = tuple(signal_names)
    by_name = {s.name: s for s in message.signals}
    if sorted(names) != sorted(by_name):
        raise ValueError(f"{message.name}: codec signals {names} are not the message's {tuple(by_name)}")
    if _compilable(message):
        encode, decode = _generate(message, [by_name[n] for n in names])
        return FrameCodec(message.frame_id, message.name, message.length, names, encode, decode, True)
    return FrameCodec(message.frame_id, message.name, message.length, names,
                      *_cantools_functions(message, names), False)


def _cantools_functions(message: Message, names: tuple[str, ...]):
    def encode(*values) -> bytes:
        return message.encode(dict(zip(names, values)), strict=True)

    def decode(data: bytes) -> tuple:
        values = message.decode(data, decode_choices=False)
        return tuple(values[n] for n in names)

    return encode, decode


def _generate(message: Message, signals: list) -> tuple[Callable[..., bytes], Callable[[bytes], tuple]]:
    """Source of a straight-line encoder and decoder, compiled with exec (like dataclasses do)."""
    length = message.length
    bits = 8 * length
    env: dict[str, object] = {"_from_bytes": int.from_bytes, "_range_error": _range_error,
                              "_bits_error": _bits_error, "DecodeError": DecodeError,
                              "_message": message.name}
    args = [f"v{i}" for i in range(len(signals))]
    enc = [f"def encode({', '.join(args)}):"]
    dec = ["def decode(data):",
           f"    if len(data) != {length}:",
           f"        raise DecodeError(f'Wrong data size: {{len(data)}} instead of {length} bytes')"]
    little_terms, big_terms, outputs = [], [], []
    has_little = any(s.byte_order == "little_endian" for s in signals)
    has_big = any(s.byte_order != "little_endian" for s in signals)
    if has_little:
        dec.append("    lw = _from_bytes(data, 'little')")
    if has_big:
        dec.append("    bw = _from_bytes(data, 'big')")
    for i, signal in enumerate(signals):
        v, r = f"v{i}", f"r{i}"
        env[f"sig{i}"] = signal
        conversion = signal.conversion
        inner = _inner_conversion(conversion)
        mask = (1 << signal.length) - 1
        if signal.byte_order == "little_endian":
            shift, word, terms = signal.start, "lw", little_terms
        else:
            shift, word, terms = bits - _network_start(signal) - signal.length, "bw", big_terms
        if shift < 0 or shift + signal.length > bits:
            raise ValueError(f"{message.name}: signal {signal.name} does not fit in {length} bytes")
        # raw value, as the conversion computes it
        if type(inner) is IdentityConversion:
            enc.append(f"    {r} = round({v})")
        elif type(inner) is LinearConversion:
            env[f"s{i}"], env[f"o{i}"] = inner.scale, inner.offset
            enc.append(f"    {r} = round(({v} - o{i}) / s{i})")
        else:
            env[f"raw{i}"] = inner.numeric_scaled_to_raw
            enc.append(f"    {r} = raw{i}({v})")
        # strict range check on the physical value (skipped for value-table entries)
        checks = []
        if signal.minimum is not None:
            env[f"lo{i}"] = signal.minimum - abs(conversion.scale) * 1e-6
            checks.append(f"{v} < lo{i}")
        if signal.maximum is not None:
            env[f"hi{i}"] = signal.maximum + abs(conversion.scale) * 1e-6
            checks.append(f"{v} > hi{i}")
        if checks:
            condition = " or ".join(checks)
            if conversion.choices:
                env[f"choices{i}"] = conversion.choices
                condition = f"{r} not in choices{i} and ({condition})"
            enc.append(f"    if {condition}:")
            enc.append(f"        raise _range_error(_message, sig{i}, {v})")
        # the raw value must fit the signal's bits
        low, high = ((-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed
                     else (0, mask))
        enc.append(f"    if {r} < {low} or {r} > {high}:")
        enc.append(f"        raise _bits_error(sig{i}, {r})")
        terms.append(f"(({r} & {mask:#x}) << {shift})")
        # decoder: extract, sign-extend, scale
        extract = f"({word} >> {shift}) & {mask:#x}" if shift else f"{word} & {mask:#x}"
        if signal.is_signed:
            sign = 1 << (signal.length - 1)
            extract = f"(({extract}) ^ {sign:#x}) - {sign:#x}"
        dec.append(f"    {r} = {extract}")
        if type(inner) is IdentityConversion:
            outputs.append(r)
        else:
            env[f"s{i}"], env[f"o{i}"] = inner.scale, inner.offset
            outputs.append(f"{r} * s{i} + o{i}")
    little = " | ".join(little_terms) or "0"
    big = " | ".join(big_terms) or "0"
    if has_little and has_big:
        enc.append(f"    lw = {little}")
        enc.append(f"    bw = _from_bytes(lw.to_bytes({length}, 'little'), 'big') | {big}")
        enc.append(f"    return bw.to_bytes({length}, 'big')")
    elif has_big:
        enc.append(f"    return ({big}).to_bytes({length}, 'big')")
    else:
        enc.append(f"    return ({little}).to_bytes({length}, 'little')")
    dec.append(f"    return ({', '.join(outputs)},)" if outputs else "    return ()")
    namespace: dict[str, object] = {}
    exec(compile("\n".join(enc) + "\n\n" + "\n".join(dec) + "\n", f"<codec {message.name}>", "exec"),
         env, namespace)
    return namespace["encode"], namespace["decode"]  # type: ignore[return-value]
