// bench/fuzz/runner.hpp: runs solves in forked child processes, so that a crash, an abort (an
// Eigen assertion) or a hang of one solve is recorded as such and the run goes on.
#pragma once

#include <functional>
#include <vector>

#include "fuzz.hpp"

namespace fuzz {

struct SolveSpec {
  int case_index;
  Driver driver;
  Policy policy;
};

struct Record {
  Outcome outcome;
  bool done = false;
};

struct RunOptions {
  double time_limit = 10.0;  // wall-clock seconds per solve; beyond it the solve is a hang
  int jobs = 1;              // child processes at a time
  int batch = 30;            // solves per child
  bool no_fork = false;      // solve in this process (for a debugger): a crash ends the run
  bool trace = false;        // print every iterate (the children share stdout)
  bool progress = false;     // a progress count on stderr
};

// The case of a solve, by index; called in the children (and by the parent to describe a
// solve whose child died). Deterministic.
using CaseFn = std::function<Case(int case_index)>;

void RunAll(const RunOptions& opt, const CaseFn& case_of, const std::vector<SolveSpec>& solves,
            std::vector<Record>* records);

}  // namespace fuzz
