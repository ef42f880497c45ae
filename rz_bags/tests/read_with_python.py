#!/usr/bin/env python3
"""External-reader check for rz_bags: reads a bag written by the Rust code with PyPI `mcap` +
`mcap-ros2-support` and with `rosbags`, and checks that every message decodes to the values the
Rust side wrote (expected.json), that rosbags re-serialises every message to the same CDR bytes,
and that the episode metadata records are present.

Usage: read_with_python.py DIR   (DIR holds fixture.mcap and expected.json)
"""

import json
import math
import struct
import sys
from pathlib import Path


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(expected, actual, path):
    """Compares a JSON value with a decoded message field, recursively."""
    if isinstance(expected, dict):
        for key, value in expected.items():
            same(value, getattr(actual, key), f"{path}.{key}")
        return
    if isinstance(expected, list):
        actual = list(actual)
        if len(expected) != len(actual):
            raise AssertionError(f"{path}: length {len(actual)} != {len(expected)}")
        for i, (e, a) in enumerate(zip(expected, actual)):
            same(e, a, f"{path}[{i}]")
        return
    if isinstance(expected, bool) or isinstance(actual, bool):
        if bool(expected) != bool(actual) or type(expected) is not type(bool(actual)):
            raise AssertionError(f"{path}: {actual!r} != {expected!r}")
        return
    if isinstance(expected, float) or isinstance(actual, float):
        a, e = float(actual), float(expected)
        # float32 fields were printed from f32 by serde_json: compare after rounding to f32.
        if not (a == e or a == f32(e) or (math.isnan(a) and math.isnan(e))):
            raise AssertionError(f"{path}: {a!r} != {e!r}")
        return
    if isinstance(expected, int):
        if int(actual) != expected:
            raise AssertionError(f"{path}: {actual!r} != {expected!r}")
        return
    if expected != actual:
        raise AssertionError(f"{path}: {actual!r} != {expected!r}")


def check_mcap_ros2(bag, expected):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, "no summary"
        assert summary.statistics.message_count == len(expected["messages"])
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg", schema.encoding
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr", channel.message_encoding
        n = 0
        for (schema, channel, message, decoded), exp in zip(
            reader.iter_decoded_messages(log_time_order=False), expected["messages"], strict=True
        ):
            assert channel.topic == exp["topic"], (channel.topic, exp["topic"])
            assert schema.name == exp["type"], (schema.name, exp["type"])
            assert message.log_time == exp["log_time_ns"]
            same(exp["message"], decoded, f"mcap_ros2 #{n} {exp['topic']}")
            n += 1
        episodes = [m for m in reader.iter_metadata() if m.name == "rz_episode"]
        assert len(episodes) == expected["episodes"], (len(episodes), expected["episodes"])
        for i, m in enumerate(episodes):
            assert int(m.metadata["episode"]) == i and m.metadata["complete"] == "true", m.metadata
    print(f"mcap + mcap-ros2-support: {n} messages decoded and equal, {len(episodes)} episodes")


def check_rosbags(bag, expected):
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([Path(bag)]) as reader:
        assert reader.message_count == len(expected["messages"])
        items = reader.messages()
        for (connection, timestamp, rawdata), exp in zip(items, expected["messages"], strict=True):
            assert connection.topic == exp["topic"]
            assert connection.msgtype == exp["type"]
            assert timestamp == exp["log_time_ns"]
            msg = reader.deserialize(rawdata, connection.msgtype)
            same(exp["message"], msg, f"rosbags #{n} {exp['topic']}")
            again = reader.typestore.serialize_cdr(msg, connection.msgtype)
            if bytes(again) != bytes(rawdata):
                raise AssertionError(
                    f"rosbags #{n} {exp['topic']}: CDR differs\n rust    {bytes(rawdata).hex()}\n"
                    f" rosbags {bytes(again).hex()}"
                )
            n += 1
    print(f"rosbags: {n} messages decoded and equal, re-serialised byte for byte")


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    d = Path(sys.argv[1])
    bag = d / "fixture.mcap"
    expected = json.loads((d / "expected.json").read_text())
    assert expected["messages"], "expected.json holds no messages"
    check_mcap_ros2(bag, expected)
    check_rosbags(bag, expected)
    print("external readers: OK")


if __name__ == "__main__":
    main()
