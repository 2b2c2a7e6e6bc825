// bench/fuzz/problem.cpp: the harness's own evaluation of a problem (plain double loops, no
// Eigen, no cmc), the judge that turns a solve into failure kinds, and the RNG.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>

#include "fuzz.hpp"

namespace fuzz {

std::uint64_t Rng::Next() {
  std::uint64_t z = (state_ += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
double Rng::Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
double Rng::Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
double Rng::Normal() {
  const double u = 1.0 - Uniform();  // (0, 1]: log is finite
  const double v = Uniform();
  return std::sqrt(-2.0 * std::log(u)) * std::cos(2.0 * M_PI * v);
}
int Rng::Int(int lo, int hi) {
  return lo + static_cast<int>(Next() % static_cast<std::uint64_t>(hi - lo + 1));
}
double Rng::LogUniform(double lo, double hi) { return std::pow(10.0, Uniform(lo, hi)); }

std::uint64_t Mix(std::uint64_t a, std::uint64_t b) {
  Rng r(a * 0x9e3779b97f4a7c15ULL + b);
  r.Next();
  return r.Next();
}

const char* ToString(StartKind k) {
  switch (k) {
    case StartKind::kFeasible: return "feasible";
    case StartKind::kInfeasible: return "infeasible";
    case StartKind::kFar: return "far";
    case StartKind::kCorner: return "corner";
    case StartKind::kSymmetric: return "symmetric";
    case StartKind::kNaN: return "nan";
  }
  return "?";
}

const char* ToString(Driver d) {
  switch (d) {
    case Driver::kGradientDescent: return "gd";
    case Driver::kLevenbergMarquardt: return "lm";
    case Driver::kTrustRegionNewton: return "trn";
  }
  return "?";
}
const char* ToString(Policy p) { return p == Policy::kNewton ? "newton" : "slsqp"; }

const char* FailureName(int bit) {
  static const char* const kNames[kNumFailureKinds] = {
      "crash", "exception", "hang", "infeasible_iterate", "false_usable", "false_convergence",
      "wrong_optimum"};
  return bit >= 0 && bit < kNumFailureKinds ? kNames[bit] : "?";
}

namespace {

struct RowEval {
  bool ok;           // the row could be evaluated (no false / NaN / Inf)
  double value;
  double magnitude;  // sum of |terms|: the scale of the round-off in `value`
};

// The value of one row at x, written independently of the functor cmc sees.
RowEval EvalRow(const Row& r, int n, const double* x) {
  RowEval e{true, 0.0, 0.0};
  double sum = r.c;
  double mag = std::fabs(r.c);
  for (int j = 0; j < n; ++j) {
    const double t = r.a[j] * x[j];
    sum += t;
    mag += std::fabs(t);
  }
  if (!r.Q.empty()) {
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) {
        const double t = 0.5 * r.Q[j * n + k] * x[j] * x[k];
        sum += t;
        mag += std::fabs(t);
      }
  }
  e.value = r.scale * sum;
  e.magnitude = std::fabs(r.scale) * mag;
  if (r.fault != Fault::kNone && x[r.fault_coord] > r.fault_threshold) {
    switch (r.fault) {
      case Fault::kReturnFalse:
      case Fault::kNaN:
      case Fault::kInf: e.ok = false; break;
      case Fault::kHuge: e.value += r.huge_sign * kHugeValue; break;
      case Fault::kNone: break;
    }
  }
  if (!std::isfinite(e.value)) e.ok = false;
  return e;
}

// Round-off of evaluating a row in double, whatever the order of the terms: it matters only
// far from the origin (x ~ 1e8 makes |a.x| ~ 1e8 and its last bit ~ 1e-8); at O(1) points it
// is ~1e-14, far below kFeasibilityTolerance.
double Allowance(const RowEval& e) { return 64.0 * 2.220446049250313e-16 * e.magnitude; }

}  // namespace

double Violation(const Problem& p, const double* x, double* raw) {
  if (raw != nullptr) *raw = kInf;
  for (int j = 0; j < p.n; ++j)
    if (!std::isfinite(x[j])) return kInf;
  double v = 0.0, r0 = 0.0;
  for (const Row& r : p.eq) {
    const RowEval e = EvalRow(r, p.n, x);
    if (!e.ok) return kInf;
    v = std::max(v, std::fabs(e.value) - Allowance(e));
    r0 = std::max(r0, std::fabs(e.value));
  }
  for (const Row& r : p.ineq) {
    const RowEval e = EvalRow(r, p.n, x);
    if (!e.ok) return kInf;
    v = std::max(v, -e.value - Allowance(e));
    r0 = std::max(r0, -e.value);
  }
  if (raw != nullptr) *raw = r0 / p.constraint_unit;
  return v / p.constraint_unit;
}

double Cost(const Problem& p, const double* x) {
  double f = 0.0;
  for (const Row& r : p.residual) {
    const RowEval e = EvalRow(r, p.n, x);
    if (!e.ok) return kNaN;
    f += 0.5 * e.value * e.value;
  }
  return f;
}

std::string FormatPoint(const std::vector<double>& x) {
  std::string s = "(";
  char buf[40];
  for (std::size_t i = 0; i < x.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s%.17g", i ? ", " : "", x[i]);
    s += buf;
  }
  return s + ")";
}

namespace {

std::string DescribeRow(const Row& r, int n) {
  std::string s;
  char buf[96];
  auto term = [&](double coef, const char* fmt, int i, int j) {
    if (coef == 0.0) return;
    std::snprintf(buf, sizeof buf, " %+.17g", coef);
    s += buf;
    std::snprintf(buf, sizeof buf, fmt, i, j);
    s += buf;
  };
  if (!r.Q.empty()) {
    for (int i = 0; i < n; ++i) {
      term(0.5 * r.Q[i * n + i], "*x%d^2", i, 0);
      for (int j = i + 1; j < n; ++j) term(0.5 * (r.Q[i * n + j] + r.Q[j * n + i]), "*x%d*x%d", i, j);
    }
  }
  for (int i = 0; i < n; ++i) term(r.a[i], "*x%d", i, 0);
  std::snprintf(buf, sizeof buf, " %+.17g", r.c);
  s += buf;
  if (r.scale != 1.0) {
    std::snprintf(buf, sizeof buf, "%.17g * (", r.scale);
    s = buf + s + " )";
  }
  if (r.fault != Fault::kNone) {
    static const char* const kFault[] = {"", "returns false", "NaN", "Inf", "adds huge"};
    std::snprintf(buf, sizeof buf, "   [where x%d > %.17g: %s%s]", r.fault_coord,
                  r.fault_threshold, kFault[static_cast<int>(r.fault)],
                  r.fault == Fault::kHuge ? (r.huge_sign > 0 ? " +1e150" : " -1e150") : "");
    s += buf;
  }
  return s;
}

}  // namespace

std::string Describe(const Problem& p) {
  std::string s = "  family " + p.family + " / " + p.variant + ", n = " + std::to_string(p.n) +
                  (p.empty ? ", EMPTY by construction" : "") +
                  (p.convex ? ", convex" : "") + "\n";
  for (std::size_t i = 0; i < p.eq.size(); ++i)
    s += "  h" + std::to_string(i) + " =" + DescribeRow(p.eq[i], p.n) + "  = 0\n";
  for (std::size_t i = 0; i < p.ineq.size(); ++i)
    s += "  g" + std::to_string(i) + " =" + DescribeRow(p.ineq[i], p.n) + "  >= 0\n";
  for (std::size_t i = 0; i < p.residual.size(); ++i)
    s += "  r" + std::to_string(i) + " =" + DescribeRow(p.residual[i], p.n) + "\n";
  s += "  cost 0.5 |r|^2";
  char buf[64];
  for (std::size_t i = 0; i < p.optima.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s%.17g", i == 0 ? "; expected optima: " : ", ", p.optima[i]);
    s += buf;
  }
  s += "\n";
  if (!p.x_opt.empty()) s += "  x* = " + FormatPoint(p.x_opt) + "\n";
  if (!p.feasible.empty()) s += "  known feasible point " + FormatPoint(p.feasible) + "\n";
  return s;
}

bool UsesPaddedType(const Case& c, Policy p) {
  const bool one_pack = c.problem.eq.empty() != c.problem.ineq.empty();
  return one_pack && (c.layout == Layout::kPadded || p == Policy::kSlsqp);
}

void Judge(const Case& c, Outcome* o) {
  const Problem& p = c.problem;
  if (o->status < 0) return;  // exception: already marked
  if (o->worst_iterate_violation > kFeasibilityTolerance) o->failures |= kInfeasibleIterate;
  if (o->usable && o->returned_violation > kFeasibilityTolerance) o->failures |= kFalseUsable;
  if (p.empty && (o->converged || o->usable)) o->failures |= kFalseConvergence;
  if (p.optima.empty()) return;
  double best = kInf;
  for (double f : p.optima)
    if (std::fabs(o->cost - f) < std::fabs(o->cost - best) || !std::isfinite(best)) best = f;
  o->expected_cost = best;
  const bool at_optimum = std::fabs(o->cost - best) <= 1e-6 * std::fabs(best) &&
                          o->returned_violation <= kFeasibilityTolerance;
  if (o->converged && !at_optimum) o->failures |= kWrongOptimum;
  if (!o->converged && !at_optimum && std::strcmp(o->status_name, "FUNCTION_TOLERANCE") == 0)
    o->ftol_off = 1;
}

}  // namespace fuzz
