#!/usr/bin/env bash
# The main job, end to end: installs what is missing, builds Release, and turns a prompt into
# two-person motion on the embedded default model (a synthetic model with random weights:
# its motion is noise; convert a released checkpoint for real motion — see README.md).
# Usage: tools/demo.sh ["prompt"] [extra timotion generate options]
set -euo pipefail
cd "$(dirname "$0")/.."
tools/install-deps.sh
tools/build.sh release timotion
prompt=${1:-"two people shake hands, then one walks away"}
shift || true
mkdir -p out
build/bin/timotion generate --text "$prompt" --frames 210 --steps 50 \
  --out out/motion.npy --joints out/joints.npy --html out/view.html "$@"
echo
echo "demo: wrote"
echo "  $(pwd)/out/motion.npy   denormalized motion (1, 210, 2, 262)"
echo "  $(pwd)/out/joints.npy   joint positions (1, 2, 210, 22, 3)"
echo "  $(pwd)/out/view.html    open in a browser: both skeletons in 3-D"
