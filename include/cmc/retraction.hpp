// cmc/retraction.hpp: what every retraction policy returns, and the contract a policy meets.
//
// A retraction policy is a small class with two member templates (see NewtonProjection in
// cmc/newton_projection.hpp for the reference implementation):
//
//   template <class M> RetractionResult Retract(const M& cmc, const typename M::Frame& at,
//                                               const typename M::Point& v,
//                                               typename M::Point* y) const;   // y = R_x(v)
//   template <class M> RetractionResult Project(const M& cmc, const typename M::Point& z,
//                                               typename M::Point* y) const;   // y = P_M(z)
//
// Contract (checked by tests/invariants.hpp for every policy):
//  1. When ok() (kSuccess or kInexact), y satisfies every constraint to Tolerances::feasibility;
//     kSuccess also certifies that y is the retraction's answer (its optimality test passed:
//     the projection's, or for cmc::sparse::ComponentProjection's orthographic Retract, that of
//     the move along the start's normal cone).
//  2. On any other status, y is untouched: the caller keeps its feasible point.
//  3. Retract(x, 0) = x and d/dt Retract(x, t v) at t = 0 is v for v in the tangent cone.
#pragma once

#include <algorithm>

namespace cmc {

enum class RetractionStatus {
  kSuccess,            // y is feasible to Tolerances::feasibility and is the retraction's
                       // answer (the projection, or the orthographic retraction: see above)
  kInexact,            // y is feasible to Tolerances::feasibility, but the projection's
                       // optimality did not settle (iteration cap, or no further merit decrease)
  kNotConverged,       // stopped (iteration cap, or a stalled line search) before feasibility
                       // was reached, at a point where the violation is not stationary
  kInfeasible,         // the violation reached a local minimum above the tolerance, and no
                       // perturbation left it: the set looks empty near the point
  kRankDeficient,      // the equality Jacobian lost rank along the way
  kEvaluationFailed,   // a functor returned false or NaN/Inf
  kSolverFailed,       // the inner solver (QP, NLopt) failed or threw
};

inline const char* ToString(RetractionStatus s) {
  switch (s) {
    case RetractionStatus::kSuccess: return "success";
    case RetractionStatus::kInexact: return "feasible, projection not converged";
    case RetractionStatus::kNotConverged: return "stalled before reaching feasibility";
    case RetractionStatus::kInfeasible: return "the constraints look inconsistent (empty set)";
    case RetractionStatus::kRankDeficient: return "rank-deficient constraints";
    case RetractionStatus::kEvaluationFailed: return "evaluation failed";
    case RetractionStatus::kSolverFailed: return "inner solver failed";
  }
  return "unknown";
}

struct RetractionResult {
  RetractionStatus status = RetractionStatus::kSuccess;
  int iterations = 0;       // inner iterations (summed over product factors)
  double violation = 0.0;   // max constraint violation at y (at the last iterate on failure)

  /// y was written and is feasible (kSuccess or kInexact).
  bool ok() const {
    return status == RetractionStatus::kSuccess || status == RetractionStatus::kInexact;
  }
  /// y is the certified projection.
  bool exact() const { return status == RetractionStatus::kSuccess; }

  // Combines the results of independent factors: the first failure wins; a feasible but
  // inexact factor makes the whole result inexact.
  void Merge(const RetractionResult& other) {
    if (ok() && !other.ok()) {
      status = other.status;
    } else if (exact() && other.status == RetractionStatus::kInexact) {
      status = RetractionStatus::kInexact;
    }
    iterations += other.iterations;
    violation = std::max(violation, other.violation);
  }
};

}  // namespace cmc
