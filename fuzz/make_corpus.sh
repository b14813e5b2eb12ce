#!/usr/bin/env bash
# Regenerates the seed corpora of `enmbench fuzz` (fuzz/corpus/<target>/) with our own
# writers: the shipped worlds, map and scenarios, a short simulated MCAP log, its TUM and
# ENM-JSON exports, and a tiny trained model. Every file stays under 200 KB.
#
# Usage: bash fuzz/make_corpus.sh [path/to/enmbench]   (default: target/release/enmbench)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release/enmbench}
[ -x "$BIN" ] || { echo "build first: cargo build --release (or pass the enmbench binary)" >&2; exit 2; }
C=fuzz/corpus
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

rm -rf "$C"
mkdir -p "$C"/{world/support,map,scenario,mcap,db3,rosbag2,enm-json,model,tum}

# world TOML: the shipped worlds except ros_map.toml (importing its 300 x 200 map takes
# 6 ms, five times any other seed; the map target covers it), and a world on a small
# map (support/small_map.yaml + .pgm, written below from the map seeds)
for w in worlds/*.toml; do [ "$(basename "$w")" = ros_map.toml ] || cp "$w" "$C/world/"; done
cat > "$C/world/map_world.toml" <<'TOML'
# A world on a small map_server map (support/small_map.yaml), with a route.
name = "map_world"
map = "small_map.yaml"
start = [2.0, 3.0, 0.0]

[routes]
across = [[2.0, 3.0], [4.0, 3.0], [4.0, 2.0]]
TOML

# map_server YAML + PGM, grouped by stem; the worker writes the image as map.pgm
sed 's/^image: .*/image: map.pgm/' worlds/ros_map.yaml > "$C/map/ros_map.yaml"
cp worlds/ros_map.pgm "$C/map/ros_map.pgm"
# a small crop in `scale` mode with a two-value origin
python3 - "$C/map" <<'PY'
import sys
d = sys.argv[1]
src = open("worlds/ros_map.pgm", "rb").read()
# header: P5, a comment, "300 200", "255"
lines = src.split(b"\n", 4)
w, h = map(int, lines[2].split())
pix = lines[4]
cw, ch, x0, y0 = 140, 100, 0, 0
crop = b"".join(pix[y * w + x0 : y * w + x0 + cw] for y in range(y0, y0 + ch))
open(f"{d}/small.pgm", "wb").write(b"P5\n%d %d\n255\n" % (cw, ch) + crop)
open(f"{d}/small.yaml", "w").write(
    "image: map.pgm\nresolution: 0.05\norigin: [0.0, 0.0]\nnegate: 0\n"
    "occupied_thresh: 0.6\nfree_thresh: 0.2\nmode: scale\n"
)
PY

sed 's/^image: .*/image: small_map.pgm/' "$C/map/small.yaml" > "$C/world/support/small_map.yaml"
cp "$C/map/small.pgm" "$C/world/support/small_map.pgm"

# scenario TOML: the shipped scenarios
cp scenarios/*.toml "$C/scenario/"

# MCAP: a 1-second and a quarter-second simulated log (box room)
"$BIN" simulate --world box_room --duration 1 --out "$TMP/sim-1s.mcap" >/dev/null
"$BIN" simulate --world box_room --duration 0.25 --dropout 0.05 --seed 3 --out "$TMP/sim-short.mcap" >/dev/null
cp "$TMP/sim-1s.mcap" "$TMP/sim-short.mcap" "$C/mcap/"

# db3: the quarter-second log written as rosbag2 sqlite3 storage by the independent
# `rosbags` writer (pip install rosbags)
python3 tests/foreign_bag.py "$TMP/sim-short.mcap" "$TMP/short-db3" --storage sqlite3 >/dev/null
cp "$TMP/short-db3/short-db3.db3" "$C/db3/sim-short.db3"

# rosbag2 directory, grouped by stem (the worker writes metadata.yaml and bag_0.mcap): one
# written by us, one by rosbags
"$BIN" simulate --world box_room --duration 0.25 --seed 4 --out "$TMP/bag" >/dev/null
cp "$TMP/bag/metadata.yaml" "$C/rosbag2/ours.yaml"
cp "$TMP/bag/bag_0.mcap" "$C/rosbag2/ours.mcap"
python3 tests/foreign_bag.py "$TMP/sim-short.mcap" "$TMP/short-mcap" --storage mcap >/dev/null
sed 's/short-mcap\.mcap/bag_0.mcap/' "$TMP/short-mcap/metadata.yaml" > "$C/rosbag2/rosbags.yaml"
cp "$TMP/short-mcap/short-mcap.mcap" "$C/rosbag2/rosbags.mcap"

# TUM: ground truth and odometry of the 1-second log
"$BIN" export --input "$TMP/sim-1s.mcap" --format tum --out "$C/tum/ground_truth.tum" >/dev/null
"$BIN" export --input "$TMP/sim-1s.mcap" --format tum --topic /odom --out "$C/tum/odom.tum" >/dev/null

# ENM-JSON: 4 scans (0.1 s)
"$BIN" simulate --world box_room --duration 0.1 --out "$TMP/sim-4scans.mcap" >/dev/null
"$BIN" export --input "$TMP/sim-4scans.mcap" --format enm-json --out "$C/enm-json/box_room-4scans.json" >/dev/null

# model: 3 training iterations on the 1-second log
"$BIN" train --input "$TMP/sim-1s.mcap" --out "$TMP/tiny.safetensors" --iterations 3 --frame-step 5 --batch-rays 64 >/dev/null 2>&1
cp "$TMP/tiny.safetensors" "$C/model/box_room-tiny.safetensors"

find "$C" -type f -size +200k -printf 'warning: %p is larger than 200 KB\n'
du -sh "$C"
