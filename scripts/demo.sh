#!/usr/bin/env bash
# README command 1: set up, then run the main job on the bundled sample: replay the Motorcycle
# bag through the stereo pipeline (the node's engine and message construction) with the bundled
# default weights, and score the disparity against the ground truth.
# Output folder: $1, default runs/demo (replayed bag in replay/, metrics and PNGs in evaluation/).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=${1:-$repo/runs/demo}
"$repo/scripts/setup.sh"
# shellcheck source=/dev/null
source "$repo/.env.sh"
# The executables, where `ros2 run wave_stereo_ros <name>` finds them.
prefix=$(python -c 'import ament_index_python as a; print(a.get_package_prefix("wave_stereo_ros"))')
executables=$prefix/lib/wave_stereo_ros
rm -rf "$out/replay" "$out/evaluation"
mkdir -p "$out"
"$executables/replay_bag" "$repo/data/sample/motorcycle" "$out/replay"
"$executables/evaluate" "$out/replay" --gt-topic /stereo/gt/disparity --output "$out/evaluation"
echo "[demo] results in $out"
