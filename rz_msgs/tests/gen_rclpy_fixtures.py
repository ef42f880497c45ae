#!/usr/bin/env python3
"""Serialise the canonical rz_msgs values with rclpy into byte-exact CDR fixtures.

Reads ``fixtures/canonical.json`` (next to this file) and writes
``fixtures/rclpy/<Name>.cdr`` for every message type named there: the exact bytes
``rclpy.serialization.serialize_message`` produces, i.e. the 4-byte CDR encapsulation header
followed by the little-endian CDR payload, as they travel over DDS. The Rust encoder's test
compares its output against these files byte for byte.

Padding: Fast CDR (the rmw behind rclpy here) does not initialise alignment padding, so the raw
bytes of two serialisations of the same message differ in the padding positions (measured:
StepFeedback's padding changed on every run). This script therefore re-encodes each message with
an independent little-endian XCDR1 walker that knows where the padding goes, checks that every
non-padding byte equals rclpy's, and writes rclpy's bytes with the padding set to zero. An encoder
that zero-fills its padding (as the Rust one should) matches the files exactly; a reader must not
care about padding values.

Length: for messages with an empty sequence of 8-byte elements, serialize_message returns a few
bytes more than the encoding (its buffer length is Fast CDR's size estimate); the files hold the
encoding only, which is what a subscriber receives over DDS.

Every field of every message must be given in the JSON (nested messages included): a missing
or unknown field is an error, so a fixture never silently encodes a default value.

Run with the bridge venv's Python (it needs rclpy and the built rz_msgs package)::

    "$RZ_PYTHON" rz_msgs/tests/gen_rclpy_fixtures.py            # write the fixtures
    "$RZ_PYTHON" rz_msgs/tests/gen_rclpy_fixtures.py --check    # exit 1 if any file differs
"""
from __future__ import annotations

import argparse
import importlib
import json
import struct
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
DEFAULT_JSON = HERE / "fixtures" / "canonical.json"
DEFAULT_OUT = HERE / "fixtures" / "rclpy"
MESSAGE_TYPES = (
    "Observation",
    "Action",
    "StepFeedback",
    "PerturbationInfo",
    "SearchInfo",
    "AgentDiagnostics",
)


class FixtureError(ValueError):
    """The canonical JSON does not describe a message completely and exactly."""


def fill(msg: Any, values: dict[str, Any], where: str) -> Any:
    """Set every field of ``msg`` from ``values``; nested messages recurse."""
    fields = msg.get_fields_and_field_types()
    unknown = sorted(set(values) - set(fields))
    missing = sorted(set(fields) - set(values))
    if unknown:
        raise FixtureError(f"{where}: unknown field(s) {unknown}; the message has {sorted(fields)}")
    if missing:
        raise FixtureError(f"{where}: missing field(s) {missing}; every field must be given")
    for name, value in values.items():
        current = getattr(msg, name)
        if isinstance(value, dict):
            if not hasattr(current, "get_fields_and_field_types"):
                raise FixtureError(f"{where}.{name}: is {fields[name]}, not a message")
            fill(current, value, f"{where}.{name}")
        else:
            try:
                setattr(msg, name, value)
            except (AssertionError, TypeError, ValueError) as err:
                raise FixtureError(f"{where}.{name} ({fields[name]}) = {value!r}: {err}") from err
    return msg


_PRIMITIVES: dict[str, tuple[str, int]] = {
    "boolean": ("<?", 1), "octet": ("<B", 1), "char": ("<B", 1), "uint8": ("<B", 1),
    "int8": ("<b", 1), "uint16": ("<H", 2), "int16": ("<h", 2), "uint32": ("<I", 4),
    "int32": ("<i", 4), "uint64": ("<Q", 8), "int64": ("<q", 8), "float": ("<f", 4),
    "double": ("<d", 8),
}


class _CdrWriter:
    """Little-endian XCDR1 encoder that records which payload bytes are padding."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.padding: list[bool] = []

    def _align(self, size: int) -> None:
        while len(self.buf) % size:
            self.buf.append(0)
            self.padding.append(True)

    def _put(self, data: bytes) -> None:
        self.buf += data
        self.padding += [False] * len(data)

    def primitive(self, type_name: str, value: Any) -> None:
        fmt, size = _PRIMITIVES[type_name]
        self._align(size)
        self._put(struct.pack(fmt, value))

    def string(self, value: str) -> None:
        data = value.encode("utf-8") + b"\0"
        self.primitive("uint32", len(data))
        self._put(data)

    def value(self, slot: Any, value: Any) -> None:
        from rosidl_parser import definition as d

        if isinstance(slot, d.BasicType):
            self.primitive(slot.typename, value)
        elif isinstance(slot, d.UnboundedString):
            self.string(value)
        elif isinstance(slot, d.NamespacedType):
            self.message(value)
        elif isinstance(slot, d.UnboundedSequence):
            self.primitive("uint32", len(value))
            for item in value:
                self.value(slot.value_type, item)
        else:
            raise FixtureError(f"the fixture walker does not handle {type(slot).__name__}")

    def message(self, msg: Any) -> None:
        for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES):
            self.value(slot, getattr(msg, name))


def zero_padding(name: str, msg: Any, raw: bytes) -> bytes:
    """Return rclpy's ``raw`` bytes with the CDR padding zeroed, after checking all other bytes."""
    writer = _CdrWriter()
    writer.message(msg)
    expected = b"\x00\x01\x00\x00" + bytes(writer.buf)  # CDR_LE encapsulation, options 0
    padding = [False] * 4 + writer.padding
    if len(raw) < len(expected):
        raise FixtureError(f"{name}: rclpy wrote {len(raw)} bytes, the walker {len(expected)}")
    # serialize_message returns Fast CDR's *estimated* size, which reserves alignment for the
    # elements of empty sequences that the encoder never writes: the tail beyond the real
    # encoding is not part of the message (the same message received raw over DDS is exactly
    # the walker's length; measured for SearchInfo: 112 from serialize_message, 108 on the wire).
    out = bytearray(raw[: len(expected)])
    for i, is_pad in enumerate(padding):
        if is_pad:
            out[i] = 0
        elif raw[i] != expected[i]:
            raise FixtureError(f"{name}: byte {i} is {raw[i]:#04x} in rclpy, {expected[i]:#04x} in the walker")
    return bytes(out)


def serialise_all(canonical: dict[str, Any]) -> dict[str, bytes]:
    """Return ``{type name: CDR bytes}`` for every message type in MESSAGE_TYPES."""
    from rclpy.serialization import serialize_message

    module = importlib.import_module("rz_msgs.msg")
    names = sorted(k for k in canonical if not k.startswith("_"))
    if sorted(MESSAGE_TYPES) != names:
        raise FixtureError(f"canonical.json has types {names}, expected {sorted(MESSAGE_TYPES)}")
    out: dict[str, bytes] = {}
    for name in MESSAGE_TYPES:
        msg = fill(getattr(module, name)(), canonical[name], name)
        out[name] = zero_padding(name, msg, bytes(serialize_message(msg)))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=DEFAULT_JSON)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--check", action="store_true",
                        help="compare with the existing files instead of writing them")
    args = parser.parse_args(argv)
    try:
        blobs = serialise_all(json.loads(args.json.read_text()))
    except (OSError, json.JSONDecodeError, FixtureError) as err:
        print(f"gen_rclpy_fixtures: {err}", file=sys.stderr)
        return 2
    differ = 0
    if not args.check:
        args.out.mkdir(parents=True, exist_ok=True)
    for name, blob in blobs.items():
        path = args.out / f"{name}.cdr"
        if args.check:
            ok = path.is_file() and path.read_bytes() == blob
            differ += not ok
            print(f"{'ok     ' if ok else 'DIFFERS'} {path} ({len(blob)} bytes)")
        else:
            path.write_bytes(blob)
            print(f"wrote {path} ({len(blob)} bytes)")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
