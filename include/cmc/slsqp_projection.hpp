// cmc/slsqp_projection.hpp: an optional retraction policy that solves the metric projection of
// eq. 12,
//   R_x(v) = argmin_y |y - (x + v)|^2  s.t.  h(y) = 0, g(y) >= 0,
// with NLopt's SLSQP (NLOPT_LD_SLSQP) instead of cmc's own Newton-SQP. It is a drop-in
// replacement for cmc::NewtonProjection (same Options shape, same Retract/Project templates,
// same RetractionResult), useful as an independent cross-check of the default policy and as a
// baseline in benchmarks. It needs libnlopt-cxx-dev (CMake: link cmc::nlopt); it is not part of
// the umbrella header cmc/cmc.hpp, and this is the only cmc header that includes <nlopt.hpp>.
//
//   #include <cmc/slsqp_projection.hpp>
//   cmc::SlsqpProjection::Options opts;
//   opts.max_evaluations = 100;                        // NLopt maxeval (always set)
//   cmc::SlsqpProjection slsqp(opts);
//   cmc::Vector<3> y;
//   cmc::RetractionResult r = half_sphere.Retract(slsqp, frame, v, &y);   // y = R_x(v)
//   r = half_sphere.Project(slsqp, x0, &y);            // y = nearest feasible point to x0
//   if (!r.ok()) { /* y untouched; ToString(r.status) says why */ }
//   // r.iterations: NLopt objective evaluations plus polishing steps.
//
// NLopt 2.7 pitfalls this header handles (each is a way to get a wrong "success" otherwise):
//  - SLSQP can report success (XTOL/FTOL reached, even plain SUCCESS) at an infeasible point,
//    and it returns the "best" point it saw, which is the least infeasible one when no point met
//    the constraint tolerances. So its answer is never trusted: the constraints are evaluated
//    again at the returned point, and kSuccess is reported only when
//    max(|h|, max(-g, 0)) <= options.tolerances.feasibility at the point handed back.
//  - Before certifying, the point is polished by a few Gauss-Newton steps of the projection on
//    the constraints SLSQP left active (min-norm Newton step onto them plus the tangential
//    residual): SLSQP judges progress by objective values, and |y - z|^2 is flat at the
//    projection, so on its own it stops ~1e-7 (relative) from the projection and up to its
//    constraint tolerance off the constraints. Polishing takes both to ~1e-12 and below; it
//    gives up (keeping SLSQP's point) when the steps do not contract. polish_steps = 0 turns it
//    off (raw SLSQP, e.g. for comparisons).
//  - The C++ API reports most outcomes by throwing: nlopt::roundoff_limited (SLSQP's line
//    search could not make progress; the point is often fine, so it is certified like a normal
//    return), nlopt::forced_stop (our callbacks asked to stop), std::invalid_argument (e.g. more
//    equalities than variables), std::runtime_error (generic NLOPT_FAILURE), std::bad_alloc.
//    Everything is caught here and mapped to a RetractionStatus; nothing escapes Retract/Project.
//  - NLopt rejects more equality constraints than variables: checked before NLopt is called
//    (kRankDeficient, as eq. 5 cannot hold), so the error is ours and clear.
//  - With maxeval unset NLopt has no evaluation limit and SLSQP on an empty set can loop for a
//    very long time: maxeval is always set (to at least 1).
//  - A functor that fails (EvalStatus not kOk) inside a callback must stop NLopt, or SLSQP keeps
//    going on garbage: the callback records the failure and throws nlopt::forced_stop (the C++
//    wrapper turns that into force_stop and rethrows from optimize), mapped to
//    kEvaluationFailed. A non-finite point proposed by SLSQP itself is kSolverFailed instead.
//  - NLopt's gradient layout for vector-valued constraints is row-major m x n
//    (grad[i * n + j] = d c_i / d x_j) and its inequalities are c(y) <= 0; cmc's Jacobians are
//    Eigen matrices with g >= 0. The conversion (c = -g, grad c = -J_g) happens only here.
//  - nlopt::opt stores a pointer to itself in each callback's data, so the optimizer object is
//    built and used in place, never copied.
// On any status other than kSuccess, *y is left untouched (the contract of cmc/retraction.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <limits>
#include <new>
#include <stdexcept>
#include <vector>

#include <Eigen/Core>
#include <nlopt.hpp>

#include "cmc/functor.hpp"
#include "cmc/internal/constraint_qr.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

class SlsqpProjection {
 public:
  struct Options {
    Tolerances tolerances;        // feasibility is the certificate; active/rank for polishing
    int max_evaluations = 200;    // NLopt maxeval per projection (values below 1 count as 1)
    // NLopt's step test |dy_i| < xtol_rel |y_i| (checked only at points NLopt deems feasible).
    // SLSQP itself cannot place y better than ~1e-7 (see Polish), so a tighter value only buys
    // evaluations (measured on the test CMCs: 1e-13 costs ~35% more than 1e-8 for the same
    // polished result); the polishing supplies the last digits.
    double xtol_rel = 1e-8;
    // Off by default: the objective |y - z|^2 is O(|v|^2) and tiny for small steps, so a
    // relative test on it would stop long before y is accurate.
    double ftol_rel = 0.0;
    double ftol_abs = 0.0;
    // Per-constraint tolerance handed to NLopt; <= 0 means tolerances.feasibility. NLopt uses it
    // to decide which iterates are "feasible" when it picks the point to return, so matching the
    // certificate keeps NLopt from preferring a slightly closer but uncertifiable point.
    double constraint_tolerance = 0.0;
    // Polishing steps after NLopt (0: none): the projection linearized on the constraints SLSQP
    // left active, which takes SLSQP's ~1e-7 stationarity and its constraint residual to
    // round-off (see Polish below for why SLSQP alone stops there).
    int polish_steps = 20;
    // Retract starts SLSQP at z = x + v like Project. true starts it at the frame's point x
    // (feasible, its Jacobians already known); measured on the test CMCs (without polishing)
    // that takes ~15% more evaluations and ends farther from the projection: NLopt returns its
    // best feasible point, so from x it tends to stop early on the way towards the projection.
    bool start_at_frame_point = false;
  };

  SlsqpProjection() = default;
  explicit SlsqpProjection(const Options& options) : options_(options) {}
  const Options& options() const { return options_; }
  Options& mutable_options() { return options_; }

  /// y = R_x(v): the nearest feasible point to x + v. SLSQP starts at x + v (or at the frame's
  /// point x with Options::start_at_frame_point, and also when the functors cannot be
  /// evaluated at x + v, since x is known to be fine).
  template <class M>
  RetractionResult Retract(const M& cmc, const typename M::Frame& at, const typename M::Point& v,
                           typename M::Point* y) const {
    return Solve(cmc, typename M::Point(at.x + v), &at, y);
  }

  /// y = the nearest feasible point to z (SLSQP starts at z).
  template <class M>
  RetractionResult Project(const M& cmc, const typename M::Point& z, typename M::Point* y) const {
    return Solve(cmc, z, static_cast<const typename M::Frame*>(nullptr), y);
  }

 private:
  // Constraint values and Jacobians at one point.
  template <class M>
  struct Values {
    typename M::Point x;
    typename M::EqualityValues h;
    typename M::InequalityValues g;
    typename M::EqualityJacobian J_h_x;
    typename M::InequalityJacobian J_g_x;
  };

  // What the NLopt callbacks share. NLopt evaluates the objective, the equalities and the
  // inequalities by separate calls at the same point; one evaluation per distinct point serves
  // both constraint callbacks. SLSQP's line search asks for values only (grad == NULL): those
  // points get a values-only Evaluate, so a functor whose derivative is not finite somewhere
  // (sqrt at 0) fails only if SLSQP accepts such a point.
  template <class M>
  struct Problem {
    const M* cmc = nullptr;
    const typename M::Point* z = nullptr;
    int n = 0;
    Values<M> cache;
    bool have_values = false;     // cache.h, cache.g describe cache.x
    bool have_jacobians = false;  // and so do cache.J_h_x, cache.J_g_x
    EvalStatus eval_status = EvalStatus::kOk;  // first functor failure seen in a callback
    bool nonfinite_point = false;              // SLSQP itself proposed a NaN/Inf point
    int evaluations = 0;                       // objective calls (NLopt's numevals)

    // Makes the cache describe x (with Jacobians when asked), or records why it cannot and
    // stops NLopt.
    void Update(const double* x, bool jacobians) {
      const Eigen::Map<const Eigen::VectorXd> xm(x, n);
      const bool same = have_values && std::memcmp(cache.x.data(), x, sizeof(double) * n) == 0;
      if (same && (have_jacobians || !jacobians)) return;
      if (!xm.allFinite()) {
        nonfinite_point = true;
        throw nlopt::forced_stop();
      }
      cache.x = xm;
      const EvalStatus s =
          jacobians
              ? cmc->EvaluateJacobians(cache.x, &cache.h, &cache.g, &cache.J_h_x, &cache.J_g_x)
              : cmc->Evaluate(cache.x, &cache.h, &cache.g);
      have_values = s == EvalStatus::kOk;
      have_jacobians = have_values && jacobians;
      if (s != EvalStatus::kOk) {
        eval_status = s;
        throw nlopt::forced_stop();  // the C++ wrapper calls force_stop and rethrows
      }
    }
  };

  using RowMajorMap = Eigen::Map<Eigen::Matrix<double, Dynamic, Dynamic, Eigen::RowMajor>>;

  template <class M>
  static double Objective(unsigned n, const double* x, double* grad, void* data) {
    auto* p = static_cast<Problem<M>*>(data);
    ++p->evaluations;
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    if (!xm.allFinite()) {
      p->nonfinite_point = true;
      throw nlopt::forced_stop();
    }
    const typename M::Point r = xm - *p->z;
    if (grad != nullptr) Eigen::Map<Eigen::VectorXd>(grad, n) = 2.0 * r;
    return r.squaredNorm();
  }

  // h(y) = 0 as NLopt's vector-valued equality c(y) = h(y).
  template <class M>
  static void Equalities(unsigned m, double* result, unsigned n, const double* x, double* grad,
                         void* data) {
    auto* p = static_cast<Problem<M>*>(data);
    p->Update(x, grad != nullptr);
    Eigen::Map<Eigen::VectorXd>(result, m) = p->cache.h;
    if (grad != nullptr) RowMajorMap(grad, m, n) = p->cache.J_h_x;
  }

  // g(y) >= 0 as NLopt's vector-valued inequality c(y) = -g(y) <= 0.
  template <class M>
  static void Inequalities(unsigned m, double* result, unsigned n, const double* x, double* grad,
                           void* data) {
    auto* p = static_cast<Problem<M>*>(data);
    p->Update(x, grad != nullptr);
    Eigen::Map<Eigen::VectorXd>(result, m) = -p->cache.g;
    if (grad != nullptr) RowMajorMap(grad, m, n) = -p->cache.J_g_x;
  }

  template <class M>
  RetractionResult Solve(const M& cmc, const typename M::Point& z, const typename M::Frame* frame,
                         typename M::Point* y_out) const {
    const Tolerances& tol = options_.tolerances;
    RetractionResult result;
    result.violation = std::numeric_limits<double>::infinity();
    if (!z.allFinite()) {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }

    Problem<M> problem;
    problem.cmc = &cmc;
    problem.z = &z;
    problem.n = static_cast<int>(z.size());
    // The frame's values at x are reused when SLSQP starts there (a frame that could not
    // evaluate them is no start).
    const bool frame_ok = frame != nullptr && frame->status != FrameStatus::kEvaluationFailed;
    bool from_frame = frame_ok && options_.start_at_frame_point;
    double viol_z = std::numeric_limits<double>::infinity();  // violation at z, when known
    if (!from_frame) {
      problem.cache.x = z;
      if (cmc.EvaluateJacobians(z, &problem.cache.h, &problem.cache.g, &problem.cache.J_h_x,
                                &problem.cache.J_g_x) == EvalStatus::kOk) {
        viol_z = M::Violation(problem.cache.h, problem.cache.g);
      } else if (frame_ok) {
        from_frame = true;  // z is outside the functors' domain; x is not
      } else {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
    }
    if (from_frame) {
      problem.cache.x = frame->x;
      problem.cache.h = frame->h;
      problem.cache.g = frame->g;
      problem.cache.J_h_x = frame->J_h_x;
      problem.cache.J_g_x = frame->J_g_x;
      typename M::EqualityValues hz;
      typename M::InequalityValues gz;
      if (cmc.Evaluate(z, &hz, &gz) == EvalStatus::kOk) viol_z = M::Violation(hz, gz);
    }
    problem.have_values = true;
    problem.have_jacobians = true;
    const typename M::Point start = problem.cache.x;
    const int n = problem.n;
    const int nh = static_cast<int>(problem.cache.h.size());
    const int ng = static_cast<int>(problem.cache.g.size());
    result.violation = M::Violation(problem.cache.h, problem.cache.g);
    // NLopt would throw invalid_argument ("too many equality constraints"); eq. 5 cannot hold.
    if (nh > n) {
      result.status = RetractionStatus::kRankDeficient;
      return result;
    }

    // A feasible target is its own projection: hand it back exactly. (SLSQP would get there too,
    // but only up to its line-search round-off, which the derivative check DR_x(0) = id notices
    // for small steps in the interior.)
    if (viol_z <= tol.feasibility) {
      *y_out = z;
      result.violation = viol_z;
      result.status = RetractionStatus::kSuccess;
      return result;
    }

    std::vector<double> y(start.data(), start.data() + n);
    bool usable = false;  // NLopt left a point worth certifying in y
    RetractionStatus failure = RetractionStatus::kSolverFailed;
    try {
      nlopt::opt opt(nlopt::LD_SLSQP, static_cast<unsigned>(n));
      opt.set_min_objective(&SlsqpProjection::Objective<M>, &problem);
      const double ctol =
          options_.constraint_tolerance > 0.0 ? options_.constraint_tolerance : tol.feasibility;
      if (nh > 0)
        opt.add_equality_mconstraint(&SlsqpProjection::Equalities<M>, &problem,
                                     std::vector<double>(nh, ctol));
      if (ng > 0)
        opt.add_inequality_mconstraint(&SlsqpProjection::Inequalities<M>, &problem,
                                       std::vector<double>(ng, ctol));
      opt.set_maxeval(std::max(1, options_.max_evaluations));
      opt.set_xtol_rel(options_.xtol_rel);
      opt.set_ftol_rel(options_.ftol_rel);
      opt.set_ftol_abs(options_.ftol_abs);
      double f = 0.0;
      try {
        // Whatever the result code (SUCCESS, XTOL_REACHED, MAXEVAL_REACHED, ...), y is only a
        // candidate: it is certified below.
        opt.optimize(y, f);
        usable = true;
      } catch (const nlopt::roundoff_limited&) {
        usable = true;  // the line search stalled; the point is often the answer: certify it
      }
    } catch (const nlopt::forced_stop&) {
      if (problem.eval_status != EvalStatus::kOk) {
        failure = RetractionStatus::kEvaluationFailed;
      } else {
        failure = RetractionStatus::kSolverFailed;  // non-finite point from SLSQP
      }
    } catch (const std::bad_alloc&) {
      failure = RetractionStatus::kSolverFailed;
    } catch (const std::invalid_argument&) {
      failure = RetractionStatus::kSolverFailed;
    } catch (const std::exception&) {
      // Generic NLOPT_FAILURE (SLSQP's "inequality constraints incompatible", "more than 3n
      // iterations in LSQ subproblem", ...): the point may be anything, so it is not certified.
      failure = RetractionStatus::kSolverFailed;
    } catch (...) {
      failure = RetractionStatus::kSolverFailed;
    }
    result.iterations = problem.evaluations;
    if (!usable) {
      result.status = failure;
      return result;
    }

    // Certify (after polishing) the point NLopt returned; never trust its status.
    Values<M> s;
    s.x = Eigen::Map<const Eigen::VectorXd>(y.data(), n);
    if (!s.x.allFinite()) {
      result.status = RetractionStatus::kSolverFailed;
      return result;
    }
    RetractionStatus polish = RetractionStatus::kSuccess;
    double viol = std::numeric_limits<double>::infinity();
    if (cmc.EvaluateJacobians(s.x, &s.h, &s.g, &s.J_h_x, &s.J_g_x) == EvalStatus::kOk) {
      viol = M::Violation(s.h, s.g);
      polish = Polish(cmc, z, &s, &viol, &result.iterations);
    } else if (cmc.Evaluate(s.x, &s.h, &s.g) == EvalStatus::kOk) {
      // Values but no finite Jacobian at SLSQP's point (its line search only needed values):
      // certify without polishing.
      viol = M::Violation(s.h, s.g);
      polish = RetractionStatus::kEvaluationFailed;
    } else {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }
    result.violation = viol;
    if (viol <= tol.feasibility) {
      *y_out = s.x;
      result.status = RetractionStatus::kSuccess;
      return result;
    }
    // Not certifiable: NLopt stopped (converged, gave up or hit maxeval) off the constraints.
    result.status = polish != RetractionStatus::kSuccess ? polish : RetractionStatus::kNotConverged;
    return result;
  }

  // Polishing, after NLopt. SLSQP decides convergence from objective values in its line search,
  // and |y - z|^2 is flat to second order at the projection, so SLSQP's point is stationary
  // only to ~sqrt(machine eps) relative (measured: |Proj_Omega(B^T (z - y))| up to ~1e-6 on
  // Big12, whatever xtol_rel), and it may sit a little off the constraints (within NLopt's
  // tolerance, or further when it gave up). Each step here is the linearized projection
  // restricted to the constraints SLSQP left active (the equalities and the inequalities within
  // Tolerances::active of their boundary, which includes the violated ones):
  //   d = argmin |y + d - z|^2  s.t.  c_A + J_A d = 0,
  // i.e. a min-norm Newton step onto the constraints plus the projection of the residual onto
  // their tangent space. It uses gradients, not objective differences, so it reaches round-off;
  // it is Gauss-Newton (no constraint curvature), linear with rate ~ curvature * |y - z|. SLSQP
  // keeps the work it is good at: finding the active set from any start. A step is taken only
  // while its multipliers have the sign of a projection (else SLSQP's active set is not the
  // projection's and the step would pin a constraint the projection leaves), it keeps the other
  // inequalities feasible, and it does not increase the violation beyond the polishing target;
  // an iterate is kept only if the step from it is at most 0.9 times the previous one (the
  // step length estimates the remaining error; Gauss-Newton diverges once |y - z| exceeds the
  // radius of curvature, and then SLSQP's own point is the one returned). Returns kRankDeficient / kEvaluationFailed when a step cannot be computed at an infeasible
  // point, kSuccess otherwise (whether or not the point became feasible).
  template <class M>
  RetractionStatus Polish(const M& cmc, const typename M::Point& z, Values<M>* s, double* viol,
                          int* iterations) const {
    using Point = typename M::Point;
    using Qr = internal::ConstraintQrFor<M>;
    constexpr int NG = M::kNumInequalities;
    const Tolerances& tol = options_.tolerances;
    const int nh = static_cast<int>(s->h.size());
    const int ng = static_cast<int>(s->g.size());
    // Polish below the certificate: a point certified at exactly the threshold would make a
    // later, independent re-evaluation (the caller's MaxViolation) flip on round-off.
    const double target = 1e-3 * tol.feasibility;
    Values<M> best = *s;  // the last iterate whose step proved to contract
    double best_viol = *viol;
    double previous_step = std::numeric_limits<double>::infinity();
    RetractionStatus status = RetractionStatus::kSuccess;
    for (int k = 0; k <= options_.polish_steps; ++k) {
      // Constraints SLSQP left active (and the violated ones), in index order.
      FlagList<NG> in_rows(ng);
      int nr = 0;
      for (int i = 0; i < ng; ++i) {
        bool active = false;
        if constexpr (NG != 0) {
          active = s->g[i] <= tol.active * std::max(1.0, s->J_g_x.row(i).norm());
        }
        in_rows[i] = active;
        nr += active ? 1 : 0;
      }
      // (Sized exactly rather than with head(): Eigen asserts on head() of a max-size-0 vector.)
      IndexList<NG> rows(nr);
      for (int i = 0, j = 0; i < ng; ++i)
        if (in_rows[i]) rows[j++] = i;
      const typename Qr::Stack A = internal::StackGradients<M>(s->J_h_x, s->J_g_x, rows);
      Qr qr;
      qr.Compute(A, tol.rank);
      if (!qr.full_rank()) {
        if (*viol > tol.feasibility) status = RetractionStatus::kRankDeficient;
        break;
      }
      typename Qr::Coeffs rhs(nh + nr);
      rhs.head(nh) = -s->h;
      for (int j = 0; j < nr; ++j) rhs[nh + j] = -s->g[rows[j]];
      const Point d_p = qr.MinNormSolve(rhs);
      const Point r = z - s->x - d_p;
      // z - (y + d) = A c: c are the multipliers of the step (c = -lambda for inequalities).
      const typename Qr::Coeffs c = qr.LeastSquares(r);
      bool signs_ok = true;
      // (A plain loop: Eigen's vectorized maxCoeff on a max-size-1 vector draws a spurious
      // -Warray-bounds from GCC 12.)
      double cmax = 0.0;
      for (int j = 0; j < nh + nr; ++j) cmax = std::max(cmax, std::abs(c[j]));
      const double cscale = 1e-8 * (1.0 + cmax);
      for (int j = 0; j < nr; ++j) signs_ok = signs_ok && c[nh + j] <= cscale;
      // Wrong signs: SLSQP's active set is not the projection's; only restore feasibility.
      if (!signs_ok && *viol <= tol.feasibility) break;
      const Point d = signs_ok ? Point(d_p + r - A.lazyProduct(c)) : d_p;
      const double step = d.norm();
      if (!std::isfinite(step)) {
        if (*viol > tol.feasibility) status = RetractionStatus::kRankDeficient;
        break;
      }
      // The step length estimates the distance to the projection: the iterate is kept only when
      // it shrank (Gauss-Newton diverges when |y - z| exceeds the radius of curvature; then
      // SLSQP's point is the better one).
      if (k > 0 && !(step <= 0.9 * previous_step)) break;
      best = *s;
      best_viol = *viol;
      previous_step = step;
      if (k == options_.polish_steps) break;
      Values<M> t;
      t.x = s->x + d;
      ++*iterations;
      if (cmc.EvaluateJacobians(t.x, &t.h, &t.g, &t.J_h_x, &t.J_g_x) != EvalStatus::kOk) {
        if (*viol > tol.feasibility) status = RetractionStatus::kEvaluationFailed;
        break;
      }
      const double tv = M::Violation(t.h, t.g);
      bool others_ok = true;
      for (int i = 0; i < ng; ++i) others_ok = others_ok && (in_rows[i] || t.g[i] >= -target);
      if (!others_ok || !(tv <= std::max(*viol, target))) break;
      *s = t;
      *viol = tv;
      if (step <= 1e-15 * (1.0 + s->x.norm())) {  // converged: a round-off step cannot hurt
        best = *s;
        best_viol = *viol;
        break;
      }
    }
    *s = best;
    *viol = best_viol;
    return status;
  }

  Options options_;
};

}  // namespace cmc
