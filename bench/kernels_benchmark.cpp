// bench/kernels_benchmark.cpp: microbenchmarks of the four cmc kernels, each on the half-sphere
// and on the 12-dimensional CMC of tests/test_problems.hpp, in a fixed-size and a Dynamic-size
// (cmc::AsDynamic) variant whose benchmark names differ only in the word fixed / dynamic:
//
//   BM_jacobians/<problem>/<fixed|dynamic>       the AD constraint Jacobians alone at that
//                                                corner (the first part of Linearize)
//   BM_tangent_space/<problem>/<fixed|dynamic>   Linearize at a corner (AD Jacobians, active
//                                                set, orthonormal basis, cone)
//   BM_cone_projection/<problem>/<...>           ProjectOntoCone of -B^T grad f at that corner,
//                                                cold-started, so the QP adds constraints
//   BM_retraction/<problem>/<...>                Retract (NewtonProjection) from that corner along
//                                                a tangent step that leaves the set through the
//                                                active boundaries
//   BM_gradient_descent/<problem>/<...>          GradientDescent<>{}.Solve from a fixed start
//
// Both variants of a kernel start from the same numbers and do the same work (the counters,
// e.g. retraction or QP iterations, are reported so that this can be checked); every timed
// call sees the same inputs. bench/fixed_vs_dynamic.py prints the dynamic / fixed time ratios.
#include <cmath>
#include <string>

#include <benchmark/benchmark.h>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

namespace {

using cmc::Vector;

// ---- the half-sphere: |x| = 1, z >= 0 ----
struct HalfSphere {
  static constexpr int N = 3;
  static auto MakeFixed() { return cmc_test::MakeHalfSphere(); }
  static auto MakeDynamic() { return cmc_test::MakeHalfSphereDynamic(); }
  using Cost = cmc_test::PotentialEnergy;  // 0.5 |x - (0, -2, -1)|^2: minimizer (0, -1, 0)
  // On the equator: z >= 0 active; -grad f points below it, so the cone QP is not trivial.
  static Vector<N> Corner() { return Vector<N>(1.0, 0.0, 0.0); }
  // Tangent at the corner, pointing down through z = 0.
  static Vector<N> RetractionDirection() { return Vector<N>(0.0, 0.3, -0.5); }
  static Vector<N> Start() { return Vector<N>(0.6, 0.0, 0.8); }
  static constexpr int kExpectedActive = 1;
};

// ---- Big12: 12 variables, 3 equalities, 4 inequalities (tangent dimension 9) ----
struct Big12 {
  static constexpr int N = 12;
  static auto MakeFixed() { return cmc_test::MakeBig12(); }
  static auto MakeDynamic() { return cmc_test::MakeBig12Dynamic(); }
  using Cost = cmc_test::Big12Pull;
  // Exactly feasible, all four inequalities active: x3 = -1, x4^2 + x5^2 = 4, x6 = 0.2 x7^2 - 2,
  // x8 + ... + x11 = 3 (and |x|^2 = 12, sum = 2, x0 x1 + x2 = 0.5).
  static Vector<N> Corner() {
    Vector<N> x;
    x << 0.0, -0.5, 0.5, -1.0, 2.0, 0.0, -2.0, 0.0, 1.0, 1.0, 0.5, 0.5;
    return x;
  }
  // Toward the target: projected onto the tangent space it leaves through the boundaries.
  static Vector<N> RetractionDirection() { return cmc_test::Big12Pull::Target() - Corner(); }
  static Vector<N> Start() { return cmc_test::Big12InteriorStart(); }
  static constexpr int kExpectedActive = 4;
};

// One problem in one size variant.
template <class P, bool kDynamic>
struct Variant {
  static auto Make() {
    if constexpr (kDynamic) {
      return P::MakeDynamic();
    } else {
      return P::MakeFixed();
    }
  }
  static auto MakeCost() {
    if constexpr (kDynamic) {
      return cmc_test::DynamicCost<typename P::Cost>{};
    } else {
      return typename P::Cost{};
    }
  }
  using M = decltype(Make());
  using Point = typename M::Point;
  using Tangent = typename M::Tangent;
  using Frame = typename M::Frame;
  static Point ToPoint(const Vector<P::N>& p) { return Point(p); }
};

// Linearizes m at the problem's corner and checks the expected activity.
template <class V, class P>
bool CornerFrame(benchmark::State& state, const typename V::M& m, typename V::Frame* frame) {
  const cmc::FrameStatus s = m.Linearize(V::ToPoint(P::Corner()), cmc::Tolerances{}, frame);
  if (s != cmc::FrameStatus::kOk) {
    state.SkipWithError((std::string("Linearize failed: ") + cmc::ToString(s)).c_str());
    return false;
  }
  if (frame->active.size() != P::kExpectedActive) {
    state.SkipWithError("unexpected active set at the corner");
    return false;
  }
  return true;
}

// ---- 0. the AD constraint Jacobians that Linearize starts with ----
template <class P, bool kDynamic>
void BM_Jacobians(benchmark::State& state) {
  using V = Variant<P, kDynamic>;
  const auto m = V::Make();
  using M = typename V::M;
  const typename V::Point x = V::ToPoint(P::Corner());
  typename M::EqualityValues h;
  typename M::InequalityValues g;
  typename M::EqualityJacobian J_h_x;
  typename M::InequalityJacobian J_g_x;
  cmc::EvalStatus status = cmc::EvalStatus::kOk;
  for (auto _ : state) {
    benchmark::DoNotOptimize(x);
    status = m.EvaluateJacobians(x, &h, &g, &J_h_x, &J_g_x);
    benchmark::DoNotOptimize(status);
    benchmark::DoNotOptimize(J_h_x.data());
    benchmark::DoNotOptimize(J_g_x.data());
    benchmark::ClobberMemory();
  }
  if (status != cmc::EvalStatus::kOk) state.SkipWithError("Jacobians failed");
}

// ---- 1. tangent space: Linearize ----
template <class P, bool kDynamic>
void BM_TangentSpace(benchmark::State& state) {
  using V = Variant<P, kDynamic>;
  const auto m = V::Make();
  const typename V::Point x = V::ToPoint(P::Corner());
  const cmc::Tolerances tol;
  // The frame lives across calls, as in a solver (its buffers are sized by the first call). It
  // is completely rewritten by every call; the cone warm start it carries stays all-false.
  typename V::Frame frame{};
  if (!CornerFrame<V, P>(state, m, &frame)) return;
  cmc::FrameStatus status = cmc::FrameStatus::kOk;
  for (auto _ : state) {
    benchmark::DoNotOptimize(x);
    status = m.Linearize(x, tol, &frame);
    benchmark::DoNotOptimize(status);
    benchmark::DoNotOptimize(frame.basis.data());
    benchmark::DoNotOptimize(frame.cone.data());
    benchmark::ClobberMemory();
  }
  if (status != cmc::FrameStatus::kOk) state.SkipWithError("Linearize failed in the loop");
  state.counters["active"] = static_cast<double>(frame.active.size());
  state.counters["tangent_dim"] = static_cast<double>(frame.basis.cols());
}

// ---- 2. cone projection: ProjectOntoCone(-B^T grad f) at the corner ----
template <class P, bool kDynamic>
void BM_ConeProjection(benchmark::State& state) {
  using V = Variant<P, kDynamic>;
  const auto m = V::Make();
  const auto cost = V::MakeCost();
  typename V::Frame frame{};
  if (!CornerFrame<V, P>(state, m, &frame)) return;
  double f = 0.0;
  typename V::Point grad;
  if (cmc::EvaluateCostGradient(cost, frame.x, &f, &grad) != cmc::EvalStatus::kOk) {
    state.SkipWithError("cost gradient failed");
    return;
  }
  const typename V::Tangent d = -m.ToTangent(frame, grad);
  typename V::Tangent theta = d;
  const int na = static_cast<int>(frame.active.size());
  cmc::QpInfo info;
  for (auto _ : state) {
    // Cold start every call: the QP has to find the constraints with positive multipliers.
    frame.cone_working_set.setConstant(na, false);
    benchmark::DoNotOptimize(d);
    info = m.ProjectOntoCone(&frame, d, &theta);
    benchmark::DoNotOptimize(info);
    benchmark::DoNotOptimize(theta.data());
    benchmark::ClobberMemory();
  }
  if (info.status != cmc::QpStatus::kSolved) state.SkipWithError("cone QP not solved");
  int positive = 0;
  for (int k = 0; k < na; ++k) positive += frame.cone_working_set[k] ? 1 : 0;
  state.counters["active"] = na;
  state.counters["qp_iterations"] = info.iterations;
  state.counters["positive_multipliers"] = positive;
}

// ---- 3. retraction: NewtonProjection from the corner along v = s B B^T w, |v| = kStepNorm ----
constexpr double kStepNorm = 0.5;

template <class P, bool kDynamic>
void BM_Retraction(benchmark::State& state) {
  using V = Variant<P, kDynamic>;
  const auto m = V::Make();
  typename V::Frame frame{};
  if (!CornerFrame<V, P>(state, m, &frame)) return;
  typename V::Point v = m.ToAmbient(
      frame, typename V::Tangent(m.ToTangent(frame, V::ToPoint(P::RetractionDirection()))));
  v *= kStepNorm / v.norm();
  // The step must leave the set (first order: some active constraint is pushed negative).
  const double outside = -m.MaxViolation(typename V::Point(frame.x + v));
  const cmc::NewtonProjection policy;
  typename V::Point y = frame.x;
  cmc::RetractionResult r;
  for (auto _ : state) {
    benchmark::DoNotOptimize(v);
    r = m.Retract(policy, frame, v, &y);
    benchmark::DoNotOptimize(r);
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  if (!r.ok()) {
    state.SkipWithError((std::string("retraction failed: ") + cmc::ToString(r.status)).c_str());
    return;
  }
  typename V::Frame at_y{};
  m.Linearize(y, cmc::Tolerances{}, &at_y);
  state.counters["step_norm"] = v.norm();
  state.counters["violation_before"] = -outside;
  state.counters["retraction_iterations"] = r.iterations;
  state.counters["active_after"] = static_cast<double>(at_y.active.size());
}

// ---- 4. a whole gradient-descent solve from a fixed start ----
template <class P, bool kDynamic>
void BM_GradientDescent(benchmark::State& state) {
  using V = Variant<P, kDynamic>;
  const auto m = V::Make();
  const auto cost = V::MakeCost();
  const cmc::GradientDescent<> solver{};
  const typename V::Point x0 = V::ToPoint(P::Start());
  typename V::Point x = x0;
  cmc::Summary summary;
  for (auto _ : state) {
    x = x0;  // same start every call
    summary = solver.Solve(m, cost, &x);
    benchmark::DoNotOptimize(summary.iterations);
    benchmark::DoNotOptimize(x.data());
    benchmark::ClobberMemory();
  }
  if (!summary.IsSolutionUsable()) {
    state.SkipWithError(("solve failed: " + summary.message).c_str());
    return;
  }
  state.counters["iterations"] = summary.iterations;
  state.counters["retractions"] = summary.retractions;
  state.counters["gradient_evaluations"] = summary.gradient_evaluations;
  state.counters["active_final"] = static_cast<double>(summary.active_set.size());
  state.counters["converged"] = summary.converged() ? 1 : 0;
  state.counters["final_cost"] = summary.final_cost;
}

// Registers kernel K for problem P as "BM_<kernel>/<problem>/fixed" and ".../dynamic".
#define CMC_KERNEL_BENCHMARKS(Fn, kernel)                                                  \
  BENCHMARK_TEMPLATE(Fn, HalfSphere, false)->Name("BM_" kernel "/half_sphere/fixed");     \
  BENCHMARK_TEMPLATE(Fn, HalfSphere, true)->Name("BM_" kernel "/half_sphere/dynamic");    \
  BENCHMARK_TEMPLATE(Fn, Big12, false)->Name("BM_" kernel "/big12/fixed");                \
  BENCHMARK_TEMPLATE(Fn, Big12, true)->Name("BM_" kernel "/big12/dynamic")

CMC_KERNEL_BENCHMARKS(BM_Jacobians, "jacobians");
CMC_KERNEL_BENCHMARKS(BM_TangentSpace, "tangent_space");
CMC_KERNEL_BENCHMARKS(BM_ConeProjection, "cone_projection");
CMC_KERNEL_BENCHMARKS(BM_Retraction, "retraction");
CMC_KERNEL_BENCHMARKS(BM_GradientDescent, "gradient_descent");

}  // namespace

BENCHMARK_MAIN();
