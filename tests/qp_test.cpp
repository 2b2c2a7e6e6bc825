// Tests of cmc/qp.hpp: NNLS, cone projection, least-distance and convex QPs, against the
// reference notes' cases and against their KKT conditions on random problems.
#include <random>

#include <catch2/catch.hpp>

#include <cmc/qp.hpp>

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using Flags = cmc::FlagList<cmc::Dynamic>;

Vec Project(const Mat& K, const Vec& d, Flags* active = nullptr) {
  Vec theta;
  Flags local;
  const cmc::QpInfo info = cmc::ProjectOntoCone(K, d, &theta, active ? active : &local);
  REQUIRE(info.status == cmc::QpStatus::kSolved);
  return theta;
}

}  // namespace

TEST_CASE("cone projection: reference cases", "[qp]") {
  // Cone {-x + 2y >= 0, 2x - y >= 0} (reference notes).
  Mat K(2, 2);
  K << -1, 2, 2, -1;
  Flags active;
  Vec t = Project(K, Vec::Map(std::vector<double>{1, 0}.data(), 2), &active);
  CHECK((t - Eigen::Vector2d(0.8, 0.4)).norm() < 1e-14);
  CHECK(active[0]);
  CHECK_FALSE(active[1]);
  active.resize(0);
  t = Project(K, Eigen::Vector2d(0, 2), &active);
  CHECK((t - Eigen::Vector2d(0.8, 1.6)).norm() < 1e-14);
  CHECK_FALSE(active[0]);
  CHECK(active[1]);
  active.resize(0);
  t = Project(K, Eigen::Vector2d(-1, -2), &active);
  CHECK(t.norm() < 1e-14);
  CHECK(active[0]);
  CHECK(active[1]);
  // Inside the cone: unchanged.
  t = Project(K, Eigen::Vector2d(1, 1));
  CHECK((t - Eigen::Vector2d(1, 1)).norm() < 1e-15);
}

TEST_CASE("cone projection: KKT on random cones, with and without warm start", "[qp]") {
  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + trial % 7;
    const int m = trial % 9;  // may exceed n: degenerate cones
    Mat K(m, n);
    Vec d(n);
    for (int i = 0; i < K.size(); ++i) K.data()[i] = normal(rng);
    for (int i = 0; i < n; ++i) d[i] = normal(rng);
    Flags active;
    Vec mu;
    Vec theta;
    REQUIRE(cmc::ProjectOntoCone(K, d, &theta, &active, &mu).status == cmc::QpStatus::kSolved);
    const Vec Kt = K * theta;
    if (m > 0) {
      CHECK(Kt.minCoeff() >= -1e-10);
      CHECK(mu.minCoeff() >= 0.0);
      CHECK((theta - d - K.transpose() * mu).norm() < 1e-10);
      CHECK(std::abs(mu.dot(Kt)) < 1e-10);
    }
    // Warm start from the solution and from a random set: same answer.
    Vec theta2;
    REQUIRE(cmc::ProjectOntoCone(K, d, &theta2, &active).status == cmc::QpStatus::kSolved);
    CHECK((theta2 - theta).norm() < 1e-10);
    Flags random(m);
    for (int i = 0; i < m; ++i) random[i] = (rng() % 2) == 0;
    REQUIRE(cmc::ProjectOntoCone(K, d, &theta2, &random).status == cmc::QpStatus::kSolved);
    CHECK((theta2 - theta).norm() < 1e-10);
  }
}

TEST_CASE("NNLS solves a known problem and respects the iteration cap", "[qp]") {
  // min |E u - f|, u >= 0 with the unconstrained solution (1, -1): answer u = (f.e1/|e1|^2, 0).
  Mat E(3, 2);
  E << 1, 0, 0, 1, 0, 0;
  Vec f(3);
  f << 2, -1, 5;
  Vec u;
  Flags passive;
  REQUIRE(cmc::Nnls(E, f, &u, &passive).status == cmc::QpStatus::kSolved);
  CHECK((u - Eigen::Vector2d(2, 0)).norm() < 1e-15);
  Mat E2 = Mat::Identity(4, 4);
  Vec f2 = Vec::Ones(4);
  Flags p2;
  CHECK(cmc::Nnls(E2, f2, &u, &p2, /*max_iterations=*/2).status == cmc::QpStatus::kMaxIterations);
  Vec bad = f2;
  bad[1] = std::numeric_limits<double>::quiet_NaN();
  CHECK(cmc::Nnls(E2, bad, &u, &p2).status == cmc::QpStatus::kNumericalFailure);
}

TEST_CASE("NNLS meets its KKT conditions when columns are nearly parallel", "[qp]") {
  // A pair of columns at an angle of eps: below 1e-3 the normal-equations path hands over to
  // the QR path, so both paths and the hand-over are exercised here.
  std::mt19937 rng(11);
  std::normal_distribution<double> normal;
  const double angles[] = {1e-1, 1e-2, 1e-4, 1e-7, 1e-10};
  for (int trial = 0; trial < 250; ++trial) {
    const int r = 3 + trial % 6;
    const int m = 2 + trial % std::min(r - 1, 5);
    Mat E(r, m);
    for (int i = 0; i < E.size(); ++i) E.data()[i] = normal(rng);
    const double eps = angles[trial % 5];
    for (int i = 0; i < r; ++i) E(i, 1) = E(i, 0) + eps * normal(rng);
    // f inside the thin cone of the pair half the time, so that both columns enter.
    Vec f(r);
    for (int i = 0; i < r; ++i) f[i] = 0.01 * normal(rng);
    if (trial % 2 == 0) f += 2.0 * E.col(0) + 1.0 * E.col(1);
    Vec u;
    Flags passive;
    REQUIRE(cmc::Nnls(E, f, &u, &passive).status == cmc::QpStatus::kSolved);
    const Vec w = E.transpose() * (f - E * u);
    const double scale = E.cwiseAbs().maxCoeff() * f.norm() * (1.0 + u.norm());
    CHECK(u.minCoeff() >= 0.0);
    CHECK(w.maxCoeff() <= 1e-10 * scale);  // no column can still improve
    for (int j = 0; j < m; ++j) {
      if (u[j] > 0.0) CHECK(std::abs(w[j]) <= 1e-9 * scale);  // stationary on the positive set
      CHECK(passive[j] == (u[j] > 0.0));
    }
  }
}

TEST_CASE("least-distance program: feasible, infeasible, KKT", "[qp]") {
  // min |u| s.t. u0 + u1 >= 2 -> (1, 1).
  Mat G(1, 2);
  G << 1, 1;
  Vec b(1);
  b << 2;
  Vec u;
  Flags active;
  cmc::BoundedVector<cmc::Dynamic> lambda;
  REQUIRE(cmc::SolveLeastDistance(G, b, &u, &active, &lambda).status == cmc::QpStatus::kSolved);
  CHECK((u - Eigen::Vector2d(1, 1)).norm() < 1e-14);
  CHECK((u - G.transpose() * lambda).norm() < 1e-14);
  // u0 >= 1 and -u0 >= 0 cannot both hold.
  Mat G2(2, 1);
  G2 << 1, -1;
  Vec b2(2);
  b2 << 1, 0;
  Vec u2;
  Flags a2;
  CHECK(cmc::SolveLeastDistance(G2, b2, &u2, &a2).status == cmc::QpStatus::kInfeasible);
}

TEST_CASE("convex QP meets its KKT conditions on random problems", "[qp]") {
  std::mt19937 rng(11);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 100; ++trial) {
    const int n = 1 + trial % 6;
    const int m = trial % 8;
    Mat L(n, n);
    for (int i = 0; i < L.size(); ++i) L.data()[i] = normal(rng);
    const Mat H = L * L.transpose() + 0.1 * Mat::Identity(n, n);
    Vec c(n), x0(n);
    for (int i = 0; i < n; ++i) {
      c[i] = normal(rng);
      x0[i] = normal(rng);
    }
    Mat A(m, n);
    for (int i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
    const Vec b = A * x0 - Vec::Ones(m);  // x0 strictly feasible
    Vec x;
    Flags active;
    cmc::BoundedVector<cmc::Dynamic> lambda;
    REQUIRE(cmc::SolveConvexQp(H, c, A, b, &x, &active, &lambda).status ==
            cmc::QpStatus::kSolved);
    const double scale = 1.0 + c.norm() + H.norm();
    if (m > 0) {
      CHECK((A * x - b).minCoeff() >= -1e-9 * scale);
      CHECK(lambda.minCoeff() >= 0.0);
      CHECK(std::abs(lambda.dot(A * x - b)) <= 1e-8 * scale);
    }
    CHECK((H * x + c - A.transpose() * lambda).norm() <= 1e-8 * scale);
  }
  // Not positive definite: a status, not a crash.
  Mat H = -Mat::Identity(2, 2);
  Vec c = Vec::Zero(2), x;
  Mat A(0, 2);
  Vec b(0);
  Flags active;
  CHECK(cmc::SolveConvexQp(H, c, A, b, &x, &active).status == cmc::QpStatus::kNumericalFailure);
}

TEST_CASE("convex QP lands exactly on its active rows despite a large gradient", "[qp]") {
  // min 0.5 |x|^2 + c.x s.t. a.x >= 0 with c = -1e3 * (tilted normal): the minimizer is on the
  // row. The Cholesky/LDP reduction alone leaves a.x ~ eps |c| off it, which is 1e-13 of model
  // change against a tangential decrease that can be smaller (a trust-region solve's last step).
  std::mt19937 rng(5);
  std::normal_distribution<double> normal;
  for (int trial = 0; trial < 50; ++trial) {
    const int n = 2 + trial % 5;
    Vec a(n), t(n);
    for (int i = 0; i < n; ++i) {
      a[i] = normal(rng);
      t[i] = normal(rng);
    }
    a.normalize();
    t -= t.dot(a) * a;  // tangential part, small
    const Vec c = 1e3 * a - 1e-7 * t;
    const Mat H = Mat::Identity(n, n);
    Mat A = a.transpose();
    Vec b = Vec::Zero(1), x;
    Flags active;
    REQUIRE(cmc::SolveConvexQp(H, c, A, b, &x, &active).status == cmc::QpStatus::kSolved);
    CHECK(std::abs(a.dot(x)) <= 1e-15 * (1.0 + x.norm()));
    CHECK((x - 1e-7 * t).norm() <= 1e-12);
    const double model = 0.5 * x.squaredNorm() + c.dot(x);
    CHECK(model < 0.0);  // better than x = 0
  }
}
