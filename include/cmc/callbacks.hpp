// cmc/callbacks.hpp: per-iteration hooks, passed to Solve as a trailing variadic pack.
//
//   std::vector<cmc::Vector<3>> trajectory;
//   solver.Solve(m, cost, &x,
//                cmc::PrintProgress{std::cout},                       // cmc/progress.hpp
//                [&](const cmc::IterationSummary&, const cmc::Vector<3>& xi) {
//                  trajectory.push_back(xi);                          // void: keep going
//                },
//                [](const cmc::IterationSummary& it) { return it.cost > 1e-3; });  // false: stop
//
// A callback takes (const IterationSummary&) or (const IterationSummary&, const Point&) and
// returns void or bool. It is called for the feasible start (iteration 0) and after every
// accepted step, with the feasible iterate.
#pragma once

#include <type_traits>

#include "cmc/solver_summary.hpp"

namespace cmc::internal {

template <class Cb, class P>
bool InvokeCallback(Cb& cb, const IterationSummary& it, const P& x) {
  if constexpr (std::is_invocable_v<Cb&, const IterationSummary&, const P&>) {
    using R = std::invoke_result_t<Cb&, const IterationSummary&, const P&>;
    if constexpr (std::is_same_v<R, void>) {
      cb(it, x);
      return true;
    } else {
      return static_cast<bool>(cb(it, x));
    }
  } else if constexpr (std::is_invocable_v<Cb&, const IterationSummary&>) {
    using R = std::invoke_result_t<Cb&, const IterationSummary&>;
    if constexpr (std::is_same_v<R, void>) {
      cb(it);
      return true;
    } else {
      return static_cast<bool>(cb(it));
    }
  } else {
    static_assert(std::is_invocable_v<Cb&, const IterationSummary&>,
                  "cmc: a callback must be callable as cb(const cmc::IterationSummary&) or "
                  "cb(const cmc::IterationSummary&, const Point& x), returning void or bool");
    return true;
  }
}

template <class P, class... Cbs>
bool InvokeCallbacks(const IterationSummary& it, const P& x, Cbs&... cbs) {
  bool keep_going = true;
  ((keep_going = InvokeCallback(cbs, it, x) && keep_going), ...);
  return keep_going;
}

}  // namespace cmc::internal
