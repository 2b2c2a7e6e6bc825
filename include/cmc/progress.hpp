// cmc/progress.hpp: a callback that prints one row per iteration (the progress table).
// Kept out of the core headers so that they do not pull in <ostream>.
// Columns: iteration, cost, cost change, stationarity |Proj_Omega(-B^T grad f)|, |step|,
// alpha|lambda (gradient descent: the line-search step alpha; trust-region drivers: the
// damping lambda after the step), active inequalities, violation, retraction iterations, time.
//
//   solver.Solve(m, cost, &x, cmc::PrintProgress{std::cout});
#pragma once

#include <cstdio>
#include <ostream>

#include "cmc/solver_summary.hpp"

namespace cmc {

struct PrintProgress {
  std::ostream& out;
  void operator()(const IterationSummary& it) const {
    char buf[200];
    if (it.iteration == 0) {
      out << "iter        cost    cost_change      |grad|        |step|  alpha|lambda  active  "
             "violation  r_iter   time_s\n";
    }
    std::snprintf(buf, sizeof buf, "%4d  %14.8e  %10.3e  %10.3e  %10.3e  %10.3e  %6d  %9.2e  %6d  %7.4f\n",
                  it.iteration, it.cost, it.cost_change, it.gradient_norm, it.step_norm,
                  it.step_size, it.num_active, it.max_violation, it.retraction_iterations,
                  it.time_s);
    out << buf;
  }
};

}  // namespace cmc
