// cmc/cmc.hpp: the umbrella header. Includes every public cmc header except the optional
// NLopt policy (cmc/slsqp_projection.hpp), which needs libnlopt-cxx-dev.
//
//   #include <cmc/cmc.hpp>
//
//   struct UnitSphere {
//     static constexpr int kInputSize = 3, kOutputSize = 1;
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
//       h[0] = x.squaredNorm() - 1.0;
//       return true;
//     }
//   };
//   struct Upper {
//     static constexpr int kInputSize = 3, kOutputSize = 1;
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
//       g[0] = x[2];
//       return true;
//     }
//   };
//   struct Height {
//     static constexpr int kInputSize = 3, kOutputSize = 1;
//     template <class T>
//     bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& f) const {
//       f[0] = x[2] - 0.5 * x[1];
//       return true;
//     }
//   };
//
//   cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{Upper{}}};
//   cmc::Vector<3> x(0.6, 0.0, 0.8);
//   cmc::Summary s = cmc::GradientDescent<>{}.Solve(half_sphere, Height{}, &x);
//   // x = (0, 1, 0): on the equator, z >= 0 active
#pragma once

#include "cmc/autodiff.hpp"
#include "cmc/bounds.hpp"
#include "cmc/callbacks.hpp"
#include "cmc/cost.hpp"
#include "cmc/functor.hpp"
#include "cmc/gradient_descent.hpp"
#include "cmc/levenberg_marquardt.hpp"
#include "cmc/manifold.hpp"
#include "cmc/newton_projection.hpp"
#include "cmc/product.hpp"
#include "cmc/progress.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/small_vector.hpp"
#include "cmc/solver_summary.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/trust_region_newton.hpp"
#include "cmc/types.hpp"
