// cmc/internal/driver_common.hpp: the steps every driver shares: input checks, the feasible
// start (projection of x0 onto M, timed), the CMC at the current point with the cost gradient,
// and the summary bookkeeping.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>
#include <type_traits>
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

// Optional parts of a retraction policy: `bool IsValid(std::string*) const` and
// `Options& mutable_options()` with a `tolerances` member.
template <class P, class = void>
struct HasIsValid : std::false_type {};
template <class P>
struct HasIsValid<P, std::void_t<decltype(std::declval<const P&>().IsValid(
                         static_cast<std::string*>(nullptr)))>> : std::true_type {};
template <class P, class = void>
struct HasTolerances : std::false_type {};
template <class P>
struct HasTolerances<P, std::void_t<decltype(std::declval<P&>().mutable_options().tolerances)>>
    : std::true_type {};

// The policy a solve uses: the driver's copy, with the driver's tolerances, so that "feasible"
// means the same thing to the retraction's certificate and to the driver's statuses.
template <class Policy>
Policy WithTolerances(const Policy& policy, const Tolerances& tol) {
  Policy p = policy;
  if constexpr (HasTolerances<Policy>::value) p.mutable_options().tolerances = tol;
  return p;
}

template <class Policy>
bool PolicyIsValid(const Policy& policy, std::string* why) {
  if constexpr (HasIsValid<Policy>::value) {
    std::string reason;
    if (!policy.IsValid(&reason)) {
      *why = "retraction policy options: " + reason;
      return false;
    }
  }
  (void)policy, (void)why;
  return true;
}

// Where a failed evaluation came from, for the message: the manifold names the functor.
template <class M>
std::string DescribeConstraintFailure(const M& manifold, const typename M::Point& x,
                                      EvalStatus* status = nullptr) {
  std::string where;
  const EvalStatus s = manifold.DescribeFailure(x, &where);
  if (status != nullptr) *status = s;
  return s == EvalStatus::kOk ? std::string("a constraint could not be evaluated") : where;
}

// Checks options, sizes and x0, and projects x onto M when it is infeasible. Returns false
// with the summary filled in when the solve cannot start.
template <class M, class Cost, class Policy>
bool PrepareStart(const M& manifold, const Cost& cost, const Policy& policy, const Tolerances& tol,
                  typename M::Point* x, Summary* summary, const Stopwatch& clock) {
  static_assert(kCostInputSize<Cost> == M::kAmbientSize || kCostInputSize<Cost> == Dynamic ||
                    M::kAmbientSize == Dynamic,
                "cmc: the cost's kInputSize must equal the manifold's ambient size "
                "(M::kAmbientSize), the length of the whole (product) point");
  std::string why;
  if (!tol.IsValid(&why) || !manifold.IsValid(&why) || !PolicyIsValid(policy, &why)) {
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
  for (int i = 0; i < x->size(); ++i) {
    if (!std::isfinite((*x)[i])) {
      summary->termination = TerminationType::kInvalidInput;
      summary->message = "x0[" + std::to_string(i) + "] is not finite";
      return false;
    }
  }
  summary->tangent_dimension = manifold.tangent_size();
  // The cost's sizes are checked at x0: a wrong-size cost is bad input, not a failed evaluation.
  double f0 = 0.0;
  typename M::Point grad0;
  const EvalStatus cost_status = EvaluateCostGradient(cost, *x, &f0, &grad0);
  if (cost_status == EvalStatus::kWrongSize) {
    summary->termination = TerminationType::kInvalidInput;
    summary->message = std::string("the cost: ") + ToString(cost_status);
    return false;
  }
  const double v0 = manifold.MaxViolation(*x);
  summary->start_violation = v0;
  if (!std::isfinite(v0)) {
    // The projection starts from the constraints' values and Jacobians at x0.
    EvalStatus why_status = EvalStatus::kOk;
    const std::string where = DescribeConstraintFailure(manifold, *x, &why_status);
    summary->termination = why_status == EvalStatus::kWrongSize
                               ? TerminationType::kInvalidInput
                               : TerminationType::kEvaluationFailed;
    summary->message = "at x0: " + where;
    return false;
  }
  if (v0 > tol.feasibility) {
    typename M::Point y = *x;
    // -grad f at x0 tells the projection which way to leave a singular start, if it must.
    const bool have_grad = cost_status == EvalStatus::kOk;
    if (have_grad) grad0 = -grad0;
    const RetractionResult r = manifold.Project(policy, *x, &y, have_grad ? &grad0 : nullptr);
    summary->projection_time_s = clock.seconds();
    summary->projection_iterations = r.iterations;
    if (!r.ok()) {
      summary->termination = TerminationType::kInfeasibleStart;
      char buf[96];
      std::snprintf(buf, sizeof buf, " (violation %.3g, tolerance %.3g, %d iterations)",
                    r.violation, tol.feasibility, r.iterations);
      summary->message = std::string("projection of x0 onto M failed: ") + ToString(r.status) +
                         buf;
      if (r.status == RetractionStatus::kEvaluationFailed)
        summary->message += ": " + DescribeConstraintFailure(manifold, y);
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
template <class M>
bool FrameFailed(const M& manifold, const typename M::Point& x, FrameStatus s, Summary* summary) {
  if (IsUsable(s)) return false;
  if (s == FrameStatus::kEvaluationFailed) {
    summary->termination = TerminationType::kEvaluationFailed;
    summary->message = "at an iterate: " + DescribeConstraintFailure(manifold, x);
  } else {
    summary->termination = TerminationType::kRankDeficient;
    summary->message = ToString(s);
  }
  return true;
}

// The CMC at x with the cost (Algorithm 1, steps a-b): the frame, f and its ambient gradient
// (from `gradient(frame, &f, &grad)`, which returns an EvalStatus), d = B^T grad f, theta =
// Proj_Omega(-d) and the active set in the summary. False, with the summary's termination and
// message set, when any of it fails. *frame_status receives the frame's status (kOk, or
// kActiveRankDeficient when the active set is degenerate).
template <class M, class GradientFn>
bool LinearizeWithCost(const M& manifold, const typename M::Point& x, const Tolerances& tol,
                       GradientFn&& gradient, typename M::Frame* frame, double* f,
                       typename M::Point* grad, typename M::Tangent* d,
                       typename M::Tangent* theta, Summary* summary,
                       FrameStatus* frame_status) {
  *frame_status = manifold.Linearize(x, tol, frame);
  if (FrameFailed(manifold, x, *frame_status, summary)) return false;
  ++summary->gradient_evaluations;
  const EvalStatus s = gradient(*frame, f, grad);
  if (s != EvalStatus::kOk) {
    summary->termination = s == EvalStatus::kWrongSize ? TerminationType::kInvalidInput
                                                       : TerminationType::kEvaluationFailed;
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

// f's round-off: a decrease below it cannot be measured.
inline double RoundOff(double f) {
  return 8.0 * std::numeric_limits<double>::epsilon() * std::abs(f);
}

// A step whose first-order decrease is below f's round-off (near a minimizer) cannot be judged
// by f: it is taken, and judged by the projected gradient it leaves. It is refused only when f
// rose by more than the round-off and the retraction's normal correction n = y - x - v explain
// (|grad f| |n|, twice: for tiny v, n is the violation removed at x or left at y, which the
// model does not see).
inline bool UnmeasuredStepAcceptable(double actual, double f, double grad_norm,
                                     double normal_motion) {
  return actual >= -(RoundOff(f) + 2.0 * grad_norm * normal_motion);
}

// The status of a driver that found no acceptable step: when the active set at x is
// degenerate (LICQ fails), say so, since the cone the step was built on may be wrong there.
inline TerminationType NoProgress(FrameStatus frame_status, Summary* summary, const char* why,
                                  TerminationType otherwise = TerminationType::kLineSearchFailed) {
  if (frame_status == FrameStatus::kActiveRankDeficient) {
    summary->message = std::string(why) +
                       "; the active constraints at x are dependent or tangent to M (LICQ "
                       "fails), so x may or may not be stationary";
    return TerminationType::kDegenerate;
  }
  // (A stop that is not a failure keeps the solve free of allocations: no message.)
  if (otherwise != TerminationType::kFunctionTolerance) summary->message = why;
  return otherwise;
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

// Summary::equality_multipliers and inequality_multipliers at a frame whose cone projection of
// -B^T grad is done (grad: the cost's ambient gradient there). No heap use for fixed sizes.
template <class M>
void StoreMultipliers(const M& manifold, typename M::Frame* frame,
                      const typename M::Point& grad, Summary* summary) {
  manifold.EstimateEqualityMultipliers(frame, grad);
  Vector<M::kNumEqualities> nu;
  internal::SetZero(&nu, manifold.num_equalities());
  manifold.EqualityMultipliers(*frame, 0, &nu);
  Vector<M::kNumInequalities> mu;
  internal::SetZero(&mu, manifold.num_inequalities());
  manifold.InequalityMultipliers(*frame, 0, &mu);
  summary->equality_multipliers.clear();
  for (Eigen::Index i = 0; i < nu.size(); ++i) summary->equality_multipliers.push_back(nu[i]);
  summary->inequality_multipliers.clear();
  for (Eigen::Index i = 0; i < mu.size(); ++i) summary->inequality_multipliers.push_back(mu[i]);
}

// The option presets of every driver (see TrustRegionOptions::Fast): the same tolerances,
// the iteration cap each method needs.
template <class Options>
Options FastPreset(int max_iterations) {
  Options o;
  o.max_iterations = max_iterations;
  o.gradient_tolerance = 1e-6;
  return o;
}
template <class Options>
Options TightPreset(int max_iterations) {
  Options o;
  o.max_iterations = max_iterations;
  o.gradient_tolerance = 1e-12;
  o.tolerances.feasibility = 1e-12;
  return o;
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
