#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds Release and the sanitizer build,
# runs every test through ctest and prints the summary. Golden-data tests read ../shared
# (or $TIMOTION_SHARED) and skip, saying so, where it is absent. With clang++ present it also
# runs each libFuzzer target for 30 s (tools/fuzz.sh; TIMOTION_SKIP_FUZZ=1 skips that).
set -euo pipefail
cd "$(dirname "$0")/.."
# Chromium: the viewer check (tests/test_e2e_viewer.cpp); assimp: the BVH import check
# (tests/test_e2e_export.cpp); Slurm + munge: the one-node Slurm test of `timotion batch`
# (tools/slurm/test_slurm.sh)
tools/install-deps.sh --browser --export-check --slurm
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
start=$(date +%s)
echo "== build (Release)"
tools/build.sh release
echo "== tests (Release)"
rc=0
ctest --test-dir build --output-on-failure -j 2 || rc=1
if [ "${TIMOTION_SKIP_ASAN:-0}" != 1 ]; then
  echo "== build (AddressSanitizer + UndefinedBehaviorSanitizer)"
  tools/build.sh asan
  echo "== unit tests under ASan+UBSan"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
    ctest --test-dir build-asan --output-on-failure -j 2 -L unit || rc=1
fi
# ---- ThreadSanitizer (capi): two contexts generating at once on two threads. libgomp is not
# TSan-instrumented (its team hand-off shows as false races), so OpenMP runs 1 thread per
# context here (OMP_NUM_THREADS=1 and tm_options.threads = 1): the concurrency checked is
# that of the library's own state across application threads.
if [ "${TIMOTION_SKIP_TSAN:-0}" != 1 ]; then
  echo "== build (ThreadSanitizer)"
  tools/build.sh tsan tsan_two_contexts
  echo "== two contexts on two threads under TSan"
  tsan_model=build-tsan/tiny-transformer.safetensors
  build/bin/timotion make-model --preset tiny-transformer --seed 1 --out "$tsan_model" 2>/dev/null
  OMP_NUM_THREADS=1 TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
    build-tsan/tests/tsan_two_contexts "$tsan_model" 1 || rc=1
fi
# ---- end ThreadSanitizer
# Fuzzing (tools/fuzz.sh): 30 s per libFuzzer target, when clang is installed.
if [ "${TIMOTION_SKIP_FUZZ:-0}" != 1 ]; then
  if command -v clang++ >/dev/null 2>&1; then
    echo "== fuzzing (30 s per target; TIMOTION_SKIP_FUZZ=1 skips)"
    tools/fuzz.sh 30 || rc=1
  else
    echo "== fuzzing skipped: clang++ is absent (tools/install-deps.sh --fuzz installs it)"
  fi
fi
# Microbenchmarks in CI (a use of the design card): a short pass, printed, not judged — speed
# targets are read from a quiet machine (README, Performance), never asserted in tests.
if [ "${TIMOTION_SKIP_BENCH:-0}" != 1 ]; then
  echo "== microbenchmarks (short pass: rates on this machine, not pass/fail)"
  build/bin/timotion-microbench --benchmark_min_time=0.05 \
    --benchmark_filter='peak_fma|peak_bf16_dot|matmul_bf16_l2|matmul_(f32|f32_wholek|f32_kc128|bf16|onednn_f32)/840/1024/3072|matmul_(f32|bf16)/840/2048/1024|attention|layernorm|adaln|isa:2|BM_interleave/2|BM_dwconv_causal/2' \
    || rc=1
fi
echo "== test.sh finished in $(( $(date +%s) - start )) s, $([ $rc = 0 ] && echo PASSED || echo FAILED)"
exit $rc
