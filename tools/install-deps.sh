#!/usr/bin/env bash
# Installs what timotion needs from Debian's archive, and nothing else. Idempotent: it runs
# `apt-get update` and `apt-get install` only when a package is missing.
#   tools/install-deps.sh           build + test dependencies
#   tools/install-deps.sh --browser also Chromium (for the HTML viewer's screenshot check)
#   tools/install-deps.sh --perf    also OpenBLAS (PyTorch's BLAS for perf/compare_pytorch.py,
#                                   as the baseline was measured; without it torch uses netlib),
#                                   and what the official code imports (perf/time_official.py)
#   tools/install-deps.sh --fuzz    also clang, its libFuzzer runtime and libomp (tools/fuzz.sh)
#   tools/install-deps.sh --export-check  also assimp (a real BVH importer for the export test,
#                                   tests/test_e2e_export.cpp)

#   tools/install-deps.sh --slurm   also Slurm (slurmctld, slurmd, the clients) and munge, for the
#                                   one-node Slurm test of `timotion batch` (tools/slurm/test_slurm.sh)
set -euo pipefail
# ocl-icd-opencl-dev: Debian's dnnl-config.cmake runs find_package(OpenCL REQUIRED) (its oneDNN is
# built with the OpenCL GPU runtime) and libdnnl-dev only recommends it, which --no-install-recommends skips.
pkgs=(g++ cmake ninja-build pkg-config libxsimd-dev libdnnl-dev ocl-icd-opencl-dev libgtest-dev libgmock-dev
      libbenchmark-dev nlohmann-json3-dev libutf8proc-dev zlib1g-dev libcli11-dev
      clang-format liblapack-dev python3-torch python3-numpy)
for a in "$@"; do
  case "$a" in
    --browser) pkgs+=(chromium) ;;
    --perf) pkgs+=(libopenblas0-pthread python3-scipy python3-matplotlib python3-pil python3-tqdm) ;;
    --fuzz) pkgs+=(clang libclang-rt-14-dev libomp-dev) ;;
    --export-check) pkgs+=(assimp-utils) ;;

    --slurm) pkgs+=(slurmctld slurmd slurm-client munge) ;;
    -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
    *) echo "install-deps.sh: unknown option $a" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#pkgs[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO=sudo
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install-deps: done"
