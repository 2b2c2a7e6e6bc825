// cmc/manifold.hpp: a constraint manifold with corners, M = {x : h(x) = 0, g(x) >= 0} (eq. 2),
// built at compile time from equality and inequality functors.
//
//   struct UnitSphere { ... };   // h(x) = |x|^2 - 1   (see cmc/functor.hpp for the form)
//   struct Upper { ... };        // g(x) = x_z >= 0
//   cmc::Cmc half_sphere{cmc::Equalities{UnitSphere{}}, cmc::Inequalities{Upper{}}};
//   static_assert(decltype(half_sphere)::kTangentSize == 2);
//
// Every functor of one Cmc takes the whole point x (all kInputSize agree); their outputs are
// stacked in the order given: h = [h_1; h_2; ...], g = [g_1; g_2; ...].
// A Cmc is also the one-factor case of the manifold interface the drivers use (Linearize,
// ToAmbient, ToTangent, ProjectOntoCone, Retract, Project); cmc/product.hpp composes it.
#pragma once

#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <type_traits>
#include <typeinfo>
#include <utility>

#include "cmc/functor.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// The equality functors of a Cmc: h_k(x) = 0.
template <class... Fs>
struct Equalities {
  std::tuple<Fs...> functors;
  Equalities() = default;
  template <class... Args, std::enable_if_t<(sizeof...(Args) > 0), int> = 0>
  explicit Equalities(Args... args) : functors(std::move(args)...) {}
};
template <class... Fs>
Equalities(Fs...) -> Equalities<Fs...>;

/// The inequality functors of a Cmc: g_l(x) >= 0.
template <class... Gs>
struct Inequalities {
  std::tuple<Gs...> functors;
  Inequalities() = default;
  template <class... Args, std::enable_if_t<(sizeof...(Args) > 0), int> = 0>
  explicit Inequalities(Args... args) : functors(std::move(args)...) {}
};
template <class... Gs>
Inequalities(Gs...) -> Inequalities<Gs...>;

namespace internal {

template <class... Fs>
constexpr int SumOutputSizes() {
  int total = 0;
  bool dynamic = false;
  ((FunctorTraits<Fs>::kOutputSize == Dynamic ? (dynamic = true)
                                               : (total += FunctorTraits<Fs>::kOutputSize, false)),
   ...);
  return dynamic ? Dynamic : total;
}

constexpr int kSizesDisagree = -2;  // Dynamic is -1

template <class... Fs>
constexpr int CommonInputSize() {
  int size = 0;  // 0: no functor seen yet
  bool agree = true;
  ((size == 0 ? (size = FunctorTraits<Fs>::kInputSize, true)
              : (agree = agree && size == FunctorTraits<Fs>::kInputSize)),
   ...);
  return agree ? size : kSizesDisagree;
}

template <class Tuple, class Fn, std::size_t... I>
void ForEachInTuple(Tuple& t, Fn&& fn, std::index_sequence<I...>) {
  (fn(std::get<I>(t)), ...);
}
template <class... Ts, class Fn>
void ForEachInTuple(const std::tuple<Ts...>& t, Fn&& fn) {
  ForEachInTuple(t, fn, std::index_sequence_for<Ts...>{});
}

// Evaluates each functor of `fs` into its rows of y (and of J when given).
template <class Tuple, class X, class Y, class Jac>
EvalStatus EvaluateStack(const Tuple& fs, const X& x, Y* y, Jac* J, int rows) {
  y->resize(rows);
  if (J != nullptr) J->resize(rows, x.size());
  EvalStatus status = EvalStatus::kOk;
  int offset = 0;
  ForEachInTuple(fs, [&](const auto& f) {
    using F = std::decay_t<decltype(f)>;
    constexpr int Out = FunctorTraits<F>::kOutputSize;
    constexpr int In = FunctorTraits<F>::kInputSize;
    if (status != EvalStatus::kOk) return;
    const int m = OutputSize(f);
    Vector<Out> yi;
    if (J == nullptr) {
      status = Evaluate(f, x, &yi);
    } else {
      Matrix<Out, In> Ji;
      status = EvaluateJacobian(f, x, &yi, &Ji);
      // Entry loops: a block assignment is a set of instantiations per functor size.
      if (status == EvalStatus::kOk) internal::CopyInto(Ji, offset, 0, J);
    }
    if (status == EvalStatus::kOk) internal::CopyInto(yi, offset, 0, y);
    offset += m;
  });
  return status;
}

template <class Policy, class M, class = void>
struct HasDescentProject : std::false_type {};
template <class Policy, class M>
struct HasDescentProject<Policy, M,
                         std::void_t<decltype(std::declval<const Policy&>().Project(
                             std::declval<const M&>(), std::declval<const typename M::Point&>(),
                             std::declval<typename M::Point*>(),
                             std::declval<const typename M::Point*>()))>> : std::true_type {};

}  // namespace internal

template <class Eqs, class Ineqs = Inequalities<>>
class Cmc;

template <class... Fs, class... Gs>
class Cmc<Equalities<Fs...>, Inequalities<Gs...>> {
  static_assert(sizeof...(Fs) + sizeof...(Gs) > 0,
                "cmc: a Cmc needs at least one functor; for an unconstrained block use "
                "cmc::Euclidean<N> (cmc/product.hpp)");
  static constexpr int kCommon = internal::CommonInputSize<Fs..., Gs...>();
  static_assert(kCommon != internal::kSizesDisagree,
                "cmc: every functor of one Cmc takes the whole point x, so their kInputSize must "
                "all be equal (make them all cmc::Dynamic to decide at run time)");

 public:
  static constexpr int kAmbientSize = kCommon;
  static constexpr int kNumEqualities = internal::SumOutputSizes<Fs...>();
  static constexpr int kNumInequalities = internal::SumOutputSizes<Gs...>();
  static constexpr int kTangentSize = internal::SizeSub(kAmbientSize, kNumEqualities);
  static_assert(kTangentSize == Dynamic || kTangentSize >= 0,
                "cmc: more equality outputs than variables: the manifold would be empty or "
                "rank-deficient (eq. 5)");
  static_assert(kTangentSize != 0,
                "cmc: as many equality outputs as variables: M is a set of isolated points "
                "(tangent size 0) and there is nothing to optimize; find the point with "
                "NewtonProjection's Project on a Cmc of cmc::Dynamic sizes, or drop an equality");

  using Point = Vector<kAmbientSize>;
  using Tangent = Vector<kTangentSize>;
  using Frame = TangentSpace<Cmc>;
  using EqualityValues = Vector<kNumEqualities>;
  using InequalityValues = Vector<kNumInequalities>;
  using EqualityJacobian = Matrix<kNumEqualities, kAmbientSize>;
  using InequalityJacobian = Matrix<kNumInequalities, kAmbientSize>;

  Cmc() { CountRows(); }
  Cmc(Equalities<Fs...> eqs, Inequalities<Gs...> ineqs)
      : equalities_(std::move(eqs.functors)), inequalities_(std::move(ineqs.functors)) {
    CountRows();
  }
  explicit Cmc(Equalities<Fs...> eqs) : Cmc(std::move(eqs), Inequalities<Gs...>{}) {}
  explicit Cmc(Inequalities<Gs...> ineqs) : Cmc(Equalities<Fs...>{}, std::move(ineqs)) {}

  int ambient_size() const { return ambient_size_; }
  int num_equalities() const { return num_equalities_; }
  int num_inequalities() const { return num_inequalities_; }
  int tangent_size() const { return ambient_size_ - num_equalities_; }
  static constexpr int num_factors() { return 1; }

  /// False (with the reason) when run-time sizes disagree; drivers check this first.
  bool IsValid(std::string* why = nullptr) const {
    if (!consistent_ || ambient_size_ <= 0) {
      if (why != nullptr) *why = "cmc: the functors of a Cmc report different input sizes";
      return false;
    }
    if (num_equalities_ > ambient_size_) {
      if (why != nullptr) *why = "cmc: more equalities than variables";
      return false;
    }
    return true;
  }

  EvalStatus Evaluate(const Point& x, EqualityValues* h, InequalityValues* g) const {
    if (x.size() != ambient_size_) return EvalStatus::kWrongSize;
    const EvalStatus s = internal::EvaluateStack(equalities_, x, h,
                                                 static_cast<EqualityJacobian*>(nullptr),
                                                 num_equalities_);
    if (s != EvalStatus::kOk) return s;
    return internal::EvaluateStack(inequalities_, x, g, static_cast<InequalityJacobian*>(nullptr),
                                   num_inequalities_);
  }

  EvalStatus EvaluateJacobians(const Point& x, EqualityValues* h, InequalityValues* g,
                               EqualityJacobian* J_h_x, InequalityJacobian* J_g_x) const {
    if (x.size() != ambient_size_) return EvalStatus::kWrongSize;
    const EvalStatus s = internal::EvaluateStack(equalities_, x, h, J_h_x, num_equalities_);
    if (s != EvalStatus::kOk) return s;
    return internal::EvaluateStack(inequalities_, x, g, J_g_x, num_inequalities_);
  }

  /// The first functor that cannot be evaluated (value and Jacobian) at x, described for a
  /// message: "inequality functor 2 of 3 (rows 4-5, type Foo): functor produced NaN or Inf".
  /// kOk, and *where untouched, when every functor can.
  EvalStatus DescribeFailure(const Point& x, std::string* where) const {
    if (x.size() != ambient_size_) {
      *where = "x has " + std::to_string(x.size()) + " entries, the functors take " +
               std::to_string(ambient_size_);
      return EvalStatus::kWrongSize;
    }
    EvalStatus status = EvalStatus::kOk;
    auto scan = [&](const auto& functors, const char* kind) {
      constexpr int count = static_cast<int>(std::tuple_size_v<std::decay_t<decltype(functors)>>);
      int index = 0, row = 0;
      internal::ForEachInTuple(functors, [&](const auto& f) {
        using F = std::decay_t<decltype(f)>;
        const int m = OutputSize(f);
        if (status == EvalStatus::kOk) {
          Vector<FunctorTraits<F>::kOutputSize> y;
          Matrix<FunctorTraits<F>::kOutputSize, FunctorTraits<F>::kInputSize> J;
          status = EvaluateJacobian(f, x, &y, &J);
          if (status != EvalStatus::kOk) {
            bool nan = false;
            if (status == EvalStatus::kNonFinite && y.size() == m)
              for (int i = 0; i < m; ++i) nan = nan || std::isnan(y[i]);
            *where = internal::FunctorFailure(kind, index, count, row, m, typeid(F).name(),
                                              status, nan);
          }
        }
        ++index;
        row += m;
      });
    };
    scan(equalities_, "equality");
    if (status == EvalStatus::kOk) scan(inequalities_, "inequality");
    return status;
  }

  /// max(|h|_inf, max(-g, 0)); +inf when the functors cannot be evaluated at x.
  double MaxViolation(const Point& x) const {
    EqualityValues h;
    InequalityValues g;
    if (Evaluate(x, &h, &g) != EvalStatus::kOk) return std::numeric_limits<double>::infinity();
    return Violation(h, g);
  }

  static double Violation(const EqualityValues& h, const InequalityValues& g) {
    double v = 0.0;
    if (h.size() > 0) v = h.cwiseAbs().maxCoeff();
    if (g.size() > 0) v = std::max(v, -g.minCoeff());
    return v;
  }

  // ---- the manifold interface (shared with Product and Power) ----

  /// The CMC at x (eq. 3-8). Keeps the cone warm start already in *frame.
  FrameStatus Linearize(const Point& x, const Tolerances& tol, Frame* frame) const {
    return ComputeTangentSpace(*this, x, tol, frame);
  }

  /// v = B theta.
  Point ToAmbient(const Frame& frame, const Tangent& theta) const {
    return internal::Mul(frame.basis, theta);
  }

  /// B^T grad f (eq. 9): the differential in tangent coordinates.
  Tangent ToTangent(const Frame& frame, const Point& ambient) const {
    return internal::Mul(frame.basis.transpose(), ambient);
  }

  /// theta = argmin_{theta in Omega} |theta - d|^2 (eq. 10 with d = -B^T grad f gives the
  /// steepest feasible descent direction). Updates the frame's warm start and stores the
  /// multipliers (theta = d + K^T mu) in frame->cone_multipliers.
  QpInfo ProjectOntoCone(Frame* frame, const Tangent& d, Tangent* theta) const {
    if constexpr (kNumInequalities == 0) {
      *theta = d;
      return QpInfo{};
    } else {
      if (frame->active.size() == 0) {
        *theta = d;
        frame->cone_multipliers.resize(0);
        return QpInfo{};
      }
      return cmc::ProjectOntoCone(frame->cone, d, theta, &frame->cone_working_set,
                                  &frame->cone_multipliers);
    }
  }

  /// nu = argmin |J_h^T nu - (grad - J_g(active)^T mu)| with mu = frame->cone_multipliers
  /// (call after ProjectOntoCone of -B^T grad): the KKT multiplier estimates at the frame.
  void EstimateEqualityMultipliers(Frame* frame, const Point& grad) const {
    Point w = grad;
    if constexpr (kNumInequalities != 0) {
      for (int k = 0; k < frame->cone_multipliers.size(); ++k)
        w -= frame->cone_multipliers[k] * frame->J_g_x.row(frame->active[k]).transpose();
    }
    internal::SetZero(&frame->equality_multipliers, num_equalities_);
    if (num_equalities_ == 0) return;
    internal::ConstraintQrFor<Cmc> qr;
    qr.Compute(internal::StackGradients<Cmc>(frame->J_h_x, frame->J_g_x,
                                          IndexList<kNumInequalities>(0)),
               0.0);
    frame->equality_multipliers = qr.LeastSquares(w);
  }

  /// J_h(y)^T nu + J_g(y)(active)^T mu with the frame's multipliers, at any point y.
  EvalStatus ConstraintGradientTimesMultipliers(const Frame& frame, const Point& y,
                                                Point* out) const {
    EqualityValues h;
    InequalityValues g;
    EqualityJacobian Jh;
    InequalityJacobian Jg;
    const EvalStatus s = EvaluateJacobians(y, &h, &g, &Jh, &Jg);
    if (s != EvalStatus::kOk) return s;
    *out = internal::Zeros<Point>(y.size());
    if (num_equalities_ > 0 && frame.equality_multipliers.size() == num_equalities_)
      *out += internal::Mul(Jh.transpose(), frame.equality_multipliers);
    if constexpr (kNumInequalities != 0) {
      for (int k = 0; k < frame.cone_multipliers.size(); ++k)
        *out += frame.cone_multipliers[k] * Jg.row(frame.active[k]).transpose();
    }
    return EvalStatus::kOk;
  }

  /// A(offset.., offset..) -= B^T (sum nu_i hess h_i + sum mu_j hess g_j) B with the frame's
  /// multiplier estimates (EstimateEqualityMultipliers after ProjectOntoCone): the constraints'
  /// curvature in tangent coordinates, by forward differences of J_c^T (nu, mu) along the
  /// basis (backward where the functors cannot be evaluated ahead). One Jacobian evaluation per
  /// tangent direction, counted in *evaluations; none when every multiplier is zero.
  template <class Square>
  EvalStatus SubtractConstraintCurvature(const Frame& frame, const Point& x, int offset,
                                         Square* A, int* evaluations) const {
    const int n = tangent_size();
    Point c0;
    EvalStatus s = ConstraintGradientTimesMultipliers(frame, x, &c0);
    if (s != EvalStatus::kOk || n == 0 || c0.cwiseAbs().maxCoeff() == 0.0) return s;
    const double eps = 1.5e-8 * std::max(1.0, x.cwiseAbs().maxCoeff());
    Matrix<kTangentSize, kTangentSize> C(n, n);
    for (int j = 0; j < n; ++j) {
      const Point b = frame.basis.col(j);
      Point cj;
      double step = eps;
      s = ConstraintGradientTimesMultipliers(frame, internal::AddScaled(x, step, b), &cj);
      if (s != EvalStatus::kOk) {
        step = -eps;
        s = ConstraintGradientTimesMultipliers(frame, internal::AddScaled(x, step, b), &cj);
      }
      ++*evaluations;
      if (s != EvalStatus::kOk) return s;
      const Point dc = internal::DividedDifference(cj, c0, step);
      for (int i = 0; i < n; ++i) C(i, j) = internal::ColDot(frame.basis, i, dc);
    }
    internal::Symmetrize(&C);
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) (*A)(offset + i, offset + j) -= C(i, j);
    return EvalStatus::kOk;
  }

  /// Writes every inequality linearized in tangent coordinates, g + T theta >= 0 (T = J_g B),
  /// into rows [row, row + ng) and columns [col, col + n) of *G (pre-sized, zero elsewhere) and
  /// *g: the step QP's rows. Two kinds of rows are written as zero (no constraint), and left to
  /// the retraction, which enforces every inequality exactly: degenerate active rows (their
  /// cone row would be noise, see ComputeTangentSpace), and inactive rows whose boundary meets
  /// M at a shallow angle (|T_i| < kMinStepRowSine |grad g_i|): near a tangency their
  /// linearization would cap every step at half the distance to the touching point.
  template <class GMat, class GVec>
  void InequalityRows(const Frame& frame, int row, int col, GMat* G, GVec* g) const {
    if constexpr (kNumInequalities != 0) {
      const int ng = num_inequalities_;
      const int n = static_cast<int>(frame.basis.cols());
      internal::CopyInto(frame.tangent_rows, row, col, G);
      internal::CopyInto(frame.g, row, 0, g);
      for (int k = 0; k < frame.degenerate.size(); ++k)
        for (int j = 0; j < n; ++j) (*G)(row + frame.degenerate[k], col + j) = 0.0;
      for (int i = 0; i < ng; ++i) {
        if (frame.g[i] > 0.0 &&
            internal::RowNorm(frame.tangent_rows, i) < internal::kMinStepRowSine * frame.gradient_norms[i])
          for (int j = 0; j < n; ++j) (*G)(row + i, col + j) = 0.0;
      }
    } else {
      (void)frame, (void)row, (void)col, (void)G, (void)g;
    }
  }

  /// Writes the cone-projection multiplier of every inequality (zero when inactive or not
  /// blocking; call after ProjectOntoCone) into rows [row, row + ng) of *mu (pre-sized).
  template <class MuVec>
  void InequalityMultipliers(const Frame& frame, int row, MuVec* mu) const {
    if constexpr (kNumInequalities != 0) {
      // Plain loops over the compile-time count where there is one, here and below: GCC 12
      // warns (-Wstringop-overflow, -Warray-bounds) on Eigen's vectorized setZero of a
      // run-time segment of a 1-vector.
      const int ng = kNumInequalities != Dynamic ? kNumInequalities : num_inequalities_;
      for (int i = 0; i < ng; ++i) (*mu)[row + i] = 0.0;
      for (int k = 0; k < frame.cone_multipliers.size(); ++k)
        (*mu)[row + frame.active[k]] = frame.cone_multipliers[k];
    } else {
      (void)frame, (void)row, (void)mu;
    }
  }

  /// Writes the frame's equality multipliers (EstimateEqualityMultipliers) into rows
  /// [row, row + nh) of *nu (pre-sized).
  template <class NuVec>
  void EqualityMultipliers(const Frame& frame, int row, NuVec* nu) const {
    if constexpr (kNumEqualities != 0) {
      const int nh = kNumEqualities != Dynamic ? kNumEqualities : num_equalities_;
      const bool known = frame.equality_multipliers.size() == nh;
      for (int i = 0; i < nh; ++i)
        (*nu)[row + i] = known ? frame.equality_multipliers[i] : 0.0;
    } else {
      (void)frame, (void)row, (void)nu;
    }
  }

  /// Appends the indices of the active inequalities (the cone's and the degenerate ones, in
  /// increasing order), offset by `offset`.
  template <class Out>
  void AppendActiveSet(const Frame& frame, int offset, Out* out) const {
    int a = 0, d = 0;
    const int na = static_cast<int>(frame.active.size());
    const int nd = static_cast<int>(frame.degenerate.size());
    while (a < na || d < nd) {
      if (d >= nd || (a < na && frame.active[a] < frame.degenerate[d])) {
        out->push_back(offset + frame.active[a++]);
      } else {
        out->push_back(offset + frame.degenerate[d++]);
      }
    }
  }

  template <class Policy>
  RetractionResult Retract(const Policy& policy, const Frame& frame, const Point& v,
                           Point* y) const {
    return policy.Retract(*this, frame, v, y);
  }

  /// y = the nearest feasible point to z. `descent` (optional, e.g. -grad f at z) lets a policy
  /// that has to leave a singular point (where the Jacobian loses rank) leave downhill.
  template <class Policy>
  RetractionResult Project(const Policy& policy, const Point& z, Point* y,
                           const Point* descent = nullptr) const {
    if constexpr (internal::HasDescentProject<Policy, Cmc>::value) {
      return policy.Project(*this, z, y, descent);
    } else {
      (void)descent;
      return policy.Project(*this, z, y);
    }
  }

 private:
  void CountRows() {
    int n = -1;
    consistent_ = true;
    auto visit = [&](const auto& f) {
      const int in = InputSize(f);
      if (n == -1) n = in;
      consistent_ = consistent_ && in == n;
    };
    internal::ForEachInTuple(equalities_, visit);
    internal::ForEachInTuple(inequalities_, visit);
    ambient_size_ = n;
    num_equalities_ = 0;
    num_inequalities_ = 0;
    internal::ForEachInTuple(equalities_, [&](const auto& f) { num_equalities_ += OutputSize(f); });
    internal::ForEachInTuple(inequalities_,
                             [&](const auto& f) { num_inequalities_ += OutputSize(f); });
  }

  std::tuple<Fs...> equalities_;
  std::tuple<Gs...> inequalities_;
  int ambient_size_ = kAmbientSize == Dynamic ? 0 : kAmbientSize;
  int num_equalities_ = kNumEqualities == Dynamic ? 0 : kNumEqualities;
  int num_inequalities_ = kNumInequalities == Dynamic ? 0 : kNumInequalities;
  bool consistent_ = true;
};

template <class... Fs, class... Gs>
Cmc(Equalities<Fs...>, Inequalities<Gs...>) -> Cmc<Equalities<Fs...>, Inequalities<Gs...>>;
template <class... Fs>
Cmc(Equalities<Fs...>) -> Cmc<Equalities<Fs...>, Inequalities<>>;
template <class... Gs>
Cmc(Inequalities<Gs...>) -> Cmc<Equalities<>, Inequalities<Gs...>>;

}  // namespace cmc
