// Tests of cmc/qp.hpp: NNLS, cone projection, least-distance and convex QPs, against the
// reference notes' cases, analytic optima and their KKT conditions on random problems: badly
// scaled, degenerate, infeasible by construction, and from every warm start.
#include <algorithm>
#include <random>
#include <string>
#include <vector>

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
  CHECK(cmc::SolveConvexQp(H, c, A, b, &x, &active).status == cmc::QpStatus::kIndefinite);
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

namespace {

// The KKT conditions of min 0.5 x^T H x + c^T x s.t. A x >= b, each relative to the sizes of its
// terms (the tests' own check, independent of the library's): every row, lambda >= 0,
// stationarity and complementarity. Returns what failed, or "" when they hold.
std::string QpKkt(const Mat& H, const Vec& c, const Mat& A, const Vec& b, const Vec& x,
                  const Vec& lambda, double tol) {
  const double xn = x.norm();
  Vec g = H * x + c;
  double gs = H.norm() * xn + c.norm(), gap = 0.0, gap_scale = 0.0;
  for (int i = 0; i < A.rows(); ++i) {
    const double an = A.row(i).norm();
    const double slack = A.row(i).dot(x) - b[i];
    const double scale = an * xn + std::abs(b[i]);
    if (slack < -tol * scale)
      return "row " + std::to_string(i) + " violated by " + std::to_string(-slack / scale);
    if (!(lambda[i] >= 0.0)) return "lambda " + std::to_string(i) + " negative";
    g -= lambda[i] * A.row(i).transpose();
    gs += lambda[i] * an;
    gap += lambda[i] * std::abs(slack);
    gap_scale += lambda[i] * scale;
  }
  if (!(g.norm() <= tol * gs)) return "stationarity " + std::to_string(g.norm() / gs);
  if (!(gap <= tol * gap_scale)) return "complementarity " + std::to_string(gap / gap_scale);
  return "";
}

double RelDiff(const Vec& a, const Vec& b) {
  const double scale = std::max(a.norm(), b.norm());
  return scale > 0.0 ? (a - b).norm() / scale : 0.0;
}

std::string StatusIs(cmc::QpStatus got, cmc::QpStatus want) {
  return got == want ? "" : std::string("status ") + cmc::ToString(got) + ", want " +
                                cmc::ToString(want);
}

}  // namespace

// Each trial below makes one assertion (what failed, if anything, in its message), so a failure
// count is a count of problems.

TEST_CASE("least-distance: feasible by construction at any scale, and scale-covariant", "[qp]") {
  // b = G x_feas - slack with slack >= 0 (zero on half the rows): always feasible, and the
  // minimum-norm point is no longer than x_feas. Scaling b by s scales u by s; scaling rows of
  // (G, b) changes nothing.
  std::mt19937 rng(21);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int trial = 0; trial < 2000; ++trial) {
    const int p = 1 + trial % 6;
    const int m = 1 + (trial / 6) % 10;
    const double size = std::pow(10.0, -8.0 + 15.0 * uniform(rng));  // |x_feas|: 1e-8 .. 1e7
    Mat G(m, p);
    for (int i = 0; i < G.size(); ++i) G.data()[i] = normal(rng);
    Vec xf(p);
    for (int i = 0; i < p; ++i) xf[i] = normal(rng);
    xf *= size / xf.norm();
    Vec slack(m);
    for (int i = 0; i < m; ++i)
      slack[i] = uniform(rng) < 0.5 ? 0.0 : uniform(rng) * size * G.row(i).norm();
    const Vec b = G * xf - slack;
    Vec row_scale(m);
    for (int i = 0; i < m; ++i) row_scale[i] = std::pow(10.0, -6.0 + 12.0 * uniform(rng));
    Vec u;
    Flags active;
    cmc::BoundedVector<cmc::Dynamic> lambda;
    const cmc::QpStatus status = cmc::SolveLeastDistance(G, b, &u, &active, &lambda).status;
    std::string fail = StatusIs(status, cmc::QpStatus::kSolved);
    if (fail.empty()) fail = QpKkt(Mat::Identity(p, p), Vec::Zero(p), G, b, u, lambda, 1e-9);
    if (fail.empty() && !(u.norm() <= xf.norm() * (1.0 + 1e-9))) fail = "longer than x_feas";
    for (double s = 1e-8; fail.empty() && s <= 1e8; s *= 1e4) {
      Vec us;
      Flags as;
      if (cmc::SolveLeastDistance(G, Vec(s * b), &us, &as).status != status ||
          !(RelDiff(us, s * u) <= 1e-9))
        fail = "b scaled by " + std::to_string(s) + ": not s u";
    }
    Vec ur;
    Flags ar;
    if (fail.empty() && (cmc::SolveLeastDistance(Mat(row_scale.asDiagonal() * G),
                                                 Vec(row_scale.cwiseProduct(b)), &ur, &ar)
                                 .status != status ||
                         !(RelDiff(ur, u) <= 1e-9)))
      fail = "rows scaled: a different u";
    INFO("trial " << trial << " p " << p << " m " << m << " |x_feas| " << size << ": " << fail);
    CHECK(fail.empty());
  }
}

TEST_CASE("least-distance: inconsistent by construction is infeasible at any scale", "[qp]") {
  // Rows with y^T G = 0 for some y >= 0 and y^T b > 0 (Farkas: no u), among random other rows.
  std::mt19937 rng(23);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int trial = 0; trial < 1000; ++trial) {
    const int p = 1 + trial % 5;
    const int k = 2 + (trial / 5) % 4;  // rows in the certificate
    const int extra = (trial / 20) % 4;
    const int m = k + extra;
    const double size = std::pow(10.0, -8.0 + 15.0 * uniform(rng));
    Mat G(m, p);
    for (int i = 0; i < G.size(); ++i) G.data()[i] = normal(rng);
    Vec y = Vec::Zero(m);
    for (int i = 0; i < k; ++i) y[i] = 0.1 + uniform(rng);
    G.row(k - 1) = -(y.head(k - 1).transpose() * G.topRows(k - 1)) / y[k - 1];
    Vec b(m);
    for (int i = 0; i < m; ++i) b[i] = size * normal(rng) * G.row(i).norm();
    // y^T b = margin * (sum_i y_i |b_i| + size) with margin in [1e-3, 1].
    const double margin = std::pow(10.0, -3.0 * uniform(rng));
    double yb = 0.0, yab = 0.0;
    for (int i = 0; i < k - 1; ++i) {
      yb += y[i] * b[i];
      yab += y[i] * std::abs(b[i]);
    }
    b[k - 1] = (margin * (yab + size) - yb) / y[k - 1];
    // Rows in random order.
    std::vector<int> order(m);
    for (int i = 0; i < m; ++i) order[i] = i;
    std::shuffle(order.begin(), order.end(), rng);
    Mat Gp(m, p);
    Vec bp(m);
    for (int i = 0; i < m; ++i) {
      Gp.row(i) = G.row(order[i]);
      bp[i] = b[order[i]];
    }
    Vec u;
    Flags active;
    const std::string fail =
        StatusIs(cmc::SolveLeastDistance(Gp, bp, &u, &active).status, cmc::QpStatus::kInfeasible);
    INFO("trial " << trial << " p " << p << " m " << m << " size " << size << " margin "
                  << margin << ": " << fail);
    CHECK(fail.empty());
  }
}

TEST_CASE("convex QP: a linear cost on the box, from tiny Hessians to huge gradients", "[qp]") {
  // min 0.5 lambda |x|^2 + g^T x on |x_i| <= 1: separable, x_i = clamp(-g_i / lambda, -1, 1).
  // g = -+c (1, 0.5) gives the corner or, for c / lambda < 2, the face point (1, c / (2 lambda));
  // g = -(c, 0.5 lambda) always the face point (1, 0.5).
  Mat A(4, 2);
  A << 1, 0, 0, 1, -1, 0, 0, -1;
  const Vec b = -Vec::Ones(4);
  for (double c = 1.0; c <= 1e8; c *= 10.0) {
    for (double lam = 1e-8; lam <= 1.0; lam *= 10.0) {
      for (int variant = 0; variant < 3; ++variant) {
        Vec g(2);
        if (variant == 0) g << -c, -0.5 * c;
        if (variant == 1) g << c, 0.5 * c;
        if (variant == 2) g << -c, -0.5 * lam;
        const Mat H = lam * Mat::Identity(2, 2);
        Vec expected(2);
        for (int i = 0; i < 2; ++i) expected[i] = std::min(1.0, std::max(-1.0, -g[i] / lam));
        Vec x;
        Flags active;
        cmc::BoundedVector<cmc::Dynamic> lambda;
        std::string fail = StatusIs(cmc::SolveConvexQp(H, g, A, b, &x, &active, &lambda).status,
                                    cmc::QpStatus::kSolved);
        if (fail.empty()) fail = QpKkt(H, g, A, b, x, lambda, 1e-9);
        if (fail.empty() && !((x - expected).norm() <= 1e-9 * (1.0 + expected.norm())))
          fail = "not the analytic optimum";
        INFO("c " << c << " lambda " << lam << " variant " << variant << ": " << fail);
        CHECK(fail.empty());
      }
    }
  }
}

TEST_CASE("convex QP: certified on random problems with large gradients, and scale-covariant",
          "[qp]") {
  // H = lambda (L L^T + I) with lambda down to 1e-6, gradients up to 1e6, rows through a feasible
  // point (tight on half of them): kSolved, with the KKT conditions of the problem as asked, and
  // (c, b) -> s (c, b) gives s x.
  std::mt19937 rng(29);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int trial = 0; trial < 1000; ++trial) {
    const int n = 1 + trial % 5;
    const int m = 1 + (trial / 5) % 8;
    Mat L(n, n);
    for (int i = 0; i < L.size(); ++i) L.data()[i] = normal(rng);
    const double lam = std::pow(10.0, -6.0 * uniform(rng));
    const Mat H = lam * (L * L.transpose() + Mat::Identity(n, n));
    Vec c(n), x0(n);
    for (int i = 0; i < n; ++i) {
      c[i] = normal(rng);
      x0[i] = normal(rng);
    }
    c *= std::pow(10.0, 6.0 * uniform(rng));
    Mat A(m, n);
    for (int i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
    Vec b = A * x0;
    for (int i = 0; i < m; ++i) b[i] -= uniform(rng) < 0.5 ? 0.0 : uniform(rng);
    Vec x;
    Flags active;
    cmc::BoundedVector<cmc::Dynamic> lambda;
    const cmc::QpStatus status = cmc::SolveConvexQp(H, c, A, b, &x, &active, &lambda).status;
    std::string fail = StatusIs(status, cmc::QpStatus::kSolved);
    if (fail.empty()) fail = QpKkt(H, c, A, b, x, lambda, 1e-9);
    for (double s = 1e-8; fail.empty() && s <= 1e8; s *= 1e4) {
      Vec xs;
      Flags as;
      if (cmc::SolveConvexQp(H, Vec(s * c), A, Vec(s * b), &xs, &as).status != status ||
          !(RelDiff(xs, s * x) <= 1e-8))
        fail = "(c, b) scaled by " + std::to_string(s) + ": not s x";
    }
    INFO("trial " << trial << " n " << n << " m " << m << " lambda " << lam << " |c| "
                  << c.norm() << ": " << fail);
    CHECK(fail.empty());
  }
}

namespace {

// A cone from one of the degenerate families: duplicated (and positively rescaled) rows, zero
// rows, more rows than dimensions, nearly parallel pairs (angle 1e-8), norms 1e-12 and 1e12.
Mat DegenerateCone(int family, int n, std::mt19937& rng) {
  std::normal_distribution<double> normal;
  std::uniform_int_distribution<int> extra(1, 2 * n + 1);
  const int base = 1 + static_cast<int>(rng() % static_cast<unsigned>(n + 1));
  const int m = base + extra(rng);
  Mat K(m, n);
  for (int i = 0; i < K.size(); ++i) K.data()[i] = normal(rng);
  for (int i = base; i < m; ++i) {
    const int j = static_cast<int>(rng() % static_cast<unsigned>(base));
    switch (family) {
      case 0:  // duplicate, possibly rescaled
        K.row(i) = K.row(j) * (rng() % 2 == 0 ? 1.0 : std::pow(10.0, normal(rng)));
        break;
      case 1:  // zero row
        K.row(i).setZero();
        break;
      case 2:  // more rows than dimensions: keep the random row
        break;
      case 3: {  // nearly parallel: angle ~ 1e-8
        Vec t(n);
        for (int q = 0; q < n; ++q) t[q] = normal(rng);
        K.row(i) = K.row(j) + 1e-8 * K.row(j).norm() * t.normalized().transpose();
        break;
      }
      default:  // all families at once
        K.row(i) = rng() % 3 == 0 ? Vec(K.row(j).transpose()) : Vec(K.row(i).transpose());
        if (rng() % 4 == 0) K.row(i).setZero();
        break;
    }
  }
  // Norms 1e-12 and 1e12 mixed (families 4 and 5), then a random row order.
  if (family >= 4)
    for (int i = 0; i < m; ++i) K.row(i) *= std::pow(10.0, rng() % 2 == 0 ? -12.0 : 12.0);
  for (int i = m - 1; i > 0; --i) K.row(i).swap(K.row(static_cast<int>(rng() % (i + 1))));
  return K;
}

}  // namespace

TEST_CASE("cone projection: 10000 degenerate cones are KKT-certified", "[qp]") {
  std::mt19937 rng(31);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int trial = 0; trial < 10000; ++trial) {
    const int family = trial % 6;
    const int n = 1 + (trial / 6) % 6;
    const Mat K = DegenerateCone(family, n, rng);
    const int m = static_cast<int>(K.rows());
    Vec d(n);
    for (int i = 0; i < n; ++i) d[i] = normal(rng);
    if (trial % 5 == 0) {  // in the polar cone: the projection is 0
      Vec y(m);
      for (int i = 0; i < m; ++i) y[i] = uniform(rng) < 0.5 ? 0.0 : uniform(rng);
      for (int i = 0; i < m; ++i) y[i] /= std::max(K.row(i).norm(), 1e-300);
      if (y.sum() > 0.0) d = -K.transpose() * y;
    }
    d *= std::pow(10.0, -8.0 + 16.0 * uniform(rng));
    Vec theta, mu;
    Flags active;
    std::string fail = StatusIs(cmc::ProjectOntoCone(K, d, &theta, &active, &mu).status,
                                cmc::QpStatus::kSolved);
    if (fail.empty()) fail = QpKkt(Mat::Identity(n, n), Vec(-d), K, Vec::Zero(m), theta, mu, 1e-9);
    INFO("trial " << trial << " family " << family << " n " << n << " m " << m << ": " << fail);
    CHECK(fail.empty());
  }
}

TEST_CASE("warm starts: every subset of rows gives the cold-start answer and status", "[qp]") {
  // Cones, LDPs and QPs (a duplicated row in half of them), each from every subset of its rows.
  std::mt19937 rng(37);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  for (int problem = 0; problem < 24; ++problem) {
    const int kind = problem % 3;  // cone, LDP, convex QP
    const int n = 2 + problem % 3;
    const int m = 5 + problem % 4;
    Mat A(m, n);
    for (int i = 0; i < A.size(); ++i) A.data()[i] = normal(rng);
    if (problem % 2 == 1) A.row(m - 1) = A.row(0);
    Vec d(n), x0(n);
    for (int i = 0; i < n; ++i) {
      d[i] = normal(rng);
      x0[i] = normal(rng);
    }
    Vec b = A * x0;
    for (int i = 0; i < m; ++i) b[i] -= uniform(rng);  // x0 strictly feasible
    Mat L(n, n);
    for (int i = 0; i < L.size(); ++i) L.data()[i] = normal(rng);
    const Mat H = L * L.transpose() + 0.5 * Mat::Identity(n, n);
    const auto solve = [&](Flags* start, Vec* x) {
      if (kind == 0) return cmc::ProjectOntoCone(A, d, x, start).status;
      if (kind == 1) return cmc::SolveLeastDistance(A, b, x, start).status;
      return cmc::SolveConvexQp(H, d, A, b, x, start).status;
    };
    Flags cold;
    Vec x_cold;
    const cmc::QpStatus status = solve(&cold, &x_cold);
    INFO("problem " << problem << " (kind " << kind << "), cold start");
    CHECK(status == cmc::QpStatus::kSolved);
    for (int subset = 0; subset < (1 << m); ++subset) {
      Flags warm(m);
      for (int i = 0; i < m; ++i) warm[i] = ((subset >> i) & 1) != 0;
      Vec x;
      std::string fail = StatusIs(solve(&warm, &x), status);
      if (fail.empty() && !((x - x_cold).norm() <= 1e-10 * (1.0 + x_cold.norm())))
        fail = "a different answer";
      INFO("problem " << problem << " (kind " << kind << ") subset " << subset << ": " << fail);
      CHECK(fail.empty());
    }
  }
}
