// cmc/sparse/levenberg_marquardt.hpp: Levenberg-Marquardt over a whole cmc::Problem (a factor
// graph), the sparse counterpart of cmc::LevenbergMarquardt. Its cost grows linearly with the
// number of components (knots of a trajectory): each component is linearized and retracted on
// its own, and the model couples only the components that a cost factor joins.
//
//   cmc::sparse::LevenbergMarquardt lm;
//   lm.options.max_iterations = 100;
//   lm.num_threads = 2;                                // components in parallel; same answer
//   Eigen::VectorXd x = problem.initial_point();      // problem: finalized cmc::Problem
//   cmc::Summary s = lm.Solve(problem, &x, cmc::PrintProgress{std::cout});
//   if (s.IsSolutionUsable()) use(x);                  // every constraint holds at x
//
// It runs the dense drivers' trust-region loop (internal::RunTrustRegion in
// cmc/internal/trust_region_core.hpp: the same ratio test, damping, stopping rules, Summary and
// statuses); only the Subproblem differs:
//  - tangent coordinates: theta = [theta_0; ...; theta_{C-1}; free variables], theta_c in the
//    orthonormal basis B_c of component c (cmc/sparse/component_frame.hpp);
//  - model: the Gauss-Newton A = sum_k (J_k B)^T (J_k B) over the cost factors k, where J_k B
//    has one dense block per component (or free variable) that cost k reads, so A is block
//    sparse with the costs' coupling pattern (block tridiagonal for a trajectory);
//  - step: argmin d.theta + 0.5 theta^T (A + lambda I) theta s.t. each component's inequality
//    rows in its tangent coordinates (active ones: the cone; inactive ones: linearized), solved
//    exactly by cmc/sparse/step_qp.hpp;
//  - retraction: each component's retraction (cmc/sparse/component_projection.hpp); with
//    its Options::graph (off by default; the benchmarks' cmc runs it) the graph retraction:
//    the split's non-basic variables take their step, the basic ones restore
//    h = 0, and an inequality the step would cross is put back on its bound in the tangent
//    metric of the component's Gauss-Newton block (model_metric); free variables move by
//    their step.
//
// Why the graph retraction. With Jacobi scaling the split tends to pick as non-basic (tangent
// coordinates) the variables that the stiff costs read (their scaled columns are small, so
// the threshold pivoting passes them over), and with the retraction's
// frame.split_by_scale (FrameOptions) it picks them first: on the chain, each joint's q, qd,
// qdd. A stiff cost on them (collocation defects with sigma 1e-3) is then exactly linear
// along the retraction, where the orthographic retraction's normal correction moved them by
// O(|v|^2) and every long step mispredicted by 1e6 times that. (Without split_by_scale the
// Markowitz count left three joints' qdd basic on the L = 5 chain: there the whole model
// error of a step was |J n|^2 / 2 over the collocation rows, J n the normal correction's
// change of the defects, and the (5, 300) chain stalled.) On the quadruped jump the run on to
// cmc's stopping tests went from 896 in 44 s to 671 in 24 s (`quadruped_jump --solver cmc
// --threads 2`, against `--retraction orthographic --metric 0 --soc 0`, 2026-12-24); the
// baselines keep the orthographic retraction (internal::InnerLm).
// Second-order correction (second_order_correction): a step that slides along an active
// inequality whose value curves on the manifold (a torque limit, as a function of q, qd, qdd)
// is put back on the bound by a tangential correction the model does not see. After such a
// rejected step, each row's drift at the trial shifts its bound in the step QP and the step is
// solved once more at the same lambda (SecondOrderCorrection), when the correction is small
// beside the step (a tenth of it).
// With TrustRegionOptions::constraint_curvature (the default) the model also has the
// constraints' curvature, -B_c^T (sum nu_i hess h_i + sum mu_j hess g_j) B_c, in each
// component's diagonal block (each constraint factor's Jacobian differenced along its own
// coordinates, cmc/sparse/constraint_curvature.hpp; factors whose multipliers are zero are
// skipped), as the dense LM has: without it convergence is linear wherever the
// residual is not zero at the solution on curved constraints.
// Each step uses either that model or the Gauss-Newton one alone, whichever predicted the last
// trial's decrease better; where the damped model is indefinite, the step is the one of the
// model without the curvature's negative part (per component: its eigenvalues below zero
// removed), at the same damping, rather than a larger damping (see SolveStep).
//
// Kinks (kink_damping, on by default): a cost that is not differentiable at some point (a max,
// an abs, a clipped scale) pins a variable that reaches the kink, since every step moving it
// across mispredicts at any length. A rejected step whose model error comes from such
// variables raises the damping of their blocks only (SparseSubproblem::DampKinks), so the
// other blocks go on converging. A smooth cost's errors are quadratic over short moves, so
// there it acts only on long steps far beyond a residual's quadratic range.
//
// Scaling (jacobi_scaling, on by default): the solve runs in the variables s (.) x with
// s_j = 1 + |column j of the cost Jacobian| at the feasible start, so bases, cones, damping and
// the retraction's metric are those of the scaled variables. The returned x, the costs, the
// violations and every callback's point are in the problem's own units.
//
// Threads: num_threads > 1 linearizes, projects onto the cones and retracts the components in
// parallel, and evaluates the costs and assembles the model's blocks in parallel
// (cmc/sparse/parallel.hpp, one pool of threads for the process); every result is combined in
// component order (a block of the model sums its costs' terms in cost order), so the answer
// is bitwise the same for any num_threads. (A step's retraction stops after the first
// group of 16 components in which one fails; the groups are fixed, so this holds too.)
//
// Active set and multipliers in the Summary: an inequality of component c, row i of its g, has
// the index (number of inequality rows of components 0..c-1) + i; an equality row likewise
// among the equality rows.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/SparseCore>

#include "cmc/callbacks.hpp"
#include "cmc/internal/trust_region_core.hpp"
#include "cmc/problem.hpp"
#include "cmc/sparse/component_frame.hpp"
#include "cmc/sparse/component_projection.hpp"
#include "cmc/sparse/constraint_curvature.hpp"
#include "cmc/sparse/parallel.hpp"
#include "cmc/sparse/step_qp.hpp"

namespace cmc::sparse {

namespace internal {

inline std::string DescribeFactorFailure(const Problem& problem, int factor, EvalStatus s) {
  if (factor < 0 || factor >= problem.num_factors())
    return std::string("a bad evaluation call: ") + ToString(s);
  return "factor " + std::to_string(factor) + " (" + ToString(problem.factor(factor).kind) +
         "): " + ToString(s);
}

// The Subproblem of internal::RunTrustRegion for a cmc::Problem (see the file comment).
class SparseSubproblem {
 public:
  // inv_scale: 1 / s per entry of the flat point (empty: no scaling); see JacobiScaling.
  SparseSubproblem(const Problem& problem, const TrustRegionOptions& options,
                   const ComponentProjection& policy, int num_threads, Eigen::VectorXd* x,
                   const Eigen::VectorXd& inv_scale = Eigen::VectorXd(),
                   const BlockQpOptions& step_qp = BlockQpOptions())
      : problem_(problem), options_(options), policy_(policy), threads_(num_threads), x_(x),
        inv_scale_(inv_scale.size() == x->size() ? inv_scale
                                                 : Eigen::VectorXd::Ones(x->size())),
        qp_(step_qp), uncapped_qp_(Uncapped(step_qp)) {
    const int C = problem.num_components();
    frames_.resize(static_cast<std::size_t>(C));
    user_basis_.resize(static_cast<std::size_t>(C));
    for (int c = 0; c < C; ++c) {
      Eigen::VectorXd& inv = frames_[At(c)].inv_scale;
      problem.GatherComponent(c, inv_scale_, &inv);
      if ((inv.array() == 1.0).all()) inv.resize(0);  // unscaled: skip the products
    }
    for (int c = 0; c < C; ++c)
      workspaces_.push_back(std::make_unique<ComponentProjection::Workspace>());
    points_.resize(static_cast<std::size_t>(C));
    moved_.resize(static_cast<std::size_t>(C));
    theta_c_.resize(static_cast<std::size_t>(C));
    cone_status_.resize(static_cast<std::size_t>(C));
    frame_status_c_.resize(static_cast<std::size_t>(C));
    results_.resize(static_cast<std::size_t>(C));
    curvature_.resize(static_cast<std::size_t>(C));
    mu_.resize(static_cast<std::size_t>(C));
    free_block_.assign(static_cast<std::size_t>(problem.num_variables()), -1);
    const std::vector<int>& free = problem.free_variables();
    for (std::size_t i = 0; i < free.size(); ++i)
      free_block_[static_cast<std::size_t>(free[i])] = C + static_cast<int>(i);
    ineq_offset_.assign(static_cast<std::size_t>(C) + 1, 0);
    for (int c = 0; c < C; ++c)
      ineq_offset_[At(c) + 1] = ineq_offset_[At(c)] + problem.component(c).num_inequalities;
  }

  bool Linearize(Summary* summary) {
    const int C = problem_.num_components();
    const Tolerances& tol = options_.tolerances;
    for (int c = 0; c < C; ++c) {
      problem_.GatherComponent(c, *x_, &points_[At(c)]);
      const Eigen::VectorXd& inv = frames_[At(c)].inv_scale;
      if (inv.size() != 0) points_[At(c)].array() /= inv.array();
    }
    ParallelFor(C, threads_, [&](int c) {
      ComponentFrame& F = frames_[At(c)];
      frame_status_c_[At(c)] =
          sparse::Linearize(problem_, c, points_[At(c)], tol, &F, policy_.options().frame);
      // B_c in the problem's units, diag(1/s) B_c: what the cost Jacobians multiply.
      if (F.inv_scale.size() != 0 && F.status != FrameStatus::kEvaluationFailed)
        user_basis_[At(c)] = F.inv_scale.asDiagonal() * F.basis;
    });
    frame_status_ = FrameStatus::kOk;
    for (int c = 0; c < C; ++c) {
      const FrameStatus s = frame_status_c_[At(c)];
      if (s == FrameStatus::kEvaluationFailed) {
        summary->termination = TerminationType::kEvaluationFailed;
        const ComponentEvaluation& e = frames_[At(c)].eval;
        summary->message = "at an iterate, component " + std::to_string(c) + ": " +
                           DescribeFactorFailure(problem_, e.failed_factor, e.status);
        return false;
      }
      if (!IsUsable(s)) {
        summary->termination = TerminationType::kRankDeficient;
        summary->message = "component " + std::to_string(c) + ": " + ToString(s);
        return false;
      }
      if (s == FrameStatus::kActiveRankDeficient) frame_status_ = s;
    }
    if (!layout_ready_) SetUpLayout();

    ++summary->gradient_evaluations;
    if (problem_.EvaluateCosts(*x_, &costs_, true, threads_) != EvalStatus::kOk) {
      summary->termination = costs_.status == EvalStatus::kWrongSize
                                 ? TerminationType::kInvalidInput
                                 : TerminationType::kEvaluationFailed;
      summary->message = "the cost at an iterate: " +
                         DescribeFactorFailure(problem_, costs_.failed_factor, costs_.status);
      return false;
    }
    f_ = costs_.cost;
    AssembleModel();
    if (model_metric_) {  // before the curvature: the Gauss-Newton blocks
      metric_.resize(static_cast<std::size_t>(C));
      ParallelFor(C, threads_, [&](int c) {
        metric_ok_[At(c)] = false;
        if (frames_[At(c)].eval.g.size() == 0 || size_[At(c)] == 0) return;
        Eigen::MatrixXd H = pair_values_[At(c)];
        const double top = H.diagonal().cwiseAbs().maxCoeff();
        if (!(top > 0.0)) return;  // no cost reads the component: the Euclidean metric
        H.diagonal().array() += kMetricFloor * top;
        metric_[At(c)].compute(H);
        metric_ok_[At(c)] = metric_[At(c)].info() == Eigen::Success;
      });
    }
    if (options_.constraint_curvature) {  // the Gauss-Newton model alone (see SolveStep)
      WriteValues();
      A_gauss_newton_ = A_;
    }

    // The cone-projected gradient, per component (free variables: no cone).
    theta_cone_.resize(n_);
    // With the step QP's rows: every inequality in tangent coordinates, b = -max(g, 0) so that
    // theta = 0 is feasible. Degenerate rows are left out as in the dense path
    // (Cmc::InequalityRows); inactive rows are kept whatever their angle to the component (the
    // dense path drops those with a sine below kMinStepRowSine). In the scaled variables a
    // perfectly transversal torque limit can have a sine far below it (its torque is tied to
    // weakly scaled wrenches), and a row left out is crossed at first order and put back by the
    // retraction, unseen by the model: with the dense path's rule the scaled (5, 10) chain
    // stalled far from a stationary point (commit 07d1063 has the measurement).
    ParallelFor(C, threads_, [&](int c) {
      cone_status_[At(c)] = ProjectOntoCone(
          &frames_[At(c)], -d_.segment(offset_[At(c)], size_[At(c)]), &theta_c_[At(c)]).status;
      const ComponentFrame& F = frames_[At(c)];
      QpBlock& blk = qp_blocks_[At(c)];
      blk.rows = F.tangent_rows;
      blk.lower = -F.eval.g.cwiseMax(0.0);
      for (int i : F.degenerate) blk.rows.row(i).setZero();
    });
    for (int c = 0; c < C; ++c) {
      if (cone_status_[At(c)] != QpStatus::kSolved) {
        summary->termination = TerminationType::kQpFailed;
        summary->message = "cone projection of component " + std::to_string(c) + ": " +
                           ToString(cone_status_[At(c)]);
        return false;
      }
      theta_cone_.segment(offset_[At(c)], size_[At(c)]) = theta_c_[At(c)];
    }
    for (std::size_t b = static_cast<std::size_t>(C); b < size_.size(); ++b)
      theta_cone_.segment(offset_[b], size_[b]) = -d_.segment(offset_[b], size_[b]);

    summary->active_set.clear();
    num_active_ = 0;
    for (int c = 0; c < C; ++c) {
      const ComponentFrame& F = frames_[At(c)];
      std::size_t a = 0, e = 0;  // active and degenerate, merged in increasing order
      while (a < F.active.size() || e < F.degenerate.size()) {
        const bool take_active =
            e >= F.degenerate.size() || (a < F.active.size() && F.active[a] < F.degenerate[e]);
        summary->active_set.push_back(ineq_offset_[At(c)] +
                                      (take_active ? F.active[a++] : F.degenerate[e++]));
        ++num_active_;
      }
    }

    const bool curvature = options_.constraint_curvature;
    for (Curvature& w : curvature_) w.has_curvature = false;
    if (curvature) ParallelFor(C, threads_, [&](int c) { SubtractCurvature(c); });
    // The unit of the damping, max(1, max |diag A|), before convexification (as the dense
    // path's).
    scale_ = 1.0;
    for (int b = 0; b < static_cast<int>(size_.size()); ++b)
      for (int i = 0; i < size_[At(b)]; ++i)
        scale_ = std::max(scale_, std::abs(pair_values_[At(b)](i, i)));
    // The curvature can make a component's block indefinite across the face of its blocking
    // constraints; the dense path's remedy, per component (the cost's J^T J couples
    // components only through a positive semidefinite term).
    if (curvature) {
      ParallelFor(C, threads_, [&](int c) {
        if (qp_blocks_[At(c)].rows.rows() == 0) return;
        cmc::internal::Convexify(qp_blocks_[At(c)].rows, mu_[At(c)],
                                 options_.min_damping * scale_, scale_, &pair_values_[At(c)]);
      });
    }
    WriteValues();
    fallback_ready_ = false;  // built by SolveStep when A + lambda I turns out indefinite
    return true;
  }

  double cost() const { return f_; }

  // Cost groups, for drivers that weigh kinds of costs apart (the SQP baseline's merit
  // function): cost k (an index into Problem::costs()) is in group group[k], and the model,
  // the gradient and cost() are sum_g weight[g] (group g's terms). Without groups (the
  // default) every cost has weight 1. Set before the first Linearize.
  void SetCostGroups(std::vector<int> group, std::vector<double> weight) {
    group_ = std::move(group);
    group_weight_ = std::move(weight);
  }
  // New weights at the current linearization: d, A and cost() are recombined from the groups'
  // parts (the cone-projected gradient keeps the weights it was linearized with).
  void SetGroupWeights(const std::vector<double>& weight) {
    group_weight_ = weight;
    CombineGroups();
    WriteValues();
  }
  // |r_g|^2 of every group g at x, or at the trial point y (after Decrease), in one pass.
  void GroupSquaredNorms(bool at_trial, std::vector<double>* out) const {
    const CostEvaluation& e = at_trial ? costs_y_ : costs_;
    out->assign(group_weight_.size(), 0.0);
    for (int k = 0; k < e.num_costs(); ++k)
      (*out)[At(group_[At(k)])] += e.Residual(k).squaredNorm();
  }
  // |r_g + J_g B theta|^2 of group g for the last step theta (as the model sees it:
  // |r_g|^2 + 2 d_g.theta + theta^T A_g theta, at least 0).
  double GroupModelSquaredNorm(int g) const {
    const std::size_t i = At(g);
    double q = 0.0;
    for (std::size_t k = 0; k < pairs_.size(); ++k) {
      const int p = pairs_[k].first, c = pairs_[k].second;
      const double t = theta_.segment(offset_[At(p)], size_[At(p)])
                           .dot(group_pairs_[i][k] * theta_.segment(offset_[At(c)], size_[At(c)]));
      q += p == c ? t : 2.0 * t;
    }
    return std::max(0.0, 2.0 * group_f_[i] + 2.0 * group_d_[i].dot(theta_) + q);
  }

  // Per component, in component order (the active set's order): mu from the cone projection of
  // -B_c^T grad f, nu by least squares (the same in scaled and unscaled variables at a KKT
  // point, since both sides scale alike).
  void StoreMultipliers(Summary* summary) {
    summary->equality_multipliers.clear();
    summary->inequality_multipliers.clear();
    Eigen::VectorXd grad, nu, mu;
    for (int c = 0; c < problem_.num_components(); ++c) {
      ComponentMultipliers(c, &grad, &nu, &mu);
      for (Eigen::Index i = 0; i < nu.size(); ++i) summary->equality_multipliers.push_back(nu[i]);
      for (Eigen::Index i = 0; i < mu.size(); ++i) summary->inequality_multipliers.push_back(mu[i]);
    }
  }
  double gradient_norm() const { return theta_cone_.norm(); }
  double cost_gradient_norm() const { return grad_norm_; }
  double scale() const { return scale_; }
  int num_active() const { return num_active_; }
  FrameStatus frame_status() const { return frame_status_; }
  const Eigen::VectorXd& point() const { return *x_; }
  double point_norm() const { return x_->norm(); }
  int tangent_size() const { return n_; }

  // The damped step QP on the model A. Where A + lambda I is indefinite (the constraints'
  // curvature has directions of negative curvature that the cost's Gauss-Newton part does not
  // cover), the step is that of the model without the negative curvature, at the same lambda:
  // raising lambda until A + lambda I is definite instead would shrink every step, also along
  // the directions of small positive curvature (a stiff cost's valley), to a gradient step.
  // The prediction stays that of A, which is the more accurate model and only larger.
  //
  // Which model: with constraint_curvature there are two, the Gauss-Newton A_GN and A (with
  // the constraints' curvature). Every trial step is judged by both predictions, and the next
  // step uses the model whose prediction came closer to the actual decrease (as NL2SOL chooses
  // between its Gauss-Newton and augmented models). Far from a solution the curvature, from
  // multiplier estimates of a non-stationary point, often predicts worse than A_GN; near one A
  // is the accurate model. When this choice came in, the (5, 10) chain (`chain_trajectory
  // --links 5 --knots 10 --solver cmc --max-iter 5000`) took 982 iterations, 1959 with A alone
  // (the same command at commit c115313). Later changes moved its path: on 2026-12-24, with
  // the orthographic retraction (`--graph 0 --metric 0 --soc 0 --curvature 1`), it converged
  // in 1994 iterations to cost 0.03277, and with A_GN alone in 393 to a higher minimum,
  // 0.04312. The first step uses A_GN.
  QpInfo SolveStep(double lambda) {
    if (soc_applied_ && lambda != soc_lambda_) RestoreLowers();
    if (soc_applied_) {
      // The shifted bounds can exclude theta = 0 (an active row that drifted outward): a
      // corrected step that the QP cannot certify is dropped for the plain one (rejected
      // before, so the loop rejects it again and raises lambda) rather than ending the solve.
      // One that predicts little is judged as any step is (an unmeasured one by f itself).
      const QpInfo info = SolveModel(lambda);
      if (info.status == QpStatus::kSolved || info.status == QpStatus::kMaxIterations)
        return info;
      RestoreLowers();
    }
    return SolveModel(lambda);
  }
  QpInfo SolveModel(double lambda) {
    const bool gauss_newton = UseGaussNewton();
    const QpInfo info = SolveDamped(gauss_newton ? A_gauss_newton_ : A_, lambda);
    if (gauss_newton || info.status != QpStatus::kIndefinite) return info;
    if (!fallback_ready_) BuildFallback();
    return has_fallback_ ? SolveDamped(A_fallback_, lambda) : info;
  }
  double Predicted() const { return Prediction(UseGaussNewton() ? A_gauss_newton_ : A_); }
  double CauchyDecrease() const {
    const double tt = theta_cone_.squaredNorm();
    const double tAt = theta_cone_.dot(A_ * theta_cone_);
    return tAt > 0.0 ? tt * tt / (2.0 * tAt) : std::numeric_limits<double>::infinity();
  }

  // The components are retracted in waves of kRetractionWave (in parallel within a wave), and
  // a wave in which one fails ends the step: one failure rejects it, so the later components'
  // work would be thrown away. The waves do not depend on the thread count, so neither do the
  // components that were retracted (nor anything they leave in their workspaces). On the
  // quadruped jump, CM-Opt's first step failed in every component at the retraction's
  // iteration cap; with the groups its solve took 4.90 s instead of 8.05 s, same iterates.
  static constexpr int kRetractionWave = 16;

  RetractionResult Retract() {
    const int C = problem_.num_components();
    y_ = *x_;
    bool failed = false;
    for (int first = 0; first < C; first += kRetractionWave) {
      const int count = std::min(kRetractionWave, C - first);
      if (failed) {  // not attempted: the step is rejected already
        for (int c = first; c < first + count; ++c) {
          results_[At(c)] = RetractionResult{};
          results_[At(c)].status = RetractionStatus::kNotConverged;
          results_[At(c)].violation = std::numeric_limits<double>::infinity();
          normal_c_[At(c)] = 0.0;
        }
        continue;
      }
      ParallelFor(count, threads_, [&](int i) {
        const int c = first + i;
        const ComponentFrame& F = frames_[At(c)];
        const Eigen::VectorXd v = ToAmbient(F, theta_.segment(offset_[At(c)], size_[At(c)]));
        Eigen::VectorXd& y = moved_[At(c)];
        results_[At(c)] =
            policy_.Retract(problem_, F, v, &y, workspaces_[At(c)].get(),
                            model_metric_ && metric_ok_[At(c)] ? &metric_[At(c)] : nullptr);
        // |y_c - x_c - v_c|^2 in the problem's units, kept per component for the sum below.
        normal_c_[At(c)] = 0.0;
        if (!results_[At(c)].ok()) return;
        if (soc_enabled_) deviation_[At(c)] = y - F.y - v;  // in F's (scaled) coordinates
        if (F.inv_scale.size() == 0) {
          normal_c_[At(c)] = (y - F.y - v).squaredNorm();
        } else {
          normal_c_[At(c)] = (y - F.y - v).cwiseProduct(F.inv_scale).squaredNorm();
          y.array() *= F.inv_scale.array();  // back to the problem's units
        }
      });
      for (int c = first; c < first + count; ++c) failed = failed || !results_[At(c)].ok();
    }
    RetractionResult all;
    double normal2 = 0.0;
    for (int c = 0; c < C; ++c) {
      all.Merge(results_[At(c)]);
      if (results_[At(c)].ok()) problem_.ScatterComponent(c, moved_[At(c)], &y_);
      normal2 += normal_c_[At(c)];
    }
    normal_motion_ = std::sqrt(normal2);
    const std::vector<int>& free = problem_.free_variables();
    for (std::size_t i = 0; i < free.size(); ++i) {
      const std::size_t b = static_cast<std::size_t>(C) + i;
      const int o = problem_.variable_offset(free[i]);
      y_.segment(o, size_[b]) +=
          theta_.segment(offset_[b], size_[b]).cwiseProduct(inv_scale_.segment(o, size_[b]));
    }
    return all;
  }

  // f(x) - f(y) as 0.5 (r_x - r_y) . (r_x + r_y), free of the cancellation in f(x) - f(y).
  EvalStatus Decrease(double* f_new, double* actual) {
    const EvalStatus s = problem_.EvaluateCosts(y_, &costs_y_, false, threads_);
    if (s != EvalStatus::kOk) return s;
    *f_new = costs_y_.cost;
    const Eigen::VectorXd& rx = costs_.residuals;
    const Eigen::VectorXd& ry = costs_y_.residuals;
    *actual = 0.5 * (rx - ry).dot(rx + ry);
    if (!group_.empty()) {  // the weighted sums, cost by cost
      *f_new = *actual = 0.0;
      for (int k = 0; k < costs_y_.num_costs(); ++k) {
        const double w = group_weight_[At(group_[At(k)])];
        const auto a = costs_.Residual(k), b = costs_y_.Residual(k);
        *f_new += 0.5 * w * b.squaredNorm();
        *actual += 0.5 * w * (a - b).dot(a + b);
      }
    }
    if (options_.constraint_curvature) {  // the model for the next step (see SolveStep)
      use_gauss_newton_ = std::abs(*actual - Prediction(A_gauss_newton_)) <=
                          std::abs(*actual - Prediction(A_));
    }
    return EvalStatus::kOk;
  }
  double normal_motion() const { return normal_motion_; }
  double step_norm() const { return (y_ - *x_).norm(); }
  void Accept() {
    *x_ = y_;
    soc_lambda_ = -1.0;  // the next Linearize sets the step QP's bounds afresh
    soc_applied_ = false;
    for (double& w : kink_weight_) w = std::max(1.0, w / kKinkRelax);
  }

  // Called by the loop after a rejected step whose cost was measured (shortfall: the
  // predicted minus the actual decrease). Where the cost is not differentiable (a max, an abs,
  // a clipped scale inside a residual: the quadruped's jerk costs scale by max(0.02 / dt, 1)),
  // an iterate that reaches the kink stays on it: every step that moves the kinked variable
  // across mispredicts at first order, at any length, so raising the damping of the whole
  // model shrinks every block's step until the solve stops, far from stationary in the other
  // blocks. Here the step's model error is traced to the variables that cause it, and only
  // their blocks get more damping (the loop then retries at the same lambda):
  //  - cost k's share of the error, c_k = 0.5 (|r_k(y)|^2 - |r_k(x) + J_k (y - x)|^2), sums to
  //    the Gauss-Newton model's error at the displacement the step made;
  //  - the costs with the largest shares, each variable moved alone by its part of y - x
  //    (and by 1/2, 1/4 of it): a variable at a kink leaves a linearization error e(t) that
  //    is linear in the step fraction t (e(1/2) = e(1) / 2), a smooth one a quadratic one
  //    (e(1) / 4) while the move is within its quadratic range. A ratio of at least
  //    kKinkRatio at both halvings, with the variable alone making kKinkShare of its cost's
  //    error, marks its block. (A smooth residual far beyond its quadratic range on a long
  //    step, such as atan over a move of 100, can pass too: there this acts as a per-block
  //    trust region.)
  //  - the marked costs' shares must explain a quarter of the shortfall, so that round-off
  //    in a tiny step's errors never marks anything.
  // A marked block's damping, lambda times its weight, gets kKinkRaise times the weight (up to
  // kMaxKinkWeight); each accepted step divides the weights by kKinkRelax (down to 1). At most
  // kMaxKinkRetries raises in a row at one lambda.
  // Weights, not floors: a rejection that raises lambda still shortens every block's step.
  // Returns false when nothing was marked or raised: the loop then raises lambda as usual.
  bool DampKinks(double lambda, double shortfall) {
    if (!kink_damping_ || kink_weight_.empty() || !(shortfall > 0.0)) return false;
    // At most kMaxKinkRetries in a row at one lambda: each retry is a whole trial step.
    if (lambda != kink_lambda_) kink_lambda_ = lambda, kink_retries_ = 0;
    if (kink_retries_ >= kMaxKinkRetries) return false;
    const int nc = costs_.num_costs();
    kink_share_.clear();
    double total = 0.0;
    for (int k = 0; k < nc; ++k) {
      LinearizedResidual(k, &kink_lin_);
      const double w = group_.empty() ? 1.0 : group_weight_[At(group_[At(k)])];
      const double share =
          0.5 * w * (costs_y_.Residual(k).squaredNorm() - kink_lin_.squaredNorm());
      if (share > 0.0) {
        // With cost k's own linearization error, all its variables moved.
        kink_share_.push_back({share, k, (costs_y_.Residual(k) - kink_lin_).norm()});
        total += share;
      }
    }
    if (!(total > 0.0)) return false;
    std::sort(kink_share_.begin(), kink_share_.end(),
              [](const KinkShare& a, const KinkShare& b) {
                return a.share != b.share ? a.share > b.share : a.cost > b.cost;
              });
    z_ = *x_;
    std::vector<int> marked;
    double covered = 0.0, explained = 0.0;
    for (std::size_t s = 0; s < kink_share_.size() && s < kMaxKinkCosts && covered < 0.9 * total;
         ++s) {
      covered += kink_share_[s].share;
      const int k = kink_share_[s].cost;
      const double error = kink_share_[s].error;
      const int id = problem_.costs()[At(k)].factor;
      const FactorInfo& info = problem_.factor(id);
      // Errors at the residuals' round-off have no shape to test.
      const double noise = 64.0 * std::numeric_limits<double>::epsilon() *
                           (costs_.Residual(k).norm() + costs_y_.Residual(k).norm());
      bool any = false;
      for (std::size_t j = 0; j < info.variables.size(); ++j) {
        const int v = info.variables[j];
        const int o = problem_.variable_offset(v), m = info.block_sizes[j];
        const auto J = costs_.JacobianBlock(k, static_cast<int>(j));
        // e(t) for t = 1, 1/2, ..., 2^-kKinkHalvings, stopping at the first ratio that fails.
        bool kink = true;
        double previous = 0.0;
        for (int h = 0; h <= kKinkHalvings && kink; ++h) {
          const double t = 1.0 / static_cast<double>(1 << h);
          z_.segment(o, m) = x_->segment(o, m) + t * (y_ - *x_).segment(o, m);
          kink = problem_.EvaluateFactor(id, z_, &kink_out_) == EvalStatus::kOk &&
                 kink_out_.allFinite();
          if (!kink) break;
          kink_out_ *= 1.0 / info.sigma;  // as EvaluateCosts whitens, to the last bit
          kink_out_ -= costs_.Residual(k);
          kink_out_.noalias() -= t * (J * (y_ - *x_).segment(o, m));
          const double e = kink_out_.norm();
          kink = h == 0 ? e > kKinkShare * error && e > noise : e >= kKinkRatio * previous;
          previous = e;
        }
        z_.segment(o, m) = x_->segment(o, m);
        if (!kink) continue;
        const int c = problem_.component_of(v);
        marked.push_back(c >= 0 ? c : free_block_[At(v)]);
        any = true;
      }
      if (any) explained += kink_share_[s].share;
    }
    if (!(explained >= 0.25 * shortfall)) return false;
    std::sort(marked.begin(), marked.end());
    marked.erase(std::unique(marked.begin(), marked.end()), marked.end());
    bool raised = false;
    for (int b : marked) {
      double& w = kink_weight_[At(b)];
      const double raise = std::min(kMaxKinkWeight, kKinkRaise * w);
#ifdef CMC_TR_TRACE
      std::fprintf(stderr, "kink block %d weight %.3e -> %.3e (explained %.3e of %.3e)\n", b, w,
                   raise, explained, shortfall);
#endif
      if (!(raise > w)) continue;
      w = raise;
      raised = true;
    }
    if (raised) ++kink_retries_;
    return raised;
  }
  void set_kink_damping(bool on) { kink_damping_ = on; }
  // Called by the loop after a measured rejection, before DampKinks. True: the step QP's
  // bounds are shifted, retry at the same lambda. With the graph
  // retraction, a step that slides along an active inequality whose value curves on the
  // manifold is put back on the bound by a tangential correction in the retraction, which the
  // model does not see (a stiff cost on the non-basic variables turns it into a large error).
  // A second-order correction (as in SQP: Nocedal and Wright, sec. 18.3): each inequality's
  // drift at the trial, delta_i = g_i(y) - g_i(x) - T_i (theta + dtheta) (dtheta: the
  // retraction's tangential correction), shifts its row of the step QP, T_i theta >= -g_i - delta_i,
  // and the step is solved again at the same lambda, once per lambda.
  bool SecondOrderCorrection(double lambda) {
    if (!soc_enabled_ || !GraphRetraction(policy_)) return false;
    if (lambda == soc_lambda_) {
      RestoreLowers();
      return false;
    }
    soc_lambda_ = lambda;
    const int C = problem_.num_components();
    ParallelFor(C, threads_, [&](int c) {
      soc_bound_[At(c)] = 0;
      const ComponentFrame& F = frames_[At(c)];
      const int ng = static_cast<int>(F.eval.g.size()), n = size_[At(c)];
      const std::vector<int>& nb = F.reduction.nonbasic();
      if (ng == 0 || n == 0 || !results_[At(c)].ok() || !F.reduction.ok() ||
          static_cast<int>(nb.size()) != n)
        return;
      Eigen::MatrixXd BN(n, n);
      Eigen::VectorXd dN(n);
      for (int t = 0; t < n; ++t) {
        BN.row(t) = F.basis.row(nb[At(t)]);
        dN[t] = deviation_[At(c)][nb[At(t)]];
      }
      ComponentEvaluation& e = soc_eval_[At(c)];
      if (problem_.EvaluateComponentLocal(c, moved_[At(c)], &e, false) != EvalStatus::kOk ||
          !e.g.allFinite())
        return;
      const Eigen::VectorXd dtheta = BN.partialPivLu().solve(dN);
      soc_dtheta2_[At(c)] = dtheta.squaredNorm();
      Eigen::VectorXd delta = e.g - F.eval.g;
      delta.noalias() -= F.tangent_rows * (theta_.segment(offset_[At(c)], n) + dtheta);
      for (int i : F.degenerate) delta[i] = 0.0;  // rows the step QP leaves out
      QpBlock& blk = qp_blocks_[At(c)];
      blk.lower = -F.eval.g.cwiseMax(0.0) - delta;
      soc_bound_[At(c)] = dN.cwiseAbs().maxCoeff() > 0.0 ? 1 : 0;
    });
    soc_applied_ = true;
    bool any = false;
    double dtheta2 = 0.0;
    for (int c = 0; c < C; ++c) {
      any = any || soc_bound_[At(c)] != 0;
      if (soc_bound_[At(c)] != 0) dtheta2 += soc_dtheta2_[At(c)];
    }
    const double ratio = std::sqrt(dtheta2) / std::max(theta_.norm(), 1e-300);
#ifdef CMC_TR_TRACE
    std::fprintf(stderr, "soc |dtheta| / |theta| %.3e\n", ratio);
#endif
    // Only a correction that is small beside the step is second order; a large one means the
    // step is far outside the model's range, where lambda must shorten it anyway. One at the
    // round-off of the step (a linear row, a chord that stopped at its tolerance) carries no
    // drift to correct: the retry would only repeat the step. (On the (5, 100) chain the
    // ratios ran from 4.8e-7 to 3.3e-2, median 1.4e-4.)
    if (!any || !(ratio >= kSocMinRatio && ratio <= kSocMaxRatio)) {
      RestoreLowers();
      return false;
    }
    return true;
  }
  // Retract's graph chord runs only as its first try (Options::orthographic).
  static bool GraphRetraction(const ComponentProjection& p) {
    return p.options().graph && p.options().orthographic;
  }
  void RestoreLowers() {
    if (!soc_applied_) return;
    for (int c = 0; c < problem_.num_components(); ++c)
      qp_blocks_[At(c)].lower = -frames_[At(c)].eval.g.cwiseMax(0.0);
    soc_applied_ = false;
  }
  void set_second_order_correction(bool on) {
    soc_enabled_ = on;
    const std::size_t C = static_cast<std::size_t>(problem_.num_components());
    deviation_.resize(C);
    soc_eval_.resize(C);
    soc_bound_.assign(C, 0);
    soc_dtheta2_.assign(C, 0.0);
  }
  // The loop's KeepTrial / RestoreTrial (cmc/internal/trust_region_core.hpp): an accepted
  // step set aside while its second-order correction is tried (correct_accepted_steps).
  bool KeepTrial() {
    if (!correct_accepted_ || !soc_enabled_ || !GraphRetraction(policy_)) return false;
    kept_y_ = y_;
    kept_theta_ = theta_;
    kept_normal_ = normal_motion_;
    kept_use_gauss_newton_ = use_gauss_newton_;
    return true;
  }
  void RestoreTrial() {  // the trial's cost evaluation (costs_y_) is the correction's
    y_.swap(kept_y_);
    theta_.swap(kept_theta_);
    normal_motion_ = kept_normal_;
    use_gauss_newton_ = kept_use_gauss_newton_;
  }
  void set_correct_accepted_steps(bool on) { correct_accepted_ = on; }
  void set_model_metric(bool on) {
    model_metric_ = on;
    metric_ok_.assign(static_cast<std::size_t>(problem_.num_components()), 0);
  }

 private:
  static constexpr double kKinkRatio = 0.375;  // between a kink's 1/2 and a smooth 1/4
  // Two halvings: for a kink at the fraction t* of the move, e(t) = K (t - t*)+ passes them
  // when t* < 0.1 (the iterate at or next to the kink); a kink further on is left to lambda,
  // whose shorter steps bring the iterate to it.
  static constexpr int kKinkHalvings = 2;
  static constexpr double kKinkShare = 0.4;  // of its cost's error, the variable's alone
  // A block's weight stays below this, and its damping below max_damping (SolveDamped). As
  // the other blocks converge lambda falls, so a pinned variable needs large weights; halving
  // releases the largest within 40 accepted steps.
  static constexpr double kMaxKinkWeight = 1e12;
  static constexpr int kMaxKinkRetries = 4;
  static constexpr double kKinkRaise = 16.0;
  static constexpr double kKinkRelax = 2.0;
  static constexpr std::size_t kMaxKinkCosts = 256;

  // r_k(x) + J_k (y - x): cost k's Gauss-Newton prediction of its residual at the trial point.
  void LinearizedResidual(int k, Eigen::VectorXd* lin) const {
    const FactorInfo& info = problem_.factor(problem_.costs()[At(k)].factor);
    *lin = costs_.Residual(k);
    for (std::size_t j = 0; j < info.variables.size(); ++j) {
      const int o = problem_.variable_offset(info.variables[j]);
      lin->noalias() += costs_.JacobianBlock(k, static_cast<int>(j)) *
                        (y_ - *x_).segment(o, info.block_sizes[j]);
    }
  }
  static std::size_t At(int i) { return static_cast<std::size_t>(i); }
  static BlockQpOptions Uncapped(BlockQpOptions o) {
    o.max_iterations = 0;  // the QP's own cap, 3 (rows + variables) + 10
    return o;
  }

  bool UseGaussNewton() const { return options_.constraint_curvature && use_gauss_newton_; }

  // The step QP on M + lambda I (M: one of the models, all on A's pattern).
  QpInfo SolveDamped(const Eigen::SparseMatrix<double>& M, double lambda) {
    H_ = M;
    for (std::size_t b = 0; b < size_.size(); ++b) {
      // lambda * weight, but never above max_damping (where lambda itself stops the solve).
      const double damping =
          std::min(lambda * kink_weight_[b], std::max(lambda, options_.max_damping * scale_));
      for (int i = offset_[b]; i < offset_[b] + size_[b]; ++i) H_.valuePtr()[diag_[At(i)]] += damping;
    }
    const QpInfo info = qp_.Solve(H_, d_, qp_blocks_, &theta_, &working_);
    // A capped QP that has not lowered the model yet spent its iterations on degenerate steps
    // (blocking rows added at step length zero, many rows through theta = 0): its zero step
    // would end the solve by the step size test. Such a step is finished by the QP with its
    // own cap and anti-cycling rule, from the working set the capped one reached. Measured on
    // the (5, 1000) chain, where it ended the solve at iteration 63 (then 147).
    if (info.status != QpStatus::kMaxIterations || Prediction(M) > cmc::internal::RoundOff(f_))
      return info;
    return uncapped_qp_.Solve(H_, d_, qp_blocks_, &theta_, &working_);
  }

  // The model without the curvature's negative part (positive semidefinite): A plus, on each
  // component's diagonal block, -min(K_c, 0) (K_c's eigenvalues below zero, sign flipped). Only
  // once per linearization, and only when A + lambda I is indefinite.
  void BuildFallback() {
    const int C = problem_.num_components();
    ParallelFor(C, threads_, [&](int c) {
      Curvature& w = curvature_[At(c)];
      w.has_negative = false;
      if (!w.has_curvature) return;
      w.eig.compute(w.K);
      const Eigen::VectorXd& ev = w.eig.eigenvalues();
      if (w.eig.info() != Eigen::Success || !(ev.minCoeff() < 0.0)) return;
      const Eigen::MatrixXd& V = w.eig.eigenvectors();
      w.negative_part.noalias() = V * (-ev.cwiseMin(0.0)).asDiagonal() * V.transpose();
      w.has_negative = true;
    });
    A_fallback_ = A_;  // the same pattern: every entry below is already stored
    has_fallback_ = false;
    for (int c = 0; c < C; ++c) {
      const Curvature& w = curvature_[At(c)];
      if (!w.has_negative) continue;
      has_fallback_ = true;
      const int o = offset_[At(c)];
      for (int j = 0; j < size_[At(c)]; ++j)
        for (int i = 0; i < size_[At(c)]; ++i)
          A_fallback_.coeffRef(o + i, o + j) += w.negative_part(i, j);
    }
    fallback_ready_ = true;
  }
  // Component c's multiplier estimates at its frame: mu per inequality row (the cone
  // projection's, zero off the active set), nu by least squares on grad = d f / d y.
  void ComponentMultipliers(int c, Eigen::VectorXd* grad, Eigen::VectorXd* nu,
                            Eigen::VectorXd* mu) const {
    const ComponentFrame& F = frames_[At(c)];
    mu->setZero(F.eval.g.size());
    for (std::size_t k = 0; k < F.active.size() &&
                            static_cast<Eigen::Index>(k) < F.cone_multipliers.size();
         ++k)
      (*mu)[F.active[k]] = F.cone_multipliers[static_cast<Eigen::Index>(k)];
    problem_.GatherComponent(c, grad_, grad);
    if (F.inv_scale.size() != 0) grad->array() *= F.inv_scale.array();
    EstimateEqualityMultipliers(F, *grad, nu, GraphRetraction(policy_));
  }

  // -(d.theta + 0.5 theta^T M theta) for the current step.
  double Prediction(const Eigen::SparseMatrix<double>& M) const {
    return -(d_.dot(theta_) + 0.5 * theta_.dot(M * theta_));
  }

  // Where each block of each cost lands in tangent coordinates, and the pattern of A: done once
  // (the tangent sizes are fixed by the problem's structure: a rank change stops the solve).
  void SetUpLayout() {
    const int C = problem_.num_components();
    const std::vector<int>& free = problem_.free_variables();
    const int nb = C + static_cast<int>(free.size());
    offset_.assign(At(nb), 0);
    size_.assign(At(nb), 0);
    int n = 0;
    for (int b = 0; b < nb; ++b) {
      offset_[At(b)] = n;
      size_[At(b)] = b < C ? frames_[At(b)].tangent_size()
                           : problem_.variable_size(free[At(b - C)]);
      n += size_[At(b)];
    }
    n_ = n;
    normal_c_.assign(At(C), 0.0);
    // One QP block per tangent block; a free variable's has no rows.
    qp_blocks_.assign(At(nb), QpBlock{});
    for (int b = 0; b < nb; ++b) {
      qp_blocks_[At(b)].offset = offset_[At(b)];
      qp_blocks_[At(b)].size = size_[At(b)];
      qp_blocks_[At(b)].rows.resize(0, size_[At(b)]);
    }
    // Blocks per cost, and the pairs of blocks (p <= q) that A couples; every block's own
    // diagonal pair exists, so that damping reaches a block that no cost reads.
    std::map<std::pair<int, int>, int> pair_index;
    auto pair_of = [&](int p, int q) {
      const auto key = std::make_pair(std::min(p, q), std::max(p, q));
      const auto it = pair_index.find(key);
      if (it != pair_index.end()) return it->second;
      const int k = static_cast<int>(pairs_.size());
      pairs_.push_back(key);
      pair_index.emplace(key, k);
      return k;
    };
    for (int b = 0; b < nb; ++b) pair_of(b, b);
    const int nc = static_cast<int>(problem_.costs().size());
    cost_layout_.assign(At(nc), CostLayout{});
    for (int k = 0; k < nc; ++k) {
      const FactorInfo& info = problem_.factor(problem_.costs()[At(k)].factor);
      CostLayout& L = cost_layout_[At(k)];
      for (std::size_t j = 0; j < info.variables.size(); ++j) {
        const int v = info.variables[j];
        const int c = problem_.component_of(v);
        const int blk = c >= 0 ? c : free_block_[At(v)];
        L.block_of.push_back(blk);
        L.row_in_block.push_back(c >= 0 ? problem_.local_offset(v) : 0);
        if (std::find(L.blocks.begin(), L.blocks.end(), blk) == L.blocks.end())
          L.blocks.push_back(blk);
      }
      std::sort(L.blocks.begin(), L.blocks.end());
      for (int blk : L.block_of)
        L.slot.push_back(static_cast<int>(
            std::find(L.blocks.begin(), L.blocks.end(), blk) - L.blocks.begin()));
      int col = 0;
      for (int blk : L.blocks) {
        L.columns.push_back(col);
        col += size_[At(blk)];
      }
      L.width = col;
      for (std::size_t i = 0; i < L.blocks.size(); ++i)
        for (std::size_t j = i; j < L.blocks.size(); ++j)
          L.pairs.push_back(pair_of(L.blocks[i], L.blocks[j]));
    }
    // Each pair block's and each block's terms, in cost order (AssembleModel).
    pair_terms_.assign(pairs_.size(), {});
    block_terms_.assign(At(nb), {});
    for (int k = 0; k < nc; ++k) {
      const CostLayout& L = cost_layout_[At(k)];
      std::size_t pk = 0;
      for (std::size_t i = 0; i < L.blocks.size(); ++i) {
        block_terms_[At(L.blocks[i])].push_back({k, static_cast<int>(i)});
        for (std::size_t j = i; j < L.blocks.size(); ++j, ++pk)
          pair_terms_[At(L.pairs[pk])].push_back(
              {k, static_cast<int>(i), static_cast<int>(j)});
      }
    }
    cost_basis_.resize(At(nc));
    pair_values_.resize(pairs_.size());
    for (std::size_t k = 0; k < pairs_.size(); ++k)
      pair_values_[k].setZero(size_[At(pairs_[k].first)], size_[At(pairs_[k].second)]);

    // The pattern of A (both triangles, every entry of every coupled pair of blocks), built in
    // column order so that AssembleModel can write the values in place.
    column_blocks_.assign(At(nb), {});
    for (std::size_t k = 0; k < pairs_.size(); ++k) {
      const int p = pairs_[k].first, q = pairs_[k].second;
      column_blocks_[At(q)].push_back({p, static_cast<int>(k), false});
      if (p != q) column_blocks_[At(p)].push_back({q, static_cast<int>(k), true});
    }
    for (auto& list : column_blocks_)
      std::sort(list.begin(), list.end(),
                [](const BlockRef& a, const BlockRef& b) { return a.block < b.block; });
    A_.resize(n_, n_);
    Eigen::VectorXi per_column(n_);
    for (int q = 0; q < nb; ++q) {
      int rows = 0;
      for (const BlockRef& r : column_blocks_[At(q)]) rows += size_[At(r.block)];
      per_column.segment(offset_[At(q)], size_[At(q)]).setConstant(rows);
    }
    A_.reserve(per_column);
    diag_.assign(At(n_), 0);
    for (int q = 0; q < nb; ++q)
      for (int j = 0; j < size_[At(q)]; ++j)
        for (const BlockRef& r : column_blocks_[At(q)])
          for (int i = 0; i < size_[At(r.block)]; ++i)
            A_.insert(offset_[At(r.block)] + i, offset_[At(q)] + j) = 0.0;
    A_.makeCompressed();
    for (int j = 0; j < n_; ++j) {
      for (int e = A_.outerIndexPtr()[j]; e < A_.outerIndexPtr()[j + 1]; ++e)
        if (A_.innerIndexPtr()[e] == j) diag_[At(j)] = e;
    }
    d_.setZero(n_);
    theta_.setZero(n_);
    working_.assign(At(nb), FlagList<Dynamic>());
    kink_weight_.assign(At(nb), 1.0);
    layout_ready_ = true;
  }

  // d = B^T grad f and A = sum_k (J_k B)^T (J_k B), one dense block product per coupled pair
  // (with cost groups: each group's d_g and A_g, then their weighted sums).
  void AssembleModel() {
    const int C = problem_.num_components();
    const bool grouped = !group_.empty();
    if (grouped) {
      group_d_.assign(group_weight_.size(), Eigen::VectorXd::Zero(n_));
      group_f_.assign(group_weight_.size(), 0.0);
      group_pairs_.resize(group_weight_.size());
      for (auto& P : group_pairs_) {
        P.resize(pairs_.size());
        for (std::size_t k = 0; k < pairs_.size(); ++k)
          P[k].setZero(size_[At(pairs_[k].first)], size_[At(pairs_[k].second)]);
      }
    }
    d_.setZero(n_);
    for (Eigen::MatrixXd& P : pair_values_) P.setZero();
    grad_.setZero(x_->size());
    const int nc = static_cast<int>(cost_layout_.size());
    // J_k B per cost, in parallel; then each pair block and each block of d sums its terms in
    // cost order on one thread, so A and d are bitwise the same for any thread count.
    constexpr int kChunk = 16;
    ParallelFor((nc + kChunk - 1) / kChunk, threads_, [&](int chunk) {
      for (int k = chunk * kChunk; k < std::min(nc, (chunk + 1) * kChunk); ++k) {
        const CostLayout& L = cost_layout_[At(k)];
        const FactorInfo& info = problem_.factor(problem_.costs()[At(k)].factor);
        Eigen::MatrixXd& RB = cost_basis_[At(k)];
        RB.setZero(costs_.Residual(k).size(), L.width);
        for (std::size_t j = 0; j < L.block_of.size(); ++j) {
          const int blk = L.block_of[j];
          const int col = L.columns[At(L.slot[j])];
          const auto J = costs_.JacobianBlock(k, static_cast<int>(j));
          if (blk < C) {
            const Eigen::MatrixXd& B = frames_[At(blk)].inv_scale.size() != 0
                                           ? user_basis_[At(blk)]
                                           : frames_[At(blk)].basis;
            RB.middleCols(col, size_[At(blk)]).noalias() +=
                J * B.middleRows(L.row_in_block[j], J.cols());
          } else {
            RB.middleCols(col, size_[At(blk)]) +=
                J * inv_scale_.segment(problem_.variable_offset(info.variables[j]), J.cols())
                        .asDiagonal();
          }
        }
      }
    });
    for (int k = 0; k < nc; ++k) {
      const CostLayout& L = cost_layout_[At(k)];
      const FactorInfo& info = problem_.factor(problem_.costs()[At(k)].factor);
      const auto r = costs_.Residual(k);
      const double w = grouped ? group_weight_[At(group_[At(k)])] : 1.0;
      if (grouped) group_f_[At(group_[At(k)])] += 0.5 * r.squaredNorm();
      for (std::size_t j = 0; j < L.block_of.size(); ++j) {
        const auto J = costs_.JacobianBlock(k, static_cast<int>(j));
        grad_.segment(problem_.variable_offset(info.variables[j]), J.cols()).noalias() +=
            w * (J.transpose() * r);
      }
    }
    const auto term = [&](int cost, int i) {  // (J B) of cost `cost`, its block i
      const CostLayout& L = cost_layout_[At(cost)];
      return cost_basis_[At(cost)].middleCols(L.columns[At(i)], size_[At(L.blocks[At(i)])]);
    };
    ParallelFor(static_cast<int>(pairs_.size()), threads_, [&](int p) {
      for (const Term& t : pair_terms_[At(p)]) {
        Eigen::MatrixXd& P =
            grouped ? group_pairs_[At(group_[At(t.cost)])][At(p)] : pair_values_[At(p)];
        P.noalias() += term(t.cost, t.i).transpose() * term(t.cost, t.j);
      }
    });
    ParallelFor(static_cast<int>(size_.size()), threads_, [&](int b) {
      for (const BlockTerm& t : block_terms_[At(b)]) {
        Eigen::VectorXd& d = grouped ? group_d_[At(group_[At(t.cost)])] : d_;
        d.segment(offset_[At(b)], size_[At(b)]).noalias() +=
            term(t.cost, t.i).transpose() * costs_.Residual(t.cost);
      }
    });
    grad_norm_ = grad_.norm();
    if (grouped) CombineGroups();
  }

  // d, A's pair blocks and f as the weighted sums of the groups' parts.
  void CombineGroups() {
    d_.setZero(n_);
    f_ = 0.0;
    for (Eigen::MatrixXd& P : pair_values_) P.setZero();
    for (std::size_t g = 0; g < group_weight_.size(); ++g) {
      const double w = group_weight_[g];
      d_ += w * group_d_[g];
      f_ += w * group_f_[g];
      for (std::size_t k = 0; k < pairs_.size(); ++k) pair_values_[k] += w * group_pairs_[g][k];
    }
  }

  // A's values in its column order (the pattern of SetUpLayout), from the pair blocks.
  // Each column block's values start at its first column's entry of the compressed pattern,
  // so the blocks are written in parallel.
  void WriteValues() {
    const int nb = static_cast<int>(size_.size());
    ParallelFor(nb, threads_, [&](int q) {
      if (size_[At(q)] == 0) return;
      double* val = A_.valuePtr() + A_.outerIndexPtr()[offset_[At(q)]];
      for (int j = 0; j < size_[At(q)]; ++j)
        for (const BlockRef& ref : column_blocks_[At(q)]) {
          const Eigen::MatrixXd& P = pair_values_[At(ref.pair)];
          const int m = size_[At(ref.block)];
          if (!ref.transposed) {
            for (int i = 0; i < m; ++i) *val++ = P(i, j);
          } else {
            for (int i = 0; i < m; ++i) *val++ = P(j, i);
          }
        }
    });
  }

  // A_cc -= sym(B^T C B) with C = sum nu_i hess h_i + sum mu_j hess g_j of component c: the
  // constraints' curvature in the Gauss-Newton model (as cmc::LevenbergMarquardt's), nu by
  // least squares on grad f, mu the cone multipliers. C comes from each constraint factor's
  // Jacobian differenced along its own coordinates (cmc/sparse/constraint_curvature.hpp),
  // skipping the factors whose multipliers are all zero. Where a factor cannot be evaluated
  // the block keeps the Gauss-Newton model.
  void SubtractCurvature(int c) {
    const ComponentFrame& F = frames_[At(c)];
    const int nt = size_[At(c)];
    Eigen::VectorXd& mu = mu_[At(c)];
    Curvature& w = curvature_[At(c)];
    ComponentMultipliers(c, &w.grad, &w.nu, &mu);
    if (nt == 0 || F.eval.h.size() + F.eval.g.size() == 0) return;
    if (w.C.Compute(problem_, F, &w.nu, &mu) != EvalStatus::kOk) return;
    if (!w.C.Apply(w.nu, mu, F.basis, &w.CB)) return;
    TransposeProduct(F.basis, w.CB, &w.M);
    if (!w.M.allFinite()) return;
    w.K = -0.5 * (w.M + w.M.transpose());  // the curvature block of the model
    pair_values_[At(c)] += w.K;
    w.has_curvature = true;  // BuildFallback may need K's negative part
  }

  struct Curvature {  // scratch of SubtractCurvature, one per component
    Eigen::VectorXd grad, nu;
    ConstraintCurvature C;
    Eigen::MatrixXd CB, M, K, negative_part;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig;
    bool has_curvature = false;  // K holds this linearization's curvature block
    bool has_negative = false;   // negative_part holds -min(K, 0) != 0 (BuildFallback)
  };

  struct CostLayout {
    std::vector<int> block_of;      // per factor block: the tangent block it lands in
    std::vector<int> row_in_block;  // per factor block: its offset in the component's point
    std::vector<int> slot;          // per factor block: its index in `blocks`
    std::vector<int> blocks;        // the tangent blocks the cost reads, increasing
    std::vector<int> columns;       // their first column in J_k B
    std::vector<int> pairs;         // pair index of (blocks[i], blocks[j]), i <= j, row-major
    int width = 0;
  };
  struct Term {  // cost `cost`'s product (J B)_i^T (J B)_j, i, j into its CostLayout::blocks
    int cost, i, j;
  };
  struct BlockTerm {  // cost `cost`'s (J B)_i^T r, i into its CostLayout::blocks
    int cost, i;
  };
  struct BlockRef {
    int block;        // row block
    int pair;         // into pairs_
    bool transposed;  // the pair is stored as (column block, row block)
  };

  const Problem& problem_;
  const TrustRegionOptions& options_;
  const ComponentProjection& policy_;
  const int threads_;
  Eigen::VectorXd* x_;
  const Eigen::VectorXd inv_scale_;  // 1 / s over the flat point (ones: unscaled)

  std::vector<ComponentFrame> frames_;
  std::vector<Eigen::MatrixXd> user_basis_;  // diag(1/s_c) B_c (scaled components only)
  std::vector<std::unique_ptr<ComponentProjection::Workspace>> workspaces_;  // not movable
  std::vector<Eigen::VectorXd> points_, moved_, theta_c_;
  std::vector<QpStatus> cone_status_;
  std::vector<FrameStatus> frame_status_c_;
  std::vector<RetractionResult> results_;
  std::vector<double> normal_c_;
  std::vector<Curvature> curvature_;
  std::vector<Eigen::VectorXd> mu_;  // per component: cone multiplier of every inequality
  std::vector<int> free_block_, ineq_offset_;

  bool layout_ready_ = false;
  std::vector<int> offset_, size_;
  int n_ = 0;
  std::vector<CostLayout> cost_layout_;
  std::vector<std::pair<int, int>> pairs_;
  std::vector<Eigen::MatrixXd> pair_values_;
  std::vector<std::vector<BlockRef>> column_blocks_;
  std::vector<int> diag_;
  std::vector<Eigen::MatrixXd> cost_basis_;  // J_k B per cost (AssembleModel)
  std::vector<std::vector<Term>> pair_terms_;
  std::vector<std::vector<BlockTerm>> block_terms_;

  std::vector<int> group_;              // per cost (empty: no groups)
  std::vector<double> group_weight_, group_f_;  // per group: weight, 0.5 |r_g|^2
  std::vector<Eigen::VectorXd> group_d_;       // per group: B^T J_g^T r_g
  std::vector<std::vector<Eigen::MatrixXd>> group_pairs_;  // per group: A_g's pair blocks
  CostEvaluation costs_, costs_y_;
  Eigen::SparseMatrix<double> A_, H_, A_fallback_;
  bool fallback_ready_ = false, has_fallback_ = false;
  Eigen::SparseMatrix<double> A_gauss_newton_;  // A without the curvature (constraint_curvature)
  bool use_gauss_newton_ = true;                // the model of the next step
  Eigen::VectorXd d_, theta_cone_, theta_, y_, grad_;
  std::vector<QpBlock> qp_blocks_;
  std::vector<FlagList<Dynamic>> working_;
  BlockQp qp_, uncapped_qp_;
  FrameStatus frame_status_ = FrameStatus::kOk;
  double f_ = 0.0, grad_norm_ = 0.0, scale_ = 1.0, normal_motion_ = 0.0;
  int num_active_ = 0;
  bool kink_damping_ = true;
  bool model_metric_ = false;
  bool correct_accepted_ = false;
  Eigen::VectorXd kept_y_, kept_theta_;
  double kept_normal_ = 0.0;
  bool kept_use_gauss_newton_ = false;
  bool soc_enabled_ = false, soc_applied_ = false;
  double soc_lambda_ = -1.0;
  std::vector<Eigen::VectorXd> deviation_;
  std::vector<ComponentEvaluation> soc_eval_;
  std::vector<char> soc_bound_;
  std::vector<double> soc_dtheta2_;
  static constexpr double kSocMaxRatio = 0.1, kSocMinRatio = 1e-8;
  static constexpr double kMetricFloor = 1e-6;
  std::vector<Eigen::LLT<Eigen::MatrixXd>> metric_;
  std::vector<char> metric_ok_;
  std::vector<double> kink_weight_;  // per tangent block: its damping is lambda times this
  double kink_lambda_ = 0.0;  // the lambda of the last DampKinks call, and its retries
  int kink_retries_ = 0;
  struct KinkShare {
    double share;  // cost's share of the model error
    int cost;
    double error;  // |r(y) - r(x) - J (y - x)| of the cost
  };
  std::vector<KinkShare> kink_share_;  // DampKinks' scratch
  Eigen::VectorXd z_, kink_out_, kink_lin_;
};

}  // namespace internal

/// Levenberg-Marquardt on a finalized cmc::Problem (see the file comment).
class LevenbergMarquardt {
 public:
  TrustRegionOptions options;
  // Its Options::graph turns on the graph retraction (see the file comment): off by default,
  // since on a badly conditioned split (eight points on circles pulled by a cost,
  // tests/sparse_lm_test.cpp) the solve with it stalls; the chain and quadruped benchmarks
  // run cmc with it, model_metric and second_order_correction.
  ComponentProjection retraction;
  int num_threads = 1;  // components in parallel (1: the calling thread only)
  // Scale each variable entry by s_j = 1 + |column j of the cost Jacobian| at the feasible
  // start (Jacobi scaling, as Ceres scales its linear solves), for the whole solve: the tangent
  // bases, the cones, the damping and the retraction's metric are those of the scaled
  // variables s (.) x. A stiff cost (a collocation defect with a small sigma) then gets
  // coordinates in which the retraction's correction hardly moves its variables, so its
  // valley stays straight; without it the correction, orthogonal in the problem's units,
  // bends the valley and the steps become short. The gradient test is on the scaled
  // projected gradient.
  bool jacobi_scaling = true;
  // Per-block damping where the cost is not differentiable (SparseSubproblem::DampKinks): a
  // rejected step whose model error comes from variables at a kink of the cost raises the
  // damping of their blocks only, so the other blocks go on converging. On a smooth cost
  // only a long step far beyond a residual's quadratic range can trigger it.
  bool kink_damping = true;
  // The retraction restores an inequality that the step would cross along the tangent metric
  // of the component's Gauss-Newton block (plus 1e-6 of its largest diagonal entry): the
  // correction the cost minds least. false: the Euclidean metric of the tangent coordinates.
  bool model_metric = false;
  // After a rejected step whose retraction had to put inequalities back on their bounds: the
  // second-order correction (SparseSubproblem::SecondOrderCorrection), with the graph retraction.
  bool second_order_correction = false;
  // With second_order_correction: a step accepted with a ratio below 0.75 (where the damping
  // hardly falls) whose retraction restored inequalities is also corrected, and the
  // corrected trial replaces it when it lowers the cost more (one more step QP, retraction
  // and cost evaluation when it applies). Where active limits curve on the manifold the
  // restoring move costs a stiff cost |J_k B dtheta|^2 / 2 that the model does not see, and
  // the steps that are accepted despite it keep the damping binding.
  bool correct_accepted_steps = false;
  // The step QP (cmc/sparse/step_qp.hpp). Its active-set iterations are capped at 20 per step:
  // each iterate of the primal method is feasible and lowers the model, so a capped step is
  // still a descent step (the ratio test judges it), and its working set warm-starts the next
  // step's QP. The first steps of a long trajectory cross hundreds of limits, hundreds of QP
  // iterations each uncapped, more as K grows (`chain_trajectory --links 20 --knots 100
  // --solver cmc --max-iter 20 --step-qp-iterations 0|20` prints the QP's time both ways).
  // A capped QP that has not lowered the model yet is finished uncapped (SolveDamped).
  BlockQpOptions step_qp = StepQpDefaults();

  template <class... Callbacks>
  Summary Solve(const Problem& problem, Eigen::VectorXd* x, Callbacks&&... callbacks) const {
    cmc::internal::Stopwatch clock;
    Summary summary;
    summary.solver = "sparse-levenberg-marquardt";
    std::string why;
    ComponentProjection policy = retraction;
    policy.mutable_options().tolerances = options.tolerances;
    if (!options.IsValid(&why) || !policy.IsValid(&why) ||
        !problem.finalized() || x == nullptr || x->size() != problem.ambient_size() ||
        num_threads < 1) {
      summary.termination = TerminationType::kInvalidInput;
      if (why.empty()) {
        if (!problem.finalized()) {
          why = "the problem is not finalized (call Problem::Finalize)";
        } else if (x == nullptr || x->size() != problem.ambient_size()) {
          why = "x must have the problem's ambient size (" +
                std::to_string(problem.ambient_size()) + ")";
        } else {
          why = "num_threads must be at least 1";
        }
      }
      summary.message = why;
      return summary;
    }
    if (!PrepareStart(problem, policy, x, &summary, clock)) {
      summary.total_time_s = clock.seconds();
      return summary;
    }
    Eigen::VectorXd inv_scale;
    if (jacobi_scaling && !JacobiScaling(problem, *x, &inv_scale)) {
      summary.termination = TerminationType::kEvaluationFailed;
      summary.message = "the cost at the feasible start cannot be evaluated";
      summary.total_time_s = clock.seconds();
      return summary;
    }
    internal::SparseSubproblem sub(problem, options, policy, num_threads, x, inv_scale,
                                   step_qp);
    sub.set_kink_damping(kink_damping);
    sub.set_model_metric(model_metric);
    sub.set_second_order_correction(second_order_correction);
    sub.set_correct_accepted_steps(correct_accepted_steps);
    Summary out = cmc::internal::RunTrustRegion(options, &sub, &summary, clock, callbacks...);
    out.tangent_dimension = sub.tangent_size();
    return out;
  }

  /// 1 / s with s_j = 1 + |column j of the cost Jacobian at x| (jacobi_scaling): the scaling
  /// a solve takes at its feasible start (false when a cost fails there).
  static bool JacobiScaling(const Problem& problem, const Eigen::VectorXd& x,
                            Eigen::VectorXd* inv_scale) {
    CostEvaluation costs;
    if (problem.EvaluateCosts(x, &costs, true) != EvalStatus::kOk) return false;
    Eigen::VectorXd col2 = Eigen::VectorXd::Zero(x.size());
    for (int k = 0; k < costs.num_costs(); ++k) {
      const FactorInfo& info = problem.factor(problem.costs()[static_cast<std::size_t>(k)].factor);
      for (std::size_t b = 0; b < info.variables.size(); ++b) {
        const auto J = costs.JacobianBlock(k, static_cast<int>(b));
        col2.segment(problem.variable_offset(info.variables[b]), J.cols()) +=
            J.colwise().squaredNorm().transpose();
      }
    }
    *inv_scale = (1.0 + col2.array().sqrt()).inverse().matrix();
    return inv_scale->allFinite();
  }

 private:
  static BlockQpOptions StepQpDefaults() {
    BlockQpOptions o;
    o.max_iterations = 20;
    return o;
  }

  // x0 finite, every component feasible or projected onto its set (components in parallel).
  bool PrepareStart(const Problem& problem, const ComponentProjection& policy, Eigen::VectorXd* x,
                    Summary* summary, const cmc::internal::Stopwatch& clock) const {
    for (Eigen::Index i = 0; i < x->size(); ++i) {
      if (!std::isfinite((*x)[i])) {
        summary->termination = TerminationType::kInvalidInput;
        summary->message = "x0[" + std::to_string(i) + "] is not finite";
        return false;
      }
    }
    const double tol = options.tolerances.feasibility;
    const int C = problem.num_components();
    std::vector<double> v0(static_cast<std::size_t>(C));
    std::vector<RetractionResult> r(static_cast<std::size_t>(C));
    std::vector<Eigen::VectorXd> y(static_cast<std::size_t>(C));
    ParallelFor(C, num_threads, [&](int c) {
      const std::size_t i = static_cast<std::size_t>(c);
      v0[i] = problem.MaxViolation(c, *x);
      if (v0[i] > tol && std::isfinite(v0[i])) {
        Eigen::VectorXd z;
        problem.GatherComponent(c, *x, &z);
        r[i] = policy.Project(problem, c, z, &y[i]);
      }
    });
    double start = 0.0, after = 0.0;
    for (int c = 0; c < C; ++c) {
      const std::size_t i = static_cast<std::size_t>(c);
      start = std::max(start, v0[i]);
      if (!std::isfinite(v0[i])) {
        summary->start_violation = v0[i];
        summary->termination = TerminationType::kEvaluationFailed;
        summary->message = "at x0, component " + std::to_string(c) +
                           ": a constraint cannot be evaluated";
        return false;
      }
      summary->projection_iterations += r[i].iterations;
      if (v0[i] <= tol) {
        after = std::max(after, v0[i]);
        continue;
      }
      if (!r[i].ok()) {
        summary->start_violation = start;
        summary->termination = TerminationType::kInfeasibleStart;
        char buf[128];
        std::snprintf(buf, sizeof buf, " (violation %.3g, tolerance %.3g, %d iterations)",
                      r[i].violation, tol, r[i].iterations);
        summary->message = "projection of component " + std::to_string(c) +
                           " of x0 failed: " + ToString(r[i].status) + buf;
        return false;
      }
      after = std::max(after, r[i].violation);
    }
    summary->start_violation = start;
    for (int c = 0; c < C; ++c) {
      const std::size_t i = static_cast<std::size_t>(c);
      if (v0[i] > tol) {
        problem.ScatterComponent(c, y[i], x);
        summary->start_projected = true;
      }
    }
    summary->projection_time_s = summary->start_projected ? clock.seconds() : 0.0;
    summary->max_violation = after;
    summary->feasible_point = true;
    return true;
  }
};

}  // namespace cmc::sparse
