#!/usr/bin/env python3
"""Independent check of a ROS 2 MCAP file with the PyPI packages `mcap` and
`mcap-ros2-support` (pip install mcap mcap-ros2-support).

Opens the file, decodes EVERY message with the ros2msg schema text stored in the file, re-encodes
it with the same schema and requires the bytes to match the original exactly (so a schema that
disagrees with the CDR layout cannot pass by luck), and prints per-topic message counts.

Usage: check_mcap.py FILE.mcap [--json OUT.json] [--no-reencode]

--json writes {"counts": {topic: n}, "types": {topic: type}, "first": {topic: message}} where
message is the first decoded message of the topic as plain JSON (for cross-checks by tests).
Exit status: 0 if every message decoded, 1 on any failure, 2 on usage errors.
"""

import argparse
import json
import math
import sys


def to_plain(value):
    """Converts a decoded ROS 2 message to JSON-friendly Python values."""
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "Infinity" if value > 0 else "-Infinity"
        return value
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    slots = getattr(type(value), "__slots__", None)
    if slots:
        return {name: to_plain(getattr(value, name)) for name in slots}
    if hasattr(value, "tolist"):
        return to_plain(value.tolist())
    return value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("--json", dest="json_out")
    parser.add_argument("--no-reencode", action="store_true")
    args = parser.parse_args()

    try:
        from mcap.reader import make_reader
        from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
        from mcap_ros2.decoder import DecoderFactory
    except ImportError as err:
        print(f"error: {err}; run `pip install mcap mcap-ros2-support`", file=sys.stderr)
        return 2

    counts = {}
    types = {}
    first = {}
    encoders = {}
    failures = 0
    try:
        with open(args.file, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            header = reader.get_header()
            if header.profile != "ros2":
                print(f"error: profile is {header.profile!r}, expected 'ros2'", file=sys.stderr)
                failures += 1
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                topic = channel.topic
                if schema is None or schema.encoding != "ros2msg":
                    print(f"error: {topic}: no ros2msg schema", file=sys.stderr)
                    failures += 1
                    continue
                if channel.message_encoding != "cdr":
                    print(f"error: {topic}: encoding {channel.message_encoding}", file=sys.stderr)
                    failures += 1
                    continue
                counts[topic] = counts.get(topic, 0) + 1
                types[topic] = schema.name
                if topic not in first:
                    first[topic] = to_plain(decoded)
                if not args.no_reencode:
                    enc = encoders.get(schema.id)
                    if enc is None:
                        text = schema.data.decode()
                        generate_dynamic(schema.name, text)  # validates the schema text
                        enc = serialize_dynamic(schema.name, text)[schema.name]
                        encoders[schema.id] = enc
                    again = bytes(enc(decoded))
                    if again != bytes(message.data):
                        failures += 1
                        if failures <= 10:
                            print(
                                f"error: {topic} at {message.log_time} ns: re-encoded bytes differ "
                                f"({len(again)} vs {len(message.data)} bytes)",
                                file=sys.stderr,
                            )
    except Exception as err:  # any decode or format failure is a failed check
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1

    for topic in sorted(counts):
        print(f"{topic}\t{types[topic]}\t{counts[topic]}")
    print(f"total\t{sum(counts.values())}")

    if args.json_out:
        with open(args.json_out, "w") as out:
            json.dump({"counts": counts, "types": types, "first": first}, out)

    if failures:
        print(f"FAILED: {failures} problem(s)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
