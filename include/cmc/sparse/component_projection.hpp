// cmc/sparse/component_projection.hpp: the retraction of one constraint-connected component of
// a cmc::Problem, the metric projection (paper eq. 12)
//   R_y(v) = argmin_w |w - (y + v)|^2  s.t.  h(w) = 0, g(w) >= 0
// on the component's own point, with sparse linear algebra. The sparse counterpart of
// cmc::NewtonProjection (cmc/newton_projection.hpp): same statuses, same contract
// (cmc/retraction.hpp), same globalization.
//
//   cmc::sparse::ComponentProjection retraction;           // default options
//   cmc::sparse::ComponentProjection::Workspace ws;        // buffers: one per component, thread
//   Eigen::VectorXd y;
//   cmc::RetractionResult r = retraction.Retract(problem, frame, v, &y, &ws);  // y = R(v)
//   r = retraction.Project(problem, c, z, &y, &ws);        // nearest feasible point to z
//   if (r.ok()) { /* y is feasible to the tolerance; r.exact(): certified projection */ }
//
// Each iteration at w_k (with z the target) solves the linearized projection
//   min |w_k + d - z|^2  s.t.  h + J_h d = 0,  g + J_g d >= 0
// exactly, in null-space form on the component's frame (cmc/sparse/component_frame.hpp):
// d = d_p + B u, with d_p the min-norm solution of J_h d = -h (the split's J_B^-1 solve,
// made orthogonal to null(J_h) with B), and u the least-distance QP
//   min |u - B^T (z - w_k)|^2  s.t.  (J_g B) u >= -g - J_g d_p
// over the inequality rows its unconstrained answer violates, grown until no other linearized
// row is violated (an outer active-set loop; the QP is small and dense, cmc/least_distance.hpp,
// certified). Since B is orthonormal and d_p is orthogonal to it, that QP is the whole step QP.
//
// Curvature, adaptively. With the identity Hessian (Gauss-Newton) the rate is linear, about
// kappa |nu| (curvature times the distance from z to the set): O(kappa^2 |v|^2) for a tangent
// step v, so small retractions converge in 3-5 iterations, but at a 24-link knot a moderate
// step took 25-40. Once the ratio of consecutive steps exceeds kSlowGaussNewton (0.05), the
// QP's Hessian becomes W = I - B^T C B, C = sum nu_i hess h_i + sum lambda_j hess g_j, the
// projection's Lagrangian Hessian restricted to the tangent space, as in NewtonProjection. C
// comes from cmc/sparse/constraint_curvature.hpp: each constraint factor's Jacobian differenced
// along the factor's own coordinates (C itself, so C B for each iterate's basis), or the
// component's along the columns of B (C B_0, and (C B_0)(B_0^T B) for a later basis),
// whichever needs fewer evaluations. Either is rebuilt for new multipliers without new
// evaluations, and refreshed when w has moved by more than 1e-2 (1 + |w|) (the dense rule).
// The QP then runs in s = L^T u (L L^T = W), where it is again a least-distance program. The
// normal part's curvature (B^T C d_p) is left out: d_p is O(|h|), so this costs nothing in rate.
// Measured (docs/sparse.md): 7-9 iterations instead of 25-42 for moderate steps.
//
// Retract: the orthographic retraction first (Absil and Malick, "Projection-like retractions
// on matrix manifolds", SIAM J. Optim. 2012): y + v moved along the normal cone at the start y,
//   h(w) = 0,  g(w) >= 0,  w - (y + v) = J_h(y)^T nu + J_g(y)^T lambda,  lambda >= 0 (g(w)),
// by the iteration above with every Jacobian frozen at y (a chord method: the start's split,
// basis and tangent rows, so an iteration costs one evaluation without Jacobians). Like the
// metric projection it is a second-order retraction (the two differ by O(|v|^3), tested), and
// the chord contracts by about kappa |v| per iteration. Where it does not settle (a contraction
// above kChordContraction, a rate that would not settle within the cap, a failed evaluation or
// QP) Retract computes the metric projection. On the quadruped jump it cut the retractions'
// time 6.4x (docs/sparse.md).
// Options::orthographic = false: the metric projection always. Project is always metric.
//
// Options::graph: the same chord with the split's coordinates instead of the normal space,
//   h(w) = 0,  g(w) >= 0,  W B_N^-1 (w - z)_N = T_A^T lambda,  lambda >= 0 (g_A(w) = 0),
// (B_N: the basis' rows at the non-basic variables, T = J_g(y) B, W a tangent metric, I when
// Retract is given none): each chord step restores h on the basic variables alone (J_B^-1, the
// split's own solve), so where no inequality binds the non-basic variables land exactly on
// (y + v)_N, and an inequality the step would cross is restored along W^-1 T_A^T. It is a
// first-order retraction (y - (y + v) = O(|v|^2) on the basic variables), not a second-order
// one: a driver whose model has the constraints' curvature needs the matching multipliers,
// J_B^-T (grad f - J_g^T mu)_B (EstimateEqualityMultipliers with basic = true), as the sparse
// LM uses.
// A cost that reads only non-basic variables is exactly as linear along it as in them; the
// sparse LM picks this retraction for that reason (cmc/sparse/levenberg_marquardt.hpp). Its
// domain is smaller (a non-basic step that the basic variables cannot absorb has no graph
// point): where its chord does not settle, Retract computes the metric projection.
//
// The iterates' frames use one Cholesky-QR pass and skip the |J_h B| check (FrameOptions):
// only span(B) decides the fixed point, and feasibility is certified on h and g themselves.
//
// Globalization as NewtonProjection: the exact-penalty merit 0.5 |w - z|^2 + rho (|h|_1 +
// |min(g, 0)|_1), compared by its change; a second-order correction (min-norm step back onto the
// equalities and the rows the step kept) before backtracking. Restoration (when the linearized
// constraints are inconsistent, J_h loses rank at an infeasible point, or SQP steps stall): a
// sparse Levenberg-Marquardt step -J_V^T (J_V J_V^T + lm I)^-1 c_V on the equalities and the
// violated inequalities (Eigen::SimplicialLDLT), with lm adapted as in the dense policy.
//
// Statuses (cmc/retraction.hpp): kSuccess only when w is feasible to Tolerances::feasibility
// AND the step QP, solved and certified at w (at y for the orthographic retraction), moved w
// by at most step_tolerance (1 + |w| + |z - w|); kInexact when w is feasible but that test did not pass (from Project, w may then
// be the earlier feasible iterate nearest to z; from FeasiblePoint, the first feasible one);
// kRankDeficient when J_h is rank-deficient at a feasible point; kInfeasible when the
// violation is stationary above the tolerance; kNotConverged on a stall or the iteration cap; kEvaluationFailed when a factor
// fails at an iterate that must be used. On every status but kSuccess and kInexact *y is left
// untouched. Nothing throws.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>
#ifdef CMC_SPARSE_TRACE
#include <cstdio>
#endif

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/QR>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "cmc/least_distance.hpp"
#include "cmc/problem.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/retraction.hpp"
#include "cmc/sparse/component_frame.hpp"
#include "cmc/sparse/constraint_curvature.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc::sparse {

namespace internal {

inline double Violation(const Eigen::VectorXd& h, const Eigen::VectorXd& g) {
  double v = 0.0;
  for (Eigen::Index i = 0; i < h.size(); ++i) v = std::max(v, std::abs(h[i]));
  for (Eigen::Index i = 0; i < g.size(); ++i) v = std::max(v, -g[i]);
  return std::isnan(v) ? std::numeric_limits<double>::infinity() : v;
}
inline double L1(const Eigen::VectorXd& h, const Eigen::VectorXd& g) {
  double v = 0.0;
  for (Eigen::Index i = 0; i < h.size(); ++i) v += std::abs(h[i]);
  for (Eigen::Index i = 0; i < g.size(); ++i) v += std::max(-g[i], 0.0);
  return v;
}
inline double Theta(const Eigen::VectorXd& h, const Eigen::VectorXd& g) {
  double v = h.squaredNorm();
  for (Eigen::Index i = 0; i < g.size(); ++i) v += g[i] < 0.0 ? g[i] * g[i] : 0.0;
  return 0.5 * v;
}

}  // namespace internal

class ComponentProjection {
 public:
  struct Options {
    Tolerances tolerances;             // feasibility is the certificate; rank for the split
    int max_iterations = 100;          // per Retract (>= 1); Gauss-Newton: linear rate
    int max_project_iterations = 500;  // per Project (>= 1)
    double step_tolerance = 1e-13;     // converged when |d| <= this (1 + |w| + |z - w|); (0, 1)
    int max_backtracks = 30;           // halvings of one step (>= 0)
    // Add the constraint curvature (differenced Jacobians along B: n component evaluations)
    // once Gauss-Newton contracts by less than kSlowGaussNewton per iteration.
    bool curvature = true;
    // Retract: first the orthographic retraction (the chord iteration on the start's frame, see
    // the header), the metric projection only where that does not settle. false: the metric
    // projection always (eq. 12 as written).
    bool orthographic = true;
    // With orthographic: the chord moves only the split's basic variables to restore h = 0
    // (the graph retraction of the split, see the header), and the non-basic ones land on
    // y + v unless an inequality binds. false: along the normal cone at y.
    bool graph = false;
    FrameOptions frame;                // the split's pivoting
  };

  /// Buffers of one retraction (two frames: the iterate and the trial). Reused across calls
  /// they make the iteration allocation-light; one per component and thread.
  class Workspace {
   public:
    int iterations_total = 0;  // inner iterations over the workspace's life (for statistics)
    // Variable scaling of Project (see ComponentFrame::inv_scale; empty: none): z and y are
    // then scaled points and the projection is the nearest point in the scaled metric.
    // Retract takes the scaling of the frame it starts from.
    Eigen::VectorXd project_inv_scale;

   private:
    friend class ComponentProjection;
    ComponentFrame frames[2];
    Eigen::VectorXd d_part, d_p, d, r, w0, u, b_all, lambda, q, nu, trial, step;
    Eigen::VectorXd nu_prev, lambda_prev, best;
    Eigen::MatrixXd G;
    Eigen::VectorXd b;
    FlagList<Dynamic> working, ldp_active;
    std::vector<int> rows, kept;
    std::vector<char> dropped;
    // The step QP's coordinates: tangent (Gauss-Newton) or s = L^T u with L L^T = W (curved).
    const Eigen::MatrixXd* qp_rows = nullptr;
    const Eigen::VectorXd* qp_w0 = nullptr;
    Eigen::MatrixXd rows_s, W, CB;  // CB = C B for the iterate's basis B
    Eigen::VectorXd w0_s;
    Eigen::LLT<Eigen::MatrixXd> llt;
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen;
    ConstraintCurvature curvature;  // C's differences, taken at curvature.at()
    ComponentEvaluation probe;
    Eigen::VectorXd unscaled;  // scratch of Evaluate
    Eigen::SparseMatrix<double, Eigen::RowMajor> J_V;
    Eigen::VectorXd c_V;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt;
    Eigen::MatrixXd basis_n;                  // graph chord: B's non-basic rows
    Eigen::PartialPivLU<Eigen::MatrixXd> lu_n;  // and their LU
    Eigen::VectorXd r_n;
  };

  ComponentProjection() = default;
  explicit ComponentProjection(const Options& options) : options_(options) {}
  const Options& options() const { return options_; }
  Options& mutable_options() { return options_; }

  bool IsValid(std::string* why = nullptr) const {
    const auto fail = [&](const std::string& m) {
      if (why != nullptr) *why = "ComponentProjection: " + m;
      return false;
    };
    std::string t;
    if (!options_.tolerances.IsValid(&t)) return fail("tolerances: " + t);
    if (options_.max_iterations < 1) return fail("max_iterations must be at least 1");
    if (options_.max_project_iterations < 1)
      return fail("max_project_iterations must be at least 1");
    if (!(options_.step_tolerance > 0.0 && options_.step_tolerance < 1.0))
      return fail("step_tolerance must be in (0, 1)");
    if (options_.max_backtracks < 0) return fail("max_backtracks must be non-negative");
    if (!(options_.frame.pivot_threshold > 0.0 && options_.frame.pivot_threshold <= 1.0))
      return fail("frame.pivot_threshold must be in (0, 1]");
    return true;
  }

  /// y = R(v) = the projection of at.y + v, starting at the frame's point (its Jacobians and
  /// split are reused). v: a step over the component's point (tangent or not).
  /// tangent_metric (optional): the Cholesky factor of an SPD metric W on the frame's tangent
  /// coordinates, in which the orthographic and graph retractions restore inequalities that
  /// the step crosses (min (u - u_0)^T W (u - u_0) instead of |u - u_0|^2); the metric
  /// projection ignores it.
  RetractionResult Retract(const Problem& problem, const ComponentFrame& at,
                           const Eigen::Ref<const Eigen::VectorXd>& v, Eigen::VectorXd* y,
                           Workspace* ws = nullptr,
                           const Eigen::LLT<Eigen::MatrixXd>* tangent_metric = nullptr) const {
    RetractionResult bad;
    bad.status = RetractionStatus::kEvaluationFailed;
    bad.violation = std::numeric_limits<double>::infinity();
    if (v.size() != at.y.size()) return bad;
    Workspace local;
    const Eigen::VectorXd z = at.y + v;
    const bool usable = at.status != FrameStatus::kEvaluationFailed &&
                        at.eval.status == EvalStatus::kOk &&
                        at.eval.component() == at.component;
    Workspace* w = ws != nullptr ? ws : &local;
    if (usable && options_.orthographic && at.status != FrameStatus::kEqualityRankDeficient) {
      RetractionResult r;
      if (Orthographic(problem, at, z, y, w, &r, tangent_metric, options_.graph)) return r;
    }
    return Solve(problem, at.component, z, at.y, usable ? &at : nullptr,
                 options_.max_iterations, y, w);
  }

  /// y = the nearest feasible point of component c to z (its own point).
  RetractionResult Project(const Problem& problem, int c,
                           const Eigen::Ref<const Eigen::VectorXd>& z, Eigen::VectorXd* y,
                           Workspace* ws = nullptr) const {
    return ProjectFrom(problem, c, z, y, ws, /*until_feasible=*/false);
  }

  /// y = a feasible point of component c near z: Project's iteration, stopped at its first
  /// feasible iterate (kInexact: no stationarity test is made; a failure as Project's). For
  /// starting points, where any nearby feasible point serves and the nearest one can be a long
  /// way along a curved set.
  RetractionResult FeasiblePoint(const Problem& problem, int c,
                                 const Eigen::Ref<const Eigen::VectorXd>& z, Eigen::VectorXd* y,
                                 Workspace* ws = nullptr) const {
    return ProjectFrom(problem, c, z, y, ws, /*until_feasible=*/true);
  }

 private:
  // Project and FeasiblePoint: the iteration from z itself, keeping the nearest feasible iterate.
  RetractionResult ProjectFrom(const Problem& problem, int c,
                               const Eigen::Ref<const Eigen::VectorXd>& z, Eigen::VectorXd* y,
                               Workspace* ws, bool until_feasible) const {
    Workspace local;
    const Eigen::VectorXd zv = z;
    return Solve(problem, c, zv, zv, nullptr, options_.max_project_iterations, y,
                 ws != nullptr ? ws : &local, /*keep_best=*/true, until_feasible);
  }

  enum class Restoration { kMoved, kStuck, kStationary, kEvaluationFailed };

  // d = the min-norm solution of J_h d = -h with F's split (SolveBasic, then its part along
  // F's basis removed).
  static void NormalStep(const ComponentFrame& F, const Eigen::VectorXd& h, Eigen::VectorXd* d,
                         Workspace* ws) {
    if (h.size() == 0) {
      d->setZero(F.y.size());
      return;
    }
    F.reduction.SolveBasic(-h, &ws->d_part);
    *d = ws->d_part;
    d->noalias() -= F.basis * (F.basis.transpose() * ws->d_part);
  }

  // The linearized projection's data at w, with F's split, basis and J_g (F's own point's in
  // Solve, the start's in Orthographic) and the constraint values h, g at w: the normal step
  // d_p (min-norm solution of J_h d = -h), r = z - w, w0 = B^T r and the QP's right-hand
  // sides b_all = -g - J_g d_p.
  // graph: d_p = J_B^-1 (-h) on the basic variables only, and w0 the tangent step that puts
  // the non-basic variables at z's (B_N w0 = (z - w)_N, B_N the basis' non-basic rows, LU in
  // ws->lu_n).
  static void LinearizedProjection(const ComponentFrame& F, const Eigen::VectorXd& h,
                                   const Eigen::VectorXd& g, const Eigen::VectorXd& w,
                                   const Eigen::VectorXd& z, Workspace* ws, bool graph = false) {
    ws->r = z - w;
    if (graph) {
      if (h.size() == 0) {
        ws->d_p.setZero(F.y.size());
      } else {
        F.reduction.SolveBasic(-h, &ws->d_p);
      }
      const std::vector<int>& nb = F.reduction.nonbasic();
      ws->r_n.resize(static_cast<Eigen::Index>(nb.size()));
      for (std::size_t t = 0; t < nb.size(); ++t)
        ws->r_n[static_cast<Eigen::Index>(t)] = ws->r[nb[t]];
      ws->w0 = ws->lu_n.solve(ws->r_n);
    } else {
      NormalStep(F, h, &ws->d_p, ws);
      ws->w0.noalias() = F.basis.transpose() * ws->r;
    }
    if (g.size() > 0) {
      ws->b_all = -g;
      ws->b_all.noalias() -= F.eval.J_g_x * ws->d_p;
    }
  }

  // The chord's budget. A chord iteration evaluates h and g only; a metric one evaluates the
  // Jacobians, factors them, orthonormalizes a basis and, once Gauss-Newton slows, differences
  // the curvature (n more Jacobian evaluations). On the quadruped jump's first, long steps the
  // chord contracts by 0.2-0.5 per iteration (-DCMC_SPARSE_TRACE prints its steps), so a slow
  // chord that settles is still far cheaper than the fallback: with the earlier budget (a 4x
  // contraction, 40 iterations) the jump's retractions took 7.1 s, with this one 3.7 s
  // (`quadruped_jump --solver cmc --threads 2`, retract_time_s, at commits 61dbb23 and
  // 5d80ed7). It gives up when a step shrinks by less than kChordContraction or when, at the
  // rate of its last step, it would not settle within kMaxChordIterations.
  static constexpr int kMaxChordIterations = 100;
  static constexpr double kChordContraction = 0.7;

  // Retract's orthographic retraction: from w = y, the steps of Solve with everything but h and
  // g frozen at the start F (its split, basis and tangent rows), so an iteration costs one
  // evaluation without Jacobians and solves with F's factors. True when it settled: w feasible
  // and the frozen step QP at w moved it by at most step_tolerance (1 + |w| + |z - w|), i.e. w
  // solves h(w) = 0, g(w) >= 0, z - w = J_h(y)^T nu + J_g(y)^T lambda, lambda >= 0
  // complementary to g(w). False (nothing written) when it did not: a failed evaluation or QP,
  // a step that contracts by less than kChordContraction, or the iteration cap.
  bool Orthographic(const Problem& problem, const ComponentFrame& F, const Eigen::VectorXd& z,
                    Eigen::VectorXd* y_out, Workspace* ws, RetractionResult* result,
                    const Eigen::LLT<Eigen::MatrixXd>* tangent_metric,
                    bool use_graph) const {
    const Tolerances& tol = options_.tolerances;
    const int ng = static_cast<int>(F.eval.g.size());
    const Eigen::MatrixXd& B = F.basis;
    if (B.cols() == 0) return false;
    const bool graph = use_graph && F.eval.h.size() > 0 && F.reduction.ok() &&
                       static_cast<Eigen::Index>(F.reduction.nonbasic().size()) == B.cols();
    if (graph) {
      const std::vector<int>& nb = F.reduction.nonbasic();
      ws->basis_n.resize(B.cols(), B.cols());
      for (std::size_t t = 0; t < nb.size(); ++t)
        ws->basis_n.row(static_cast<Eigen::Index>(t)) = B.row(nb[t]);
      ws->lu_n.compute(ws->basis_n);
    }
    ws->trial = F.y;  // w
    const ComponentEvaluation* at = &F.eval;
    ws->working.setConstant(ng, false);
    ws->qp_rows = &F.tangent_rows;
    ws->qp_w0 = &ws->w0;
    // The tangent metric W = U^T U: the QP runs in s = U u, rows T U^-1, target U w0.
    const bool metric = tangent_metric != nullptr && ng > 0 &&
                        tangent_metric->rows() == B.cols();
    if (metric) {
      ws->rows_s = F.tangent_rows;
      tangent_metric->matrixU().solveInPlace<Eigen::OnTheRight>(ws->rows_s);
      ws->qp_rows = &ws->rows_s;
      ws->qp_w0 = &ws->w0_s;
    }
    double previous = std::numeric_limits<double>::infinity();
    for (int it = 0; it < kMaxChordIterations; ++it) {
      ++ws->iterations_total;
      const double viol = internal::Violation(at->h, at->g);
      LinearizedProjection(F, at->h, at->g, ws->trial, z, ws, graph);
      if (metric) ws->w0_s.noalias() = tangent_metric->matrixU() * ws->w0;
      bool any_dropped = false;
      if (SolveStepQp(tol, /*keep_all=*/true, &F, ws, &any_dropped) != QpStatus::kSolved)
        return false;
      if (metric) tangent_metric->matrixU().solveInPlace(ws->u);
      ws->d = ws->d_p;
      ws->d.noalias() += B * ws->u;
      const double dnorm = ws->d.norm();
#ifdef CMC_SPARSE_TRACE
      std::fprintf(stderr, "chord %d viol %.3g |d| %.3g\n", it, viol, dnorm);
#endif
      if (!std::isfinite(dnorm)) return false;
      // Settled: |d| at most this.
      const double target = options_.step_tolerance * (1.0 + ws->trial.norm() + ws->r.norm());
      if (viol <= tol.feasibility && dnorm <= target) {
        *y_out = ws->trial;
        result->status = RetractionStatus::kSuccess;
        result->iterations = it + 1;
        result->violation = viol;
        return true;
      }
      // Step 0 is the step itself, later ones its corrections: their ratio is the rate.
      if (it >= 2) {
        const double rate = dnorm / previous;
        if (!(rate <= kChordContraction)) return false;
        if (rate > 0.0 && std::log(target / dnorm) / std::log(rate) > kMaxChordIterations - it)
          return false;
      }
      if (it >= 1) previous = dnorm;
      ws->trial += ws->d;
      if (EvaluateScaled(problem, F.component, ws->trial, F.inv_scale, &ws->unscaled,
                         &ws->probe, false) != EvalStatus::kOk)
        return false;
      at = &ws->probe;
    }
    return false;
  }

  // The component at a point of this solve, in its scaled coordinates (ws->frames' scaling).
  static EvalStatus Evaluate(const Problem& problem, int c, const Eigen::VectorXd& y,
                             ComponentEvaluation* eval, bool jacobians, Workspace* ws) {
    return EvaluateScaled(problem, c, y, ws->frames[0].inv_scale, &ws->unscaled, eval,
                          jacobians);
  }

  static constexpr int kMaxSlowSqp = 3;
  static constexpr double kSlowSqp = 0.9;
  static constexpr double kLeaveRestoration = 0.25;
  static constexpr double kMaxRestorationStep = 100.0;
  static constexpr double kStationary = 1e-8;
  static constexpr double kStationaryAfterStall = 1e-5;
  static constexpr double kMinLm = 1e-10;
  static constexpr double kMaxLm = 1e20;
  static constexpr double kSlowGaussNewton = 0.05;
  static constexpr double kCurvatureRefresh = 1e-2;
  static constexpr double kMinModifiedEigenvalue = 1e-2;

  // CB = C B for the last multipliers (C = sum nu_i hess h_i + sum lambda_j hess g_j, taken at
  // curvature.at()), W = I - sym(B^T C B), eigenvalue-modified where indefinite, and its
  // Cholesky factor; false when even that fails (then Gauss-Newton for this iteration).
  static bool ReducedHessian(const ComponentFrame& F, Workspace* ws) {
    const int nt = static_cast<int>(F.basis.cols());
    if (!ws->curvature.Apply(ws->nu_prev, ws->lambda_prev, F.basis, &ws->CB)) return false;
    Eigen::MatrixXd M;
    internal::TransposeProduct(F.basis, ws->CB, &M);
    ws->W = -0.5 * (M + M.transpose());
    ws->W.diagonal().array() += 1.0;
    if (!ws->W.allFinite() || nt == 0) return false;
    ws->llt.compute(ws->W);
    if (ws->llt.info() == Eigen::Success) return true;
    // W is indefinite where z is farther from the set than the set's radius of curvature (past
    // a focal point, the distance is concave along the set). Gauss-Newton (W = I) then steps
    // far beyond where the linearization holds and the line search cuts it to a sliver every
    // iteration (a quadruped knot crawled 500 iterations at step fractions of 2e-4). Eigenvalue
    // modification instead: |lambda|, floored, keeps the curvature's length scale in every
    // direction (Nocedal and Wright, section 3.4).
    ws->eigen.compute(ws->W);
    if (ws->eigen.info() != Eigen::Success) return false;
    const Eigen::VectorXd lam =
        ws->eigen.eigenvalues().cwiseAbs().cwiseMax(kMinModifiedEigenvalue);
    ws->W.noalias() = ws->eigen.eigenvectors() * lam.asDiagonal() *
                      ws->eigen.eigenvectors().transpose();
    ws->llt.compute(ws->W);
    return ws->llt.info() == Eigen::Success;
  }

  RetractionResult Solve(const Problem& problem, int c, const Eigen::VectorXd& z,
                         const Eigen::VectorXd& start, const ComponentFrame* cached,
                         int max_iterations, Eigen::VectorXd* y_out, Workspace* ws,
                         bool keep_best = false, bool until_feasible = false) const {
    const Tolerances& tol = options_.tolerances;
    RetractionResult result;
    result.violation = std::numeric_limits<double>::infinity();
    if (c < 0 || c >= problem.num_components() || !z.allFinite() || !start.allFinite() ||
        z.size() != problem.component(c).ambient_size) {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }
    // Every point of this solve is in the scaled coordinates of the frame it starts from.
    const Eigen::VectorXd& inv_scale = cached != nullptr ? cached->inv_scale : ws->project_inv_scale;
    if (inv_scale.size() != 0 && inv_scale.size() != z.size()) {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }
    for (ComponentFrame& f : ws->frames)
      if (&f.inv_scale != &inv_scale) f.inv_scale = inv_scale;
    // F: the current iterate's frame (first the caller's, then the workspace's); `next`: the
    // workspace frame the trial point is evaluated into.
    const ComponentFrame* F = cached;
    int next = 0;
    const auto linearize_into = [&](int slot, const Eigen::VectorXd& w) {
      ComponentFrame& f = ws->frames[slot];
      LinearizeEqualities(problem, c, w, tol, &f, inner_frame_options());
      return f.status != FrameStatus::kEvaluationFailed;
    };
    if (F == nullptr) {
      if (!linearize_into(next, start)) {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
      F = &ws->frames[next];
      next ^= 1;
    }
    const int nh = static_cast<int>(F->eval.h.size());
    const int ng = static_cast<int>(F->eval.g.size());
    double rho = 1.0;
    ws->working.setConstant(ng, false);
    ws->lambda.setZero(ng);
    bool restoring = false;
    double theta_entry = 0.0;
    double lm = kMinLm;
    int slow = 0;
    bool have_multipliers = false, use_curvature = false;
    double previous_dnorm = std::numeric_limits<double>::infinity();
    ws->curvature.Invalidate();

    const auto accept_frame = [&](int slot) {
      F = &ws->frames[slot];
      next = slot ^ 1;
    };
    const auto restore = [&]() {
      if (!restoring) {
        restoring = true;
        theta_entry = internal::Theta(F->eval.h, F->eval.g);
      }
      slow = 0;
      switch (RestorationIteration(problem, c, &lm, F, next, ws)) {
        case Restoration::kMoved:
          accept_frame(next);
          ws->working.setConstant(ng, false);
          return true;
        case Restoration::kStationary: result.status = RetractionStatus::kInfeasible; break;
        case Restoration::kStuck: result.status = RetractionStatus::kNotConverged; break;
        case Restoration::kEvaluationFailed:
          result.status = RetractionStatus::kEvaluationFailed;
          break;
      }
      return false;
    };
    const auto inexact = [&]() {
      *y_out = F->y;
      result.status = RetractionStatus::kInexact;
      return result;
    };
    // Project only (keep_best): the feasible iterate nearest to z so far. A solve that ends
    // at an infeasible iterate without the stationarity test (the cap, a failed restoration)
    // after passing through the feasible set returns it as kInexact: near a curved set the
    // iteration can alternate between feasible points and slightly infeasible ones (steps
    // that slide along the set, then restorations), and failing there would throw a usable
    // point away. Not for Retract: its start is feasible, and a failed retraction must stay a
    // failure (the driver then shortens the step) rather than leave the component in place.
    double best_distance = std::numeric_limits<double>::infinity();
    double best_violation = 0.0;
    const auto best_or = [&](RetractionResult failed) {
      if (!std::isfinite(best_distance) || failed.status == RetractionStatus::kEvaluationFailed)
        return failed;
      *y_out = ws->best;
      failed.status = RetractionStatus::kInexact;
      failed.violation = best_violation;
      return failed;
    };

    for (int it = 0; it < max_iterations; ++it) {
      result.iterations = it + 1;
      ++ws->iterations_total;
      const double viol = internal::Violation(F->eval.h, F->eval.g);
      result.violation = viol;
      const bool feasible = viol <= tol.feasibility;
      if (feasible && keep_best) {
        const double distance = (z - F->y).squaredNorm();
        if (distance < best_distance) {
          best_distance = distance;
          best_violation = viol;
          ws->best = F->y;
        }
      }
      if (restoring &&
          (feasible || internal::Theta(F->eval.h, F->eval.g) <= kLeaveRestoration * theta_entry))
        restoring = false;
      if (restoring) {
        if (!restore()) return best_or(result);
        continue;
      }
      if (F->status == FrameStatus::kEqualityRankDeficient) {
        if (feasible) {
          result.status = RetractionStatus::kRankDeficient;
          return result;
        }
        if (!restore()) return best_or(result);
        continue;
      }
      if (feasible && until_feasible) return inexact();
      const Eigen::MatrixXd& B = F->basis;
      const int nt = static_cast<int>(B.cols());
      LinearizedProjection(*F, F->eval.h, F->eval.g, F->y, z, ws);
      bool solved = false, qp_failed = false;
      ws->lambda.setZero(ng);
      // Curvature (see the header): once Gauss-Newton contracts slowly, the reduced Hessian of
      // the projection's Lagrangian W = I - B^T C B replaces I, and the QP runs in s = L^T u.
      ws->qp_rows = &F->tangent_rows;
      ws->qp_w0 = &ws->w0;
      bool curved = false;
      if (use_curvature && have_multipliers && nt > 0) {
        if (!ws->curvature.valid() ||
            (F->y - ws->curvature.at()).norm() > kCurvatureRefresh * (1.0 + F->y.norm()))
          ws->curvature.Compute(problem, *F);  // all factors: the multipliers change
        if (ws->curvature.valid() && ReducedHessian(*F, ws)) {
          curved = true;
          ws->rows_s = F->tangent_rows;
          if (ng > 0) ws->llt.matrixU().solveInPlace<Eigen::OnTheRight>(ws->rows_s);
          ws->w0_s = ws->llt.matrixL().solve(ws->w0);
          ws->qp_rows = &ws->rows_s;
          ws->qp_w0 = &ws->w0_s;
        }
      }
      // u in tangent coordinates (SolveStepQp leaves it in the QP's).
      const auto tangent_u = [&]() {
        if (curved) ws->u = ws->llt.matrixU().solve(ws->u);
      };
      if (nt == 0) {
        solved = true;
        for (int i = 0; i < ng; ++i)
          if (ws->b_all[i] > tol.feasibility) solved = false;
        qp_failed = !solved;
        ws->u.resize(0);
      } else {
        bool any_dropped = false;
        QpStatus qs = SolveStepQp(tol, false, F, ws, &any_dropped);
        if (any_dropped && (qs == QpStatus::kSolved || qs == QpStatus::kMaxIterations)) {
          // Where the set does not go on along a dropped (degenerate) row, the step without it
          // leaves the set through it: keep every row when the true constraint says so.
          const Eigen::VectorXd u_qp = ws->u;
          tangent_u();
          ws->trial = F->y + ws->d_p;
          ws->trial.noalias() += B * ws->u;
          ws->u = u_qp;
          ComponentFrame& probe = ws->frames[next];
          bool leaves = Evaluate(problem, c, ws->trial, &probe.eval, false, ws) !=
                        EvalStatus::kOk;
          for (int i = 0; i < ng && !leaves; ++i)
            leaves = ws->dropped[static_cast<std::size_t>(i)] &&
                     probe.eval.g[i] < std::min(F->eval.g[i], 0.0);
          if (leaves) {
            ws->working.setConstant(ng, false);
            qs = SolveStepQp(tol, true, F, ws, &any_dropped);
          }
        }
        if (qs == QpStatus::kSolved || qs == QpStatus::kMaxIterations) {
          solved = qs == QpStatus::kSolved;
          tangent_u();
        } else {
          qp_failed = true;
        }
      }
      if (!qp_failed) {
        ws->d = ws->d_p;
        if (nt > 0) ws->d.noalias() += B * ws->u;
        if (!ws->d.allFinite()) qp_failed = true;
      }
      if (qp_failed) {
        ws->working.setConstant(ng, false);
        ws->lambda.setZero(ng);
        if (feasible) return inexact();
        if (!restore()) return best_or(result);
        continue;
      }
      const double dnorm = ws->d.norm();
#ifdef CMC_SPARSE_TRACE
      std::fprintf(stderr, "it %d viol %.3g |d| %.3g |d_p| %.3g solved %d rows %d curved %d\n",
                   it, viol, dnorm, ws->d_p.norm(), int(solved), int(ws->rows.size()),
                   int(curved));
#endif
      if (feasible && solved &&
          dnorm <= options_.step_tolerance * (1.0 + F->y.norm() + ws->r.norm())) {
        *y_out = F->y;
        result.status = RetractionStatus::kSuccess;
        return result;
      }
      // Multipliers of the step (d - r = J_h^T nu + J_g^T lambda): the penalty needs them.
      {
        double mult = 0.0;
        for (int i = 0; i < ng; ++i) mult = std::max(mult, std::abs(ws->lambda[i]));
        if (nh > 0) {
          ws->q = ws->d - ws->r;
          // H d = d - C d, with C d ~ C B u (the normal part's curvature is second order and
          // left out, as in the QP).
          if (curved) ws->q.noalias() -= ws->CB * ws->u;
          if (ng > 0) ws->q.noalias() -= F->eval.J_g_x.transpose() * ws->lambda;
          ws->q.noalias() -= B * (B.transpose() * ws->q);
          F->reduction.SolveTransposeBasic(ws->q, &ws->nu);
          for (int i = 0; i < nh; ++i) mult = std::max(mult, std::abs(ws->nu[i]));
        }
        if (std::isfinite(mult)) {
          const double needed = 2.0 * mult + 1e-8;
          rho = rho > 10.0 * needed ? needed : std::max(rho, needed);
          have_multipliers = true;
          ws->nu_prev = nh > 0 ? ws->nu : Eigen::VectorXd();
          ws->lambda_prev = ws->lambda;
        }
      }
      // Gauss-Newton's rate shows in the ratio of consecutive steps; once it is slow, every
      // later iteration of this solve uses the curvature.
      if (options_.curvature && it >= 1 && dnorm > kSlowGaussNewton * previous_dnorm)
        use_curvature = true;
      previous_dnorm = dnorm;
      const double l1_0 = internal::L1(F->eval.h, F->eval.g);
      const double slope = -ws->r.dot(ws->d) - rho * l1_0;
      const double armijo = 1e-4 * std::min(slope, 0.0);
      ComponentFrame& T = ws->frames[next];
      bool have_jacobians = false;
      // Between two points feasible to the tolerance the penalty term is round-off (rho times
      // |h|_1 at the level of eps), which near convergence dwarfs the distance decrease of a
      // tangential step (0.5 |d|^2): there only the distance part decides.
      double distance_change = 0.0;
      const auto merit_change = [&](const Eigen::VectorXd& wt, bool jacobians) {
        have_jacobians = jacobians;
        distance_change = std::numeric_limits<double>::infinity();
        if (Evaluate(problem, c, wt, &T.eval, jacobians, ws) != EvalStatus::kOk) {
          have_jacobians = false;
          return std::numeric_limits<double>::infinity();
        }
        const Eigen::VectorXd dt = wt - F->y;
        distance_change = dt.dot(0.5 * dt - ws->r);
        return distance_change + rho * (internal::L1(T.eval.h, T.eval.g) - l1_0);
      };
      const auto both_feasible = [&]() {
        return feasible && internal::Violation(T.eval.h, T.eval.g) <= tol.feasibility &&
               distance_change <= 0.0;
      };
      ws->trial = F->y + ws->d;
      double dphi = merit_change(ws->trial, true);
      bool accepted = dphi <= armijo || both_feasible();
      if (!accepted && std::isfinite(dphi) && SecondOrderCorrection(tol, *F, T, ws)) {
        const Eigen::VectorXd corrected = ws->trial + ws->step;
        if (merit_change(corrected, true) <= armijo) {
          ws->trial = corrected;
          accepted = true;
        }
      }
      double alpha = 1.0;
      for (int k = 0; !accepted && k < options_.max_backtracks; ++k) {
        alpha *= 0.5;
        ws->trial = F->y + alpha * ws->d;
        dphi = merit_change(ws->trial, false);
        accepted = dphi <= alpha * armijo || both_feasible();
      }
      if (!accepted) {
#ifdef CMC_SPARSE_TRACE
        std::fprintf(stderr, "  line search failed: dphi %.3g armijo %.3g\n", dphi, armijo);
#endif
        if (feasible) return inexact();
        if (!restore()) return best_or(result);
        continue;
      }
#ifdef CMC_SPARSE_TRACE
      std::fprintf(stderr, "  accepted alpha %.3g rho %.3g dphi %.3g armijo %.3g |z - w| %.6g\n",
                   alpha, rho, dphi, armijo, ws->r.norm());
#endif
      if (!feasible) {
        const double l1_t = internal::L1(T.eval.h, T.eval.g);
        slow = l1_t > kSlowSqp * l1_0 ? slow + 1 : 0;
        if (slow >= kMaxSlowSqp) {
          restoring = true;
          theta_entry = internal::Theta(T.eval.h, T.eval.g);
          slow = 0;
        }
      }
      // Move: the trial frame becomes the iterate (Jacobians, split, B, T at the new point).
      T.component = c;
      T.y = ws->trial;
      if (!have_jacobians &&
          Evaluate(problem, c, T.y, &T.eval, true, ws) != EvalStatus::kOk) {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
      if (internal::ReduceEqualities(tol, &T, inner_frame_options()) == FrameStatus::kEvaluationFailed) {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
      accept_frame(next);
    }
    result.violation = internal::Violation(F->eval.h, F->eval.g);
    if (result.violation <= tol.feasibility) return inexact();
    result.status = RetractionStatus::kNotConverged;
    return best_or(result);
  }

  // The step QP in tangent coordinates: u = argmin |u - w0|^2 s.t. G u >= b_all - J_g d_p
  // rows, grown from the rows the unconstrained answer violates. Degenerate rows (tiny tangent
  // row, already met by the normal step) are left out as on the dense path, and put back when
  // the step would leave the set through them. Writes ws->u and ws->lambda.
  QpStatus SolveStepQp(const Tolerances& tol, bool keep_all, const ComponentFrame* F,
                       Workspace* ws, bool* any_dropped) const {
    const int ng = static_cast<int>(F->eval.g.size());
    const int nt = static_cast<int>(F->basis.cols());
    const Eigen::VectorXd& w0 = *ws->qp_w0;
    ws->u = w0;
    *any_dropped = false;
    if (ng == 0) return QpStatus::kSolved;
    const Eigen::MatrixXd& Tr = *ws->qp_rows;
    std::vector<char>& dropped = ws->dropped;
    dropped.assign(static_cast<std::size_t>(ng), 0);
    if (!keep_all) {
      for (int i = 0; i < ng; ++i) {
        dropped[static_cast<std::size_t>(i)] =
            ws->b_all[i] <= tol.feasibility &&
            F->tangent_rows.row(i).norm() < tol.degenerate * F->gradient_norms[i];
        if (dropped[static_cast<std::size_t>(i)]) *any_dropped = true;
      }
    }
    const auto violated = [&](int i, const Eigen::VectorXd& u) {
      const double lhs = Tr.row(i).dot(u);
      const double scale = Tr.row(i).norm() * u.norm() + std::abs(ws->b_all[i]);
      return lhs - ws->b_all[i] < -1e-12 * scale;
    };
    std::vector<char> in(static_cast<std::size_t>(ng), 0);
    ws->rows.clear();
    for (int i = 0; i < ng; ++i) {
      if (ws->working[i] || violated(i, ws->u)) {
        in[static_cast<std::size_t>(i)] = 1;
        ws->rows.push_back(i);
      }
    }
    QpStatus status = QpStatus::kSolved;
    for (int pass = 0; pass <= ng && !ws->rows.empty(); ++pass) {
      const int k = static_cast<int>(ws->rows.size());
      ws->G.resize(k, nt);
      ws->b.resize(k);
      ws->ldp_active.resize(k);
      for (int j = 0; j < k; ++j) {
        const int i = ws->rows[static_cast<std::size_t>(j)];
        if (dropped[static_cast<std::size_t>(i)]) {
          ws->G.row(j).setZero();
          ws->b[j] = std::min(ws->b_all[i], 0.0);
        } else {
          ws->G.row(j) = Tr.row(i);
          ws->b[j] = ws->b_all[i] - Tr.row(i).dot(w0);
        }
        ws->ldp_active[j] = ws->working[i];
      }
      Eigen::VectorXd shift, lam;
      const QpInfo info = SolveLeastDistance(ws->G, ws->b, &shift, &ws->ldp_active, &lam);
      status = info.status;
      if (status != QpStatus::kSolved && status != QpStatus::kMaxIterations) return status;
      ws->u = w0 + shift;
      ws->lambda.setZero(ng);
      for (int j = 0; j < k; ++j) {
        const int i = ws->rows[static_cast<std::size_t>(j)];
        ws->working[i] = ws->ldp_active[j];
        ws->lambda[i] = lam[j];
      }
      bool grown = false;
      for (int i = 0; i < ng; ++i) {
        if (in[static_cast<std::size_t>(i)] || dropped[static_cast<std::size_t>(i)]) continue;
        if (violated(i, ws->u)) {
          in[static_cast<std::size_t>(i)] = 1;
          ws->rows.push_back(i);
          grown = true;
        }
      }
      if (!grown) break;
    }
    if (status == QpStatus::kSolved) RefineOnActiveRows(tol, F, ws);
    return status;
  }

  // Near convergence u is tiny while w0 = B^T (z - w) is not (z - w leans on the active rows), so
  // the LDP's u = w0 + shift cancels, and its certificate (relative 1e-10) would leave |d|
  // above the step tolerance for ever. On the active rows the answer has a closed form that
  // keeps its digits: u = (I - Q Q^T) w0 + Q R^-T b_A, with Q R = G_A^T. Taken when its
  // multipliers are >= 0 and it meets every row the QP saw.
  void RefineOnActiveRows(const Tolerances& tol, const ComponentFrame* F, Workspace* ws) const {
    const int nt = static_cast<int>(F->basis.cols());
    const Eigen::MatrixXd& Tr = *ws->qp_rows;
    const Eigen::VectorXd& w0 = *ws->qp_w0;
    ws->kept.clear();
    for (int i : ws->rows)
      if (ws->working[i] && !ws->dropped[static_cast<std::size_t>(i)]) ws->kept.push_back(i);
    const int ka = static_cast<int>(ws->kept.size());
    if (ka == 0 || ka > nt) return;
    Eigen::MatrixXd Gt(nt, ka);
    Eigen::VectorXd bA(ka);
    for (int j = 0; j < ka; ++j) {
      const int i = ws->kept[static_cast<std::size_t>(j)];
      Gt.col(j) = Tr.row(i).transpose();
      bA[j] = ws->b_all[i];
    }
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Gt);
    for (int j = 0; j < ka; ++j)
      if (!(std::abs(qr.matrixQR()(j, j)) > 1e3 * tol.rank * Gt.col(j).norm())) return;
    const auto R = qr.matrixQR().topLeftCorner(ka, ka).triangularView<Eigen::Upper>();
    Eigen::VectorXd qw = qr.householderQ().transpose() * w0;  // Q_full^T w0
    const Eigen::VectorXd y = R.transpose().solve(bA);           // R^-T b_A
    const Eigen::VectorXd lam = R.solve(Eigen::VectorXd(y - qw.head(ka)));
    qw.head(ka) = y;                                             // [R^-T b_A; Q2^T w0]
    const Eigen::VectorXd u = qr.householderQ() * qw;
    const double scale = 1.0 + w0.norm();
    if (!u.allFinite() || lam.minCoeff() < -1e-12 * scale) return;
    for (int i : ws->rows) {
      if (ws->dropped[static_cast<std::size_t>(i)]) continue;
      const double lhs = Tr.row(i).dot(u);
      if (lhs - ws->b_all[i] < -1e-12 * (Tr.row(i).norm() * u.norm() +
                                          std::abs(ws->b_all[i]) + 1e-300))
        return;
    }
    ws->u = u;
    ws->lambda.setZero();
    for (int j = 0; j < ka; ++j) ws->lambda[ws->kept[static_cast<std::size_t>(j)]] = std::max(lam[j], 0.0);
  }

  // Min-norm step from the trial point T back onto h = 0 and the inequalities the step kept on
  // their boundary (or violates), linearized at F: ws->step. False when those rows are
  // dependent in tangent coordinates or there is nothing to correct.
  bool SecondOrderCorrection(const Tolerances& tol, const ComponentFrame& F,
                             const ComponentFrame& T, Workspace* ws) const {
    const int ng = static_cast<int>(F.eval.g.size());
    const Eigen::MatrixXd& B = F.basis;
    const int nt = static_cast<int>(B.cols());
    NormalStep(F, T.eval.h, &ws->step, ws);
    ws->kept.clear();
    for (int i = 0; i < ng; ++i)
      if (ws->working[i] || T.eval.g[i] < 0.0) ws->kept.push_back(i);
    const int nk = static_cast<int>(ws->kept.size());
    if (nk == 0) return true;
    if (nk > nt) return false;
    Eigen::MatrixXd Gt(nt, nk);
    Eigen::VectorXd rhs(nk);
    for (int j = 0; j < nk; ++j) {
      const int i = ws->kept[static_cast<std::size_t>(j)];
      Gt.col(j) = F.tangent_rows.row(i).transpose();
      rhs[j] = -T.eval.g[i] - F.eval.J_g_x.row(i).dot(ws->step);
    }
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Gt);
    for (int j = 0; j < nk; ++j) {
      if (!(std::abs(qr.matrixQR()(j, j)) >
            tol.rank * F.gradient_norms[ws->kept[static_cast<std::size_t>(j)]]))
        return false;
    }
    // u = Q [R^-T rhs; 0]: the min-norm solution of Gt^T u = rhs.
    Eigen::VectorXd u = Eigen::VectorXd::Zero(nt);
    u.head(nk) = qr.matrixQR().topLeftCorner(nk, nk).triangularView<Eigen::Upper>().transpose().solve(rhs);
    u = qr.householderQ() * u;
    ws->step.noalias() += B * u;
    return ws->step.allFinite();
  }

  // One sparse Levenberg-Marquardt step on theta = 0.5 |c_V|^2 (equalities and violated
  // inequalities) from F into the workspace frame `slot`.
  Restoration RestorationIteration(const Problem& problem, int c, double* lm,
                                   const ComponentFrame* F, int slot, Workspace* ws) const {
    const Tolerances& tol = options_.tolerances;
    const int nh = static_cast<int>(F->eval.h.size());
    const int ng = static_cast<int>(F->eval.g.size());
    const int N = static_cast<int>(F->y.size());
    // J_V, c_V by rows (row-major: a row selection of J_h and J_g).
    int k = nh;
    for (int i = 0; i < ng; ++i) k += F->eval.g[i] < 0.0 ? 1 : 0;
    ws->c_V.resize(k);
    {
      std::vector<Eigen::Triplet<double>> entries;
      entries.reserve(static_cast<std::size_t>(F->eval.J_h_x.nonZeros() + F->eval.J_g_x.nonZeros()));
      for (int i = 0; i < nh; ++i) {
        ws->c_V[i] = F->eval.h[i];
        for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(F->eval.J_h_x, i); it; ++it)
          entries.emplace_back(i, static_cast<int>(it.col()), it.value());
      }
      for (int i = 0, j = nh; i < ng; ++i) {
        if (!(F->eval.g[i] < 0.0)) continue;
        ws->c_V[j] = F->eval.g[i];
        for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(F->eval.J_g_x, i); it; ++it)
          entries.emplace_back(j, static_cast<int>(it.col()), it.value());
        ++j;
      }
      ws->J_V.resize(k, N);
      ws->J_V.setFromTriplets(entries.begin(), entries.end());
    }
    const double theta0 = 0.5 * ws->c_V.squaredNorm();
    const double scale = 1.0 + F->y.norm();
    const auto stationary = [&](double kappa) {
      const Eigen::VectorXd grad = ws->J_V.transpose() * ws->c_V;
      return grad.norm() * scale <= kappa * ws->c_V.squaredNorm();
    };
    if (k == 0 || stationary(kStationary)) return Restoration::kStationary;
    Eigen::SparseMatrix<double> A = ws->J_V * ws->J_V.transpose();
    double largest = 0.0;
    for (int i = 0; i < k; ++i) largest = std::max(largest, A.coeff(i, i));
    if (!(largest > 0.0)) return Restoration::kStationary;
    Eigen::SparseMatrix<double> I(k, k);
    I.setIdentity();
    ComponentFrame& T = ws->frames[slot];
    bool analyzed = false;
    for (int attempt = 0; attempt <= options_.max_backtracks; ++attempt) {
      const Eigen::SparseMatrix<double> Alm = A + (*lm * largest) * I;
      if (!analyzed) {
        ws->ldlt.analyzePattern(Alm);
        analyzed = true;
      }
      ws->ldlt.factorize(Alm);
      if (ws->ldlt.info() == Eigen::Success) {
        const Eigen::VectorXd t = ws->ldlt.solve(ws->c_V);
        ws->step = -(ws->J_V.transpose() * t);
        const double length = ws->step.norm();
        if (length > kMaxRestorationStep * scale) ws->step *= kMaxRestorationStep * scale / length;
        const double predicted =
            theta0 - 0.5 * (ws->c_V + ws->J_V * ws->step).squaredNorm();
        ws->trial = F->y + ws->step;
        if (predicted > 0.0 && ws->step.allFinite() &&
            Evaluate(problem, c, ws->trial, &T.eval, false, ws) == EvalStatus::kOk) {
          const double theta = internal::Theta(T.eval.h, T.eval.g);
          if (theta < theta0 && theta0 - theta >= 1e-4 * predicted) {
            *lm = std::max(*lm * 0.1, kMinLm);
            const Eigen::VectorXd w = ws->trial;
            LinearizeEqualities(problem, c, w, tol, &T, inner_frame_options());
            return T.status == FrameStatus::kEvaluationFailed ? Restoration::kEvaluationFailed
                                                               : Restoration::kMoved;
          }
        }
      }
      *lm = std::min(*lm * 10.0, kMaxLm);
    }
    return stationary(kStationaryAfterStall) ? Restoration::kStationary : Restoration::kStuck;
  }

  // The iterates' frames: one Cholesky-QR pass (see FrameOptions).
  FrameOptions inner_frame_options() const {
    FrameOptions f = options_.frame;
    f.orthonormalization_passes = 1;
    f.check_product = false;
    return f;
  }

  Options options_;
};

}  // namespace cmc::sparse
