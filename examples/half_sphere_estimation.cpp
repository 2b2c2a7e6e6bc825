// half_sphere_estimation: the paper's estimation scenario. 30 points on the unit upper
// half-sphere along three quarter great-circle arcs (an octant's boundary: along the equator,
// up to the pole, back down), a prior on the first point, noisy relative-position measurements
// between consecutive points and a loop closure from the last point to the first. Every point
// is constrained to |x| = 1, z >= 0 (the first arc runs on the z = 0 boundary), so the problem
// is a least-squares cost on the product of 30 CMCs, solved by Levenberg-Marquardt and by
// gradient descent from the same dead-reckoning start (infeasible: cmc projects it first).
//
//   half_sphere_estimation [--noise SIGMA] [--seed N] [--progress]
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <random>
#include <string>

#include <cmc/cmc.hpp>

namespace {

constexpr int kPoints = 30;

struct UnitSphere {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};

struct AboveEquator {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
    g[0] = x[2];
    return true;
  }
};

// Whitened residuals: prior on point 0, odometry i -> i+1, loop closure 29 -> 0.
struct Measurements {
  static constexpr int kInputSize = 3 * kPoints;
  static constexpr int kOutputSize = 3 * (kPoints + 1);
  cmc::Vector<3> prior;
  std::array<cmc::Vector<3>, kPoints> relative;  // relative[i]: x_{i+1} - x_i (i = 29: x_0 - x_29)
  double prior_sigma = 0.01;
  double sigma = 0.05;

  template <class T>
  bool operator()(const cmc::Vector<kInputSize, T>& x, cmc::Vector<kOutputSize, T>& r) const {
    r.template head<3>() = (x.template head<3>() - prior.cast<T>()) / prior_sigma;
    for (int i = 0; i < kPoints; ++i) {
      const int j = (i + 1) % kPoints;
      r.template segment<3>(3 + 3 * i) =
          (x.template segment<3>(3 * j) - x.template segment<3>(3 * i) - relative[i].cast<T>()) /
          sigma;
    }
    return true;
  }
};

// Ground truth: 10 points per quarter arc of the octant's boundary.
cmc::Vector<3> Truth(int i) {
  const double t = (i % 10) * (M_PI / 2) / 10.0;
  const double c = std::cos(t), s = std::sin(t);
  switch (i / 10) {
    case 0: return cmc::Vector<3>(c, s, 0.0);   // equator: (1,0,0) -> (0,1,0), z = 0 active
    case 1: return cmc::Vector<3>(0.0, c, s);   // up: (0,1,0) -> (0,0,1)
    default: return cmc::Vector<3>(s, 0.0, c);  // down: (0,0,1) -> (1,0,0)
  }
}

double RmsError(const cmc::Vector<3 * kPoints>& x) {
  double e = 0.0;
  for (int i = 0; i < kPoints; ++i) e += (x.segment<3>(3 * i) - Truth(i)).squaredNorm();
  return std::sqrt(e / kPoints);
}

}  // namespace

int main(int argc, char** argv) {
  double noise = 0.02;
  unsigned seed = 7;
  bool progress = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--noise") && i + 1 < argc) {
      noise = std::atof(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seed") && i + 1 < argc) {
      seed = static_cast<unsigned>(std::atoi(argv[++i]));
    } else if (!std::strcmp(argv[i], "--progress")) {
      progress = true;
    } else {
      std::fprintf(stderr, "usage: half_sphere_estimation [--noise SIGMA] [--seed N] [--progress]\n");
      return 2;
    }
  }
  if (!(noise >= 0.0 && noise < 1.0)) {
    std::fprintf(stderr, "half_sphere_estimation: --noise must be in [0, 1)\n");
    return 2;
  }

  // Simulated measurements.
  std::mt19937 rng(seed);
  std::normal_distribution<double> gauss(0.0, noise);
  auto noisy = [&](const cmc::Vector<3>& v) {
    return cmc::Vector<3>(v[0] + gauss(rng), v[1] + gauss(rng), v[2] + gauss(rng));
  };
  Measurements m;
  m.sigma = std::max(noise, 1e-3);
  m.prior = Truth(0);
  for (int i = 0; i < kPoints; ++i) m.relative[i] = noisy(Truth((i + 1) % kPoints) - Truth(i));

  // Dead reckoning: integrate the odometry from the prior (drifts off the sphere).
  cmc::Vector<3 * kPoints> x0;
  x0.segment<3>(0) = m.prior;
  for (int i = 0; i + 1 < kPoints; ++i)
    x0.segment<3>(3 * (i + 1)) = x0.segment<3>(3 * i) + m.relative[i];

  const cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{AboveEquator{}}};
  const cmc::Power<std::decay_t<decltype(half_sphere)>, kPoints> chain{half_sphere};
  const cmc::SumOfSquares cost{m};

  std::printf("half-sphere estimation: %d points, %d residuals, noise %.3g, tangent dim %d\n",
              kPoints, Measurements::kOutputSize, noise, chain.tangent_size());
  std::printf("dead-reckoning start: rms error %.4f, max violation %.3g\n", RmsError(x0),
              chain.MaxViolation(x0));

  cmc::Vector<3 * kPoints> x_lm = x0;
  cmc::LevenbergMarquardt<> lm;
  const cmc::Summary s_lm = progress ? lm.Solve(chain, cost, &x_lm, cmc::PrintProgress{std::cout})
                                     : lm.Solve(chain, cost, &x_lm);
  std::printf("\nLevenberg-Marquardt\n%s\n", s_lm.FullReport().c_str());

  cmc::Vector<3 * kPoints> x_gd = x0;
  cmc::GradientDescent<> gd;
  gd.options.max_iterations = 20000;
  gd.options.gradient_tolerance = 1e-8;
  const cmc::Summary s_gd = progress ? gd.Solve(chain, cost, &x_gd, cmc::PrintProgress{std::cout})
                                     : gd.Solve(chain, cost, &x_gd);
  std::printf("Gradient descent\n%s\n", s_gd.FullReport().c_str());

  std::printf("LM: %s\nGD: %s\n", s_lm.BriefReport().c_str(), s_gd.BriefReport().c_str());
  std::printf("rms error vs ground truth: LM %.4f, GD %.4f; |x_LM - x_GD|_inf %.2e\n",
              RmsError(x_lm), RmsError(x_gd), (x_lm - x_gd).cwiseAbs().maxCoeff());
  std::printf("final max violation: LM %.2e, GD %.2e\n", chain.MaxViolation(x_lm),
              chain.MaxViolation(x_gd));
  const auto done = [](const cmc::Summary& s) {  // stationary, or f no longer changing
    return s.IsSolutionUsable() &&
           (s.converged() || s.termination == cmc::TerminationType::kFunctionTolerance);
  };
  const bool ok = done(s_lm) && done(s_gd) && s_lm.iterations < s_gd.iterations;
  std::printf("LM needed %d iterations, GD %d: %s\n", s_lm.iterations, s_gd.iterations,
              ok ? "LM converges in fewer iterations" : "UNEXPECTED");
  return ok ? 0 : 1;
}
