// tests/test_problems.hpp: the CMCs the tests (and benchmarks) exercise: the half-sphere and
// dome of the reference notes, the two sets of the paper's Fig. 3, a 12-dimensional CMC with
// several equalities and inequalities, and deliberately broken functors for the bad-input tests.
#pragma once

#include <cmath>
#include <limits>

#include <cmc/cmc.hpp>

namespace cmc_test {

using cmc::Vector;

// Stopped at the solution: a stationarity test passed (converged()), or f stopped changing at
// its round-off level there (kFunctionTolerance; what converged() meant before it was narrowed
// to stationarity). Every test that uses it also checks the point against the known answer.
inline bool AtSolution(const cmc::Summary& s) {
  return s.converged() || s.termination == cmc::TerminationType::kFunctionTolerance;
}

// |x|^2 = r^2
template <int N = 3>
struct Sphere {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = 1;
  double radius = 1.0;
  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - radius * radius;
    return true;
  }
};

// r^2 - |x|^2 >= 0
struct Ball {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 1;
  double radius = 1.0;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = radius * radius - x.squaredNorm();
    return true;
  }
};

// x_k >= 0 (k = 2: z >= 0)
template <int K = 2, int N = 3>
struct CoordinateNonNegative {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<1, T>& g) const {
    g[0] = x[K];
    return true;
  }
};

// z - x^3 + 0.1 >= 0 (paper Fig. 3)
struct CubicFloor {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = x[2] - x[0] * x[0] * x[0] + 0.1;
    return true;
  }
};

// Both Fig. 3 inequalities as one functor with two outputs.
struct Fig3Inequalities {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 2;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<2, T>& g) const {
    g[0] = x[2] - x[0] * x[0] * x[0] + 0.1;
    g[1] = x[2];
    return true;
  }
};

inline auto MakeHalfSphere(double radius = 1.0) {
  return cmc::Cmc{cmc::Equalities{Sphere<3>{radius}},
                  cmc::Inequalities{CoordinateNonNegative<2>{}}};
}
inline auto MakeDome() {
  return cmc::Cmc{cmc::Inequalities{Ball{}, CoordinateNonNegative<2>{}}};
}
// Fig. 3 top: 1 - |x|^2 >= 0, z - x^3 + 0.1 >= 0, z >= 0.
inline auto MakeFig3Ball() { return cmc::Cmc{cmc::Inequalities{Ball{}, Fig3Inequalities{}}}; }
// Fig. 3 bottom: |x|^2 = 1, z - x^3 + 0.1 >= 0, z >= 0.
inline auto MakeFig3Sphere() {
  return cmc::Cmc{cmc::Equalities{Sphere<3>{}}, cmc::Inequalities{Fig3Inequalities{}}};
}

// A 12-dimensional CMC: 3 equalities, 4 inequalities (tangent dimension 9).
//   |x|^2 = 12, sum(x) = 2, x0 x1 + x2 = 0.5;  x3 >= -1, 4 - x4^2 - x5^2 >= 0,
//   x6 - 0.2 x7^2 + 2 >= 0, 3 - x8 - x9 - x10 - x11 >= 0.
struct Big12Equalities {
  static constexpr int kInputSize = 12;
  static constexpr int kOutputSize = 3;
  template <class T>
  bool operator()(const Vector<12, T>& x, Vector<3, T>& h) const {
    h[0] = x.squaredNorm() - 12.0;
    h[1] = x.sum() - 2.0;
    h[2] = x[0] * x[1] + x[2] - 0.5;
    return true;
  }
};
struct Big12Inequalities {
  static constexpr int kInputSize = 12;
  static constexpr int kOutputSize = 4;
  template <class T>
  bool operator()(const Vector<12, T>& x, Vector<4, T>& g) const {
    g[0] = x[3] + 1.0;
    g[1] = 4.0 - x[4] * x[4] - x[5] * x[5];
    g[2] = x[6] - 0.2 * x[7] * x[7] + 2.0;
    g[3] = 3.0 - x[8] - x[9] - x[10] - x[11];
    return true;
  }
};
inline auto MakeBig12() {
  return cmc::Cmc{cmc::Equalities{Big12Equalities{}}, cmc::Inequalities{Big12Inequalities{}}};
}
// A cost on Big12: f = 0.5 |x - t|^2 with t far outside the set, so that the inequalities
// become active at its minimizer (the benchmarks and the allocation test use it).
struct Big12Pull {
  static constexpr int kInputSize = 12;
  static constexpr int kOutputSize = 1;
  static Vector<12> Target() {
    Vector<12> t;
    t << 0.5, 0.5, 0.5, -3.0, 3.0, 1.0, -4.0, 1.0, 2.0, 2.0, 2.0, 2.0;
    return t;
  }
  template <class T>
  bool operator()(const Vector<12, T>& x, Vector<1, T>& f) const {
    f[0] = 0.5 * (x - Target().cast<T>()).squaredNorm();
    return true;
  }
};
// Feasible with every inequality inactive (g = 2, 2, 2.8, 3 - 4c): x0 = 0 makes h2 = 0 for
// any x1; c solves 20 c^2 + 12 c - 4.5 = 0 so that |x|^2 = 12.
inline Vector<12> Big12InteriorStart() {
  const double c = (-12.0 + std::sqrt(504.0)) / 40.0;
  Vector<12> x;
  x << 0.0, -1.5 - 4.0 * c, 0.5, 1.0, 1.0, -1.0, 1.0, 1.0, c, c, c, c;
  return x;
}
// The same CMC with run-time sizes (the Dynamic twin).
inline auto MakeBig12Dynamic() {
  return cmc::Cmc{cmc::Equalities{cmc::AsDynamic(Big12Equalities{})},
                  cmc::Inequalities{cmc::AsDynamic(Big12Inequalities{})}};
}
inline auto MakeHalfSphereDynamic() {
  return cmc::Cmc{cmc::Equalities{cmc::AsDynamic(Sphere<3>{})},
                  cmc::Inequalities{cmc::AsDynamic(CoordinateNonNegative<2>{})}};
}

// r = x - t: the residual form of a pull toward t (f = 0.5 |x - t|^2 with SumOfSquares).
template <int N>
struct PullResidual {
  static constexpr int kInputSize = N;
  static constexpr int kOutputSize = N;
  Vector<N> target;
  template <class T>
  bool operator()(const Vector<N, T>& x, Vector<N, T>& r) const {
    r = x - target.template cast<T>();
    return true;
  }
};

// The run-time-size twin of a fixed-size scalar cost: kInputSize = Dynamic, kOutputSize = 1
// (cmc::AsDynamic makes the output size Dynamic too, which a cost may not be).
template <class F>
struct DynamicCost {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = 1;
  F cost;
  int input_size() const { return F::kInputSize; }
  template <class T>
  bool operator()(const Vector<cmc::Dynamic, T>& x, Vector<1, T>& f) const {
    if (x.size() != F::kInputSize) return false;
    const Vector<F::kInputSize, T> xf = x;
    return cost(xf, f);
  }
};

// Potential energy of the half-sphere example: gravity * z + stiffness / 2 |x - target|^2.
struct PotentialEnergy {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 1;
  Vector<3> target = Vector<3>(0.0, -2.0, -1.0);
  double gravity = 0.0;
  double stiffness = 1.0;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& f) const {
    f[0] = gravity * x[2] + 0.5 * stiffness * (x - target.cast<T>()).squaredNorm();
    return true;
  }
};

// Closed-form minimizer on the unit upper half-sphere: E = const - c . x on the sphere with
// c = stiffness * target - gravity * e_z.
inline Vector<3> HalfSphereMinimizer(const PotentialEnergy& e) {
  Vector<3> c = e.stiffness * e.target;
  c[2] -= e.gravity;
  if (c[2] >= 0.0) return c.normalized();
  Vector<3> m(c[0], c[1], 0.0);
  return m.normalized();
}

// sqrt(x_0): NaN for x_0 < 0.
struct SqrtFirst {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    using std::sqrt;
    h[0] = sqrt(x[0]) - 0.5;
    return true;
  }
};

// Refuses to evaluate in the lower half-space.
struct RefusesBelow {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return x[2] >= 0.0;
  }
};

// Two equalities with parallel gradients everywhere on the sphere (eq. 5 violated).
struct DependentPair {
  static constexpr int kInputSize = 3;
  static constexpr int kOutputSize = 2;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<2, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    h[1] = 2.0 * x.squaredNorm() - 2.0;
    return true;
  }
};

// A run-time-size functor that reports the wrong input size.
struct WrongSizeDynamic {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = 1;
  int input_size() const { return 4; }
  template <class T>
  bool operator()(const Vector<cmc::Dynamic, T>& x, Vector<1, T>& g) const {
    g[0] = x[0];
    return true;
  }
};


// g = 1 - z >= 0: active at the north pole with a gradient parallel to grad |x|^2.
struct BelowPole {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = 1.0 - x[2];
    return true;
  }
};

// z >= 2: empty together with the unit sphere.
struct AboveTwo {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = x[2] - 2.0;
    return true;
  }
};

// 0.5 |x - (3, 0, -2)|^2: pulls a dome point to its rim corner (1, 0, 0).
struct PullToRim {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& f) const {
    f[0] = 0.5 * ((x[0] - 3.0) * (x[0] - 3.0) + x[1] * x[1] + (x[2] + 2.0) * (x[2] + 2.0));
    return true;
  }
};

// Residuals coupling two half-sphere points.
struct CoupledPair {
  static constexpr int kInputSize = 6, kOutputSize = 3;
  template <class T>
  bool operator()(const Vector<6, T>& x, Vector<3, T>& r) const {
    r[0] = x[0] - x[3] - 1.0;
    r[1] = x[1] + x[4];
    r[2] = x[2] - 0.5;
    return true;
  }
};

// log(x0 - 2): NaN everywhere on the unit sphere.
struct NanCost {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& f) const {
    using std::log;
    f[0] = log(x[0] - 2.0);
    return true;
  }
};

// f = x0 with a run-time input size of 3.
struct FirstCoordinateDynamic {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = 1;
  int input_size() const { return 3; }
  template <class T>
  bool operator()(const Vector<cmc::Dynamic, T>& x, Vector<1, T>& f) const {
    f[0] = x[0];
    return true;
  }
};

}  // namespace cmc_test
