// Tests of cmc/sparse/step_qp.hpp, the block-sparse step QP of the sparse LM: against the dense
// cmc::SolveConvexQp on small block problems, the KKT conditions checked here (independently of
// the solver's certificate) on larger ones, degenerate data (duplicated, zero and nearly
// dependent rows, degenerate vertices, wrong warm starts), the statuses of unusable data, and the
// warm start. The timing case is hidden ([.timing]); run it with
//   ./t "[.timing]"
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <Eigen/SparseCholesky>

#include <cmc/qp.hpp>
#include <cmc/sparse/step_qp.hpp>

namespace {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using SpMat = Eigen::SparseMatrix<double>;
using Flags = cmc::FlagList<cmc::Dynamic>;
using cmc::QpStatus;
using cmc::sparse::QpBlock;

struct BlockProblem {
  SpMat H;
  Vec c;
  std::vector<QpBlock> blocks;
  int n = 0;
};

Mat Random(std::mt19937* rng, int r, int c) {
  std::normal_distribution<double> normal;
  Mat m(r, c);
  for (int i = 0; i < m.size(); ++i) m.data()[i] = normal(*rng);
  return m;
}

// H = J^T J + mu I with J block-bidiagonal (a row block couples blocks k and k + 1): symmetric
// positive definite and block-tridiagonal, as a trajectory's Gauss-Newton matrix.
SpMat BlockTridiagonalSpd(std::mt19937* rng, const std::vector<int>& sizes, double mu) {
  int n = 0;
  std::vector<int> offset;
  for (int s : sizes) {
    offset.push_back(n);
    n += s;
  }
  std::vector<Eigen::Triplet<double>> t;
  int row = 0;
  const int K = static_cast<int>(sizes.size());
  for (int k = 0; k < K; ++k) {
    const int rows = sizes[k] + 2;
    const Mat E = Random(rng, rows, sizes[k]);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < sizes[k]; ++j) t.emplace_back(row + i, offset[k] + j, E(i, j));
    if (k + 1 < K) {
      const Mat F = 0.7 * Random(rng, rows, sizes[k + 1]);
      for (int i = 0; i < rows; ++i)
        for (int j = 0; j < sizes[k + 1]; ++j) t.emplace_back(row + i, offset[k + 1] + j, F(i, j));
    }
    row += rows;
  }
  SpMat J(row, n);
  J.setFromTriplets(t.begin(), t.end());
  SpMat H = SpMat(J.transpose()) * J;
  SpMat I(n, n);
  I.setIdentity();
  H += mu * I;
  H.makeCompressed();
  return H;
}

// Random blocks with rows G theta_k >= b: about half the rows with b = 0 (through theta = 0, so
// that several are active at the solution), the rest with b in [-0.3, 0).
BlockProblem RandomProblem(std::mt19937* rng, const std::vector<int>& sizes,
                           const std::vector<int>& rows, double gradient = 1.0) {
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  BlockProblem p;
  p.H = BlockTridiagonalSpd(rng, sizes, 0.1);
  p.n = static_cast<int>(p.H.rows());
  p.c = gradient * Random(rng, p.n, 1);
  int offset = 0;
  for (std::size_t k = 0; k < sizes.size(); ++k) {
    QpBlock b;
    b.offset = offset;
    b.size = sizes[k];
    b.rows = Random(rng, rows[k], sizes[k]);
    b.lower.resize(rows[k]);
    for (int i = 0; i < rows[k]; ++i) b.lower[i] = uniform(*rng) < 0.5 ? 0.0 : -0.3 * uniform(*rng);
    p.blocks.push_back(b);
    offset += sizes[k];
  }
  return p;
}

double Objective(const BlockProblem& p, const Vec& x) {
  return p.c.dot(x) + 0.5 * x.dot(p.H * x);
}

// The whole problem as dense data, for cmc::SolveConvexQp.
void Dense(const BlockProblem& p, Mat* H, Mat* A, Vec* b) {
  *H = Mat(p.H);
  int m = 0;
  for (const QpBlock& blk : p.blocks) m += static_cast<int>(blk.rows.rows());
  A->setZero(m, p.n);
  b->resize(m);
  int r = 0;
  for (const QpBlock& blk : p.blocks) {
    const int mk = static_cast<int>(blk.rows.rows());
    if (mk == 0) continue;
    A->block(r, blk.offset, mk, blk.size) = blk.rows;
    b->segment(r, mk) = blk.lower;
    r += mk;
  }
}

// The KKT conditions at (x, lambda), checked here from the data (not by the solver's code),
// each relative to the sizes of its terms; returns what failed, or "".
std::string Kkt(const BlockProblem& p, const Vec& x, const std::vector<Vec>& lambda,
                double tol) {
  if (!x.allFinite() || x.size() != p.n) return "x";
  Vec r = p.H * x + p.c;
  Vec scale = (Mat(p.H).cwiseAbs() * x.cwiseAbs()) + p.c.cwiseAbs();
  double gap = 0.0, gap_scale = 0.0;
  for (std::size_t k = 0; k < p.blocks.size(); ++k) {
    const QpBlock& blk = p.blocks[k];
    const int mk = static_cast<int>(blk.rows.rows());
    if (mk == 0) continue;
    if (lambda[k].size() != mk || !lambda[k].allFinite()) return "lambda size";
    const Vec xk = x.segment(blk.offset, blk.size);
    const Vec slack = blk.rows * xk - blk.lower;
    for (int i = 0; i < mk; ++i) {
      const double s = blk.rows.row(i).norm() * xk.norm() + std::abs(blk.lower[i]);
      if (slack[i] < -tol * s) return "feasibility, block " + std::to_string(k);
      if (lambda[k][i] < 0.0) return "lambda >= 0";
      gap += lambda[k][i] * std::abs(slack[i]);
      gap_scale += lambda[k][i] * s;
    }
    r.segment(blk.offset, blk.size) -= blk.rows.transpose() * lambda[k];
    scale.segment(blk.offset, blk.size) += blk.rows.cwiseAbs().transpose() * lambda[k];
  }
  if (r.cwiseAbs().maxCoeff() > tol * scale.maxCoeff()) return "stationarity";
  if (gap > tol * gap_scale) return "complementarity";
  return "";
}

bool Feasible(const BlockProblem& p, const Vec& x, double tol) {
  for (const QpBlock& blk : p.blocks) {
    if (blk.rows.rows() == 0) continue;
    const Vec xk = x.segment(blk.offset, blk.size);
    const Vec slack = blk.rows * xk - blk.lower;
    for (int i = 0; i < slack.size(); ++i)
      if (slack[i] < -tol * (blk.rows.row(i).norm() * xk.norm() + std::abs(blk.lower[i])))
        return false;
  }
  return true;
}

struct Result {
  cmc::QpInfo info;
  Vec x;
  std::vector<Flags> working;
  std::vector<Vec> lambda;
};

Result Solve(cmc::sparse::BlockQp* qp, const BlockProblem& p,
             const std::vector<Flags>& warm = {}) {
  Result r;
  r.working = warm;
  r.info = qp->Solve(p.H, p.c, p.blocks, &r.x, &r.working, &r.lambda);
  return r;
}

Result Solve(const BlockProblem& p, const std::vector<Flags>& warm = {}) {
  cmc::sparse::BlockQp qp;
  return Solve(&qp, p, warm);
}

int ActiveCount(const std::vector<Flags>& working) {
  int a = 0;
  for (const Flags& f : working)
    for (int i = 0; i < f.size(); ++i) a += f[i] ? 1 : 0;
  return a;
}

// The dense answer, and a check that the sparse one agrees with it in x and in the objective.
void CheckAgainstDense(const BlockProblem& p, const Result& r, double tol) {
  Mat Hd, A;
  Vec b, xd;
  Dense(p, &Hd, &A, &b);
  Flags active;
  cmc::BoundedVector<cmc::Dynamic> ld;
  REQUIRE(cmc::SolveConvexQp(Hd, p.c, A, b, &xd, &active, &ld).status == QpStatus::kSolved);
  CHECK((r.x - xd).norm() <= tol * (1.0 + xd.norm()));
  const double f = Objective(p, r.x), fd = Objective(p, xd);
  CHECK(std::abs(f - fd) <= tol * (1.0 + std::abs(fd)));
}

}  // namespace

TEST_CASE("step QP agrees with the dense convex QP on small block problems", "[sparse][qp]") {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> blocks(2, 5), size(2, 8), rows(0, 10);
  int with_active = 0;
  for (int trial = 0; trial < 300; ++trial) {
    const int K = blocks(rng);
    std::vector<int> sizes(K), m(K);
    for (int k = 0; k < K; ++k) {
      sizes[k] = size(rng);
      m[k] = rows(rng);
    }
    // Large gradients now and then (the dense path's hard case: |L^-1 c| against the polytope).
    const double gradient = trial % 10 == 9 ? 1e3 : 1.0;
    const BlockProblem p = RandomProblem(&rng, sizes, m, gradient);
    const Result r = Solve(p);
    INFO("trial " << trial);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    CheckAgainstDense(p, r, 1e-9);
    if (ActiveCount(r.working) > 0) ++with_active;
  }
  CHECK(with_active > 200);  // the rows were meant to bind
}

TEST_CASE("step QP: KKT on trajectory-like problems (50 blocks of 30, 40 rows each)",
          "[sparse][qp]") {
  std::mt19937 rng(5);
  cmc::sparse::BlockQp qp;  // one workspace across problems of the same pattern
  for (int trial = 0; trial < 3; ++trial) {
    const BlockProblem p =
        RandomProblem(&rng, std::vector<int>(50, 30), std::vector<int>(50, 40), 1.0 + trial);
    const Result r = Solve(&qp, p);
    INFO("trial " << trial << ", iterations " << r.info.iterations);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    CHECK(ActiveCount(r.working) > 100);
    CHECK(qp.stats().symbolic_analyses == 1);  // same layout and pattern: analysis kept
    // Later working-set changes refactor only the block columns they reach.
    CHECK(qp.stats().columns_factored < qp.stats().factorizations * qp.stats().block_columns);
    CHECK(Objective(p, r.x) < 0.0);            // better than theta = 0
    // The working rows are tight, their multipliers >= 0, and the others are 0.
    for (std::size_t k = 0; k < p.blocks.size(); ++k) {
      const Vec slack =
          p.blocks[k].rows * r.x.segment(p.blocks[k].offset, p.blocks[k].size) - p.blocks[k].lower;
      for (int i = 0; i < slack.size(); ++i) {
        if (r.working[k][i])
          CHECK(std::abs(slack[i]) <= 1e-12 * (1.0 + r.x.norm()));
        else
          CHECK(r.lambda[k][i] == 0.0);
      }
    }
  }
}

TEST_CASE("step QP: the warm start gives the same answer in fewer iterations", "[sparse][qp]") {
  std::mt19937 rng(17);
  for (int trial = 0; trial < 5; ++trial) {
    const BlockProblem p =
        RandomProblem(&rng, std::vector<int>(20, 12), std::vector<int>(20, 16));
    cmc::sparse::BlockQp qp;
    const Result cold = Solve(&qp, p);
    REQUIRE(cold.info.status == QpStatus::kSolved);
    const Result warm = Solve(&qp, p, cold.working);
    REQUIRE(warm.info.status == QpStatus::kSolved);
    INFO("cold " << cold.info.iterations << ", warm " << warm.info.iterations);
    CHECK(warm.info.iterations < cold.info.iterations);
    CHECK(warm.info.iterations <= 2);
    CHECK((warm.x - cold.x).norm() <= 1e-10 * (1.0 + cold.x.norm()));
    CHECK(Kkt(p, warm.x, warm.lambda, 1e-9) == "");
    // The LM case: the active rows' bounds move slightly below 0 (b = -g after a retraction),
    // so the warm-start rows are not tight at theta = 0; the warm start still pays.
    BlockProblem q = p;
    std::uniform_real_distribution<double> uniform(0.0, 1.0);
    for (QpBlock& blk : q.blocks)
      for (int i = 0; i < blk.lower.size(); ++i)
        if (blk.lower[i] == 0.0) blk.lower[i] = -1e-6 * uniform(rng);
    const Result moved_cold = Solve(q);
    const Result moved_warm = Solve(&qp, q, cold.working);
    REQUIRE(moved_cold.info.status == QpStatus::kSolved);
    REQUIRE(moved_warm.info.status == QpStatus::kSolved);
    CHECK(moved_warm.info.iterations < moved_cold.info.iterations);
    CHECK((moved_warm.x - moved_cold.x).norm() <= 1e-9 * (1.0 + moved_cold.x.norm()));
    CHECK(Kkt(q, moved_warm.x, moved_warm.lambda, 1e-9) == "");
  }
}

TEST_CASE("step QP: wrong warm starts give the right answer", "[sparse][qp]") {
  std::mt19937 rng(23);
  std::uniform_int_distribution<int> coin(0, 1);
  for (int trial = 0; trial < 40; ++trial) {
    const BlockProblem p = RandomProblem(&rng, {5, 7, 4, 6}, {8, 3, 9, 12});
    std::vector<Flags> warm(p.blocks.size());
    for (std::size_t k = 0; k < warm.size(); ++k) {
      warm[k].resize(p.blocks[k].rows.rows());
      for (int i = 0; i < warm[k].size(); ++i) warm[k][i] = trial % 4 == 0 ? true : coin(rng) == 1;
    }
    if (trial % 4 == 1) warm[2].resize(1);  // mis-sized: ignored
    const Result r = Solve(p, warm);
    INFO("trial " << trial);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    CheckAgainstDense(p, r, 1e-9);
  }
}

TEST_CASE("step QP: duplicated, zero and nearly dependent rows", "[sparse][qp]") {
  std::mt19937 rng(29);
  for (int trial = 0; trial < 60; ++trial) {
    BlockProblem p = RandomProblem(&rng, {6, 5, 7}, {6, 4, 8});
    for (QpBlock& blk : p.blocks) {
      const int m = static_cast<int>(blk.rows.rows());
      Mat G(3 * m + 2, blk.size);
      Vec b(3 * m + 2);
      G.topRows(m) = blk.rows;
      b.head(m) = blk.lower;
      G.middleRows(m, m) = blk.rows;  // duplicates
      b.segment(m, m) = blk.lower;
      // Nearly dependent copies (1e-13 off), the same bound.
      G.middleRows(2 * m, m) = blk.rows + 1e-13 * Random(&rng, m, blk.size);
      b.segment(2 * m, m) = blk.lower;
      G.bottomRows(2).setZero();  // zero rows: 0 >= 0 and 0 >= -1
      b[3 * m] = 0.0;
      b[3 * m + 1] = -1.0;
      blk.rows = G;
      blk.lower = b;
    }
    const Result r = Solve(p);
    INFO("trial " << trial);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    for (std::size_t k = 0; k < p.blocks.size(); ++k) {
      const int m = static_cast<int>(p.blocks[k].rows.rows());
      CHECK_FALSE(r.working[k][m - 1]);  // zero rows never enter
      CHECK_FALSE(r.working[k][m - 2]);
      CHECK(r.lambda[k][m - 1] == 0.0);
    }
    CheckAgainstDense(p, r, 1e-9);
  }
}

TEST_CASE("step QP: degenerate vertex, more rows than block variables, all active",
          "[sparse][qp]") {
  std::mt19937 rng(31);
  std::uniform_real_distribution<double> uniform(0.1, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    BlockProblem p = RandomProblem(&rng, {4, 3, 5}, {5, 0, 6});
    // Block 1: 10 rows through 0 in 3 variables, all about e_3 (a pointed cone), and a gradient
    // that makes 0 optimal with every row carrying a positive multiplier.
    QpBlock& blk = p.blocks[1];
    blk.rows = Random(&rng, 10, 3) * 0.3;
    blk.rows.col(2).setConstant(1.0);
    blk.lower.setZero(10);
    Vec mu(10);
    for (int i = 0; i < 10; ++i) mu[i] = uniform(rng);
    // Zero out the others' pull at 0 too: every block's theta = 0, c = G^T mu blockwise.
    p.c.setZero();
    for (QpBlock& b : p.blocks) {
      if (b.rows.rows() == 0) continue;
      Vec m(b.rows.rows());
      for (int i = 0; i < m.size(); ++i) m[i] = b.lower[i] == 0.0 ? uniform(rng) : 0.0;
      p.c.segment(b.offset, b.size) = b.rows.transpose() * m;
    }
    p.c.segment(blk.offset, blk.size) = blk.rows.transpose() * mu;
    // Half of the trials: move off the vertex a little, so the answer is not 0.
    if (trial % 2 == 1) p.c += 0.05 * Random(&rng, p.n, 1);
    const Result r = Solve(p);
    INFO("trial " << trial << ", iterations " << r.info.iterations);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    int in_block = 0;
    for (int i = 0; i < 10; ++i) in_block += r.working[1][i] ? 1 : 0;
    CHECK(in_block <= 3);  // never more working rows than variables
    if (trial % 2 == 0) CHECK(r.x.norm() <= 1e-12);
    CheckAgainstDense(p, r, 1e-9);
  }
}

TEST_CASE("step QP: cones, three times as many rows as variables, all through 0",
          "[sparse][qp]") {
  // theta = 0 is a vertex of every block where all rows meet: the primal method's worst case
  // (degenerate steps, cycling under the textbook rules). Small ones against the dense QP,
  // larger ones (where Bland's rule alone took ~900 iterations) by their KKT conditions.
  std::mt19937 rng(61);
  std::uniform_int_distribution<int> size(1, 12);
  for (int trial = 0; trial < 60; ++trial) {
    const bool large = trial % 4 == 3;
    const int K = large ? 30 : 3;
    std::vector<int> sizes(K), m(K);
    for (int k = 0; k < K; ++k) {
      sizes[k] = large ? 10 + size(rng) : size(rng);
      m[k] = 3 * sizes[k] + (trial % 2 == 0 ? 0 : 10);
    }
    BlockProblem p = RandomProblem(&rng, sizes, m);
    for (QpBlock& b : p.blocks) {
      b.lower.setZero();
      if (trial % 2 == 1)  // pointed cones: every row leans on the first coordinate
        b.rows.col(0) = b.rows.col(0).cwiseAbs() + 0.5 * Vec::Ones(b.rows.rows());
    }
    cmc::sparse::BlockQp qp;
    const Result r = Solve(&qp, p);
    INFO("trial " << trial << ", iterations " << r.info.iterations);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(p, r.x, r.lambda, 1e-9) == "");
    if (!large) CheckAgainstDense(p, r, 1e-9);
    for (std::size_t k = 0; k < p.blocks.size(); ++k) {
      int in_block = 0;
      for (int i = 0; i < r.working[k].size(); ++i) in_block += r.working[k][i] ? 1 : 0;
      CHECK(in_block <= p.blocks[k].size);
    }
    // Warm from its own answer: at most a refinement.
    const Result warm = Solve(&qp, p, r.working);
    REQUIRE(warm.info.status == QpStatus::kSolved);
    CHECK(warm.info.iterations <= 2);
    CHECK((warm.x - r.x).norm() <= 1e-9 * (1.0 + r.x.norm()));
  }
}

TEST_CASE("step QP: without rows it is the sparse Newton step", "[sparse][qp]") {
  std::mt19937 rng(37);
  const BlockProblem base = RandomProblem(&rng, std::vector<int>(12, 9), std::vector<int>(12, 0));
  Eigen::SimplicialLDLT<SpMat> ldlt(base.H);
  REQUIRE(ldlt.info() == Eigen::Success);
  const Vec newton = ldlt.solve(-base.c);
  // Blocks without rows; no blocks at all; blocks covering only part of theta (the rest free);
  // a lower-triangle-only H.
  for (int variant = 0; variant < 4; ++variant) {
    BlockProblem p = base;
    if (variant == 1) p.blocks.clear();
    if (variant == 2) p.blocks.resize(3);
    if (variant == 3) p.H = SpMat(base.H.triangularView<Eigen::Lower>());
    const Result r = Solve(p);
    INFO("variant " << variant);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(r.info.iterations == 1);
    CHECK((r.x - newton).norm() <= 1e-12 * (1.0 + newton.norm()));
  }
}

TEST_CASE("step QP: blocks in any order, gaps between them, rows excluding 0", "[sparse][qp]") {
  std::mt19937 rng(41);
  for (int trial = 0; trial < 30; ++trial) {
    BlockProblem p = RandomProblem(&rng, {4, 6, 3, 5, 4}, {5, 0, 6, 4, 7});
    // Leave block 1 out (free variables between blocks), reverse the order of the others.
    BlockProblem q = p;
    q.blocks = {p.blocks[4], p.blocks[3], p.blocks[2], p.blocks[0]};
    // theta = 0 infeasible for one block in three trials: b > 0 somewhere (a feasible one).
    if (trial % 3 == 0) {
      QpBlock& b = q.blocks[1];
      const Vec x0 = Random(&rng, b.size, 1);
      b.lower = b.rows * x0 - 0.1 * Vec::Ones(b.rows.rows());  // x0 strictly feasible
    }
    const Result r = Solve(q);
    INFO("trial " << trial);
    REQUIRE(r.info.status == QpStatus::kSolved);
    CHECK(Kkt(q, r.x, r.lambda, 1e-9) == "");
    REQUIRE(r.working.size() == 4);
    CHECK(r.working[0].size() == 7);
    CHECK(r.lambda[3].size() == 5);
    CheckAgainstDense(q, r, 1e-9);
  }
}

TEST_CASE("step QP: statuses of unusable data", "[sparse][qp]") {
  std::mt19937 rng(43);
  const BlockProblem base = RandomProblem(&rng, {4, 5, 3}, {6, 5, 4});
  std::vector<Flags> none;
  SECTION("indefinite H") {
    BlockProblem p = base;
    SpMat I(p.n, p.n);
    I.setIdentity();
    p.H = SpMat(p.H - 50.0 * I);  // eigenvalues below 0
    Result r = Solve(p);
    CHECK(r.info.status == QpStatus::kIndefinite);
    CHECK(r.x.allFinite());
    CHECK(Feasible(p, r.x, 1e-10));
    // With a warm start too (the working rows would hide part of H from the reduced matrix).
    std::vector<Flags> all(p.blocks.size());
    for (std::size_t k = 0; k < all.size(); ++k) all[k].setConstant(p.blocks[k].rows.rows(), true);
    r = Solve(p, all);
    CHECK(r.info.status == QpStatus::kIndefinite);
    // Negative definite in one direction only.
    BlockProblem q = base;
    q.H.coeffRef(3, 3) = -1.0;
    CHECK(Solve(q).info.status == QpStatus::kIndefinite);
  }
  SECTION("NaN and Inf") {
    BlockProblem p = base;
    p.c[2] = std::numeric_limits<double>::quiet_NaN();
    Result r = Solve(p);
    CHECK(r.info.status == QpStatus::kNumericalFailure);
    CHECK(r.x.allFinite());
    CHECK(r.x.size() == p.n);
    p = base;
    p.blocks[1].rows(0, 0) = std::numeric_limits<double>::infinity();
    CHECK(Solve(p).info.status == QpStatus::kNumericalFailure);
    p = base;
    p.H.coeffRef(1, 0) = std::numeric_limits<double>::quiet_NaN();
    CHECK(Solve(p).info.status == QpStatus::kNumericalFailure);
  }
  SECTION("inconsistent layout") {
    BlockProblem p = base;
    p.blocks[1].offset = 2;  // overlaps block 0
    CHECK(Solve(p).info.status == QpStatus::kNumericalFailure);
    p = base;
    p.blocks[2].offset = p.n - 1;  // past the end
    CHECK(Solve(p).info.status == QpStatus::kNumericalFailure);
    p = base;
    p.blocks[0].lower.resize(2);
    CHECK(Solve(p).info.status == QpStatus::kNumericalFailure);
  }
  SECTION("infeasible rows") {
    BlockProblem p = base;
    QpBlock& b = p.blocks[0];
    b.rows.row(1) = -b.rows.row(0);  // a x >= 1 and -a x >= 1
    b.lower[0] = 1.0;
    b.lower[1] = 1.0;
    const Result r = Solve(p);
    CHECK(r.info.status == QpStatus::kInfeasible);
    CHECK(r.x.allFinite());
  }
}

TEST_CASE("step QP: the iteration cap returns a feasible point", "[sparse][qp]") {
  std::mt19937 rng(47);
  const BlockProblem p = RandomProblem(&rng, std::vector<int>(10, 10), std::vector<int>(10, 14));
  const Result full = Solve(p);
  REQUIRE(full.info.status == QpStatus::kSolved);
  REQUIRE(full.info.iterations > 3);
  for (int cap = 1; cap < full.info.iterations; ++cap) {
    cmc::sparse::BlockQpOptions options;
    options.max_iterations = cap;
    cmc::sparse::BlockQp qp(options);
    const Result r = Solve(&qp, p);
    INFO("cap " << cap);
    CHECK(r.info.status == QpStatus::kMaxIterations);
    CHECK(r.x.allFinite());
    CHECK(Feasible(p, r.x, 1e-10));
    CHECK(Objective(p, r.x) <= 1e-14);                         // no worse than theta = 0
    CHECK(Objective(p, r.x) >= Objective(p, full.x) - 1e-12);  // not better than the optimum
    for (const Vec& l : r.lambda) CHECK((l.size() == 0 || l.isZero(0.0)));
  }
}

TEST_CASE("step QP: capped solves resumed from their working sets reach the optimum",
          "[sparse][qp]") {
  // At a degenerate vertex (every row through theta = 0) the first iterations add rows at
  // step length zero and leave the objective at 0. A capped solve must hand on the working
  // set it reached: resumed from it, the next solve goes on, so a few capped solves in a row
  // reach the optimum (the trust-region loop resumes a capped QP that has not moved this way).
  std::mt19937 rng(67);
  for (int trial = 0; trial < 12; ++trial) {
    BlockProblem p = RandomProblem(&rng, std::vector<int>(4, 8), std::vector<int>(4, 30));
    for (QpBlock& b : p.blocks) {
      b.lower.setZero();
      b.rows.col(0) = b.rows.col(0).cwiseAbs() + 0.5 * Vec::Ones(b.rows.rows());
    }
    const Result full = Solve(p);
    REQUIRE(full.info.status == QpStatus::kSolved);
    cmc::sparse::BlockQpOptions options;
    options.max_iterations = 2;
    cmc::sparse::BlockQp qp(options);
    Result r;
    int solves = 0;
    do {
      r = Solve(&qp, p, r.working);
      ++solves;
    } while (r.info.status == QpStatus::kMaxIterations && solves < 10 * full.info.iterations);
    INFO("trial " << trial << ": " << full.info.iterations << " iterations uncapped, " << solves
                  << " capped solves");
    CHECK(r.info.status == QpStatus::kSolved);
    CHECK(std::abs(Objective(p, r.x) - Objective(p, full.x)) <=
          1e-9 * (1.0 + std::abs(Objective(p, full.x))));
  }
}

TEST_CASE("step QP: scaling a row or the whole problem changes nothing", "[sparse][qp]") {
  std::mt19937 rng(53);
  for (int trial = 0; trial < 20; ++trial) {
    const BlockProblem p = RandomProblem(&rng, {5, 6, 4}, {7, 8, 6});
    const Result r = Solve(p);
    REQUIRE(r.info.status == QpStatus::kSolved);
    BlockProblem q = p;
    q.blocks[1].rows.row(2) *= 1e6;
    q.blocks[1].lower[2] *= 1e6;
    q.blocks[2].rows.row(0) *= 1e-6;
    q.blocks[2].lower[0] *= 1e-6;
    const Result rq = Solve(q);
    REQUIRE(rq.info.status == QpStatus::kSolved);
    CHECK((rq.x - r.x).norm() <= 1e-9 * (1.0 + r.x.norm()));
    BlockProblem s = p;  // theta -> 1e-4 theta: H * 1e4 ... c the same, b * 1e-4
    s.H *= 1e8;
    s.c *= 1e4;
    for (QpBlock& b : s.blocks) b.lower *= 1e-4;
    const Result rs = Solve(s);
    REQUIRE(rs.info.status == QpStatus::kSolved);
    CHECK((1e4 * rs.x - r.x).norm() <= 1e-9 * (1.0 + r.x.norm()));
  }
}

TEST_CASE("step QP timing at trajectory size (100 blocks of 60, 80 rows each)",
          "[.timing][sparse][qp]") {
  std::mt19937 rng(59);
  const BlockProblem p =
      RandomProblem(&rng, std::vector<int>(100, 60), std::vector<int>(100, 80));
  cmc::sparse::BlockQp qp;
  const auto now = [] { return std::chrono::steady_clock::now(); };
  auto t0 = now();
  const Result cold = Solve(&qp, p);
  auto t1 = now();
  const cmc::sparse::BlockQpStats cs = qp.stats();
  const Result warm = Solve(&qp, p, cold.working);
  auto t2 = now();
  const cmc::sparse::BlockQpStats ws = qp.stats();
  // The LM's case: the same active rows with bounds just below 0, warm.
  BlockProblem q = p;
  for (QpBlock& blk : q.blocks)
    for (int i = 0; i < blk.lower.size(); ++i)
      if (blk.lower[i] == 0.0) blk.lower[i] = -1e-8;
  const Result lm = Solve(&qp, q, cold.working);
  auto t3 = now();
  const auto ms = [](auto a, auto b) { return std::chrono::duration<double>(b - a).count() * 1e3; };
  std::printf("step QP, 100 blocks of 60 variables and 80 rows (n = 6000, %d active):\n",
              ActiveCount(cold.working));
  std::printf("  cold:           %s, %8.1f ms, %d iterations, %d factorizations (%d of %d "
              "block columns each on average), %d multi-block steps, %d drops\n",
              cmc::ToString(cold.info.status), ms(t0, t1), cold.info.iterations,
              cs.factorizations, cs.columns_factored / std::max(cs.factorizations, 1),
              cs.block_columns, cs.multi_steps, cs.drops);
  std::printf("  warm:           %s, %8.1f ms, %d iterations, %d factorizations\n",
              cmc::ToString(warm.info.status), ms(t1, t2), warm.info.iterations,
              ws.factorizations);
  std::printf("  warm, b moved:  %s, %8.1f ms, %d iterations\n", cmc::ToString(lm.info.status),
              ms(t2, t3), lm.info.iterations);
  CHECK(cold.info.status == QpStatus::kSolved);
  CHECK(Kkt(p, cold.x, cold.lambda, 1e-9) == "");
}
