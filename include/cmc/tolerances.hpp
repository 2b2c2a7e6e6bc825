// cmc/tolerances.hpp: the numbers that decide what "feasible", "active", "degenerate" and
// "independent" mean. A driver hands its Tolerances to its retraction policy, so that the
// tangent space, the retraction and the driver's statuses use the same ones.
//
//   cmc::Tolerances tol;          // defaults below
//   tol.feasibility = 1e-12;      // tighter certificate for the retraction
//
// Conventions (stated once here): equalities h(x) = 0, inequalities g(x) >= 0.
//  - feasible:  |h_i(x)| <= feasibility and g_i(x) >= -feasibility (absolute, in the units of
//    the functor: scale a functor whose values are not O(1) near the feasible set);
//  - active:    g_i(x) <= active * |B^T grad g_i(x)|, with B the orthonormal basis of the
//    tangent space of {h = 0}. g_i / |B^T grad g_i| is, to first order, the distance along M
//    to the boundary g_i = 0, so the test is a distance (in the units of x) and does not change
//    when a functor is multiplied by a constant;
//  - degenerate: an active inequality whose tangential gradient is small,
//    |B^T grad g_i| < degenerate * |grad g_i|, has a boundary that touches M tangentially (its
//    gradient is nearly normal to M). Its linearization does not describe the feasible
//    directions, so it is left out of the tangent cone and of the step; the retraction still
//    enforces it (see docs/manifolds.md);
//  - dependent: constraint gradient j is dependent on the gradients before it when the
//    component orthogonal to their span is below rank * |grad_j| (the sine of the angle).
#pragma once

#include <string>

namespace cmc {

struct Tolerances {
  double feasibility = 1e-10;
  double active = 1e-8;
  double degenerate = 1e-5;
  double rank = 1e-10;

  bool IsValid(std::string* why = nullptr) const {
    auto fail = [&](const char* m) {
      if (why != nullptr) *why = m;
      return false;
    };
    if (!(feasibility > 0.0 && feasibility < 1.0)) return fail("feasibility must be in (0, 1)");
    // (g_i <= 0 always counts as active, so a feasible boundary point is active whatever
    // `active` is.)
    if (!(active > 0.0 && active < 1.0)) return fail("active must be in (0, 1)");
    if (!(rank > 0.0 && rank < 1.0)) return fail("rank must be in (0, 1)");
    if (!(degenerate >= rank && degenerate < 1.0))
      return fail("degenerate must be in [rank, 1)");
    return true;
  }
};

}  // namespace cmc
