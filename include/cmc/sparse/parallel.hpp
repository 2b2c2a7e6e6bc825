// cmc/sparse/parallel.hpp: the one threading primitive of the sparse path. Work items are
// independent (one component each), each writes only its own outputs, and the caller combines
// them in item order afterwards, so a solve gives bitwise the same answer with any number of
// threads.
//
//   cmc::sparse::ParallelFor(problem.num_components(), num_threads, [&](int c) {
//     statuses[c] = Linearize(problem, c, y[c], tol, &frames[c]);   // touches item c only
//   });
#pragma once

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace cmc::sparse {

/// Runs f(0), ..., f(n - 1) on up to `threads` threads (the calling one included). Each thread
/// takes the next item not yet taken, so a few slow items (a knot whose retraction needs many
/// more iterations than its neighbours) do not leave the other threads idle, as a fixed deal
/// would. threads <= 1 runs them in order on the calling thread. f must not throw.
template <class F>
void ParallelFor(int n, int threads, F&& f) {
  const int t = std::max(1, std::min(threads, n));
  if (t <= 1) {
    for (int i = 0; i < n; ++i) f(i);
    return;
  }
  std::atomic<int> next{0};
  const auto work = [&f, &next, n]() {
    for (int i = next.fetch_add(1, std::memory_order_relaxed); i < n;
         i = next.fetch_add(1, std::memory_order_relaxed))
      f(i);
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  for (int k = 1; k < t; ++k) pool.emplace_back(work);
  work();
  for (std::thread& th : pool) th.join();
}

}  // namespace cmc::sparse
