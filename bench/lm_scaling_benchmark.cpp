// lm_scaling_benchmark: the cost of one Levenberg-Marquardt iteration on a chain of K
// half-sphere points (K = 10, 100, 1000): a prior on the first point and relative-position
// residuals between neighbours, on Power<HalfSphere, Dynamic>. The dense drivers' step is dense
// (Gauss-Newton matrix n x n, Cholesky, a QP over every inequality), so the time grows roughly
// cubically with K; a sparse, per-component step is planned.
//
//   lm_scaling_benchmark [--benchmark_filter=...]
#include <cmath>

#include <benchmark/benchmark.h>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

namespace {

// r = [x_0 - p; x_{i+1} - x_i - m_i] with m_i the true chord of a great-circle walk.
struct ChainResiduals {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = cmc::Dynamic;
  int points = 0;
  int input_size() const { return 3 * points; }
  int output_size() const { return 3 * points; }
  static cmc::Vector<3> Truth(int i, int k) {
    const double t = 1.2 * i / k;
    return cmc::Vector<3>(std::cos(t), std::sin(t) * 0.8, std::sin(t) * 0.6);
  }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& x, cmc::Vector<cmc::Dynamic, T>& r) const {
    for (int d = 0; d < 3; ++d) r[d] = x[d] - Truth(0, points)[d];
    for (int i = 0; i + 1 < points; ++i) {
      const cmc::Vector<3> m = Truth(i + 1, points) - Truth(i, points);
      for (int d = 0; d < 3; ++d) r[3 + 3 * i + d] = x[3 * (i + 1) + d] - x[3 * i + d] - m[d] * 1.05;
    }
    return true;
  }
};

void BM_lm_iteration(benchmark::State& state) {
  const int k = static_cast<int>(state.range(0));
  const auto hs = cmc_test::MakeHalfSphere();
  const cmc::Power<std::decay_t<decltype(hs)>, cmc::Dynamic> chain{hs, k};
  const cmc::SumOfSquares cost{ChainResiduals{k}};
  cmc::Vector<cmc::Dynamic> x0(3 * k);
  for (int i = 0; i < k; ++i) x0.segment<3>(3 * i) = ChainResiduals::Truth(i, k);
  cmc::LevenbergMarquardt<> lm;
  lm.options.max_iterations = 1;  // one step: linearize, model, QP, retraction, ratio test
  int iterations = 0;
  for (auto _ : state) {
    cmc::Vector<cmc::Dynamic> x = x0;
    const cmc::Summary s = lm.Solve(chain, cost, &x);
    iterations = s.iterations;
    benchmark::DoNotOptimize(x.data());
  }
  state.counters["points"] = k;
  state.counters["tangent_dim"] = chain.tangent_size();
  state.counters["accepted"] = iterations;
}

}  // namespace

BENCHMARK(BM_lm_iteration)->Arg(10)->Arg(100)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_lm_iteration)->Arg(1000)->Unit(benchmark::kMillisecond)->Iterations(1);

BENCHMARK_MAIN();
