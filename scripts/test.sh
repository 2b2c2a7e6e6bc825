#!/usr/bin/env bash
# The tests: installs the dependencies, builds everything (Release) and runs the CTest suite.
# BUILD_DIR and CMAKE_ARGS may be set to build elsewhere or with other flags (see .ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
build="${BUILD_DIR:-build}"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-} > /dev/null
cmake --build "$build" -j2
ctest --test-dir "$build" --output-on-failure -j2
