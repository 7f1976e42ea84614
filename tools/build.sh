#!/usr/bin/env bash
# Configures and builds one configuration. Usage: tools/build.sh [release|asan|tsan] [targets...]
#   release -> build/      (the product, -O3, run-time ISA dispatch)
#   asan    -> build-asan/ (AddressSanitizer + UndefinedBehaviorSanitizer, tests only)
#   tsan    -> build-tsan/ (ThreadSanitizer, for tests/tsan/; everything built with it)
set -euo pipefail
cd "$(dirname "$0")/.."
kind=${1:-release}; shift || true
case "$kind" in
  release) dir=build; flags=(-DCMAKE_BUILD_TYPE=Release) ;;
  asan) dir=build-asan; flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DTIMOTION_SANITIZE=ON -DTIMOTION_BUILD_PERF=OFF) ;;
  tsan) dir=build-tsan; t=-fsanitize=thread
    flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DTIMOTION_BUILD_PERF=OFF "-DCMAKE_C_FLAGS=$t"
      "-DCMAKE_CXX_FLAGS=$t" "-DCMAKE_EXE_LINKER_FLAGS=$t" "-DCMAKE_SHARED_LINKER_FLAGS=$t") ;;
  *) echo "build.sh: unknown configuration '$kind' (release|asan|tsan)" >&2; exit 2 ;;
esac
jobs=${TIMOTION_JOBS:-$(nproc)}
if [ ! -f "$dir/build.ninja" ]; then
  cmake -S . -B "$dir" -G Ninja "${flags[@]}" -DTIMOTION_WERROR=ON >/dev/null
fi
cmake --build "$dir" -j "$jobs" ${1:+--target "$@"}
