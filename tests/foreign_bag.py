#!/usr/bin/env python3
"""Rewrites a ROS 2 MCAP bag we recorded as a rosbag2 bag written by an independent library
(the PyPI package `rosbags`), optionally with the conventions of a foreign robot.

Usage:
  foreign_bag.py IN.mcap OUT --storage sqlite3|mcap [--split N] [--foreign]
                 [--epoch-offset SECONDS] [--footprint-offset METRES]

OUT is a rosbag2 directory written by `rosbags.rosbag2.Writer` (metadata.yaml plus one
storage file, `OUT/OUT.db3` or `OUT/OUT.mcap`). With `--split N` the messages (in log-time
order) are cut into N contiguous parts, each written by rosbags as its own file
`OUT/OUT_<k>.<ext>`, and metadata.yaml lists them all (it is rosbags' own metadata of the
first part, with the files, counts and times of all of them). The result is checked by
opening it again with `rosbags.rosbag2.Reader`.

--foreign renames and re-frames the robot the way many real robots publish:
  /scan  -> /base_scan           (header.frame_id base_laser_link)
  /odom  -> /odometry/filtered   (child_frame_id base_footprint)
  TF tree odom -> base_footprint -> base_link -> base_laser_link: in /tf the parent->base_link
  transforms become parent->base_footprint; in /tf_static the recorded base_link -> laser mount
  becomes base_footprint -> base_link (identity, or --footprint-offset metres along x) plus
  base_link -> base_laser_link (the mount); with an offset, the odometry, the odom ->
  base_footprint transforms and the ground truth (child base_footprint) give the pose of
  base_footprint, so everything stays consistent;
  and every header stamp and log time is shifted to the Unix epoch (plus --epoch-offset
  seconds, default 1_700_000_000).
Other topics are copied as they are (their header stamps shifted with --foreign).

Exit status: 0 on success, 1 on failure, 2 on usage errors (or rosbags missing).
"""

import argparse
import shutil
import sys
from pathlib import Path

DEFAULT_EPOCH_OFFSET_S = 1_700_000_000

RENAMED_TOPICS = {"/scan": "/base_scan", "/odom": "/odometry/filtered"}
LASER_FRAME = "base_laser_link"
FOOTPRINT_FRAME = "base_footprint"
RECORDED_BASE = "base_link"


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input", type=Path)
    parser.add_argument("output", type=Path)
    parser.add_argument("--storage", choices=["sqlite3", "mcap"], required=True)
    parser.add_argument("--split", type=int, default=1, metavar="N")
    parser.add_argument("--foreign", action="store_true")
    parser.add_argument("--epoch-offset", type=int, default=DEFAULT_EPOCH_OFFSET_S)
    parser.add_argument("--footprint-offset", type=float, default=0.0, metavar="METRES")
    args = parser.parse_args()
    if args.split < 1:
        parser.error("--split must be at least 1")
    return args


def shift_stamps(obj, offset_ns):
    """Adds offset_ns to every `header.stamp` inside a decoded message (lists included)."""
    if isinstance(obj, (list, tuple)):
        for item in obj:
            shift_stamps(item, offset_ns)
        return
    fields = getattr(type(obj), "__dataclass_fields__", None)
    if not fields:
        return
    for name in fields:
        value = getattr(obj, name)
        if name == "header" and hasattr(value, "stamp"):
            total = value.stamp.sec * 1_000_000_000 + value.stamp.nanosec + offset_ns
            value.stamp.sec, value.stamp.nanosec = divmod(total, 1_000_000_000)
        elif not isinstance(value, (int, float, str, bytes)):
            shift_stamps(value, offset_ns)


def identity_like(transform_stamped):
    """A copy of a TransformStamped with an identity transform."""
    import copy

    t = copy.deepcopy(transform_stamped)
    t.transform.translation.x = t.transform.translation.y = t.transform.translation.z = 0.0
    t.transform.rotation.x = t.transform.rotation.y = t.transform.rotation.z = 0.0
    t.transform.rotation.w = 1.0
    return t


def yaw_of(q):
    """Yaw (radians) of a planar quaternion."""
    import math

    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def to_footprint(position, orientation, offset):
    """Moves a base_link pose to the base_footprint behind it (base_link sits `offset`
    metres ahead of base_footprint along its x axis)."""
    import math

    yaw = yaw_of(orientation)
    position.x -= math.cos(yaw) * offset
    position.y -= math.sin(yaw) * offset


def reframe(topic, msg, offset):
    """Applies the foreign frame conventions to one decoded message (in place)."""
    if topic == "/scan":
        msg.header.frame_id = LASER_FRAME
    elif topic in ("/odom", "/ground_truth"):
        if topic == "/odom" or offset:
            msg.child_frame_id = FOOTPRINT_FRAME
            to_footprint(msg.pose.pose.position, msg.pose.pose.orientation, offset)
    elif topic == "/tf":
        for t in msg.transforms:
            if t.child_frame_id == RECORDED_BASE:
                t.child_frame_id = FOOTPRINT_FRAME
                to_footprint(t.transform.translation, t.transform.rotation, offset)
    elif topic == "/tf_static":
        out = []
        for t in msg.transforms:
            if t.header.frame_id == RECORDED_BASE and t.child_frame_id != RECORDED_BASE:
                footprint = identity_like(t)
                footprint.header.frame_id = FOOTPRINT_FRAME
                footprint.child_frame_id = RECORDED_BASE
                footprint.transform.translation.x = offset
                out.append(footprint)
                t.child_frame_id = LASER_FRAME
            out.append(t)
        msg.transforms = out


def read_source(path, typestore):
    """(connections, messages) of the input: messages as (topic, log_time_ns, bytes)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_types_from_msg

    with Reader(path) as reader:
        conns = []
        for c in reader.connections:
            typestore.register(get_types_from_msg(c.msgdef.data, c.msgtype))
            qos = getattr(c.ext, "offered_qos_profiles", [])
            conns.append((c.topic, c.msgtype, qos))
        msgs = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    msgs.sort(key=lambda m: m[1])
    return conns, msgs


def convert(messages, types, typestore, foreign, offset_ns, footprint_offset):
    """Messages rewritten for the foreign conventions (or unchanged)."""
    if not foreign:
        return messages
    out = []
    for topic, t, data in messages:
        msgtype = types[topic]
        msg = typestore.deserialize_cdr(data, msgtype)
        reframe(topic, msg, footprint_offset)
        shift_stamps(msg, offset_ns)
        data = bytes(typestore.serialize_cdr(msg, msgtype))
        out.append((RENAMED_TOPICS.get(topic, topic), t + offset_ns, data))
    return out


def write_bag(path, storage, conns, messages, typestore):
    """One rosbag2 bag (directory `path`) written by rosbags."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        handles = {}
        for topic, msgtype, qos in conns:
            handles[topic] = writer.add_connection(
                topic, msgtype, typestore=typestore, offered_qos_profiles=qos
            )
        for topic, t, data in messages:
            writer.write(handles[topic], t, data)


def merge_metadata(out, parts):
    """metadata.yaml of `out` listing the storage files of all `parts` (their own metadata)."""
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    infos = [yaml.load((p / "metadata.yaml").read_text())["rosbag2_bagfile_information"] for p in parts]
    merged = infos[0]
    files, paths = [], []
    for k, (part, info) in enumerate(zip(parts, infos)):
        src = part / info["relative_file_paths"][0]
        name = f"{out.name}_{k}{src.suffix}"
        shutil.move(str(src), str(out / name))
        paths.append(name)
        files.append({
            "path": name,
            "starting_time": info["starting_time"],
            "duration": info["duration"],
            "message_count": info["message_count"],
        })
    counts = {}
    for info in infos:
        for t in info["topics_with_message_count"]:
            counts[t["topic_metadata"]["name"]] = counts.get(t["topic_metadata"]["name"], 0) + t["message_count"]
    for t in merged["topics_with_message_count"]:
        t["message_count"] = counts[t["topic_metadata"]["name"]]
    starts = [i["starting_time"]["nanoseconds_since_epoch"] for i in infos if i["message_count"]]
    ends = [i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"] for i in infos if i["message_count"]]
    merged["starting_time"] = {"nanoseconds_since_epoch": min(starts)}
    merged["duration"] = {"nanoseconds": max(ends) - min(starts)}
    merged["message_count"] = sum(i["message_count"] for i in infos)
    merged["relative_file_paths"] = paths
    merged["files"] = files
    yaml.default_flow_style = False
    with (out / "metadata.yaml").open("w") as f:
        yaml.dump({"rosbag2_bagfile_information": merged}, f)


def write_split(out, storage, conns, messages, typestore, n):
    """`n` files of contiguous log-time ranges in one rosbag2 directory `out`."""
    out.mkdir()
    parts = []
    for k in range(n):
        chunk = messages[k * len(messages) // n:(k + 1) * len(messages) // n]
        part = out / f".part{k}"
        write_bag(part, storage, conns, chunk, typestore)
        parts.append(part)
    merge_metadata(out, parts)
    for part in parts:
        shutil.rmtree(part)


def check(out, expected):
    """Opens the result with rosbags and checks the message count."""
    from rosbags.rosbag2 import Reader

    with Reader(out) as reader:
        n = sum(1 for _ in reader.messages())
    if n != expected:
        raise RuntimeError(f"{out}: rosbags reads {n} messages, {expected} were written")


def main():
    args = parse_args()
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as err:
        print(f"error: {err}; run `pip install rosbags`", file=sys.stderr)
        return 2
    if args.output.exists():
        print(f"error: {args.output} exists; give a new path", file=sys.stderr)
        return 2
    try:
        typestore = get_typestore(Stores.EMPTY)
        conns, messages = read_source(args.input, typestore)
        types = {topic: msgtype for topic, msgtype, _ in conns}
        offset_ns = args.epoch_offset * 1_000_000_000
        messages = convert(
            messages, types, typestore, args.foreign, offset_ns, args.footprint_offset
        )
        if args.foreign:
            conns = [(RENAMED_TOPICS.get(t, t), ty, q) for t, ty, q in conns]
        if args.split == 1:
            write_bag(args.output, args.storage, conns, messages, typestore)
        else:
            write_split(args.output, args.storage, conns, messages, typestore, args.split)
        check(args.output, len(messages))
    except Exception as err:  # noqa: BLE001 - report any failure as one line
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    print(f"wrote {len(messages)} messages to {args.output} ({args.storage}, {args.split} file(s))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
