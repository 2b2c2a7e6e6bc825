// Tests of the sparse component kernel (cmc/sparse/*.hpp): the frame (split, orthonormal basis,
// tangent rows, active set, cone) and the retraction of one constraint-connected component of a
// cmc::Problem, against the dense path (cmc::Cmc with the same functors, cmc::NewtonProjection)
// on a small problem, and on a planar-chain knot in maximal coordinates (the benchmark's form)
// against finite differences and the projection's optimality conditions.
//
// Compile time is a budget: one dense Cmc type (Jet<9>), and the factors' own Jets (3, 4, 6, 7,
// 8, 12, 14, 16, 17). The timing case is hidden ([.timing]); run it with
//   ./sparse_component_test "[timing]"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/QR>

#include <cmc/cmc.hpp>
#include <cmc/problem.hpp>
#include <cmc/sparse/component_frame.hpp>
#include <cmc/sparse/component_projection.hpp>
#include <cmc/sparse/constraint_curvature.hpp>

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ------------------------------------------------------------------ a small problem, two ways
// Three points p0, p1, p2 in R^3: |p0| = 1, |p1 - p0| = 1, |p1 - p2| = 1, p2.z = 0.3 (four
// equalities, tangent dimension 5), with p1.z >= 0 and p2.x + 0.1 p2.y^2 >= 0.2.

struct OnSphere {  // |p|^2 - 1
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, cmc::Vector<1, T>& h) const {
    h[0] = p.squaredNorm() - 1.0;
    return true;
  }
};
struct Link {  // |a - b|^2 - 1
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& a, const cmc::Vector<3, T>& b,
                  cmc::Vector<1, T>& h) const {
    h[0] = (a - b).squaredNorm() - 1.0;
    return true;
  }
};
struct Plane {  // z - 0.3; NaN beyond x > 2.6 (the NaN channel of the retraction tests)
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, cmc::Vector<1, T>& h) const {
    h[0] = p[2] - 0.3;
    if (p[0] > 2.6) h[0] = h[0] * kNaN;
    return true;
  }
};
struct Above {  // z >= 0
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, cmc::Vector<1, T>& g) const {
    g[0] = p[2];
    return true;
  }
};
struct InBall {  // 1 - |p|^2 >= 0
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, cmc::Vector<1, T>& g) const {
    g[0] = 1.0 - p.squaredNorm();
    return true;
  }
};
struct Wall {  // x + 0.1 y^2 - 0.2 >= 0
  static constexpr int kInputSize = 3, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& p, cmc::Vector<1, T>& g) const {
    g[0] = p[0] + 0.1 * p[1] * p[1] - 0.2;
    return true;
  }
};

// The same rows over the whole point, for cmc::Cmc (the dense path).
template <class T>
cmc::Vector<3, T> Seg(const cmc::Vector<9, T>& x, int k) {
  return x.template segment<3>(3 * k);
}
struct DenseEqualities {
  static constexpr int kInputSize = 9, kOutputSize = 4;
  template <class T>
  bool operator()(const cmc::Vector<9, T>& x, cmc::Vector<4, T>& h) const {
    cmc::Vector<1, T> o;
    OnSphere{}(Seg(x, 0), o);
    h[0] = o[0];
    Link{}(Seg(x, 0), Seg(x, 1), o);
    h[1] = o[0];
    Link{}(Seg(x, 1), Seg(x, 2), o);
    h[2] = o[0];
    Plane{}(Seg(x, 2), o);
    h[3] = o[0];
    return true;
  }
};
struct DenseInequalities {
  static constexpr int kInputSize = 9, kOutputSize = 2;
  template <class T>
  bool operator()(const cmc::Vector<9, T>& x, cmc::Vector<2, T>& g) const {
    cmc::Vector<1, T> o;
    Above{}(Seg(x, 1), o);
    g[0] = o[0];
    Wall{}(Seg(x, 2), o);
    g[1] = o[0];
    return true;
  }
};

const cmc::Cmc<cmc::Equalities<DenseEqualities>, cmc::Inequalities<DenseInequalities>>& Dense() {
  static const cmc::Cmc<cmc::Equalities<DenseEqualities>, cmc::Inequalities<DenseInequalities>>
      dense{cmc::Equalities{DenseEqualities{}}, cmc::Inequalities{DenseInequalities{}}};
  return dense;
}
using DenseM = std::decay_t<decltype(Dense())>;

// The sparse problem with the same rows in the same order. `duplicate`: the p1-p2 link twice
// (a rank-deficient J_h).
void BuildThreePoints(cmc::Problem* problem, bool duplicate = false) {
  const auto p0 = problem->AddVariable<3>(cmc::Vector<3>(1, 0, 0));
  const auto p1 = problem->AddVariable<3>(cmc::Vector<3>(1, 0, 1));
  const auto p2 = problem->AddVariable<3>(cmc::Vector<3>(1, 1, 1));
  problem->AddEquality(OnSphere{}, p0);
  problem->AddEquality(Link{}, p0, p1);
  problem->AddEquality(Link{}, p1, p2);
  if (duplicate) problem->AddEquality(Link{}, p1, p2);
  problem->AddEquality(Plane{}, p2);
  problem->AddInequality(Above{}, p1);
  problem->AddInequality(Wall{}, p2);
  REQUIRE(problem->Finalize());
  REQUIRE(problem->num_components() == 1);
}

Eigen::VectorXd RandomVector(int n, std::mt19937& rng, double scale = 1.0) {
  std::normal_distribution<double> normal(0.0, scale);
  Eigen::VectorXd v(n);
  for (int i = 0; i < n; ++i) v[i] = normal(rng);
  return v;
}

// Feasible points of the three-point set from the dense projection of random points; about
// half of them land on an inequality's boundary.
std::vector<DenseM::Point> DenseFeasiblePoints(int count, std::mt19937& rng) {
  std::vector<DenseM::Point> points;
  const cmc::NewtonProjection projection;
  for (int i = 0; static_cast<int>(points.size()) < count && i < 50 * count; ++i) {
    const DenseM::Point z = RandomVector(9, rng);
    DenseM::Point y;
    if (Dense().Project(projection, z, &y).exact()) points.push_back(y);
  }
  REQUIRE(static_cast<int>(points.size()) == count);
  return points;
}

Eigen::MatrixXd Projector(const Eigen::MatrixXd& B) { return B * B.transpose(); }

// The thin Q of Z = Q R with R's diagonal positive (Householder QR, signs fixed): the one
// orthonormal basis of span(Z) with B^T Z upper triangular and a positive diagonal, which is
// what a Cholesky QR of Z gives in exact arithmetic.
Eigen::MatrixXd PositiveQ(const Eigen::MatrixXd& Z) {
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Z);
  Eigen::MatrixXd Q = qr.householderQ() * Eigen::MatrixXd::Identity(Z.rows(), Z.cols());
  for (Eigen::Index j = 0; j < Z.cols(); ++j)
    if (qr.matrixQR()(j, j) < 0.0) Q.col(j) *= -1.0;
  return Q;
}

// max |J - central difference| over h and g of component c at y.
double JacobianError(const cmc::Problem& problem, int c, const Eigen::VectorXd& y) {
  cmc::ComponentEvaluation e, ep, em;
  REQUIRE(problem.EvaluateComponentLocal(c, y, &e) == cmc::EvalStatus::kOk);
  const Eigen::MatrixXd Jh(e.J_h_x), Jg(e.J_g_x);
  double err = 0.0;
  for (int j = 0; j < y.size(); ++j) {
    const double eps = 1e-6 * (1.0 + std::abs(y[j]));
    Eigen::VectorXd yp = y, ym = y;
    yp[j] += eps;
    ym[j] -= eps;
    REQUIRE(problem.EvaluateComponentLocal(c, yp, &ep, false) == cmc::EvalStatus::kOk);
    REQUIRE(problem.EvaluateComponentLocal(c, ym, &em, false) == cmc::EvalStatus::kOk);
    err = std::max(err, ((ep.h - em.h) / (2 * eps) - Jh.col(j)).cwiseAbs().maxCoeff());
    if (e.g.size() > 0)
      err = std::max(err, ((ep.g - em.g) / (2 * eps) - Jg.col(j)).cwiseAbs().maxCoeff());
  }
  return err;
}

// |Proj_cone(B^T (z - y))| at y: zero exactly when y is a KKT point of the projection of z.
double ProjectionOptimality(const cmc::Problem& problem, int c, const Eigen::VectorXd& y,
                            const Eigen::VectorXd& z) {
  cmc::sparse::ComponentFrame f;
  REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, c, y, cmc::Tolerances{}, &f)));
  Eigen::VectorXd theta;
  cmc::sparse::ProjectOntoCone(&f, cmc::sparse::ToTangent(f, z - y), &theta);
  return theta.norm();
}

// ------------------------------------------------------------------ a planar-chain knot
// L links in maximal coordinates, the form of the benchmark (one knot = one component):
// per link a pose (x, y, c, s), a twist (vx, vy, w), a twist acceleration (ax, ay, alpha), the
// joint wrench from the parent (fx, fy, moment) and the joint (q, qd, qdd, tau); pose, twist
// and acceleration recursions, Newton-Euler per link, tau = moment; joint angle and torque
// limits. A pinned ground link (gravity as its acceleration) and a zero wrench beyond the tip
// close the recursions. With `pd`, qdd = -kp q - kd qd per joint (two tangent directions per
// link instead of three).

constexpr double kLength = 0.5, kMass = 1.0, kInertia = kMass * kLength * kLength / 12.0;
constexpr double kGravity = 9.81, kAngleLimit = 2.0, kTorqueLimit = 1e4;

template <class T>
T Cross(T ax, T ay, T bx, T by) {
  return ax * by - ay * bx;
}

struct PinPose {  // (x, y, c, s) = (0, 0, 1, 0)
  static constexpr int kInputSize = 4, kOutputSize = 4;
  template <class T>
  bool operator()(const cmc::Vector<4, T>& p, cmc::Vector<4, T>& h) const {
    h = p;
    h[2] -= 1.0;
    return true;
  }
};
struct Pin3 {  // v = target
  static constexpr int kInputSize = 3, kOutputSize = 3;
  double a = 0.0, b = 0.0, c = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& v, cmc::Vector<3, T>& h) const {
    h[0] = v[0] - a;
    h[1] = v[1] - b;
    h[2] = v[2] - c;
    return true;
  }
};
struct PoseStep {  // child pose from the parent's and the joint angle
  static constexpr int kOutputSize = 4;
  using Blocks = cmc::BlockSizes<4, 4, 4>;  // parent pose, pose, joint
  template <class T>
  bool operator()(const cmc::Vector<4, T>& pp, const cmc::Vector<4, T>& p,
                  const cmc::Vector<4, T>& j, cmc::Vector<4, T>& h) const {
    using std::cos;
    using std::sin;
    const T cq = cos(j[0]), sq = sin(j[0]);
    h[0] = p[0] - pp[0] - kLength * pp[2];
    h[1] = p[1] - pp[1] - kLength * pp[3];
    h[2] = p[2] - (pp[2] * cq - pp[3] * sq);
    h[3] = p[3] - (pp[3] * cq + pp[2] * sq);
    return true;
  }
};
struct TwistStep {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 4, 4>;  // parent twist, twist, parent pose, joint
  template <class T>
  bool operator()(const cmc::Vector<3, T>& vp, const cmc::Vector<3, T>& v,
                  const cmc::Vector<4, T>& pp, const cmc::Vector<4, T>& j,
                  cmc::Vector<3, T>& h) const {
    h[0] = v[0] - vp[0] + kLength * vp[2] * pp[3];
    h[1] = v[1] - vp[1] - kLength * vp[2] * pp[2];
    h[2] = v[2] - vp[2] - j[1];
    return true;
  }
};
struct AccelStep {
  static constexpr int kOutputSize = 3;
  // parent accel, accel, parent pose, parent twist, joint
  using Blocks = cmc::BlockSizes<3, 3, 4, 3, 4>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& ap, const cmc::Vector<3, T>& a,
                  const cmc::Vector<4, T>& pp, const cmc::Vector<3, T>& vp,
                  const cmc::Vector<4, T>& j, cmc::Vector<3, T>& h) const {
    const T w2 = vp[2] * vp[2];
    h[0] = a[0] - ap[0] - kLength * (-ap[2] * pp[3] - w2 * pp[2]);
    h[1] = a[1] - ap[1] - kLength * (ap[2] * pp[2] - w2 * pp[3]);
    h[2] = a[2] - ap[2] - j[2];
    return true;
  }
};
struct NewtonEuler {  // forces and moment about the centre of mass of one link
  static constexpr int kOutputSize = 3;
  // wrench from the parent, wrench onto the child, accel, pose, twist
  using Blocks = cmc::BlockSizes<3, 3, 3, 4, 3>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& f, const cmc::Vector<3, T>& fc,
                  const cmc::Vector<3, T>& a, const cmc::Vector<4, T>& p,
                  const cmc::Vector<3, T>& v, cmc::Vector<3, T>& h) const {
    const T w2 = v[2] * v[2];
    const T hl = 0.5 * kLength;
    const T acx = a[0] + hl * (-a[2] * p[3] - w2 * p[2]);
    const T acy = a[1] + hl * (a[2] * p[2] - w2 * p[3]);
    h[0] = f[0] - fc[0] - kMass * acx;
    h[1] = f[1] - fc[1] - kMass * acy;
    h[2] = f[2] - fc[2] + Cross<T>(-hl * p[2], -hl * p[3], f[0], f[1]) -
           Cross<T>(hl * p[2], hl * p[3], fc[0], fc[1]) - kInertia * a[2];
    return true;
  }
};
struct JointTorque {  // tau = moment of the joint wrench
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 4>;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& f, const cmc::Vector<4, T>& j,
                  cmc::Vector<1, T>& h) const {
    h[0] = j[3] - f[2];
    return true;
  }
};
struct PdLaw {  // qdd = -kp q - kd qd
  static constexpr int kInputSize = 4, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<4, T>& j, cmc::Vector<1, T>& h) const {
    h[0] = j[2] + 4.0 * j[0] + 0.5 * j[1];
    return true;
  }
};
struct JointLimits {  // |q| <= kAngleLimit, |tau| <= kTorqueLimit
  static constexpr int kInputSize = 4, kOutputSize = 4;
  template <class T>
  bool operator()(const cmc::Vector<4, T>& j, cmc::Vector<4, T>& g) const {
    g[0] = kAngleLimit - j[0];
    g[1] = j[0] + kAngleLimit;
    g[2] = (kTorqueLimit - j[3]) / kTorqueLimit;
    g[3] = (j[3] + kTorqueLimit) / kTorqueLimit;
    return true;
  }
};

struct Chain {
  cmc::Problem problem;
  int links = 0;
  // Variable ids per link (ground: index 0 of pose/twist/accel).
  std::vector<int> pose, twist, accel, wrench, joint;
};

// Builds the chain and returns a feasible point from (q, qd, qdd) by the recursions.
Eigen::VectorXd BuildChain(int links, bool pd, Chain* chain, std::mt19937& rng) {
  cmc::Problem& pb = chain->problem;
  chain->links = links;
  std::uniform_real_distribution<double> angle(-1.5, 1.5), rate(-1.0, 1.0);
  std::vector<cmc::Vector<4>> J(static_cast<std::size_t>(links));
  for (auto& j : J) {
    j << angle(rng), rate(rng), rate(rng), 0.0;
    if (pd) j[2] = -4.0 * j[0] - 0.5 * j[1];
  }
  // Forward: poses, twists, accelerations (index 0: ground).
  std::vector<cmc::Vector<4>> P(static_cast<std::size_t>(links + 1));
  std::vector<cmc::Vector<3>> V(P.size()), A(P.size()), F(static_cast<std::size_t>(links + 1));
  P[0] << 0, 0, 1, 0;
  V[0].setZero();
  A[0] << 0, kGravity, 0;
  for (int i = 1; i <= links; ++i) {
    const auto& pp = P[static_cast<std::size_t>(i - 1)];
    const auto& vp = V[static_cast<std::size_t>(i - 1)];
    const auto& ap = A[static_cast<std::size_t>(i - 1)];
    const auto& j = J[static_cast<std::size_t>(i - 1)];
    const double cq = std::cos(j[0]), sq = std::sin(j[0]);
    auto& p = P[static_cast<std::size_t>(i)];
    p << pp[0] + kLength * pp[2], pp[1] + kLength * pp[3], pp[2] * cq - pp[3] * sq,
        pp[3] * cq + pp[2] * sq;
    auto& v = V[static_cast<std::size_t>(i)];
    v << vp[0] - kLength * vp[2] * pp[3], vp[1] + kLength * vp[2] * pp[2], vp[2] + j[1];
    const double w2 = vp[2] * vp[2];
    auto& a = A[static_cast<std::size_t>(i)];
    a << ap[0] + kLength * (-ap[2] * pp[3] - w2 * pp[2]),
        ap[1] + kLength * (ap[2] * pp[2] - w2 * pp[3]), ap[2] + j[2];
  }
  // Backward: wrenches (F[links] beyond the tip is zero), torques.
  F[static_cast<std::size_t>(links)].setZero();
  for (int i = links - 1; i >= 0; --i) {
    const auto& p = P[static_cast<std::size_t>(i + 1)];
    const auto& v = V[static_cast<std::size_t>(i + 1)];
    const auto& a = A[static_cast<std::size_t>(i + 1)];
    const auto& fc = F[static_cast<std::size_t>(i + 1)];
    const double hl = 0.5 * kLength, w2 = v[2] * v[2];
    const double acx = a[0] + hl * (-a[2] * p[3] - w2 * p[2]);
    const double acy = a[1] + hl * (a[2] * p[2] - w2 * p[3]);
    auto& f = F[static_cast<std::size_t>(i)];
    f[0] = fc[0] + kMass * acx;
    f[1] = fc[1] + kMass * acy;
    f[2] = fc[2] - Cross(-hl * p[2], -hl * p[3], f[0], f[1]) +
           Cross(hl * p[2], hl * p[3], fc[0], fc[1]) + kInertia * a[2];
    J[static_cast<std::size_t>(i)][3] = f[2];
  }
  // Variables in id order: ground pose, twist, accel; per link pose, twist, accel, wrench,
  // joint; the tip wrench last.
  std::vector<cmc::Variable<4>> vp;
  std::vector<cmc::Variable<3>> vv, va, vf;
  std::vector<cmc::Variable<4>> vj;
  vp.push_back(pb.AddVariable<4>(P[0]));
  vv.push_back(pb.AddVariable<3>(V[0]));
  va.push_back(pb.AddVariable<3>(A[0]));
  for (int i = 1; i <= links; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    vp.push_back(pb.AddVariable<4>(P[u]));
    vv.push_back(pb.AddVariable<3>(V[u]));
    va.push_back(pb.AddVariable<3>(A[u]));
    vf.push_back(pb.AddVariable<3>(F[u - 1]));
    vj.push_back(pb.AddVariable<4>(J[u - 1]));
  }
  vf.push_back(pb.AddVariable<3>(F[static_cast<std::size_t>(links)]));
  pb.AddEquality(PinPose{}, vp[0]);
  pb.AddEquality(Pin3{}, vv[0]);
  pb.AddEquality(Pin3{0.0, kGravity, 0.0}, va[0]);
  for (int i = 1; i <= links; ++i) {
    const std::size_t u = static_cast<std::size_t>(i);
    pb.AddEquality(PoseStep{}, vp[u - 1], vp[u], vj[u - 1]);
    pb.AddEquality(TwistStep{}, vv[u - 1], vv[u], vp[u - 1], vj[u - 1]);
    pb.AddEquality(AccelStep{}, va[u - 1], va[u], vp[u - 1], vv[u - 1], vj[u - 1]);
    pb.AddEquality(NewtonEuler{}, vf[u - 1], vf[u], va[u], vp[u], vv[u]);
    pb.AddEquality(JointTorque{}, vf[u - 1], vj[u - 1]);
    if (pd) pb.AddEquality(PdLaw{}, vj[u - 1]);
    pb.AddInequality(JointLimits{}, vj[u - 1]);
  }
  pb.AddEquality(Pin3{}, vf[static_cast<std::size_t>(links)]);
  REQUIRE(pb.Finalize());
  REQUIRE(pb.num_components() == 1);
  for (const auto& v : vj) chain->joint.push_back(v.id());
  return pb.initial_point();
}

}  // namespace

// ------------------------------------------------------------------------------ the split

namespace {

using SparseRows = Eigen::SparseMatrix<double, Eigen::RowMajor>;

// m x n, row k: a diagonal entry at column k (so J has full rank) and `extra` others at random
// columns; when dense_first, row 0 reads every column (the row an elimination should take last).
SparseRows RandomSparseRows(int m, int n, int extra, bool dense_first, std::mt19937& rng) {
  std::uniform_int_distribution<int> col(0, n - 1);
  std::uniform_real_distribution<double> val(0.5, 1.5);
  std::vector<Eigen::Triplet<double>> t;
  for (int k = 0; k < m; ++k) {
    std::vector<int> cols{k};
    for (int e = 0; e < extra; ++e) cols.push_back(col(rng));
    if (dense_first && k == 0)
      for (int j = 0; j < n; ++j) cols.push_back(j);
    std::sort(cols.begin(), cols.end());
    cols.erase(std::unique(cols.begin(), cols.end()), cols.end());
    for (int j : cols) t.emplace_back(k, j, (j == k ? 3.0 : 1.0) * val(rng));
  }
  SparseRows J(m, n);
  J.setFromTriplets(t.begin(), t.end());
  J.makeCompressed();
  return J;
}

}  // namespace

TEST_CASE("sparse split: fill-reducing elimination order, the rows' own order for the rank test") {
  std::mt19937 rng(41);
  const double rank = cmc::Tolerances{}.rank;
  int dense_late = 0, sum_late = 0;
  for (int trial = 0; trial < 6; ++trial) {
    const int m = 30 + 5 * trial, n = m + 12;
    const SparseRows J = RandomSparseRows(m, n, 3, /*dense_first=*/true, rng);
    cmc::sparse::VariableReduction red;
    REQUIRE(red.Compute(J, rank) == cmc::sparse::ReductionStatus::kOk);
    // The order is a permutation; the dense row goes late (it is the densest node of J J^T).
    std::vector<int> order = red.order();
    std::vector<int> sorted = order;
    std::sort(sorted.begin(), sorted.end());
    for (int k = 0; k < m; ++k) REQUIRE(sorted[static_cast<std::size_t>(k)] == k);
    const auto at0 = std::find(order.begin(), order.end(), 0) - order.begin();
    if (at0 >= m / 2) ++dense_late;
    // Every solve is in the constraints' own indexing, whatever the order.
    Eigen::MatrixXd Z;
    red.NullSpace(&Z);
    CHECK((J * Z).norm() <= 1e-12 * Z.norm());
    const Eigen::VectorXd rhs = RandomVector(m, rng);
    Eigen::VectorXd d, nu;
    red.SolveBasic(rhs, &d);
    CHECK((J * d - rhs).norm() <= 1e-12 * (1.0 + d.norm()));
    for (int t = 0; t < red.tangent_size(); ++t) CHECK(d[red.nonbasic()[static_cast<std::size_t>(t)]] == 0.0);
    const Eigen::VectorXd nu0 = RandomVector(m, rng);
    red.SolveTransposeBasic(Eigen::VectorXd(J.transpose() * nu0), &nu);
    CHECK((nu - nu0).norm() <= 1e-10 * (1.0 + nu0.norm()));
    // The same pattern with other values reuses the order; another pattern gets its own.
    SparseRows J2 = J;
    for (Eigen::Index p = 0; p < J2.nonZeros(); ++p) J2.valuePtr()[p] *= 1.25;
    REQUIRE(red.Compute(J2, rank) == cmc::sparse::ReductionStatus::kOk);
    CHECK(red.order() == order);
    // Row 0 replaced by row i + row j (i < j): the first constraint depending on earlier
    // ones is j, as in the rows' own order, even where the fill-reducing order eliminates row 0
    // after i and j (then it is row 0 that depends on the others eliminated before it).
    for (const auto& [i, j] : {std::pair<int, int>{1, 2}, {3, m - 1}, {m / 2, m - 2}}) {
      SparseRows D = J;
      D.row(0) = J.row(i) + J.row(j);
      D.makeCompressed();
      // The order of D's pattern, from a full-rank matrix with that pattern.
      SparseRows Dp = D;
      for (Eigen::Index p = Dp.outerIndexPtr()[0]; p < Dp.outerIndexPtr()[1]; ++p)
        Dp.valuePtr()[p] *= 1.0 + 0.1 * static_cast<double>(p - Dp.outerIndexPtr()[0] + 1);
      cmc::sparse::VariableReduction probe;
      REQUIRE(probe.Compute(Dp, rank) == cmc::sparse::ReductionStatus::kOk);
      const std::vector<int>& o = probe.order();
      const auto pos = [&](int r) { return std::find(o.begin(), o.end(), r) - o.begin(); };
      INFO("trial " << trial << " rows " << i << ", " << j << ": positions " << pos(0) << ", "
                    << pos(i) << ", " << pos(j));
      if (pos(0) > pos(i) && pos(0) > pos(j)) ++sum_late;
      CHECK(red.Compute(D, rank) == cmc::sparse::ReductionStatus::kRankDeficient);
      CHECK(red.dependent_row() == j);
      // And a factorization after it is ordered again.
      REQUIRE(red.Compute(J, rank) == cmc::sparse::ReductionStatus::kOk);
      CHECK(red.order() == order);
    }
  }
  // The order differed from the rows' own in the cases that make the checks above bite.
  CHECK(dense_late >= 5);  // 6 measured
  CHECK(sum_late >= 3);    // 5 of 18 measured
}

TEST_CASE("sparse split: a matrix of the last one's pattern is refactored on its pivots") {
  std::mt19937 rng(43);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const double rank = cmc::Tolerances{}.rank;
  // A split is what the header promises: J Z = 0 with Z(nonbasic, :) = I, SolveBasic solves
  // J d = rhs on the basic variables, SolveTransposeBasic inverts J^T on its range. With the
  // pivots of a fresh split, the same numbers exactly (== lets the signed zeros a structural
  // zero can leave pass; no non-zero may differ).
  int kept_other = 0, kept_same = 0, searched_again = 0;
  bool perturbing = false;
  const auto check_split = [&](cmc::sparse::VariableReduction& a, const SparseRows& J) {
    const std::vector<int> previous_basic = a.basic();
    const long r0 = a.refactorizations(), f0 = a.factorizations();
    cmc::sparse::VariableReduction b;
    REQUIRE(a.Compute(J, rank) == b.Compute(J, rank));
    const bool refactored = a.refactorizations() > r0;
    if (perturbing && f0 > 0 && !refactored) ++searched_again;
    CHECK(a.dependent_row() == b.dependent_row());
    if (!a.ok()) return;
    if (refactored) CHECK(a.basic() == previous_basic);
    Eigen::MatrixXd Za, Zb;
    a.NullSpace(&Za);
    b.NullSpace(&Zb);
    CHECK((J * Za).norm() <= 1e-12 * (1.0 + Za.norm()) * (1.0 + J.norm()));
    for (int t = 0; t < a.tangent_size(); ++t)
      CHECK(Za.row(a.nonbasic()[static_cast<std::size_t>(t)]).isApprox(
          Eigen::RowVectorXd::Unit(a.tangent_size(), t)));
    const Eigen::VectorXd rhs = RandomVector(static_cast<int>(J.rows()), rng);
    Eigen::VectorXd da, db, na, nb;
    a.SolveBasic(rhs, &da);
    b.SolveBasic(rhs, &db);
    CHECK((J * da - rhs).norm() <= 1e-11 * (1.0 + da.norm()) * (1.0 + J.norm()));
    const Eigen::VectorXd nu0 = RandomVector(static_cast<int>(J.rows()), rng);
    a.SolveTransposeBasic(Eigen::VectorXd(J.transpose() * nu0), &na);
    b.SolveTransposeBasic(Eigen::VectorXd(J.transpose() * nu0), &nb);
    CHECK((na - nu0).norm() <= 1e-9 * (1.0 + nu0.norm()));
    if (a.basic() == b.basic()) {
      ++kept_same;
      CHECK(a.order() == b.order());
      CHECK((Za.array() == Zb.array()).all());
      CHECK((da.array() == db.array()).all());
      CHECK((na.array() == nb.array()).all());
    } else if (refactored) {
      ++kept_other;
    }
  };
  for (int trial = 0; trial < 4; ++trial) {
    const int m = 40 + 10 * trial, n = m + 15;
    SparseRows J = RandomSparseRows(m, n, 3, /*dense_first=*/trial % 2 == 1, rng);
    // Row 1 on row 0's pattern (for a dependent pair below), and stored zeros in the pattern.
    {
      std::vector<Eigen::Triplet<double>> t;
      for (int k = 0; k < m; ++k)
        for (SparseRows::InnerIterator it(J, k); it; ++it)
          if (k != 1) t.emplace_back(k, static_cast<int>(it.col()), it.value());
      for (SparseRows::InnerIterator it(J, 0); it; ++it)
        t.emplace_back(1, static_cast<int>(it.col()), 0.5 + std::abs(unit(rng)));
      t.emplace_back(1, 1, 3.0);
      J.setFromTriplets(t.begin(), t.end());
      J.makeCompressed();
    }
    SparseRows J0 = J;
    for (Eigen::Index p = 0; p < J0.nonZeros(); p += 7) J0.valuePtr()[p] = 0.0;
    cmc::sparse::VariableReduction red;
    check_split(red, J0);
    // Small changes keep the pivots, large ones and stored zeros turning non-zero may not:
    // then the search runs again.
    perturbing = true;
    for (double size : {1e-9, 1e-4, 1e-2, 0.3, 1.0, 3.0}) {
      for (int rep = 0; rep < 3; ++rep) {
        SparseRows Jt = J0;
        for (Eigen::Index p = 0; p < Jt.nonZeros(); ++p) {
          double& v = Jt.valuePtr()[p];
          v += size * unit(rng) * (v == 0.0 && rep == 2 ? 1.0 : v);
        }
        INFO("trial " << trial << " size " << size << " rep " << rep);
        check_split(red, Jt);
      }
    }
    perturbing = false;
    // A dependent pair on the same pattern (row 1 = 2 row 0), a non-finite entry, then a good
    // matrix again: each with a fresh split's status.
    SparseRows D = J;
    for (Eigen::Index p = D.outerIndexPtr()[1]; p < D.outerIndexPtr()[2]; ++p) {
      const int col = D.innerIndexPtr()[p];
      D.valuePtr()[p] = 2.0 * J.coeff(0, col);
    }
    SparseRows N = J;
    N.valuePtr()[N.nonZeros() / 2] = std::numeric_limits<double>::quiet_NaN();
    for (const SparseRows* M : {&J, &D, &J, &N, &J}) check_split(red, *M);
    CHECK(red.status() == cmc::sparse::ReductionStatus::kOk);
    cmc::sparse::VariableReduction probe;
    CHECK(probe.Compute(D, rank) == cmc::sparse::ReductionStatus::kRankDeficient);
    CHECK(probe.Compute(N, rank) == cmc::sparse::ReductionStatus::kNonFinite);
  }
  // Every path ran: pivots kept that a search also takes, pivots kept that it would not, and
  // searches after a pivot fell below the threshold.
  CHECK(kept_same >= 20);
  CHECK(kept_other >= 3);
  CHECK(searched_again >= 3);
}

TEST_CASE("sparse split: pivot classes choose the basic variables before the Markowitz count") {
  const double rank = cmc::Tolerances{}.rank;
  const auto rows = [](std::initializer_list<std::initializer_list<double>> r) {
    Eigen::MatrixXd D(static_cast<Eigen::Index>(r.size()),
                      static_cast<Eigen::Index>(r.begin()->size()));
    Eigen::Index i = 0;
    for (const auto& row : r) {
      Eigen::Index j = 0;
      for (double v : row) D(i, j++) = v;
      ++i;
    }
    return SparseRows(D.sparseView());
  };
  // x0 + 0.5 x1 = 0: both entries pass the threshold 0.1 and both variables are in one
  // constraint, so the larger entry, x0, becomes basic; with x0 in a higher class, x1 does.
  const SparseRows J = rows({{1.0, 0.5}});
  cmc::sparse::VariableReduction red;
  REQUIRE(red.Compute(J, rank) == cmc::sparse::ReductionStatus::kOk);
  CHECK(red.basic() == std::vector<int>{0});
  red.SetPivotClasses({3, 0});
  REQUIRE(red.Compute(J, rank) == cmc::sparse::ReductionStatus::kOk);
  CHECK(red.basic() == std::vector<int>{1});
  CHECK(red.nonbasic() == std::vector<int>{0});
  // The threshold still rules: a search never takes an entry below a tenth of the largest.
  // (A refactorization keeps its pivot down to a hundredth, see the header: `red` would.)
  cmc::sparse::VariableReduction fresh;
  fresh.SetPivotClasses({3, 0});
  REQUIRE(fresh.Compute(rows({{1.0, 0.05}}), rank) == cmc::sparse::ReductionStatus::kOk);
  CHECK(fresh.basic() == std::vector<int>{0});
  // Back to no classes: the same matrix gives the search's first split again.
  red.SetPivotClasses({});
  REQUIRE(red.Compute(J, rank) == cmc::sparse::ReductionStatus::kOk);
  CHECK(red.basic() == std::vector<int>{0});
  // On random matrices with random classes the split keeps its properties, and the classes
  // summed over the basic variables come out lower than without classes in most trials, never
  // higher on these (the rule is greedy, one pivot column at a time, so this is measured, not
  // a theorem).
  std::mt19937 rng(47);
  std::uniform_int_distribution<int> cls(0, 2);
  int better = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const int m = 20 + trial, n = m + 8;
    const SparseRows R = RandomSparseRows(m, n, 3, trial % 2 == 1, rng);
    std::vector<int> classes(static_cast<std::size_t>(n));
    for (int& c : classes) c = cls(rng);
    cmc::sparse::VariableReduction plain, ranked;
    ranked.SetPivotClasses(classes);
    REQUIRE(plain.Compute(R, rank) == cmc::sparse::ReductionStatus::kOk);
    REQUIRE(ranked.Compute(R, rank) == cmc::sparse::ReductionStatus::kOk);
    Eigen::MatrixXd Z;
    ranked.NullSpace(&Z);
    CHECK((R * Z).norm() <= 1e-12 * (1.0 + Z.norm()) * (1.0 + R.norm()));
    const Eigen::VectorXd rhs = RandomVector(m, rng);
    Eigen::VectorXd d;
    ranked.SolveBasic(rhs, &d);
    CHECK((R * d - rhs).norm() <= 1e-11 * (1.0 + d.norm()) * (1.0 + R.norm()));
    int sum_plain = 0, sum_ranked = 0;
    for (int b : plain.basic()) sum_plain += classes[static_cast<std::size_t>(b)];
    for (int b : ranked.basic()) sum_ranked += classes[static_cast<std::size_t>(b)];
    CHECK(sum_ranked <= sum_plain);
    if (sum_ranked < sum_plain) ++better;
  }
  CHECK(better >= 10);  // the classes changed the split in most trials
}

// ------------------------------------------------------------------------------ the frame

TEST_CASE("sparse frame: same tangent space, active set and cone as the dense path") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(11);
  const cmc::Tolerances tol;
  int with_active = 0;
  for (const DenseM::Point& x : DenseFeasiblePoints(12, rng)) {
    INFO("x = " << x.transpose());
    DenseM::Frame dense{};
    const cmc::FrameStatus ds = Dense().Linearize(x, tol, &dense);
    cmc::sparse::ComponentFrame f;
    const cmc::FrameStatus ss = cmc::sparse::Linearize(problem, 0, x, tol, &f);
    REQUIRE(ss == ds);
    REQUIRE(cmc::IsUsable(ss));
    // Same h, g and Jacobians (the same functors), same span, orthonormal B.
    CHECK((f.h() - dense.h).norm() <= 1e-15);
    CHECK((Eigen::MatrixXd(f.eval.J_h_x) - Eigen::MatrixXd(dense.J_h_x)).norm() <= 1e-14);
    REQUIRE(f.tangent_size() == 5);
    CHECK((f.basis.transpose() * f.basis - Eigen::MatrixXd::Identity(5, 5)).norm() <= 1e-13);
    CHECK((f.eval.J_h_x * f.basis).norm() <= 1e-13);
    CHECK((Projector(f.basis) - Projector(dense.basis)).norm() <= 1e-12);
    // Z from the split spans the same space, and B is its Q factor (B = Z R^-1).
    Eigen::MatrixXd Z;
    f.reduction.NullSpace(&Z);
    CHECK((Projector(f.basis) * Z - Z).norm() <= 1e-12 * (1.0 + Z.norm()));
    CHECK((f.basis - PositiveQ(Z)).norm() <= 1e-12);
    // |T_i|, the active and the degenerate sets.
    for (int i = 0; i < 2; ++i)
      CHECK(std::abs(f.tangent_rows.row(i).norm() - dense.tangent_rows.row(i).norm()) <= 1e-13);
    REQUIRE(static_cast<int>(f.active.size()) == dense.active.size());
    for (std::size_t k = 0; k < f.active.size(); ++k)
      CHECK(f.active[k] == dense.active[static_cast<Eigen::Index>(k)]);
    CHECK(static_cast<int>(f.degenerate.size()) == dense.degenerate.size());
    with_active += f.active.empty() ? 0 : 1;
    // The cone projection of random directions, compared in the ambient space (the two bases
    // differ by a rotation of the tangent space).
    for (int trial = 0; trial < 4; ++trial) {
      const Eigen::VectorXd a = RandomVector(9, rng);
      Eigen::VectorXd theta;
      const cmc::QpInfo qs =
          cmc::sparse::ProjectOntoCone(&f, -cmc::sparse::ToTangent(f, a), &theta);
      DenseM::Tangent theta_d;
      const cmc::QpInfo qd = Dense().ProjectOntoCone(
          &dense, DenseM::Tangent(-Dense().ToTangent(dense, a)), &theta_d);
      REQUIRE(qs.status == cmc::QpStatus::kSolved);
      REQUIRE(qd.status == cmc::QpStatus::kSolved);
      const Eigen::VectorXd vs = cmc::sparse::ToAmbient(f, theta);
      const Eigen::VectorXd vd = Dense().ToAmbient(dense, theta_d);
      CHECK((vs - vd).norm() <= 1e-12 * (1.0 + a.norm()));
      // In the cone, and a projection (Moreau).
      if (!f.active.empty()) CHECK((f.cone * theta).minCoeff() >= -1e-12 * (1.0 + a.norm()));
      const Eigen::VectorXd d = -cmc::sparse::ToTangent(f, a);
      CHECK(std::abs(theta.dot(theta - d)) <= 1e-12 * (1.0 + d.squaredNorm()));
      // Equality multipliers agree with the dense least-squares ones.
      Dense().EstimateEqualityMultipliers(&dense, DenseM::Point(-a));
      Eigen::VectorXd nu;
      cmc::sparse::EstimateEqualityMultipliers(f, -a, &nu);
      CHECK((nu - dense.equality_multipliers).norm() <= 1e-10 * (1.0 + a.norm()));
    }
  }
  CHECK(with_active >= 2);
}

TEST_CASE("sparse frame: Jacobians against central differences") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(3);
  for (int t = 0; t < 3; ++t) {
    const Eigen::VectorXd y = RandomVector(9, rng);
    CHECK(JacobianError(problem, 0, y) <= 1e-7);
  }
  Chain chain;
  const Eigen::VectorXd x = BuildChain(3, false, &chain, rng);
  CHECK(JacobianError(chain.problem, 0, x) <= 1e-6);
  CHECK(JacobianError(chain.problem, 0, Eigen::VectorXd(x + RandomVector(x.size(), rng, 0.1))) <=
        1e-6);
}

TEST_CASE("sparse curvature: C B from per-factor differences against the component's Jacobians") {
  // C = sum nu_i hess h_i + sum mu_j hess g_j, checked along the frame's basis against central
  // differences of the whole component's J^T (nu, mu), with and without a variable scaling.
  std::mt19937 rng(41);
  const cmc::Tolerances tol;
  for (const bool scaled : {false, true}) {
    Chain chain;
    const Eigen::VectorXd x = BuildChain(4, false, &chain, rng);
    const cmc::Problem& problem = chain.problem;
    const int N = static_cast<int>(x.size());
    cmc::sparse::ComponentFrame f;
    Eigen::VectorXd inv_scale;
    if (scaled) {
      inv_scale = (RandomVector(N, rng, 1.0).array().abs() + 0.2).matrix();
      f.inv_scale = inv_scale;
    }
    // The frame's own coordinates: y = s (.) x.
    const Eigen::VectorXd y = scaled ? Eigen::VectorXd(x.cwiseQuotient(inv_scale)) : x;
    REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, 0, y, tol, &f)));
    const Eigen::VectorXd nu = RandomVector(f.eval.h.size(), rng);
    Eigen::VectorXd mu = RandomVector(f.eval.g.size(), rng).cwiseAbs();
    REQUIRE(mu.size() >= 4);
    mu.head(mu.size() / 2).setZero();  // inactive inequalities
    const Eigen::MatrixXd& B = f.basis;
    // Reference: central differences of J_h^T nu + J_g^T mu along each column of B.
    const auto lagrangian_gradient = [&](const Eigen::VectorXd& at) {
      cmc::ComponentEvaluation e;
      Eigen::VectorXd scratch;
      REQUIRE(cmc::sparse::EvaluateScaled(problem, 0, at, f.inv_scale, &scratch, &e, true) ==
              cmc::EvalStatus::kOk);
      return Eigen::VectorXd(e.J_h_x.transpose() * nu + e.J_g_x.transpose() * mu);
    };
    Eigen::MatrixXd reference(N, B.cols());
    const double h = 1e-5;
    for (Eigen::Index k = 0; k < B.cols(); ++k)
      reference.col(k) = (lagrangian_gradient(y + h * B.col(k)) -
                          lagrangian_gradient(y - h * B.col(k))) / (2.0 * h);
    // Another orthonormal basis of the same tangent space.
    Eigen::MatrixXd mix(B.cols(), B.cols());
    for (Eigen::Index j = 0; j < mix.cols(); ++j)
      mix.col(j) = RandomVector(static_cast<int>(mix.rows()), rng);
    const Eigen::MatrixXd rotated = B * PositiveQ(mix);
    using Method = cmc::sparse::ConstraintCurvature::Method;
    for (const Method method : {Method::kAuto, Method::kPerFactor, Method::kAlongBasis}) {
      for (const bool masked : {false, true}) {
        cmc::sparse::ConstraintCurvature curvature;
        REQUIRE(curvature.Compute(problem, f, masked ? &nu : nullptr, masked ? &mu : nullptr,
                                  method) == cmc::EvalStatus::kOk);
        // A 4-link knot has 12 tangent directions, fewer than its Newton-Euler factors read.
        CHECK(curvature.method() == (method == Method::kAuto ? Method::kAlongBasis : method));
        Eigen::MatrixXd CB;
        REQUIRE(curvature.Apply(nu, mu, B, &CB));
        INFO("scaled " << scaled << " masked " << masked << " method "
                       << static_cast<int>(curvature.method()));
        CHECK(reference.norm() > 1e-3);  // the chain's constraints are curved
        CHECK((CB - reference).norm() <= 1e-5 * (1.0 + reference.norm()));
        // B^T C B is symmetric (per factor: exactly; along the basis: to the differences).
        const Eigen::MatrixXd M = B.transpose() * CB;
        CHECK((M - M.transpose()).norm() <= 1e-5 * (1.0 + M.norm()));
        // C B for another basis of the same span, without new evaluations.
        REQUIRE(curvature.Apply(nu, mu, rotated, &CB));
        CHECK((CB - reference * (B.transpose() * rotated)).norm() <=
              1e-5 * (1.0 + reference.norm()));
        // Wrong sizes, and multipliers the masked per-factor differences did not cover, are
        // refused.
        CHECK_FALSE(curvature.Apply(nu.head(nu.size() - 1), mu, B, &CB));
        Eigen::VectorXd all = mu;
        all.setConstant(1.0);
        CHECK(curvature.Apply(nu, all, B, &CB) ==
              !(masked && curvature.method() == Method::kPerFactor));
      }
    }
  }
  // At a 24-link knot (72 tangent directions) the factors read fewer numbers: per factor.
  Chain chain;
  const Eigen::VectorXd x = BuildChain(24, false, &chain, rng);
  cmc::sparse::ComponentFrame f;
  REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(chain.problem, 0, x, tol, &f)));
  cmc::sparse::ConstraintCurvature curvature;
  REQUIRE(curvature.Compute(chain.problem, f) == cmc::EvalStatus::kOk);
  CHECK(curvature.method() == cmc::sparse::ConstraintCurvature::Method::kPerFactor);
  // A frame whose scaling has the wrong size is refused, by either way.
  cmc::sparse::ComponentFrame bad = f;
  bad.inv_scale = Eigen::VectorXd::Ones(3);
  for (const auto method : {cmc::sparse::ConstraintCurvature::Method::kPerFactor,
                            cmc::sparse::ConstraintCurvature::Method::kAlongBasis}) {
    CHECK(curvature.Compute(chain.problem, bad, nullptr, nullptr, method) ==
          cmc::EvalStatus::kWrongSize);
    CHECK_FALSE(curvature.valid());
  }
}

TEST_CASE("sparse frame: rank-deficient J_h and failing factors give statuses") {
  const cmc::Tolerances tol;
  std::mt19937 rng(5);
  const DenseM::Point x = DenseFeasiblePoints(1, rng)[0];
  SECTION("a repeated equality") {
    cmc::Problem problem;
    BuildThreePoints(&problem, /*duplicate=*/true);
    cmc::sparse::ComponentFrame f;
    CHECK(cmc::sparse::Linearize(problem, 0, x, tol, &f) ==
          cmc::FrameStatus::kEqualityRankDeficient);
    CHECK(!f.reduction.ok());
    CHECK(f.reduction.dependent_row() == 3);
    // The retraction reports it at a feasible point and leaves y untouched.
    Eigen::VectorXd y = Eigen::VectorXd::Constant(9, 7.0);
    const cmc::RetractionResult r = cmc::sparse::ComponentProjection{}.Retract(
        problem, f, Eigen::VectorXd::Zero(9), &y);
    CHECK(r.status == cmc::RetractionStatus::kRankDeficient);
    CHECK(y == Eigen::VectorXd::Constant(9, 7.0));
  }
  SECTION("more equality rows than variables") {
    cmc::Problem problem;
    const auto p = problem.AddVariable<3>(cmc::Vector<3>(1, 0, 0));
    problem.AddEquality(OnSphere{}, p);
    problem.AddEquality(PinPose{}, problem.AddVariable<4>());  // another component
    problem.AddEquality(Pin3{}, p);
    problem.AddEquality(Plane{}, p);
    REQUIRE(problem.Finalize());
    cmc::sparse::ComponentFrame f;
    CHECK(cmc::sparse::Linearize(problem, 0, cmc::Vector<3>(1, 0, 0), tol, &f) ==
          cmc::FrameStatus::kEqualityRankDeficient);
    // The pinned 4-block alone is square and regular: a 0-dimensional tangent space.
    CHECK(cmc::sparse::Linearize(problem, 1, Eigen::Vector4d(0, 0, 1, 0), tol, &f) ==
          cmc::FrameStatus::kOk);
    CHECK(f.tangent_size() == 0);
    Eigen::VectorXd y;
    const cmc::RetractionResult r = cmc::sparse::ComponentProjection{}.Project(
        problem, 1, Eigen::Vector4d(0.3, -2, 5, 1), &y);
    REQUIRE(r.status == cmc::RetractionStatus::kSuccess);
    CHECK((y - Eigen::Vector4d(0, 0, 1, 0)).norm() <= 1e-12);
  }
  SECTION("an inequality-only component") {
    cmc::Problem problem;
    const auto p = problem.AddVariable<3>(cmc::Vector<3>(0.1, 0.2, 0.3));
    problem.AddInequality(InBall{}, p);
    problem.AddInequality(Above{}, p);
    REQUIRE(problem.Finalize());
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::sparse::Linearize(problem, 0, problem.initial_point(), tol, &f) ==
            cmc::FrameStatus::kOk);
    CHECK(f.basis == Eigen::MatrixXd::Identity(3, 3));
    CHECK(f.active.empty());
    // From outside the ball and below the floor: the corner circle's nearest point.
    Eigen::VectorXd y;
    const cmc::RetractionResult r =
        cmc::sparse::ComponentProjection{}.Project(problem, 0, Eigen::Vector3d(2, 0, -1), &y);
    REQUIRE(r.status == cmc::RetractionStatus::kSuccess);
    CHECK((y - Eigen::Vector3d(1, 0, 0)).norm() <= 1e-9);
    REQUIRE(cmc::sparse::Linearize(problem, 0, y, tol, &f) == cmc::FrameStatus::kOk);
    CHECK(f.active.size() == 2);
  }
  SECTION("NaN from a functor") {
    cmc::Problem problem;
    BuildThreePoints(&problem);
    Eigen::VectorXd bad = x;
    bad[6] = 2.8;  // p2.x > 2.6: Plane writes NaN
    cmc::sparse::ComponentFrame f;
    CHECK(cmc::sparse::Linearize(problem, 0, bad, tol, &f) ==
          cmc::FrameStatus::kEvaluationFailed);
    Eigen::VectorXd y = Eigen::VectorXd::Constant(9, 7.0);
    const cmc::sparse::ComponentProjection proj;
    CHECK(proj.Project(problem, 0, bad, &y).status == cmc::RetractionStatus::kEvaluationFailed);
    CHECK(proj.Retract(problem, f, Eigen::VectorXd::Zero(9), &y).status ==
          cmc::RetractionStatus::kEvaluationFailed);
    CHECK(y == Eigen::VectorXd::Constant(9, 7.0));
    // A step into the NaN region: the line search backs off; whatever the status, an ok()
    // result is feasible and a failed one leaves y untouched.
    REQUIRE(cmc::sparse::Linearize(problem, 0, x, tol, &f) != cmc::FrameStatus::kEvaluationFailed);
    Eigen::VectorXd v = Eigen::VectorXd::Zero(9);
    v[6] = 3.0;
    const cmc::RetractionResult r = proj.Retract(problem, f, v, &y);
    if (r.ok()) {
      CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
    } else {
      CHECK(y == Eigen::VectorXd::Constant(9, 7.0));
    }
    // A non-finite step is refused.
    v[0] = kNaN;
    CHECK(proj.Retract(problem, f, v, &y).status == cmc::RetractionStatus::kEvaluationFailed);
  }
}

// ------------------------------------------------------------------------------ retraction

// The metric projection, as NewtonProjection computes it (Retract's orthographic start off).
cmc::sparse::ComponentProjection MetricProjection() {
  cmc::sparse::ComponentProjection::Options o;
  o.orthographic = false;
  return cmc::sparse::ComponentProjection(o);
}

// How far y is from the orthographic retraction of z = x + v at the frame f of x: the residual
// of y - z = J_h(x)^T nu + J_g,A(x)^T lambda (A: the rows active at y; lambda >= 0 pushes y
// into g >= 0) by least squares, and the most negative lambda, both relative to 1 + |z - y|.
std::pair<double, double> OrthographicOptimality(const cmc::Problem& problem,
                                                  const cmc::sparse::ComponentFrame& f,
                                                  const Eigen::VectorXd& y,
                                                  const Eigen::VectorXd& z) {
  cmc::ComponentEvaluation at_y;
  REQUIRE(problem.EvaluateComponentLocal(0, y, &at_y, false) == cmc::EvalStatus::kOk);
  const Eigen::MatrixXd Jh = f.eval.J_h_x, Jg = f.eval.J_g_x;
  std::vector<int> active;
  for (Eigen::Index i = 0; i < at_y.g.size(); ++i)
    if (std::abs(at_y.g[i]) <= 1e-9) active.push_back(static_cast<int>(i));
  const Eigen::Index nh = Jh.rows(), na = static_cast<Eigen::Index>(active.size());
  Eigen::MatrixXd A(y.size(), nh + na);
  A.leftCols(nh) = Jh.transpose();
  for (Eigen::Index j = 0; j < na; ++j) A.col(nh + j) = Jg.row(active[static_cast<std::size_t>(j)]).transpose();
  const Eigen::VectorXd r = y - z;
  const Eigen::VectorXd mult = A.colPivHouseholderQr().solve(r);
  const double scale = 1.0 + r.norm();
  const double lambda_min = na > 0 ? mult.tail(na).minCoeff() : 0.0;
  return {(A * mult - r).norm() / scale, lambda_min / scale};
}

TEST_CASE("sparse retraction: the orthographic retraction moves along the start's normal cone") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(34);
  const cmc::Tolerances tol;
  const cmc::sparse::ComponentProjection orthographic;  // the default
  const cmc::sparse::ComponentProjection metric = MetricProjection();
  cmc::sparse::ComponentProjection::Workspace ws;
  int certified = 0, second_order = 0;
  for (const DenseM::Point& x : DenseFeasiblePoints(16, rng)) {
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, 0, x, tol, &f)));
    for (int trial = 0; trial < 8; ++trial) {
      Eigen::VectorXd v = RandomVector(9, rng, trial < 4 ? 0.05 : 0.25);
      if (trial % 2 == 0) v = f.basis * (f.basis.transpose() * v);  // tangent
      INFO("x = " << x.transpose() << "\nv = " << v.transpose());
      Eigen::VectorXd y;
      const cmc::RetractionResult r = orthographic.Retract(problem, f, v, &y, &ws);
      INFO(cmc::ToString(r.status) << " in " << r.iterations);
      REQUIRE(r.ok());
      CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
      if (!r.exact()) continue;
      // Where the chord iteration does not settle, Retract falls back on the metric projection.
      const auto [residual, lambda_min] = OrthographicOptimality(problem, f, y, x + v);
      if (residual <= 1e-9 && lambda_min >= -1e-9)
        ++certified;
      else
        CHECK(ProjectionOptimality(problem, 0, y, x + v) <= 1e-9);
    }
    // Both retractions are second order: they differ by O(t^3) along a tangent direction that
    // no active row blocks (halving t divides the gap by about 8).
    if (!f.active.empty()) continue;
    const Eigen::VectorXd v = cmc::sparse::ToAmbient(f, RandomVector(f.basis.cols(), rng)).normalized();
    double gap[2];
    for (int k = 0; k < 2; ++k) {
      const double t = k == 0 ? 0.1 : 0.05;
      Eigen::VectorXd yo, ym;
      REQUIRE(orthographic.Retract(problem, f, t * v, &yo, &ws).exact());
      REQUIRE(metric.Retract(problem, f, t * v, &ym, &ws).exact());
      gap[k] = (yo - ym).norm();
    }
    INFO("gap at t = 0.1: " << gap[0] << ", at 0.05: " << gap[1]);
    CHECK(gap[1] <= 0.2 * gap[0] + 1e-13);
    ++second_order;
  }
  CHECK(certified >= 110);  // 125 of 128 measured (a chord that gives up at a contraction above 0.7)
  CHECK(second_order >= 2);
}

// How far y is from the graph retraction of z = x + v at the frame f of x, in the tangent
// metric W (identity when null): the residual of W B_N^-1 (y - z)_N = T_A^T lambda (B_N: the
// basis' rows at the split's non-basic variables, T = J_g(x) B, A: the rows active at y) by
// least squares, and the most negative lambda, both relative to 1 + |W B_N^-1 (y - z)_N|.
std::pair<double, double> GraphOptimality(const cmc::Problem& problem,
                                          const cmc::sparse::ComponentFrame& f,
                                          const Eigen::VectorXd& y, const Eigen::VectorXd& z,
                                          const Eigen::MatrixXd* W) {
  cmc::ComponentEvaluation at_y;
  REQUIRE(problem.EvaluateComponentLocal(0, y, &at_y, false) == cmc::EvalStatus::kOk);
  const std::vector<int>& nb = f.reduction.nonbasic();
  const Eigen::Index n = f.basis.cols();
  REQUIRE(static_cast<Eigen::Index>(nb.size()) == n);
  Eigen::MatrixXd BN(n, n);
  Eigen::VectorXd rN(n);
  for (Eigen::Index t = 0; t < n; ++t) {
    BN.row(t) = f.basis.row(nb[static_cast<std::size_t>(t)]);
    rN[t] = y[nb[static_cast<std::size_t>(t)]] - z[nb[static_cast<std::size_t>(t)]];
  }
  Eigen::VectorXd a = BN.fullPivLu().solve(rN);
  if (W != nullptr) a = *W * a;
  std::vector<int> active;
  for (Eigen::Index i = 0; i < at_y.g.size(); ++i)
    if (std::abs(at_y.g[i]) <= 1e-9) active.push_back(static_cast<int>(i));
  const double scale = 1.0 + a.norm();
  if (active.empty()) return {a.norm() / scale, 0.0};
  Eigen::MatrixXd TA(n, static_cast<Eigen::Index>(active.size()));
  for (std::size_t j = 0; j < active.size(); ++j)
    TA.col(static_cast<Eigen::Index>(j)) = f.tangent_rows.row(active[j]).transpose();
  const Eigen::VectorXd lambda = TA.colPivHouseholderQr().solve(a);
  return {(TA * lambda - a).norm() / scale, lambda.minCoeff() / scale};
}

TEST_CASE("sparse retraction: the graph retraction keeps the non-basic variables") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(35);
  const cmc::Tolerances tol;
  cmc::sparse::ComponentProjection::Options o;
  o.graph = true;
  const cmc::sparse::ComponentProjection graph(o);
  cmc::sparse::ComponentProjection::Workspace ws;
  int certified = 0, bound = 0, first_order = 0;
  for (const DenseM::Point& x : DenseFeasiblePoints(16, rng)) {
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, 0, x, tol, &f)));
    const Eigen::Index n = f.basis.cols();
    // A tangent metric with a condition number of about 100.
    const Eigen::MatrixXd M = RandomVector(static_cast<int>(n * n), rng).reshaped(n, n);
    const Eigen::MatrixXd W = M * M.transpose() + 0.05 * M.squaredNorm() * Eigen::MatrixXd::Identity(n, n);
    const Eigen::LLT<Eigen::MatrixXd> llt(W);
    for (int trial = 0; trial < 8; ++trial) {
      const Eigen::VectorXd v = cmc::sparse::ToAmbient(
          f, RandomVector(static_cast<int>(n), rng, trial < 4 ? 0.05 : 0.25));
      const bool metric = trial % 2 == 1;
      INFO("x = " << x.transpose() << "\nv = " << v.transpose() << "\nmetric " << metric);
      Eigen::VectorXd y;
      const cmc::RetractionResult r =
          graph.Retract(problem, f, v, &y, &ws, metric ? &llt : nullptr);
      INFO(cmc::ToString(r.status) << " in " << r.iterations);
      REQUIRE(r.ok());
      CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
      if (!r.exact()) continue;
      // Where the chord does not settle, Retract falls back on the metric projection.
      const auto [residual, lambda_min] = GraphOptimality(problem, f, y, x + v, metric ? &W : nullptr);
      if (residual <= 1e-9 && lambda_min >= -1e-9) {
        ++certified;
        cmc::ComponentEvaluation at_y;
        REQUIRE(problem.EvaluateComponentLocal(0, y, &at_y, false) == cmc::EvalStatus::kOk);
        if ((at_y.g.array().abs() <= 1e-9).any()) ++bound;
      } else {
        CHECK(ProjectionOptimality(problem, 0, y, x + v) <= 1e-9);
      }
    }
    // A first-order retraction: with no active row, y - x - v is O(t^2) (halving t divides it
    // by about 4), and it lies on the basic variables only.
    if (!f.active.empty()) continue;
    const Eigen::VectorXd v = cmc::sparse::ToAmbient(f, RandomVector(static_cast<int>(n), rng)).normalized();
    double gap[2], off_basic = 0.0;
    for (int k = 0; k < 2; ++k) {
      const double t = k == 0 ? 0.1 : 0.05;
      Eigen::VectorXd y;
      REQUIRE(graph.Retract(problem, f, t * v, &y, &ws).exact());
      gap[k] = (y - x - t * v).norm();
      for (int j : f.reduction.nonbasic()) off_basic = std::max(off_basic, std::abs((y - x - t * v)[j]));
    }
    INFO("gap at t = 0.1: " << gap[0] << ", at 0.05: " << gap[1]);
    CHECK(gap[1] <= 0.3 * gap[0] + 1e-13);
    CHECK(gap[1] >= 0.2 * gap[0]);
    CHECK(off_basic <= 1e-12);
    ++first_order;
  }
  INFO("certified " << certified << ", with a row at its bound " << bound);
  CHECK(certified >= 100);
  CHECK(bound >= 10);
  CHECK(first_order >= 2);
}

TEST_CASE("sparse retraction: lands on the set and agrees with the dense NewtonProjection") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(21);
  const cmc::Tolerances tol;
  const cmc::sparse::ComponentProjection sparse = MetricProjection();
  cmc::sparse::ComponentProjection::Workspace ws;
  const cmc::NewtonProjection newton;
  int compared = 0, onto_boundary = 0;
  for (const DenseM::Point& x : DenseFeasiblePoints(8, rng)) {
    DenseM::Frame dense{};
    REQUIRE(cmc::IsUsable(Dense().Linearize(x, tol, &dense)));
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, 0, x, tol, &f)));
    // R(0) = x.
    Eigen::VectorXd y;
    REQUIRE(sparse.Retract(problem, f, Eigen::VectorXd::Zero(9), &y, &ws).exact());
    CHECK((y - x).norm() <= 1e-13);
    for (int trial = 0; trial < 8; ++trial) {
      const double scale = trial < 4 ? 0.05 : 0.25;
      Eigen::VectorXd v = RandomVector(9, rng, scale);
      if (trial % 2 == 0) v = f.basis * (f.basis.transpose() * v);  // tangent
      INFO("x = " << x.transpose() << "\nv = " << v.transpose());
      const cmc::RetractionResult rs = sparse.Retract(problem, f, v, &y, &ws);
      INFO("sparse: " << cmc::ToString(rs.status) << " in " << rs.iterations);
      REQUIRE(rs.status == cmc::RetractionStatus::kSuccess);
      CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
      CHECK(ProjectionOptimality(problem, 0, y, x + v) <= 1e-9);
      DenseM::Point yd;
      const cmc::RetractionResult rd = Dense().Retract(newton, dense, DenseM::Point(v), &yd);
      if (rd.exact()) {
        // Both are KKT points of the same projection from nearby starts: the same one.
        CHECK((y - yd).norm() <= 1e-9);
        ++compared;
      }
      cmc::sparse::ComponentFrame fy;
      cmc::sparse::Linearize(problem, 0, y, tol, &fy);
      onto_boundary += static_cast<int>(fy.active.size() > f.active.size());
    }
  }
  CHECK(compared >= 50);
  CHECK(onto_boundary >= 1);  // some steps crossed a boundary and were stopped on it
}

TEST_CASE("sparse retraction: DR(0)[v] = v, and projections from far away") {
  cmc::Problem problem;
  BuildThreePoints(&problem);
  std::mt19937 rng(8);
  const cmc::Tolerances tol;
  const cmc::sparse::ComponentProjection sparse;
  cmc::sparse::ComponentProjection::Workspace ws;
  for (const DenseM::Point& x : DenseFeasiblePoints(4, rng)) {
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(problem, 0, x, tol, &f)));
    Eigen::VectorXd theta;
    cmc::sparse::ProjectOntoCone(&f, RandomVector(5, rng), &theta);
    if (theta.norm() < 1e-6) continue;
    const Eigen::VectorXd v = cmc::sparse::ToAmbient(f, theta / theta.norm());
    double err[2];
    const double ts[2] = {1e-3, 1e-4};
    for (int k = 0; k < 2; ++k) {
      Eigen::VectorXd y;
      REQUIRE(sparse.Retract(problem, f, ts[k] * v, &y, &ws).ok());
      err[k] = ((y - x) / ts[k] - v).norm();
    }
    CHECK(err[1] <= 1e-3);
    CHECK(err[1] <= 0.2 * err[0] + 1e-9);
  }
  // From random points (infeasible, some far): a feasible KKT point of the projection, or a
  // status; the dense policy from the same start ends at the same point when both certify and
  // land close (the projection from far away need not be unique).
  int ok = 0;
  for (int t = 0; t < 20; ++t) {
    const Eigen::VectorXd z = RandomVector(9, rng, 2.0);
    Eigen::VectorXd y = Eigen::VectorXd::Constant(9, 7.0);
    const cmc::RetractionResult r = sparse.Project(problem, 0, z, &y, &ws);
    INFO("z = " << z.transpose() << " status " << cmc::ToString(r.status));
    if (!r.ok()) {
      CHECK(y == Eigen::VectorXd::Constant(9, 7.0));
      continue;
    }
    ++ok;
    CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
    if (r.exact()) CHECK(ProjectionOptimality(problem, 0, y, z) <= 1e-8 * (1.0 + z.norm()));
    // FeasiblePoint runs the same iteration and stops at its first feasible iterate: feasible,
    // reported as not settled, and no later than Project's end.
    Eigen::VectorXd yf = Eigen::VectorXd::Constant(9, 7.0);
    const cmc::RetractionResult rf = sparse.FeasiblePoint(problem, 0, z, &yf, &ws);
    REQUIRE(rf.ok());
    CHECK(rf.status == cmc::RetractionStatus::kInexact);
    CHECK(problem.MaxViolationLocal(0, yf) <= tol.feasibility);
    CHECK(rf.iterations <= r.iterations);
  }
  CHECK(ok >= 16);
}

TEST_CASE("sparse kernel on a planar-chain knot") {
  std::mt19937 rng(17);
  const cmc::Tolerances tol;
  for (const bool pd : {false, true}) {
    Chain chain;
    const int links = 4;
    const Eigen::VectorXd x = BuildChain(links, pd, &chain, rng);
    const cmc::Problem& problem = chain.problem;
    REQUIRE(problem.MaxViolationLocal(0, x) <= 1e-12);
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::sparse::Linearize(problem, 0, x, tol, &f) == cmc::FrameStatus::kOk);
    const int N = static_cast<int>(x.size());
    CHECK(N == 17 * links + 13);
    CHECK(f.tangent_size() == (pd ? 2 : 3) * links);
    CHECK((f.basis.transpose() * f.basis - Eigen::MatrixXd::Identity(f.tangent_size(), f.tangent_size())).norm() <= 1e-12);
    CHECK((f.eval.J_h_x * f.basis).norm() <= 1e-12 * (1.0 + f.eval.J_h_x.norm()));
    // The same span as a dense QR of J_h^T.
    const Eigen::MatrixXd Jt = Eigen::MatrixXd(f.eval.J_h_x).transpose();
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Jt);
    const Eigen::MatrixXd Q = qr.householderQ();
    const Eigen::MatrixXd Bd = Q.rightCols(f.tangent_size());
    CHECK((Projector(f.basis) - Projector(Bd)).norm() <= 1e-11);
    // B = Z R^-1 for the split's Z, one pass or two (the retraction's iterates use one).
    Eigen::MatrixXd Z;
    f.reduction.NullSpace(&Z);
    const Eigen::MatrixXd Qz = PositiveQ(Z);
    CHECK((f.basis - Qz).norm() <= 1e-11);
    cmc::sparse::FrameOptions one_pass;
    one_pass.orthonormalization_passes = 1;
    cmc::sparse::ComponentFrame f1;
    REQUIRE(cmc::sparse::LinearizeEqualities(problem, 0, x, tol, &f1, one_pass) ==
            cmc::FrameStatus::kOk);
    CHECK((f1.basis - Qz).norm() <= 1e-9);
    CHECK((f1.basis.transpose() * f1.basis -
           Eigen::MatrixXd::Identity(f.tangent_size(), f.tangent_size())).norm() <= 1e-9);
    // Tangent steps of growing size (torque limits inactive, angle limits possibly crossed).
    const cmc::sparse::ComponentProjection sparse;
    const cmc::sparse::ComponentProjection metric = MetricProjection();
    cmc::sparse::ComponentProjection::Workspace ws;
    int orthographic = 0;
    for (const double scale : {0.01, 0.1, 0.3}) {
      for (int t = 0; t < 3; ++t) {
        Eigen::VectorXd v = f.basis * RandomVector(f.tangent_size(), rng, scale);
        Eigen::VectorXd y;
        cmc::RetractionResult r = metric.Retract(problem, f, v, &y, &ws);
        INFO("pd " << pd << " scale " << scale << ": " << cmc::ToString(r.status) << " in "
                   << r.iterations);
        REQUIRE(r.status == cmc::RetractionStatus::kSuccess);
        CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
        CHECK(ProjectionOptimality(problem, 0, y, x + v) <= 1e-9);
        r = sparse.Retract(problem, f, v, &y, &ws);
        REQUIRE(r.status == cmc::RetractionStatus::kSuccess);
        CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
        const auto [residual, lambda_min] = OrthographicOptimality(problem, f, y, x + v);
        if (residual <= 1e-9 && lambda_min >= -1e-9)
          ++orthographic;
        else
          CHECK(ProjectionOptimality(problem, 0, y, x + v) <= 1e-9);
      }
    }
    CHECK(orthographic >= 6);
    // A joint driven past its angle limit ends on it.
    Eigen::VectorXd v = Eigen::VectorXd::Zero(N);
    const int q0 = problem.local_offset(chain.joint[1]);
    v[q0] = kAngleLimit + 0.5 - x[q0];
    v = f.basis * (f.basis.transpose() * v);
    Eigen::VectorXd y;
    const cmc::RetractionResult r = sparse.Retract(problem, f, v, &y, &ws);
    REQUIRE(r.ok());
    CHECK(problem.MaxViolationLocal(0, y) <= tol.feasibility);
  }
}

// ------------------------------------------------------------------------------ timing

TEST_CASE("sparse kernel timing at knot size", "[.timing]") {
  using Clock = std::chrono::steady_clock;
  const auto us = [](Clock::duration d) {
    return std::chrono::duration<double, std::micro>(d).count();
  };
  std::mt19937 rng(29);
  for (const bool pd : {false, true}) {
    Chain chain;
    const Eigen::VectorXd x = BuildChain(24, pd, &chain, rng);
    const cmc::Problem& problem = chain.problem;
    const cmc::Tolerances tol;
    REQUIRE(problem.MaxViolationLocal(0, x) <= 1e-10);
    cmc::sparse::ComponentFrame f;
    REQUIRE(cmc::sparse::Linearize(problem, 0, x, tol, &f) == cmc::FrameStatus::kOk);
    const int N = static_cast<int>(x.size()), m = static_cast<int>(f.eval.h.size());
    const int d = f.tangent_size();
    const int reps = 200;
    cmc::ComponentEvaluation eval;
    auto t0 = Clock::now();
    for (int i = 0; i < reps; ++i) problem.EvaluateComponentLocal(0, x, &eval, true);
    const double t_eval = us(Clock::now() - t0) / reps;
    cmc::sparse::VariableReduction red;
    t0 = Clock::now();
    for (int i = 0; i < reps; ++i) red.Compute(eval.J_h_x, tol.rank);
    const double t_lu = us(Clock::now() - t0) / reps;
    Eigen::MatrixXd B, gram, stacked;
    t0 = Clock::now();
    for (int i = 0; i < reps; ++i) red.NullSpaceBlock();
    const double t_z = us(Clock::now() - t0) / reps;
    t0 = Clock::now();
    for (int i = 0; i < reps; ++i)
      cmc::sparse::internal::OrthonormalizeNullSpace(&red, &B, &gram, &stacked);
    const double t_orth = us(Clock::now() - t0) / reps - t_z;  // (it computes X itself)
    t0 = Clock::now();
    for (int i = 0; i < reps; ++i) cmc::sparse::Linearize(problem, 0, x, tol, &f);
    const double t_frame = us(Clock::now() - t0) / reps;
    // References: a dense Householder QR of J_h^T with its thin Q, and Eigen's SparseQR.
    const Eigen::MatrixXd Jt = Eigen::MatrixXd(eval.J_h_x).transpose();
    Eigen::MatrixXd Qd;
    t0 = Clock::now();
    for (int i = 0; i < 5; ++i) {
      const Eigen::HouseholderQR<Eigen::MatrixXd> qr(Jt);
      Qd = qr.householderQ() * Eigen::MatrixXd::Identity(N, N).rightCols(d);
    }
    const double t_dense = us(Clock::now() - t0) / 5;
    // Retractions of tangent steps.
    const cmc::sparse::ComponentProjection sparse;
    cmc::sparse::ComponentProjection::Workspace ws;
    for (const double scale : {0.01, 0.1, 0.3}) {
      double total = 0.0;
      int its = 0, success = 0;
      const int n_ret = 20;
      for (int t = 0; t < n_ret; ++t) {
        const Eigen::VectorXd v = f.basis * RandomVector(d, rng, scale);
        Eigen::VectorXd y;
        t0 = Clock::now();
        const cmc::RetractionResult r = sparse.Retract(problem, f, v, &y, &ws);
        total += us(Clock::now() - t0);
        its += r.iterations;
        success += r.exact() ? 1 : 0;
      }
      std::printf("N=%d m=%d d=%d ng=%d nnz(J_h)=%d nnz(L)=%d | retract |v|~%.2f*sqrt(d): "
                  "%.0f us, %.1f iterations, %d/%d kSuccess\n",
                  N, m, d, static_cast<int>(f.eval.g.size()),
                  static_cast<int>(eval.J_h_x.nonZeros()), red.l_nonzeros(), scale,
                  total / n_ret, static_cast<double>(its) / n_ret, success, n_ret);
    }
    std::printf("N=%d m=%d d=%d: evaluate+J %.0f us, LU %.0f us, X %.0f us, CholQR2 %.0f us, "
                "Linearize total %.0f us | dense QR of J^T + thin Q %.0f us\n",
                N, m, d, t_eval, t_lu, t_z, t_orth, t_frame, t_dense);
  }
}
