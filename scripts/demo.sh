#!/usr/bin/env bash
# README command 1: set up, then run the main job on the bundled sample with the bundled
# default weights:
#   1. stereo_node runs live, and the Motorcycle recording is played to it over DDS
#      (play_bag, as `ros2 bag play` would); play_bag checks that every pair is answered;
#   2. replay_bag runs the same pipeline offline into a results bag, and evaluate scores it
#      against the recording's ground truth (metrics.csv, summary.json, PNGs).
# Output folder: $1, default runs/demo.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-$repo/runs/demo}
sample=$repo/data/sample/motorcycle
"$repo/scripts/setup.sh"
# shellcheck source=/dev/null
source "$repo/.env.sh"
# The executables, where `ros2 run wave_stereo_ros <name>` finds them.
prefix=$(python -c 'import ament_index_python as a; print(a.get_package_prefix("wave_stereo_ros"))')
executables=$prefix/lib/wave_stereo_ros
rm -rf "$out/replay" "$out/evaluation"
mkdir -p "$out"

echo "[demo] 1/2 live: stereo_node under /stereo, the sample bag played to it"
# Its own process group, so that stopping it stops every process it started.
setsid "$executables/stereo_node" --ros-args -r __ns:=/stereo -p reliable_qos:=true &
node=$!
trap 'kill -INT -- -$node 2>/dev/null || true; wait $node 2>/dev/null || true' EXIT
"$executables/play_bag" "$sample" --expect /stereo/disparity
kill -INT -- -"$node"
wait "$node" || true
trap - EXIT

echo "[demo] 2/2 offline: replay_bag, then evaluate against the ground truth"
"$executables/replay_bag" "$sample" "$out/replay"
"$executables/evaluate" "$out/replay" --gt-topic /stereo/gt/disparity --output "$out/evaluation"
echo "[demo] results in $out"
