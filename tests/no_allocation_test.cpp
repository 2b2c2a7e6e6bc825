// tests/no_allocation_test.cpp: the fixed-size kernels, and whole solves by the three drivers,
// never touch the heap.
//
// This is what compile-time sizes buy (a 1 kHz control loop cannot afford malloc), and unlike a
// timing ratio it does not move with the machine. The program replaces malloc, counts the calls
// made while a kernel runs, and fails when a fixed-size kernel makes any. The Dynamic twins
// must allocate: that shows the counter sees Eigen's allocations at all.
//
// A plain program (no Catch2): the malloc replacement is process-wide, and a small binary keeps
// it away from the rest of the suite. Under AddressSanitizer, which owns malloc, it only says so.
#include <cstdio>
#include <cstdlib>
#include <string>

#include <cmc/cmc.hpp>

#include "test_problems.hpp"

#if defined(__SANITIZE_ADDRESS__)
#define CMC_COUNT_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define CMC_COUNT_MALLOC 0
#endif
#endif
#ifndef CMC_COUNT_MALLOC
#define CMC_COUNT_MALLOC 1
#endif

namespace {
bool g_counting = false;
long g_mallocs = 0;
}  // namespace

#if CMC_COUNT_MALLOC
// glibc's own allocator under its internal name; free, calloc and realloc stay glibc's, which
// is consistent because every block still comes from the same allocator. operator new calls
// malloc, so C++ allocations are counted too.
extern "C" void* __libc_malloc(std::size_t size);
extern "C" void* malloc(std::size_t size) {
  if (g_counting) ++g_mallocs;
  return __libc_malloc(size);
}
#endif

namespace {

int g_failures = 0;

// Runs f once untimed (so that buffers sized on first use exist), then counts a second run.
template <class F>
long MallocsOf(F&& f) {
  f();
  g_mallocs = 0;
  g_counting = true;
  f();
  g_counting = false;
  return g_mallocs;
}

void Expect(bool ok, const std::string& what) {
  std::printf("%s %s\n", ok ? "ok  " : "FAIL", what.c_str());
  if (!ok) ++g_failures;
}

// Linearize, cone projection, retraction and projection at x, along v, for one CMC.
template <class M, class Cost>
void CheckKernels(const std::string& name, const M& m, const Cost& cost,
                  const typename M::Point& x, const typename M::Point& step, bool fixed) {
  using Point = typename M::Point;
  const cmc::Tolerances tol;
  const cmc::NewtonProjection policy;
  typename M::Frame frame{};
  if (!cmc::IsUsable(m.Linearize(x, tol, &frame))) {
    Expect(false, name + ": Linearize at the test point");
    return;
  }
  Point grad;
  double f = 0.0;
  typename M::Tangent theta;
  Point y = x;
  const Point v = m.ToAmbient(frame, typename M::Tangent(m.ToTangent(frame, step)));
  const Point outside = x + step;
  const auto expect = [&](const char* kernel, long n) {
    Expect(fixed ? n == 0 : n > 0, name + ": " + kernel + " made " + std::to_string(n) +
                                       " mallocs" + (fixed ? " (want 0)" : " (want > 0)"));
  };
  expect("Linearize", MallocsOf([&] { m.Linearize(x, tol, &frame); }));
  expect("cost gradient", MallocsOf([&] { cmc::EvaluateCostGradient(cost, x, &f, &grad); }));
  expect("ProjectOntoCone", MallocsOf([&] {
           m.ProjectOntoCone(&frame, typename M::Tangent(-m.ToTangent(frame, grad)), &theta);
         }));
  cmc::RetractionResult r;
  expect("Retract", MallocsOf([&] { r = m.Retract(policy, frame, v, &y); }));
  Expect(r.ok(), name + ": the retraction succeeded");
  expect("Project", MallocsOf([&] { r = m.Project(policy, outside, &y); }));
  Expect(r.ok(), name + ": the projection succeeded");
}

// A whole solve from x0 by each driver. It must converge (a solve that fails may allocate to
// describe the failure in Summary::message) and, with fixed sizes, make no allocation.
template <class M, class Cost, class Residual>
void CheckSolves(const std::string& name, const M& m, const Cost& cost, const Residual& residual,
                 const typename M::Point& x0, bool fixed) {
  typename M::Point x = x0;
  cmc::Summary s;
  const auto expect = [&](const char* driver, long n) {
    Expect(cmc_test::AtSolution(s), name + ": " + driver + " at the solution (" + s.BriefReport() + ")");
    Expect(fixed ? n == 0 : n > 0, name + ": " + driver + " solve made " + std::to_string(n) +
                                       " mallocs" + (fixed ? " (want 0)" : " (want > 0)"));
  };
  expect("GradientDescent", MallocsOf([&] {
           x = x0;
           s = cmc::GradientDescent<>{}.Solve(m, cost, &x);
         }));
  expect("TrustRegionNewton", MallocsOf([&] {
           x = x0;
           s = cmc::TrustRegionNewton<>{}.Solve(m, cost, &x);
         }));
  expect("LevenbergMarquardt", MallocsOf([&] {
           x = x0;
           s = cmc::LevenbergMarquardt<>{}.Solve(m, cmc::SumOfSquares{residual}, &x);
         }));
}

struct ProductCost {
  static constexpr int kInputSize = 15;
  static constexpr int kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<15, T>& x, cmc::Vector<1, T>& out) const {
    out[0] = 0.5 * x.squaredNorm() - x[1];
    return true;
  }
};

}  // namespace

int main() {
#if !CMC_COUNT_MALLOC
  std::printf("skipped: AddressSanitizer replaces malloc, so mallocs cannot be counted here\n");
  return 0;
#else
  // Half-sphere on the equator (z >= 0 active), stepping down through it.
  const cmc::Vector<3> hx(1.0, 0.0, 0.0), hstep(0.0, 0.3, -0.5);
  CheckKernels("half_sphere/fixed", cmc_test::MakeHalfSphere(), cmc_test::PotentialEnergy{}, hx,
               hstep, true);
  CheckKernels("half_sphere/dynamic", cmc_test::MakeHalfSphereDynamic(),
               cmc_test::DynamicCost<cmc_test::PotentialEnergy>{}, cmc::Vector<cmc::Dynamic>(hx),
               cmc::Vector<cmc::Dynamic>(hstep), false);
  // Big12 at its corner with all four inequalities active.
  cmc::Vector<12> bx, bstep;
  bx << 0.0, -0.5, 0.5, -1.0, 2.0, 0.0, -2.0, 0.0, 1.0, 1.0, 0.5, 0.5;
  bstep << 0.25, 0.5, 0.0, -1.0, 0.5, 0.5, -1.0, 0.5, 0.5, 0.5, 0.75, 0.75;
  bstep *= 0.2;
  CheckKernels("big12/fixed", cmc_test::MakeBig12(), cmc_test::Big12Pull{}, bx, bstep, true);
  CheckKernels("big12/dynamic", cmc_test::MakeBig12Dynamic(),
               cmc_test::DynamicCost<cmc_test::Big12Pull>{},
               cmc::Vector<cmc::Dynamic>(bx), cmc::Vector<cmc::Dynamic>(bstep), false);
  // A compile-time product of the two.
  const cmc::Product product{cmc_test::MakeHalfSphere(), cmc_test::MakeBig12()};
  using Product = std::decay_t<decltype(product)>;
  typename Product::Point px, pstep;
  px << hx, bx;
  pstep << hstep, bstep;
  CheckKernels("half_sphere x big12/fixed", product, ProductCost{}, px, pstep, true);

  // Whole solves: from the half-sphere's upper half toward an equator optimum, and from Big12's
  // interior to the corner where all four inequalities are active.
  const cmc_test::PotentialEnergy energy;  // 0.5 |x - (0, -2, -1)|^2
  const cmc_test::PullResidual<3> spring{energy.target};
  const cmc::Vector<3> hx0(0.6, 0.0, 0.8);
  CheckSolves("half_sphere/fixed", cmc_test::MakeHalfSphere(), energy, spring, hx0, true);
  const cmc::Vector<12> bx0 = cmc_test::Big12InteriorStart();
  const cmc_test::PullResidual<12> pull{cmc_test::Big12Pull::Target()};
  CheckSolves("big12/fixed", cmc_test::MakeBig12(), cmc_test::Big12Pull{}, pull, bx0, true);
  typename Product::Point px0;
  px0 << hx0, bx0;
  // ProductCost = 0.5 |r|^2 - 0.5 with this residual.
  const cmc_test::PullResidual<15> pull15{cmc::Vector<15>::Unit(1)};
  CheckSolves("half_sphere x big12/fixed", product, ProductCost{}, pull15, px0, true);
  // The Dynamic twin allocates (the counter sees a solve's allocations).
  CheckSolves("half_sphere/dynamic", cmc_test::MakeHalfSphereDynamic(),
              cmc_test::DynamicCost<cmc_test::PotentialEnergy>{}, cmc::AsDynamic(spring),
              cmc::Vector<cmc::Dynamic>(hx0), false);
  std::printf("%d failure(s)\n", g_failures);
  return g_failures == 0 ? 0 : 1;
#endif
}
