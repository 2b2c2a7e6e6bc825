#!/usr/bin/env bash
# The demo: installs the dependencies, builds the half-sphere example (paper Fig. 4) and runs it:
# a point on x^2 + y^2 + z^2 = 1, z >= 0 pulled by gravity and a spring, solved by Riemannian
# gradient descent with every iterate feasible. Extra arguments go to the example.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install_deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2 --target half_sphere
./build/examples/half_sphere "$@"
