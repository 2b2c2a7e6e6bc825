// cmc/internal/trust_region_core.hpp: the damped (Levenberg-Marquardt style) trust-region loop
// shared by cmc::LevenbergMarquardt (Gauss-Newton model) and cmc::TrustRegionNewton (Hessian of
// the Lagrangian). A Model computes f, grad f and the tangent-space model Hessian A at x; the
// loop does the rest (Model::kSemidefinite says A >= 0 by construction):
//   step    theta = argmin d.theta + 0.5 theta^T (A + lambda I) theta
//                   s.t. g_i + (J_g B)_i theta >= 0 for every inequality  (active ones: the
//                   tangent cone, so an active constraint is released exactly when its QP
//                   multiplier would be negative; inactive ones: their linearization)
//   retract y = R_x(B theta) with the chosen policy (failure = rejection)
//   ratio   rho = (f(x) - f(y)) / (-(d.theta + 0.5 theta^T A theta)); accept when rho > eta
//           (a prediction below f's round-off: accept unless f rose beyond it, then require
//           the projected gradient to shrink)
//   damping lambda *= max(1/3, 1 - (2 rho - 1)^3) on success, *= nu (nu doubling) on rejection
// Convexification: the Hessian of the Lagrangian is positive definite at a minimizer only on the
// face of the blocking constraints, not on the whole tangent space (a bilinear constraint adds
// directions of negative curvature off the face). Raising lambda until A + lambda I is positive
// definite would then shrink every step to a gradient step. Instead the model gets
// sigma * sum_i u_i u_i^T over the unit rows u_i of the blocking constraints (positive cone
// multiplier): zero on the face, a penalty on leaving it, with ten times the smallest sigma in
// a geometric sequence that makes the model positive definite (up to 11 dense Cholesky
// factorizations per iterate, and only when A itself is indefinite).
// Stationarity is tested on the cone-projected gradient |Proj_Omega(-B^T grad f)|.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "cmc/callbacks.hpp"
#include "cmc/cost.hpp"
#include "cmc/internal/driver_common.hpp"
#include "cmc/internal/small_dense.hpp"
#include "cmc/qp.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/tolerances.hpp"

namespace cmc {

/// Options of the trust-region drivers (LevenbergMarquardt, TrustRegionNewton).
struct TrustRegionOptions {
  int max_iterations = 200;             // accepted and rejected steps together
  double gradient_tolerance = 1e-10;    // on |Proj_Omega(-B^T grad f)|
  // Stop when an accepted step changes f by at most this times |f|. 0 (the default) is off:
  // the gradient test ends a solve, and a decrease that f's round-off hides stops it only
  // when the gradient has stopped shrinking too (see docs/drivers.md).
  double function_tolerance = 0.0;
  double step_tolerance = 1e-14;        // an accepted |y - x| <= step_tolerance (1 + |x|) stops
  double initial_damping = 1e-6;        // lambda_0, relative to max(1, max diag A)
  double min_damping = 1e-14;           // relative floor
  double max_damping = 1e12;            // relative cap: above it the solve stops
  double min_ratio = 1e-4;              // eta: accept a step when rho > eta
  // LevenbergMarquardt: add the constraints' curvature, -B^T (sum nu_i hess h_i + sum mu_j
  // hess g_j) B, to the Gauss-Newton model (tangent_size extra constraint-Jacobian
  // evaluations per iterate). Without it the model is wrong on a curved M whenever the residual
  // is not zero at the solution, and convergence is linear. Off pays for linear constraints.
  bool constraint_curvature = true;
  Tolerances tolerances;

  bool IsValid(std::string* why = nullptr) const {
    auto fail = [&](const char* m) {
      if (why != nullptr) *why = m;
      return false;
    };
    if (max_iterations < 0) return fail("max_iterations must be >= 0");
    if (!(gradient_tolerance >= 0.0)) return fail("gradient_tolerance must be >= 0");
    if (!(function_tolerance >= 0.0)) return fail("function_tolerance must be >= 0");
    if (!(step_tolerance >= 0.0)) return fail("step_tolerance must be >= 0");
    if (!(min_damping > 0.0 && min_damping <= initial_damping && initial_damping <= max_damping))
      return fail("need 0 < min_damping <= initial_damping <= max_damping");
    if (!(min_ratio >= 0.0 && min_ratio < 0.25)) return fail("min_ratio must be in [0, 0.25)");
    return tolerances.IsValid(why);
  }
};

namespace internal {

// A += 10 sigma * sum_{mu_i > 0} u_i u_i^T (u_i = G_i / |G_i|) with the smallest sigma in
// {1e-2, 1e-1, ..., 1e6} * scale that makes A + sigma P + floor I positive definite (A is left
// alone when it already is), and sigma = 1e6 * scale when none does.
template <class Square, class GMat, class MuVec>
void Convexify(const GMat& G, const MuVec& mu, double floor, double scale, Square* A) {
  constexpr int N = Square::RowsAtCompileTime;
  constexpr int MaxN = Square::MaxRowsAtCompileTime;
  const int n = static_cast<int>(A->rows());
  Cholesky<N, MaxN> llt;
  auto definite = [&](const Square& M) {
    Square H = M;
    H.diagonal().array() += floor;
    return llt.Compute(H);
  };
  if (definite(*A)) return;
  Square P = Square::Zero(n, n);
  bool any = false;
  for (int i = 0; i < G.rows(); ++i) {
    const double norm = G.row(i).norm();
    if (!(mu[i] > 0.0) || !(norm > 0.0)) continue;
    const Vector<N> u = G.row(i).transpose() / norm;
    P.noalias() += u * u.transpose();
    any = true;
  }
  if (!any) return;
  for (double sigma = 1e-2 * scale; sigma <= 1e6 * scale; sigma *= 10.0) {
    if (definite(Square(*A + sigma * P))) {
      // One decade past the first definite sigma: at the threshold itself the model is
      // singular across the face, and the step QP's Cholesky-based reduction loses all
      // accuracy there.
      *A += 10.0 * sigma * P;
      return;
    }
  }
  // Indefinite on the face itself (far from a minimizer): the largest sigma still leaves the
  // damping only the face's negative curvature to cover, not the (often far larger) curvature
  // across it. It pins the blocking constraints for this step, which a first-order step would
  // not leave anyway (their multipliers are positive). HS116 stalls at x0 without it.
  *A += 1e6 * scale * P;
}

template <class Model, class Retraction>
class TrustRegionDriver {
  // The model's largest decrease along the direction t: |t|^4 / (2 t^T A t), infinite when the
  // model is not convex along it.
  template <class Square, class T>
  static double CauchyDecrease(const Square& A, const T& t) {
    const double tt = t.squaredNorm();
    const double tAt = t.dot(A.lazyProduct(t));
    return tAt > 0.0 ? tt * tt / (2.0 * tAt) : std::numeric_limits<double>::infinity();
  }

 public:
  TrustRegionOptions options;
  Retraction retraction;

  template <class M, class Cost, class... Callbacks>
  Summary Solve(const M& manifold, const Cost& cost, typename M::Point* x,
                Callbacks&&... callbacks) const {
    using Point = typename M::Point;
    using Tangent = typename M::Tangent;
    constexpr int n_max = M::kTangentSize;
    constexpr int ng_max = M::kNumInequalities;
    using Square = Matrix<n_max, n_max>;
    Stopwatch clock;
    Summary summary;
    summary.solver = Model::kName;
    std::string why;
    if (!options.IsValid(&why)) {
      summary.termination = TerminationType::kInvalidInput;
      summary.message = why;
      return summary;
    }
    const Retraction policy = WithTolerances(retraction, options.tolerances);
    if (!PrepareStart(manifold, cost, policy, options.tolerances, x, &summary, clock)) {
      summary.total_time_s = clock.seconds();
      return summary;
    }
    const Model model;
    const int n = manifold.tangent_size();
    const int ng = manifold.num_inequalities();

    typename M::Frame frame{};
    FrameStatus frame_status = FrameStatus::kOk;
    double f = 0.0;
    Point grad;
    Tangent d, theta_cone;
    Square A;
    BoundedRowsMatrix<ng_max, n_max> G;
    BoundedVector<ng_max> gvals, multipliers;
    int num_active = 0;
    double scale = 1.0;  // max(1, max |diag A|) before convexification: the unit of lambda

    // The CMC, the cost, its gradient and the model at *x.
    auto linearize = [&]() {
      if (!LinearizeWithCost(
              manifold, *x, options.tolerances,
              [&](const typename M::Frame& fr, double* fx, Point* gx) {
                return model.Gradient(manifold, cost, *x, fr, fx, gx);
              },
              &frame, &f, &grad, &d, &theta_cone, &summary, &frame_status))
        return false;
      num_active = static_cast<int>(summary.active_set.size());
      if (model.Hessian(manifold, cost, *x, grad, options, &frame, &A, &summary) !=
          EvalStatus::kOk) {
        summary.termination = TerminationType::kEvaluationFailed;
        summary.message = "the model Hessian could not be evaluated";
        return false;
      }
      G.setZero(ng, n);
      gvals.setZero(ng);
      manifold.InequalityRows(frame, 0, 0, &G, &gvals);
      scale = std::max(1.0, n > 0 ? A.diagonal().cwiseAbs().maxCoeff() : 1.0);
      if constexpr (!Model::kSemidefinite) {  // a Gauss-Newton J^T J needs none of this
        if (ng > 0) {
          multipliers.setZero(ng);
          manifold.InequalityMultipliers(frame, 0, &multipliers);
          Convexify(G, multipliers, options.min_damping * scale, scale, &A);
        }
      }
      return true;
    };
    auto finish = [&](TerminationType t) {
      return Finish(&summary, t, f, theta_cone.norm(), clock);
    };

    if (!linearize()) {
      summary.total_time_s = clock.seconds();
      return summary;
    }
    summary.initial_cost = f;
    IterationSummary row = StartRow(summary, f, theta_cone.norm(), clock);
    if (!InvokeCallbacks(row, *x, callbacks...)) return finish(TerminationType::kUserStop);

    double lambda = options.initial_damping * scale;
    double nu = 2.0;
    bool qp_trouble = false;  // a step QP failed its certificate since the last accepted step
    FlagList<ng_max> working;
    Point y;
    int inner = 0;
    for (int k = 0;; ++k) {
      if (theta_cone.norm() <= options.gradient_tolerance)
        return finish(TerminationType::kConvergence);
      if (k >= options.max_iterations) return finish(TerminationType::kMaxIterations);
      if (lambda > options.max_damping * scale) {
        if (qp_trouble) {
          summary.message = "step QP: no certified solution up to max_damping";
          return finish(TerminationType::kQpFailed);
        }
        return finish(NoProgress(frame_status, &summary,
                                 "damping exceeded max_damping: no acceptable step"));
      }

      // Damped step QP; theta = 0 is feasible (g >= 0 up to the feasibility tolerance).
      Square H = A;
      H.diagonal().array() += lambda;
      const BoundedVector<ng_max> b = -gvals.cwiseMax(0.0);
      Tangent theta;
      const QpInfo qp = SolveConvexQp(H, d, G, b, &theta, &working);
      // A + lambda I not positive definite, or a step whose KKT certificate failed (rare:
      // badly conditioned data): more damping fixes both.
      if (qp.status == QpStatus::kIndefinite || qp.status == QpStatus::kNumericalFailure) {
        qp_trouble = qp_trouble || qp.status == QpStatus::kNumericalFailure;
        ++summary.rejected_steps;
        lambda = std::max(lambda * nu, 1e-8 * scale);
        nu *= 2.0;
        continue;
      }
      if (qp.status != QpStatus::kSolved && qp.status != QpStatus::kMaxIterations) {
        summary.message = std::string("step QP: ") + ToString(qp.status);
        return finish(TerminationType::kQpFailed);
      }
      const double predicted = -(d.dot(theta) + 0.5 * theta.dot(A.lazyProduct(theta)));
      const Point v = manifold.ToAmbient(frame, theta);
      const RetractionResult r = manifold.Retract(policy, frame, v, &y);
      ++summary.retractions;
      inner += r.iterations;
      double f_new = std::numeric_limits<double>::infinity();
      double actual = -std::numeric_limits<double>::infinity();
      if (r.ok()) {
        ++summary.cost_evaluations;
        if (model.Decrease(cost, *x, y, f, &f_new, &actual) != EvalStatus::kOk) {
          f_new = std::numeric_limits<double>::infinity();
          actual = -std::numeric_limits<double>::infinity();
        }
      } else {
        ++summary.failed_retractions;
      }
      // Near a minimizer a Newton step's predicted decrease sinks below f's round-off, where
      // rho is noise: such a step is taken when f did not rise beyond what round-off and the
      // retraction explain, and judged by the gradient it leaves (below), rather than
      // rejected into ever larger damping.
      const bool unmeasured = predicted <= RoundOff(f);
      const double rho = predicted > 0.0 ? actual / predicted : (actual >= 0.0 ? 1.0 : -1.0);
      const bool acceptable =
          r.ok() && std::isfinite(f_new) &&
          (unmeasured ? UnmeasuredStepAcceptable(actual, f, grad.norm(), (y - *x - v).norm())
                      : rho > options.min_ratio && actual >= 0.0);
      if (!acceptable) {
        // An unmeasured step that f refuted: x is stationary to machine precision when the
        // model could not do better anyway, i.e. the best decrease along the projected
        // gradient, |theta_c|^4 / (2 theta_c^T A theta_c), is below the round-off too. (A tiny
        // prediction alone can come from heavy damping or a step blocked by a nearly active
        // constraint.)
        if (r.ok() && unmeasured && CauchyDecrease(A, theta_cone) <= RoundOff(f))
          return finish(NoProgress(frame_status, &summary, "no decrease above the round-off of f",
                                   TerminationType::kFunctionTolerance));
        ++summary.rejected_steps;
        lambda = std::max(lambda * nu, options.min_damping * scale);
        nu *= 2.0;
        continue;
      }
      if (!r.exact()) ++summary.inexact_retractions;

      // Accepted.
      const double t = unmeasured ? 1.0 : 2.0 * rho - 1.0;  // an unmeasured step: as rho = 1
      lambda = std::max(lambda * std::max(1.0 / 3.0, 1.0 - t * t * t),
                        options.min_damping * scale);
      nu = 2.0;
      qp_trouble = false;
      row = IterationSummary{};
      row.iteration = summary.iterations + 1;
      row.step_norm = (y - *x).norm();
      row.step_size = lambda;
      row.retraction_iterations = inner;
      row.max_violation = r.violation;
      inner = 0;
      summary.max_violation = std::max(summary.max_violation, r.violation);
      const double f_old = f;
      const double gnorm_old = theta_cone.norm();
      *x = y;
      ++summary.iterations;
      if (!linearize()) {
        summary.final_cost = f_new;
        summary.total_time_s = clock.seconds();
        return summary;
      }
      row.cost = f;
      row.cost_change = f_old - f;
      row.gradient_norm = theta_cone.norm();
      row.num_active = num_active;
      row.time_s = clock.seconds();
      if (!InvokeCallbacks(row, *x, callbacks...)) return finish(TerminationType::kUserStop);
      if (theta_cone.norm() <= options.gradient_tolerance)
        return finish(TerminationType::kConvergence);
      // Relative to f itself (not max(1, |f|)), so that scaling the cost changes nothing.
      if (options.function_tolerance > 0.0 &&
          std::abs(f_old - f) <= options.function_tolerance * std::abs(f_old))
        return finish(TerminationType::kFunctionTolerance);
      if (row.step_norm <= options.step_tolerance * (1.0 + x->norm()))
        return finish(TerminationType::kFunctionTolerance);
      // A step whose decrease is below f's round-off proves nothing about f; it is progress
      // only if it made the projected gradient smaller.
      if (unmeasured && !(theta_cone.norm() < gnorm_old))
        return finish(NoProgress(frame_status, &summary, "f and the gradient stopped decreasing",
                                 TerminationType::kFunctionTolerance));
    }
  }
};

}  // namespace internal
}  // namespace cmc
