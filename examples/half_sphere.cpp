// examples/half_sphere.cpp: the paper's Fig. 4. A point on the half-sphere
// x^2 + y^2 + z^2 = 1, z >= 0 minimizes its potential energy
//   E(x) = gravity * z + stiffness / 2 * |x - target|^2
// by Riemannian gradient descent (cmc::GradientDescent, with the Newton-projection or, with
// --retraction slsqp, the NLopt SLSQP retraction policy). Every iterate stays on the
// half-sphere; the defaults slide from high on the sphere down onto the equator (z >= 0 active).
//
//   half_sphere                                  # progress table, report, closed form
//   half_sphere --target 1,1,2 --gravity 1       # an interior optimum
//   half_sphere --json | python3 scripts/plot_half_sphere.py   # the figure
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include <cmc/cmc.hpp>
#ifdef CMC_HAVE_NLOPT
#include <cmc/slsqp_projection.hpp>
#endif

namespace {

using cmc::Vector;

// h(x) = |x|^2 - 1 = 0
struct UnitSphere {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};

// g(x) = z >= 0
struct UpperHalf {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = x[2];
    return true;
  }
};

// E(x) = gravity * z + stiffness / 2 * |x - target|^2
struct PotentialEnergy {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  Vector<3> target;
  double gravity;
  double stiffness;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& f) const {
    f[0] = gravity * x[2] + 0.5 * stiffness * (x - target.cast<T>()).squaredNorm();
    return true;
  }
};

// On the unit sphere |x|^2 = 1, so E = const - c . x with c = stiffness * target - gravity * e_z:
// the minimizer is c / |c| when that lies in z >= 0, else the equator point closest to c.
// False when the minimizer is not unique (c = 0, or c pointing straight down).
bool ClosedForm(const PotentialEnergy& e, Vector<3>* m) {
  Vector<3> c = e.stiffness * e.target;
  c[2] -= e.gravity;
  if (c[2] < 0.0) c[2] = 0.0;
  if (c.norm() < 1e-12) return false;
  *m = c.normalized();
  return true;
}

struct Args {
  Vector<3> start = Vector<3>(0.3, 0.2, 0.93).normalized();
  Vector<3> target = Vector<3>(2.0, -1.0, 0.5);
  double gravity = 1.5;
  double stiffness = 1.0;
  bool json = false;
  std::string retraction = "newton";  // or "slsqp" (NLopt), when built with NLopt
};

void Usage(std::FILE* out) {
  std::fprintf(out,
               "usage: half_sphere [--start x,y,z] [--target x,y,z] [--gravity G] "
               "[--stiffness K] [--retraction newton|slsqp] [--json] [--help]\n"
               "  minimizes G*z + K/2*|x - target|^2 on x^2+y^2+z^2 = 1, z >= 0\n"
               "  --start    initial point (default 0.3,0.2,0.93 normalized); a point off the\n"
               "             half-sphere is projected onto it first\n"
               "  --target   attraction point (default 2,-1,0.5)\n"
               "  --gravity  weight G (default 1.5)\n"
               "  --stiffness spring constant K (default 1)\n"
               "  --retraction newton (default, cmc's Newton projection) or slsqp (NLopt SLSQP)\n"
               "  --json     print one JSON object (result and trajectory) instead of text\n");
}

// Whole-string, finite parse: "1.5x", "", "nan" and "inf" are rejected.
bool ParseNumber(const std::string& s, double* v) {
  if (s.empty()) return false;
  char* end = nullptr;
  *v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(*v);
}

bool ParsePoint(const std::string& s, Vector<3>* p) {
  std::size_t a = s.find(','), b = a == std::string::npos ? a : s.find(',', a + 1);
  if (b == std::string::npos || s.find(',', b + 1) != std::string::npos) return false;
  return ParseNumber(s.substr(0, a), &(*p)[0]) &&
         ParseNumber(s.substr(a + 1, b - a - 1), &(*p)[1]) &&
         ParseNumber(s.substr(b + 1), &(*p)[2]);
}

// Returns -1 to go on, else the exit code (0 for --help, 2 for a bad flag).
int ParseArgs(int argc, char** argv, Args* args) {
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    if (flag == "--help" || flag == "-h") {
      Usage(stdout);
      return 0;
    }
    if (flag == "--json") {
      args->json = true;
      continue;
    }
    if (flag == "--retraction") {
      const std::string value = i + 1 < argc ? argv[++i] : "";
#ifdef CMC_HAVE_NLOPT
      const bool known = value == "newton" || value == "slsqp";
#else
      const bool known = value == "newton";  // slsqp needs a build with NLopt
#endif
      if (!known) {
        std::fprintf(stderr, "half_sphere: bad value '%s' for --retraction\n", value.c_str());
        Usage(stderr);
        return 2;
      }
      args->retraction = value;
      continue;
    }
    const bool takes_value =
        flag == "--start" || flag == "--target" || flag == "--gravity" || flag == "--stiffness";
    if (!takes_value) {
      std::fprintf(stderr, "half_sphere: unknown flag '%s'\n", argv[i]);
      Usage(stderr);
      return 2;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "half_sphere: %s needs a value\n", argv[i]);
      Usage(stderr);
      return 2;
    }
    const std::string value = argv[++i];
    const bool ok = flag == "--start"     ? ParsePoint(value, &args->start)
                    : flag == "--target"  ? ParsePoint(value, &args->target)
                    : flag == "--gravity" ? ParseNumber(value, &args->gravity)
                                          : ParseNumber(value, &args->stiffness);
    if (!ok) {
      std::fprintf(stderr, "half_sphere: bad value '%s' for %s (want %s)\n", value.c_str(),
                   flag.c_str(), flag == "--start" || flag == "--target" ? "x,y,z" : "a number");
      Usage(stderr);
      return 2;
    }
  }
  return -1;
}

// JSON has no NaN or Inf; 17 significant digits round-trip a double exactly.
std::string Num(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}
std::string Arr(const Vector<3>& p) {
  return "[" + Num(p[0]) + ", " + Num(p[1]) + ", " + Num(p[2]) + "]";
}
std::string Quote(const std::string& s) {
  std::string q = "\"";
  for (char c : s) q += c == '"' || c == '\\' ? std::string("\\") + c : std::string(1, c);
  return q + "\"";
}

std::string Text(const Vector<3>& p) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.9f, %.9f, %.9f)", p[0], p[1], p[2]);
  return buf;
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  if (const int code = ParseArgs(argc, argv, &args); code >= 0) return code;

  const cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{UpperHalf{}}};
  const PotentialEnergy energy{args.target, args.gravity, args.stiffness};
  Vector<3> closed_form;
  const bool unique = ClosedForm(energy, &closed_form);

  if (!args.json) {
    std::printf("half_sphere: E = %g z + %g/2 |x - %s|^2 on x^2+y^2+z^2 = 1, z >= 0, from %s\n",
                args.gravity, args.stiffness, Text(args.target).c_str(), Text(args.start).c_str());
  }

  // The trajectory: the feasible start (iteration 0) and every accepted iterate.
  std::vector<Vector<3>> trajectory;
  auto record = [&](const cmc::IterationSummary&, const Vector<3>& x) { trajectory.push_back(x); };
  auto progress = [&](const cmc::IterationSummary& it) {
    if (!args.json) cmc::PrintProgress{std::cout}(it);
  };

  // The retraction policy is a template parameter of the driver.
  Vector<3> x = args.start;
  cmc::Summary summary;
#ifdef CMC_HAVE_NLOPT
  if (args.retraction == "slsqp") {
    summary = cmc::GradientDescent<cmc::SlsqpProjection>{}.Solve(half_sphere, energy, &x, record,
                                                                progress);
  } else
#endif
  {
    summary = cmc::GradientDescent<cmc::NewtonProjection>{}.Solve(half_sphere, energy, &x, record,
                                                                 progress);
  }
  const double distance = unique ? (x - closed_form).norm() : NAN;

  if (args.json) {
    std::string out = "{\"status\": \"" + std::string(cmc::ToString(summary.termination)) + "\"";
    out += ", \"converged\": " + std::string(summary.converged() ? "true" : "false");
    out += ", \"message\": " + Quote(summary.message);
    out += ", \"retraction\": " + Quote(args.retraction);
    out += ", \"start\": " + Arr(args.start);
    out += ", \"target\": " + Arr(args.target);
    out += ", \"gravity\": " + Num(args.gravity) + ", \"stiffness\": " + Num(args.stiffness);
    out += ", \"start_projected\": " + std::string(summary.start_projected ? "true" : "false");
    out += ", \"start_violation\": " + Num(summary.start_violation);
    out += ", \"x\": " + Arr(x) + ", \"cost\": " + Num(summary.final_cost);
    out += ", \"iterations\": " + std::to_string(summary.iterations);
    out += ", \"gradient_norm\": " + Num(summary.gradient_norm);
    out += ", \"max_violation\": " + Num(summary.max_violation);
    out += ", \"active_set\": [";
    for (std::size_t i = 0; i < summary.active_set.size(); ++i)
      out += (i ? ", " : "") + std::to_string(summary.active_set[i]);
    out += "], \"closed_form\": " + (unique ? Arr(closed_form) : std::string("null"));
    out += ", \"distance_to_closed_form\": " + Num(distance);
    out += ", \"time_s\": " + Num(summary.total_time_s);
    out += ", \"trajectory\": [";
    for (std::size_t i = 0; i < trajectory.size(); ++i)
      out += (i ? ", " : "") + Arr(trajectory[i]);
    out += "]}\n";
    std::fputs(out.c_str(), stdout);
  } else {
    std::printf("\n%s\n", summary.FullReport().c_str());
    if (summary.start_projected && !trajectory.empty())
      std::printf("start %s is off the half-sphere (violation %.3g): projected to %s\n",
                  Text(args.start).c_str(), summary.start_violation, Text(trajectory[0]).c_str());
    std::printf("final point   %s  (z >= 0 %s)\n", Text(x).c_str(),
                summary.active_set.empty() ? "inactive" : "active: on the equator");
    if (unique)
      std::printf("closed form   %s  distance %.3g\n", Text(closed_form).c_str(), distance);
    else
      std::printf("closed form   not unique (c = stiffness*target - gravity*e_z is 0 or points "
                  "straight down)\n");
  }
  // Success: a usable point where a stationarity test passed or f stopped changing.
  const bool done = summary.converged() ||
                    summary.termination == cmc::TerminationType::kFunctionTolerance;
  return summary.IsSolutionUsable() && done ? 0 : 1;
}
