// cmc/internal/driver_common.hpp: the steps every driver shares: input checks, the feasible
// start (projection of x0 onto M, timed), the CMC at the current point with the cost gradient,
// and the summary bookkeeping.
#pragma once

#include <chrono>
#include <string>
#include <utility>

#include "cmc/cost.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"

namespace cmc::internal {

class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

// Checks sizes and projects x onto M when it is infeasible. Returns false with the summary
// filled in when the solve cannot start.
template <class M, class Cost, class Policy>
bool PrepareStart(const M& manifold, const Cost& cost, const Policy& policy, const Tolerances& tol,
                  typename M::Point* x, Summary* summary, const Stopwatch& clock) {
  static_assert(kCostInputSize<Cost> == M::kAmbientSize || kCostInputSize<Cost> == Dynamic ||
                    M::kAmbientSize == Dynamic,
                "cmc: the cost's kInputSize must equal the manifold's ambient size "
                "(M::kAmbientSize), the length of the whole (product) point");
  std::string why;
  if (!tol.IsValid(&why) || !manifold.IsValid(&why)) {
    summary->termination = TerminationType::kInvalidInput;
    summary->message = why;
    return false;
  }
  if (x->size() != manifold.ambient_size()) {
    summary->termination = TerminationType::kInvalidInput;
    summary->message = "cmc: x has " + std::to_string(x->size()) +
                       " entries but the manifold's ambient size is " +
                       std::to_string(manifold.ambient_size());
    return false;
  }
  summary->tangent_dimension = manifold.tangent_size();
  const double v0 = manifold.MaxViolation(*x);
  summary->start_violation = v0;
  if (v0 > tol.feasibility) {
    typename M::Point y = *x;
    // -grad f at x0 tells the projection which way to leave a singular start, if it must.
    double f0;
    typename M::Point grad0;
    const bool have_grad = EvaluateCostGradient(cost, *x, &f0, &grad0) == EvalStatus::kOk;
    if (have_grad) grad0 = -grad0;
    const RetractionResult r = manifold.Project(policy, *x, &y, have_grad ? &grad0 : nullptr);
    summary->projection_time_s = clock.seconds();
    if (!r.ok()) {
      summary->termination = TerminationType::kInfeasibleStart;
      summary->message = std::string("projection of x0 onto M failed: ") + ToString(r.status) +
                         " (violation " + std::to_string(r.violation) + ")";
      return false;
    }
    *x = y;
    summary->start_projected = true;
    summary->max_violation = r.violation;
  } else {
    summary->max_violation = v0;
  }
  summary->feasible_point = true;
  return true;
}

// True (with the summary's termination and message set) when the frame cannot be used.
inline bool FrameFailed(FrameStatus s, Summary* summary) {
  if (IsUsable(s)) return false;
  summary->termination = s == FrameStatus::kEvaluationFailed ? TerminationType::kEvaluationFailed
                                                             : TerminationType::kRankDeficient;
  summary->message = ToString(s);
  return true;
}

// The CMC at x with the cost (Algorithm 1, steps a-b): the frame, f and its ambient gradient
// (from `gradient(frame, &f, &grad)`, which returns an EvalStatus), d = B^T grad f, theta =
// Proj_Omega(-d) and the active set in the summary. False, with the summary's termination and
// message set, when any of it fails.
template <class M, class GradientFn>
bool LinearizeWithCost(const M& manifold, const typename M::Point& x, const Tolerances& tol,
                       GradientFn&& gradient, typename M::Frame* frame, double* f,
                       typename M::Point* grad, typename M::Tangent* d,
                       typename M::Tangent* theta, Summary* summary) {
  if (FrameFailed(manifold.Linearize(x, tol, frame), summary)) return false;
  ++summary->gradient_evaluations;
  const EvalStatus s = gradient(*frame, f, grad);
  if (s != EvalStatus::kOk) {
    summary->termination = TerminationType::kEvaluationFailed;
    summary->message = std::string("the cost at an iterate: ") + ToString(s);
    return false;
  }
  *d = manifold.ToTangent(*frame, *grad);
  const QpInfo qp = manifold.ProjectOntoCone(frame, typename M::Tangent(-*d), theta);
  if (qp.status != QpStatus::kSolved) {
    summary->termination = TerminationType::kQpFailed;
    summary->message = std::string("cone projection: ") + ToString(qp.status);
    return false;
  }
  summary->active_set.clear();
  manifold.AppendActiveSet(*frame, 0, &summary->active_set);
  return true;
}

// Row 0 of the progress table: the feasible start.
inline IterationSummary StartRow(const Summary& summary, double f, double gradient_norm,
                                 const Stopwatch& clock) {
  IterationSummary row;
  row.cost = f;
  row.gradient_norm = gradient_norm;
  row.num_active = static_cast<int>(summary.active_set.size());
  row.max_violation = summary.max_violation;
  row.time_s = clock.seconds();
  return row;
}

// Fills the final fields of the summary and moves it out (the driver returns right after; a
// copy would allocate for the message and a long active set).
inline Summary Finish(Summary* summary, TerminationType t, double f, double gradient_norm,
                      const Stopwatch& clock) {
  summary->termination = t;
  summary->final_cost = f;
  summary->gradient_norm = gradient_norm;
  summary->total_time_s = clock.seconds();
  return std::move(*summary);
}

}  // namespace cmc::internal
