#!/usr/bin/env bash
# The tests: installs the dependencies, builds the library's tests, examples and the benchmarks
# that tests run (Release; the Google Benchmark timing binaries are left out, since no test
# runs them: build them with a default configure) and runs the CTest suite.
# BUILD_DIR and CMAKE_ARGS may be set to build elsewhere or with other flags (see .ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
build="${BUILD_DIR:-build}"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMC_BUILD_TIMING_BENCHMARKS=OFF \
  ${CMAKE_ARGS:-} > /dev/null
cmake --build "$build" -j2
ctest --test-dir "$build" --output-on-failure -j2
