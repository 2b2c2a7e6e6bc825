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
#ifdef CMC_TR_TRACE
#include <cstdio>
#endif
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
  // false: max_iterations counts accepted steps only (as GTSAM's and Ceres' LM count their
  // iterations; the damping cap still ends a run of rejections).
  bool count_rejected_steps = true;
  // Wall-clock limit on the whole solve (feasible start included), checked before each step.
  double max_solver_time_in_seconds = 1e9;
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

  /// Presets. Fast: a usable point within 50 iterations, stationary to 1e-6 (a loop that
  /// re-solves as its data changes). Tight: stationarity to 1e-12 and every constraint to
  /// 1e-12 (a reference answer). The defaults sit between them.
  static TrustRegionOptions Fast() { return internal::FastPreset<TrustRegionOptions>(50); }
  static TrustRegionOptions Tight() { return internal::TightPreset<TrustRegionOptions>(1000); }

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
    if (!(step_tolerance >= 0.0)) return fail("step_tolerance must be >= 0");
    if (!(min_damping > 0.0 && min_damping <= initial_damping && initial_damping <= max_damping))
      return fail("need 0 < min_damping <= initial_damping <= max_damping");
    if (!(min_ratio >= 0.0 && min_ratio < 0.25)) return fail("min_ratio must be in [0, 0.25)");
    return tolerances.IsValid(why);
  }
};

namespace internal {

// Unmeasured accepted steps in a row that may leave the projected gradient no smaller before
// the solve stops (see the loop).
inline constexpr int kMaxStalledSteps = 3;
// An accepted step with a ratio below this may be replaced by its second-order correction
// (RunTrustRegion, Subproblem::KeepTrial).
inline constexpr double kCorrectBelow = 0.75;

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
    internal::AddToDiagonal(&H, floor);
    return llt.Compute(H);
  };
  if (definite(*A)) return;
  Square P = internal::Zeros<Square>(n, n);
  bool any = false;
  for (int i = 0; i < G.rows(); ++i) {
    const double norm = internal::RowNorm(G, i);
    if (!(mu[i] > 0.0) || !(norm > 0.0)) continue;
    const Vector<N> u = G.row(i).transpose() / norm;
    for (int c = 0; c < n; ++c)
      for (int r = 0; r < n; ++r) P(r, c) += u[r] * u[c];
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

// The trust-region loop itself, over a Subproblem that owns the point, its linearization, the
// step solver and the retraction. The dense fixed-size path (DenseSubproblem, below) and the
// sparse path over a cmc::Problem (cmc/sparse/levenberg_marquardt.hpp) are two Subproblems of
// this one loop, so every acceptance, damping and stopping rule is written once. A Subproblem
// provides, at its current point x:
//   bool Linearize(Summary*)       f, d, the cone-projected gradient, the model, the step rows
//                                  (false: the summary's termination and message are set)
//   double cost(), gradient_norm() (|theta_cone|), cost_gradient_norm() (|grad f|), scale()
//   int num_active(); FrameStatus frame_status()
//   QpInfo SolveStep(double lambda)    the damped step QP
//   double Predicted()                 -(d.theta + 0.5 theta^T A theta) of that step
//   double CauchyDecrease()            the model's best decrease along theta_cone
//   RetractionResult Retract()         y = R_x(B theta)
//   EvalStatus Decrease(double* f_new, double* actual)   f(y) and f(x) - f(y)
//   double normal_motion(), step_norm()   |y - x - B theta|, |y - x|
//   void StoreMultipliers(Summary*)    the KKT multiplier estimates at x
//   bool DampKinks(lambda, shortfall)  after a measured rejection: more damping where the cost
//                                      is not differentiable along the step (true: retry at
//                                      the same lambda)
//   bool SecondOrderCorrection(lambda) after a measured rejection, before DampKinks: the step
//                                      QP's bounds shifted by the constraints' drift at the
//                                      trial (true: retry at the same lambda, once per lambda)
//   bool KeepTrial(), void RestoreTrial()  an accepted trial set aside (false: not supported,
//                                      or nothing to correct) while its second-order
//                                      correction is tried, and put back when that is no better
//   void Accept()                      x = y (the next Linearize is at y)
//   double point_norm(); const P& point()
template <class Sub, class... Callbacks>
Summary RunTrustRegion(const TrustRegionOptions& options, Sub* sub, Summary* summary,
                       const Stopwatch& clock, Callbacks&&... callbacks) {
  // Every call follows a successful Linearize at the current point.
  summary->gradient_tolerance = options.gradient_tolerance;
  summary->feasibility_tolerance = options.tolerances.feasibility;
  auto finish = [&](TerminationType t) {
    sub->StoreMultipliers(summary);
    return Finish(summary, t, sub->cost(), sub->gradient_norm(), clock);
  };
  double t0 = clock.seconds();
  if (!sub->Linearize(summary)) {
    summary->total_time_s = clock.seconds();
    return std::move(*summary);
  }
  summary->linearize_time_s += clock.seconds() - t0;
  summary->initial_cost = sub->cost();
  IterationSummary row = StartRow(*summary, sub->cost(), sub->gradient_norm(), clock);
  if (!InvokeCallbacks(row, sub->point(), callbacks...)) return finish(TerminationType::kUserStop);

  double lambda = options.initial_damping * sub->scale();
  int stalled = 0;  // consecutive unmeasured steps that left the projected gradient no smaller
  double nu = 2.0;
  bool qp_trouble = false;  // a step QP failed its certificate since the last accepted step
  int inner = 0;
  for (int k = 0;; ++k) {
    if (sub->gradient_norm() <= options.gradient_tolerance)
      return finish(TerminationType::kConvergence);
    if ((options.count_rejected_steps ? k : summary->iterations) >= options.max_iterations)
      return finish(TerminationType::kMaxIterations);
    if (clock.seconds() > options.max_solver_time_in_seconds)
      return finish(TerminationType::kTimeLimit);
    if (lambda > options.max_damping * sub->scale()) {
      if (qp_trouble) {
        summary->message = "step QP: no certified solution up to max_damping";
        return finish(TerminationType::kQpFailed);
      }
      return finish(NoProgress(sub->frame_status(), summary,
                               "damping exceeded max_damping: no acceptable step"));
    }

    // Damped step QP; theta = 0 is feasible (g >= 0 up to the feasibility tolerance).
    t0 = clock.seconds();
    const QpInfo qp = sub->SolveStep(lambda);
    summary->step_time_s += clock.seconds() - t0;
    // A + lambda I not positive definite, or a step whose KKT certificate failed (rare:
    // badly conditioned data): more damping fixes both.
    if (qp.status == QpStatus::kIndefinite || qp.status == QpStatus::kNumericalFailure) {
      qp_trouble = qp_trouble || qp.status == QpStatus::kNumericalFailure;
      ++summary->rejected_steps;
      lambda = std::max(lambda * nu, 1e-8 * sub->scale());
      nu *= 2.0;
      continue;
    }
    if (qp.status != QpStatus::kSolved && qp.status != QpStatus::kMaxIterations) {
      summary->message = std::string("step QP: ") + ToString(qp.status);
      return finish(TerminationType::kQpFailed);
    }
    // The trial point of the step just solved: y = R(B theta), f(y) and f(x) - f(y)
    // (infinite when the retraction or the cost failed).
    const auto measure = [&](RetractionResult* r, double* f_new, double* actual) {
      t0 = clock.seconds();
      *r = sub->Retract();
      ++summary->retractions;
      inner += r->iterations;
      *f_new = std::numeric_limits<double>::infinity();
      *actual = -std::numeric_limits<double>::infinity();
      if (r->ok()) {
        ++summary->cost_evaluations;
        if (sub->Decrease(f_new, actual) != EvalStatus::kOk) {
          *f_new = std::numeric_limits<double>::infinity();
          *actual = -std::numeric_limits<double>::infinity();
        }
      } else {
        ++summary->failed_retractions;
      }
      summary->retraction_time_s += clock.seconds() - t0;
    };
    double predicted = sub->Predicted();
    RetractionResult r;
    double f_new = 0.0, actual = 0.0;
    measure(&r, &f_new, &actual);
    const double f = sub->cost();
    // Near a minimizer a Newton step's predicted decrease sinks below f's round-off, where
    // rho is noise: such a step is taken when f did not rise beyond what round-off and the
    // retraction explain, and judged by the gradient it leaves (below), rather than
    // rejected into ever larger damping.
    const bool unmeasured = predicted <= RoundOff(f);
    double rho = predicted > 0.0 ? actual / predicted : (actual >= 0.0 ? 1.0 : -1.0);
#ifdef CMC_TR_TRACE
    std::fprintf(stderr,
                 "tr k %d lambda %.3e qp %s it %d pred %.6e actual %.6e retr %s %d |y-x| %.3e "
                 "|n| %.3e\n",
                 k, lambda, ToString(qp.status), qp.iterations, predicted, actual,
                 ToString(r.status), r.iterations, r.ok() ? sub->step_norm() : -1.0,
                 r.ok() ? sub->normal_motion() : -1.0);
#endif
    const bool acceptable =
        r.ok() && std::isfinite(f_new) &&
        (unmeasured ? UnmeasuredStepAcceptable(actual, f, sub->cost_gradient_norm(),
                                               sub->normal_motion())
                    : rho > options.min_ratio && actual >= 0.0);
    if (!acceptable) {
      // An unmeasured step that f refuted: x is stationary to machine precision when the
      // model could not do better anyway, i.e. the best decrease along the projected
      // gradient, |theta_c|^4 / (2 theta_c^T A theta_c), is below the round-off too. (A tiny
      // prediction alone can come from heavy damping or a step blocked by a nearly active
      // constraint.)
      if (r.ok() && unmeasured && sub->CauchyDecrease() <= RoundOff(f))
        return finish(NoProgress(sub->frame_status(), summary,
                                 "no decrease above the round-off of f",
                                 TerminationType::kFunctionTolerance));
      ++summary->rejected_steps;
      // A step refuted by a kink of the cost: the Subproblem damps the blocks at the kink
      // and the step is tried again at the same lambda.
      if (r.ok() && std::isfinite(f_new) && !unmeasured &&
          sub->SecondOrderCorrection(lambda))
        continue;
      if (r.ok() && std::isfinite(f_new) && !unmeasured &&
          sub->DampKinks(lambda, predicted - actual))
        continue;
      lambda = std::max(lambda * nu, options.min_damping * sub->scale());
      nu *= 2.0;
      continue;
    }
    // Accepted with a ratio at which the damping barely falls (below kCorrectBelow: Nielsen's
    // factor is then above 0.875), from a retraction that moved the step to restore
    // inequalities: the second-order correction's step at the same lambda replaces it when it
    // lowers f more. Only Subproblems that can keep a trial aside do this.
    if (!unmeasured && rho < kCorrectBelow && sub->KeepTrial()) {
      bool corrected = false;
      if (sub->SecondOrderCorrection(lambda)) {
        t0 = clock.seconds();
        const QpInfo qp2 = sub->SolveStep(lambda);
        summary->step_time_s += clock.seconds() - t0;
        if (qp2.status == QpStatus::kSolved || qp2.status == QpStatus::kMaxIterations) {
          const double predicted2 = sub->Predicted();
          RetractionResult r2;
          double f_new2 = 0.0, actual2 = 0.0;
          measure(&r2, &f_new2, &actual2);
          if (r2.ok() && std::isfinite(f_new2) && predicted2 > RoundOff(f) &&
              actual2 / predicted2 > options.min_ratio && actual2 > actual) {
            predicted = predicted2;
            r = r2;
            f_new = f_new2;
            actual = actual2;
            rho = actual / predicted;
            corrected = true;
            ++summary->corrected_steps;
          }
        }
      }
      if (!corrected) sub->RestoreTrial();
    }
    if (!r.exact()) ++summary->inexact_retractions;

    // Accepted.
    const double t = unmeasured ? 1.0 : 2.0 * rho - 1.0;  // an unmeasured step: as rho = 1
    lambda = std::max(lambda * std::max(1.0 / 3.0, 1.0 - t * t * t),
                      options.min_damping * sub->scale());
    nu = 2.0;
    qp_trouble = false;
    row = IterationSummary{};
    row.iteration = summary->iterations + 1;
    row.step_norm = sub->step_norm();
    row.step_size = lambda;
    row.retraction_iterations = inner;
    row.max_violation = r.violation;
    inner = 0;
    summary->max_violation = std::max(summary->max_violation, r.violation);
    const double f_old = f;
    const double gnorm_old = sub->gradient_norm();
    sub->Accept();
    ++summary->iterations;
    t0 = clock.seconds();
    if (!sub->Linearize(summary)) {
      summary->final_cost = f_new;
      summary->total_time_s = clock.seconds();
      return std::move(*summary);
    }
    summary->linearize_time_s += clock.seconds() - t0;
    row.cost = sub->cost();
    row.cost_change = f_old - sub->cost();
    row.gradient_norm = sub->gradient_norm();
    row.num_active = sub->num_active();
    row.time_s = clock.seconds();
    if (!InvokeCallbacks(row, sub->point(), callbacks...))
      return finish(TerminationType::kUserStop);
    if (sub->gradient_norm() <= options.gradient_tolerance)
      return finish(TerminationType::kConvergence);
    // Relative to f itself (not max(1, |f|)), so that scaling the cost changes nothing.
    if (options.function_tolerance > 0.0 &&
        std::abs(f_old - sub->cost()) <= options.function_tolerance * std::abs(f_old))
      return finish(TerminationType::kFunctionTolerance);
    if (row.step_norm <= options.step_tolerance * (1.0 + sub->point_norm()))
      return finish(TerminationType::kFunctionTolerance);
    // A step whose decrease is below f's round-off proves nothing about f; it is progress
    // only if it made the projected gradient smaller. Where convergence is linear (a
    // Gauss-Newton model at a non-zero residual) the gradient need not shrink at every step,
    // so the solve stops after kMaxStalledSteps such steps in a row.
    stalled = unmeasured && !(sub->gradient_norm() < gnorm_old) ? stalled + 1 : 0;
    if (stalled >= kMaxStalledSteps)
      return finish(NoProgress(sub->frame_status(), summary,
                               "f and the gradient stopped decreasing",
                               TerminationType::kFunctionTolerance));
  }
}

// The dense fixed-size Subproblem: a CMC (or product) M with its frame, a dense model A and
// the step QP of cmc/qp.hpp. Fixed sizes throughout, so a solve makes no heap allocation.
template <class Model, class M, class Cost, class Retraction>
class DenseSubproblem {
  using Point = typename M::Point;
  using Tangent = typename M::Tangent;
  static constexpr int n_max = M::kTangentSize;
  static constexpr int ng_max = M::kNumInequalities;
  using Square = Matrix<n_max, n_max>;

 public:
  DenseSubproblem(const M& manifold, const Cost& cost, const TrustRegionOptions& options,
                  const Retraction& policy, Point* x)
      : manifold_(manifold), cost_(cost), options_(options), policy_(policy), x_(x),
        n_(manifold.tangent_size()), ng_(manifold.num_inequalities()) {}

  // The CMC, the cost, its gradient and the model at *x.
  bool Linearize(Summary* summary) {
    if (!LinearizeWithCost(
            manifold_, *x_, options_.tolerances,
            [&](const typename M::Frame& fr, double* fx, Point* gx) {
              return model_.Gradient(manifold_, cost_, *x_, fr, fx, gx);
            },
            &frame_, &f_, &grad_, &d_, &theta_cone_, summary, &frame_status_))
      return false;
    num_active_ = static_cast<int>(summary->active_set.size());
    if (model_.Hessian(manifold_, cost_, *x_, grad_, options_, &frame_, &A_, summary) !=
        EvalStatus::kOk) {
      summary->termination = TerminationType::kEvaluationFailed;
      summary->message = "the model Hessian could not be evaluated";
      return false;
    }
    internal::SetZero(&G_, ng_, n_);
    internal::SetZero(&gvals_, ng_);
    manifold_.InequalityRows(frame_, 0, 0, &G_, &gvals_);
    scale_ = 1.0;  // max(1, max_i |A_ii|)
    for (int i = 0; i < n_; ++i) scale_ = std::max(scale_, std::abs(A_(i, i)));
    if constexpr (!Model::kSemidefinite) {  // a Gauss-Newton J^T J needs none of this
      if (ng_ > 0) {
        internal::SetZero(&multipliers_, ng_);
        manifold_.InequalityMultipliers(frame_, 0, &multipliers_);
        Convexify(G_, multipliers_, options_.min_damping * scale_, scale_, &A_);
      }
    }
    return true;
  }

  double cost() const { return f_; }
  void StoreMultipliers(Summary* summary) {
    cmc::internal::StoreMultipliers(manifold_, &frame_, grad_, summary);
  }
  double gradient_norm() const { return internal::Norm(theta_cone_); }
  double cost_gradient_norm() const { return internal::Norm(grad_); }
  double scale() const { return scale_; }
  int num_active() const { return num_active_; }
  FrameStatus frame_status() const { return frame_status_; }
  const Point& point() const { return *x_; }
  double point_norm() const { return x_->norm(); }

  QpInfo SolveStep(double lambda) {
    Square H = A_;
    internal::AddToDiagonal(&H, lambda);
    const BoundedVector<ng_max> b = -gvals_.cwiseMax(0.0);
    return SolveConvexQp(H, d_, G_, b, &theta_, &working_);
  }
  double Predicted() const {
    return -(internal::Dot(d_, theta_) + 0.5 * theta_.dot(internal::Mul(A_, theta_)));
  }
  // The model's largest decrease along theta_cone: |t|^4 / (2 t^T A t), infinite when the
  // model is not convex along it.
  double CauchyDecrease() const {
    const double tt = internal::SquaredNorm(theta_cone_);
    const double tAt = theta_cone_.dot(internal::Mul(A_, theta_cone_));
    return tAt > 0.0 ? tt * tt / (2.0 * tAt) : std::numeric_limits<double>::infinity();
  }
  RetractionResult Retract() {
    v_ = manifold_.ToAmbient(frame_, theta_);
    return manifold_.Retract(policy_, frame_, v_, &y_);
  }
  EvalStatus Decrease(double* f_new, double* actual) const {
    return model_.Decrease(cost_, *x_, y_, f_, f_new, actual);
  }
  double normal_motion() const { return (y_ - *x_ - v_).norm(); }
  double step_norm() const { return (y_ - *x_).norm(); }
  // A dense tangent basis mixes every variable into every coordinate: no block to damp.
  bool DampKinks(double, double) { return false; }
  bool SecondOrderCorrection(double) { return false; }
  bool KeepTrial() { return false; }
  void RestoreTrial() {}
  void Accept() { *x_ = y_; }

 private:
  const M& manifold_;
  const Cost& cost_;
  const TrustRegionOptions& options_;
  const Retraction& policy_;
  Point* x_;
  const Model model_{};
  const int n_, ng_;
  typename M::Frame frame_{};
  FrameStatus frame_status_ = FrameStatus::kOk;
  double f_ = 0.0;
  Point grad_, v_, y_;
  Tangent d_, theta_cone_, theta_;
  Square A_;
  BoundedRowsMatrix<ng_max, n_max> G_;
  BoundedVector<ng_max> gvals_, multipliers_;
  FlagList<ng_max> working_;
  int num_active_ = 0;
  double scale_ = 1.0;  // max(1, max |diag A|) before convexification: the unit of lambda
};

template <class Model, class Retraction>
class TrustRegionDriver {
 public:
  TrustRegionOptions options;
  Retraction retraction;

  template <class M, class Cost, class... Callbacks>
  Summary Solve(const M& manifold, const Cost& cost, typename M::Point* x,
                Callbacks&&... callbacks) const {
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
    DenseSubproblem<Model, M, Cost, Retraction> sub(manifold, cost, options, policy, x);
    return RunTrustRegion(options, &sub, &summary, clock, callbacks...);
  }
};

}  // namespace internal
}  // namespace cmc
