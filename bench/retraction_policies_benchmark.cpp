// bench/retraction_policies_benchmark.cpp: the two retraction policies on the same retractions,
//
//   BM_retract/<problem>/newton   cmc::NewtonProjection (exact-Hessian SQP, cmc/newton_projection.hpp)
//   BM_retract/<problem>/slsqp    cmc::SlsqpProjection (NLopt LD_SLSQP + polishing,
//                                 cmc/slsqp_projection.hpp)
//   BM_retract/<problem>/slsqp_raw  the same without the polishing steps (what SLSQP alone gives)
//
// for <problem> = half_sphere and big12 (tests/test_problems.hpp). Each benchmark iteration
// retracts the same fixed set of 16 cases: 4 fixed feasible points (projections of seeded random
// points) x 4 random moderate steps (normal, sigma 0.3 per coordinate, half of them tangent),
// so both policies see identical inputs. Counters (per iteration = per set of 16):
//   failures         retractions that did not return kSuccess (expected 0)
//   inner_per_call   RetractionResult::iterations averaged over the 16 (Newton: SQP iterations;
//                    SLSQP: NLopt evaluations + polishing steps) -- not comparable units
//   max_violation    max(|h|, max(-g, 0)) at the results
//   max_dist_newton  max |y - y_newton| over the 16 (0 for newton itself): the achieved
//                    agreement of the two policies
// Time is per set of 16 retractions.
#include <algorithm>
#include <cstdlib>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>

#include <cmc/cmc.hpp>
#include <cmc/slsqp_projection.hpp>

#include "test_problems.hpp"

namespace {

template <class M>
struct Cases {
  std::vector<typename M::Frame> frames;        // one per case (the frame of its point)
  std::vector<typename M::Point> steps;
  std::vector<typename M::Point> newton;        // Newton's answers, for the distance counter
};

template <class V>
V Normal(int n, std::mt19937& rng, double sigma) {
  std::normal_distribution<double> d(0.0, sigma);
  V v(n);
  for (int i = 0; i < n; ++i) v[i] = d(rng);
  return v;
}

// Fixed inputs: the same seed gives the same 16 cases in every benchmark of one problem.
template <class M>
Cases<M> MakeCases(const M& m, double spread, unsigned seed) {
  Cases<M> c;
  std::mt19937 rng(seed);
  const cmc::NewtonProjection newton;
  std::vector<typename M::Point> points;
  while (points.size() < 4) {
    typename M::Point x;
    if (m.Project(newton, Normal<typename M::Point>(m.ambient_size(), rng, spread), &x).ok())
      points.push_back(x);
  }
  for (const auto& x : points) {
    typename M::Frame frame{};
    if (!cmc::IsUsable(m.Linearize(x, cmc::Tolerances{}, &frame))) std::abort();
    for (int k = 0; k < 4; ++k) {
      typename M::Point v = Normal<typename M::Point>(m.ambient_size(), rng, 0.3);
      if (k % 2 == 0) v = m.ToAmbient(frame, m.ToTangent(frame, v));  // tangent
      typename M::Point y;
      if (!m.Retract(newton, frame, v, &y).ok()) std::abort();
      c.frames.push_back(frame);
      c.steps.push_back(v);
      c.newton.push_back(y);
    }
  }
  return c;
}

template <class M, class Policy>
void RunRetractions(benchmark::State& state, const M& m, const Cases<M>& c,
                    const Policy& policy) {
  const int count = static_cast<int>(c.steps.size());
  std::vector<typename M::Point> y(count, c.newton[0]);
  int failures = 0;
  long inner = 0;
  for (auto _ : state) {
    failures = 0;
    inner = 0;
    for (int i = 0; i < count; ++i) {
      const cmc::RetractionResult r = m.Retract(policy, c.frames[i], c.steps[i], &y[i]);
      failures += r.ok() ? 0 : 1;
      inner += r.iterations;
      benchmark::DoNotOptimize(y[i].data());
    }
    benchmark::ClobberMemory();
  }
  double max_violation = 0.0, max_dist = 0.0;
  for (int i = 0; i < count; ++i) {
    max_violation = std::max(max_violation, m.MaxViolation(y[i]));
    max_dist = std::max(max_dist, (y[i] - c.newton[i]).norm());
  }
  state.counters["failures"] = failures;
  state.counters["inner_per_call"] = static_cast<double>(inner) / count;
  state.counters["max_violation"] = max_violation;
  state.counters["max_dist_newton"] = max_dist;
}

cmc::SlsqpProjection RawSlsqp() {
  cmc::SlsqpProjection p;
  p.mutable_options().polish_steps = 0;
  return p;
}

const auto kHalfSphere = cmc_test::MakeHalfSphere();
const auto kBig12 = cmc_test::MakeBig12();
const auto& HalfSphereCases() {
  static const auto c = MakeCases(kHalfSphere, 1.0, 101);
  return c;
}
const auto& Big12Cases() {
  static const auto c = MakeCases(kBig12, 1.5, 202);
  return c;
}

void BM_retract_half_sphere_newton(benchmark::State& state) {
  RunRetractions(state, kHalfSphere, HalfSphereCases(), cmc::NewtonProjection{});
}
void BM_retract_half_sphere_slsqp(benchmark::State& state) {
  RunRetractions(state, kHalfSphere, HalfSphereCases(), cmc::SlsqpProjection{});
}
void BM_retract_half_sphere_slsqp_raw(benchmark::State& state) {
  RunRetractions(state, kHalfSphere, HalfSphereCases(), RawSlsqp());
}
void BM_retract_big12_newton(benchmark::State& state) {
  RunRetractions(state, kBig12, Big12Cases(), cmc::NewtonProjection{});
}
void BM_retract_big12_slsqp(benchmark::State& state) {
  RunRetractions(state, kBig12, Big12Cases(), cmc::SlsqpProjection{});
}
void BM_retract_big12_slsqp_raw(benchmark::State& state) {
  RunRetractions(state, kBig12, Big12Cases(), RawSlsqp());
}

}  // namespace

BENCHMARK(BM_retract_half_sphere_newton)->Name("BM_retract/half_sphere/newton");
BENCHMARK(BM_retract_half_sphere_slsqp)->Name("BM_retract/half_sphere/slsqp");
BENCHMARK(BM_retract_half_sphere_slsqp_raw)->Name("BM_retract/half_sphere/slsqp_raw");
BENCHMARK(BM_retract_big12_newton)->Name("BM_retract/big12/newton");
BENCHMARK(BM_retract_big12_slsqp)->Name("BM_retract/big12/slsqp");
BENCHMARK(BM_retract_big12_slsqp_raw)->Name("BM_retract/big12/slsqp_raw");

BENCHMARK_MAIN();
