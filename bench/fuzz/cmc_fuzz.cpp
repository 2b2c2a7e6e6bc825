// cmc_fuzz: a fuzz harness for cmc's drivers. It generates random problems from several
// families (convex ones with a known optimum, spheres with cuts, redundant rows, inequalities
// tangent to the equality set, corners with more active rows than dimensions, empty sets,
// failing functors, badly scaled data), runs every driver (GradientDescent,
// LevenbergMarquardt, TrustRegionNewton) with every retraction policy (NewtonProjection, and
// SlsqpProjection when NLopt is found) from random starts, and checks each solve with its own
// evaluation of the constraints: crashes, exceptions, hangs, infeasible iterates, "usable"
// infeasible answers, convergence on empty sets and wrong optima on convex families.
// Solves run in forked children, so a crash, an Eigen assertion or a hang is a count in the
// table rather than the end of the run. Deterministic for a given seed. See docs/fuzz.md.
//
//   cmc_fuzz --solves 10000 --seed 1             # the table; exit 1 when anything failed
//   cmc_fuzz --solves 600 --family empty --driver lm --policy newton --verbose
//   cmc_fuzz --replay corner:1000303             # one case, every driver and policy, traced
//   cmc_fuzz --replay corner:1000303 --driver gd --policy newton --minimize
//   cmc_fuzz --list                              # the families
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <tuple>
#include <vector>

#include "fuzz.hpp"
#include "runner.hpp"

namespace fuzz {

bool HaveSlsqp() {
#ifdef CMC_FUZZ_HAVE_NLOPT
  return true;
#else
  return false;
#endif
}

Outcome RunSolve(const Case& c, Driver d, Policy p, bool trace) {
#ifdef CMC_FUZZ_HAVE_NLOPT
  if (p == Policy::kSlsqp) return RunSolveSlsqp(c, d, trace);
#endif
  (void)p;
  return RunSolveNewton(c, d, trace);
}

namespace {

struct Options {
  long solves = 10000;
  std::uint64_t seed = 1;
  std::vector<int> families;
  std::vector<Driver> drivers;
  std::vector<Policy> policies;
  std::vector<std::string> show;  // statuses whose solves are listed
  bool verbose = false;
  bool list = false;
  bool minimize = false;
  std::string replay;  // family:caseseed
  RunOptions run;
};

void Usage(FILE* out) {
  std::fprintf(
      out,
      "usage: cmc_fuzz [--solves N] [--seed S] [--time-limit SECONDS] [--family NAME]...\n"
      "                [--driver gd|lm|trn]... [--policy newton|slsqp]... [--verbose]\n"
      "                [--show STATUS]... [--jobs J] [--batch B] [--no-fork] [--list]\n"
      "                [--replay FAMILY:CASESEED [--minimize]]\n"
      "  --solves N       solves in all (cases x drivers x policies), default 10000\n"
      "  --seed S         run seed, default 1; case k of the run has case seed S*1000000+k\n"
      "  --time-limit T   wall-clock seconds per solve before it counts as a hang, default 10\n"
      "  --family NAME    only these families (repeatable; --list shows them)\n"
      "  --driver, --policy  only these (repeatable)\n"
      "  --verbose        print every failing solve with its message and violations\n"
      "  --show STATUS    also list the solves that ended with STATUS (e.g. QP_FAILED; ROUNDOFF:\n"
      "                   those that passed a point only within the round-off allowance)\n"
      "  --jobs J         child processes at a time, default 1\n"
      "  --batch B        solves per child process, default 30\n"
      "  --no-fork        solve in this process (to run under a debugger)\n"
      "  --replay F:S     rerun case seed S of family F, traced, with its formulas\n"
      "  --minimize       with --replay and one driver and policy: drop rows while the\n"
      "                   crash / exception / hang / infeasible iterate / false usable stays\n");
}

bool ParseDriver(const std::string& s, Driver* d) {
  if (s == "gd" || s == "gradient_descent") {
    *d = Driver::kGradientDescent;
  } else if (s == "lm" || s == "levenberg_marquardt") {
    *d = Driver::kLevenbergMarquardt;
  } else if (s == "trn" || s == "trust_region_newton") {
    *d = Driver::kTrustRegionNewton;
  } else {
    return false;
  }
  return true;
}

bool ParseOptions(int argc, char** argv, Options* o) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const char* v = nullptr;
    auto value = [&]() {
      if (i + 1 >= argc) return false;
      v = argv[++i];
      return true;
    };
    char* end = nullptr;
    if (a == "--solves" && value()) {
      o->solves = std::strtol(v, &end, 10);
      if (*end || o->solves < 1) return false;
    } else if (a == "--seed" && value()) {
      o->seed = std::strtoull(v, &end, 10);
      if (*end) return false;
    } else if (a == "--time-limit" && value()) {
      o->run.time_limit = std::strtod(v, &end);
      if (*end || !(o->run.time_limit > 0.0)) return false;
    } else if (a == "--family" && value()) {
      const int f = FindFamily(v);
      if (f < 0) {
        std::fprintf(stderr, "cmc_fuzz: unknown family '%s' (see --list)\n", v);
        return false;
      }
      o->families.push_back(f);
    } else if (a == "--driver" && value()) {
      Driver d;
      if (!ParseDriver(v, &d)) return false;
      o->drivers.push_back(d);
    } else if (a == "--policy" && value()) {
      const std::string p = v;
      if (p == "newton") {
        o->policies.push_back(Policy::kNewton);
      } else if (p == "slsqp" && HaveSlsqp()) {
        o->policies.push_back(Policy::kSlsqp);
      } else {
        if (p == "slsqp") std::fprintf(stderr, "cmc_fuzz: built without NLopt: no slsqp\n");
        return false;
      }
    } else if (a == "--show" && value()) {
      o->show.push_back(v);
    } else if (a == "--jobs" && value()) {
      o->run.jobs = static_cast<int>(std::strtol(v, &end, 10));
      if (*end || o->run.jobs < 1) return false;
    } else if (a == "--batch" && value()) {
      o->run.batch = static_cast<int>(std::strtol(v, &end, 10));
      if (*end || o->run.batch < 1) return false;
    } else if (a == "--replay" && value()) {
      o->replay = v;
    } else if (a == "--no-fork") {
      o->run.no_fork = true;
    } else if (a == "--minimize") {
      o->minimize = true;
    } else if (a == "--verbose") {
      o->verbose = true;
    } else if (a == "--list") {
      o->list = true;
    } else if (a == "--help" || a == "-h") {
      Usage(stdout);
      std::exit(0);
    } else {
      return false;
    }
  }
  if (o->families.empty())
    for (int f = 0; f < static_cast<int>(Families().size()); ++f) o->families.push_back(f);
  if (o->drivers.empty())
    o->drivers = {Driver::kGradientDescent, Driver::kLevenbergMarquardt,
                  Driver::kTrustRegionNewton};
  if (o->policies.empty()) {
    o->policies.push_back(Policy::kNewton);
    if (HaveSlsqp()) o->policies.push_back(Policy::kSlsqp);
  }
  return !o->minimize || !o->replay.empty();
}

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string Kinds(unsigned failures) {
  std::string s;
  for (int b = 0; b < kNumFailureKinds; ++b)
    if (failures & (1u << b)) s += std::string(s.empty() ? "" : "+") + FailureName(b);
  return s;
}

std::string ShortStatus(const std::string& name) {
  static const std::map<std::string, std::string> kShort = {
      {"CONVERGENCE", "CONV"},         {"FUNCTION_TOLERANCE", "FTOL"},
      {"MAX_ITERATIONS", "MAXIT"},     {"LINE_SEARCH_FAILED", "LSFAIL"},
      {"DEGENERATE_ACTIVE_SET", "DEGEN"}, {"INFEASIBLE_START", "ISTART"},
      {"EVALUATION_FAILED", "EVAL"},   {"RANK_DEFICIENT", "RANK"},
      {"QP_FAILED", "QPFAIL"},         {"INVALID_INPUT", "INVAL"},
      {"USER_STOP", "USER"}};
  const auto it = kShort.find(name);
  return it != kShort.end() ? it->second : name.substr(0, 6);
}

// ---- the main table: family x driver/policy ----
struct Cell {
  long runs = 0, converged = 0, usable = 0;
  long failures[kNumFailureKinds] = {};
  long start_refused = 0, x_moved = 0, ftol_off = 0;
  void Add(const Outcome& o) {
    ++runs;
    converged += o.converged;
    usable += o.usable;
    for (int b = 0; b < kNumFailureKinds; ++b) failures[b] += (o.failures >> b) & 1u;
    start_refused += o.start_refused;
    x_moved += o.x_moved_on_infeasible_start;
    ftol_off += o.ftol_off;
  }
  void Add(const Cell& c) {
    runs += c.runs;
    converged += c.converged;
    usable += c.usable;
    for (int b = 0; b < kNumFailureKinds; ++b) failures[b] += c.failures[b];
    start_refused += c.start_refused;
    x_moved += c.x_moved;
    ftol_off += c.ftol_off;
  }
};

void PrintHeader() {
  std::printf("%-18s %-10s %6s %6s %6s | %5s %5s %5s %6s %6s %6s %6s | %6s %6s %6s\n", "family",
              "driver", "runs", "conv", "usable", "crash", "exc", "hang", "infeas", "f_usab",
              "f_conv", "wr_opt", "istart", "ftol_o", "xmoved");
}
void PrintRow(const char* family, const char* combo, const Cell& c) {
  std::printf(
      "%-18s %-10s %6ld %6ld %6ld | %5ld %5ld %5ld %6ld %6ld %6ld %6ld | %6ld %6ld %6ld\n", family,
      combo, c.runs, c.converged, c.usable, c.failures[0], c.failures[1], c.failures[2],
      c.failures[3], c.failures[4], c.failures[5], c.failures[6], c.start_refused, c.ftol_off,
      c.x_moved);
}

struct Run {
  std::vector<std::pair<int, std::uint64_t>> cases;  // family, case seed
  std::vector<SolveSpec> solves;
  std::vector<Record> records;
};

void PrintSolveLine(const char* tag, const Run& run, std::size_t i, bool details) {
  const Outcome& o = run.records[i].outcome;
  const SolveSpec& s = run.solves[i];
  const auto& cs = run.cases[s.case_index];
  char combo[32], replay[64];
  std::snprintf(combo, sizeof combo, "%s/%s", ToString(s.driver), ToString(s.policy));
  std::snprintf(replay, sizeof replay, "%s:%llu", Families()[cs.first].name,
                static_cast<unsigned long long>(cs.second));
  std::printf("%s %-28s %-26s %-10s %-18s start %-10s [%s%s]\n", tag,
              o.failures ? Kinds(o.failures).c_str() : "", replay, combo, o.status_name,
              ToString(static_cast<StartKind>(o.start_kind)), o.variant,
              o.padded ? ", padded" : "");
  if (!details) return;
  std::printf("     message: %s\n", o.message[0] ? o.message : "(none)");
  if (o.detail[0]) std::printf("     detail: %s\n", o.detail);
  if (!(o.failures & (kCrash | kHang | kException)))
    std::printf("     iterates %d, worst #%d own violation %.3g; returned x violation %.3g (raw "
                "%.3g), usable %d, converged %d; cost %.12g, expected %.12g\n",
                o.iterates, o.worst_iterate, o.worst_iterate_violation, o.returned_violation,
                o.returned_raw_violation, o.usable, o.converged, o.cost, o.expected_cost);
  std::printf("     rerun: cmc_fuzz --replay %s --driver %s --policy %s\n", replay,
              ToString(s.driver), ToString(s.policy));
}

// Prints the failures, the tables and the distinct failures; returns the failing solves.
long Report(const Options& opt, const Run& run, bool replay) {
  long failing = 0;
  // (family, kinds, driver/policy, status) -> count, first case
  std::map<std::tuple<std::string, unsigned, std::string, std::string>, std::pair<long, std::string>>
      signatures;
  for (std::size_t i = 0; i < run.solves.size(); ++i) {
    const Outcome& o = run.records[i].outcome;
    if (!run.records[i].done) continue;
    bool shown = false;
    for (const std::string& st : opt.show)
      shown = shown || st == o.status_name || st == ShortStatus(o.status_name) ||
              (st == "ROUNDOFF" && o.roundoff_only);
    if (o.failures == 0) {
      if (shown) PrintSolveLine("SHOW", run, i, opt.verbose);
      continue;
    }
    ++failing;
    PrintSolveLine("FAIL", run, i, opt.verbose || replay);
    const SolveSpec& s = run.solves[i];
    const auto& cs = run.cases[s.case_index];
    char combo[32], first[64];
    std::snprintf(combo, sizeof combo, "%s/%s", ToString(s.driver), ToString(s.policy));
    std::snprintf(first, sizeof first, "%s:%llu", Families()[cs.first].name,
                  static_cast<unsigned long long>(cs.second));
    auto& sig = signatures[{Families()[cs.first].name, o.failures, combo, o.status_name}];
    if (sig.first++ == 0) sig.second = first;
  }

  const int nf = static_cast<int>(Families().size());
  std::vector<Cell> cells(static_cast<std::size_t>(nf) * kNumDrivers * kNumPolicies);
  auto cell = [&](int f, Driver d, Policy p) -> Cell& {
    return cells[(static_cast<std::size_t>(f) * kNumDrivers + static_cast<int>(d)) * kNumPolicies +
                 static_cast<int>(p)];
  };
  for (std::size_t i = 0; i < run.solves.size(); ++i)
    if (run.records[i].done) {
      const SolveSpec& s = run.solves[i];
      cell(run.cases[s.case_index].first, s.driver, s.policy).Add(run.records[i].outcome);
    }
  std::vector<int> fams;
  for (const auto& c : run.cases) fams.push_back(c.first);
  std::sort(fams.begin(), fams.end());
  fams.erase(std::unique(fams.begin(), fams.end()), fams.end());
  std::printf("\n");
  PrintHeader();
  Cell total;
  for (int f : fams)
    for (Driver d : opt.drivers)
      for (Policy p : opt.policies) {
        char combo[32];
        std::snprintf(combo, sizeof combo, "%s/%s", ToString(d), ToString(p));
        PrintRow(Families()[f].name, combo, cell(f, d, p));
        total.Add(cell(f, d, p));
      }
  PrintRow("TOTAL", "", total);
  std::printf(
      "\nconv: converged(); usable: IsSolutionUsable(). Failures: crash (signal), exc(eption), "
      "hang,\ninfeas(ible iterate passed to the callback), f_usab(le at an infeasible x), "
      "f_conv(erged or usable\non an empty set), wr_opt (converged off the known optimum). "
      "Not failures: istart = INFEASIBLE_START\nfrom a finite start on a nonempty set with sound "
      "functors, ftol_o = FUNCTION_TOLERANCE off the\nknown optimum, xmoved = x changed by an "
      "INFEASIBLE_START.\n");

  long roundoff = 0;
  for (const Record& r : run.records) roundoff += r.done && r.outcome.roundoff_only;
  std::printf("\n%ld solves passed a point only thanks to the round-off allowance (raw violation "
              "above %g at a\npoint so far out that evaluating a row in double is less accurate "
              "than that)%s\n",
              roundoff, kFeasibilityTolerance, roundoff > 0 ? "; --show ROUNDOFF lists them" : "");

  // What the solves ended with, per family (all drivers and policies) and per start kind.
  // Columns come from the status names cmc reported (its enum is not hard-coded here).
  std::map<int, std::string> names;
  for (const Record& r : run.records)
    if (r.done && r.outcome.status >= 0) names[r.outcome.status] = ShortStatus(r.outcome.status_name);
  std::vector<int> columns;
  for (const auto& kv : names) columns.push_back(kv.first);
  const int ncol = static_cast<int>(columns.size());
  auto column = [&](const Outcome& o) {
    if (o.failures & kCrash) return ncol;
    if (o.failures & kHang) return ncol + 1;
    if (o.status < 0) return ncol + 2;  // exception
    return static_cast<int>(std::find(columns.begin(), columns.end(), o.status) - columns.begin());
  };
  auto table = [&](const char* title, int rows, auto row_of, auto row_name) {
    std::vector<std::vector<long>> counts(rows, std::vector<long>(ncol + 3, 0));
    for (std::size_t i = 0; i < run.solves.size(); ++i)
      if (run.records[i].done) ++counts[row_of(i)][column(run.records[i].outcome)];
    std::printf("\n%-18s", title);
    for (int c : columns) std::printf(" %6s", names[c].c_str());
    std::printf(" %6s %6s %6s\n", "crash", "hang", "exc");
    for (int r = 0; r < rows; ++r) {
      long sum = 0;
      for (long v : counts[r]) sum += v;
      if (sum == 0) continue;
      std::printf("%-18s", row_name(r));
      for (long v : counts[r]) std::printf(" %6ld", v);
      std::printf("\n");
    }
  };
  table(
      "status by family", nf, [&](std::size_t i) { return run.cases[run.solves[i].case_index].first; },
      [&](int r) { return Families()[r].name; });
  table(
      "status by start", 6,
      [&](std::size_t i) { return static_cast<int>(run.records[i].outcome.start_kind); },
      [&](int r) { return ToString(static_cast<StartKind>(r)); });

  if (!signatures.empty()) {
    std::printf("\ndistinct failures (family, kinds, driver/policy, status): count, first case\n");
    for (const auto& [key, value] : signatures)
      std::printf("  %-18s %-28s %-11s %-18s %5ld  --replay %s\n", std::get<0>(key).c_str(),
                  Kinds(std::get<1>(key)).c_str(), std::get<2>(key).c_str(),
                  std::get<3>(key).c_str(), value.first, value.second.c_str());
  }
  return failing;
}

// Greedy row deletion: the smallest problem (by rows) that still fails the same way.
int Minimize(const Options& opt, int family, std::uint64_t seed) {
  if (opt.drivers.size() != 1 || opt.policies.size() != 1) {
    std::fprintf(stderr, "cmc_fuzz: --minimize wants one --driver and one --policy\n");
    return 2;
  }
  constexpr unsigned kMinimizable = kCrash | kException | kHang | kInfeasibleIterate | kFalseUsable;
  RunOptions quiet = opt.run;
  quiet.trace = false;
  auto attempt = [&](const Case& c) {
    std::vector<Record> rec(1);
    RunAll(quiet, [&](int) { return c; }, {{0, opt.drivers[0], opt.policies[0]}}, &rec);
    return rec[0].outcome;
  };
  Case cur = MakeCase(family, seed);
  // Removing rows changes the optimum and may fill an empty set: those checks are off.
  cur.problem.optima.clear();
  cur.problem.empty = false;
  const Outcome first = attempt(cur);
  const unsigned target = first.failures & kMinimizable;
  if (target == 0) {
    std::printf("minimize: the solve shows none of crash, exception, hang, infeasible iterate, "
                "false usable (status %s, failures '%s')\n",
                first.status_name, Kinds(first.failures).c_str());
    return 1;
  }
  auto same = [&](const Outcome& o) {
    return (o.failures & kMinimizable) == target && std::strcmp(o.status_name, first.status_name) == 0;
  };
  int trials = 0;
  for (bool changed = true; changed;) {
    changed = false;
    for (std::vector<Row>* rows : {&cur.problem.eq, &cur.problem.ineq, &cur.problem.residual}) {
      for (int i = static_cast<int>(rows->size()) - 1; i >= 0; --i) {
        Case trial = cur;
        std::vector<Row>* t = rows == &cur.problem.eq
                                  ? &trial.problem.eq
                                  : (rows == &cur.problem.ineq ? &trial.problem.ineq
                                                               : &trial.problem.residual);
        t->erase(t->begin() + i);
        if (trial.problem.eq.empty() && trial.problem.ineq.empty()) continue;
        if (trial.problem.residual.empty()) continue;
        ++trials;
        if (same(attempt(trial))) {
          cur = trial;
          changed = true;
        }
      }
    }
  }
  std::printf("minimized %s:%llu for %s/%s (%s, %s) in %d trials: %zu equalities, %zu "
              "inequalities, %zu residuals\nstart %s %s, layout %s\n%s",
              Families()[family].name, static_cast<unsigned long long>(seed),
              ToString(opt.drivers[0]), ToString(opt.policies[0]), Kinds(target).c_str(),
              first.status_name, trials, cur.problem.eq.size(), cur.problem.ineq.size(),
              cur.problem.residual.size(), ToString(cur.start_kind), FormatPoint(cur.x0).c_str(),
              cur.layout == Layout::kPadded ? "padded" : "natural", Describe(cur.problem).c_str());
  RunOptions traced = opt.run;
  traced.trace = true;
  std::vector<Record> rec(1);
  RunAll(traced, [&](int) { return cur; }, {{0, opt.drivers[0], opt.policies[0]}}, &rec);
  const Outcome& o = rec[0].outcome;
  std::printf("  %s %s%s%s\n", o.status_name, Kinds(o.failures).c_str(), o.detail[0] ? ": " : "",
              o.detail);
  return 0;
}

}  // namespace
}  // namespace fuzz

int main(int argc, char** argv) {
  using namespace fuzz;
  Options opt;
  if (!ParseOptions(argc, argv, &opt)) {
    Usage(stderr);
    return 2;
  }
  if (opt.list) {
    for (const FamilyInfo& f : Families()) std::printf("%-18s %s\n", f.name, f.description);
    return 0;
  }
  Run run;
  const bool replay = !opt.replay.empty();
  if (replay) {
    const std::size_t colon = opt.replay.find(':');
    const int f = colon == std::string::npos ? -1 : FindFamily(opt.replay.substr(0, colon));
    char* end = nullptr;
    const std::uint64_t s = f < 0 ? 0 : std::strtoull(opt.replay.c_str() + colon + 1, &end, 10);
    if (f < 0 || end == nullptr || *end || end == opt.replay.c_str() + colon + 1) {
      std::fprintf(stderr, "cmc_fuzz: --replay wants FAMILY:CASESEED (got '%s')\n",
                   opt.replay.c_str());
      return 2;
    }
    if (opt.minimize) return Minimize(opt, f, s);
    run.cases.emplace_back(f, s);
    const Case c = MakeCase(f, s);
    std::printf("replay %s:%llu, start %s %s, layout %s\n%s", Families()[f].name,
                static_cast<unsigned long long>(s), ToString(c.start_kind),
                FormatPoint(c.x0).c_str(), c.layout == Layout::kPadded ? "padded" : "natural",
                Describe(c.problem).c_str());
    opt.run.trace = true;
  } else {
    const long combos = static_cast<long>(opt.drivers.size() * opt.policies.size());
    const long num_cases = (opt.solves + combos - 1) / combos;
    for (long k = 0; k < num_cases; ++k)
      run.cases.emplace_back(opt.families[static_cast<std::size_t>(k) % opt.families.size()],
                             opt.seed * 1000000ULL + static_cast<std::uint64_t>(k));
    opt.run.progress = isatty(2);
  }
  for (int k = 0; k < static_cast<int>(run.cases.size()); ++k)
    for (Driver d : opt.drivers)
      for (Policy p : opt.policies) run.solves.push_back({k, d, p});
  if (!replay)
    std::printf("cmc_fuzz: seed %llu, %zu solves (%zu cases x %zu driver/policy pairs), time "
                "limit %.3g s per solve, %d job(s)\n",
                static_cast<unsigned long long>(opt.seed), run.solves.size(), run.cases.size(),
                opt.drivers.size() * opt.policies.size(), opt.run.time_limit, opt.run.jobs);

  const double t0 = Now();
  run.records.resize(run.solves.size());
  RunAll(opt.run,
         [&](int k) { return MakeCase(run.cases[k].first, run.cases[k].second); }, run.solves,
         &run.records);
  const double elapsed = Now() - t0;
  const long failing = Report(opt, run, replay);
  std::size_t slowest = 0;
  for (std::size_t i = 0; i < run.records.size(); ++i)
    if (run.records[i].outcome.seconds > run.records[slowest].outcome.seconds) slowest = i;
  std::printf("\n%zu solves in %.1f s (%.1f solves/s); %ld failing solves", run.solves.size(),
              elapsed, static_cast<double>(run.solves.size()) / elapsed, failing);
  if (!run.records.empty()) {
    const SolveSpec& s = run.solves[slowest];
    std::printf("; slowest solve %.3g s (%s:%llu %s/%s)", run.records[slowest].outcome.seconds,
                Families()[run.cases[s.case_index].first].name,
                static_cast<unsigned long long>(run.cases[s.case_index].second),
                ToString(s.driver), ToString(s.policy));
  }
  std::printf("\n");
  return failing > 0 ? 1 : 0;
}
