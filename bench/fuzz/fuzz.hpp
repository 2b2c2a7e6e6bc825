// bench/fuzz/fuzz.hpp: the data the cmc fuzz harness passes around. A problem is plain data
// (rows of quadratic forms with optional faults), so that one run-time-size functor type
// serves every family and the harness instantiates cmc's drivers only a few times.
// The harness's own, plain-double evaluation of a problem (Violation, Cost) lives in
// problem.cpp; it deliberately shares no code with cmc.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace fuzz {

// Largest ambient dimension a family generates; the functors declare it as kMaxInputSize so
// that cmc's AD derivative vectors stay on the stack.
constexpr int kMaxDim = 8;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

// What a row does inside its fault region (x[fault_coord] > fault_threshold).
enum class Fault { kNone, kReturnFalse, kNaN, kInf, kHuge };

// One scalar function of x: scale * (0.5 x^T Q x + a . x + c), or its fault inside a region.
struct Row {
  std::vector<double> Q;  // n x n row-major, symmetric; empty for an affine row
  std::vector<double> a;  // n
  double c = 0.0;
  double scale = 1.0;
  Fault fault = Fault::kNone;
  int fault_coord = 0;
  double fault_threshold = 0.0;
  double huge_sign = 1.0;  // kHuge adds huge_sign * 1e150 to the value
};

constexpr double kHugeValue = 1e150;

// A generated problem: min 0.5 |r(x)|^2 s.t. eq(x) = 0, ineq(x) >= 0.
struct Problem {
  std::string family;
  std::string variant;  // which sub-construction of the family
  int n = 0;
  std::vector<Row> eq, ineq, residual;
  bool empty = false;  // the feasible set is empty by construction
  // Costs a converged solve may end at: the global optimum of a convex family, or every local
  // minimum of a family whose local minima are enumerated (a 1-D circle). Empty: no check.
  std::vector<double> optima;
  bool convex = false;
  std::vector<double> x_opt;      // the optimum (convex families), for the report
  std::vector<double> feasible;   // a known feasible point (empty when none is known)
  std::vector<double> corner;     // a feasible point where several inequalities are active
  std::vector<double> center;     // the centre of a sphere or ball (a symmetric start)
  bool faulty = false;            // some functor fails somewhere by construction
  // The units a user who scaled the functors would state tolerances in: violations are
  // measured in constraint_unit (the smallest row scale), the solve's feasibility tolerance is
  // 1e-10 constraint units and its gradient tolerance the default times cost_unit (the
  // gradient of 0.5 |s r|^2 scales with s^2). Both are 1 except in the scaled families.
  double constraint_unit = 1.0;
  double cost_unit = 1.0;
};

enum class StartKind { kFeasible, kInfeasible, kFar, kCorner, kSymmetric, kNaN };
const char* ToString(StartKind k);

// Which cmc types the solve uses: natural = Cmc without an Equalities (or Inequalities) pack
// when the problem has no such rows; padded = both packs, one of them with zero rows.
enum class Layout { kNatural, kPadded };

struct Case {
  Problem problem;
  StartKind start_kind = StartKind::kFeasible;
  std::vector<double> x0;
  Layout layout = Layout::kNatural;
};

// Deterministic across platforms (std:: distributions are not): splitmix64 and Box-Muller.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed) {}
  std::uint64_t Next();
  double Uniform();                  // [0, 1)
  double Uniform(double lo, double hi);
  double Normal();
  int Int(int lo, int hi);           // [lo, hi]
  bool Coin(double p) { return Uniform() < p; }
  double LogUniform(double lo_exp10, double hi_exp10);  // 10^U(lo, hi)

 private:
  std::uint64_t state_;
};
std::uint64_t Mix(std::uint64_t a, std::uint64_t b);

// ---- families (families.cpp) ----
struct FamilyInfo {
  const char* name;
  const char* description;
  void (*generate)(Rng& rng, Problem* p);
};
const std::vector<FamilyInfo>& Families();
int FindFamily(const std::string& name);  // -1 when unknown
// The problem and the start of case `seed` of family `family`.
Case MakeCase(int family, std::uint64_t seed);

// ---- the harness's own evaluation (problem.cpp) ----
// max(|h_i|, max(-g_i, 0)) in excess of the round-off allowance of each row, +inf when any row
// fails (false, NaN, Inf) or x is not finite. <= kFeasibilityTolerance means feasible.
// *raw (optional): the same without the allowance.
double Violation(const Problem& p, const double* x, double* raw = nullptr);
constexpr double kFeasibilityTolerance = 1e-9;
double Cost(const Problem& p, const double* x);  // 0.5 |r|^2, NaN when a residual fails
std::string Describe(const Problem& p);          // the rows as formulas, for a reproducer
std::string FormatPoint(const std::vector<double>& x);

// ---- drivers and policies ----
enum class Driver { kGradientDescent, kLevenbergMarquardt, kTrustRegionNewton };
enum class Policy { kNewton, kSlsqp };
constexpr int kNumDrivers = 3;
constexpr int kNumPolicies = 2;
const char* ToString(Driver d);
const char* ToString(Policy p);
bool HaveSlsqp();

// What a solve reports back (to the parent through a pipe: plain data, fixed size).
enum FailureKind : unsigned {
  kCrash = 1u << 0,
  kException = 1u << 1,
  kHang = 1u << 2,
  kInfeasibleIterate = 1u << 3,
  kFalseUsable = 1u << 4,
  kFalseConvergence = 1u << 5,
  kWrongOptimum = 1u << 6,
};
constexpr int kNumFailureKinds = 7;
const char* FailureName(int bit);

struct Outcome {
  std::int32_t solve = -1;  // index into the run's solve list
  std::int32_t status = -1; // cmc::TerminationType, -1 when no summary (exception, crash)
  std::uint32_t failures = 0;
  std::uint8_t converged = 0, usable = 0, start_projected = 0, x_moved_on_infeasible_start = 0;
  // INFEASIBLE_START from a finite start on a nonempty problem whose functors never fail
  std::uint8_t start_refused = 0;
  // FUNCTION_TOLERANCE off the known optimum (not a failure: converged() excludes it)
  std::uint8_t ftol_off = 0;
  // A point (iterate or usable x) passed only thanks to the round-off allowance: its raw
  // violation exceeds kFeasibilityTolerance (not a failure; counted and reported).
  std::uint8_t roundoff_only = 0;
  std::int8_t start_kind = 0;  // StartKind
  std::uint8_t padded = 0;     // Layout::kPadded
  std::int32_t iterates = 0;          // callback calls
  std::int32_t worst_iterate = -1;    // index of the most infeasible callback iterate
  double worst_iterate_violation = 0; // by the harness's own evaluation
  double returned_violation = 0;      // at the returned x
  double returned_raw_violation = 0;  // the same without the round-off allowance
  double cost = kNaN;                 // own evaluation at the returned x
  double expected_cost = kNaN;        // the optimum closest to `cost`, when there is a check
  double seconds = 0;                 // wall-clock time of the solve (0 after a crash or hang)
  char status_name[24] = {};
  char message[200] = {};
  char detail[200] = {};              // exception text, signal and stderr tail of a crash
  char variant[80] = {};              // Problem::variant
};

// Runs one solve in this process and checks it (solve_*.cpp). Throws nothing; an exception
// from cmc is caught and reported as kException.
Outcome RunSolve(const Case& c, Driver d, Policy p, bool trace);
Outcome RunSolveNewton(const Case& c, Driver d, bool trace);
// Whether a solve uses the Cmc with both packs although one of them has no rows: the padded
// layout, and every SLSQP solve (its unit instantiates only that type, which saves a third of
// the build; the single-pack types are exercised with the default policy).
bool UsesPaddedType(const Case& c, Policy p);
Outcome RunSolveSlsqp(const Case& c, Driver d, bool trace);
// The checks that need only the summary and the points (problem.cpp).
void Judge(const Case& c, Outcome* o);

}  // namespace fuzz
