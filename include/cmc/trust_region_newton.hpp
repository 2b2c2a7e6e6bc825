// cmc/trust_region_newton.hpp: a superlinear driver for general smooth costs on a CMC or a
// product: trust-region (damped) Newton in tangent coordinates with the Hessian of the
// Lagrangian reduced by the tangent basis, every iterate feasible.
//
//   cmc::TrustRegionNewton<> newton;
//   cmc::Summary s = newton.Solve(problem, Objective{}, &x);     // x0 may be infeasible
//
// Model at x: A = B^T (hess f - sum nu_i hess h_i - sum mu_j hess g_j) B, with the KKT
// multiplier estimates of x (mu >= 0 on the active inequalities from the cone projection of
// -B^T grad f, nu by least squares). For the metric-projection retraction this is the
// Riemannian Hessian, so steps of A converge quadratically near a nondegenerate minimizer.
// The Hessian-vector products hess L B_j are forward differences of the AD gradient of the
// Lagrangian (n gradient evaluations per iterate; relative accuracy ~1e-8, which keeps the
// convergence superlinear to the tolerances used here). A indefinite: the damping grows until
// A + lambda I is positive definite (a Levenberg-Marquardt trust region).
#pragma once

#include <algorithm>
#include <cmath>

#include "cmc/cost.hpp"
#include "cmc/internal/trust_region_core.hpp"
#include "cmc/newton_projection.hpp"

namespace cmc {
namespace internal {

struct LagrangianNewtonModel {
  static constexpr const char* kName = "trust-region-newton";
  static constexpr bool kSemidefinite = false;

  template <class M, class Cost>
  EvalStatus Gradient(const M&, const Cost& cost, const typename M::Point& x,
                      const typename M::Frame&, double* f, typename M::Point* grad) const {
    return EvaluateCostGradient(cost, x, f, grad);
  }

  template <class Cost, class P>
  EvalStatus Decrease(const Cost& cost, const P&, const P& y, double f, double* f_new,
                      double* decrease) const {
    const EvalStatus s = EvaluateCost(cost, y, f_new);
    if (s == EvalStatus::kOk) *decrease = f - *f_new;
    return s;
  }

  // grad of the Lagrangian at y with the frame's multipliers.
  template <class M, class Cost>
  static EvalStatus LagrangianGradient(const M& manifold, const Cost& cost,
                                       const typename M::Frame& frame,
                                       const typename M::Point& y, typename M::Point* out) {
    double f;
    EvalStatus s = EvaluateCostGradient(cost, y, &f, out);
    if (s != EvalStatus::kOk) return s;
    typename M::Point c;
    s = manifold.ConstraintGradientTimesMultipliers(frame, y, &c);
    if (s != EvalStatus::kOk) return s;
    *out -= c;
    return EvalStatus::kOk;
  }

  template <class M, class Cost, class A>
  EvalStatus Hessian(const M& manifold, const Cost& cost, const typename M::Point& x,
                     const typename M::Point& grad, const TrustRegionOptions&,
                     typename M::Frame* frame, A* model, Summary* summary) const {
    using Point = typename M::Point;
    using Tangent = typename M::Tangent;
    const int n = manifold.tangent_size();
    manifold.EstimateEqualityMultipliers(frame, grad);
    Point g0;
    EvalStatus s = LagrangianGradient(manifold, cost, *frame, x, &g0);
    if (s != EvalStatus::kOk) return s;
    model->resize(n, n);
    const double eps = 1.5e-8 * std::max(1.0, x.cwiseAbs().maxCoeff());
    for (int j = 0; j < n; ++j) {
      Tangent e = internal::Zeros<Tangent>(n);
      e[j] = 1.0;
      const Point b = manifold.ToAmbient(*frame, e);
      Point gj;
      // Forward difference; backward where the functors cannot be evaluated ahead (a domain
      // boundary such as sqrt at 0).
      double h = eps;
      s = LagrangianGradient(manifold, cost, *frame, internal::AddScaled(x, h, b), &gj);
      if (s != EvalStatus::kOk) {
        h = -eps;
        s = LagrangianGradient(manifold, cost, *frame, internal::AddScaled(x, h, b), &gj);
      }
      ++summary->gradient_evaluations;
      if (s != EvalStatus::kOk) return s;
      const Tangent column = manifold.ToTangent(*frame, internal::DividedDifference(gj, g0, h));
      for (int i = 0; i < n; ++i) (*model)(i, j) = column[i];
    }
    internal::Symmetrize(model);
    return EvalStatus::kOk;
  }
};

}  // namespace internal

template <class Retraction = NewtonProjection>
using TrustRegionNewton = internal::TrustRegionDriver<internal::LagrangianNewtonModel, Retraction>;

}  // namespace cmc
