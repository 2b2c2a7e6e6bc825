// cmc/sparse/parallel.hpp: the one threading primitive of the sparse path. Work items are
// independent (a component, a chunk of costs, a block of the model), each writes only its own
// outputs, and the caller combines them in item order afterwards, so a solve gives bitwise the
// same answer with any number of threads.
//
//   cmc::sparse::ParallelFor(problem.num_components(), num_threads, [&](int c) {
//     statuses[c] = Linearize(problem, c, y[c], tol, &frames[c]);   // touches item c only
//   });
#pragma once

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <exception>
#include <mutex>
#include <memory>
#include <thread>
#include <vector>

#if defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#endif

namespace cmc::sparse {
namespace internal {

// The worker threads behind ParallelFor, started on first use and kept for the process: a
// solve calls ParallelFor a dozen times per step, and starting threads for each call cost more
// than the work on a small problem (bench/parallel_benchmark: 26 us per call of 100 tiny items
// on 2 threads, 58 us with threads started per call).
// One job at a time; a second caller that finds the pool busy, or a job's own items calling
// ParallelFor, run their items on the calling thread (only the speed differs, never a result).
// An item that throws (a user's functor, bad_alloc) stops the job: the items not yet taken are
// skipped, the helpers finish theirs, and the first exception is rethrown on the caller, as a
// serial loop would throw it. A child process made by fork() has none of the pool's threads:
// there ParallelFor runs on the calling thread, and the pool is left alone at exit.
class WorkerPool {
 public:
  static WorkerPool& Instance() {
    static WorkerPool pool;
    return pool;
  }
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;
  ~WorkerPool() {
    if (Process() != owner_) {  // a forked child: its copies of the threads do not exist
      (void)workers_.release();
      return;
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    for (std::thread& t : *workers_) t.join();
  }

  // Runs item(0), ..., item(n - 1) on the calling thread and up to `helpers` pool threads;
  // false (nothing run) when the pool is busy or the caller is inside a job.
  template <class F>
  bool Run(int n, int helpers, F& item) {
    if (inside_ || Process() != owner_ || !busy_.try_lock()) return false;
    std::unique_lock<std::mutex> job(busy_, std::adopt_lock);
    struct Inside {  // this thread's items run any ParallelFor of their own inline
      Inside() { inside_ = true; }
      ~Inside() { inside_ = false; }
    } inside;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      while (static_cast<int>(workers_->size()) < helpers) {
        const int index = static_cast<int>(workers_->size());
        workers_->emplace_back([this, index] { Work(index); });
      }
      call_ = [](void* f, int i) { (*static_cast<F*>(f))(i); };
      context_ = const_cast<void*>(static_cast<const void*>(&item));
      size_ = n;
      next_.store(0, std::memory_order_relaxed);
      helpers_ = helpers;
      running_ = helpers;
      error_ = nullptr;
      ++generation_;
    }
    wake_.notify_all();
    Drain();
    std::exception_ptr error;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      done_.wait(lock, [this] { return running_ == 0; });
      error = error_;
      error_ = nullptr;
    }
    if (error) std::rethrow_exception(error);
    return true;
  }

 private:
  WorkerPool() = default;

  static long Process() {
#if defined(__unix__) || defined(__APPLE__)
    return static_cast<long>(::getpid());
#else
    return 0;
#endif
  }

  // Set on the pool's threads and on a caller during its job.
  static inline thread_local bool inside_ = false;

  void Drain() {
    try {
      for (int i = next_.fetch_add(1, std::memory_order_relaxed); i < size_;
           i = next_.fetch_add(1, std::memory_order_relaxed))
        call_(context_, i);
    } catch (...) {
      next_.store(size_, std::memory_order_relaxed);  // no more items for anyone
      std::lock_guard<std::mutex> lock(mutex_);
      if (!error_) error_ = std::current_exception();
    }
  }

  void Work(int index) {
    inside_ = true;
    std::size_t seen = 0;
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      wake_.wait(lock, [&] { return stop_ || generation_ != seen; });
      if (stop_) return;
      seen = generation_;
      if (index >= helpers_) continue;  // this job wants fewer threads
      lock.unlock();
      Drain();
      lock.lock();
      if (--running_ == 0) done_.notify_one();
    }
  }

  std::mutex busy_;   // held by the caller for the whole job
  std::mutex mutex_;  // guards the job's fields below and the workers' state
  std::condition_variable wake_, done_;
  // On the heap, so that a forked child can leave its (threadless) copies undestroyed.
  std::unique_ptr<std::vector<std::thread>> workers_ =
      std::make_unique<std::vector<std::thread>>();
  long owner_ = Process();  // the process that owns the threads
  void (*call_)(void*, int) = nullptr;
  void* context_ = nullptr;
  int size_ = 0, helpers_ = 0, running_ = 0;
  std::size_t generation_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;  // the job's first exception
  std::atomic<int> next_{0};
};

}  // namespace internal

/// Runs f(0), ..., f(n - 1) on up to `threads` threads (the calling one included). Each thread
/// takes the next item not yet taken, so a few slow items (a knot whose retraction needs many
/// more iterations than its neighbours) do not leave the other threads idle, as a fixed deal
/// would. threads <= 1 runs them in order on the calling thread. If f throws, the first
/// exception reaches the caller once the other threads have finished their items.
template <class F>
void ParallelFor(int n, int threads, F&& f) {
  const int t = std::max(1, std::min(threads, n));
  if (t > 1 && internal::WorkerPool::Instance().Run(n, t - 1, f)) return;
  for (int i = 0; i < n; ++i) f(i);
}

}  // namespace cmc::sparse
