// cmc/gradient_descent.hpp: Riemannian gradient descent on a CMC or a product of CMCs
// (Algorithm 1 of the paper) with Armijo backtracking along the retraction.
//
//   cmc::GradientDescent<> solver;                   // Newton-projection retraction
//   solver.options.gradient_tolerance = 1e-10;
//   cmc::Summary s = solver.Solve(half_sphere, Energy{}, &x, cmc::PrintProgress{std::cout});
//
// Each iteration, at the feasible point x:
//   a) grad f by AD, the differential d = B^T grad f                           (eq. 9)
//   b) per factor, theta = argmin_{theta in Omega} |theta + d|^2: the steepest feasible
//      descent direction (eq. 10 applied to -d; the paper's formula projects +d, which for a
//      cone is not the negative of this and is not a descent direction in general)
//   c) step alpha: the largest alpha_0 2^-k with f(R_x(alpha B theta)) <= f(x) - c alpha |theta|^2
//      (|theta|^2 = -d . theta by the Moreau decomposition). alpha_0 is the Barzilai-Borwein
//      step s.s / s.y from the last two iterates (s = x_k - x_k-1, y = the change of the
//      cone-projected gradient -B theta, which sees the curvature of the active boundary) when
//      that is positive, else the last accepted step times `grow`. A fixed alpha_0 makes plain
//      Armijo crawl or oscillate on curved boundaries (alpha = 2 / curvature passes forever)
//   d) x <- R_x(alpha B theta) per factor                                     (eq. 12)
// The retraction policy is a template parameter (cmc/retraction.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "cmc/callbacks.hpp"
#include "cmc/cost.hpp"
#include "cmc/internal/driver_common.hpp"
#include "cmc/newton_projection.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/tolerances.hpp"

namespace cmc {

template <class Retraction = NewtonProjection>
class GradientDescent {
 public:
  struct Options {
    int max_iterations = 1000;
    // Wall-clock limit on the whole solve (feasible start included), checked before each step.
    double max_solver_time_in_seconds = 1e9;
    double gradient_tolerance = 1e-10;   // on |Proj_Omega(-B^T grad f)|, as the other drivers
    // Stop when an accepted step changes f by at most this times |f|. 0 (the default) is off:
    // the gradient test ends a solve, and a decrease that f's round-off hides stops it only
    // when the gradient has stopped shrinking too (see docs/drivers.md).
    double function_tolerance = 0.0;
    double initial_step_size = 1.0;      // alpha_0 of the first iteration
    // Cap on the tangent step length alpha |theta| (not on alpha, whose scale is 1 / that of
    // the cost: a cost times 1e-12 needs alpha ~ 1e12).
    double max_step_length = 1e6;
    double armijo = 1e-4;                // c in the sufficient-decrease test
    double backtrack = 0.5;              // alpha <- backtrack * alpha on a rejected trial
    double grow = 2.0;                   // alpha_0 = grow * last alpha when BB is not usable
    bool spectral_step = true;           // Barzilai-Borwein alpha_0
    int max_backtracks = 50;
    Tolerances tolerances;               // feasibility / active / rank; handed to the retraction

    /// Presets, as TrustRegionOptions::Fast() and Tight() (with the iteration counts of a
    /// first-order method).
    static Options Fast() { return internal::FastPreset<Options>(200); }
    static Options Tight() { return internal::TightPreset<Options>(5000); }

    bool IsValid(std::string* why = nullptr) const {
      auto fail = [&](const char* m) {
        if (why != nullptr) *why = m;
        return false;
      };
      if (max_iterations < 0) return fail("max_iterations must be >= 0");
      if (!(max_solver_time_in_seconds >= 0.0))
        return fail("max_solver_time_in_seconds must be >= 0");
      if (!(gradient_tolerance >= 0.0)) return fail("gradient_tolerance must be >= 0");
      if (!(function_tolerance >= 0.0)) return fail("function_tolerance must be >= 0");
      if (!(initial_step_size > 0.0)) return fail("initial_step_size must be > 0");
      if (!(max_step_length > 0.0)) return fail("max_step_length must be > 0");
      if (!(armijo > 0.0 && armijo < 1.0)) return fail("armijo must be in (0, 1)");
      if (!(backtrack > 0.0 && backtrack < 1.0)) return fail("backtrack must be in (0, 1)");
      if (!(grow >= 1.0)) return fail("grow must be >= 1");
      if (max_backtracks < 1) return fail("max_backtracks must be >= 1");
      return tolerances.IsValid(why);
    }
  };

  Options options;
  Retraction retraction;

  GradientDescent() = default;
  explicit GradientDescent(const Options& o, Retraction r = Retraction{})
      : options(o), retraction(std::move(r)) {}

  template <class M, class Cost, class... Callbacks>
  Summary Solve(const M& manifold, const Cost& cost, typename M::Point* x,
                Callbacks&&... callbacks) const {
    using Point = typename M::Point;
    using Tangent = typename M::Tangent;
    internal::Stopwatch clock;
    Summary summary;
    summary.solver = "gradient-descent";
    summary.gradient_tolerance = options.gradient_tolerance;
    summary.feasibility_tolerance = options.tolerances.feasibility;
    std::string why;
    if (!options.IsValid(&why)) {
      summary.termination = TerminationType::kInvalidInput;
      summary.message = why;
      return summary;
    }
    const Retraction policy = internal::WithTolerances(retraction, options.tolerances);
    if (!internal::PrepareStart(manifold, cost, policy, options.tolerances, x, &summary,
                                clock)) {
      summary.total_time_s = clock.seconds();
      return summary;
    }

    typename M::Frame frame{};
    FrameStatus frame_status = FrameStatus::kOk;
    double f = 0.0;
    Point grad;
    Tangent theta;
    Point projected_grad;  // -B theta: the cone-projected gradient, for Barzilai-Borwein
    int num_active = 0;
    // Linearizes at *x: frame, f, grad, theta; false on failure (summary filled in).
    auto linearize = [&]() {
      Tangent d;
      if (!internal::LinearizeWithCost(
              manifold, *x, options.tolerances,
              [&](const typename M::Frame&, double* fx, Point* gx) {
                return EvaluateCostGradient(cost, *x, fx, gx);
              },
              &frame, &f, &grad, &d, &theta, &summary, &frame_status))
        return false;
      projected_grad = -manifold.ToAmbient(frame, theta);
      num_active = static_cast<int>(summary.active_set.size());
      return true;
    };
    // Every call follows a successful linearize() at *x.
    auto finish = [&](TerminationType t) {
      internal::StoreMultipliers(manifold, &frame, grad, &summary);
      return internal::Finish(&summary, t, f, internal::Norm(theta), clock);
    };

    if (!linearize()) {
      summary.total_time_s = clock.seconds();
      return summary;
    }
    summary.initial_cost = f;
    IterationSummary row = internal::StartRow(summary, f, internal::Norm(theta), clock);
    if (!internal::InvokeCallbacks(row, *x, callbacks...)) return finish(TerminationType::kUserStop);

    double alpha = options.initial_step_size;
    Point y;
    for (int k = 1;; ++k) {
      const double gnorm = internal::Norm(theta);
      if (gnorm <= options.gradient_tolerance) return finish(TerminationType::kConvergence);
      if (k > options.max_iterations) return finish(TerminationType::kMaxIterations);
      if (clock.seconds() > options.max_solver_time_in_seconds)
        return finish(TerminationType::kTimeLimit);

      const double g2 = gnorm * gnorm;
      // Below f's round-off a decrease cannot be measured: such a trial is taken unless f rose
      // beyond what round-off and the retraction explain, and judged by the gradient it
      // leaves (after the step) instead of by f.
      const double round_off = internal::RoundOff(f);
      // A first trial whose decrease could not be measured proves nothing (a Barzilai-Borwein
      // step after an active-set change can be tiny): start from a step that can.
      if (alpha * g2 <= round_off) alpha = std::max(alpha, options.initial_step_size);
      alpha = std::min(alpha, options.max_step_length / gnorm);
      bool accepted = false;
      bool armijo_failed = false;  // the last trial was evaluated and gave too little decrease
      bool at_round_off = false;
      double f_new = f;
      int inner = 0;
      RetractionResult r;
      for (int b = 0; b < options.max_backtracks && !accepted; ++b, alpha *= options.backtrack) {
        // Stationary to machine precision: f refuted a trial whose first-order decrease
        // alpha |theta|^2 is below its round-off, so no smaller step can show a decrease.
        if (armijo_failed && alpha * g2 <= round_off) {
          at_round_off = true;
          break;
        }
        armijo_failed = false;
        const Tangent step = alpha * theta;
        const Point v = manifold.ToAmbient(frame, step);
        r = manifold.Retract(policy, frame, v, &y);
        ++summary.retractions;
        inner += r.iterations;
        if (!r.ok()) {
          ++summary.failed_retractions;
          continue;
        }
        ++summary.cost_evaluations;
        if (EvaluateCost(cost, y, &f_new) != EvalStatus::kOk) continue;
        accepted = alpha * g2 <= round_off
                       ? internal::UnmeasuredStepAcceptable(f - f_new, f, internal::Norm(grad),
                                                            (y - *x - v).norm())
                       : f_new <= f - options.armijo * alpha * g2;
        if (accepted) break;
        armijo_failed = true;
      }
      if (!accepted) {
        if (at_round_off)
          return finish(internal::NoProgress(
              frame_status, &summary, "no decrease above the round-off of f",
              TerminationType::kFunctionTolerance));
        return finish(internal::NoProgress(frame_status, &summary,
                                           "no step of the line search decreased f enough"));
      }
      if (!r.exact()) ++summary.inexact_retractions;

      row = IterationSummary{};
      row.iteration = k;
      row.step_norm = (y - *x).norm();
      row.step_size = alpha;
      row.retraction_iterations = inner;
      row.max_violation = r.violation;
      summary.max_violation = std::max(summary.max_violation, r.violation);
      const double f_old = f;
      const Point s_k = y - *x;
      const Point old_grad = projected_grad;
      const SmallVector<int, 32> old_active = summary.active_set;
      *x = y;
      summary.iterations = k;
      if (!linearize()) {
        summary.final_cost = f_new;
        summary.total_time_s = clock.seconds();
        return summary;
      }
      // Barzilai-Borwein sees the curvature of one face; across an active-set change s and y
      // belong to different faces, and the quotient means nothing.
      const bool same_face = old_active == summary.active_set;
      const double sy = s_k.dot(projected_grad - old_grad);
      alpha = options.spectral_step && same_face && sy > 0.0 ? internal::SquaredNorm(s_k) / sy
                                                             : alpha * options.grow;
      row.cost = f;
      row.cost_change = f_old - f;
      row.gradient_norm = internal::Norm(theta);
      row.num_active = num_active;
      row.time_s = clock.seconds();
      if (!internal::InvokeCallbacks(row, *x, callbacks...))
        return finish(TerminationType::kUserStop);
      // Relative to f itself, so that scaling the cost changes nothing.
      if (options.function_tolerance > 0.0 &&
          std::abs(f_old - f) <= options.function_tolerance * std::abs(f_old))
        return finish(TerminationType::kFunctionTolerance);
      // A step accepted on a decrease within f's round-off proves nothing about f; it is
      // progress only if it made the projected gradient smaller.
      if (row.step_size * g2 <= round_off && !(internal::Norm(theta) < gnorm))
        return finish(internal::NoProgress(frame_status, &summary,
                                           "f and the gradient stopped decreasing",
                                           TerminationType::kFunctionTolerance));
    }
  }
};

}  // namespace cmc
