// bench/fuzz/solve_newton.cpp: the drivers with cmc's default retraction policy.
#include "solve.hpp"

namespace fuzz {
Outcome RunSolveNewton(const Case& c, Driver d, bool trace) {
  return RunSolveWith<cmc::NewtonProjection, true>(c, d, Policy::kNewton, trace);
}
}  // namespace fuzz
