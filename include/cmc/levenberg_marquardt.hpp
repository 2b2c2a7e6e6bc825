// cmc/levenberg_marquardt.hpp: Levenberg-Marquardt on a CMC or a product of CMCs, for costs
// f = 0.5 |r(x)|^2 (cmc::SumOfSquares): the paper's practical solver, a Gauss-Newton model in
// tangent coordinates with damping, steps that respect the tangent cone, and retraction.
//
//   cmc::LevenbergMarquardt<> lm;                      // Newton-projection retraction
//   lm.options.max_iterations = 50;
//   cmc::Summary s = lm.Solve(chain, cmc::SumOfSquares{Residuals{}}, &x,
//                             cmc::PrintProgress{std::cout});
//
// Model: A = (J_r B)^T (J_r B) - B^T (sum nu_i hess h_i + sum mu_j hess g_j) B with J_r the
// residual Jacobian (AD), B the tangent basis and nu, mu the multiplier estimates: Gauss-Newton
// for the cost plus the constraints' curvature, which a residual that is not zero at the
// solution makes matter (a Riemannian Gauss-Newton model; TrustRegionOptions::
// constraint_curvature turns the second term off). The damped step, ratio test and stopping
// rules are in cmc/internal/trust_region_core.hpp.
#pragma once

#include "cmc/cost.hpp"
#include "cmc/internal/trust_region_core.hpp"
#include "cmc/newton_projection.hpp"

namespace cmc {
namespace internal {

struct GaussNewtonModel {
  static constexpr const char* kName = "levenberg-marquardt";
  // J^T J alone is; the constraint-curvature term (TrustRegionOptions::constraint_curvature)
  // can make the model indefinite across the blocking face, which Convexify handles.
  static constexpr bool kSemidefinite = false;

  template <class M, class Cost>
  EvalStatus Gradient(const M&, const Cost& cost, const typename M::Point& x,
                      const typename M::Frame&, double* f, typename M::Point* grad) const {
    static_assert(IsSumOfSquares<Cost>::value,
                  "cmc: LevenbergMarquardt needs a least-squares cost: pass "
                  "cmc::SumOfSquares{residual_functor} (or use TrustRegionNewton / "
                  "GradientDescent for a general cost)");
    return EvaluateCostGradient(cost, x, f, grad);
  }

  // f(x) - f(y) as 0.5 (r_x - r_y) . (r_x + r_y): free of the cancellation in f(x) - f(y),
  // so the ratio test still works when the decrease is near the round-off of f.
  template <class Cost, class P>
  EvalStatus Decrease(const Cost& cost, const P& x, const P& y, double, double* f_new,
                      double* decrease) const {
    using F = decltype(cost.residual);
    Vector<FunctorTraits<F>::kOutputSize> rx, ry;
    EvalStatus s = Evaluate(cost.residual, x, &rx);
    if (s == EvalStatus::kOk) s = Evaluate(cost.residual, y, &ry);
    if (s != EvalStatus::kOk) return s;
    *f_new = 0.5 * internal::SquaredNorm(ry);
    *decrease = 0.5 * (rx - ry).dot(rx + ry);
    return EvalStatus::kOk;
  }

  template <class M, class Cost, class A>
  EvalStatus Hessian(const M& manifold, const Cost& cost, const typename M::Point& x,
                     const typename M::Point& grad, const TrustRegionOptions& options,
                     typename M::Frame* frame, A* model, Summary* summary) const {
    using F = decltype(cost.residual);
    constexpr int R = FunctorTraits<F>::kOutputSize;
    Vector<R> r;
    Matrix<R, M::kAmbientSize> J;
    const EvalStatus s = EvaluateJacobian(cost.residual, x, &r, &J);
    if (s != EvalStatus::kOk) return s;
    // J B, one residual row at a time through the (block-diagonal) basis.
    Matrix<R, M::kTangentSize> JB(J.rows(), manifold.tangent_size());
    for (int i = 0; i < J.rows(); ++i) {
      const typename M::Point row = J.row(i).transpose();
      JB.row(i) = manifold.ToTangent(*frame, row).transpose();
    }
    *model = JB.transpose() * JB;  // a real matrix product: JB is large for long chains
    if (!options.constraint_curvature || manifold.num_equalities() + manifold.num_inequalities() == 0)
      return EvalStatus::kOk;
    manifold.EstimateEqualityMultipliers(frame, grad);
    return manifold.SubtractConstraintCurvature(*frame, x, 0, model, &summary->gradient_evaluations);
  }
};

}  // namespace internal

template <class Retraction = NewtonProjection>
using LevenbergMarquardt = internal::TrustRegionDriver<internal::GaussNewtonModel, Retraction>;

}  // namespace cmc
