// cmc/slsqp_projection.hpp: an optional retraction policy that solves the metric projection of
// eq. 12,
//   R_x(v) = argmin_y |y - (x + v)|^2  s.t.  h(y) = 0, g(y) >= 0,
// with NLopt's SLSQP (NLOPT_LD_SLSQP) instead of cmc's own Newton-SQP. It is a drop-in
// replacement for cmc::NewtonProjection (same Options shape, same Retract/Project templates,
// same RetractionResult, IsValid), useful as an independent cross-check of the default policy
// and as a baseline in benchmarks. It needs libnlopt-cxx-dev (CMake: link cmc::nlopt); it is not
// part of the umbrella header cmc/cmc.hpp, and this is the only cmc header that includes
// <nlopt.hpp>.
//
//   #include <cmc/slsqp_projection.hpp>
//   cmc::SlsqpProjection::Options opts;
//   opts.max_evaluations = 100;                        // NLopt evaluations per projection
//   cmc::SlsqpProjection slsqp(opts);
//   cmc::Vector<3> y;
//   cmc::RetractionResult r = half_sphere.Retract(slsqp, frame, v, &y);   // y = R_x(v)
//   r = half_sphere.Project(slsqp, x0, &y);            // y = nearest feasible point to x0
//   if (!r.ok()) { /* y untouched; ToString(r.status) says why */ }
//   // r.iterations: NLopt objective evaluations and restoration steps (which share
//   // max_evaluations), plus polishing steps, over all SLSQP runs.
//
// NLopt 2.7 pitfalls this header handles (each is a way to get a wrong "success" otherwise):
//  - SLSQP can report success (XTOL/FTOL reached, even plain SUCCESS) at an infeasible point
//    (from a far start: 140 off the constraints from 1e6 away), and it returns the "best" point
//    it saw. So its answer is never trusted: the constraints are evaluated again at the
//    returned point; a feasible point is certified as the projection only by the KKT test below
//    (kSuccess), otherwise it is kInexact.
//  - An infeasible answer is not the end: SLSQP runs again from it (a fresh quasi-Newton
//    matrix; from far away each run gains orders of magnitude), or, when the violation is
//    stationary there (a symmetric start such as the half-sphere from (0, 0, -2), or an empty
//    set), from a point perturbed along the null space of the violated constraints' Jacobian
//    (the `descent` hint first). At most Options::max_restarts further runs, sharing one
//    max_evaluations budget; a stationary violation at the end is kInfeasible, anything else
//    kNotConverged. From ~1e9 away SLSQP can stop after three evaluations a few ulps from its
//    start: a run that does not halve the violation is no progress, and Gauss-Newton steps on
//    the violation (which share the budget) come before the next run.
//  - From a far start on an empty set SLSQP can run off to |y| ~ 1e14, where two parallel
//    planes 0.01 apart both evaluate to exactly 0. A point where a row at its boundary cannot
//    be evaluated to the feasibility tolerance (Resolvable) is not accepted as feasible; unless
//    it is certified, it starts the next run. One refused only for inequalities on their
//    boundary is polished again with them aimed a little inside.
//  - The objective is 0.5 |y - z|^2: its Hessian is the identity, SLSQP's initial quasi-Newton
//    matrix, so the first step on linear constraints is the projection itself (|y - z|^2 made
//    it aim at the reflection 2 z - y, and from far away SLSQP never recovered).
//  - After each run the point is polished by Gauss-Newton steps of the projection on the
//    constraints SLSQP left active (dropping those whose multiplier has the wrong sign): SLSQP
//    judges progress by objective values, and |y - z|^2 is flat at the projection, so on its own
//    it stops ~1e-7 (relative) from the projection and up to its constraint tolerance off the
//    constraints. The last polishing step, computed at the returned point, is the KKT
//    certificate: right multiplier signs and a step of at most optimality_tolerance (1 + |y| +
//    |z - y|). A step that lands off its rows by the round-off of z - y (1e-7 from 1e9 away)
//    is corrected back onto them before it is judged. polish_steps = 0 turns polishing off
//    (raw SLSQP, e.g. for comparisons; its answers are then kInexact).
//  - The C++ API reports most outcomes by throwing: nlopt::roundoff_limited (SLSQP's line
//    search could not make progress; the point is often fine, so it is certified like a normal
//    return), std::runtime_error (generic NLOPT_FAILURE, e.g. SLSQP's "more than 3n iterations
//    in LSQ subproblem": the wrapper has stored SLSQP's point first, so it is treated like a
//    return too), nlopt::forced_stop (our callbacks asked to stop), std::invalid_argument,
//    std::bad_alloc. Everything is caught here and mapped to a RetractionStatus; nothing escapes
//    Retract/Project.
//  - NLopt rejects more equality constraints than variables: checked before NLopt is called
//    (kRankDeficient, as eq. 5 cannot hold), so the error is ours and clear.
//  - With maxeval unset NLopt has no evaluation limit and SLSQP on an empty set can loop for a
//    very long time: maxeval is always set (to what is left of max_evaluations, at least 1).
//  - A functor that fails (EvalStatus not kOk) inside a callback must stop NLopt, or SLSQP keeps
//    going on garbage: the callback records the failure and throws nlopt::forced_stop (the C++
//    wrapper turns that into force_stop and rethrows from optimize), mapped to
//    kEvaluationFailed. A non-finite point proposed by SLSQP itself is kSolverFailed instead.
//  - NLopt's gradient layout for vector-valued constraints is row-major m x n
//    (grad[i * n + j] = d c_i / d x_j) and its inequalities are c(y) <= 0; cmc's Jacobians are
//    Eigen matrices with g >= 0. The conversion (c = -g, grad c = -J_g) happens only here.
//  - nlopt::opt stores a pointer to itself in each callback's data, so the optimizer object is
//    built and used in place, never copied.
// On any status other than kSuccess and kInexact, *y is left untouched (cmc/retraction.hpp).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <limits>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>
#ifdef CMC_PW_TRACE
#include <cstdio>
#endif

#include <Eigen/Core>
#include <nlopt.hpp>

#include "cmc/functor.hpp"
#include "cmc/internal/constraint_qr.hpp"
#include "cmc/newton_projection.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

class SlsqpProjection {
 public:
  struct Options {
    Tolerances tolerances;        // feasibility is the certificate; active/rank for polishing
    // NLopt evaluations per projection, shared with the Gauss-Newton restoration steps
    // between runs (values below 1 count as 1).
    int max_evaluations = 200;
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
    // kSuccess needs the last polishing step (the Gauss-Newton projection step on the active
    // constraints, with multipliers of the right sign) to be at most this times
    // (1 + |y| + |z - y|); a feasible point that fails the test is kInexact. In (0, 1).
    double optimality_tolerance = 1e-10;
    // Further SLSQP runs when one stops short (infeasible, or feasible but not certified): from
    // its answer, or from a perturbation of it where the violation is stationary (>= 0).
    int max_restarts = 4;
  };

  SlsqpProjection() = default;
  explicit SlsqpProjection(const Options& options) : options_(options) {}
  const Options& options() const { return options_; }
  Options& mutable_options() { return options_; }

  /// False (with the reason in *why) when the options cannot give a meaningful projection.
  /// Drivers check this before a solve; Retract/Project do not.
  bool IsValid(std::string* why = nullptr) const {
    const auto fail = [&](const std::string& m) {
      if (why != nullptr) *why = "SlsqpProjection: " + m;
      return false;
    };
    std::string t;
    if (!options_.tolerances.IsValid(&t)) return fail("tolerances: " + t);
    if (options_.max_evaluations < 1)
      return fail("max_evaluations must be at least 1 (is " +
                  std::to_string(options_.max_evaluations) + ")");
    if (!(options_.xtol_rel >= 0.0 && options_.xtol_rel < 1.0))
      return fail("xtol_rel must be in [0, 1)");
    if (!(options_.ftol_rel >= 0.0 && options_.ftol_rel < 1.0))
      return fail("ftol_rel must be in [0, 1)");
    if (!(options_.ftol_abs >= 0.0 && std::isfinite(options_.ftol_abs)))
      return fail("ftol_abs must be finite and non-negative");
    if (!(options_.constraint_tolerance < 1.0))
      return fail("constraint_tolerance must be below 1 (<= 0: tolerances.feasibility)");
    if (options_.polish_steps < 0) return fail("polish_steps must be non-negative");
    if (!(options_.optimality_tolerance > 0.0 && options_.optimality_tolerance < 1.0))
      return fail("optimality_tolerance must be in (0, 1)");
    if (options_.max_restarts < 0) return fail("max_restarts must be non-negative");
    return true;
  }

  /// y = R_x(v): the nearest feasible point to x + v. SLSQP starts at x + v (or at the frame's
  /// point x with Options::start_at_frame_point, and also when the functors cannot be
  /// evaluated at x + v, since x is known to be fine).
  template <class M>
  RetractionResult Retract(const M& cmc, const typename M::Frame& at, const typename M::Point& v,
                           typename M::Point* y) const {
    return Solve(cmc, typename M::Point(at.x + v), &at, y);
  }

  /// y = the nearest feasible point to z (SLSQP starts at z). `descent` (optional): the
  /// direction to prefer when a run ends where the violation is stationary (a symmetric start);
  /// drivers pass -grad f at x0.
  template <class M>
  RetractionResult Project(const M& cmc, const typename M::Point& z, typename M::Point* y,
                           const typename M::Point* descent = nullptr) const {
    return Solve(cmc, z, static_cast<const typename M::Frame*>(nullptr), y, descent);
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
    double inverse_scale = 1.0;  // the objective is 0.5 |y - z|^2 * inverse_scale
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
      if (!internal::AllFinite(xm)) {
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
    if (!internal::AllFinite(xm)) {
      p->nonfinite_point = true;
      throw nlopt::forced_stop();
    }
    const typename M::Point r = xm - *p->z;
    if (grad != nullptr) Eigen::Map<Eigen::VectorXd>(grad, n) = p->inverse_scale * r;
    return 0.5 * p->inverse_scale * r.squaredNorm();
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

  // One SLSQP run from *y (in: the start, whose values and Jacobians are in problem->cache;
  // out: NLopt's point) with at most `maxeval` objective evaluations. kSuccess: *y is a
  // candidate to certify, whatever NLopt's result code said.
  template <class M>
  RetractionStatus RunSlsqp(Problem<M>* problem, int maxeval, std::vector<double>* y) const {
    const Tolerances& tol = options_.tolerances;
    const int nh = static_cast<int>(problem->cache.h.size());
    const int ng = static_cast<int>(problem->cache.g.size());
    try {
      nlopt::opt opt(nlopt::LD_SLSQP, static_cast<unsigned>(problem->n));
      opt.set_min_objective(&SlsqpProjection::Objective<M>, problem);
      const double ctol =
          options_.constraint_tolerance > 0.0 ? options_.constraint_tolerance : tol.feasibility;
      if (nh > 0)
        opt.add_equality_mconstraint(&SlsqpProjection::Equalities<M>, problem,
                                     std::vector<double>(nh, ctol));
      if (ng > 0)
        opt.add_inequality_mconstraint(&SlsqpProjection::Inequalities<M>, problem,
                                       std::vector<double>(ng, ctol));
      opt.set_maxeval(std::max(1, maxeval));
      opt.set_xtol_rel(options_.xtol_rel);
      opt.set_ftol_rel(options_.ftol_rel);
      opt.set_ftol_abs(options_.ftol_abs);
      double f = 0.0;
      try {
        // Whatever the result code (SUCCESS, XTOL_REACHED, MAXEVAL_REACHED, ...), y is only a
        // candidate: it is certified by the caller.
        const nlopt::result code = opt.optimize(*y, f);
#ifdef CMC_PW_TRACE
        std::fprintf(stderr, "  nlopt code %d\n", int(code));
#endif
        (void)code;
      } catch (const nlopt::roundoff_limited&) {
#ifdef CMC_PW_TRACE
        std::fprintf(stderr, "  nlopt roundoff\n");
#endif
        // The line search stalled; the point (stored before the throw) is often the answer.
      } catch (const nlopt::forced_stop&) {
        throw;
      } catch (const std::invalid_argument&) {
        throw;
      } catch (const std::bad_alloc&) {
        throw;
      } catch (const std::runtime_error& e) {
#ifdef CMC_PW_TRACE
        std::fprintf(stderr, "  nlopt runtime %s\n", e.what());
#endif
        // Generic NLOPT_FAILURE (SLSQP's "more than 3n iterations in LSQ subproblem", ...):
        // the wrapper stored SLSQP's point before throwing; it is judged like any other.
      }
    } catch (const nlopt::forced_stop&) {
      return problem->eval_status != EvalStatus::kOk ? RetractionStatus::kEvaluationFailed
                                                     : RetractionStatus::kSolverFailed;
    } catch (...) {
      return RetractionStatus::kSolverFailed;  // invalid_argument, bad_alloc, anything else
    }
    return RetractionStatus::kSuccess;
  }

  template <class M>
  RetractionResult Solve(const M& cmc, const typename M::Point& z, const typename M::Frame* frame,
                         typename M::Point* y_out,
                         const typename M::Point* descent = nullptr) const {
    using Point = typename M::Point;
    const Tolerances& tol = options_.tolerances;
    RetractionResult result;
    result.violation = std::numeric_limits<double>::infinity();
    if (!internal::AllFinite(z)) {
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
    const int n = problem.n;
    const int nh = static_cast<int>(problem.cache.h.size());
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

    const int budget = std::max(1, options_.max_evaluations);
    Values<M> start = problem.cache;
    Values<M> feasible;  // the last feasible, uncertified answer
    bool have_feasible = false;
    double feasible_violation = 0.0;
    int polishing = 0;  // polishing steps, over all runs
    int restoration = 0;  // restoration steps, over all runs (they count against `budget`)
    int perturbations = 0;
    RetractionStatus failure = RetractionStatus::kNotConverged;
    for (int run = 0; run <= options_.max_restarts; ++run) {
      const int left = budget - problem.evaluations - restoration;
      if (left <= 0) break;
      problem.cache = start;
      problem.inverse_scale = 1.0 / DistanceScale<M>(z, start);
      problem.have_values = true;
      problem.have_jacobians = true;
      std::vector<double> y(start.x.data(), start.x.data() + n);
      const RetractionStatus ran = RunSlsqp(&problem, left, &y);
      result.iterations = problem.evaluations + restoration + polishing;
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "run %d: status %s\n", run, ToString(ran));
#endif
      if (ran != RetractionStatus::kSuccess) {
        failure = ran;
        break;
      }
      Values<M> s;
      s.x = Eigen::Map<const Eigen::VectorXd>(y.data(), n);
      if (!internal::AllFinite(s.x)) {
        failure = RetractionStatus::kSolverFailed;
        break;
      }
      bool certified = false;
      double viol = std::numeric_limits<double>::infinity();
      const bool have_jacobians =
          cmc.EvaluateJacobians(s.x, &s.h, &s.g, &s.J_h_x, &s.J_g_x) == EvalStatus::kOk;
      if (have_jacobians) {
        viol = M::Violation(s.h, s.g);
        const int before = polishing;
        certified =
            Polish(cmc, z, options_.polish_steps, /*inside=*/false, &s, &viol, &polishing);
        if (viol <= tol.feasibility && !Resolvable(s, tol.feasibility) &&
            EqualitiesResolvable(s, tol.feasibility)) {
          // Only inequalities on their boundary are at fault (far from the origin a polished
          // point lands on g_i = 0 exactly, below their round-off): polish again with them
          // aimed a little inside, within what is left of this run's polishing steps (one at
          // least; the caps allow polish_steps + 1 per run).
          Values<M> u = s;
          double u_viol = viol;
          const bool u_certified =
              Polish(cmc, z, options_.polish_steps - (polishing - before) + 1,
                     /*inside=*/true, &u, &u_viol, &polishing);
          if (u_viol <= tol.feasibility && Resolvable(u, tol.feasibility)) {
            s = u;
            viol = u_viol;
            certified = u_certified;
          }
        }
      } else if (cmc.Evaluate(s.x, &s.h, &s.g) == EvalStatus::kOk) {
        // Values but no finite Jacobian at SLSQP's point (its line search only needed values):
        // judged without polishing, and never certified (no KKT test without gradients).
        viol = M::Violation(s.h, s.g);
      } else {
        failure = RetractionStatus::kEvaluationFailed;
        break;
      }
      result.iterations = problem.evaluations + restoration + polishing;
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "run %d: start viol %g -> %g certified %d evals %d |y| %g\n", run, M::Violation(start.h, start.g), viol, int(certified), problem.evaluations, s.x.norm());
#endif
      if (viol <= tol.feasibility && have_jacobians && !Resolvable(s, tol.feasibility)) {
        // SLSQP ran off to where a row at its boundary cannot be evaluated to the tolerance
        // (two parallel planes 0.01 apart both round to 0 at |y| ~ 1e14): that is no feasible
        // point, whatever the values say. Unless polishing certified it as the projection, it
        // is still a start for the next run: from 1e8 away SLSQP can stop at such a point 4e5
        // from a projection that is O(1), and the next run goes on towards it. (A feasible
        // point of an earlier run, if any, is still returned as kInexact.)
        failure = RetractionStatus::kNotConverged;
        if (certified) break;
        start = s;
        continue;
      }
      if (viol <= tol.feasibility) {
        if (certified) {
          *y_out = s.x;
          result.violation = viol;
          result.status = RetractionStatus::kSuccess;
          return result;
        }
        // Feasible but not certified: SLSQP again from there, with a fresh quasi-Newton matrix.
        feasible = s;
        feasible_violation = viol;
        have_feasible = true;
        if (!have_jacobians) break;
        start = s;
        continue;
      }
      result.violation = viol;
      if (!have_jacobians) {
        failure = RetractionStatus::kEvaluationFailed;
        break;
      }
      const internal::ViolatedRows<M> v(s.h, s.g, s.J_h_x, s.J_g_x);
      const internal::ViolatedRows<M> v0(start.h, start.g, start.J_h_x, start.J_g_x);
      // Stationary violation above the tolerance: a local minimum (the set looks empty) or a
      // saddle (a symmetric start). Step off along the null space of J_V and run again. A run
      // that did not even halve theta counts as no progress: from ~1e9 away SLSQP can stop
      // (XTOL_REACHED after three evaluations) a few ulps from its start, and run after run
      // from there would use up the restarts without Restore ever being tried.
      if (v.Stationary(s.x.norm(), kStationary) ||
          !(v.theta() < kRunProgress * v0.theta())) {
        const bool stationary = v.Stationary(s.x.norm(), kStationary);
        failure = stationary ? RetractionStatus::kInfeasible : RetractionStatus::kNotConverged;
        const internal::ViolationNullSpace<M> null(v);
        bool moved = false;
        for (int attempt = 0; stationary && !null.empty() && !moved &&
                              attempt < null.kCandidates;
             ++attempt) {
          Point p;
          if (!null.Direction((perturbations + attempt) % null.kCandidates, descent, &p))
            continue;
          Values<M> t;
          t.x = s.x + (kPerturbation * (1.0 + s.x.norm())) * p;
          if (cmc.EvaluateJacobians(t.x, &t.h, &t.g, &t.J_h_x, &t.J_g_x) != EvalStatus::kOk)
            continue;
          start = t;
          moved = true;
        }
        if (moved) {
          ++perturbations;
          continue;
        }
        if (stationary) break;  // nothing to perturb along: J_V has full column rank
        // No progress where theta is not stationary (from far away SLSQP's line search gives
        // up at once, or it returns its start): Gauss-Newton steps towards the constraints,
        // then SLSQP again from there.
        const int steps =
            std::min(kMaxRestorationSteps, budget - problem.evaluations - restoration);
        if (steps > 0 && Restore(cmc, steps, &s, &restoration)) {
          result.iterations = problem.evaluations + restoration + polishing;
          start = s;
          continue;
        }
      } else {
        failure = RetractionStatus::kNotConverged;
      }
      start = s;  // progress (or no stationary point yet): run again from SLSQP's answer
    }
    if (have_feasible) {
      *y_out = feasible.x;
      result.violation = feasible_violation;
      result.status = RetractionStatus::kInexact;
      return result;
    }
    result.status = failure;
    return result;
  }

  // False when a row at its boundary (an equality, or an inequality with g_i below the bound)
  // has an evaluation round-off above the feasibility tolerance: 16 eps |grad c_i| (1 + |y|)
  // estimates the rounding of sum_j a_ij y_j, so there a value within the tolerance is luck.
  template <class M>
  static bool Resolvable(const Values<M>& s, double feasibility) {
    if (!EqualitiesResolvable(s, feasibility)) return false;
    if constexpr (M::kNumInequalities != 0) {
      const double unit = RoundoffUnit(s.x);
      for (int i = 0; i < s.g.size(); ++i) {
        const double bound = unit * s.J_g_x.row(i).norm();
        if (bound > feasibility && s.g[i] <= bound) return false;
      }
    }
    return true;
  }

  // The equality part of Resolvable.
  template <class M>
  static bool EqualitiesResolvable(const Values<M>& s, double feasibility) {
    if constexpr (M::kNumEqualities != 0) {
      const double unit = RoundoffUnit(s.x);
      for (int i = 0; i < s.h.size(); ++i)
        if (unit * s.J_h_x.row(i).norm() > feasibility) return false;
    }
    (void)s, (void)feasibility;
    return true;
  }

  // Resolvable's round-off of a row per unit of its gradient's norm at y.
  template <class Point>
  static double RoundoffUnit(const Point& y) {
    return 16.0 * std::numeric_limits<double>::epsilon() * (1.0 + y.norm());
  }

  // The value a second polishing aims an inequality at when the first one ended on its boundary
  // where Resolvable refuses it: twice its round-off bound inside where that bound exceeds the
  // feasibility tolerance, else 0 (an inequality-only polygon whose nearest point is 3e7 from
  // the origin; the Newton policy's restoration aims inside the same way).
  template <class M>
  static double InsideTarget(const Values<M>& s, int i, double feasibility) {
    if constexpr (M::kNumInequalities != 0) {
      const double bound = RoundoffUnit(s.x) * s.J_g_x.row(i).norm();
      return bound > feasibility ? 2.0 * bound : 0.0;
    }
    (void)s, (void)i, (void)feasibility;
    return 0.0;
  }

  // The objective's scale for a run from `start`: the distance to z, or to the constraints to
  // first order (|c_i| / |grad c_i|), whichever is larger, and at least 1. SLSQP's subproblem
  // loses its accuracy when the objective's gradient dwarfs the constraints' (from 1e6 away it
  // stopped 140 off a triangle), and its line search gives up at a far start where the
  // unscaled gradient is zero; with the objective divided by this, the first step is the same
  // projection step and both stay O(1).
  template <class M>
  static double DistanceScale(const typename M::Point& z, const Values<M>& start) {
    double scale = std::max(1.0, (z - start.x).norm());
    for (int i = 0; i < start.h.size(); ++i) {
      if constexpr (M::kNumEqualities != 0) {
        const double norm = start.J_h_x.row(i).norm();
        if (norm > 0.0) scale = std::max(scale, std::abs(start.h[i]) / norm);
      }
    }
    for (int i = 0; i < start.g.size(); ++i) {
      if constexpr (M::kNumInequalities != 0) {
        const double norm = start.J_g_x.row(i).norm();
        if (norm > 0.0 && start.g[i] < 0.0) scale = std::max(scale, -start.g[i] / norm);
      }
    }
    return scale;
  }

  // Gauss-Newton steps on the violation theta (internal::ViolatedRows), with backtracking,
  // until y is feasible, a step fails, or max_steps; each step counts in *iterations. True
  // when theta decreased.
  template <class M>
  bool Restore(const M& cmc, int max_steps, Values<M>* s, int* iterations) const {
    const double theta_start = internal::ViolationTheta(s->h, s->g);
    for (int k = 0; k < max_steps; ++k) {
      if (M::Violation(s->h, s->g) <= options_.tolerances.feasibility) break;
      const internal::ViolatedRows<M> v(s->h, s->g, s->J_h_x, s->J_g_x);
      const typename M::Point step = v.LevenbergMarquardtStep(1e-10);
      if (!internal::AllFinite(step)) break;
      const double theta0 = v.theta();
      // Armijo on the Gauss-Newton model's decrease, not on theta itself: near a stationary
      // violation above zero (the half-sphere from (0, 0, -2) has one on the z axis) the
      // decrease per step is tiny next to theta, and the restoration must still reach it so
      // that the perturbation off it can run.
      const double predicted = theta0 - v.ModelTheta(step);
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "  restore k %d rows %d theta %g predicted %g |step| %g\n", k,
                   v.rows(), theta0, predicted, step.norm());
#endif
      if (!(predicted > 0.0)) break;
      Values<M> t;
      bool accepted = false;
      double alpha = 1.0;
      for (int b = 0; b <= 30 && !accepted; ++b, alpha *= 0.5) {
        t.x = s->x + alpha * step;
        if (cmc.Evaluate(t.x, &t.h, &t.g) != EvalStatus::kOk) continue;
        const double theta = internal::ViolationTheta(t.h, t.g);
        accepted = theta < theta0 && theta0 - theta >= 1e-4 * alpha * predicted;
      }
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "  restore k %d accepted %d alpha %g\n", k, int(accepted), alpha);
#endif
      if (!accepted) break;
      ++*iterations;
      if (cmc.EvaluateJacobians(t.x, &t.h, &t.g, &t.J_h_x, &t.J_g_x) != EvalStatus::kOk) break;
      *s = t;
    }
    return internal::ViolationTheta(s->h, s->g) < theta_start;
  }
  static constexpr int kMaxRestorationSteps = 100;
  // A run that leaves more than this fraction of theta made no progress (see Solve).
  static constexpr double kRunProgress = 0.5;

  // theta is stationary (internal::ViolatedRows) below this; perturbations move by this times
  // (1 + |y|). SLSQP does not converge to a stationary violation as tightly as the Newton
  // policy's restoration, hence a looser test.
  static constexpr double kStationary = 1e-5;
  static constexpr double kPerturbation = 1e-3;

  // Polishing, after NLopt. SLSQP decides convergence from objective values in its line search,
  // and |y - z|^2 is flat to second order at the projection, so SLSQP's point is stationary
  // only to ~sqrt(machine eps) relative (measured: |Proj_Omega(B^T (z - y))| up to ~1e-6 on
  // Big12, whatever xtol_rel), and it may sit a little off the constraints (within NLopt's
  // tolerance, or further when it gave up). Each step here is the linearized projection
  // restricted to the constraints SLSQP left active (the equalities and the inequalities within
  // Tolerances::active of their boundary, which includes the violated ones):
  //   d = argmin |y + d - z|^2  s.t.  c_A + J_A d = 0
  // (with `inside`, an inequality is aimed a little inside where it cannot be evaluated to the
  // tolerance, InsideTarget), i.e. a min-norm Newton step onto the constraints plus the
  // projection of the residual onto their tangent space. At most max_steps steps. It uses gradients, not objective differences, so it reaches round-off;
  // it is Gauss-Newton (no constraint curvature), linear with rate ~ curvature * |y - z|. SLSQP
  // keeps the work it is good at: finding the active set from any start. An inequality in A
  // that is satisfied but whose multiplier has the wrong sign (the projection would leave it)
  // is dropped from A, one at a time (an active-set step); a violated one with the wrong sign
  // means SLSQP's active set is not the projection's, and the step only restores feasibility.
  // A step keeps the other inequalities feasible and does not increase the violation beyond
  // the polishing target; an iterate is kept only if the step from it is at most 0.9 times the
  // previous one (the step length estimates the remaining error; Gauss-Newton diverges once
  // |y - z| exceeds the radius of curvature, and then SLSQP's own point is the one returned).
  // Returns true when the step computed at the returned point certifies it: right signs and at
  // most optimality_tolerance (1 + |y| + |z - y|).
  template <class M>
  bool Polish(const M& cmc, const typename M::Point& z, int max_steps, bool inside,
              Values<M>* s, double* viol, int* iterations) const {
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
    bool best_certified = false;
    double previous_step = std::numeric_limits<double>::infinity();
    for (int k = 0; k <= max_steps; ++k) {
      // Constraints SLSQP left active (and the violated ones), in index order.
      FlagList<NG> in_rows(ng);
      for (int i = 0; i < ng; ++i) {
        bool active = false;
        if constexpr (NG != 0) {
          active = s->g[i] <= tol.active * std::max(1.0, s->J_g_x.row(i).norm());
        }
        in_rows[i] = active;
      }
      Point d;
      bool signs_ok = true;
      bool computed = false;
      // An active-set pass on the linearization at y: a row whose multiplier has the wrong
      // sign leaves A (the projection leaves that boundary), a row the step would cross joins
      // it (SLSQP's point can be ~1e-10 |z - y| off a vertex, outside the active band). Each
      // change is one row; 2 ng + 1 passes bound it.
      for (int pass = 0; pass <= 2 * ng; ++pass) {
        int nr = 0;
        for (int i = 0; i < ng; ++i) nr += in_rows[i] ? 1 : 0;
        // (Sized exactly rather than with head(): Eigen asserts on head() of a max-size-0
        // vector.)
        IndexList<NG> rows(nr);
        for (int i = 0, j = 0; i < ng; ++i)
          if (in_rows[i]) rows[j++] = i;
        const typename Qr::Stack A = internal::StackGradients<M>(s->J_h_x, s->J_g_x, rows);
        Qr qr;
        qr.Compute(A, tol.rank);
        if (!qr.full_rank()) break;
        typename Qr::Coeffs rhs(nh + nr);
        rhs.head(nh) = -s->h;
        for (int j = 0; j < nr; ++j)
          rhs[nh + j] = (inside ? InsideTarget(*s, rows[j], tol.feasibility) : 0.0) -
                        s->g[rows[j]];
        const Point d_p = qr.MinNormSolve(rhs);
        const Point r = z - s->x - d_p;
        // z - (y + d) = A c: c are the multipliers of the step (c = -lambda for inequalities).
        const typename Qr::Coeffs c = qr.LeastSquares(r);
        // (A plain loop: Eigen's vectorized maxCoeff on a max-size-1 vector draws a spurious
        // -Warray-bounds from GCC 12.)
        double cmax = 0.0;
        for (int j = 0; j < nh + nr; ++j) cmax = std::max(cmax, std::abs(c[j]));
        const double cscale = 1e-8 * (1.0 + cmax);
        int worst = -1;
        signs_ok = true;
        for (int j = 0; j < nr; ++j) {
          if (c[nh + j] <= cscale) continue;
          signs_ok = false;
          if (s->g[rows[j]] >= 0.0 && (worst < 0 || c[nh + j] > c[nh + worst])) worst = j;
        }
        if (worst >= 0) {
          in_rows[rows[worst]] = false;
          continue;
        }
        d = signs_ok ? Point(d_p + r - A.lazyProduct(c)) : d_p;
        computed = true;
        if constexpr (NG != 0) {
          // The first row the step crosses (ratio test), not the most violated one.
          int blocking = -1;
          double first = std::numeric_limits<double>::infinity();
          for (int i = 0; i < ng; ++i) {
            if (in_rows[i]) continue;
            const double rate = s->J_g_x.row(i).dot(d);
            if (!(s->g[i] + rate < -target) || !(rate < 0.0)) continue;
            const double alpha = std::max(s->g[i], 0.0) / -rate;
            if (alpha < first) {
              first = alpha;
              blocking = i;
            }
          }
          if (blocking >= 0 && nh + nr < static_cast<int>(s->x.size())) {
            in_rows[blocking] = true;
            computed = false;
            continue;
          }
        }
        break;
      }
      if (!computed) break;
      // Wrong signs on a violated row: SLSQP's active set is not the projection's; only
      // restore feasibility (and stop once feasible).
      if (!signs_ok && *viol <= tol.feasibility) {
        best = *s;
        best_viol = *viol;
        best_certified = false;
        break;
      }
      const double step = d.norm();
      if (!std::isfinite(step)) break;
      // The step length estimates the distance to the projection: the iterate is kept only when
      // it shrank (Gauss-Newton diverges when |y - z| exceeds the radius of curvature; then
      // SLSQP's point is the better one).
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "  polish k %d step %g viol %g signs %d\n", k, step, *viol, int(signs_ok));
#endif
      if (k > 0 && !(step <= 0.9 * previous_step)) break;
      best = *s;
      best_viol = *viol;
      best_certified = signs_ok && *viol <= tol.feasibility &&
                       step <= options_.optimality_tolerance *
                                   (1.0 + s->x.norm() + (z - s->x).norm());
      previous_step = step;
      if (k == max_steps) break;
      if (best_certified && step <= 1e-15 * (1.0 + s->x.norm())) break;  // at round-off
      Values<M> t;
      t.x = s->x + d;
      ++*iterations;
      if (cmc.EvaluateJacobians(t.x, &t.h, &t.g, &t.J_h_x, &t.J_g_x) != EvalStatus::kOk) break;
      double tv = M::Violation(t.h, t.g);
      if (!(tv <= std::max(*viol, target))) {
        // d = d_p + (r - A c) subtracts terms of size |z - y|, so from 1e9 away the step lands
        // ~eps |z - y| off the rows it keeps (1e-7) even where they can be evaluated to 1e-15:
        // one min-norm Newton step back onto them at t, with t's own values, before t is
        // judged (the Newton policy's second-order correction; part of this polishing step).
        Values<M> u;
        if (CorrectOntoRows(cmc, in_rows, inside, t, &u)) {
          t = u;
          tv = M::Violation(t.h, t.g);
        }
      }
      bool others_ok = true;
      for (int i = 0; i < ng; ++i) others_ok = others_ok && (in_rows[i] || t.g[i] >= -target);
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "  polish k %d trial viol %g others %d\n", k, tv, int(others_ok));
      for (int i = 0; i < ng; ++i) std::fprintf(stderr, "    g[%d] = %g -> %g in %d\n", i, s->g[i], t.g[i], int(in_rows[i]));
#endif
      if (!others_ok || !(tv <= std::max(*viol, target))) break;
      *s = t;
      *viol = tv;
    }
    *s = best;
    *viol = best_viol;
    return best_certified;
  }

  // *u = t moved by the min-norm Newton step onto the equalities and the inequalities in
  // `rows` (their values and Jacobians at t; with `inside`, aimed at InsideTarget), with u's
  // values and Jacobians; false when that step cannot be taken (dependent rows, a functor
  // failure, a non-finite step).
  template <class M>
  bool CorrectOntoRows(const M& cmc, const FlagList<M::kNumInequalities>& rows, bool inside,
                       const Values<M>& t, Values<M>* u) const {
    using Qr = internal::ConstraintQrFor<M>;
    const int nh = static_cast<int>(t.h.size());
    const int ng = static_cast<int>(t.g.size());
    int nr = 0;
    for (int i = 0; i < ng; ++i) nr += rows[i] ? 1 : 0;
    IndexList<M::kNumInequalities> index(nr);
    for (int i = 0, j = 0; i < ng; ++i)
      if (rows[i]) index[j++] = i;
    if (nh + nr == 0) return false;
    Qr qr;
    qr.Compute(internal::StackGradients<M>(t.J_h_x, t.J_g_x, index), options_.tolerances.rank);
    if (!qr.full_rank()) return false;
    typename Qr::Coeffs rhs(nh + nr);
    rhs.head(nh) = -t.h;
    for (int j = 0; j < nr; ++j)
      rhs[nh + j] =
          (inside ? InsideTarget(t, index[j], options_.tolerances.feasibility) : 0.0) -
          t.g[index[j]];
    u->x = t.x + qr.MinNormSolve(rhs);
    return internal::AllFinite(u->x) &&
           cmc.EvaluateJacobians(u->x, &u->h, &u->g, &u->J_h_x, &u->J_g_x) == EvalStatus::kOk;
  }

  Options options_;
};

}  // namespace cmc
