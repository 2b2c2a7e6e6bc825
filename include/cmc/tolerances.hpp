// cmc/tolerances.hpp: the three numbers that decide what "feasible", "active" and "independent"
// mean, shared by the tangent space, the retractions and the drivers so that they agree.
//
//   cmc::Tolerances tol;          // defaults below
//   tol.feasibility = 1e-12;      // tighter certificate for the retraction
//
// Conventions (stated once here): equalities h(x) = 0, inequalities g(x) >= 0.
//  - feasible:  |h_i(x)| <= feasibility and g_i(x) >= -feasibility (absolute, in the units of
//    the functor: scale a functor whose values are not O(1) near the feasible set);
//  - active:    g_i(x) <= active * max(1, |grad g_i(x)|). g_i / |grad g_i| is the distance to
//    the boundary to first order, so the test is a distance test for steep constraints and an
//    absolute one for flat ones;
//  - dependent: constraint gradient j is dependent on the gradients before it when the
//    component orthogonal to their span is below rank * |grad_j| (the sine of the angle).
#pragma once

#include <string>

namespace cmc {

struct Tolerances {
  double feasibility = 1e-10;
  double active = 1e-8;
  double rank = 1e-10;

  bool IsValid(std::string* why = nullptr) const {
    auto fail = [&](const char* m) {
      if (why != nullptr) *why = m;
      return false;
    };
    if (!(feasibility > 0.0 && feasibility < 1.0)) return fail("feasibility must be in (0, 1)");
    if (!(active >= feasibility && active < 1.0))
      return fail("active must be in [feasibility, 1): a feasible boundary point must be active");
    if (!(rank > 0.0 && rank < 1.0)) return fail("rank must be in (0, 1)");
    return true;
  }
};

}  // namespace cmc
