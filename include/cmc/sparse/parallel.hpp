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
#include <thread>
#include <vector>

namespace cmc::sparse {

/// Runs f(0), ..., f(n - 1) on up to `threads` threads (the calling one included); items are
/// dealt out round-robin, so neighbouring components (often of similar cost) spread evenly.
/// threads <= 1 runs them in order on the calling thread. f must not throw.
template <class F>
void ParallelFor(int n, int threads, F&& f) {
  const int t = std::max(1, std::min(threads, n));
  if (t <= 1) {
    for (int i = 0; i < n; ++i) f(i);
    return;
  }
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  for (int k = 1; k < t; ++k)
    pool.emplace_back([&f, k, t, n]() {
      for (int i = k; i < n; i += t) f(i);
    });
  for (int i = 0; i < n; i += t) f(i);
  for (std::thread& th : pool) th.join();
}

}  // namespace cmc::sparse
