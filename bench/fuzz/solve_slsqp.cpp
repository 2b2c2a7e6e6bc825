// bench/fuzz/solve_slsqp.cpp: the drivers with the NLopt SLSQP retraction policy (built only
// when NLopt is found; cmc_fuzz.cpp then defines CMC_FUZZ_HAVE_NLOPT).
#include <cmc/slsqp_projection.hpp>

#include "solve.hpp"

namespace fuzz {
Outcome RunSolveSlsqp(const Case& c, Driver d, bool trace) {
  return RunSolveWith<cmc::SlsqpProjection, false>(c, d, Policy::kSlsqp, trace);
}
}  // namespace fuzz
