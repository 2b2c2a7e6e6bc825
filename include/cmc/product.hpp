// cmc/product.hpp: compile-time products of CMCs, M1 x M2 x ... (Product), the power M^K with K
// fixed or known at run time (Power), and the unconstrained block R^N (Euclidean).
//
//   cmc::Product both{half_sphere, dome};            // ambient 3 + 3, tangent 2 + 3
//   static_assert(decltype(both)::kAmbientOffsets[1] == 3);
//   cmc::Power<decltype(half_sphere), 30> chain{half_sphere};        // 30 copies, fixed
//   cmc::Power<decltype(half_sphere), cmc::Dynamic> many{half_sphere, 1000};
//
// A product point is the concatenation of its factors' points; tangent coordinates likewise.
// Every operation acts factor by factor, as Algorithm 1 does: the tangent basis is block
// diagonal, the cone is the product of cones, the gradient QP splits into one small QP per
// factor, and a retraction succeeds only when every factor's retraction succeeds (otherwise the
// whole point is left untouched). Products nest: a factor may itself be a Product or a Power.
#pragma once

#include <array>
#include <cstddef>
#include <string>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "cmc/functor.hpp"
#include "cmc/qp.hpp"
#include "cmc/retraction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// R^N without constraints (e.g. the unconstrained variables of a problem).
template <int N>
class Euclidean {
 public:
  static constexpr int kAmbientSize = N;
  static constexpr int kTangentSize = N;
  static constexpr int kNumEqualities = 0;
  static constexpr int kNumInequalities = 0;
  using Point = Vector<N>;
  using Tangent = Vector<N>;
  struct Frame {
    Point x;
  };

  Euclidean() : size_(N == Dynamic ? 0 : N) {}
  explicit Euclidean(int size) : size_(size) {}
  int ambient_size() const { return size_; }
  int tangent_size() const { return size_; }
  int num_inequalities() const { return 0; }
  int num_equalities() const { return 0; }
  bool IsValid(std::string* why = nullptr) const {
    if (size_ > 0 && (N == Dynamic || size_ == N)) return true;
    if (why != nullptr) *why = "cmc: Euclidean block with a non-positive size";
    return false;
  }
  FrameStatus Linearize(const Point& x, const Tolerances&, Frame* frame) const {
    frame->x = x;
    return internal::AllFinite(x) ? FrameStatus::kOk : FrameStatus::kEvaluationFailed;
  }
  Point ToAmbient(const Frame&, const Tangent& theta) const { return theta; }
  Tangent ToTangent(const Frame&, const Point& ambient) const { return ambient; }
  QpInfo ProjectOntoCone(Frame*, const Tangent& d, Tangent* theta) const {
    *theta = d;
    return QpInfo{};
  }
  double MaxViolation(const Point& x) const {
    return internal::AllFinite(x) ? 0.0 : std::numeric_limits<double>::infinity();
  }
  EvalStatus DescribeFailure(const Point& x, std::string* where) const {
    if (internal::AllFinite(x)) return EvalStatus::kOk;
    *where = "an unconstrained block holds NaN or Inf";
    return EvalStatus::kNonFinite;
  }
  template <class Out>
  void AppendActiveSet(const Frame&, int, Out*) const {}
  void EstimateEqualityMultipliers(Frame*, const Point&) const {}
  EvalStatus ConstraintGradientTimesMultipliers(const Frame&, const Point& y, Point* out) const {
    *out = Point::Zero(y.size());
    return EvalStatus::kOk;
  }
  template <class GMat, class GVec>
  void InequalityRows(const Frame&, int, int, GMat*, GVec*) const {}
  template <class Square>
  EvalStatus SubtractConstraintCurvature(const Frame&, const Point&, int, Square*, int*) const {
    return EvalStatus::kOk;
  }
  template <class MuVec>
  void InequalityMultipliers(const Frame&, int, MuVec*) const {}
  template <class NuVec>
  void EqualityMultipliers(const Frame&, int, NuVec*) const {}
  template <class Policy>
  RetractionResult Retract(const Policy&, const Frame& frame, const Point& v, Point* y) const {
    RetractionResult r;
    if (!internal::AllFinite(v)) {
      r.status = RetractionStatus::kEvaluationFailed;
      return r;
    }
    *y = frame.x + v;
    return r;
  }
  template <class Policy>
  RetractionResult Project(const Policy&, const Point& z, Point* y,
                           const Point* = nullptr) const {
    RetractionResult r;
    if (!internal::AllFinite(z)) {
      r.status = RetractionStatus::kEvaluationFailed;
      return r;
    }
    *y = z;
    return r;
  }

 private:
  int size_;
};

namespace internal {

template <int Size, class V>
auto Segment(V& v, int offset, int size) {
  if constexpr (Size == Dynamic) {
    return v.segment(offset, size);
  } else {
    (void)size;
    return v.template segment<Size>(offset);
  }
}

inline FrameStatus Worse(FrameStatus a, FrameStatus b) {
  auto rank = [](FrameStatus s) {
    switch (s) {
      case FrameStatus::kOk: return 0;
      case FrameStatus::kActiveRankDeficient: return 1;
      case FrameStatus::kEqualityRankDeficient: return 2;
      case FrameStatus::kEvaluationFailed: return 3;
    }
    return 3;
  };
  return rank(b) > rank(a) ? b : a;
}

inline void Merge(QpInfo* total, const QpInfo& part) {
  total->iterations += part.iterations;
  if (total->status == QpStatus::kSolved) total->status = part.status;
}

struct Offsets {
  int ambient = 0;
  int tangent = 0;
  int equality = 0;
  int inequality = 0;
};

// The factor-by-factor operations shared by Product and Power. Derived provides
// ForEach(fn) calling fn(index, factor, offsets) and Get(frame, index).
template <class Derived>
class Composite {
 public:
  template <class P, class F>
  FrameStatus Linearize(const P& x, const Tolerances& tol, F* frame) const {
    Derived::Prepare(frame, self());
    FrameStatus worst = FrameStatus::kOk;
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Point xi = Segment<Mi::kAmbientSize>(x, o.ambient, m.ambient_size());
      worst = Worse(worst, m.Linearize(xi, tol, &Derived::Get(*frame, i)));
    });
    return worst;
  }

  template <class F, class T>
  auto ToAmbient(const F& frame, const T& theta) const {
    typename Derived::Point v(self().ambient_size());
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Tangent ti = Segment<Mi::kTangentSize>(theta, o.tangent, m.tangent_size());
      Segment<Mi::kAmbientSize>(v, o.ambient, m.ambient_size()) =
          m.ToAmbient(Derived::Get(frame, i), ti);
    });
    return v;
  }

  template <class F, class P>
  auto ToTangent(const F& frame, const P& ambient) const {
    typename Derived::Tangent d(self().tangent_size());
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Point ai = Segment<Mi::kAmbientSize>(ambient, o.ambient, m.ambient_size());
      Segment<Mi::kTangentSize>(d, o.tangent, m.tangent_size()) =
          m.ToTangent(Derived::Get(frame, i), ai);
    });
    return d;
  }

  template <class F, class T>
  QpInfo ProjectOntoCone(F* frame, const T& d, T* theta) const {
    QpInfo total;
    theta->resize(self().tangent_size());
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Tangent di = Segment<Mi::kTangentSize>(d, o.tangent, m.tangent_size());
      typename Mi::Tangent ti;
      Merge(&total, m.ProjectOntoCone(&Derived::Get(*frame, i), di, &ti));
      Segment<Mi::kTangentSize>(*theta, o.tangent, m.tangent_size()) = ti;
    });
    return total;
  }

  template <class P>
  double MaxViolation(const P& x) const {
    double v = 0.0;
    self().ForEach([&](auto, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Point xi = Segment<Mi::kAmbientSize>(x, o.ambient, m.ambient_size());
      v = std::max(v, m.MaxViolation(xi));
    });
    return v;
  }

  // The first factor whose functors cannot be evaluated at x, described for a message.
  template <class P>
  EvalStatus DescribeFailure(const P& x, std::string* where) const {
    EvalStatus status = EvalStatus::kOk;
    int index = 0;
    self().ForEach([&](auto, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      if (status == EvalStatus::kOk) {
        const typename Mi::Point xi = Segment<Mi::kAmbientSize>(x, o.ambient, m.ambient_size());
        std::string inner;
        status = m.DescribeFailure(xi, &inner);
        if (status != EvalStatus::kOk) *where = "factor " + std::to_string(index) + ": " + inner;
      }
      ++index;
    });
    return status;
  }

  template <class F, class P>
  void EstimateEqualityMultipliers(F* frame, const P& grad) const {
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      const typename Mi::Point gi = Segment<Mi::kAmbientSize>(grad, o.ambient, m.ambient_size());
      m.EstimateEqualityMultipliers(&Derived::Get(*frame, i), gi);
    });
  }

  template <class F, class P>
  EvalStatus ConstraintGradientTimesMultipliers(const F& frame, const P& y, P* out) const {
    EvalStatus status = EvalStatus::kOk;
    out->setZero(self().ambient_size());
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      if (status != EvalStatus::kOk) return;
      const typename Mi::Point yi = Segment<Mi::kAmbientSize>(y, o.ambient, m.ambient_size());
      typename Mi::Point oi;
      status = m.ConstraintGradientTimesMultipliers(Derived::Get(frame, i), yi, &oi);
      if (status == EvalStatus::kOk)
        Segment<Mi::kAmbientSize>(*out, o.ambient, m.ambient_size()) = oi;
    });
    return status;
  }

  template <class F, class P, class Square>
  EvalStatus SubtractConstraintCurvature(const F& frame, const P& x, int offset, Square* A,
                                         int* evaluations) const {
    EvalStatus status = EvalStatus::kOk;
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      if (status != EvalStatus::kOk) return;
      const typename Mi::Point xi = Segment<Mi::kAmbientSize>(x, o.ambient, m.ambient_size());
      status = m.SubtractConstraintCurvature(Derived::Get(frame, i), xi, offset + o.tangent, A,
                                             evaluations);
    });
    return status;
  }

  template <class F, class GMat, class GVec>
  void InequalityRows(const F& frame, int row, int col, GMat* G, GVec* g) const {
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      m.InequalityRows(Derived::Get(frame, i), row + o.inequality, col + o.tangent, G, g);
    });
  }

  template <class F, class MuVec>
  void InequalityMultipliers(const F& frame, int row, MuVec* mu) const {
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      m.InequalityMultipliers(Derived::Get(frame, i), row + o.inequality, mu);
    });
  }
  template <class F, class NuVec>
  void EqualityMultipliers(const F& frame, int row, NuVec* nu) const {
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      m.EqualityMultipliers(Derived::Get(frame, i), row + o.equality, nu);
    });
  }

  int num_equalities() const {
    int total = 0;
    self().ForEach([&](auto, const auto& m, const Offsets&) { total += m.num_equalities(); });
    return total;
  }

  template <class F, class Out>
  void AppendActiveSet(const F& frame, int offset, Out* out) const {
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      m.AppendActiveSet(Derived::Get(frame, i), offset + o.inequality, out);
    });
  }

  template <class Policy, class F, class P>
  RetractionResult Retract(const Policy& policy, const F& frame, const P& v, P* y) const {
    RetractionResult total;
    P out(self().ambient_size());
    self().ForEach([&](auto i, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      if (!total.ok()) return;
      const typename Mi::Point vi = Segment<Mi::kAmbientSize>(v, o.ambient, m.ambient_size());
      typename Mi::Point yi;
      total.Merge(m.Retract(policy, Derived::Get(frame, i), vi, &yi));
      if (total.ok()) Segment<Mi::kAmbientSize>(out, o.ambient, m.ambient_size()) = yi;
    });
    if (total.ok()) *y = out;
    return total;
  }

  template <class Policy, class P>
  RetractionResult Project(const Policy& policy, const P& z, P* y,
                           const P* descent = nullptr) const {
    RetractionResult total;
    P out(self().ambient_size());
    self().ForEach([&](auto, const auto& m, const Offsets& o) {
      using Mi = std::decay_t<decltype(m)>;
      if (!total.ok()) return;
      const typename Mi::Point zi = Segment<Mi::kAmbientSize>(z, o.ambient, m.ambient_size());
      typename Mi::Point yi, di;
      if (descent != nullptr) di = Segment<Mi::kAmbientSize>(*descent, o.ambient, m.ambient_size());
      total.Merge(m.Project(policy, zi, &yi, descent != nullptr ? &di : nullptr));
      if (total.ok()) Segment<Mi::kAmbientSize>(out, o.ambient, m.ambient_size()) = yi;
    });
    if (total.ok()) *y = out;
    return total;
  }

  bool IsValid(std::string* why = nullptr) const {
    bool ok = true;
    self().ForEach([&](auto, const auto& m, const Offsets&) {
      if (ok) ok = m.IsValid(why);
    });
    return ok;
  }

 private:
  const Derived& self() const { return static_cast<const Derived&>(*this); }
};

template <class... Ms>
constexpr std::array<int, sizeof...(Ms)> PrefixSums(std::array<int, sizeof...(Ms)> sizes) {
  std::array<int, sizeof...(Ms)> out{};
  int total = 0;
  for (std::size_t i = 0; i < sizes.size(); ++i) {
    out[i] = total;
    total = SizeAdd(total, sizes[i]);
  }
  return out;
}

}  // namespace internal

/// M1 x M2 x ... with compile-time sizes and offsets (Dynamic past a run-time-size factor).
template <class... Ms>
class Product : public internal::Composite<Product<Ms...>> {
  static_assert(sizeof...(Ms) > 0, "cmc: a Product needs at least one factor");

 public:
  static constexpr int kNumFactors = sizeof...(Ms);
  static constexpr int kAmbientSize = [] {
    int t = 0;
    ((t = internal::SizeAdd(t, Ms::kAmbientSize)), ...);
    return t;
  }();
  static constexpr int kTangentSize = [] {
    int t = 0;
    ((t = internal::SizeAdd(t, Ms::kTangentSize)), ...);
    return t;
  }();
  static constexpr int kNumInequalities = [] {
    int t = 0;
    ((t = internal::SizeAdd(t, Ms::kNumInequalities)), ...);
    return t;
  }();
  static constexpr int kNumEqualities = [] {
    int t = 0;
    ((t = internal::SizeAdd(t, Ms::kNumEqualities)), ...);
    return t;
  }();
  /// Where factor i starts in a product point / tangent vector (Dynamic after a run-time size).
  static constexpr std::array<int, kNumFactors> kAmbientOffsets =
      internal::PrefixSums<Ms...>({Ms::kAmbientSize...});
  static constexpr std::array<int, kNumFactors> kTangentOffsets =
      internal::PrefixSums<Ms...>({Ms::kTangentSize...});

  using Point = Vector<kAmbientSize>;
  using Tangent = Vector<kTangentSize>;
  using Frame = std::tuple<typename Ms::Frame...>;

  explicit Product(Ms... factors) : factors_(std::move(factors)...) {}

  template <std::size_t I>
  const auto& factor() const {
    return std::get<I>(factors_);
  }

  int ambient_size() const { return Sum([](const auto& m) { return m.ambient_size(); }); }
  int tangent_size() const { return Sum([](const auto& m) { return m.tangent_size(); }); }
  int num_inequalities() const { return Sum([](const auto& m) { return m.num_inequalities(); }); }

  template <class Fn>
  void ForEach(Fn&& fn) const {
    internal::Offsets o;
    ForEachImpl(fn, o, std::index_sequence_for<Ms...>{});
  }

  template <class F, std::size_t I>
  static auto& Get(F& frame, std::integral_constant<std::size_t, I>) {
    return std::get<I>(frame);
  }
  static void Prepare(Frame*, const Product&) {}

 private:
  template <class Fn, std::size_t... I>
  void ForEachImpl(Fn& fn, internal::Offsets& o, std::index_sequence<I...>) const {
    ((fn(std::integral_constant<std::size_t, I>{}, std::get<I>(factors_), o),
      o.ambient += std::get<I>(factors_).ambient_size(),
      o.tangent += std::get<I>(factors_).tangent_size(),
      o.equality += std::get<I>(factors_).num_equalities(),
      o.inequality += std::get<I>(factors_).num_inequalities()),
     ...);
  }
  template <class Fn>
  int Sum(Fn fn) const {
    return std::apply([&](const auto&... m) { return (fn(m) + ...); }, factors_);
  }

  std::tuple<Ms...> factors_;
};

template <class... Ms>
Product(Ms...) -> Product<Ms...>;

/// M^K: K copies of one CMC type (each copy may hold different functor parameters).
/// K = cmc::Dynamic gives a run-time count.
template <class M, int K>
class Power : public internal::Composite<Power<M, K>> {
 public:
  static constexpr int kNumFactors = K;
  static constexpr int kAmbientSize = internal::SizeMul(K, M::kAmbientSize);
  static constexpr int kTangentSize = internal::SizeMul(K, M::kTangentSize);
  static constexpr int kNumInequalities = internal::SizeMul(K, M::kNumInequalities);
  static constexpr int kNumEqualities = internal::SizeMul(K, M::kNumEqualities);
  using Point = Vector<kAmbientSize>;
  using Tangent = Vector<kTangentSize>;
  using Container = std::conditional_t<K == Dynamic, std::vector<M>, std::array<M, (K > 0 ? K : 1)>>;
  using Frame = std::conditional_t<K == Dynamic, std::vector<typename M::Frame>,
                                   std::array<typename M::Frame, (K > 0 ? K : 1)>>;
  static_assert(K == Dynamic || K > 0, "cmc: Power<M, K> needs K > 0 or cmc::Dynamic");
  static_assert(!std::is_const_v<M> && !std::is_reference_v<M>,
                "cmc: Power<M, K> needs a plain manifold type; for a const object m write "
                "cmc::Power<std::decay_t<decltype(m)>, K>");

  /// K copies of `m` (for K = Dynamic pass the count).
  explicit Power(const M& m, int count = (K == Dynamic ? 0 : K)) {
    if constexpr (K == Dynamic) {
      factors_.assign(static_cast<std::size_t>(count > 0 ? count : 0), m);
    } else {
      (void)count;
      factors_.fill(m);
    }
    CountSizes();
  }
  /// Distinct copies (e.g. different parameters per time step). With run-time sizes the copies
  /// may differ in size (knots with different contact sets): every size below is a sum over
  /// the factors.
  explicit Power(Container factors) : factors_(std::move(factors)) { CountSizes(); }

  int count() const { return static_cast<int>(factors_.size()); }
  bool IsValid(std::string* why = nullptr) const {
    if (factors_.empty()) {
      if (why != nullptr) *why = "cmc: a Power with no factors";
      return false;
    }
    return internal::Composite<Power<M, K>>::IsValid(why);
  }
  const M& factor(int i) const { return factors_[static_cast<std::size_t>(i)]; }
  int ambient_size() const { return ambient_size_; }
  int tangent_size() const { return tangent_size_; }
  int num_inequalities() const { return num_inequalities_; }

  // Linearize sizes a run-time-length frame itself, so a default-constructed Frame works.
  static void Prepare(Frame* frame, const Power& self) {
    if constexpr (K == Dynamic) frame->resize(self.factors_.size());
  }

  template <class Fn>
  void ForEach(Fn&& fn) const {
    internal::Offsets o;
    for (std::size_t i = 0; i < factors_.size(); ++i) {
      fn(i, factors_[i], o);
      o.ambient += factors_[i].ambient_size();
      o.tangent += factors_[i].tangent_size();
      o.equality += factors_[i].num_equalities();
      o.inequality += factors_[i].num_inequalities();
    }
  }

  template <class F>
  static auto& Get(F& frame, std::size_t i) {
    return frame[i];
  }

 private:
  void CountSizes() {
    ambient_size_ = tangent_size_ = num_inequalities_ = 0;
    for (const M& m : factors_) {
      ambient_size_ += m.ambient_size();
      tangent_size_ += m.tangent_size();
      num_inequalities_ += m.num_inequalities();
    }
  }

  Container factors_;
  int ambient_size_ = 0;
  int tangent_size_ = 0;
  int num_inequalities_ = 0;
};

}  // namespace cmc
