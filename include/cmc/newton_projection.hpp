// cmc/newton_projection.hpp: the default retraction policy, the metric projection of eq. 12
//   R_x(v) = argmin_y |y - (x + v)|^2  s.t.  h(y) = 0, g(y) >= 0,
// solved as a small SQP with the exact Hessian of its Lagrangian (quadratic convergence).
//
//   cmc::NewtonProjection retraction;                  // default options
//   cmc::Vector<3> y;
//   cmc::RetractionResult r = half_sphere.Retract(retraction, frame, v, &y);   // y = R_x(v)
//   r = half_sphere.Project(retraction, x0, &y);       // y = nearest feasible point to x0
//
// Each iteration at y_k solves the linearized projection
//   min |y_k + d - z|^2  s.t.  h + J_h d = 0,  g + J_g d >= 0
// (with the curvature term  - sum nu_i hess h_i - sum lambda_j hess g_j  added to |d|^2 once
// multipliers are known) exactly: the equalities are eliminated with the QR of J_h^T (min-norm
// part plus null-space part), which leaves a strictly convex QP in the inequalities
// (cmc/qp.hpp). Every
// inequality is linearized, so a step that crosses a boundary lands on it and a step that
// leaves a boundary leaves it. Globalization: the exact-penalty merit
//   phi(y) = 0.5 |y - z|^2 + rho (|h|_1 + |min(g, 0)|_1),  rho > |multipliers|_inf,
// with a second-order correction (one min-norm Newton step back onto the constraints that the
// step kept active) before backtracking, so curvature does not shrink good steps (Maratos). When
// the linearized constraints are inconsistent, a min-norm Gauss-Newton step on the violated
// constraints restores feasibility first. The result is certified: success only when
// max(|h|, max(-g, 0)) <= Tolerances::feasibility at the returned point.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "cmc/internal/constraint_qr.hpp"
#include "cmc/internal/small_dense.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

class NewtonProjection {
 public:
  struct Options {
    Tolerances tolerances;          // feasibility is the certificate; rank for the QR
    int max_iterations = 50;        // SQP iterations per retraction
    int max_project_iterations = 500;  // per Project (a feasible start may be far from M)
    double step_tolerance = 1e-13;  // converged when |d| <= step_tolerance * (1 + |y|)
    int max_backtracks = 30;        // halvings of one SQP step
  };

  NewtonProjection() = default;
  explicit NewtonProjection(const Options& options) : options_(options) {}
  const Options& options() const { return options_; }
  Options& mutable_options() { return options_; }

  /// y = R_x(v), starting the iteration at the frame's point x (its Jacobians are reused).
  template <class M>
  RetractionResult Retract(const M& cmc, const typename M::Frame& at, const typename M::Point& v,
                           typename M::Point* y) const {
    return Solve(cmc, at.x + v, at.x, &at, options_.max_iterations, y);
  }

  /// y = the nearest feasible point to z (a feasible start from any x0).
  /// `descent` (optional): the direction to prefer when the iteration must step off a point
  /// where the constraint Jacobian is singular (drivers pass -grad f at x0).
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

  template <class H, class G>
  static double L1(const H& h, const G& g) {
    double v = h.cwiseAbs().sum();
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
    if (!z.allFinite()) {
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
    working.setConstant(false);
    typename Qr::Coeffs nu;
    BoundedVector<NG> lambda = BoundedVector<NG>::Zero(ng);
    bool have_multipliers = false;
    int perturbations = 0;
    ConstraintHessians<M> curvature;

    for (int it = 0; it < max_iterations; ++it) {
      result.iterations = it + 1;
      const double viol = M::Violation(s.h, s.g);
      result.violation = viol;

      Qr qr;
      qr.Compute(internal::StackGradients<M>(s.J_h_x, s.J_g_x, none), tol.rank);
      if (!qr.full_rank()) {
        // Dependent equality gradients at this iterate (e.g. a start at a symmetric point):
        // a regularized Gauss-Newton step usually moves off it. Where it does not, or where
        // the end point itself is rank-deficient, eq. 5 fails and that is the status.
        const Point step = RestorationStep<M>(s);
        const bool moved = viol > tol.feasibility && step.allFinite() &&
                           step.norm() > options_.step_tolerance * (1.0 + s.y.norm()) &&
                           RestorationLineSearch(cmc, step, &s);
        if (!moved) {
          // Stuck where the violation is stationary and the Jacobian singular (a symmetric
          // start such as x = 0 with h = 3 x1 - 2 x2^2 - 7): first-order steps cannot leave, so
          // step a little along the null space of the Jacobian, a bounded number of times.
          if (viol <= tol.feasibility || perturbations >= 2 || !PerturbAlongNullSpace(cmc, descent, &s)) {
            result.status = RetractionStatus::kRankDeficient;
            return result;
          }
          ++perturbations;
        }
        have_multipliers = false;
        continue;
      }
      // Linearized projection in null-space form: d = d_p + Nb w with J_h d_p = -h (min-norm).
      Matrix<N, M::kTangentSize> Nb;
      qr.NullSpace(nh, &Nb);
      typename Qr::Coeffs minus_h = -s.h;
      const Point d_p = qr.MinNormSolve(minus_h);
      const Point r = z - s.y;
      const int nt = static_cast<int>(Nb.cols());
      // Hessian of the projection's Lagrangian, H = I - sum nu_i hess h_i - sum lambda_j hess g_j,
      // from the previous step's multipliers: with it the iteration converges quadratically;
      // with H = I (the first step, or when H is not positive definite on the null space) it
      // is Gauss-Newton, linear with a rate that grows with the distance to M.
      Matrix<N, N> H = Matrix<N, N>::Identity(s.y.size(), s.y.size());
      if (have_multipliers) {
        // The constraint Hessians are differenced once and reused while y stays close to where
        // they were taken (one Jacobian per coordinate per refresh, not per iteration).
        if (!curvature.valid ||
            (s.y - curvature.at).norm() > kCurvatureRefresh * (1.0 + s.y.norm()))
          curvature.Compute(cmc, s);
        H -= curvature.Weighted(nu, lambda);
      }
      // Nb is orthonormal, so with H = I the reduced Hessian is I and needs no product.
      Matrix<M::kTangentSize, M::kTangentSize> W;
      Vector<M::kTangentSize> c;
      if (have_multipliers) {
        const Matrix<N, M::kTangentSize> HNb = H.lazyProduct(Nb);
        W.noalias() = Nb.transpose().lazyProduct(HNb);
        c.noalias() = HNb.transpose().lazyProduct(d_p);  // Nb^T H d_p (H symmetric)
        c.noalias() -= Nb.transpose().lazyProduct(r);
      } else {
        W.setIdentity(nt, nt);
        c.noalias() = Nb.transpose().lazyProduct(d_p - r);
      }
      internal::Cholesky<M::kTangentSize> chol;
      if (!chol.Compute(W)) {
        H.setIdentity();
        W.setIdentity(nt, nt);
        c = -Nb.transpose().lazyProduct(r);
        chol.Compute(W);
      }
      Point d;
      bool restoration = false;
      lambda.setZero(ng);
      if constexpr (NG == 0) {
        d = d_p + Nb.lazyProduct(chol.Solve(Vector<M::kTangentSize>(-c)));
      } else {
        const BoundedRowsMatrix<NG, M::kTangentSize> G = s.J_g_x.lazyProduct(Nb);
        const BoundedVector<NG> b = -s.g - s.J_g_x.lazyProduct(d_p);
        Vector<M::kTangentSize> w;
        const QpInfo qp = SolveConvexQp(W, c, G, b, &w, &working, &lambda);
        if (qp.status == QpStatus::kSolved || qp.status == QpStatus::kMaxIterations) {
          d = d_p + Nb.lazyProduct(w);
        } else {
          restoration = true;
          working.setConstant(false);
          lambda.setZero(ng);
          d = RestorationStep<M>(s);
        }
      }
      if (!d.allFinite()) {
        result.status = RetractionStatus::kSolverFailed;
        return result;
      }
      const double dnorm = d.norm();
      if (viol <= tol.feasibility && dnorm <= options_.step_tolerance * (1.0 + s.y.norm())) {
        *y_out = s.y;
        result.status = RetractionStatus::kSuccess;
        return result;
      }

      // Multipliers of this step (equalities by least squares on the QP's stationarity
      // H d + y - z = J_h^T nu + J_g^T lambda): they give the next Hessian and the penalty rho.
      if (!restoration) {
        Point resid = H.lazyProduct(d) - r;
        if constexpr (NG != 0) {
          if (ng > 0) resid -= s.J_g_x.transpose().lazyProduct(lambda);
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
      } else {
        have_multipliers = false;
      }

      // Merit and its directional derivative along d (linearized constraints are met by d).
      const double dist0 = restoration ? 0.0 : 0.5 * r.squaredNorm();
      const double l1_0 = L1(s.h, s.g);
      const double phi0 = dist0 + rho * l1_0;
      const double slope = restoration ? -rho * l1_0 : (-r).dot(d) - rho * l1_0;
      auto merit = [&](const Point& yt, typename M::EqualityValues* ht,
                       typename M::InequalityValues* gt) {
        if (cmc.Evaluate(yt, ht, gt) != EvalStatus::kOk)
          return std::numeric_limits<double>::infinity();
        const double dist = restoration ? 0.0 : 0.5 * (yt - z).squaredNorm();
        return dist + rho * L1(*ht, *gt);
      };

      typename M::EqualityValues ht;
      typename M::InequalityValues gt;
      Point trial = s.y + d;
      double phi = merit(trial, &ht, &gt);
      bool accepted = phi <= phi0 + 1e-4 * std::min(slope, 0.0) ||
                      (viol <= tol.feasibility && M::Violation(ht, gt) <= tol.feasibility &&
                       phi <= phi0);
      if (!accepted && !restoration && std::isfinite(phi)) {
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
          rhs.head(nh) = -ht;
          for (int j = 0; j < nk; ++j) rhs[nh + j] = -gt[kept[j]];
          const Point corrected = trial + soc.MinNormSolve(rhs);
          typename M::EqualityValues hc;
          typename M::InequalityValues gc;
          const double phic = merit(corrected, &hc, &gc);
          if (phic <= phi0 + 1e-4 * std::min(slope, 0.0)) {
            trial = corrected;
            phi = phic;
            ht = hc;
            gt = gc;
            accepted = true;
          }
        }
      }
      double alpha = 1.0;
      for (int k = 0; !accepted && k < options_.max_backtracks; ++k) {
        alpha *= 0.5;
        trial = s.y + alpha * d;
        phi = merit(trial, &ht, &gt);
        accepted = phi <= phi0 + 1e-4 * alpha * std::min(slope, 0.0);
      }
      if (!accepted) {
        // No decrease along d: either already at the projection (up to round-off) or stuck.
        if (viol <= tol.feasibility) {
          *y_out = s.y;
          result.status = RetractionStatus::kSuccess;
        } else {
          result.status =
              restoration ? RetractionStatus::kInfeasible : RetractionStatus::kNotConverged;
        }
        return result;
      }
      s.y = trial;
      if (cmc.EvaluateJacobians(s.y, &s.h, &s.g, &s.J_h_x, &s.J_g_x) != EvalStatus::kOk) {
        result.status = RetractionStatus::kEvaluationFailed;
        return result;
      }
    }
    result.violation = M::Violation(s.h, s.g);
    if (result.violation <= tol.feasibility) {
      // Feasible but the projection's optimality did not settle: still a valid feasible point.
      *y_out = s.y;
      result.status = RetractionStatus::kSuccess;
    } else {
      result.status = RetractionStatus::kNotConverged;
    }
    return result;
  }

  static constexpr double kCurvatureRefresh = 1e-2;

  // The Hessians of every constraint at one point, by forward differences of the AD Jacobians
  // (one Jacobian per coordinate; ~1e-8 relative accuracy, which keeps the convergence fast).
  // Weighted(nu, lambda) = hess(nu . h + lambda . g), symmetrized.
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
      hessians.setZero(n, n * k);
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
            hessians.col(i * n + j) = (t.J_h_x.row(i) - s.J_h_x.row(i)).transpose() / eps;
        }
        if constexpr (M::kNumInequalities != 0) {
          for (int i = nh; i < k; ++i)
            hessians.col(i * n + j) =
                (t.J_g_x.row(i - nh) - s.J_g_x.row(i - nh)).transpose() / eps;
        }
      }
      valid = true;
    }

    template <class Nu, class Lambda>
    Matrix<N, N> Weighted(const Nu& nu, const Lambda& lambda) const {
      const int n = static_cast<int>(at.size());
      Matrix<N, N> C = Matrix<N, N>::Zero(n, n);
      if (!valid) return C;
      const int nh = static_cast<int>(nu.size());
      for (int i = 0; i < nh; ++i)
        if (nu[i] != 0.0) C += nu[i] * hessians.middleCols(i * n, n);
      for (int i = 0; i < lambda.size(); ++i)
        if (lambda[i] != 0.0) C += lambda[i] * hessians.middleCols((nh + i) * n, n);
      return 0.5 * (C + C.transpose());
    }
  };

  // y += delta p with p a unit vector orthogonal to every constraint gradient (the projection of
  // a fixed vector onto the null space of J); false when there is no such direction.
  template <class M>
  bool PerturbAlongNullSpace(const M& cmc, const typename M::Point* descent, State<M>* s) const {
    constexpr int MaxK = internal::SizeAdd(M::kNumEqualities, M::kNumInequalities);
    const int nh = static_cast<int>(s->h.size());
    const int n = static_cast<int>(s->y.size());
    MatrixMax<Dynamic, M::kAmbientSize, MaxK, M::kAmbientSize> J = s->J_h_x;
    BoundedMatrix<MaxK, MaxK> JJt = J.lazyProduct(J.transpose());
    JJt.diagonal().array() += 1e-9 * std::max(1.0, nh > 0 ? JJt.diagonal().maxCoeff() : 1.0);
    internal::Cholesky<Dynamic, MaxK> chol;
    if (nh > 0 && !chol.Compute(JJt)) return false;
    for (int attempt = 0; attempt < 3; ++attempt) {
      typename M::Point p(n);
      if (attempt == 0) {
        if (descent == nullptr || !descent->allFinite()) continue;
        p = *descent;  // downhill first: of the symmetric ways out, the one the cost prefers
      } else {
        for (int i = 0; i < n; ++i) p[i] = (attempt == 1 || i % 2 == 0) ? 1.0 : -1.0;
      }
      if (nh > 0) {
        const BoundedVector<MaxK> t = chol.Solve(BoundedVector<MaxK>(J.lazyProduct(p)));
        p -= J.transpose().lazyProduct(t);
      }
      if (p.norm() < 1e-3 * std::sqrt(static_cast<double>(n)) * (attempt == 0 ? 0.0 : 1.0) ||
          p.norm() == 0.0)
        continue;
      const typename M::Point y = s->y + (1e-3 * (1.0 + s->y.norm()) / p.norm()) * p;
      if (cmc.EvaluateJacobians(y, &s->h, &s->g, &s->J_h_x, &s->J_g_x) != EvalStatus::kOk)
        return false;
      s->y = y;
      return true;
    }
    return false;
  }

  // Backtracking on the l1 violation along a restoration step; updates s on success.
  template <class M>
  bool RestorationLineSearch(const M& cmc, const typename M::Point& step, State<M>* s) const {
    const double v0 = L1(s->h, s->g);
    typename M::EqualityValues h;
    typename M::InequalityValues g;
    double alpha = 1.0;
    for (int k = 0; k <= options_.max_backtracks; ++k, alpha *= 0.5) {
      const typename M::Point trial = s->y + alpha * step;
      if (cmc.Evaluate(trial, &h, &g) != EvalStatus::kOk) continue;
      if (L1(h, g) < (1.0 - 1e-4 * alpha) * v0) {
        s->y = trial;
        return cmc.EvaluateJacobians(s->y, &s->h, &s->g, &s->J_h_x, &s->J_g_x) == EvalStatus::kOk;
      }
    }
    return false;
  }

  // Min-norm Gauss-Newton step on the equalities and the violated inequalities, regularized
  // so that it exists when their gradients are dependent.
  template <class M>
  static typename M::Point RestorationStep(const State<M>& s) {
    constexpr int MaxK = internal::SizeAdd(M::kNumEqualities, M::kNumInequalities);
    const int nh = static_cast<int>(s.h.size());
    const int ng = static_cast<int>(s.g.size());
    int k = nh;
    for (int i = 0; i < ng; ++i) k += s.g[i] < 0.0 ? 1 : 0;
    MatrixMax<Dynamic, M::kAmbientSize, MaxK, M::kAmbientSize> J(
        k, s.y.size());
    BoundedVector<MaxK> c(k);
    J.topRows(nh) = s.J_h_x;
    c.head(nh) = s.h;
    if constexpr (M::kNumInequalities != 0) {
      for (int i = 0, j = nh; i < ng; ++i) {
        if (s.g[i] < 0.0) {
          J.row(j) = s.J_g_x.row(i);
          c[j++] = s.g[i];
        }
      }
    }
    BoundedMatrix<MaxK, MaxK> JJt = J.lazyProduct(J.transpose());
    // Regularization large enough that dependent rows give the least-squares step rather than
    // round-off amplified by 1 / mu.
    const double mu = 1e-9 * std::max(1.0, JJt.diagonal().maxCoeff());
    JJt.diagonal().array() += mu;
    internal::Cholesky<Dynamic, MaxK> chol;
    if (!chol.Compute(JJt)) return M::Point::Constant(s.y.size(), std::nan(""));
    const BoundedVector<MaxK> t = chol.Solve(c);
    return -(J.transpose().lazyProduct(t));
  }

  Options options_;
};

}  // namespace cmc
