// Consumer check: builds against the installed package and solves the half-sphere toy of the
// reference notes; exits non-zero unless the closed-form minimizer (0, -1, 0) is reached.
#include <cmath>
#include <cstdio>

#include <cmc/cmc.hpp>

struct UnitSphere {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
struct Upper {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
    g[0] = x[2];
    return true;
  }
};
struct Attraction {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& f) const {
    f[0] = 0.5 * (x - cmc::Vector<3>(0, -2, -1).cast<T>()).squaredNorm();
    return true;
  }
};

int main() {
  cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{Upper{}}};
  cmc::Vector<3> x = cmc::Vector<3>(1, 1, 1).normalized();
  const cmc::Summary s = cmc::TrustRegionNewton<>{}.Solve(half_sphere, Attraction{}, &x);
  std::printf("%s\nx = (%g, %g, %g)\n", s.BriefReport().c_str(), x[0], x[1], x[2]);
  const bool done =
      s.converged() || s.termination == cmc::TerminationType::kFunctionTolerance;
  return s.IsSolutionUsable() && done && (x - cmc::Vector<3>(0, -1, 0)).norm() < 1e-6 ? 0 : 1;
}
