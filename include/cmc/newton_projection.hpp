// cmc/newton_projection.hpp: the default retraction policy, the metric projection of eq. 12
//   R_x(v) = argmin_y |y - (x + v)|^2  s.t.  h(y) = 0, g(y) >= 0,
// solved as a small SQP with the exact Hessian of its Lagrangian (quadratic convergence).
//
//   cmc::NewtonProjection retraction;                  // default options
//   std::string why;
//   if (!retraction.IsValid(&why)) { /* bad Options; why says which */ }
//   cmc::Vector<3> y;
//   cmc::RetractionResult r = half_sphere.Retract(retraction, frame, v, &y);   // y = R_x(v)
//   r = half_sphere.Project(retraction, x0, &y);       // y = nearest feasible point to x0
//
// Each iteration at y_k solves the linearized projection
//   min |y_k + d - z|^2  s.t.  h + J_h d = 0,  g + J_g d >= 0
// (with the curvature term  - sum nu_i hess h_i - sum lambda_j hess g_j  added to |d|^2 once
// multipliers are known) exactly: the equalities are eliminated with the QR of J_h^T (min-norm
// part plus null-space part), which leaves a strictly convex QP in the inequalities
// (cmc/qp.hpp). Every inequality is linearized, so a step that crosses a boundary lands on it
// and a step that leaves a boundary leaves it. Globalization: the exact-penalty merit
//   phi(y) = 0.5 |y - z|^2 + rho (|h|_1 + |min(g, 0)|_1),  rho > |multipliers|_inf,
// compared by its change, d.(d/2 - (z - y)) + rho dL1, not by its values: from a far start
// 0.5 |y - z|^2 is ~|z|^2 and its round-off would swamp the decrease the step makes. A
// second-order correction (one min-norm Newton step back onto the constraints that the step
// kept active) comes before backtracking, so curvature does not shrink good steps (Maratos).
//
// Restoration: when the linearized constraints are inconsistent (or J_h loses rank, or the step
// QP or its line search fails at an infeasible point), a regularized Gauss-Newton step on the
// equalities and the violated inequalities decreases theta = 0.5 (|h|^2 + |min(g, 0)|^2). Where
// it cannot, theta is either stationary (J_V^T c_V ~ 0) or not. A stationary theta above the
// tolerance is a local minimum of the violation or a saddle: a symmetric start such as the
// half-sphere from (0, 0, -2), where the axis is a minimum along the axis only. The iteration
// then steps off along the null space of J_V (the `descent` hint first), at most
// Options::max_perturbations times per solve; when it still ends at a stationary violation the
// set looks empty (kInfeasible). A stall where theta is not stationary is kNotConverged.
//
// Statuses (cmc/retraction.hpp): kSuccess only when y is feasible to Tolerances::feasibility
// AND the step QP, solved and certified at y, moved y by at most step_tolerance * (1 + |y| +
// |z - y|) (y is then a KKT point of the projection up to round-off); kInexact when y is
// feasible but the iteration stopped before that test passed (cap, failed line search, a QP
// that could not be solved). On every other status *y is left untouched.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#ifdef CMC_PW_TRACE
#include <cstdio>
#endif

#include <Eigen/Core>

#include "cmc/internal/constraint_qr.hpp"
#include "cmc/internal/small_dense.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

namespace internal {

// d = -J^T (J J^T + mu I)^-1 c with J^T = Jt and mu = max(lm max_i |J_i|^2, min_shift): the
// Gauss-Newton step of least norm on 0.5 |c + J d|^2, regularized (the least-squares one where
// rows are dependent). False, with *d untouched, when J has no rows, when every |J_i|^2 is zero
// (or underflows, or is NaN) or when J J^T + mu I is not numerically positive definite.
template <class Stack, class Coeffs, class Point>
bool RegularizedMinNormStep(const Stack& Jt, const Coeffs& c, double lm, double min_shift,
                            Point* d) {
  constexpr int MaxK = Stack::MaxColsAtCompileTime;
  const int n = static_cast<int>(Jt.rows());
  const int k = static_cast<int>(Jt.cols());
  BoundedMatrix<MaxK, MaxK> A(k, k);
  double largest = 0.0;
  for (int j = 0; j < k; ++j) {
    for (int i = 0; i < k; ++i) {
      double sum = 0.0;
      for (int r = 0; r < n; ++r) sum += Jt(r, i) * Jt(r, j);
      A(i, j) = sum;
    }
    largest = std::max(largest, A(j, j));
  }
  if (!(largest > 0.0)) return false;
  const double mu = std::max(lm * largest, min_shift);
  for (int i = 0; i < k; ++i) A(i, i) += mu;
  Cholesky<Dynamic, MaxK> chol;
  if (!chol.Compute(A)) return false;
  *d = internal::Mul(Jt, chol.Solve(c));
  for (int i = 0; i < n; ++i) (*d)[i] = -(*d)[i];
  return true;
}

// The rows restoration drives to zero at one point: every equality and the violated
// inequalities, c_V = [h; g_i < 0] with their gradients J_V. theta = 0.5 |c_V|^2 is the smooth
// violation measure whose stationary points above the tolerance mean "the set looks empty"
// (or a symmetric start). Shared by both retraction policies.
template <class M>
struct ViolatedRows {
  static constexpr int MaxK = SizeAdd(M::kNumEqualities, M::kNumInequalities);
  using Point = typename M::Point;
  // J_V^T, the rows' gradients as columns: the constraint QR's stack, so no type of its own.
  typename ConstraintQrFor<M>::Stack Jt;
  BoundedVector<MaxK> c;

  ViolatedRows(const typename M::EqualityValues& h, const typename M::InequalityValues& g,
               const typename M::EqualityJacobian& J_h, const typename M::InequalityJacobian& J_g) {
    const int nh = static_cast<int>(h.size());
    const int ng = static_cast<int>(g.size());
    IndexList<M::kNumInequalities> violated(ng);
    int nv = 0;
    for (int i = 0; i < ng; ++i)
      if (g[i] < 0.0) violated[nv++] = i;
    Jt = StackGradients<M>(J_h, J_g, internal::Head(violated, nv));
    c.resize(nh + nv);
    for (int i = 0; i < nh; ++i) c[i] = h[i];
    for (int j = 0; j < nv; ++j) c[nh + j] = g[violated[j]];
  }
  int rows() const { return static_cast<int>(c.size()); }
  double theta() const { return 0.5 * internal::SquaredNorm(c); }

  /// theta's Gauss-Newton model after a step d: 0.5 |c_V + J_V d|^2.
  double ModelTheta(const Point& d) const {
    double sum = 0.0;
    for (int i = 0; i < rows(); ++i) {
      const double r = c[i] + internal::ColDot(Jt, i, d);
      sum += r * r;
    }
    return 0.5 * sum;
  }

  /// theta is stationary when a first-order move of length 1 + |y| downhill would remove less
  /// than `kappa` of it: |J_V^T c_V| (1 + |y|) <= kappa |c_V|^2. Scale-free in the functors and
  /// true at a local minimum of the violation and at a saddle (the axis of a symmetric start).
  bool Stationary(double y_norm, double kappa) const {
    const Point grad = internal::Mul(Jt, c);
    return internal::Norm(grad) * (1.0 + y_norm) <= kappa * internal::SquaredNorm(c);
  }

  /// The Levenberg-Marquardt step -J^T (J J^T + lm max_i |J_i|^2 I)^-1 c (lm = 1e-10: the
  /// min-norm Gauss-Newton step, or the least-squares one where rows are dependent); zero
  /// when J is.
  Point LevenbergMarquardtStep(double lm) const {
    Point d = internal::Zeros<Point>(Jt.rows());
    RegularizedMinNormStep(Jt, c, lm, 0.0, &d);
    return d;
  }
};

template <class H, class G>
double ViolationTheta(const H& h, const G& g) {
  double v = 0.0;
  for (int i = 0; i < h.size(); ++i) v += h[i] * h[i];
  for (int i = 0; i < g.size(); ++i) v += g[i] < 0.0 ? g[i] * g[i] : 0.0;
  return 0.5 * v;
}

// The directions a stationary violation cannot see: an orthonormal basis of the row space of
// J_V (modified Gram-Schmidt; a row dependent up to 1e-8 of its norm adds nothing), and unit
// candidate directions orthogonal to it.
template <class M>
class ViolationNullSpace {
 public:
  using Point = typename M::Point;
  static constexpr int kCandidates = 4;

  explicit ViolationNullSpace(const ViolatedRows<M>& v)
      : n_(static_cast<int>(v.Jt.rows())), Q_(n_, v.rows()) {
    for (int i = 0; i < v.rows(); ++i) {
      Point q = internal::Zeros<Point>(n_);
      for (int r = 0; r < n_; ++r) q[r] = v.Jt(r, i);
      const double norm0 = internal::Norm(q);
      RemoveSpan(&q);
      const double norm = internal::Norm(q);
      if (norm > 1e-8 * norm0 && norm > 0.0) {
        for (int r = 0; r < n_; ++r) Q_(r, rank_) = q[r] / norm;
        ++rank_;
      }
    }
  }
  /// J_V has full column rank: no direction is invisible to it.
  bool empty() const { return rank_ >= n_; }

  /// Candidate `which` (0: `descent`, downhill for the cost, which picks among symmetric ways
  /// out; 1-3: fixed sign patterns) projected onto the null space and normalized; false when
  /// it has (almost) no part there.
  bool Direction(int which, const Point* descent, Point* p) const {
    if (which == 0) {
      if (descent == nullptr || descent->size() != n_ || !internal::AllFinite(*descent))
        return false;
      *p = *descent;
    } else {
      p->resize(n_);
      for (int i = 0; i < n_; ++i) {
        const bool plus = which == 1 || (which == 2 ? i % 2 == 0 : i % 3 != 1);
        (*p)[i] = plus ? 1.0 : -1.0;
      }
    }
    const double p0 = internal::Norm(*p);
    RemoveSpan(p);
    const double pn = internal::Norm(*p);
    if (!(pn > 1e-3 * p0)) return false;
    for (int r = 0; r < n_; ++r) (*p)[r] /= pn;
    return true;
  }

 private:
  // p -= Q Q^T p, one column at a time (modified Gram-Schmidt).
  void RemoveSpan(Point* p) const {
    for (int j = 0; j < rank_; ++j) {
      const double t = internal::ColDot(Q_, j, *p);
      for (int r = 0; r < n_; ++r) (*p)[r] -= t * Q_(r, j);
    }
  }

  int n_;
  typename ConstraintQrFor<M>::Stack Q_;  // orthonormal columns (the first rank_)
  int rank_ = 0;
};

}  // namespace internal

class NewtonProjection {
 public:
  struct Options {
    Tolerances tolerances;          // feasibility is the certificate; rank for the QR
    int max_iterations = 50;        // SQP iterations per retraction (>= 1)
    int max_project_iterations = 500;  // per Project (a feasible start may be far from M; >= 1)
    // Converged when the step is at most step_tolerance * (1 + |y| + |z - y|): the last term is
    // the round-off of a step computed from z - y (a far start). In (0, 1).
    double step_tolerance = 1e-13;
    int max_backtracks = 30;        // halvings of one step (>= 0)
    // Steps off a stationary point of the violation (a symmetric or singular start) per solve,
    // before the set is declared empty near the point (>= 0).
    int max_perturbations = 4;
  };

  NewtonProjection() = default;
  explicit NewtonProjection(const Options& options) : options_(options) {}
  const Options& options() const { return options_; }
  Options& mutable_options() { return options_; }

  /// False (with the reason in *why) when the options cannot give a meaningful projection:
  /// e.g. max_iterations = 0 would return the start point unprojected. Drivers check this
  /// before a solve; Retract/Project do not.
  bool IsValid(std::string* why = nullptr) const {
    const auto fail = [&](const std::string& m) {
      if (why != nullptr) *why = "NewtonProjection: " + m;
      return false;
    };
    std::string t;
    if (!options_.tolerances.IsValid(&t)) return fail("tolerances: " + t);
    if (options_.max_iterations < 1)
      return fail("max_iterations must be at least 1 (is " +
                  std::to_string(options_.max_iterations) + ")");
    if (options_.max_project_iterations < 1)
      return fail("max_project_iterations must be at least 1 (is " +
                  std::to_string(options_.max_project_iterations) + ")");
    if (!(options_.step_tolerance > 0.0 && options_.step_tolerance < 1.0))
      return fail("step_tolerance must be in (0, 1)");
    if (options_.max_backtracks < 0) return fail("max_backtracks must be non-negative");
    if (options_.max_perturbations < 0) return fail("max_perturbations must be non-negative");
    return true;
  }

  /// y = R_x(v), starting the iteration at the frame's point x (its Jacobians are reused).
  template <class M>
  RetractionResult Retract(const M& cmc, const typename M::Frame& at, const typename M::Point& v,
                           typename M::Point* y) const {
    return Solve(cmc, at.x + v, at.x, &at, options_.max_iterations, y);
  }

  /// y = the nearest feasible point to z (a feasible start from any x0).
  /// `descent` (optional): the direction to prefer when the iteration must step off a point
  /// where the violation is stationary, e.g. a symmetric start (drivers pass -grad f at x0).
  template <class M>
  RetractionResult Project(const M& cmc, const typename M::Point& z, typename M::Point* y,
                           const typename M::Point* descent = nullptr) const {
    return Solve(cmc, z, z, static_cast<const typename M::Frame*>(nullptr),
                 options_.max_project_iterations, y, descent);
  }

 private:
  template <class M>
  struct State {
    typename M::Point y;
    typename M::EqualityValues h;
    typename M::InequalityValues g;
    typename M::EqualityJacobian J_h_x;
    typename M::InequalityJacobian J_g_x;
  };

  enum class Restoration { kMoved, kStuck, kStationary, kEvaluationFailed };

  template <class H, class G>
  static double L1(const H& h, const G& g) {
    double v = 0.0;
    for (int i = 0; i < h.size(); ++i) v += std::abs(h[i]);
    for (int i = 0; i < g.size(); ++i) v += std::max(-g[i], 0.0);
    return v;
  }

  template <class M>
  RetractionResult Solve(const M& cmc, const typename M::Point& z, const typename M::Point& start,
                         const typename M::Frame* cached, int max_iterations,
                         typename M::Point* y_out,
                         const typename M::Point* descent = nullptr) const {
    constexpr int N = M::kAmbientSize;
    constexpr int NG = M::kNumInequalities;
    using Point = typename M::Point;
    using Qr = internal::ConstraintQrFor<M>;
    const Tolerances& tol = options_.tolerances;
    RetractionResult result;
    result.violation = std::numeric_limits<double>::infinity();
    if (!internal::AllFinite(z) || !internal::AllFinite(start)) {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }

    State<M> s;
    s.y = start;
    if (cached != nullptr) {
      s.h = cached->h;
      s.g = cached->g;
      s.J_h_x = cached->J_h_x;
      s.J_g_x = cached->J_g_x;
    } else if (cmc.EvaluateJacobians(s.y, &s.h, &s.g, &s.J_h_x, &s.J_g_x) != EvalStatus::kOk) {
      result.status = RetractionStatus::kEvaluationFailed;
      return result;
    }
    const int nh = static_cast<int>(s.h.size());
    const int ng = static_cast<int>(s.g.size());
    double rho = 1.0;
    IndexList<NG> none(0);
    FlagList<NG> working(ng);
    internal::Fill(working, false);
    // Rows left out of this iteration's step as tangent to {h = 0} (left_out), and rows that a
    // step proved to be obstacles along the set (kept_in: never left out again in this solve).
    FlagList<NG> left_out(ng);
    FlagList<NG> kept_in(ng);
    internal::Fill(kept_in, false);
    typename Qr::Coeffs nu;
    BoundedVector<NG> lambda = internal::Zeros<BoundedVector<NG>>(ng);
    bool have_multipliers = false;
    int perturbations = 0;
    ConstraintHessians<M> curvature;

    // Restoration phase: entered where the SQP step cannot make progress on the violation,
    // left once theta has dropped to kLeaveRestoration of its value at entry (or y is feasible),
    // so that a stalled SQP step does not alternate with single restoration steps.
    bool restoring = false;
    double theta_entry = 0.0;
    double lm = kMinLm;  // Levenberg-Marquardt parameter of the restoration steps
    int slow = 0;  // consecutive SQP steps at infeasible points that barely reduced |c|_1
    // One restoration step (or a perturbation off a stationary violation); false with the final
    // status in `result` when the iteration has to stop.
    const auto restore = [&]() {
      if (!restoring) {
        restoring = true;
        theta_entry = internal::ViolationTheta(s.h, s.g);
      }
      slow = 0;
      const Restoration rs = RestorationIteration(cmc, descent, &perturbations, &lm, &s);
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "restore -> %d viol %g |y| %g lm %g\n", int(rs),
                   M::Violation(s.h, s.g), internal::Norm(s.y), lm);
#endif
      switch (rs) {
        case Restoration::kMoved:
          have_multipliers = false;
          internal::Fill(working, false);
          return true;
        case Restoration::kStationary: result.status = RetractionStatus::kInfeasible; break;
        case Restoration::kStuck: result.status = RetractionStatus::kNotConverged; break;
        case Restoration::kEvaluationFailed:
          result.status = RetractionStatus::kEvaluationFailed;
          break;
      }
      return false;
    };
    // Feasible, but the optimality test did not pass.
    const auto inexact = [&]() {
      *y_out = s.y;
      result.status = RetractionStatus::kInexact;
      return result;
    };

    for (int it = 0; it < max_iterations; ++it) {
      result.iterations = it + 1;
      const double viol = M::Violation(s.h, s.g);
      result.violation = viol;
      const bool feasible = viol <= tol.feasibility;
      if (restoring && (feasible || internal::ViolationTheta(s.h, s.g) <= kLeaveRestoration * theta_entry))
        restoring = false;
      if (restoring) {
        if (!restore()) return result;
        continue;
      }

      Qr qr;
      qr.Compute(internal::StackGradients<M>(s.J_h_x, s.J_g_x, none), tol.rank);
      if (!qr.full_rank()) {
        // Dependent equality gradients: at a feasible point eq. 5 fails, and that is the
        // status; elsewhere (a start at a symmetric point, the centre of a sphere) restoration
        // moves to where they are independent.
        if (feasible) {
          result.status = RetractionStatus::kRankDeficient;
          return result;
        }
        if (!restore()) return result;
        continue;
      }
      // Linearized projection in null-space form: d = d_p + Nb w with J_h d_p = -h (min-norm).
      Matrix<N, M::kTangentSize> Nb;
      const int nt = static_cast<int>(s.y.size()) - nh;
      if constexpr (M::kTangentSize != 0) qr.NullSpace(nh, &Nb);
      typename Qr::Coeffs minus_h(nh);
      for (int i = 0; i < nh; ++i) minus_h[i] = -s.h[i];
      const Point d_p = qr.MinNormSolve(minus_h);
      const Point r = internal::AddScaled(z, -1.0, s.y);
      // Hessian of the projection's Lagrangian, H = I - sum nu_i hess h_i - sum lambda_j hess g_j,
      // from the previous step's multipliers: with it the iteration converges quadratically;
      // with H = I (the first step, or when H is not positive definite on the null space) it
      // is Gauss-Newton, linear with a rate that grows with the distance to M.
      Matrix<N, N> H;
      internal::SetIdentity(&H, s.y.size());
      bool curved = false;
      if (have_multipliers && nt > 0) {
        // The constraint Hessians are differenced once and reused while y stays close to where
        // they were taken (one Jacobian per coordinate per refresh, not per iteration).
        if (!curvature.valid ||
            (s.y - curvature.at).norm() > kCurvatureRefresh * (1.0 + internal::Norm(s.y)))
          curvature.Compute(cmc, s);
        curvature.SubtractWeighted(nu, lambda, &H);
        curved = true;
      }
      Point d = d_p;
      bool solved = false;  // d is the step QP's certified solution
      bool qp_failed = false;
      internal::SetZero(&lambda, ng);
      internal::Fill(left_out, false);
      if (nt == 0) {
        // No freedom left by the equalities (a run-time size with nh = N): d_p is the step if
        // it meets the linearized inequalities.
        solved = true;
        if constexpr (NG != 0) {
          for (int i = 0; i < ng; ++i)
            if (s.g[i] + internal::RowDot(s.J_g_x, i, d_p) < -tol.feasibility) solved = false;
        }
        qp_failed = !solved;
      } else if constexpr (M::kTangentSize != 0) {
        // Nb is orthonormal, so with H = I the reduced Hessian is I and needs no product.
        Matrix<M::kTangentSize, M::kTangentSize> W;
        Vector<M::kTangentSize> c;
        internal::Cholesky<M::kTangentSize> chol;
        if (curved) {
          const Matrix<N, M::kTangentSize> HNb = internal::Mul(H, Nb);
          W.noalias() = internal::Mul(Nb.transpose(), HNb);
          c.noalias() = internal::Mul(HNb.transpose(), d_p);  // Nb^T H d_p (H symmetric)
          c.noalias() -= internal::Mul(Nb.transpose(), r);
          if (!chol.Compute(W)) curved = false;
        }
        const auto gauss_newton = [&]() {
          internal::SetIdentity(&H, s.y.size());
          internal::SetIdentity(&W, nt);
          c.noalias() = internal::Mul(Nb.transpose(), internal::AddScaled(d_p, -1.0, r));
          chol.Compute(W);
        };
        if (!curved) gauss_newton();
        if constexpr (NG == 0) {
          const Vector<M::kTangentSize> w = chol.Solve(c);
          d = internal::AddScaled(d_p, -1.0, internal::Mul(Nb, w));
          solved = true;
        } else {
          BoundedRowsMatrix<NG, M::kTangentSize> G = internal::Mul(s.J_g_x, Nb);
          BoundedVector<NG> b = internal::Mul(s.J_g_x, d_p);
          for (int i = 0; i < ng; ++i) b[i] = -s.g[i] - b[i];
          // A row that the normal step already satisfies and whose gradient is (nearly) normal
          // to {h = 0} touches the set tangentially (the unit circle with y >= -1 at (0, -1)):
          // its null-space row is noise that would block one direction along the set where
          // the set goes on. It is left out of this step; the merit function, the
          // second-order correction and the next linearization see the true constraint.
          // (A hyperplane at a small angle to a flat set is no such row: see kept_in below.)
          for (int i = 0; i < ng; ++i) {
            if (b[i] <= tol.feasibility && !kept_in[i] &&
                internal::RowNorm(G, i) < tol.degenerate * internal::RowNorm(s.J_g_x, i)) {
              internal::SetZero(G.row(i));
              b[i] = std::min(b[i], 0.0);
              left_out[i] = true;
            }
          }
          Vector<M::kTangentSize> w;
          QpInfo qp = SolveConvexQp(W, c, G, b, &w, &working, &lambda);
          if (qp.status != QpStatus::kSolved && qp.status != QpStatus::kMaxIterations &&
              curved && qp.status != QpStatus::kInfeasible) {
            // The curvature made the QP unsolvable (not its constraints): Gauss-Newton instead.
            curved = false;
            gauss_newton();
            internal::Fill(working, false);
            qp = SolveConvexQp(W, c, G, b, &w, &working, &lambda);
          }
          if (qp.status == QpStatus::kSolved || qp.status == QpStatus::kMaxIterations) {
            d = internal::AddScaled(d_p, 1.0, internal::Mul(Nb, w));
            solved = qp.status == QpStatus::kSolved;
          } else {
            qp_failed = true;
            internal::Fill(working, false);
            internal::SetZero(&lambda, ng);
          }
        }
      }
      if (!qp_failed && !internal::AllFinite(d)) qp_failed = true;
      if (qp_failed) {
        // No step: inconsistent linearization (restore) or a QP that cannot be solved here.
        if (feasible) return inexact();
        if (!restore()) return result;
        continue;
      }
      const double dnorm = internal::Norm(d);
      if (feasible && solved &&
          dnorm <= options_.step_tolerance * (1.0 + internal::Norm(s.y) + internal::Norm(r))) {
        *y_out = s.y;
        result.status = RetractionStatus::kSuccess;
        return result;
      }

      // Multipliers of this step (equalities by least squares on the QP's stationarity
      // H d + y - z = J_h^T nu + J_g^T lambda): they give the next Hessian and the penalty rho.
      {
        Point resid = internal::AddScaled(internal::Mul(H, d), -1.0, r);
        if constexpr (NG != 0) {
          if (ng > 0)
            resid = internal::AddScaled(resid, -1.0, internal::Mul(s.J_g_x.transpose(), lambda));
        }
        nu = qr.LeastSquares(resid);
        // Plain loops: GCC 12 warns (-Warray-bounds) on Eigen's reduction over a 1-vector.
        double mult = 0.0;
        for (int i = 0; i < ng; ++i) mult = std::max(mult, std::abs(lambda[i]));
        for (int i = 0; i < nh; ++i) mult = std::max(mult, std::abs(nu[i]));
        have_multipliers = std::isfinite(mult);
        // rho only needs to exceed the current multipliers; letting it fall back when they
        // shrink (after a near-singular start inflated them) keeps the merit from rejecting
        // every step that trades violation for distance.
        if (have_multipliers) {
          const double needed = 2.0 * mult + 1e-8;
          rho = rho > 10.0 * needed ? needed : std::max(rho, needed);
        }
      }

      // Merit change along d (the linearized constraints are met by d): computed as a
      // difference, d.(d/2 - r) for the distance, so that it keeps its digits far from M.
      const double l1_0 = L1(s.h, s.g);
      const double slope = -internal::Dot(r, d) - rho * l1_0;
      const double armijo = 1e-4 * std::min(slope, 0.0);
      auto merit_change = [&](const Point& yt, typename M::EqualityValues* ht,
                              typename M::InequalityValues* gt) {
        if (cmc.Evaluate(yt, ht, gt) != EvalStatus::kOk)
          return std::numeric_limits<double>::infinity();
        double distance_change = 0.0;  // dt.(dt/2 - r), dt = yt - y
        for (int i = 0; i < yt.size(); ++i) {
          const double dt = yt[i] - s.y[i];
          distance_change += dt * (0.5 * dt - r[i]);
        }
        return distance_change + rho * (L1(*ht, *gt) - l1_0);
      };

      typename M::EqualityValues ht;
      typename M::InequalityValues gt;
      Point trial = internal::AddScaled(s.y, 1.0, d);
      double dphi = merit_change(trial, &ht, &gt);
      if constexpr (NG != 0) {
        // A row left out as tangent that the step crosses by far more than the step leaves
        // {h = 0} was not tangent along d: where the boundary touches the set, a step along
        // the set crosses it by at most about as much as the step's own departure from
        // {h = 0} (curvature times |d|^2 / 2, as distances). A hyperplane at a small angle to
        // a flat set is crossed at first order instead. Left out, such a row lets the step run
        // past it, the next step (which keeps it: it is violated) comes back, and the merit,
        // whose rho follows the multipliers, accepts both: a two-cycle to the iteration cap.
        // It is kept in the step QP for the rest of the solve, and this iteration is redone.
        if (std::isfinite(dphi) && KeepCrossedRows(s, ht, gt, left_out, tol, &kept_in))
          continue;
      }
      bool accepted = dphi <= armijo ||
                      (feasible && M::Violation(ht, gt) <= tol.feasibility && dphi <= 0.0);
      if (!accepted && std::isfinite(dphi)) {
        // Second-order correction: a min-norm Newton step from the trial point back onto the
        // equalities and the inequalities that the QP step kept on their boundary.
        IndexList<NG> kept(ng);
        int nk = 0;
        for (int i = 0; i < ng; ++i)
          if (working[i] || gt[i] < 0.0) kept[nk++] = i;
        Qr soc;
        soc.Compute(internal::StackGradients<M>(s.J_h_x, s.J_g_x, internal::Head(kept, nk)),
                    tol.rank);
        if (soc.full_rank()) {
          typename Qr::Coeffs rhs(nh + nk);
          for (int i = 0; i < nh; ++i) rhs[i] = -ht[i];
          for (int j = 0; j < nk; ++j) rhs[nh + j] = -gt[kept[j]];
          const Point corrected = internal::AddScaled(trial, 1.0, soc.MinNormSolve(rhs));
          typename M::EqualityValues hc;
          typename M::InequalityValues gc;
          const double dphic = merit_change(corrected, &hc, &gc);
          if (dphic <= armijo) {
            trial = corrected;
            ht = hc;
            gt = gc;
            accepted = true;
          }
        }
      }
      double alpha = 1.0;
      for (int k = 0; !accepted && k < options_.max_backtracks; ++k) {
        alpha *= 0.5;
        trial = internal::AddScaled(s.y, alpha, d);
        dphi = merit_change(trial, &ht, &gt);
        accepted = dphi <= alpha * armijo;
      }
      if (!accepted) {
        // No decrease along d: at a feasible point the projection did not settle (round-off
        // near it, or a poor step); elsewhere restoration takes over for this iteration.
        if (feasible) return inexact();
        if (!restore()) return result;
        continue;
      }
      if (!feasible) {
        // The linearized step removes the whole violation, so even a short accepted step
        // should remove a good part of it; when step after step does not (the linearization
        // is nearly inconsistent: the set may be empty, or the start symmetric), the merit's
        // penalty grows without bound and restoration decides instead.
        slow = L1(ht, gt) > kSlowSqp * l1_0 ? slow + 1 : 0;
        if (slow >= kMaxSlowSqp) {
          restoring = true;
          theta_entry = internal::ViolationTheta(ht, gt);
          slow = 0;
        }
      }
#ifdef CMC_PW_TRACE
      std::fprintf(stderr, "it %d sqp alpha %g viol %g -> %g |d| %g |y| %g rho %g dphi %g slope %g solved %d\n", it, alpha, viol, M::Violation(ht, gt), dnorm, internal::Norm(trial), rho, dphi, slope, int(solved));
#endif
      s.y = trial;
      if (cmc.EvaluateJacobians(s.y, &s.h, &s.g, &s.J_h_x, &s.J_g_x) != EvalStatus::kOk) {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
    }
    result.violation = M::Violation(s.h, s.g);
    if (result.violation <= tol.feasibility) return inexact();
    result.status = RetractionStatus::kNotConverged;
    return result;
  }

  // A left-out row is crossed at first order when its violation at the trial point, as a
  // distance (-g_i / |grad g_i|), exceeds kFirstOrderCrossing times the largest departure from
  // the equalities (|h_j| / |grad h_j|). For a boundary that touches the set the ratio is at
  // most ~1 to second order; a flat set leaves only round-off in h.
  static constexpr double kFirstOrderCrossing = 16.0;

  // Marks in *kept_in the rows in `left_out` that the trial point (ht, gt) crosses at first
  // order (above), violating them by more than the feasibility tolerance; true when it marked
  // any.
  template <class M>
  static bool KeepCrossedRows(const State<M>& s, const typename M::EqualityValues& ht,
                              const typename M::InequalityValues& gt,
                              const FlagList<M::kNumInequalities>& left_out,
                              const Tolerances& tol, FlagList<M::kNumInequalities>* kept_in) {
    double departure = 0.0;  // max_j |h_j| / |grad h_j| at the trial point
    if constexpr (M::kNumEqualities != 0) {
      for (int j = 0; j < ht.size(); ++j) {
        const double norm = internal::RowNorm(s.J_h_x, j);
        if (!(norm > 0.0)) {
          if (ht[j] != 0.0) return false;  // no distance to compare with
          continue;
        }
        departure = std::max(departure, std::abs(ht[j]) / norm);
      }
    }
    bool any = false;
    for (int i = 0; i < gt.size(); ++i) {
      if (!left_out[i] || !(gt[i] < -tol.feasibility)) continue;
      if (-gt[i] > kFirstOrderCrossing * departure * internal::RowNorm(s.J_g_x, i)) {
        (*kept_in)[i] = true;
        any = true;
      }
    }
    return any;
  }

  static constexpr double kCurvatureRefresh = 1e-2;
  // An SQP step at an infeasible point is slow when it keeps more than kSlowSqp of |c|_1;
  // kMaxSlowSqp slow steps in a row hand over to restoration.
  static constexpr double kSlowSqp = 0.9;
  static constexpr int kMaxSlowSqp = 3;
  static constexpr double kLeaveRestoration = 0.25;
  // A restoration step is at most this times (1 + |y|) (a guard against a nearly singular J_V).
  static constexpr double kMaxRestorationStep = 100.0;
  // theta is stationary when |J_V^T c_V| (1 + |y|) <= kStationary |c_V|^2: a first-order move
  // of length 1 + |y| downhill would remove less than this fraction of the violation. After
  // Levenberg-Marquardt found no decrease at all, the looser kStationaryAfterStall decides.
  static constexpr double kStationary = 1e-8;
  static constexpr double kStationaryAfterStall = 1e-5;
  // Levenberg-Marquardt parameter, relative to the largest |row of J_V|^2.
  static constexpr double kMinLm = 1e-10;
  static constexpr double kMaxLm = 1e20;
  // A restoration step that lands exactly on g_i = 0 leaves g_i at the round-off of its
  // evaluation, eps |grad g_i| |y|; the fallback step aims this many of them inside.
  static constexpr double kInsideRoundoff = 16.0;
  // A perturbation moves y by this times (1 + |y|).
  static constexpr double kPerturbation = 1e-3;

  // The Hessians of every constraint at one point, by forward differences of the AD Jacobians
  // (one Jacobian per coordinate; ~1e-8 relative accuracy, which keeps the convergence fast).
  // SubtractWeighted(nu, lambda, &H): H -= hess(nu . h + lambda . g), symmetrized.
  template <class M>
  struct ConstraintHessians {
    static constexpr int N = M::kAmbientSize;
    static constexpr int K = internal::SizeAdd(M::kNumEqualities, M::kNumInequalities);
    MatrixMax<N, Dynamic, N, internal::SizeMul(N, K)> hessians;  // [H_0 H_1 ...], N x N each
    typename M::Point at;
    bool valid = false;

    void Compute(const M& cmc, const State<M>& s) {
      const int n = static_cast<int>(s.y.size());
      const int nh = static_cast<int>(s.h.size());
      const int k = nh + static_cast<int>(s.g.size());
      internal::SetZero(&hessians, n, n * k);
      State<M> t = s;
      valid = false;
      at = s.y;
      for (int j = 0; j < n; ++j) {
        const double eps = 1.5e-8 * std::max(1.0, std::abs(s.y[j]));
        t.y = s.y;
        t.y[j] += eps;
        if (cmc.EvaluateJacobians(t.y, &t.h, &t.g, &t.J_h_x, &t.J_g_x) != EvalStatus::kOk) return;
        if constexpr (M::kNumEqualities != 0) {
          for (int i = 0; i < nh; ++i)
            for (int r = 0; r < n; ++r)
              hessians(r, i * n + j) = (t.J_h_x(i, r) - s.J_h_x(i, r)) / eps;
        }
        if constexpr (M::kNumInequalities != 0) {
          for (int i = nh; i < k; ++i)
            for (int r = 0; r < n; ++r)
              hessians(r, i * n + j) = (t.J_g_x(i - nh, r) - s.J_g_x(i - nh, r)) / eps;
        }
      }
      valid = true;
    }

    template <class Nu, class Lambda>
    void SubtractWeighted(const Nu& nu, const Lambda& lambda, Matrix<N, N>* H) const {
      if (!valid) return;
      const int n = static_cast<int>(at.size());
      const int nh = static_cast<int>(nu.size());
      const int k = nh + static_cast<int>(lambda.size());
      Matrix<N, N> C = internal::Zeros<Matrix<N, N>>(n, n);
      for (int i = 0; i < k; ++i) {
        const double w = i < nh ? nu[i] : lambda[i - nh];
        if (w == 0.0) continue;
        for (int col = 0; col < n; ++col)
          for (int r = 0; r < n; ++r) C(r, col) += w * hessians(r, i * n + col);
      }
      internal::Symmetrize(&C);
      for (int col = 0; col < n; ++col)
        for (int r = 0; r < n; ++r) (*H)(r, col) -= C(r, col);
    }
  };

  // One iteration of restoration at an infeasible point: a Levenberg-Marquardt step on theta
  // (Gauss-Newton while that works; *lm, relative to the largest |row of J_V|^2, grows on each
  // failed trial and shrinks on success, so nearly dependent rows, where Gauss-Newton steps
  // are huge and backtracking along them crawls, get gradient steps instead). Where theta is
  // stationary, a perturbation along the null space of J_V (at most max_perturbations per
  // solve). kStationary: stationary with no perturbation left; kStuck: no decrease although
  // theta is not stationary.
  template <class M>
  Restoration RestorationIteration(const M& cmc, const typename M::Point* descent,
                                   int* perturbations, double* lm, State<M>* s) const {
    using Point = typename M::Point;
    const internal::ViolatedRows<M> v(s->h, s->g, s->J_h_x, s->J_g_x);
    const int k = v.rows();
    const double theta0 = v.theta();
    const double scale = 1.0 + internal::Norm(s->y);
    if (!v.Stationary(internal::Norm(s->y), kStationary) && k > 0) {
      typename M::EqualityValues h;
      typename M::InequalityValues g;
      for (int attempt = 0; attempt <= options_.max_backtracks; ++attempt) {
        Point step = v.LevenbergMarquardtStep(*lm);
        const double length = internal::Norm(step);
        if (length > kMaxRestorationStep * scale) {
          const double shrink = kMaxRestorationStep * scale / length;
          for (int i = 0; i < step.size(); ++i) step[i] *= shrink;
        }
        // Decrease of the linear model 0.5 |c + J d|^2.
        const double predicted = theta0 - v.ModelTheta(step);
        const Point trial = internal::AddScaled(s->y, 1.0, step);
        if (predicted > 0.0 && internal::AllFinite(step) &&
            cmc.Evaluate(trial, &h, &g) == EvalStatus::kOk) {
          const double theta = internal::ViolationTheta(h, g);
          if (theta < theta0 && theta0 - theta >= 1e-4 * predicted) {
            *lm = std::max(*lm * 0.1, kMinLm);
            return MoveTo(cmc, trial, s);
          }
        }
        *lm = std::min(*lm * 10.0, kMaxLm);
      }
      // Far from the origin a step onto g_i = 0 can be shorter than the spacing of doubles at y
      // (the projection onto an unbounded polyhedron from 1e9 away): aim the violated and the
      // nearly active inequalities a few round-offs of their evaluation inside instead.
      const Restoration pushed = PushInside(cmc, theta0, scale, s);
      if (pushed != Restoration::kStuck) return pushed;
      // No trial decreased theta, down to steps of round-off length: stationary to the
      // resolution of theta unless the gradient says otherwise.
      if (!v.Stationary(internal::Norm(s->y), kStationaryAfterStall)) return Restoration::kStuck;
    }
    // A stationary theta is a local minimum of the violation or a saddle (a symmetric start):
    // step off it along the null space of J_V, where first-order steps cannot see the way out.
    if (*perturbations >= options_.max_perturbations) return Restoration::kStationary;
    const internal::ViolationNullSpace<M> null(v);
    if (null.empty()) return Restoration::kStationary;
    // The k-th perturbation starts at the k-th candidate, so that it does not repeat the last.
    for (int attempt = 0; attempt < null.kCandidates; ++attempt) {
      Point p = internal::Zeros<Point>(s->y.size());  // (Direction fills it; GCC cannot see that)
      if (!null.Direction((*perturbations + attempt) % null.kCandidates, descent, &p)) continue;
      const Point trial = internal::AddScaled(s->y, kPerturbation * scale, p);
      typename M::EqualityValues h;
      typename M::InequalityValues g;
      if (cmc.Evaluate(trial, &h, &g) != EvalStatus::kOk) continue;
      ++*perturbations;
      *lm = kMinLm;
      return MoveTo(cmc, trial, s);
    }
    return Restoration::kStationary;
  }

  template <class M>
  static Restoration MoveTo(const M& cmc, const typename M::Point& y, State<M>* s) {
    s->y = y;
    return cmc.EvaluateJacobians(s->y, &s->h, &s->g, &s->J_h_x, &s->J_g_x) == EvalStatus::kOk
               ? Restoration::kMoved
               : Restoration::kEvaluationFailed;
  }

  // The Newton step onto h = 0 and g_i = sigma_i for the inequalities with g_i < sigma_i,
  // sigma_i = kInsideRoundoff eps |grad g_i| (1 + |y|) (the round-off of evaluating g_i there);
  // kMoved when it decreases theta, kStuck otherwise.
  template <class M>
  Restoration PushInside(const M& cmc, double theta0, double scale, State<M>* s) const {
    using Point = typename M::Point;
    constexpr int NG = M::kNumInequalities;
    const int nh = static_cast<int>(s->h.size());
    const int ng = static_cast<int>(s->g.size());
    IndexList<NG> pushed(ng);
    BoundedVector<internal::ViolatedRows<M>::MaxK> target(nh + ng);  // [h; g_i - sigma_i]
    for (int i = 0; i < nh; ++i) target[i] = s->h[i];
    int k = 0;
    for (int i = 0; i < ng; ++i) {
      const double sigma = kInsideRoundoff * std::numeric_limits<double>::epsilon() *
                           internal::RowNorm(s->J_g_x, i) * scale;
      if (s->g[i] < sigma) {
        pushed[k] = i;
        target[nh + k++] = s->g[i] - sigma;
      }
    }
    if (k == 0) return Restoration::kStuck;
    Point step = internal::Zeros<Point>(s->y.size());
    if (!internal::RegularizedMinNormStep(
            internal::StackGradients<M>(s->J_h_x, s->J_g_x, internal::Head(pushed, k)),
            internal::Head(target, nh + k), kMinLm, 1e-300, &step))
      return Restoration::kStuck;
    const Point trial = internal::AddScaled(s->y, 1.0, step);
    typename M::EqualityValues h;
    typename M::InequalityValues g;
    if (!internal::AllFinite(trial) || cmc.Evaluate(trial, &h, &g) != EvalStatus::kOk ||
        !(internal::ViolationTheta(h, g) < theta0))
      return Restoration::kStuck;
    return MoveTo(cmc, trial, s);
  }

  Options options_;
};

}  // namespace cmc
