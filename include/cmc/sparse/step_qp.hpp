// cmc/sparse/step_qp.hpp: the step of the sparse trust-region Levenberg-Marquardt driver, the
// convex QP over the tangent coordinates of all components of a cmc::Problem
//
//   theta = argmin  c^T theta + 0.5 theta^T H theta   s.t.  G_k theta_k >= b_k  for every block k
//
// solved exactly, with the dense path's certificate (cmc::SolveConvexQp, cmc/qp.hpp). theta
// stacks the blocks' coordinates (block k = a component: offset o_k, size n_k); H is sparse,
// symmetric positive definite and block-sparse (block-tridiagonal for a trajectory); G_k is
// dense (cmc::sparse::ComponentFrame::tangent_rows); the constraints never couple blocks.
//
//   cmc::sparse::BlockQp qp;                             // workspace: keep it across LM steps
//   std::vector<cmc::sparse::QpBlock> blocks(2);
//   blocks[0] = {0, 30, G0, b0};                         // G0: m0 x 30, b0 <= 0
//   blocks[1] = {30, 40, G1, b1};
//   Eigen::VectorXd theta;
//   std::vector<cmc::FlagList<cmc::Dynamic>> working;    // warm start in, active rows out
//   std::vector<Eigen::VectorXd> lambda;                 // per block, >= 0
//   cmc::QpInfo info = qp.Solve(H, c, blocks, &theta, &working, &lambda);
//   if (info.status == cmc::QpStatus::kSolved) { /* KKT certified, H theta + c = G^T lambda */ }
//
// Method: the primal active-set method (Nocedal & Wright, "Numerical Optimization", 2nd ed.,
// alg. 16.3) from theta = 0 (feasible when b <= 0), every equality subproblem in null-space
// form, block by block. For block k with working rows A_k (r_k of them, independent), a dense
// Householder QR A_k^T = [Y_k N_k] [R_k; 0] gives the range basis Y_k, the null-space basis N_k
// and the triangle R_k; theta_k = theta_k + dp_k + N_k w_k with dp_k = Y_k R_k^-T (b_W - A_k
// theta_k) (a residual correction: it keeps the working rows tight to round-off, and is how a
// warm-start row that is not yet tight is reached), and w solves
//   (N^T H N) w = -N^T (H (theta + dp) + c).
// N = diag(N_k) is block diagonal, so N^T H N has H's block pattern with dense blocks of sizes
// n_k - r_k, whatever the working set. Its Cholesky factor is computed block by block here
// (a supernodal factorization on the block graph: AMD ordering of the blocks (Eigen's
// AMDOrdering on the K x K block pattern), the block elimination tree and fill computed once
// per layout and pattern, then Eigen LLT / triangular solves / products on the dense blocks).
// Multipliers come from the per-block least squares A_k^T lambda_k = (H theta + c)_k, i.e.
// lambda_k = R_k^-1 Y_k^T (H theta + c)_k.
//
// Why the block factorization rather than Eigen::SimplicialLLT on the scalar matrix: measured on
// this machine (g++ -O2, block-tridiagonal, 100 blocks of 60): SimplicialLLT factorize 18 ms
// plus analyzePattern 7.6 ms (natural) or 107 ms (AMD), and the scalar pattern changes with
// every change of a block's working-set size (n_k - r_k), so the analysis would be redone at
// nearly every iteration; the dense-block factorization takes 4.3 ms and its symbolic part
// depends only on the block layout and H's block pattern, so it is kept across iterations and
// across calls. It also refactors only the block columns a working-set change reaches (the
// changed block, its row subtree and its ancestors in the block elimination tree). A
// quasi-definite KKT factorization would keep one pattern too, but its size grows with the
// working rows and it factors the equality rows that the null-space form removes exactly.
//
// Measured at trajectory size (tests/sparse_step_qp_test.cpp "[.timing]": 100 blocks of 60
// variables and 80 rows, n = 6000, 2806 rows active at the answer; 2 cores shared with a
// build): from a cold start 114 iterations in 1.1-1.8 s, each refactoring ~89 of the 100 block
// columns; warm-started from the answer, 1 iteration in 27-70 ms (2 factorizations, one of
// them check_hessian's), also when the active rows' bounds moved just below 0.
//
// Changes to the textbook loop, each keeping its guarantees (finite, feasible iterates):
//  - Several blocks may take a blocking row in one iteration. Each block's step is cut at its
//    own first blocking row (theta_k + alpha_k d_k, all feasible), and this replaces the single
//    global step alpha = min alpha_k when it decreases the objective at least as much; with the
//    global step, every block whose row blocks at that same alpha takes it (it is tight there).
//    At a subspace minimizer every block with a negative multiplier drops its most negative row
//    (a dropped row that the new step would violate blocks at once and re-enters). Without this
//    a cold start at trajectory size makes about one factorization per active row (measured:
//    3081 iterations and 27 s, against 114 iterations with it).
//  - The warm-start rows need not be tight at theta = 0 (an LM step's active rows have
//    b_i = -g_i slightly below 0). They are kept as targets: dp_k moves toward them, their
//    slack shrinks linearly to 0 along the step, so they stay satisfied; they are tight once
//    their block takes a full step. Until then no multiplier is read (rows are only added), so
//    this phase ends after at most sum n_k additions. A blocking row dependent on the targets
//    (they are inconsistent with it) removes the targets that are not yet tight.
//  - Degenerate vertices (more rows through a point than its block has variables, as with
//    many rows b_i = 0 at theta = 0). From a subspace minimizer no lower than the one before it
//    (drops that bought nothing, where cycling happens), rows enter and leave one at a time by
//    Bland's rule (lowest block, lowest row), until a minimizer is lower. After five such
//    minimizers in a row (at most three times per solve), the bounds of the rows outside the
//    working sets that are tight there are lowered by 1e-6 (0.5 + u_i) |a_i| L (u_i in [0, 1)
//    fixed per row, L = max(|theta|, |c| / |H|_F)): the vertex splits into nearby vertices
//    that are not degenerate; once that problem is solved, the bounds are restored and the
//    method restarts from its start point with the working sets found, as a warm start. (Bland
//    alone ends cycles, but one row at a time over all blocks took ~900 iterations at 40 cones
//    of 3 n_k + 20 rows through 0; the iteration cap remains the last resort.)
//
// Awkward rows: zero rows never block and never enter; a blocking row dependent on its block's
// tight working rows (|N_k^T a_i| <= 1e-10 |a_i|) cannot block in exact arithmetic and is
// passed over while the full step keeps it within a tenth of the certificate's tolerance (the
// certificate then judges it); a block never has more than n_k working rows. Blocks with
// b_i > 0 somewhere (theta = 0 infeasible for them, e.g. a constraint violated within the
// retraction's tolerance) start from their least-distance point (cmc::SolveLeastDistance),
// which also decides kInfeasible.
//
// Statuses (cmc::QpStatus, as in cmc/qp_status.hpp):
//  - kSolved: the KKT conditions of the problem as given hold at (theta, lambda), each relative
//    to the sizes of its own terms, as internal/kkt.hpp tests them (the max norm for
//    stationarity, so that its tolerance does not loosen with the number of variables):
//      feasibility      a_i theta_k - b_i >= -tol (|a_i| |theta| + |b_i|)      every row
//      dual             lambda >= 0
//      stationarity     |H theta + c - G^T lambda|_inf
//                           <= tol |(|H| |theta| + |c| + |G|^T lambda)|_inf    (entrywise |.|)
//      complementarity  sum lambda_i |a_i theta_k - b_i| <= tol sum lambda_i (|a_i| |theta| + |b_i|)
//    with tol = BlockQpOptions::tolerance (1e-10, as internal::kKktTolerance). When the first
//    check fails, up to two more steps on the same working sets refine the answer, and theta = 0
//    is tried (an answer that is 0 comes out as round-off noise no relative test accepts);
//  - kMaxIterations: the cap was reached; theta is the best (lowest objective) iterate;
//  - kIndefinite: H (with check_hessian) or a reduced matrix N^T H N has no Cholesky factor;
//  - kInfeasible: some block's rows have no common point (possible only where some b_i > 0);
//  - kNumericalFailure: non-finite data, an inconsistent block layout (overlapping blocks, a
//    block outside theta, sizes that disagree), a non-finite step, or an answer that failed the
//    certificate (theta is then the last iterate, feasible).
// On every status theta is finite, and feasible unless kInfeasible (theta = 0 when the data are
// unusable, else the start point or an iterate); lambda is zero unless kSolved; `working` is
// the working set at theta, or as given when no iteration ran. Nothing throws (beyond
// std::bad_alloc).
//
// H: only its lower triangle (row >= col) is read, as Eigen's sparse Cholesky does; a full
// symmetric matrix works as is. Variables that no block covers, and blocks without rows, are
// free; they are cut into pieces of at most 64 variables, each a dense block of the
// factorization (so a long run of free variables keeps H's sparsity at that granularity).
//
// Thread use: one BlockQp per thread; Solve reads its arguments and writes only the workspace
// and the outputs.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/OrderingMethods>
#include <Eigen/QR>
#include <Eigen/SparseCore>

#include "cmc/least_distance.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc::sparse {

/// One block of the step QP: the coordinates [offset, offset + size) of theta and its rows
/// G_k theta_k >= b_k (G_k: rows.rows() x size, dense; b_k = lower).
struct QpBlock {
  int offset = 0;
  int size = 0;
  Eigen::MatrixXd rows;
  Eigen::VectorXd lower;
};

struct BlockQpOptions {
  // Active-set iterations (equality subproblems) before kMaxIterations; <= 0 means
  // 3 (rows + variables) + 10, the cap of the dense primal method (internal/kkt.hpp).
  int max_iterations = 0;
  // Relative tolerance of the certificate (internal::kKktTolerance by default).
  double tolerance = 1e-10;
  // Factor H itself once before the working set is applied, so that an indefinite H is
  // reported (kIndefinite) even when the reduced matrices on the working set are positive
  // definite. One more factorization when the warm start is not empty; an LM driver, whose H
  // is J^T J + mu D, can turn it off.
  bool check_hessian = true;
};

/// What the last Solve did (symbolic_analyses counts over the workspace's life).
struct BlockQpStats {
  int iterations = 0;          // equality subproblems solved (QpInfo::iterations)
  int factorizations = 0;      // factorizations of N^T H N (full or partial)
  int columns_factored = 0;    // block columns recomputed, over all factorizations
  int block_columns = 0;       // block columns of one full factorization
  int multi_steps = 0;         // steps that added a row in several blocks at once
  int drops = 0;               // rows that left the working set
  int symbolic_analyses = 0;   // block orderings and fill patterns computed
};

namespace internal {

// Cholesky factor of a symmetric positive definite matrix with dense blocks on a sparse block
// pattern (supernodal at block level). Blocks are numbered naturally by the caller; the factor
// works in elimination positions (AMD order of the block graph). Z (the matrix) and L share the
// block pattern of L, fill included; a slot of L that Z does not have holds no Z block.
class BlockCholesky {
 public:
  struct Slot {
    int column = 0;           // elimination position of the slot's column
    int index = 0;            // entry of that column's pattern (-1: the diagonal)
    bool transposed = false;  // the slot holds the transpose of Z(k, l) as the caller names it
  };

  // coupled[l]: the natural blocks k > l that the matrix couples to l (unique, any order).
  void Analyze(const std::vector<std::vector<int>>& coupled) {
    const int K = static_cast<int>(coupled.size());
    order_.resize(K);
    position_.resize(K);
    for (int k = 0; k < K; ++k) order_[k] = k;
    if (K > 2) {
      std::vector<Eigen::Triplet<double>> t;
      for (int l = 0; l < K; ++l) {
        t.emplace_back(l, l, 1.0);
        for (int k : coupled[l]) {
          t.emplace_back(k, l, 1.0);
          t.emplace_back(l, k, 1.0);
        }
      }
      Eigen::SparseMatrix<double> pattern(K, K);
      pattern.setFromTriplets(t.begin(), t.end());
      Eigen::AMDOrdering<int> amd;
      Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int> p;
      amd(pattern, p);
      // indices()[position] = natural block eliminated there
      if (p.indices().size() == K)
        for (int q = 0; q < K; ++q) order_[q] = p.indices()[q];
    }
    for (int q = 0; q < K; ++q) position_[order_[q]] = q;
    // Z's pattern below the diagonal, in positions; then L's column patterns (the column's own
    // rows and its children's, less itself: the parent in the elimination tree is the first).
    std::vector<std::vector<int>> low(K);
    for (int l = 0; l < K; ++l)
      for (int k : coupled[l]) {
        int a = position_[k], b = position_[l];
        if (a < b) std::swap(a, b);
        low[b].push_back(a);
      }
    std::vector<std::vector<int>> children(K);
    column_.assign(K, {});
    structural_.assign(K, {});
    for (int b = 0; b < K; ++b) {
      std::vector<int> rows = low[b];
      for (int child : children[b])
        for (int a : column_[child])
          if (a != b) rows.push_back(a);
      std::sort(rows.begin(), rows.end());
      rows.erase(std::unique(rows.begin(), rows.end()), rows.end());
      column_[b] = rows;
      structural_[b].assign(rows.size(), 0);
      for (int a : low[b]) structural_[b][Find(b, a)] = 1;
      if (!rows.empty()) children[rows.front()].push_back(b);
    }
    row_.assign(K, {});
    for (int i = 0; i < K; ++i)
      for (int q = 0; q < static_cast<int>(column_[i].size()); ++q)
        row_[column_[i][q]].push_back({i, q});
    size_.assign(K, 0);
    z_diagonal_.assign(K, Eigen::MatrixXd());
    z_off_.assign(K, {});
    l_off_.assign(K, {});
    // Constructed in place: a default LLT's info is unset, and copying it reads it (UBSan).
    llt_.clear();
    llt_.resize(K);
    for (int b = 0; b < K; ++b) {
      z_off_[b].assign(column_[b].size(), Eigen::MatrixXd());
      l_off_[b].assign(column_[b].size(), Eigen::MatrixXd());
    }
  }

  int blocks() const { return static_cast<int>(order_.size()); }
  int position(int natural) const { return position_[natural]; }

  // Where Z(k, l) (natural blocks, coupled, k != l) lives.
  Slot OffDiagonal(int k, int l) const {
    const int a = position_[k], b = position_[l];
    if (a > b) return Slot{b, Find(b, a), false};
    return Slot{a, Find(a, b), true};
  }

  // Sizes by natural block, before Factor.
  void SetSize(int natural, int s) { size_[position_[natural]] = s; }
  Eigen::MatrixXd& Diagonal(int column) { return z_diagonal_[column]; }
  Eigen::MatrixXd& Off(const Slot& s) { return z_off_[s.column][s.index]; }

  // Refactors the columns that the columns flagged in `changed` (by position; their size or
  // values changed) make stale: those, the columns of their rows (whose blocks they size) and
  // every column after them in the elimination tree. False when a pivot block is not
  // (numerically) positive definite. *columns += the number of columns recomputed.
  bool Factor(const std::vector<char>& changed, int* columns) {
    const int K = blocks();
    dirty_.assign(K, 0);
    for (int b = 0; b < K; ++b) {
      if (!changed[b]) continue;
      dirty_[b] = 1;
      for (const auto& e : row_[b]) dirty_[e.first] = 1;
    }
    for (int b = 0; b < K; ++b) {
      if (!dirty_[b])
        for (const auto& e : row_[b])
          if (dirty_[e.first]) {
            dirty_[b] = 1;
            break;
          }
      if (!dirty_[b]) continue;
      ++*columns;
      if (!FactorColumn(b)) return false;
    }
    return true;
  }

  // y <- Z^-1 y, y by position.
  void Solve(std::vector<Eigen::VectorXd>* y) const {
    const int K = blocks();
    for (int b = 0; b < K; ++b) {
      if (size_[b] == 0) continue;
      llt_[b].matrixL().solveInPlace((*y)[b]);
      for (std::size_t p = 0; p < column_[b].size(); ++p) {
        const int a = column_[b][p];
        if (size_[a] > 0) (*y)[a].noalias() -= l_off_[b][p] * (*y)[b];
      }
    }
    for (int b = K - 1; b >= 0; --b) {
      if (size_[b] == 0) continue;
      for (std::size_t p = 0; p < column_[b].size(); ++p) {
        const int a = column_[b][p];
        if (size_[a] > 0) (*y)[b].noalias() -= l_off_[b][p].transpose() * (*y)[a];
      }
      llt_[b].matrixU().solveInPlace((*y)[b]);
    }
  }

 private:
  int Find(int b, int a) const {
    const auto it = std::lower_bound(column_[b].begin(), column_[b].end(), a);
    return static_cast<int>(it - column_[b].begin());
  }

  // Left-looking: D = Z_bb - sum_i L_bi L_bi^T, L_bb = chol(D), L_ab = (Z_ab - sum_i L_ai
  // L_bi^T) L_bb^-T over the columns i with L_bi != 0.
  bool FactorColumn(int b) {
    const int sb = size_[b];
    const std::size_t na = column_[b].size();
    for (std::size_t p = 0; p < na; ++p) {
      const int a = column_[b][p];
      if (structural_[b][p])
        l_off_[b][p] = z_off_[b][p];
      else
        l_off_[b][p].setZero(size_[a], sb);
    }
    work_ = z_diagonal_[b];
    for (const auto& e : row_[b]) {
      const int i = e.first;
      const int q = e.second;
      if (size_[i] == 0 || sb == 0) continue;
      const Eigen::MatrixXd& Lbi = l_off_[i][q];
      work_.selfadjointView<Eigen::Lower>().rankUpdate(Lbi, -1.0);
      std::size_t pb = 0;
      for (std::size_t q2 = static_cast<std::size_t>(q) + 1; q2 < column_[i].size(); ++q2) {
        const int a = column_[i][q2];
        while (column_[b][pb] != a) ++pb;  // column i's rows below b are in column b
        if (size_[a] > 0) l_off_[b][pb].noalias() -= l_off_[i][q2] * Lbi.transpose();
      }
    }
    if (sb == 0) return true;
    llt_[b].compute(work_);
    if (llt_[b].info() != Eigen::Success || !llt_[b].matrixLLT().diagonal().allFinite())
      return false;
    for (std::size_t p = 0; p < na; ++p)
      if (size_[column_[b][p]] > 0) llt_[b].matrixU().solveInPlace<Eigen::OnTheRight>(l_off_[b][p]);
    return true;
  }

  std::vector<int> order_, position_, size_;
  std::vector<std::vector<int>> column_;                  // L's rows in each column, sorted
  std::vector<std::vector<char>> structural_;             // Z has that block (else fill)
  std::vector<std::vector<std::pair<int, int>>> row_;     // (column i, index in it) with L_bi
  std::vector<Eigen::MatrixXd> z_diagonal_;
  std::vector<std::vector<Eigen::MatrixXd>> z_off_, l_off_;
  std::vector<Eigen::LLT<Eigen::MatrixXd>> llt_;
  std::vector<char> dirty_;
  Eigen::MatrixXd work_;
};

}  // namespace internal

/// The step QP's solver and its reusable workspace (see the file comment).
class BlockQp {
 public:
  BlockQp() = default;
  explicit BlockQp(const BlockQpOptions& options) : options_(options) {}

  BlockQpOptions& options() { return options_; }
  const BlockQpStats& stats() const { return stats_; }

  /// theta = argmin c^T theta + 0.5 theta^T H theta s.t. blocks[k].rows theta_k >=
  /// blocks[k].lower. `working` (one flag list per block, sized like its rows) is the warm start
  /// on entry (missing or mis-sized entries mean none) and the working rows on exit; `lambda`
  /// (optional) receives the multipliers per block (>= 0; H theta + c = G^T lambda).
  QpInfo Solve(const Eigen::SparseMatrix<double>& H, const Eigen::VectorXd& c,
               const std::vector<QpBlock>& blocks, Eigen::VectorXd* x,
               std::vector<FlagList<Dynamic>>* working,
               std::vector<Eigen::VectorXd>* lambda = nullptr) {
    const int n = static_cast<int>(H.rows());
    const int nb = static_cast<int>(blocks.size());
    QpInfo info;
    stats_ = BlockQpStats{0, 0, 0, 0, 0, 0, stats_.symbolic_analyses};
    blocks_ = &blocks;
    c_ = &c;
    working->resize(blocks.size());
    x_.setZero(std::max(n, 0));
    bool usable = H.cols() == n && c.size() == n && Layout(blocks) && Finite(H, c, blocks);
    if (!usable) {
      info.status = QpStatus::kNumericalFailure;
      WriteOutputs(x, working, lambda, false, /*keep_working=*/true);
      return info;
    }
    for (int k = 0; k < nb; ++k)  // rows over no coordinate: 0 >= b_i
      if (blocks[k].size == 0 && blocks[k].lower.size() > 0 && blocks[k].lower.maxCoeff() > 0.0) {
        info.status = QpStatus::kInfeasible;
        WriteOutputs(x, working, lambda, false, true);
        return info;
      }
    if (n == 0) {
      WriteOutputs(x, working, lambda, true, false);
      return info;
    }
    HessianBlocks(H);
    // A feasible start: 0, or the least-distance point of a block whose rows exclude 0.
    for (Part& p : parts_) {
      if (p.user < 0) continue;
      const QpBlock& blk = blocks[p.user];
      if (!(blk.lower.maxCoeff() > 0.0)) continue;
      Eigen::VectorXd u;
      FlagList<Dynamic> active;
      const QpStatus s = cmc::SolveLeastDistance(blk.rows, blk.lower, &u, &active).status;
      if (s == QpStatus::kInfeasible || !(u.size() == p.size && u.allFinite())) {
        x_.setZero();
        info.status = s == QpStatus::kInfeasible ? s : QpStatus::kNumericalFailure;
        WriteOutputs(x, working, lambda, false, true);
        return info;
      }
      x_.segment(p.offset, p.size) = u;
    }
    for (Part& p : parts_) p.shift.setZero(p.rows());
    for (Part& p : parts_) ComputeSlack(&p);
    x0_ = x_;
    bool feasible = true;
    for (const Part& p : parts_) feasible = feasible && RowsHold(p, 1.0);
    if (!feasible) {  // the least-distance point failed its own test: nothing certain to start from
      x_.setZero();
      info.status = QpStatus::kNumericalFailure;
      WriteOutputs(x, working, lambda, false, true);
      return info;
    }
    bool warm = false;
    for (Part& p : parts_) {
      p.Reset();
      if (p.user >= 0 && (*working)[p.user].size() == p.rows()) warm = true;
    }
    // kIndefinite for H itself, before any working row hides part of it.
    if (options_.check_hessian && warm) {
      if (!Refactor(true)) {
        info.status = QpStatus::kIndefinite;
        x_ = x0_;
        WriteOutputs(x, working, lambda, false, true);
        return info;
      }
    }
    for (Part& p : parts_)
      if (p.user >= 0) WarmStart(&p, (*working)[p.user]);
    info = Iterate(!(options_.check_hessian && warm));
    stats_.iterations = info.iterations;
    WriteOutputs(x, working, lambda, info.status == QpStatus::kSolved, false);
    return info;
  }

 private:
  // A piece of theta: a user block with rows, or up to kFreeChunk free variables.
  struct Part {
    int user = -1;
    int offset = 0;
    int size = 0;
    const QpBlock* block = nullptr;
    Eigen::VectorXd row_norm;      // |a_i|
    Eigen::VectorXd slack;         // a_i theta_k - b_i
    std::vector<int> w;            // working rows, in the order they entered (QR columns)
    std::vector<char> in_w;        // by row
    std::vector<char> ignored;     // by row: dependent on tight rows yet blocking (round-off)
    bool changed = true;           // w changed since the basis was computed
    Eigen::MatrixXd Q;             // [Y N], size x size (empty when w is empty: N = I)
    Eigen::MatrixXd R;             // A_W^T = Y R, r x r upper triangular
    Eigen::VectorXd lambda;        // by row
    Eigen::VectorXd shift;         // by row: the bound used is lower - shift (degeneracy)
    // the step's bookkeeping
    double alpha = 1.0;
    int blocking = -1;
    bool blocking_dependent = false;

    int rows() const { return block == nullptr ? 0 : static_cast<int>(block->rows.rows()); }
    int r() const { return static_cast<int>(w.size()); }
    int reduced() const { return size - r(); }
    bool identity() const { return w.empty(); }
    void Reset() {
      w.clear();
      in_w.assign(rows(), 0);
      ignored.assign(rows(), 0);
      changed = true;
      Q.resize(0, 0);
      R.resize(0, 0);
      lambda.setZero(rows());
      shift.setZero(rows());
    }
  };

  static constexpr int kFreeChunk = 64;
  // |N_k^T a_i| <= kDependent |a_i|: a_i is in the span of the block's working rows.
  static constexpr double kDependent = 1e-10;

  // ---- setup ----------------------------------------------------------------------------

  bool Layout(const std::vector<QpBlock>& blocks) {
    const int n = static_cast<int>(x_.size());
    std::vector<int> order;
    for (int k = 0; k < static_cast<int>(blocks.size()); ++k) {
      const QpBlock& b = blocks[k];
      if (b.size < 0 || b.offset < 0 || b.offset > n - b.size) return false;
      if (b.rows.rows() != b.lower.size()) return false;
      if (b.rows.rows() > 0 && b.rows.cols() != b.size) return false;
      if (b.size > 0) order.push_back(k);
    }
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return blocks[a].offset < blocks[b].offset; });
    std::vector<Part> parts;
    int cursor = 0;
    const auto free_range = [&](int from, int to) {
      for (int o = from; o < to; o += kFreeChunk) {
        Part p;
        p.offset = o;
        p.size = std::min(kFreeChunk, to - o);
        parts.push_back(std::move(p));
      }
    };
    for (int k : order) {
      const QpBlock& b = blocks[k];
      if (b.offset < cursor) return false;  // overlap
      free_range(cursor, b.offset);
      if (b.rows.rows() > 0) {
        Part p;
        p.user = k;
        p.offset = b.offset;
        p.size = b.size;
        p.block = &b;
        parts.push_back(std::move(p));
      } else {
        free_range(b.offset, b.offset + b.size);
      }
      cursor = b.offset + b.size;
    }
    free_range(cursor, n);
    parts_ = std::move(parts);
    part_of_.resize(n);
    for (int k = 0; k < static_cast<int>(parts_.size()); ++k) {
      Part& p = parts_[k];
      for (int j = 0; j < p.size; ++j) part_of_[p.offset + j] = k;
      p.row_norm.resize(p.rows());
      for (int i = 0; i < p.rows(); ++i) p.row_norm[i] = p.block->rows.row(i).norm();
    }
    return true;
  }

  static bool Finite(const Eigen::SparseMatrix<double>& H, const Eigen::VectorXd& c,
                     const std::vector<QpBlock>& blocks) {
    for (int j = 0; j < H.outerSize(); ++j)
      for (Eigen::SparseMatrix<double>::InnerIterator it(H, j); it; ++it)
        if (!std::isfinite(it.value())) return false;
    if (!c.allFinite()) return false;
    for (const QpBlock& b : blocks)
      if (!b.rows.allFinite() || !b.lower.allFinite()) return false;
    return true;
  }

  // H's dense blocks on the parts' pattern; the symbolic analysis when layout or pattern differ
  // from the last call's.
  void HessianBlocks(const Eigen::SparseMatrix<double>& H) {
    const int K = static_cast<int>(parts_.size());
    std::vector<std::vector<int>> coupled(K);
    std::vector<int> mark(K, -1);
    for (int l = 0; l < K; ++l) {
      const Part& p = parts_[l];
      for (int j = p.offset; j < p.offset + p.size; ++j)
        for (Eigen::SparseMatrix<double>::InnerIterator it(H, j); it; ++it) {
          if (it.row() < j) continue;
          const int k = part_of_[it.row()];
          if (k != l && mark[k] != l) {
            mark[k] = l;
            coupled[l].push_back(k);
          }
        }
      std::sort(coupled[l].begin(), coupled[l].end());
    }
    std::vector<int> shape;
    shape.reserve(2 * K);
    for (const Part& p : parts_) {
      shape.push_back(p.offset);
      shape.push_back(p.size);
    }
    if (!analyzed_ || shape != shape_ || coupled != coupled_) {
      chol_.Analyze(coupled);
      shape_ = shape;
      coupled_ = coupled;
      analyzed_ = true;
      ++stats_.symbolic_analyses;
      slots_.assign(K, {});
      for (int l = 0; l < K; ++l)
        for (int k : coupled[l]) slots_[l].push_back(chol_.OffDiagonal(k, l));
    }
    stats_.block_columns = K;
    h_diagonal_.resize(K);
    h_off_.resize(K);
    for (int l = 0; l < K; ++l) {
      const Part& pl = parts_[l];
      h_diagonal_[l].setZero(pl.size, pl.size);
      h_off_[l].resize(coupled[l].size());
      for (std::size_t q = 0; q < coupled[l].size(); ++q)
        h_off_[l][q].setZero(parts_[coupled[l][q]].size, pl.size);
      for (int j = pl.offset; j < pl.offset + pl.size; ++j)
        for (Eigen::SparseMatrix<double>::InnerIterator it(H, j); it; ++it) {
          const int i = static_cast<int>(it.row());
          if (i < j) continue;
          const int k = part_of_[i];
          const int jl = j - pl.offset;
          if (k == l) {
            h_diagonal_[l](i - pl.offset, jl) = it.value();
            h_diagonal_[l](jl, i - pl.offset) = it.value();
          } else {
            const auto q = std::lower_bound(coupled[l].begin(), coupled[l].end(), k) -
                           coupled[l].begin();
            h_off_[l][q](i - parts_[k].offset, jl) = it.value();
          }
        }
    }
    double h2 = 0.0;
    for (int l = 0; l < K; ++l) {
      h2 += h_diagonal_[l].squaredNorm();
      for (const Eigen::MatrixXd& b : h_off_[l]) h2 += 2.0 * b.squaredNorm();
    }
    h_norm_ = std::sqrt(h2);
    position_changed_.assign(K, 0);
    rhs_.resize(K);
  }

  // ---- working sets and bases -------------------------------------------------------------

  // The warm-start rows: nonzero, independent (Gram-Schmidt, twice), at most size of them.
  void WarmStart(Part* p, const FlagList<Dynamic>& flags) {
    if (flags.size() != p->rows()) return;
    const Eigen::MatrixXd& G = p->block->rows;
    Eigen::MatrixXd Y(p->size, 0);
    for (int i = 0; i < p->rows() && p->r() < p->size; ++i) {
      if (!flags[i] || !(p->row_norm[i] > 0.0)) continue;
      Eigen::VectorXd v = G.row(i).transpose();
      for (int pass = 0; pass < 2; ++pass) v -= Y * (Y.transpose() * v);
      const double nv = v.norm();
      if (!(nv > kDependent * p->row_norm[i])) continue;
      Y.conservativeResize(Eigen::NoChange, Y.cols() + 1);
      Y.col(Y.cols() - 1) = v / nv;
      p->w.push_back(i);
      p->in_w[i] = 1;
    }
    if (!p->w.empty()) p->changed = true;
  }

  // Q, R of A_W^T. A row whose pivot is at round-off of its norm leaves (it cannot, by the
  // entry tests; this keeps R invertible whatever happened).
  void Basis(Part* p) {
    p->changed = false;
    if (p->w.empty()) {
      p->Q.resize(0, 0);
      p->R.resize(0, 0);
      return;
    }
    const Eigen::MatrixXd& G = p->block->rows;
    for (;;) {
      const int r = p->r();
      Eigen::MatrixXd At(p->size, r);
      for (int j = 0; j < r; ++j) At.col(j) = G.row(p->w[j]).transpose();
      qr_.compute(At);
      int bad = -1;
      for (int j = 0; j < r && bad < 0; ++j)
        if (!(std::abs(qr_.matrixQR()(j, j)) > 1e-13 * p->row_norm[p->w[j]])) bad = j;
      if (bad < 0) {
        p->Q = qr_.householderQ();
        p->R = qr_.matrixQR().topLeftCorner(r, r).triangularView<Eigen::Upper>();
        return;
      }
      p->in_w[p->w[bad]] = 0;
      p->w.erase(p->w.begin() + bad);
      if (p->w.empty()) {
        p->Q.resize(0, 0);
        p->R.resize(0, 0);
        return;
      }
    }
  }

  // N^T v and N w for a part (N = I without working rows).
  Eigen::VectorXd NullT(const Part& p, const Eigen::Ref<const Eigen::VectorXd>& v) const {
    if (p.identity()) return v;
    return p.Q.rightCols(p.reduced()).transpose() * v;
  }

  // Z blocks of the parts whose basis changed (all of them when `all`), and the partial
  // refactorization they call for. False: a pivot block is not positive definite.
  bool Refactor(bool all) {
    const int K = static_cast<int>(parts_.size());
    std::vector<char> basis_changed(K, 0);
    for (int k = 0; k < K; ++k) {
      Part& p = parts_[k];
      if (all || p.changed) {
        basis_changed[k] = 1;
        if (p.changed) Basis(&p);
      }
      chol_.SetSize(k, p.reduced());
    }
    for (int l = 0; l < K; ++l) {
      if (basis_changed[l]) ReducedBlock(l, l, h_diagonal_[l], &chol_.Diagonal(chol_.position(l)));
      for (std::size_t q = 0; q < coupled_[l].size(); ++q) {
        const int k = coupled_[l][q];
        if (!basis_changed[k] && !basis_changed[l]) continue;
        const auto& slot = slots_[l][q];
        if (slot.transposed) {
          ReducedBlock(k, l, h_off_[l][q], &scratch_);
          chol_.Off(slot) = scratch_.transpose();
        } else {
          ReducedBlock(k, l, h_off_[l][q], &chol_.Off(slot));
        }
      }
    }
    bool any = false;
    for (int k = 0; k < K; ++k) {
      position_changed_[chol_.position(k)] = basis_changed[k];
      any = any || basis_changed[k];
    }
    if (!any) return true;
    ++stats_.factorizations;
    return chol_.Factor(position_changed_, &stats_.columns_factored);
  }

  // out = N_k^T H_kl N_l.
  void ReducedBlock(int k, int l, const Eigen::MatrixXd& Hkl, Eigen::MatrixXd* out) {
    const Part& pk = parts_[k];
    const Part& pl = parts_[l];
    if (pl.identity()) {
      tmp_ = Hkl;
    } else {
      tmp_.noalias() = Hkl * pl.Q.rightCols(pl.reduced());
    }
    if (pk.identity()) {
      *out = tmp_;
    } else {
      out->noalias() = pk.Q.rightCols(pk.reduced()).transpose() * tmp_;
    }
  }

  // ---- the iteration ----------------------------------------------------------------------

  void ComputeSlack(Part* p) const {
    if (p->rows() == 0) return;
    p->slack.noalias() = p->block->rows * x_.segment(p->offset, p->size);
    p->slack -= p->block->lower;
    p->slack += p->shift;
  }

  // Every row holds to `fraction` of the certificate's tolerance at x_.
  bool RowsHold(const Part& p, double fraction) const {
    if (p.rows() == 0) return true;
    const double xn = x_.norm();
    const double tol = fraction * options_.tolerance;
    for (int i = 0; i < p.rows(); ++i)
      if (p.slack[i] < -tol * (p.row_norm[i] * xn + std::abs(p.block->lower[i]))) return false;
    return true;
  }

  bool Tight(const Part& p, int i, double xn) const {
    return std::abs(p.slack[i]) <=
           options_.tolerance * (p.row_norm[i] * xn + std::abs(p.block->lower[i]));
  }

  // out = H v (or |H| v) on the dense blocks: dense products, about twice as fast as the
  // sparse symmetric product on a stored full H, and the same blocks the factorization uses.
  void SymmetricProduct(const Eigen::VectorXd& v, Eigen::VectorXd* out,
                        bool absolute = false) const {
    out->setZero(v.size());
    for (std::size_t l = 0; l < parts_.size(); ++l) {
      const Part& pl = parts_[l];
      const auto vl = v.segment(pl.offset, pl.size);
      auto ol = out->segment(pl.offset, pl.size);
      if (absolute)
        ol.noalias() += h_diagonal_[l].cwiseAbs() * vl;
      else
        ol.noalias() += h_diagonal_[l] * vl;
      for (std::size_t q = 0; q < coupled_[l].size(); ++q) {
        const Part& pk = parts_[coupled_[l][q]];
        const Eigen::MatrixXd& Hkl = h_off_[l][q];
        auto ok = out->segment(pk.offset, pk.size);
        const auto vk = v.segment(pk.offset, pk.size);
        if (absolute) {
          ok.noalias() += Hkl.cwiseAbs() * vl;
          ol.noalias() += Hkl.cwiseAbs().transpose() * vk;
        } else {
          ok.noalias() += Hkl * vl;
          ol.noalias() += Hkl.transpose() * vk;
        }
      }
    }
  }

  // d = dp + N w: the step to the minimizer on the working sets (factorization current).
  bool Step() {
    const int K = static_cast<int>(parts_.size());
    dp_.setZero(x_.size());
    bool any = false;
    for (const Part& p : parts_) {
      if (p.identity()) continue;
      Eigen::VectorXd e(p.r());
      for (int j = 0; j < p.r(); ++j) e[j] = -p.slack[p.w[j]];
      e = p.R.transpose().triangularView<Eigen::Lower>().solve(e);
      dp_.segment(p.offset, p.size).noalias() = p.Q.leftCols(p.r()) * e;
      any = true;
    }
    v_ = g_;
    if (any) {
      SymmetricProduct(dp_, &hv_);
      v_ += hv_;
    }
    for (int k = 0; k < K; ++k) {
      const Part& p = parts_[k];
      rhs_[chol_.position(k)] = -NullT(p, v_.segment(p.offset, p.size));
    }
    chol_.Solve(&rhs_);
    d_ = dp_;
    for (int k = 0; k < K; ++k) {
      const Part& p = parts_[k];
      const Eigen::VectorXd& wk = rhs_[chol_.position(k)];
      if (p.identity())
        d_.segment(p.offset, p.size) += wk;
      else
        d_.segment(p.offset, p.size).noalias() += p.Q.rightCols(p.reduced()) * wk;
    }
    return d_.allFinite();
  }

  // The part's step length along d_k: its first blocking row (ties: the lowest row), passing
  // over rows that only round-off makes block (dependent on tight working rows, within a tenth
  // of the tolerance at the full step). xn = |theta|, xn_full = |theta + d|.
  void RatioTest(Part* p, double xn, double xn_full) {
    p->alpha = 1.0;
    p->blocking = -1;
    p->blocking_dependent = false;
    if (p->rows() == 0) return;
    const auto dk = d_.segment(p->offset, p->size);
    ad_.noalias() = p->block->rows * dk;
    candidates_.clear();
    for (int i = 0; i < p->rows(); ++i) {
      if (p->in_w[i] || p->ignored[i] || !(p->row_norm[i] > 0.0) || !(ad_[i] < 0.0)) continue;
      const double ratio = std::max(p->slack[i], 0.0) / -ad_[i];
      if (ratio < 1.0) candidates_.push_back({ratio, i});
    }
    if (candidates_.empty()) return;
    std::sort(candidates_.begin(), candidates_.end());
    bool pending = false;
    for (int i : p->w) pending = pending || !Tight(*p, i, xn);
    for (const auto& cand : candidates_) {
      const int i = cand.second;
      const bool dependent =
          p->reduced() == 0 ||
          NullT(*p, p->block->rows.row(i).transpose()).norm() <= kDependent * p->row_norm[i];
      if (dependent) {
        const double full = p->slack[i] + ad_[i];
        const double scale = p->row_norm[i] * xn_full + std::abs(p->block->lower[i]);
        if (full >= -0.1 * options_.tolerance * scale) continue;
        if (!pending) {  // cannot block in exact arithmetic: round-off, judged by the certificate
          p->ignored[i] = 1;
          continue;
        }
      }
      p->alpha = cand.first;
      p->blocking = i;
      p->blocking_dependent = dependent;
      return;
    }
  }

  // After a full step of part k: its component in span(A_W^T) set to the minimum-norm solution
  // of A_W theta_k = b_W itself, theta_k = Y R^-T b_W + N (N^T theta_k), which the step gives
  // only up to the round-off of |d_k|. A block pinned at a vertex through 0 (b_W = 0, r_k = n_k)
  // is then exactly 0 instead of noise that no relative test accepts. (The change is at
  // round-off: g is not updated for it.)
  void ExactRangePart(int k) {
    Part& p = parts_[k];
    if (p.identity()) return;
    auto xk = x_.segment(p.offset, p.size);
    Eigen::VectorXd e(p.r());
    for (int j = 0; j < p.r(); ++j) e[j] = p.block->lower[p.w[j]] - p.shift[p.w[j]];
    e = p.R.transpose().triangularView<Eigen::Lower>().solve(e);
    Eigen::VectorXd exact = p.Q.leftCols(p.r()) * e;
    if (p.reduced() > 0) {
      const auto N = p.Q.rightCols(p.reduced());
      exact.noalias() += N * (N.transpose() * xk);
    }
    if (exact.allFinite()) xk = exact;
  }

  // Adds the part's blocking row, or (dependent on untight targets) drops those targets.
  void Enter(Part* p) {
    const int i = p->blocking;
    if (i < 0) return;
    std::fill(p->ignored.begin(), p->ignored.end(), 0);  // a new span: judged afresh
    if (!p->blocking_dependent) {
      p->w.push_back(i);
      p->in_w[i] = 1;
      p->changed = true;
      return;
    }
    const double xn = x_.norm();
    std::vector<int> kept;
    for (int j : p->w) {
      if (Tight(*p, j, xn))
        kept.push_back(j);
      else
        p->in_w[j] = 0;
    }
    if (kept.size() == p->w.size()) {  // all tight after all: round-off, as in RatioTest
      p->ignored[i] = 1;
      return;
    }
    p->w = kept;
    p->changed = true;
  }

  double Objective() const { return 0.5 * x_.dot(g_ + *c_); }  // g = H x + c

  // Multipliers on the working rows at x_ (g_ fresh) and the stationarity scale
  // |(|H| |x| + |c| + |G|^T lambda)|_inf.
  double Multipliers() {
    SymmetricProduct(x_.cwiseAbs(), &scale_vec_, true);
    scale_vec_ += c_->cwiseAbs();
    for (Part& p : parts_) {
      if (p.rows() == 0) continue;
      p.lambda.setZero(p.rows());
      if (p.identity()) continue;
      const Eigen::VectorXd y =
          p.Q.leftCols(p.r()).transpose() * g_.segment(p.offset, p.size);
      const Eigen::VectorXd z = p.R.triangularView<Eigen::Upper>().solve(y);
      for (int j = 0; j < p.r(); ++j) p.lambda[p.w[j]] = z[j];
      scale_vec_.segment(p.offset, p.size).noalias() +=
          p.block->rows.cwiseAbs().transpose() * p.lambda.cwiseAbs();
    }
    return scale_vec_.size() > 0 ? scale_vec_.maxCoeff() : 0.0;
  }

  // The certificate of the file comment at x_ with the parts' lambda (g_ fresh).
  bool Certified() {
    const double tol = options_.tolerance;
    Eigen::VectorXd r = g_;
    SymmetricProduct(x_.cwiseAbs(), &scale_vec_, true);
    scale_vec_ += c_->cwiseAbs();
    double gap = 0.0, gap_scale = 0.0;
    const double xn = x_.norm();
    for (const Part& p : parts_) {
      if (p.rows() == 0) continue;
      const QpBlock& blk = *p.block;
      for (int i = 0; i < p.rows(); ++i) {
        const double scale = p.row_norm[i] * xn + std::abs(blk.lower[i]);
        if (p.slack[i] < -tol * scale) return false;
        const double l = p.lambda[i];
        if (!(l >= 0.0)) return false;
        if (l != 0.0) {
          gap += l * std::abs(p.slack[i]);
          gap_scale += l * scale;
        }
      }
      r.segment(p.offset, p.size).noalias() -= blk.rows.transpose() * p.lambda;
      scale_vec_.segment(p.offset, p.size).noalias() += blk.rows.cwiseAbs().transpose() * p.lambda;
    }
    const double rn = r.size() > 0 ? r.cwiseAbs().maxCoeff() : 0.0;
    const double sn = scale_vec_.size() > 0 ? scale_vec_.maxCoeff() : 0.0;
    return std::isfinite(rn) && std::isfinite(sn) && rn <= tol * sn && gap <= tol * gap_scale;
  }

  // Degeneracy: bounds of the rows outside the working sets that are (nearly) tight at x lowered
  // by delta_i = 1e-6 (0.5 + u_i) |a_i| L, u_i in [0, 1) fixed per row and L = max(|theta|,
  // |c| / |H|_F) a length of the problem, so that the vertex splits into nearby vertices that
  // are not degenerate (the steps between them have a length, the objective decreases at each
  // subspace minimizer). The working rows keep their bounds, so x stays a minimizer on them.
  void Perturb() {
    const double L = std::max(x_.norm(), h_norm_ > 0.0 ? c_->norm() / h_norm_ : 0.0);
    for (std::size_t k = 0; k < parts_.size(); ++k) {
      Part& p = parts_[k];
      for (int i = 0; i < p.rows(); ++i) {
        if (p.in_w[i]) continue;
        const double u = std::fmod(0.6180339887498949 * (i + 1) + 0.4142135623730951 * k, 1.0);
        const double delta = 1e-6 * (0.5 + u) * p.row_norm[i] * L;
        if (p.slack[i] < delta) p.shift[i] += delta;
      }
      ComputeSlack(&p);
    }
  }

  void ClearShift() {
    for (Part& p : parts_) {
      p.shift.setZero(p.rows());
      ComputeSlack(&p);
    }
  }

  // Ties go to the later iterate: after degenerate iterations (a blocking row added at step
  // length zero) the objective is unchanged but the working set has advanced, and a capped
  // solve must hand that working set on, or its warm-started successor repeats it.
  void Remember(double f) {
    if (f <= best_f_) {
      best_f_ = f;
      best_x_ = x_;
      best_w_.resize(parts_.size());
      for (std::size_t k = 0; k < parts_.size(); ++k) best_w_[k] = parts_[k].w;
    }
  }

  // Back to the best iterate (kMaxIterations and failures): x, working sets, slacks.
  void RestoreBest() {
    x_ = best_x_;
    for (std::size_t k = 0; k < parts_.size(); ++k) {
      Part& p = parts_[k];
      if (p.rows() == 0) continue;
      p.w = best_w_[k];
      p.in_w.assign(p.rows(), 0);
      for (int i : p.w) p.in_w[i] = 1;
      p.lambda.setZero(p.rows());
      ComputeSlack(&p);
    }
  }

  QpInfo Iterate(bool first_full) {
    QpInfo info;
    const int K = static_cast<int>(parts_.size());
    int total_rows = 0;
    for (const Part& p : parts_) total_rows += p.rows();
    const int cap = options_.max_iterations > 0
                        ? options_.max_iterations
                        : 3 * (total_rows + static_cast<int>(x_.size())) + 10;
    SymmetricProduct(x_, &g_);
    g_ += *c_;
    best_f_ = std::numeric_limits<double>::infinity();
    Remember(Objective());
    bool full = first_full;
    // Bland's rule (one row in, one out, lowest indices) from a subspace minimizer no lower than
    // the one before it (drops that bought nothing: where cycling happens) to the next that is.
    // Additions alone cannot cycle (the working sets only grow), so zero-length steps between
    // minimizers do not count.
    bool bland = false;
    double last_minimum = std::numeric_limits<double>::infinity();
    // After kStuck such minimizers in a row, Perturb (at most kPerturbations times): Bland's rule
    // ends cycles, but one row at a time over all blocks can take thousands of iterations at a
    // vertex where many rows meet (measured: ~900 at 40 cones of 3 n_k + 20 rows through 0). The
    // perturbed problem's answer is then the warm start of the problem as given, from x0.
    constexpr int kStuck = 5, kPerturbations = 3;
    int stuck = 0, perturbations = 0;
    bool perturbed = false;
    const auto remember = [&](double f) {
      if (!perturbed) Remember(f);  // only points feasible for the rows as given
    };
    const auto fail = [&](QpStatus s) {
      if (perturbed) ClearShift();
      RestoreBest();
      info.status = s;
      return info;
    };
    for (;;) {
      if (info.iterations >= cap) return fail(QpStatus::kMaxIterations);
      ++info.iterations;
      if (!Refactor(full)) return fail(QpStatus::kIndefinite);
      full = false;
      if (!Step()) return fail(QpStatus::kNumericalFailure);
      int first = -1, blocked = 0;
      const double xn = x_.norm(), xn_full = (x_ + d_).norm();
      for (int k = 0; k < K; ++k) {
        Part& p = parts_[k];
        RatioTest(&p, xn, xn_full);
        if (p.alpha < 1.0) {
          ++blocked;
          if (first < 0 || p.alpha < parts_[first].alpha) first = k;
        }
      }
      // One step: the global alpha (min over parts), or each part cut at its own row.
      SymmetricProduct(d_, &hd_);
      const double gd = g_.dot(d_), dhd = d_.dot(hd_);
      const double alpha = first < 0 ? 1.0 : parts_[first].alpha;
      double change = alpha * gd + 0.5 * alpha * alpha * dhd;
      bool multi = false;
      if (blocked >= 2 && !bland) {
        step_ = d_;
        for (const Part& p : parts_) step_.segment(p.offset, p.size) *= p.alpha;
        SymmetricProduct(step_, &hs_);
        const double multi_change = g_.dot(step_) + 0.5 * step_.dot(hs_);
        if (multi_change <= change) {
          multi = true;
          change = multi_change;
        }
      }
      if (multi) {
        x_ += step_;
        g_ += hs_;
        ++stats_.multi_steps;
      } else {
        step_ = alpha * d_;
        x_ += step_;
        g_ += alpha * hd_;
      }
      for (int k = 0; k < K; ++k)
        if ((multi ? parts_[k].alpha : alpha) == 1.0) ExactRangePart(k);
      if (!x_.allFinite() || !g_.allFinite()) return fail(QpStatus::kNumericalFailure);
      for (Part& p : parts_) ComputeSlack(&p);
      if (first >= 0) {
        if (multi) {
          for (Part& p : parts_)
            if (p.alpha < 1.0) Enter(&p);
        } else if (bland) {
          Enter(&parts_[first]);
        } else {  // every part whose row blocks at this same alpha has it tight now
          for (Part& p : parts_)
            if (p.alpha == alpha) Enter(&p);
        }
        remember(Objective());
        continue;
      }
      // A minimizer on the working sets: the multipliers decide.
      SymmetricProduct(x_, &g_);
      g_ += *c_;
      const double minimum = Objective();
      remember(minimum);
      bland = !(minimum < last_minimum);
      stuck = bland ? stuck + 1 : 0;
      last_minimum = std::min(minimum, last_minimum);
      const double scale = Multipliers();
      if (stuck >= kStuck && perturbations < kPerturbations) {
        Perturb();
        ++perturbations;
        perturbed = true;
        bland = false;
        stuck = 0;
        last_minimum = std::numeric_limits<double>::infinity();
      }
      const double threshold = -0.1 * options_.tolerance * scale;
      bool dropped = false;
      if (bland) {  // Bland: the lowest row with a negative multiplier, one only
        for (Part& p : parts_) {
          if (dropped) break;
          for (int i = 0; i < p.rows() && !dropped; ++i)
            if (p.in_w[i] && p.lambda[i] * p.row_norm[i] < threshold) {
              Drop(&p, i);
              dropped = true;
            }
        }
      } else {
        for (Part& p : parts_) {
          int most = -1;
          double v = threshold;
          for (int j : p.w)
            if (p.lambda[j] * p.row_norm[j] < v) {
              v = p.lambda[j] * p.row_norm[j];
              most = j;
            }
          if (most >= 0) {
            Drop(&p, most);
            dropped = true;
          }
        }
      }
      if (dropped) continue;
      if (perturbed) {  // the perturbed problem is solved: back to the rows as given, warm
        ClearShift();
        perturbed = false;
        x_ = x0_;
        for (Part& p : parts_) ComputeSlack(&p);
        SymmetricProduct(x_, &g_);
        g_ += *c_;
        bland = false;
        stuck = 0;
        last_minimum = std::numeric_limits<double>::infinity();
        continue;
      }
      // All multipliers >= 0 up to round-off: certify, refining on the same working sets (one
      // more step from the residuals at x) when the first check falls short.
      for (int refine = 0;; ++refine) {
        for (Part& p : parts_) p.lambda = p.lambda.cwiseMax(0.0);
        if (Certified()) {
          info.status = QpStatus::kSolved;
          return info;
        }
        if (refine == 2 || !Step()) break;
        const Eigen::VectorXd keep = x_;
        x_ += d_;
        bool holds = x_.allFinite();
        for (Part& p : parts_) {
          ComputeSlack(&p);
          holds = holds && RowsHold(p, 1.0);
        }
        if (!holds) {
          x_ = keep;
          for (Part& p : parts_) ComputeSlack(&p);
          break;
        }
        SymmetricProduct(x_, &g_);
        g_ += *c_;
        Multipliers();
      }
      // The answer may be 0 (every block at a vertex through 0 or pulled there), computed as
      // noise that no test relative to |theta| accepts: try 0 itself, as internal::Certify does.
      {
        const Eigen::VectorXd keep = x_;
        x_.setZero();
        g_ = *c_;
        for (Part& p : parts_) ComputeSlack(&p);
        Multipliers();
        for (Part& p : parts_) p.lambda = p.lambda.cwiseMax(0.0);
        if (Certified()) {
          info.status = QpStatus::kSolved;
          return info;
        }
        x_ = keep;
        for (Part& p : parts_) ComputeSlack(&p);
      }
      // Not certified: the feasible point stays, the multipliers do not.
      for (Part& p : parts_) p.lambda.setZero(p.rows());
      info.status = QpStatus::kNumericalFailure;
      return info;
    }
  }

  void Drop(Part* p, int i) {
    p->in_w[i] = 0;
    p->w.erase(std::find(p->w.begin(), p->w.end(), i));
    std::fill(p->ignored.begin(), p->ignored.end(), 0);
    p->changed = true;
    ++stats_.drops;
  }

  void WriteOutputs(Eigen::VectorXd* x, std::vector<FlagList<Dynamic>>* working,
                    std::vector<Eigen::VectorXd>* lambda, bool with_lambda, bool keep_working) {
    const std::vector<QpBlock>& blocks = *blocks_;
    *x = x_;
    if (lambda != nullptr) {
      lambda->resize(blocks.size());
      for (std::size_t k = 0; k < blocks.size(); ++k) (*lambda)[k].setZero(blocks[k].rows.rows());
    }
    for (std::size_t k = 0; k < blocks.size(); ++k) {
      const int m = static_cast<int>(blocks[k].rows.rows());
      if (!keep_working || (*working)[k].size() != m) (*working)[k].setConstant(m, false);
    }
    if (keep_working) return;
    for (const Part& p : parts_) {
      if (p.user < 0) continue;
      FlagList<Dynamic>& flags = (*working)[p.user];
      for (int i = 0; i < p.rows(); ++i) flags[i] = p.in_w[i] != 0;
      if (with_lambda && lambda != nullptr) (*lambda)[p.user] = p.lambda;
    }
  }

  BlockQpOptions options_;
  BlockQpStats stats_;
  internal::BlockCholesky chol_;
  bool analyzed_ = false;
  std::vector<int> shape_;                       // offsets and sizes of the analyzed parts
  std::vector<std::vector<int>> coupled_;        // by part: the parts k > l that H couples
  std::vector<std::vector<internal::BlockCholesky::Slot>> slots_;
  std::vector<Part> parts_;
  std::vector<int> part_of_;                     // variable -> part
  std::vector<Eigen::MatrixXd> h_diagonal_;      // H_ll (full symmetric)
  std::vector<std::vector<Eigen::MatrixXd>> h_off_;  // H_kl, k = coupled_[l][q]
  std::vector<char> position_changed_;
  std::vector<Eigen::VectorXd> rhs_;             // by elimination position
  const std::vector<QpBlock>* blocks_ = nullptr;
  const Eigen::VectorXd* c_ = nullptr;
  Eigen::HouseholderQR<Eigen::MatrixXd> qr_;
  Eigen::VectorXd x_, g_, d_, dp_, v_, hv_, hd_, hs_, step_, ad_, scale_vec_;
  Eigen::MatrixXd tmp_, scratch_;
  std::vector<std::pair<double, int>> candidates_;
  double best_f_ = 0.0;
  double h_norm_ = 0.0;
  Eigen::VectorXd x0_;
  Eigen::VectorXd best_x_;
  std::vector<std::vector<int>> best_w_;
};

}  // namespace cmc::sparse
