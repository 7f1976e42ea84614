#!/usr/bin/env bash
# Configures and builds one configuration. Usage: tools/build.sh [release|asan] [targets...]
#   release -> build/      (the product, -O3, run-time ISA dispatch)
#   asan    -> build-asan/ (AddressSanitizer + UndefinedBehaviorSanitizer, tests only)
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-release}; shift || true
case "$kind" in
  release) dir=build; flags=(-DCMAKE_BUILD_TYPE=Release) ;;
  asan) dir=build-asan; flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DTIMOTION_SANITIZE=ON -DTIMOTION_BUILD_PERF=OFF) ;;
  *) echo "build.sh: unknown configuration '$kind' (release|asan)" >&2; exit 2 ;;
esac
jobs=${TIMOTION_JOBS:-$(nproc)}
if [ ! -f "$dir/build.ninja" ]; then
  cmake -S . -B "$dir" -G Ninja "${flags[@]}" -DTIMOTION_WERROR=ON >/dev/null
fi
cmake --build "$dir" -j "$jobs" ${1:+--target "$@"}
