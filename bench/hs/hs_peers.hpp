// Reference ("peer") solvers for the hs_suite benchmark: NLopt's SLSQP and, when built with
// CMC_HAVE_IPOPT, IPOPT with exact second derivatives. Each runs one hs::Problem from its x0 and
// reports the outcome in the same form so that cmc's results can be put next to them.
#pragma once

#include "hs_problem.hpp"

#include <string>
#include <vector>

namespace hs {

struct PeerResult {
  std::string solver;        // "nlopt-slsqp" or "ipopt"
  std::string status;        // the solver's own return code name, or "EXCEPTION: <what>"
  bool solver_success;       // the solver claims convergence (not an iteration/time limit)
  std::vector<double> x;     // returned point (x0, clipped into the bounds, if nothing better)
  double f;                  // objective at x, recomputed by us
  double max_violation;      // hs::MaxViolation at x
  int iterations;            // IPOPT iterations; SLSQP: objective evaluations (nothing better exposed)
  int evaluations;           // objective evaluations
  double time_s;             // wall time of this solve only (steady_clock)
};

// NLopt LD_SLSQP from x0 with exact first derivatives; never throws.
PeerResult SolveWithSlsqp(const Problem& problem);

// True when this build contains the IPOPT peer.
bool IpoptAvailable();

#ifdef CMC_HAVE_IPOPT
// IPOPT (exact gradient, Jacobian and Hessian of the Lagrangian) from x0; never throws.
PeerResult SolveWithIpopt(const Problem& problem);
#endif

}  // namespace hs
