#!/usr/bin/env bash
# Formats every C/C++ source in place with the repo's .clang-format (the clang_format test
# fails on any file this would change).
set -euo pipefail
cd "$(dirname "$0")/.."
git ls-files -co --exclude-standard '*.cpp' '*.h' '*.c' | grep -v '^build' | xargs -r clang-format -i
