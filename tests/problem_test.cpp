// Tests of cmc/problem.hpp: components against an independent depth-first search, factor
// Jacobians against central differences (fixed and Dynamic blocks), the stacked sparse
// component Jacobian against a dense AD Jacobian of the same rows, costs, violations, every
// build error and evaluation failure channel, re-finalizing, and concurrent evaluation.
//
// Jet sizes instantiated here (compile time is a budget): 2, 3, 5, 6, 8, 12 for the factors'
// own blocks, one bounded Dynamic Jet (at most 8) and Jet<Dynamic> (Dynamic blocks and the
// dense reference Jacobians).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <type_traits>
#include <vector>

#include <catch2/catch.hpp>

#include <cmc/problem.hpp>
#include <cmc/sparse/parallel.hpp>

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ------------------------------------------------------------------------------ factors

// h = |a - b|^2 - d^2: two 3-blocks (Jet<6>).
struct Distance {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 3>;
  double d = 1.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<1, T>& h) const {
    h[0] = (a - b).squaredNorm() - d * d;
    return true;
  }
};

// Two nonlinear rows over a 3-block and a 2-block (Jet<5>).
struct Mixed32 {
  static constexpr int kOutputSize = 2;
  using Blocks = cmc::BlockSizes<3, 2>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<2, T>& b,
                  cmc::Vector<2, T>& out) const {
    using std::exp;
    using std::sin;
    out[0] = a[0] * b[1] + sin(a[2]) - b[0] * b[0];
    out[1] = exp(0.1 * a[1]) * b[1] - a[0] + 0.5;
    return true;
  }
};

// Three blocks (3, 2, 3), three rows (Jet<8>).
struct Triple {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 2, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, const cmc::Vector<2, T>& a,
                  const cmc::Vector<3, T>& q, cmc::Vector<3, T>& out) const {
    using std::cos;
    out[0] = p.dot(q) - a[0];
    out[1] = p[0] * a[1] * q[2] + cos(q[1]);
    out[2] = p[2] * q[0] - p[0] * q[2] + a[0] * a[1];
    return true;
  }
};

// One-block functors in the form of cmc/functor.hpp (kInputSize, no Blocks): Jet<3>.
struct UnitSphere {
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& h) const {
    h[0] = x.squaredNorm() - 1.0;
    return true;
  }
};
struct Height {  // g = z + 0.2 x y
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<1, T>& g) const {
    g[0] = x[2] + 0.2 * x[0] * x[1];
    return true;
  }
};

// A fixed 3-block and a Dynamic block (Jet<Dynamic>, derivatives on the heap).
struct DynamicTail {
  static constexpr int kOutputSize = 2;
  using Blocks = cmc::BlockSizes<3, cmc::Dynamic>;
  int n = 4;
  int block_size(int k) const { return k == 1 ? n : 3; }
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<cmc::Dynamic, T>& w,
                  cmc::Vector<2, T>& out) const {
    using std::sin;
    out[0] = w.squaredNorm() - a.squaredNorm();
    T s = w[0] * a[0];
    for (int i = 1; i < w.size(); ++i) s += sin(w[i]) * a[i % 3];
    out[1] = s;
    return true;
  }
};

// A Dynamic block first, a Dynamic output, AD bounded by kMaxInputSize (stack Jets).
struct BoundedHead {
  static constexpr int kOutputSize = cmc::Dynamic;
  static constexpr int kMaxInputSize = 8;
  using Blocks = cmc::BlockSizes<cmc::Dynamic, 2>;
  int n = 4;
  int rows = 3;
  int block_size(int k) const { return k == 0 ? n : 2; }
  int output_size() const { return rows; }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& w, const cmc::Vector<2, T>& a,
                  cmc::Vector<cmc::Dynamic, T>& out) const {
    for (int i = 0; i < out.size(); ++i) {
      // Constants as double: under a Dynamic Jet, T(c) has an empty derivative vector, which
      // Eigen cannot combine inside a longer expression.
      out[i] = w[i % w.size()] * a[i % 2] + 2.0 - (0.1 * i) * w.sum();
    }
    return true;
  }
};

// A residual over two 3-blocks (Jet<6>).
struct Spring {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<3, T>& r) const {
    using std::sin;
    r = a - b;
    r[2] += sin(a[0] * b[1]);
    return true;
  }
};

// Every failure channel, chosen through a pointer so that it can change after Add: one 3-block
// (Jet<3>), output size read through a pointer too.
struct Faulty {
  enum Mode { kFine, kFalse, kNaN, kInf, kUnwritten, kResize, kNaNDerivative };
  static constexpr int kInputSize = 3, kOutputSize = cmc::Dynamic;
  const int* mode = nullptr;
  const int* rows = nullptr;
  int output_size() const { return *rows; }
  template <class T>
  bool operator()(const cmc::Vector<3, T>& x, cmc::Vector<cmc::Dynamic, T>& out) const {
    using std::sqrt;
    if (*mode == kFalse) return false;
    for (int i = 0; i < out.size(); ++i) {
      if (*mode == kUnwritten && i == out.size() - 1) break;
      out[i] = x[i % 3] + 1.0;
    }
    if (*mode == kNaN) out[0] = T(std::numeric_limits<double>::quiet_NaN());
    if (*mode == kInf) out[0] = x[0] / 0.0;
    if (*mode == kResize) out.resize(out.size() + 1);
    // value sqrt(0) = 0 is finite, its derivative 0 * (0.5 / 0) is NaN
    if (*mode == kNaNDerivative) out[0] = sqrt(T(x[0] * 0.0));
    return true;
  }
};

// Generic Dynamic factors for random graphs: one or two blocks of any size, `rows` outputs.
struct AnyOne {
  static constexpr int kOutputSize = cmc::Dynamic;
  using Blocks = cmc::BlockSizes<cmc::Dynamic>;
  int n = 1, rows = 1;
  int block_size(int) const { return n; }
  int output_size() const { return rows; }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& a, cmc::Vector<cmc::Dynamic, T>& out) const {
    for (int i = 0; i < out.size(); ++i) out[i] = a.squaredNorm() - (1.0 + i);
    return true;
  }
};
struct AnyTwo {
  static constexpr int kOutputSize = cmc::Dynamic;
  using Blocks = cmc::BlockSizes<cmc::Dynamic, cmc::Dynamic>;
  int n0 = 1, n1 = 1, rows = 1;
  int block_size(int k) const { return k == 0 ? n0 : n1; }
  int output_size() const { return rows; }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& a, const cmc::Vector<cmc::Dynamic, T>& b,
                  cmc::Vector<cmc::Dynamic, T>& out) const {
    for (int i = 0; i < out.size(); ++i) out[i] = a.sum() * b.sum() - 1.0 * i;
    return true;
  }
};

// A lower bound on the first entry of a 2-block (a phase duration and a spare entry): Jet<2>.
struct LowerBound2 {  // g = x0 - lo
  static constexpr int kInputSize = 2, kOutputSize = 1;
  double lo = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<2, T>& x, cmc::Vector<1, T>& g) const {
    g[0] = x[0] - lo;
    return true;
  }
};

// ------------------------------------------------------------------------------ helpers

Eigen::VectorXd RandomVector(int n, std::mt19937& rng, double scale = 1.0) {
  std::normal_distribution<double> normal(0.0, scale);
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v[i] = normal(rng);
  return v;
}

// Rodrigues' formula: exp of a random axis-angle (no Eigen/Geometry needed).
Eigen::Matrix3d RandomRotation(std::mt19937& rng) {
  const Eigen::Vector3d w = RandomVector(3, rng);
  const double theta = w.norm();
  const Eigen::Vector3d u = w / theta;
  Eigen::Matrix3d K;
  K << 0, -u[2], u[1], u[2], 0, -u[0], -u[1], u[0], 0;
  return Eigen::Matrix3d::Identity() + std::sin(theta) * K + (1.0 - std::cos(theta)) * K * K;
}

// Max |AD - central difference| of factor `id` at the flat point x, over its own blocks.
double FactorJacobianError(const cmc::Problem& problem, int id, const Eigen::VectorXd& x) {
  Eigen::VectorXd y, yp, ym;
  Eigen::MatrixXd J;
  REQUIRE(problem.EvaluateFactor(id, x, &y, &J) == cmc::EvalStatus::kOk);
  const cmc::FactorInfo& f = problem.factor(id);
  REQUIRE(J.rows() == f.num_rows);
  REQUIRE(J.cols() == f.num_columns);
  const double eps = 1e-6;
  double err = 0.0;
  for (std::size_t k = 0; k < f.variables.size(); ++k) {
    for (int j = 0; j < f.block_sizes[k]; ++j) {
      Eigen::VectorXd xp = x, xm = x;
      const int at = problem.variable_offset(f.variables[k]) + j;
      xp[at] += eps;
      xm[at] -= eps;
      REQUIRE(problem.EvaluateFactor(id, xp, &yp) == cmc::EvalStatus::kOk);
      REQUIRE(problem.EvaluateFactor(id, xm, &ym) == cmc::EvalStatus::kOk);
      const Eigen::VectorXd fd = (yp - ym) / (2.0 * eps);
      err = std::max(err, (fd - J.col(f.column_offsets[k] + j)).cwiseAbs().maxCoeff());
    }
  }
  return err;
}

// The components of a graph by depth-first search, written independently of the library:
// edges are the variable lists of the constraint factors; components are listed by their
// smallest variable, variables in increasing order; variables in no constraint are free.
struct Reference {
  std::vector<std::vector<int>> components;
  std::vector<int> free;
  std::vector<int> component_of;
};
Reference ReferenceComponents(int num_variables, const std::vector<std::vector<int>>& edges) {
  std::vector<std::set<int>> adjacent(static_cast<std::size_t>(num_variables));
  std::vector<bool> constrained(static_cast<std::size_t>(num_variables), false);
  for (const auto& e : edges) {
    for (int a : e) {
      constrained[static_cast<std::size_t>(a)] = true;
      for (int b : e) {
        if (a != b) adjacent[static_cast<std::size_t>(a)].insert(b);
      }
    }
  }
  Reference ref;
  ref.component_of.assign(static_cast<std::size_t>(num_variables), -1);
  for (int v = 0; v < num_variables; ++v) {
    if (!constrained[static_cast<std::size_t>(v)]) {
      ref.free.push_back(v);
      continue;
    }
    if (ref.component_of[static_cast<std::size_t>(v)] >= 0) continue;
    const int c = static_cast<int>(ref.components.size());
    std::vector<int> stack{v}, members;
    ref.component_of[static_cast<std::size_t>(v)] = c;
    while (!stack.empty()) {
      const int u = stack.back();
      stack.pop_back();
      members.push_back(u);
      for (int w : adjacent[static_cast<std::size_t>(u)]) {
        if (ref.component_of[static_cast<std::size_t>(w)] < 0) {
          ref.component_of[static_cast<std::size_t>(w)] = c;
          stack.push_back(w);
        }
      }
    }
    std::sort(members.begin(), members.end());
    ref.components.push_back(members);
  }
  return ref;
}

// What the test itself knows about a factor it added.
struct Added {
  cmc::FactorKind kind;
  std::vector<int> variables;
  int rows;
};

// Checks the problem's structure against the reference built from the test's own records.
void CheckStructure(const cmc::Problem& problem, const std::vector<Added>& added,
                    const std::vector<int>& sizes) {
  std::vector<std::vector<int>> edges;
  for (const Added& a : added) {
    if (a.kind != cmc::FactorKind::kCost) edges.push_back(a.variables);
  }
  const Reference ref = ReferenceComponents(static_cast<int>(sizes.size()), edges);
  REQUIRE(problem.num_components() == static_cast<int>(ref.components.size()));
  CHECK(problem.free_variables() == ref.free);
  for (int c = 0; c < problem.num_components(); ++c) {
    const cmc::Component& comp = problem.component(c);
    CHECK(comp.variables == ref.components[static_cast<std::size_t>(c)]);
    int ambient = 0, eq_rows = 0, in_rows = 0;
    for (int v : ref.components[static_cast<std::size_t>(c)]) {
      CHECK(problem.local_offset(v) == ambient);
      ambient += sizes[static_cast<std::size_t>(v)];
    }
    std::vector<int> eqs, ins, costs;
    for (std::size_t id = 0; id < added.size(); ++id) {
      const Added& a = added[id];
      bool touches = false;
      for (int v : a.variables) {
        touches = touches || ref.component_of[static_cast<std::size_t>(v)] == c;
      }
      if (!touches) continue;
      if (a.kind == cmc::FactorKind::kEquality) {
        eqs.push_back(static_cast<int>(id));
        eq_rows += a.rows;
      } else if (a.kind == cmc::FactorKind::kInequality) {
        ins.push_back(static_cast<int>(id));
        in_rows += a.rows;
      } else {
        costs.push_back(problem.factor(static_cast<int>(id)).cost_index);
      }
    }
    CHECK(comp.ambient_size == ambient);
    CHECK(comp.num_equalities == eq_rows);
    CHECK(comp.num_inequalities == in_rows);
    CHECK(comp.equality_factors == eqs);
    CHECK(comp.inequality_factors == ins);
    CHECK(comp.costs == costs);
  }
  for (int v = 0; v < static_cast<int>(sizes.size()); ++v) {
    CHECK(problem.component_of(v) == ref.component_of[static_cast<std::size_t>(v)]);
  }
  // Each cost's reach, from the reference labels.
  for (const cmc::CostFactor& cost : problem.costs()) {
    std::set<int> comps, frees;
    for (int v : added[static_cast<std::size_t>(cost.factor)].variables) {
      const int c = ref.component_of[static_cast<std::size_t>(v)];
      if (c >= 0) {
        comps.insert(c);
      } else {
        frees.insert(v);
      }
    }
    CHECK(cost.components == std::vector<int>(comps.begin(), comps.end()));
    CHECK(cost.free_variables == std::vector<int>(frees.begin(), frees.end()));
  }
}

// A random factor graph of AnyOne/AnyTwo factors; returns the test's own records.
std::vector<Added> RandomGraph(cmc::Problem* problem, std::mt19937& rng, int num_variables,
                               int num_factors, std::vector<int>* sizes) {
  std::uniform_int_distribution<int> size_of(1, 3), kind_of(0, 2), rows_of(0, 2),
      arity(1, 2), pick(0, num_variables - 1);
  std::vector<cmc::Variable<cmc::Dynamic>> vars;
  for (int v = 0; v < num_variables; ++v) {
    sizes->push_back(size_of(rng));
    vars.push_back(problem->AddVariable<cmc::Dynamic>(RandomVector(sizes->back(), rng)));
  }
  std::vector<Added> added;
  while (static_cast<int>(added.size()) < num_factors) {
    const auto kind = static_cast<cmc::FactorKind>(kind_of(rng));
    const int rows = kind == cmc::FactorKind::kCost ? 1 + rows_of(rng) : rows_of(rng);
    cmc::FactorId id;
    std::vector<int> used;
    if (arity(rng) == 1) {
      const int a = pick(rng);
      const AnyOne f{(*sizes)[static_cast<std::size_t>(a)], rows};
      used = {a};
      const auto& va = vars[static_cast<std::size_t>(a)];
      id = kind == cmc::FactorKind::kEquality     ? problem->AddEquality(f, va)
           : kind == cmc::FactorKind::kInequality ? problem->AddInequality(f, va)
                                                  : problem->AddCost(f, 0.5, va);
    } else {
      const int a = pick(rng), b = pick(rng);
      if (a == b) continue;
      const AnyTwo f{(*sizes)[static_cast<std::size_t>(a)], (*sizes)[static_cast<std::size_t>(b)],
                     rows};
      used = {a, b};
      const auto& va = vars[static_cast<std::size_t>(a)];
      const auto& vb = vars[static_cast<std::size_t>(b)];
      id = kind == cmc::FactorKind::kEquality     ? problem->AddEquality(f, va, vb)
           : kind == cmc::FactorKind::kInequality ? problem->AddInequality(f, va, vb)
                                                  : problem->AddCost(f, 0.5, va, vb);
    }
    REQUIRE(id.ok());
    REQUIRE(id.id == static_cast<int>(added.size()));
    added.push_back(Added{kind, used, rows});
  }
  return added;
}

// Every stored entry of a component Jacobian lies in a block of the factor that owns its row.
void CheckPatternInBlocks(const cmc::Problem& problem, const std::vector<int>& factor_ids,
                          const Eigen::SparseMatrix<double, Eigen::RowMajor>& J) {
  std::vector<int> owner;
  for (int id : factor_ids) {
    for (int i = 0; i < problem.factor(id).num_rows; ++i) owner.push_back(id);
  }
  REQUIRE(static_cast<int>(owner.size()) == J.rows());
  long expected_nonzeros = 0;
  for (int id : factor_ids) {
    const cmc::FactorInfo& f = problem.factor(id);
    expected_nonzeros += static_cast<long>(f.num_rows) * f.num_columns;
  }
  CHECK(J.nonZeros() == expected_nonzeros);
  CHECK(J.isCompressed());
  for (int r = 0; r < J.outerSize(); ++r) {
    // Strictly increasing columns in each row: Eigen's sparse products, coeff() and the
    // solvers assume it, and toDense() would not notice its absence.
    for (int i = J.outerIndexPtr()[r] + 1; i < J.outerIndexPtr()[r + 1]; ++i) {
      CHECK(J.innerIndexPtr()[i - 1] < J.innerIndexPtr()[i]);
    }
    const cmc::FactorInfo& f = problem.factor(owner[static_cast<std::size_t>(r)]);
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(J, r); it; ++it) {
      bool inside = false;
      for (std::size_t k = 0; k < f.variables.size(); ++k) {
        const int start = problem.local_offset(f.variables[k]);
        inside = inside || (it.col() >= start && it.col() < start + f.block_sizes[k]);
      }
      CHECK(inside);
    }
  }
}

}  // namespace

// ================================================================================ components

TEST_CASE("components: chains, a free variable, an inequality-only component, a crossing cost",
          "[problem]") {
  cmc::Problem problem;
  std::vector<int> sizes;
  std::vector<Added> added;
  auto var3 = [&](double s) {
    sizes.push_back(3);
    return problem.AddVariable<3>(cmc::Vector<3>(s, 0.5 * s, -s));
  };
  // ids: a0 a1 a2 (a chain), f (free), b0 b1 (inequality only), c0 (alone with an equality)
  const auto a0 = var3(1), a1 = var3(2), a2 = var3(3), f = var3(4), b0 = var3(5), b1 = var3(6),
             c0 = var3(7);
  auto add = [&](cmc::FactorKind kind, cmc::FactorId id, std::vector<int> vars, int rows) {
    REQUIRE(id.ok());
    added.push_back(Added{kind, std::move(vars), rows});
  };
  using K = cmc::FactorKind;
  add(K::kEquality, problem.AddEquality(Distance{}, a0, a1), {a0.id(), a1.id()}, 1);
  add(K::kCost, problem.AddCost(Spring{}, 0.1, a2, b1), {a2.id(), b1.id()}, 3);
  add(K::kEquality, problem.AddEquality(Distance{}, a2, a1), {a2.id(), a1.id()}, 1);
  add(K::kInequality, problem.AddInequality(Distance{}, b1, b0), {b1.id(), b0.id()}, 1);
  add(K::kInequality, problem.AddInequality(Height{}, b0), {b0.id()}, 1);
  add(K::kEquality, problem.AddEquality(UnitSphere{}, c0), {c0.id()}, 1);
  add(K::kCost, problem.AddCost(Spring{}, 2.0, f, c0), {f.id(), c0.id()}, 3);
  add(K::kCost, problem.AddCost(Spring{}, 1.0, f, a0), {f.id(), a0.id()}, 3);

  std::string why;
  REQUIRE(problem.Finalize(&why));
  CheckStructure(problem, added, sizes);
  // The same facts, read directly from the construction above.
  CHECK(problem.num_components() == 3);
  CHECK(problem.free_variables() == std::vector<int>{f.id()});
  CHECK(problem.component_of(b0.id()) == problem.component_of(b1.id()));
  const cmc::Component& b = problem.component(problem.component_of(b0.id()));
  CHECK(b.num_equalities == 0);
  CHECK(b.num_inequalities == 2);
  CHECK(problem.costs()[0].components.size() == 2);  // a2's and b1's components
  CHECK(problem.costs()[1].free_variables == std::vector<int>{f.id()});
}

TEST_CASE("components: constraints join components, costs do not", "[problem]") {
  cmc::Problem problem;
  std::vector<cmc::Variable<3>> v;
  for (int i = 0; i < 6; ++i) v.push_back(problem.AddVariable<3>());
  REQUIRE(problem.AddEquality(Distance{}, v[0], v[1]).ok());
  REQUIRE(problem.AddEquality(Distance{}, v[2], v[3]).ok());
  REQUIRE(problem.AddInequality(Distance{}, v[4], v[5]).ok());
  REQUIRE(problem.Finalize());
  const int before = problem.num_components();
  CHECK(before == 3);

  REQUIRE(problem.AddCost(Spring{}, 1.0, v[1], v[2]).ok());  // a cost joins nothing
  CHECK_FALSE(problem.finalized());
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == before);

  REQUIRE(problem.AddInequality(Distance{}, v[3], v[4]).ok());  // joins the last two
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == before - 1);
  REQUIRE(problem.AddEquality(Distance{}, v[5], v[2]).ok());  // a second link between them
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == before - 1);
  REQUIRE(problem.AddEquality(Mixed32{}, v[1], problem.AddVariable<2>()).ok());
  REQUIRE(problem.AddEquality(Distance{}, v[0], v[4]).ok());  // joins everything
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == 1);
  CHECK(problem.component(0).ambient_size == problem.ambient_size());
  CHECK(problem.free_variables().empty());
}

TEST_CASE("components of random graphs equal a depth-first search", "[problem]") {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    cmc::Problem problem;
    std::vector<int> sizes;
    const int n = 2 + trial % 17;
    const std::vector<Added> added = RandomGraph(&problem, rng, n, n + trial % 7, &sizes);
    REQUIRE(problem.Finalize());
    CheckStructure(problem, added, sizes);
  }
}

TEST_CASE("components are deterministic: same graph, any factor order", "[problem]") {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 10; ++trial) {
    const int n = 12;
    std::vector<int> sizes;
    cmc::Problem first;
    const std::vector<Added> added = RandomGraph(&first, rng, n, 14, &sizes);
    REQUIRE(first.Finalize());

    // The same variables and factors, factors added in reverse order.
    cmc::Problem second;
    std::vector<cmc::Variable<cmc::Dynamic>> vars;
    for (int s : sizes) vars.push_back(second.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(s)));
    for (auto it = added.rbegin(); it != added.rend(); ++it) {
      if (it->variables.size() == 1) {
        const AnyOne f{sizes[static_cast<std::size_t>(it->variables[0])], it->rows};
        const auto& a = vars[static_cast<std::size_t>(it->variables[0])];
        REQUIRE((it->kind == cmc::FactorKind::kCost ? second.AddCost(f, 1.0, a)
                                                     : second.AddEquality(f, a))
                    .ok());
      } else {
        const AnyTwo f{sizes[static_cast<std::size_t>(it->variables[0])],
                       sizes[static_cast<std::size_t>(it->variables[1])], it->rows};
        const auto& a = vars[static_cast<std::size_t>(it->variables[0])];
        const auto& b = vars[static_cast<std::size_t>(it->variables[1])];
        REQUIRE((it->kind == cmc::FactorKind::kCost ? second.AddCost(f, 1.0, a, b)
                                                     : second.AddInequality(f, a, b))
                    .ok());
      }
    }
    REQUIRE(second.Finalize());
    REQUIRE(second.num_components() == first.num_components());
    CHECK(second.free_variables() == first.free_variables());
    for (int c = 0; c < first.num_components(); ++c) {
      CHECK(second.component(c).variables == first.component(c).variables);
      CHECK(second.component(c).variable_offsets == first.component(c).variable_offsets);
      // Ordered by first variable id.
      if (c > 0) CHECK(first.component(c - 1).variables[0] < first.component(c).variables[0]);
    }
    // Finalizing again changes nothing.
    const std::vector<int> again = first.component(0).variables;
    REQUIRE(first.Finalize());
    CHECK(first.component(0).variables == again);
  }
}

// ================================================================================ Jacobians

TEST_CASE("factor Jacobians equal central differences, fixed and Dynamic blocks", "[problem]") {
  std::mt19937 rng(3);
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(cmc::Vector<3>(0.3, -0.2, 0.9));
  const auto a = problem.AddVariable<2>(cmc::Vector<2>(0.7, 1.1));
  const auto q = problem.AddVariable(cmc::Vector<3>(-0.4, 0.5, 0.2));  // size deduced
  STATIC_REQUIRE(std::decay_t<decltype(q)>::kSize == 3);
  const auto w = problem.AddVariable<cmc::Dynamic>(RandomVector(4, rng));
  CHECK(w.size() == 4);
  std::vector<int> ids;
  ids.push_back(problem.AddEquality(Distance{0.5}, q, p).id);
  ids.push_back(problem.AddEquality(Mixed32{}, p, a).id);
  ids.push_back(problem.AddEquality(Triple{}, q, a, p).id);
  ids.push_back(problem.AddInequality(Height{}, q).id);
  ids.push_back(problem.AddEquality(DynamicTail{4}, p, w).id);
  ids.push_back(problem.AddInequality(BoundedHead{4, 5}, w, a).id);
  ids.push_back(problem.AddCost(Spring{}, 0.3, p, q).id);
  for (int id : ids) REQUIRE(id >= 0);
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd x = RandomVector(problem.ambient_size(), rng);
    for (int id : ids) {
      INFO("factor " << id);
      CHECK(FactorJacobianError(problem, id, x) < 1e-7);
    }
  }
  // The AD size is the factor's own: sum of its block sizes, not the problem's.
  CHECK(problem.factor(ids[2]).num_columns == 3 + 2 + 3);
  CHECK(problem.factor(ids[5]).num_columns == 4 + 2);
  CHECK(problem.factor(ids[5]).num_rows == 5);
  CHECK(problem.factor(ids[2]).column_offsets == std::vector<int>{0, 3, 5});
}

namespace {

// The rows of the test component below as ONE functor over its local point, written from the
// test's own layout (p | a | q | w at 0, 3, 5, 8), evaluated by cmc::EvaluateJacobian: a dense
// AD Jacobian computed without the problem builder.
struct DenseEqualities {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = cmc::Dynamic;
  int input_size() const { return 12; }
  int output_size() const { return 1 + 2 + 3 + 2 + 1; }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& y, cmc::Vector<cmc::Dynamic, T>& out) const {
    const cmc::Vector<3, T> p = y.template segment<3>(0), q = y.template segment<3>(5);
    const cmc::Vector<2, T> a = y.template segment<2>(3);
    const cmc::Vector<cmc::Dynamic, T> w = y.segment(8, 4);
    cmc::Vector<1, T> h1;
    cmc::Vector<2, T> h2;
    cmc::Vector<3, T> h3;
    bool ok = Distance{0.5}(q, p, h1);
    out.segment(0, 1) = h1;
    ok = ok && Mixed32{}(q, a, h2);
    out.segment(1, 2) = h2;
    ok = ok && Triple{}(p, a, q, h3);
    out.segment(3, 3) = h3;
    ok = ok && DynamicTail{4}(q, w, h2);
    out.segment(6, 2) = h2;
    ok = ok && UnitSphere{}(p, h1);
    out.segment(8, 1) = h1;
    return ok;
  }
};
struct DenseInequalities {
  static constexpr int kInputSize = cmc::Dynamic, kOutputSize = cmc::Dynamic;
  int input_size() const { return 12; }
  int output_size() const { return 3 + 1; }
  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& y, cmc::Vector<cmc::Dynamic, T>& out) const {
    const cmc::Vector<3, T> p = y.template segment<3>(0);
    const cmc::Vector<2, T> a = y.template segment<2>(3);
    const cmc::Vector<cmc::Dynamic, T> w = y.segment(8, 4);
    cmc::Vector<cmc::Dynamic, T> g1(3);
    cmc::Vector<1, T> g2;
    bool ok = BoundedHead{4, 3}(w, a, g1);
    out.segment(0, 3) = g1;
    ok = ok && Height{}(p, g2);
    out.segment(3, 1) = g2;
    return ok;
  }
};

}  // namespace

TEST_CASE("the stacked sparse component Jacobian equals a dense AD Jacobian of the same rows",
          "[problem]") {
  std::mt19937 rng(17);
  cmc::Problem problem;
  // Variables of two components interleaved, and factors whose blocks are not in id order, so
  // that local columns, flat offsets and block order all differ.
  const auto p = problem.AddVariable<3>();                          // id 0, component A
  const auto b0 = problem.AddVariable<3>();                         // id 1, component B
  const auto a = problem.AddVariable<2>();                          // id 2, A
  const auto loose = problem.AddVariable<3>();                      // id 3, free
  const auto q = problem.AddVariable<3>();                          // id 4, A
  const auto b1 = problem.AddVariable<3>();                         // id 5, B
  const auto w = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(4));  // id 6, A
  REQUIRE(problem.AddEquality(Distance{0.5}, q, p).ok());
  REQUIRE(problem.AddEquality(Distance{}, b1, b0).ok());
  REQUIRE(problem.AddEquality(Mixed32{}, q, a).ok());
  REQUIRE(problem.AddInequality(BoundedHead{4, 3}, w, a).ok());
  REQUIRE(problem.AddCost(Spring{}, 0.5, loose, b0).ok());
  REQUIRE(problem.AddEquality(Triple{}, p, a, q).ok());
  REQUIRE(problem.AddEquality(DynamicTail{4}, q, w).ok());
  REQUIRE(problem.AddInequality(Height{}, p).ok());
  REQUIRE(problem.AddEquality(UnitSphere{}, p).ok());
  REQUIRE(problem.Finalize());
  REQUIRE(problem.num_components() == 2);
  const int A = problem.component_of(p.id());
  const cmc::Component& comp = problem.component(A);
  REQUIRE(comp.ambient_size == DenseEqualities{}.input_size());
  REQUIRE(comp.num_equalities == DenseEqualities{}.output_size());
  REQUIRE(comp.num_inequalities == DenseInequalities{}.output_size());
  // The dense functor's layout is the test's own; it must be the component's.
  CHECK(problem.local_offset(p.id()) == 0);
  CHECK(problem.local_offset(a.id()) == 3);
  CHECK(problem.local_offset(q.id()) == 5);
  CHECK(problem.local_offset(w.id()) == 8);

  cmc::ComponentEvaluation eval, local;
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::VectorXd x = RandomVector(problem.ambient_size(), rng);
    REQUIRE(problem.EvaluateComponent(A, x, &eval) == cmc::EvalStatus::kOk);
    Eigen::VectorXd y;
    REQUIRE(problem.GatherComponent(A, x, &y));
    Eigen::VectorXd h, g;
    Eigen::MatrixXd J_h, J_g;
    REQUIRE(cmc::EvaluateJacobian(DenseEqualities{}, y, &h, &J_h) == cmc::EvalStatus::kOk);
    REQUIRE(cmc::EvaluateJacobian(DenseInequalities{}, y, &g, &J_g) == cmc::EvalStatus::kOk);
    CHECK((eval.h - h).cwiseAbs().maxCoeff() < 1e-14);
    CHECK((eval.g - g).cwiseAbs().maxCoeff() < 1e-14);
    CHECK((Eigen::MatrixXd(eval.J_h_x) - J_h).cwiseAbs().maxCoeff() < 1e-13);
    CHECK((Eigen::MatrixXd(eval.J_g_x) - J_g).cwiseAbs().maxCoeff() < 1e-13);
    CheckPatternInBlocks(problem, comp.equality_factors, eval.J_h_x);
    CheckPatternInBlocks(problem, comp.inequality_factors, eval.J_g_x);

    // The component's own point gives the same numbers.
    REQUIRE(problem.EvaluateComponentLocal(A, y, &local) == cmc::EvalStatus::kOk);
    CHECK(local.h == eval.h);
    CHECK(Eigen::MatrixXd(local.J_g_x) == Eigen::MatrixXd(eval.J_g_x));

    // Values only leave the Jacobian storage alone and give the same values.
    const Eigen::SparseMatrix<double, Eigen::RowMajor> before = eval.J_h_x;
    const Eigen::VectorXd x2 = RandomVector(problem.ambient_size(), rng);
    REQUIRE(problem.EvaluateComponent(A, x2, &eval, false) == cmc::EvalStatus::kOk);
    CHECK(Eigen::MatrixXd(eval.J_h_x) == Eigen::MatrixXd(before));
    REQUIRE(problem.EvaluateComponent(A, x2, &local, true) == cmc::EvalStatus::kOk);
    // Not bitwise: Eigen vectorizes reductions (squaredNorm, dot) in double but not in Jets.
    CHECK((local.h - eval.h).cwiseAbs().maxCoeff() < 1e-14);
  }

  // Scatter puts the component's point back into the flat point, touching nothing else.
  const Eigen::VectorXd x = RandomVector(problem.ambient_size(), rng);
  Eigen::VectorXd y, z = Eigen::VectorXd::Zero(problem.ambient_size());
  REQUIRE(problem.GatherComponent(A, x, &y));
  REQUIRE(problem.ScatterComponent(A, y, &z));
  for (int v = 0; v < problem.num_variables(); ++v) {
    const auto seg = z.segment(problem.variable_offset(v), problem.variable_size(v));
    if (problem.component_of(v) == A) {
      CHECK(seg == x.segment(problem.variable_offset(v), problem.variable_size(v)));
    } else {
      CHECK(seg.isZero(0.0));
    }
  }
  Eigen::VectorXd wrong(3);
  CHECK_FALSE(problem.ScatterComponent(A, wrong, &z));
  CHECK_FALSE(problem.GatherComponent(7, x, &y));
}

TEST_CASE("costs: whitened residuals, cost value and Jacobian blocks", "[problem]") {
  std::mt19937 rng(23);
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(), q = problem.AddVariable<3>();
  const auto a = problem.AddVariable<2>();
  const auto w = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(4));
  REQUIRE(problem.AddEquality(UnitSphere{}, p).ok());
  const std::vector<double> sigmas{0.25, 3.0, 0.5};
  const int s0 = problem.AddCost(Spring{}, sigmas[0], q, p).id;
  const int s1 = problem.AddCost(Mixed32{}, sigmas[1], p, a).id;
  const int s2 = problem.AddCost(BoundedHead{4, 2}, sigmas[2], w, a).id;
  REQUIRE(problem.costs().size() == 3);
  CHECK(problem.num_cost_rows() == 3 + 2 + 2);

  cmc::CostEvaluation eval;
  for (int trial = 0; trial < 4; ++trial) {
    const Eigen::VectorXd x = RandomVector(problem.ambient_size(), rng);
    REQUIRE(problem.EvaluateCosts(x, &eval) == cmc::EvalStatus::kOk);
    REQUIRE(eval.num_costs() == 3);
    double cost = 0.0;
    const std::vector<int> ids{s0, s1, s2};
    for (int k = 0; k < 3; ++k) {
      Eigen::VectorXd r;
      REQUIRE(problem.EvaluateFactor(ids[static_cast<std::size_t>(k)], x, &r) ==
              cmc::EvalStatus::kOk);
      const double sigma = sigmas[static_cast<std::size_t>(k)];
      CHECK((eval.Residual(k) - r / sigma).cwiseAbs().maxCoeff() < 1e-15);
      cost += 0.5 * (r / sigma).squaredNorm();
      // Each block against central differences of the whitened residual.
      const cmc::FactorInfo& f = problem.factor(ids[static_cast<std::size_t>(k)]);
      for (std::size_t b = 0; b < f.variables.size(); ++b) {
        const auto block = eval.JacobianBlock(k, static_cast<int>(b));
        REQUIRE(block.rows() == f.num_rows);
        REQUIRE(block.cols() == f.block_sizes[b]);
        for (int j = 0; j < f.block_sizes[b]; ++j) {
          Eigen::VectorXd xp = x, xm = x, rp, rm;
          const int at = problem.variable_offset(f.variables[b]) + j;
          xp[at] += 1e-6;
          xm[at] -= 1e-6;
          REQUIRE(problem.EvaluateFactor(ids[static_cast<std::size_t>(k)], xp, &rp) ==
                  cmc::EvalStatus::kOk);
          REQUIRE(problem.EvaluateFactor(ids[static_cast<std::size_t>(k)], xm, &rm) ==
                  cmc::EvalStatus::kOk);
          const Eigen::VectorXd fd = (rp - rm) / (2e-6 * sigma);
          CHECK((fd - block.col(j)).cwiseAbs().maxCoeff() < 1e-7);
        }
      }
      CHECK(eval.Jacobian(k).cols() == f.num_columns);
    }
    CHECK(eval.cost == Approx(cost).epsilon(1e-14));
  }
}

// ================================================================================ violations

TEST_CASE("MaxViolation per component and for the whole problem", "[problem]") {
  std::mt19937 rng(29);
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(), q = problem.AddVariable<3>();
  const auto r = problem.AddVariable<3>(), s = problem.AddVariable<3>();
  REQUIRE(problem.AddEquality(Distance{}, p, q).ok());
  REQUIRE(problem.AddInequality(Height{}, q).ok());
  REQUIRE(problem.AddInequality(Height{}, r).ok());
  REQUIRE(problem.AddInequality(Distance{0.3}, r, s).ok());
  REQUIRE(problem.Finalize());
  REQUIRE(problem.num_components() == 2);
  cmc::ComponentEvaluation eval;
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd x = RandomVector(problem.ambient_size(), rng);
    double whole = 0.0;
    for (int c = 0; c < problem.num_components(); ++c) {
      REQUIRE(problem.EvaluateComponent(c, x, &eval, false) == cmc::EvalStatus::kOk);
      double expected = 0.0;
      if (eval.h.size() > 0) expected = std::max(expected, eval.h.cwiseAbs().maxCoeff());
      if (eval.g.size() > 0) expected = std::max(expected, (-eval.g).maxCoeff());
      CHECK(problem.MaxViolation(c, x) == expected);
      Eigen::VectorXd y;
      REQUIRE(problem.GatherComponent(c, x, &y));
      CHECK(problem.MaxViolationLocal(c, y) == expected);
      whole = std::max(whole, expected);
    }
    CHECK(problem.MaxViolation(x) == whole);
  }
  // A feasible point: p, q at distance 1 with q above the floor, r and s far apart and up.
  Eigen::VectorXd x(12);
  x << 0, 0, 1, 0, 0, 2, 0, 0, 1, 5, 5, 5;
  CHECK(problem.MaxViolation(x) == 0.0);
  CHECK(problem.MaxViolation(Eigen::VectorXd(3)) == std::numeric_limits<double>::infinity());
  CHECK(problem.MaxViolation(5, x) == std::numeric_limits<double>::infinity());
}

// ================================================================================ failures

TEST_CASE("every evaluation failure channel gives a status and the failing factor",
          "[problem]") {
  int mode = Faulty::kFine, rows = 2;
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(cmc::Vector<3>(0.5, 0.5, 0.5));
  const auto q = problem.AddVariable<3>(cmc::Vector<3>(0.1, 0.2, 0.3));
  REQUIRE(problem.AddEquality(Distance{}, p, q).ok());
  const int bad = problem.AddInequality(Faulty{&mode, &rows}, q).id;
  const int bad_cost = problem.AddCost(Faulty{&mode, &rows}, 1.0, p).id;
  REQUIRE(bad >= 0);
  REQUIRE(problem.Finalize());
  const Eigen::VectorXd x = problem.initial_point();
  cmc::ComponentEvaluation eval;
  cmc::CostEvaluation costs;
  REQUIRE(problem.EvaluateComponent(0, x, &eval) == cmc::EvalStatus::kOk);
  REQUIRE(problem.EvaluateCosts(x, &costs) == cmc::EvalStatus::kOk);
  REQUIRE(std::isfinite(problem.MaxViolation(x)));

  struct Case {
    int mode;
    cmc::EvalStatus expected;
    bool values_fail;  // false: only the Jacobian is bad
  };
  const std::vector<Case> cases{
      {Faulty::kFalse, cmc::EvalStatus::kFunctorFailed, true},
      {Faulty::kNaN, cmc::EvalStatus::kNonFinite, true},
      {Faulty::kInf, cmc::EvalStatus::kNonFinite, true},
      {Faulty::kUnwritten, cmc::EvalStatus::kNonFinite, true},
      {Faulty::kResize, cmc::EvalStatus::kWrongSize, true},
      {Faulty::kNaNDerivative, cmc::EvalStatus::kNonFinite, false},
  };
  for (const Case& c : cases) {
    INFO("mode " << c.mode);
    mode = c.mode;
    Eigen::VectorXd out;
    Eigen::MatrixXd J;
    CHECK(problem.EvaluateFactor(bad, x, &out, &J) == c.expected);
    CHECK(problem.EvaluateComponent(0, x, &eval) == c.expected);
    CHECK(eval.status == c.expected);
    CHECK(eval.failed_factor == bad);
    CHECK(problem.EvaluateCosts(x, &costs) == c.expected);
    CHECK(costs.failed_factor == bad_cost);
    const cmc::EvalStatus values = problem.EvaluateComponent(0, x, &eval, false);
    if (c.values_fail) {
      CHECK(values == c.expected);
      CHECK(problem.MaxViolation(x) == std::numeric_limits<double>::infinity());
      CHECK(problem.MaxViolation(0, x) == std::numeric_limits<double>::infinity());
    } else {
      CHECK(values == cmc::EvalStatus::kOk);
      CHECK(std::isfinite(problem.MaxViolation(x)));
    }
  }

  // A run-time size that changed after the factor was added.
  mode = Faulty::kFine;
  rows = 3;
  CHECK(problem.EvaluateComponent(0, x, &eval) == cmc::EvalStatus::kWrongSize);
  CHECK(eval.failed_factor == bad);
  CHECK(problem.EvaluateCosts(x, &costs) == cmc::EvalStatus::kWrongSize);
  rows = 2;
  CHECK(problem.EvaluateComponent(0, x, &eval) == cmc::EvalStatus::kOk);
  CHECK(eval.failed_factor == -1);

  // Bad calls: the point's length, the component index, before Finalize.
  CHECK(problem.EvaluateComponent(0, Eigen::VectorXd(5), &eval) == cmc::EvalStatus::kWrongSize);
  CHECK(eval.failed_factor == -1);
  CHECK(problem.EvaluateComponent(1, x, &eval) == cmc::EvalStatus::kWrongSize);
  CHECK(problem.EvaluateComponent(-1, x, &eval) == cmc::EvalStatus::kWrongSize);
  CHECK(problem.EvaluateComponentLocal(0, Eigen::VectorXd(5), &eval) ==
        cmc::EvalStatus::kWrongSize);
  CHECK(problem.EvaluateCosts(Eigen::VectorXd(5), &costs) == cmc::EvalStatus::kWrongSize);
  Eigen::VectorXd out;
  CHECK(problem.EvaluateFactor(99, x, &out) == cmc::EvalStatus::kWrongSize);
  CHECK(problem.EvaluateFactor(0, Eigen::VectorXd(2), &out) == cmc::EvalStatus::kWrongSize);
  REQUIRE(problem.AddEquality(UnitSphere{}, problem.AddVariable<3>()).ok());
  CHECK_FALSE(problem.finalized());
  const Eigen::VectorXd longer = problem.initial_point();
  CHECK(problem.EvaluateComponent(0, longer, &eval) == cmc::EvalStatus::kWrongSize);
  CHECK(problem.MaxViolation(0, longer) == std::numeric_limits<double>::infinity());
  CHECK(std::isfinite(problem.MaxViolation(longer)));  // needs no Finalize
}

TEST_CASE("build errors are statuses with messages, and the problem reports them", "[problem]") {
  cmc::Problem problem, other;
  const auto p = problem.AddVariable<3>(), q = problem.AddVariable<3>();
  const auto a = problem.AddVariable<2>();
  const auto w = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(5));
  const auto w3 = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd::Zero(3));
  const auto foreign = other.AddVariable<3>();
  REQUIRE(problem.IsValid());
  const int factors = problem.num_factors();

  struct Case {
    cmc::FactorId id;
    cmc::BuildStatus expected;
    const char* words;  // the message must say this
  };
  const std::vector<Case> cases{
      {problem.AddEquality(Distance{}, p, p), cmc::BuildStatus::kRepeatedVariable, "once"},
      {problem.AddEquality(Triple{}, p, a, p), cmc::BuildStatus::kRepeatedVariable, "block 0"},
      {problem.AddEquality(Distance{}, p, foreign), cmc::BuildStatus::kForeignVariable,
       "another Problem"},
      {problem.AddEquality(Distance{}, cmc::Variable<3>(), q), cmc::BuildStatus::kInvalidVariable,
       "invalid"},
      // Dynamic block whose run-time size disagrees with the variable
      {problem.AddEquality(DynamicTail{4}, p, w), cmc::BuildStatus::kBlockSizeMismatch,
       "expects 4"},
      // fixed block, Dynamic variable of the wrong run-time size
      {problem.AddEquality(Distance{}, p, w), cmc::BuildStatus::kBlockSizeMismatch, "has 5"},
      // more derivatives than kMaxInputSize = 8 (7 + 2)
      {problem.AddInequality(BoundedHead{7, 2}, problem.AddVariable<cmc::Dynamic>(
                                                    Eigen::VectorXd::Zero(7)),
                             a),
       cmc::BuildStatus::kBlockSizeMismatch, "kMaxInputSize"},
      {problem.AddInequality(BoundedHead{5, -1}, w, a), cmc::BuildStatus::kBadOutputSize,
       "output_size"},
      {problem.AddCost(Spring{}, 0.0, p, q), cmc::BuildStatus::kBadSigma, "sigma"},
      {problem.AddCost(Spring{}, -1.0, p, q), cmc::BuildStatus::kBadSigma, "sigma"},
      {problem.AddCost(Spring{}, kNaN, p, q), cmc::BuildStatus::kBadSigma, "sigma"},
  };
  std::vector<std::string> errors = problem.errors();
  REQUIRE(errors.size() == cases.size());
  for (std::size_t i = 0; i < cases.size(); ++i) {
    INFO(errors[i]);
    CHECK(cases[i].id.status == cases[i].expected);
    CHECK(cases[i].id.id == -1);
    CHECK_FALSE(cases[i].id.ok());
    CHECK(errors[i].find(cases[i].words) != std::string::npos);
    CHECK(std::string(cmc::ToString(cases[i].id.status)) != "unknown");
  }
  CHECK(problem.num_factors() == factors);  // nothing rejected was added
  // A Dynamic block of the right run-time size is fine.
  CHECK(problem.AddEquality(Distance{}, p, w3).ok());

  // Bad initial values.
  const auto v1 = problem.AddVariable<3>(Eigen::VectorXd::Zero(4));
  const auto v2 = problem.AddVariable<cmc::Dynamic>(Eigen::VectorXd());
  const auto v3 = problem.AddVariable<2>(cmc::Vector<2>(1.0, kNaN));
  const auto v4 = problem.AddVariable<cmc::Dynamic>(Eigen::MatrixXd::Zero(2, 2));
  CHECK_FALSE(v1.valid());
  CHECK_FALSE(v2.valid());
  CHECK_FALSE(v3.valid());
  CHECK_FALSE(v4.valid());
  errors = problem.errors();
  REQUIRE(errors.size() == cases.size() + 4);
  CHECK(errors[cases.size()].find("needs 3") != std::string::npos);
  CHECK(errors[cases.size() + 1].find("empty") != std::string::npos);
  CHECK(errors[cases.size() + 2].find("NaN") != std::string::npos);
  CHECK(errors[cases.size() + 3].find("columns") != std::string::npos);
  // A handle from a failed AddVariable is invalid in a factor.
  CHECK(problem.AddEquality(UnitSphere{}, v1).status == cmc::BuildStatus::kInvalidVariable);

  std::string why;
  CHECK_FALSE(problem.IsValid(&why));
  CHECK(why.find(errors.front()) == 0);
  CHECK(why.find("more") != std::string::npos);
  std::string why_finalize;
  CHECK_FALSE(problem.Finalize(&why_finalize));
  CHECK(why_finalize == why);
  CHECK_FALSE(problem.finalized());
  CHECK(problem.num_components() == 0);
}

// ================================================================================ poses

TEST_CASE("RotationOrthonormality: zero on SO(3), independent rows, Jacobian", "[problem][pose]") {
  std::mt19937 rng(31);
  cmc::Problem problem;
  std::vector<cmc::Variable<cmc::kPoseSize>> poses;
  std::vector<int> ids;
  for (int i = 0; i < 6; ++i) {
    const Eigen::Matrix3d R = RandomRotation(rng);
    poses.push_back(problem.AddVariable<cmc::kPoseSize>(cmc::PackPose(R, RandomVector(3, rng))));
    ids.push_back(problem.AddEquality(cmc::RotationOrthonormality{}, poses.back()).id);
    REQUIRE(ids.back() >= 0);
    // Layout round trip.
    const cmc::Vector<12> x = cmc::PackPose(R, Eigen::Vector3d(1, 2, 3));
    CHECK(cmc::PoseRotation(x) == R);
    CHECK(cmc::PoseTranslation(x) == Eigen::Vector3d(1, 2, 3));
  }
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == 6);  // one per pose: nothing links them
  const Eigen::VectorXd x = problem.initial_point();
  CHECK(problem.MaxViolation(x) < 1e-14);
  for (int id : ids) {
    Eigen::VectorXd h;
    Eigen::MatrixXd J;
    REQUIRE(problem.EvaluateFactor(id, x, &h, &J) == cmc::EvalStatus::kOk);
    // At an orthonormal R the row gradients are orthogonal with squared norms 4 (diagonal
    // entries of R^T R) and 2 (off-diagonal): J J^T = diag(4, 2, 2, 4, 2, 4), so rank 6.
    Eigen::VectorXd d(6);
    d << 4, 2, 2, 4, 2, 4;
    CHECK((J * J.transpose() - Eigen::MatrixXd(d.asDiagonal())).cwiseAbs().maxCoeff() < 1e-12);
    CHECK(J.rightCols(3).isZero(0.0));  // t does not enter
  }
  // Off SO(3): the rows are the upper triangle of R^T R - I, and AD equals differences.
  const Eigen::VectorXd y = RandomVector(problem.ambient_size(), rng);
  for (int id : ids) {
    Eigen::VectorXd h;
    REQUIRE(problem.EvaluateFactor(id, y, &h) == cmc::EvalStatus::kOk);
    const cmc::Vector<12> pose =
        y.segment<12>(problem.variable_offset(problem.factor(id).variables[0]));
    const Eigen::Matrix3d R = cmc::PoseRotation(pose);
    const Eigen::Matrix3d E = R.transpose() * R - Eigen::Matrix3d::Identity();
    Eigen::VectorXd upper(6);
    upper << E(0, 0), E(0, 1), E(0, 2), E(1, 1), E(1, 2), E(2, 2);
    CHECK((h - upper).cwiseAbs().maxCoeff() < 1e-13);
    CHECK(FactorJacobianError(problem, id, y) < 1e-7);
  }
}

// ================================================================================ scale, threads

namespace {

// A trajectory shaped like the quadruped's: K knots, each a pose (12) with its orthonormality
// rows, a 3-vector joint linked to the pose, and a 2-vector with a bound; one phase duration
// (a 2-block) per phase with a lower bound; costs between consecutive knots and the duration.
struct Collocation {  // r = t_{k+1} - t_k - dt * v_k, a pose, a pose and a duration block
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<12, 12, 2>;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& a, const cmc::Vector<12, T>& b,
                  const cmc::Vector<2, T>& dt, cmc::Vector<3, T>& r) const {
    r = cmc::PoseTranslation(b) - cmc::PoseTranslation(a) -
        dt[0] * cmc::PoseRotation(a).col(0);
    return true;
  }
};
struct JointOnPose {  // the joint point stays at unit distance from the pose's origin
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<12, 3>;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, const cmc::Vector<3, T>& j,
                  cmc::Vector<1, T>& h) const {
    h[0] = (cmc::PoseRotation(pose).transpose() * (j - cmc::PoseTranslation(pose))).squaredNorm() -
           1.0;
    return true;
  }
};

}  // namespace

TEST_CASE("a 71-knot trajectory: 75 components, and concurrent evaluation equals serial",
          "[problem][threads]") {
  constexpr int kKnots = 71, kPhases = 4;
  std::mt19937 rng(37);
  cmc::Problem problem;
  std::vector<cmc::Variable<2>> durations;
  for (int p = 0; p < kPhases; ++p) {
    durations.push_back(problem.AddVariable<2>(cmc::Vector<2>(0.02, 0.0)));
    REQUIRE(problem.AddInequality(LowerBound2{0.01}, durations.back()).ok());
  }
  std::vector<cmc::Variable<12>> poses;
  int equality_rows = 0;
  for (int k = 0; k < kKnots; ++k) {
    poses.push_back(problem.AddVariable<12>(cmc::PackPose(Eigen::Matrix3d::Identity(),
                                                          Eigen::Vector3d(0.01 * k, 0, 0.2))));
    const auto joint = problem.AddVariable<3>(RandomVector(3, rng));
    const auto spare = problem.AddVariable<2>(RandomVector(2, rng));
    REQUIRE(problem.AddEquality(cmc::RotationOrthonormality{}, poses.back()).ok());
    REQUIRE(problem.AddEquality(JointOnPose{}, poses.back(), joint).ok());
    REQUIRE(problem.AddInequality(Mixed32{}, joint, spare).ok());
    equality_rows += 6 + 1;
    if (k > 0) {
      const int phase = std::min(kPhases - 1, (k - 1) / 20);
      REQUIRE(problem.AddCost(Collocation{}, 2e-3, poses[poses.size() - 2], poses.back(),
                              durations[static_cast<std::size_t>(phase)])
                  .ok());
    }
  }
  REQUIRE(problem.Finalize());
  CHECK(problem.num_components() == kKnots + kPhases);
  CHECK(problem.free_variables().empty());
  int total_equalities = 0;
  for (int c = 0; c < problem.num_components(); ++c) {
    total_equalities += problem.component(c).num_equalities;
  }
  CHECK(total_equalities == equality_rows);
  for (const cmc::CostFactor& cost : problem.costs()) CHECK(cost.components.size() == 3);

  const Eigen::VectorXd x =
      problem.initial_point() + 0.01 * RandomVector(problem.ambient_size(), rng);
  const int n = problem.num_components();
  std::vector<cmc::ComponentEvaluation> serial(static_cast<std::size_t>(n)),
      parallel(static_cast<std::size_t>(n));
  for (int c = 0; c < n; ++c) {
    REQUIRE(problem.EvaluateComponent(c, x, &serial[static_cast<std::size_t>(c)]) ==
            cmc::EvalStatus::kOk);
  }
  // Two threads, interleaved components, each writing only its own evaluation objects; run
  // several rounds so that the threads really overlap.
  std::vector<int> statuses(static_cast<std::size_t>(n), -1);
  auto work = [&](int first) {
    for (int round = 0; round < 5; ++round) {
      for (int c = first; c < n; c += 2) {
        statuses[static_cast<std::size_t>(c)] = static_cast<int>(
            problem.EvaluateComponent(c, x, &parallel[static_cast<std::size_t>(c)]));
      }
    }
  };
  std::thread t0(work, 0), t1(work, 1);
  t0.join();
  t1.join();
  for (int c = 0; c < n; ++c) {
    const auto& s = serial[static_cast<std::size_t>(c)];
    const auto& p = parallel[static_cast<std::size_t>(c)];
    CHECK(statuses[static_cast<std::size_t>(c)] == static_cast<int>(cmc::EvalStatus::kOk));
    CHECK(p.h == s.h);
    CHECK(p.g == s.g);
    CHECK(Eigen::MatrixXd(p.J_h_x) == Eigen::MatrixXd(s.J_h_x));
    CHECK(Eigen::MatrixXd(p.J_g_x) == Eigen::MatrixXd(s.J_g_x));
  }
  // Violation checks from two threads at once agree with the serial one.
  double v0 = -1.0, v1 = -1.0;
  std::thread u0([&] { v0 = problem.MaxViolation(x); });
  std::thread u1([&] { v1 = problem.MaxViolation(x); });
  u0.join();
  u1.join();
  double expected = 0.0;
  for (int c = 0; c < n; ++c) expected = std::max(expected, problem.MaxViolation(c, x));
  CHECK(v0 == expected);
  CHECK(v1 == expected);

  // Cost Jacobian of one collocation: 3 rows, 12 + 12 + 2 columns, each block by differences.
  cmc::CostEvaluation costs;
  REQUIRE(problem.EvaluateCosts(x, &costs) == cmc::EvalStatus::kOk);
  CHECK(costs.Jacobian(10).cols() == 26);
  CHECK(FactorJacobianError(problem, problem.costs()[10].factor, x) < 1e-7);
  // The costs on several threads (the 70 collocations are three chunks): the same bits.
  for (int threads : {2, 3}) {
    cmc::CostEvaluation par;
    REQUIRE(problem.EvaluateCosts(x, &par, true, threads) == cmc::EvalStatus::kOk);
    CHECK(par.cost == costs.cost);
    CHECK((par.residuals.array() == costs.residuals.array()).all());
    for (int k = 0; k < costs.num_costs(); ++k)
      CHECK(Eigen::MatrixXd(par.Jacobian(k)) == Eigen::MatrixXd(costs.Jacobian(k)));
  }
}

namespace {
struct FailsAbove {  // r = x, or a failure where x0 > limit
  static constexpr int kInputSize = 1, kOutputSize = 1;
  double limit = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& x, cmc::Vector<1, T>& r) const {
    r[0] = x[0];
    return x[0] <= limit;
  }
};
}  // namespace

TEST_CASE("costs on several threads report the failing cost a serial loop reports",
          "[problem][threads]") {
  // 100 costs; the ones at 40 and 90 (different chunks) fail: the first, whatever the threads.
  cmc::Problem problem;
  for (int k = 0; k < 100; ++k) {
    const auto v = problem.AddVariable<1>(cmc::Vector<1>(k == 40 || k == 90 ? 2.0 : 0.5));
    REQUIRE(problem.AddCost(FailsAbove{1.0}, 1.0, v).ok());
  }
  REQUIRE(problem.Finalize());
  for (int threads : {1, 2, 4}) {
    for (bool jacobians : {false, true}) {
      cmc::CostEvaluation costs;
      CHECK(problem.EvaluateCosts(problem.initial_point(), &costs, jacobians, threads) ==
            cmc::EvalStatus::kFunctorFailed);
      CHECK(costs.failed_factor == problem.costs()[40].factor);
    }
  }
}

TEST_CASE("an evaluation object follows its problem through Add and Finalize", "[problem]") {
  cmc::Problem problem;
  const auto p = problem.AddVariable<3>(cmc::Vector<3>(1, 2, 3));
  const auto q = problem.AddVariable<3>(cmc::Vector<3>(0, 1, 0));
  REQUIRE(problem.AddEquality(UnitSphere{}, p).ok());
  REQUIRE(problem.Finalize());
  cmc::ComponentEvaluation eval;
  REQUIRE(problem.EvaluateComponent(0, problem.initial_point(), &eval) == cmc::EvalStatus::kOk);
  CHECK(eval.h.size() == 1);
  CHECK(eval.J_h_x.cols() == 3);

  REQUIRE(problem.AddEquality(Distance{}, q, p).ok());
  CHECK(problem.EvaluateComponent(0, problem.initial_point(), &eval) ==
        cmc::EvalStatus::kWrongSize);  // not finalized
  REQUIRE(problem.Finalize());
  REQUIRE(problem.EvaluateComponent(0, problem.initial_point(), &eval) == cmc::EvalStatus::kOk);
  CHECK(eval.h.size() == 2);  // the stale layout was rebuilt
  CHECK(eval.J_h_x.cols() == 6);
  Eigen::VectorXd y1, y2;
  REQUIRE(problem.EvaluateFactor(1, problem.initial_point(), &y1) == cmc::EvalStatus::kOk);
  REQUIRE(problem.EvaluateFactor(0, problem.initial_point(), &y2) == cmc::EvalStatus::kOk);
  CHECK(eval.h[0] == y2[0]);  // rows in factor order
  CHECK(eval.h[1] == y1[0]);

  // An object used for a component of another problem is rebuilt, not misread.
  cmc::Problem other;
  REQUIRE(other.AddEquality(UnitSphere{}, other.AddVariable<3>()).ok());
  REQUIRE(other.AddEquality(UnitSphere{}, other.AddVariable<3>()).ok());
  REQUIRE(other.Finalize());
  REQUIRE(other.EvaluateComponent(1, other.initial_point(), &eval) == cmc::EvalStatus::kOk);
  CHECK(eval.component() == 1);
  CHECK(eval.h.size() == 1);
  CHECK(eval.J_h_x.cols() == 3);

  // Moving a problem keeps its handles working.
  cmc::Problem moved = std::move(problem);
  CHECK(moved.AddInequality(Height{}, q).ok());
  REQUIRE(moved.Finalize());
  CHECK(moved.num_components() == 1);
}

TEST_CASE("ParallelFor runs every item once, also nested and from two threads at once",
          "[problem][threads]") {
  // Each item counts its runs; a nested call (run inline) and a second caller finding the
  // pool busy (run on its own thread) must still run each of their items exactly once.
  const auto check = [](int n, int threads) {
    std::vector<std::atomic<int>> runs(static_cast<std::size_t>(n));
    std::atomic<int> nested{0};
    cmc::sparse::ParallelFor(n, threads, [&](int i) {
      runs[static_cast<std::size_t>(i)].fetch_add(1);
      if (i == 1) cmc::sparse::ParallelFor(5, threads, [&](int) { nested.fetch_add(1); });
    });
    int wrong = n > 1 && nested.load() != 5 ? 1 : 0;
    for (const std::atomic<int>& r : runs) wrong += r.load() != 1;
    return wrong;
  };
  int wrong = 0;
  for (int threads = 1; threads <= 4; ++threads)
    for (int n = 0; n <= 40; ++n) wrong += check(n, threads);
  std::atomic<int> concurrent{0};
  auto work = [&] {
    for (int round = 0; round < 200; ++round) concurrent.fetch_add(check(37, 2 + round % 2));
  };
  std::thread a(work), b(work);
  a.join();
  b.join();
  CHECK(wrong == 0);
  CHECK(concurrent.load() == 0);

  // Two threads really run at once: item 0 waits (up to 10 s) until item 1 has started, which
  // only another thread can do meanwhile.
  std::atomic<bool> started{false}, met{false};
  cmc::sparse::ParallelFor(2, 2, [&](int i) {
    if (i == 1) {
      started = true;
      return;
    }
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (!started && std::chrono::steady_clock::now() < until) std::this_thread::yield();
    met = started.load();
  });
  CHECK(met);

  // An item that throws: the exception reaches the caller, and the pool keeps working.
  for (int threads : {1, 2, 3}) {
    std::atomic<int> runs{0};
    CHECK_THROWS_AS(cmc::sparse::ParallelFor(50, threads,
                                             [&](int i) {
                                               runs.fetch_add(1);
                                               if (i == 7) throw std::runtime_error("item 7");
                                             }),
                    std::runtime_error);
    CHECK(runs.load() >= 1);
    CHECK(check(40, threads) == 0);
  }
}
