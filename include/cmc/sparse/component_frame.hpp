// cmc/sparse/component_frame.hpp: one constraint-connected component of a cmc::Problem at a
// point, as the sparse drivers see it: h, g and their sparse Jacobians, an orthonormal basis B
// of null(J_h), every inequality in tangent coordinates, the active set and the cone. It is the
// sparse counterpart of cmc::TangentSpace (cmc/tangent_space.hpp), with the same meaning for
// every field and status, at component size (hundreds of variables and rows).
//
//   cmc::sparse::ComponentFrame frame;                  // buffers, reused: one per component
//   cmc::FrameStatus s = cmc::sparse::Linearize(problem, c, y, cmc::Tolerances{}, &frame);
//   if (cmc::IsUsable(s)) {
//     Eigen::VectorXd d = -cmc::sparse::ToTangent(frame, grad_f);        // B^T grad f
//     Eigen::VectorXd theta;
//     cmc::sparse::ProjectOntoCone(&frame, d, &theta);  // steepest feasible descent (eq. 10)
//     Eigen::VectorXd v = cmc::sparse::ToAmbient(frame, theta);          // B theta
//   }
//
// How B is built, and why it is orthonormal. The split J_h = [J_B J_N] of
// cmc/sparse/variable_reduction.hpp (a sparse LU of J_h^T with threshold pivoting) gives
// Z = P^T [-J_B^-1 J_N; I], a basis of null(J_h) for a few hundred microseconds at knot size.
// Z is not orthonormal (Z^T Z = I + W^T W, W = J_B^-1 J_N). B = Z R^-1 with R from a Cholesky
// QR of Z, done twice (CholeskyQR2: the second pass removes the eps cond(Z)^2 loss of the
// first, and its Gram certifies the result), on the split's structure Z = P^T [X; I]
// (OrthonormalizeNullSpace; Z itself is never formed). Measured at a 24-link planar knot
// (N = 421, m = 349 or 373, n = 72 or 48; tests/sparse_component_test.cpp "[timing]"): LU
// 0.10 ms refactored on the last pivots, X 0.05-0.06 ms, CholeskyQR2 0.29 ms (n = 48) and
// 0.62 ms (n = 72; full products on a formed Z, the same test at commit b70762d, took
// 1.25-1.33x as long side by side), the whole Linearize 0.53-0.85 ms; a dense Householder QR
// of J_h^T with its thin Q costs 6.4-7.0 ms (8-12x more). The O(N n^2) Gram products are
// blocked by 64 rows (TransposeProduct, LowerGram), 4-5x faster here than one Eigen product,
// whose blocking is poor for a long inner dimension at n >= 48.
// With B orthonormal, every consumer keeps the dense path's contract unchanged:
// Keeping Z and its metric I + W^T W instead would save the triangular solves (about a third
// of the orthonormalization) but push a metric into each of those places and into every
// driver; it does not pay at n ~ 30-70.
//
// Status (cmc::FrameStatus, the dense path's): kEvaluationFailed when a factor fails (false,
// NaN, Inf); kEqualityRankDeficient when the LU finds a dependent equality gradient (m > n
// included) or when |J_h B| is above sqrt(eps) |J_h| (the split was too ill conditioned to
// trust); kActiveRankDeficient when active gradients are degenerate or dependent; else kOk.
//
// Thread use: Linearize writes only into the frame; one frame per component and thread.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/QR>
#include <Eigen/SparseCore>

#include "cmc/cone_projection.hpp"
#include "cmc/problem.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/sparse/variable_reduction.hpp"
#include "cmc/tangent_space.hpp"
#include "cmc/tolerances.hpp"
#include "cmc/types.hpp"

namespace cmc::sparse {

/// Options of the linearization that are not tolerances.
struct FrameOptions {
  // Threshold partial pivoting of the LU (|L| <= 1 / pivot_threshold, 10 / pivot_threshold
  // for a pivot kept by a refactorization: cmc/sparse/variable_reduction.hpp); in (0, 1].
  double pivot_threshold = 0.1;
  // Cholesky-QR passes for B: 2 gives B^T B = I to round-off (what drivers get); 1 leaves
  // |B^T B - I| ~ eps cond(Z)^2 (1e-12 at knot size) for half the dense work, which the
  // retraction's inner iterates use: there only span(B) decides the answer, and a metric off by
  // that much changes each Newton step by a relative 1e-12.
  int orthonormalization_passes = 2;
  // Check |J_h B| <= 1.5e-8 (1 + |J_h|) (a sparse-dense product). The retraction's iterates
  // skip it: their answer is certified by the constraint values themselves.
  bool check_product = true;
  // With a variable scaling (ComponentFrame::inv_scale): the basic variables are chosen by
  // the scale's binary order first. Among the pivots the threshold allows, a variable with a
  // smaller s_j = 1 / inv_scale_j (under Jacobi scaling 1 + |its cost Jacobian column|)
  // becomes basic before one the costs weigh more (VariableReduction::SetPivotClasses, class
  // floor(log2 s_j)); the Markowitz count decides within a class. The variables that stiff
  // costs read are then non-basic, i.e. tangent coordinates: the graph retraction moves them
  // exactly by the step, so a cost linear in them stays linear along it. Off by default: on
  // the quadruped jump it leads to another local minimum (see docs/sparse.md).
  bool split_by_scale = false;
};

/// A component at its point y. Field names follow cmc::TangentSpace.
struct ComponentFrame {
  int component = -1;
  Eigen::VectorXd y;                    // the component's point (Problem::GatherComponent)
  ComponentEvaluation eval;             // h, g, J_h_x, J_g_x (CSR, pattern fixed at Finalize)
  VariableReduction reduction;          // J_h = [J_B J_N] (LU of J_h^T): basic / non-basic
  Eigen::MatrixXd basis;                // B, N x n, orthonormal, J_h B = 0
  Eigen::MatrixXd tangent_rows;         // T = J_g B: every inequality in tangent coordinates
  Eigen::VectorXd gradient_norms;       // |grad g_i|
  std::vector<int> active;              // g_i <= active |T_i|, not degenerate, increasing
  std::vector<int> degenerate;          // active with |T_i| < degenerate |grad g_i|
  Eigen::MatrixXd cone;                 // K = T(active, :)
  FlagList<Dynamic> cone_working_set;   // warm start of the cone QP (by entry of `active`)
  Eigen::VectorXd cone_multipliers;     // of the last ProjectOntoCone, >= 0
  FrameStatus status = FrameStatus::kEvaluationFailed;
  // Variable scaling (set by the owner; empty: none): y = s (.) p for the component's point p in
  // the problem's units, inv_scale = 1 / s, and every Jacobian above is with respect to y. The
  // basis, the cone and the metric of the projection are then those of the scaled variables.
  Eigen::VectorXd inv_scale;
  Eigen::MatrixXd gram_, stacked_;      // scratch of the orthonormalization
  std::vector<int> pivot_classes_;      // scratch: the split's classes (FrameOptions)
  // Scratch: B row-major, for the sparse (row-major) times B products (see ReduceEqualities).
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> basis_rows_, product_;
  Eigen::VectorXd unscaled_;            // scratch: p = inv_scale (.) y

  const Eigen::VectorXd& h() const { return eval.h; }
  const Eigen::VectorXd& g() const { return eval.g; }
  int ambient_size() const { return static_cast<int>(y.size()); }
  int tangent_size() const { return static_cast<int>(basis.cols()); }
};

namespace internal {

// out = A^T C for tall A, C (N x a, N x c, N in the hundreds), by blocks of 64 rows: measured
// 4-5x faster on this machine than one Eigen product with the long inner dimension, whose cache
// blocking Eigen sizes poorly for these shapes.
inline void TransposeProduct(const Eigen::MatrixXd& A, const Eigen::MatrixXd& C,
                             Eigen::MatrixXd* out) {
  out->setZero(A.cols(), C.cols());
  for (Eigen::Index r = 0; r < A.rows(); r += 64) {
    const Eigen::Index k = std::min<Eigen::Index>(64, A.rows() - r);
    out->noalias() += A.middleRows(r, k).transpose() * C.middleRows(r, k);
  }
}

// The lower triangle of A^T A for tall A (N x d), by blocks of 64 rows as TransposeProduct:
// half the flops of the full product (the upper triangle is left as it was).
template <typename Mat>
inline void LowerGram(const Mat& A, Eigen::MatrixXd* G) {
  G->setZero(A.cols(), A.cols());
  for (Eigen::Index r = 0; r < A.rows(); r += 64) {
    const Eigen::Index k = std::min<Eigen::Index>(64, A.rows() - r);
    G->selfadjointView<Eigen::Lower>().rankUpdate(A.middleRows(r, k).transpose());
  }
}

// B = Z R^-1, Z = P^T [X; I] the split's null-space basis (VariableReduction::NullSpace), by
// CholeskyQR2 on the split's structure. The first Gram is I + X^T X over the m basic rows only;
// both Grams are symmetric products (lower triangle). The passes run on S = [X; I] with the
// rows in that order (a row permutation changes neither Gram), and B takes S's rows in the
// variables' order at the end. In exact arithmetic this is CholeskyQR2 of Z itself. Against
// the full products on Z (B^T B and B L^-T over all N rows, twice) it does (m + N) d^2 instead
// of 3 N d^2 multiply-adds. False when a Gram matrix has no Cholesky factor or B^T B is not I
// to 1e-12 (see below). `passes` = 1: one pass (B^T B = I to eps cond(Z)^2).
inline bool OrthonormalizeNullSpace(VariableReduction* red, Eigen::MatrixXd* B,
                                    Eigen::MatrixXd* gram, Eigen::MatrixXd* S, int passes = 2) {
  const int m = red->rows();
  const int d = red->tangent_size();
  const int N = m + d;
  B->resize(N, d);
  if (d == 0) return true;
  const VariableReduction::RowMatrix& X = red->NullSpaceBlock();
  S->resize(N, d);
  S->topRows(m) = X;
  S->bottomRows(d).setIdentity();
  for (int pass = 0; pass < passes; ++pass) {
    if (pass == 0) {
      LowerGram(S->topRows(m), gram);
      gram->diagonal().array() += 1.0;  // + I: the Gram of the identity rows
    } else {
      LowerGram(*S, gram);
      // The second Gram is I + E with |E| ~ eps cond(Z)^2: the first pass's loss. The second
      // pass leaves O(|E|^2 + eps), so |E| <= 1e-4 certifies B^T B = I without a third
      // product.
      double e = 0.0;
      for (Eigen::Index j = 0; j < d; ++j)
        for (Eigen::Index i = j; i < d; ++i)
          e = std::max(e, std::abs((*gram)(i, j) - (i == j ? 1.0 : 0.0)));
      if (!(e <= 1e-4)) return false;
    }
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Lower> llt(*gram);  // in place
    if (llt.info() != Eigen::Success) return false;
    llt.matrixU().solveInPlace<Eigen::OnTheRight>(*S);  // S <- S L^-T
  }
  if (!S->allFinite()) return false;
  const std::vector<int>& basic = red->basic();
  const std::vector<int>& nonbasic = red->nonbasic();
  for (int k = 0; k < m; ++k) B->row(basic[static_cast<std::size_t>(k)]) = S->row(k);
  for (int t = 0; t < d; ++t) B->row(nonbasic[static_cast<std::size_t>(t)]) = S->row(m + t);
  return true;
}

// Largest row norm of a sparse row-major matrix (for the |J B| sanity test).
inline double FrobeniusNorm(const Eigen::SparseMatrix<double, Eigen::RowMajor>& J) {
  return J.norm();
}

}  // namespace internal

/// Component c at the scaled point y (p = inv_scale (.) y in the problem's units; an empty
/// inv_scale means y = p): h, g and, with `jacobians`, J_h and J_g with respect to y (each
/// column of the problem's Jacobian times its inv_scale). `scratch` holds p.
inline EvalStatus EvaluateScaled(const Problem& problem, int c,
                                 const Eigen::Ref<const Eigen::VectorXd>& y,
                                 const Eigen::VectorXd& inv_scale, Eigen::VectorXd* scratch,
                                 ComponentEvaluation* eval, bool jacobians) {
  if (inv_scale.size() == 0) return problem.EvaluateComponentLocal(c, y, eval, jacobians);
  // A scaling of the wrong size: the problem's own size check reports it (kWrongSize).
  if (inv_scale.size() != y.size()) return problem.EvaluateComponentLocal(c, y.head(0), eval);
  *scratch = y.cwiseProduct(inv_scale);
  const EvalStatus s = problem.EvaluateComponentLocal(c, *scratch, eval, jacobians);
  if (s != EvalStatus::kOk || !jacobians) return s;
  for (Eigen::SparseMatrix<double, Eigen::RowMajor>* J : {&eval->J_h_x, &eval->J_g_x}) {
    double* v = J->valuePtr();
    const int* inner = J->innerIndexPtr();
    for (Eigen::Index p = 0; p < J->nonZeros(); ++p) v[p] *= inv_scale[inner[p]];
  }
  return s;
}

namespace internal {

// The split, B and T for a frame whose y and eval (with Jacobians) are already set.
inline FrameStatus ReduceEqualities(const Tolerances& tol, ComponentFrame* f,
                                    const FrameOptions& options) {
  const int N = static_cast<int>(f->y.size());
  const int nh = static_cast<int>(f->eval.h.size());
  const int ng = static_cast<int>(f->eval.g.size());
  f->active.clear();
  f->degenerate.clear();
  if (options.split_by_scale && f->inv_scale.size() == N) {
    f->pivot_classes_.resize(static_cast<std::size_t>(N));
    for (int j = 0; j < N; ++j)  // s_j = 1 / inv_scale_j >= 1: class floor(log2 s_j) >= 0
      f->pivot_classes_[static_cast<std::size_t>(j)] = std::ilogb(1.0 / f->inv_scale[j]);
  } else {
    f->pivot_classes_.clear();
  }
  f->reduction.SetPivotClasses(f->pivot_classes_);
  const ReductionStatus rs =
      f->reduction.Compute(f->eval.J_h_x, tol.rank, options.pivot_threshold);
  if (rs == ReductionStatus::kNonFinite) return f->status = FrameStatus::kEvaluationFailed;
  if (rs != ReductionStatus::kOk) return f->status = FrameStatus::kEqualityRankDeficient;
  if (nh == 0) {
    f->basis.setIdentity(N, N);
  } else if (!OrthonormalizeNullSpace(&f->reduction, &f->basis, &f->gram_, &f->stacked_,
                                      options.orthonormalization_passes)) {
    return f->status = FrameStatus::kEqualityRankDeficient;
  }
  // The products J B with a row-major copy of B: each stored entry of J then adds a contiguous
  // row of B (with B column-major it is a strided one). The same sums in the same order: the
  // jump's iterates are bitwise the same and its solve 2.5% faster (`quadruped_jump --solver
  // cmc --threads 2`, 19.65 s -> 19.17 s, at commits 5d80ed7 and 3945a7c).
  const bool check = nh > 0 && options.check_product;
  if (check || ng > 0) f->basis_rows_ = f->basis;
  if (check) {
    // The split is exact in exact arithmetic; round-off in J_B^-1 grows with its condition,
    // which threshold pivoting bounds only loosely. Check the product itself.
    f->product_.noalias() = f->eval.J_h_x * f->basis_rows_;
    if (!(f->product_.norm() <= 1.5e-8 * (1.0 + FrobeniusNorm(f->eval.J_h_x))))
      return f->status = FrameStatus::kEqualityRankDeficient;
  }
  if (ng > 0) {
    f->product_.noalias() = f->eval.J_g_x * f->basis_rows_;
    f->tangent_rows = f->product_;
  } else {
    f->tangent_rows.resize(0, f->basis.cols());
  }
  f->gradient_norms.resize(ng);
  for (int i = 0; i < ng; ++i) f->gradient_norms[i] = f->eval.J_g_x.row(i).norm();
  return f->status = FrameStatus::kOk;
}

}  // namespace internal

/// Evaluates component c at its point y (scaled by f->inv_scale, when set) and builds J_h, the
/// split, B and T (no active set).
/// The retraction calls this at each of its iterates; Linearize adds the cone.
inline FrameStatus LinearizeEqualities(const Problem& problem, int c,
                                       const Eigen::Ref<const Eigen::VectorXd>& y,
                                       const Tolerances& tol, ComponentFrame* f,
                                       const FrameOptions& options = {}) {
  f->component = c;
  f->y = y;
  if (EvaluateScaled(problem, c, y, f->inv_scale, &f->unscaled_, &f->eval, true) !=
      EvalStatus::kOk) {
    f->active.clear();
    f->degenerate.clear();
    return f->status = FrameStatus::kEvaluationFailed;
  }
  return internal::ReduceEqualities(tol, f, options);
}

/// The component at y (paper eq. 3-8): LinearizeEqualities, then the active set, the
/// degenerate rows and the cone, with the dense path's tests (cmc/tangent_space.hpp). Keeps the
/// cone warm start already in *f (matched by constraint index).
inline FrameStatus Linearize(const Problem& problem, int c,
                             const Eigen::Ref<const Eigen::VectorXd>& y, const Tolerances& tol,
                             ComponentFrame* f, const FrameOptions& options = {}) {
  const std::vector<int> previous = f->active;
  const FlagList<Dynamic> previous_set = f->cone_working_set;
  const FrameStatus s = LinearizeEqualities(problem, c, y, tol, f, options);
  if (s != FrameStatus::kOk) return s;
  const int ng = static_cast<int>(f->eval.g.size());
  const int n = f->tangent_size();
  for (int i = 0; i < ng; ++i) {
    const double gi = f->eval.g[i];
    const double tangential = f->tangent_rows.row(i).norm();
    if (!(gi <= tol.active * tangential) && gi > 0.0) continue;
    if (tangential < tol.degenerate * f->gradient_norms[i] || !(tangential > 0.0)) {
      f->degenerate.push_back(i);
    } else {
      f->active.push_back(i);
    }
  }
  const int na = static_cast<int>(f->active.size());
  f->cone_working_set.setConstant(na, false);
  for (int k = 0; k < na; ++k) {
    for (std::size_t j = 0; j < previous.size() && j < static_cast<std::size_t>(previous_set.size());
         ++j) {
      if (previous[j] == f->active[static_cast<std::size_t>(k)] &&
          previous_set[static_cast<Eigen::Index>(j)])
        f->cone_working_set[k] = true;
    }
  }
  f->cone.resize(na, n);
  for (int k = 0; k < na; ++k) f->cone.row(k) = f->tangent_rows.row(f->active[static_cast<std::size_t>(k)]);
  f->status = f->degenerate.empty() ? FrameStatus::kOk : FrameStatus::kActiveRankDeficient;
  if (na > n) {
    f->status = FrameStatus::kActiveRankDeficient;
  } else if (na > 0) {
    // eq. 5 for the active rows: the part of each active T_i orthogonal to the ones before it
    // (B is orthonormal, so this is the part of grad g_i orthogonal to grad h and to them).
    const Eigen::HouseholderQR<Eigen::MatrixXd> qr(f->cone.transpose());
    for (int k = 0; k < na; ++k) {
      if (!(std::abs(qr.matrixQR()(k, k)) >
            tol.rank * f->gradient_norms[f->active[static_cast<std::size_t>(k)]]))
        f->status = FrameStatus::kActiveRankDeficient;
    }
  }
  return f->status;
}

/// B^T a: an ambient vector (a gradient over the component's point) in tangent coordinates.
inline Eigen::VectorXd ToTangent(const ComponentFrame& f,
                                 const Eigen::Ref<const Eigen::VectorXd>& a) {
  return f.basis.transpose() * a;
}

/// B theta.
inline Eigen::VectorXd ToAmbient(const ComponentFrame& f,
                                 const Eigen::Ref<const Eigen::VectorXd>& theta) {
  return f.basis * theta;
}

/// theta = argmin_{K theta >= 0} |theta - d|^2 (eq. 10), Euclidean because B is orthonormal.
/// Updates the warm start and stores the multipliers (theta = d + K^T mu).
inline QpInfo ProjectOntoCone(ComponentFrame* f, const Eigen::Ref<const Eigen::VectorXd>& d,
                              Eigen::VectorXd* theta) {
  if (f->active.empty()) {
    *theta = d;
    f->cone_multipliers.resize(0);
    return QpInfo{};
  }
  const Eigen::VectorXd dv = d;
  return cmc::ProjectOntoCone(f->cone, dv, theta, &f->cone_working_set, &f->cone_multipliers);
}

/// nu = argmin |J_h^T nu - w|, w = grad - J_g(active)^T mu with mu = f->cone_multipliers (call
/// after ProjectOntoCone of -B^T grad): the least-squares equality multipliers. The range part
/// of w is w - B B^T w exactly, and J_B^T nu = (that)_B solves J_h^T nu = it.
/// basic = true: nu = J_B^-T w_B instead, the multipliers that go with the graph retraction
/// (its correction lies on the basic variables); both agree at a KKT point.
inline void EstimateEqualityMultipliers(const ComponentFrame& f,
                                        const Eigen::Ref<const Eigen::VectorXd>& grad,
                                        Eigen::VectorXd* nu, bool basic = false) {
  Eigen::VectorXd w = grad;
  for (std::size_t k = 0; k < f.active.size() &&
                          static_cast<Eigen::Index>(k) < f.cone_multipliers.size();
       ++k)
    w -= f.cone_multipliers[static_cast<Eigen::Index>(k)] * f.eval.J_g_x.row(f.active[k]).transpose();
  if (f.eval.h.size() == 0 || !f.reduction.ok()) {
    nu->setZero(f.eval.h.size());
    return;
  }
  if (!basic) w -= f.basis * (f.basis.transpose() * w);
  f.reduction.SolveTransposeBasic(w, nu);
}

}  // namespace cmc::sparse
