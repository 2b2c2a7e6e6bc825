// The cost of one cmc::sparse::ParallelFor call on the process's thread pool, against
// starting threads for each call (what ParallelFor did before the pool), for a job of 100
// small items as a solve issues a dozen times per step.
//
//   build/bench/parallel_benchmark --benchmark_min_time=0.5
#include <atomic>
#include <thread>
#include <vector>

#include <benchmark/benchmark.h>

#include <cmc/sparse/parallel.hpp>

namespace {

constexpr int kItems = 100;

// A few hundred nanoseconds of work per item, kept from being optimized away.
double Work(int i) {
  double s = 0.0;
  for (int k = 0; k < 200; ++k) s += 1.0 / (1.0 + i + k);
  return s;
}

void BM_Pool(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  std::vector<double> out(kItems);
  for (auto _ : state) {
    cmc::sparse::ParallelFor(kItems, threads, [&](int i) { out[static_cast<std::size_t>(i)] = Work(i); });
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_Pool)->Arg(1)->Arg(2)->UseRealTime();

// Threads started and joined per call: items taken from a shared counter, as the pool does.
void BM_SpawnPerCall(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  std::vector<double> out(kItems);
  for (auto _ : state) {
    std::atomic<int> next{0};
    const auto drain = [&] {
      for (int i = next++; i < kItems; i = next++) out[static_cast<std::size_t>(i)] = Work(i);
    };
    std::vector<std::thread> helpers;
    for (int t = 1; t < threads; ++t) helpers.emplace_back(drain);
    drain();
    for (std::thread& h : helpers) h.join();
    benchmark::DoNotOptimize(out.data());
  }
}
BENCHMARK(BM_SpawnPerCall)->Arg(2)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
