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
//  1. On kSuccess, y satisfies every constraint to Tolerances::feasibility.
//  2. On any other status, y is untouched: the caller keeps its feasible point.
//  3. Retract(x, 0) = x and d/dt Retract(x, t v) at t = 0 is v for v in the tangent cone.
#pragma once

#include <algorithm>

namespace cmc {

enum class RetractionStatus {
  kSuccess,            // y is feasible to Tolerances::feasibility
  kNotConverged,       // iteration cap reached before feasibility was certified
  kInfeasible,         // the linearized constraints are inconsistent and restoration stalled
                       // (the set may be empty near the point)
  kRankDeficient,      // the equality Jacobian lost rank along the way
  kEvaluationFailed,   // a functor returned false or NaN/Inf
  kSolverFailed,       // the inner solver (QP, NLopt) failed or threw
};

inline const char* ToString(RetractionStatus s) {
  switch (s) {
    case RetractionStatus::kSuccess: return "success";
    case RetractionStatus::kNotConverged: return "not converged";
    case RetractionStatus::kInfeasible: return "infeasible";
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

  bool ok() const { return status == RetractionStatus::kSuccess; }

  // Combines the results of independent factors: the first failure wins.
  void Merge(const RetractionResult& other) {
    if (ok() && !other.ok()) status = other.status;
    iterations += other.iterations;
    violation = std::max(violation, other.violation);
  }
};

}  // namespace cmc
