// examples/fig3_corners.cpp: the paper's Fig. 3. Two constraint manifolds with corners,
//   ball:   1 - |x|^2 >= 0,  z - x^3 + 0.1 >= 0,  z >= 0
//   sphere: |x|^2 = 1,       z - x^3 + 0.1 >= 0,  z >= 0
// and, at an interior, an edge and a corner point of each, what cmc sees there: the active set,
// the tangent basis B (eq. 7), the cone rows K = J_g_active B (eq. 8), which basis directions are
// two-sided or one-sided (Fig. 3b: blue and red), and one retraction (Fig. 3c).
// Exits 1 when a retraction fails or lands off the set, so it doubles as a test.
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <cmc/cmc.hpp>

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

// g(x) = 1 - |x|^2 >= 0
struct UnitBall {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = 1.0 - x.squaredNorm();
    return true;
  }
};

// g(x) = z - x^3 + 0.1 >= 0
struct CubicFloor {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const Vector<3, T>& x, Vector<1, T>& g) const {
    g[0] = x[2] - x[0] * x[0] * x[0] + 0.1;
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

template <class V>
std::string Row(const V& v) {
  std::string s = "(";
  char buf[32];
  for (int i = 0; i < v.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%s% .6f", i ? ", " : "", v[i]);
    s += buf;
  }
  return s + ")";
}

// Prints the CMC at x and retracts 0.3 * (the cone projection of `push`). False on a failure.
template <class M>
bool Show(const M& m, const std::vector<const char*>& names, const char* where,
          const Vector<3>& x, const Vector<3>& push) {
  std::printf("-- %s\n   x = %s\n", where, Row(x).c_str());
  typename M::Frame frame{};
  const cmc::FrameStatus fs = m.Linearize(x, cmc::Tolerances{}, &frame);
  if (frame.h.size() > 0) std::printf("   h(x) = %s\n", Row(frame.h).c_str());
  std::printf("   g(x) = %s   frame: %s\n   active:", Row(frame.g).c_str(), cmc::ToString(fs));
  if (!cmc::IsUsable(fs)) return false;
  for (int k = 0; k < frame.active.size(); ++k) std::printf(" [%s]", names[frame.active[k]]);
  std::printf("%s\n", frame.active.size() == 0 ? " none (interior point)" : "");

  const int n = static_cast<int>(frame.basis.cols());
  std::printf("   B (columns b0..b%d, orthonormal, tangent to the equalities):\n", n - 1);
  for (int i = 0; i < 3; ++i) std::printf("     %s\n", Row(frame.basis.row(i)).c_str());
  if (frame.active.size() > 0) {
    std::printf("   K = J_g_active B (Omega = {theta : K theta >= 0}):\n");
    for (int k = 0; k < frame.active.size(); ++k)
      std::printf("     %s  %s\n", Row(frame.cone.row(k)).c_str(), names[frame.active[k]]);
  }
  // A basis direction is two-sided when both +b_j and -b_j are already in the cone, i.e. the
  // projection leaves them unchanged; otherwise motion along it is limited to one side.
  for (int j = 0; j < n; ++j) {
    bool free[2];
    for (int s = 0; s < 2; ++s) {
      typename M::Tangent e = M::Tangent::Zero(n), theta;
      e[j] = s == 0 ? 1.0 : -1.0;
      m.ProjectOntoCone(&frame, e, &theta);
      free[s] = (theta - e).norm() <= 1e-12;
    }
    std::printf("   b%d: %s\n", j,
                free[0] && free[1] ? "two-sided"
                : free[0]          ? "one-sided (+b only)"
                : free[1]          ? "one-sided (-b only)"
                                   : "blocked both ways (cone not aligned with b)");
  }

  typename M::Tangent theta;
  m.ProjectOntoCone(&frame, m.ToTangent(frame, push), &theta);
  const typename M::Point v = 0.3 * m.ToAmbient(frame, theta);
  typename M::Point y;
  const cmc::RetractionResult r = m.Retract(cmc::NewtonProjection{}, frame, v, &y);
  std::printf("   retract v = 0.3 B Proj_Omega(B^T a), a = %s:\n     x + v = %s\n",
              Row(push).c_str(), Row(Vector<3>(x + v)).c_str());
  if (!r.ok()) {
    std::printf("     retraction FAILED: %s\n\n", cmc::ToString(r.status));
    return false;
  }
  typename M::EqualityValues h;
  typename M::InequalityValues g;
  m.Evaluate(y, &h, &g);
  const double violation = M::Violation(h, g);
  std::printf("     y     = %s  (%d Newton iterations, |y - (x + v)| = %.3g)\n", Row(y).c_str(),
              r.iterations, (y - (x + v)).norm());
  if (h.size() > 0) std::printf("     h(y)  = %s\n", Row(h).c_str());
  std::printf("     g(y)  = %s  violation %.2g\n\n", Row(g).c_str(), violation);
  return violation <= cmc::Tolerances{}.feasibility;
}

}  // namespace

int main() {
  const double xc = std::cbrt(0.1);  // where the cubic floor meets z = 0
  const double yc = std::sqrt(1.0 - xc * xc);
  bool ok = true;
  // Each push `a` is chosen so that the straight step x + v leaves the set (through a boundary
  // or off a curved one) and the retraction has to bring it back, as in Fig. 3c.

  const cmc::Cmc ball{cmc::Inequalities{UnitBall{}, CubicFloor{}, UpperHalf{}}};
  const std::vector<const char*> ball_names = {"ball 1-|x|^2", "floor z-x^3+0.1", "z"};
  std::printf("== ball set: 1 - |x|^2 >= 0, z - x^3 + 0.1 >= 0, z >= 0 (tangent dimension 3)\n\n");
  ok &= Show(ball, ball_names, "interior point", Vector<3>(0.2, 0.1, 0.5), Vector<3>(0.6, 0.3, -2));
  ok &= Show(ball, ball_names, "face: z = 0 only", Vector<3>(0.3, 0.4, 0.0), Vector<3>(1, 0, -1));
  ok &= Show(ball, ball_names, "edge: floor and z = 0", Vector<3>(xc, 0.0, 0.0),
             Vector<3>(1, 0.3, 0));
  ok &= Show(ball, ball_names, "corner: rim, floor and z = 0", Vector<3>(xc, yc, 0.0),
             Vector<3>(-1, 1, -0.5));

  const cmc::Cmc sphere{cmc::Equalities{UnitSphere{}},
                        cmc::Inequalities{CubicFloor{}, UpperHalf{}}};
  const std::vector<const char*> sphere_names = {"floor z-x^3+0.1", "z"};
  std::printf("== sphere set: |x|^2 = 1, z - x^3 + 0.1 >= 0, z >= 0 (tangent dimension 2)\n\n");
  ok &= Show(sphere, sphere_names, "interior point", Vector<3>(0.3, 0.2, 0.93).normalized(),
             Vector<3>(0.6, 0.3, -1));
  ok &= Show(sphere, sphere_names, "edge: equator z = 0", Vector<3>(-0.6, 0.8, 0.0),
             Vector<3>(0.6, 0.3, -1));
  const double xf = 0.8, zf = xf * xf * xf - 0.1;
  ok &= Show(sphere, sphere_names, "edge: on the floor",
             Vector<3>(xf, std::sqrt(1.0 - xf * xf - zf * zf), zf), Vector<3>(0.3, 0.3, -1));
  ok &= Show(sphere, sphere_names, "corner: floor and z = 0", Vector<3>(xc, yc, 0.0),
             Vector<3>(-1, 1, -0.5));

  std::printf("%s\n", ok ? "every retraction landed on its set" : "FAILED: see above");
  return ok ? 0 : 1;
}
