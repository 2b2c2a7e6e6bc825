// cmc/sparse/constraint_curvature.hpp: the constraints' curvature of one component,
//   C = sum_i nu_i hess h_i(y) + sum_j mu_j hess g_j(y),
// applied to a basis (C B), for the sparse drivers' models: the Levenberg-Marquardt model's
// curvature block -B^T C B (cmc/sparse/levenberg_marquardt.hpp) and the retraction's curved
// step QP (cmc/sparse/component_projection.hpp).
//
//   cmc::sparse::ConstraintCurvature curvature;        // buffers, reused: one per component
//   if (curvature.Compute(problem, frame) == cmc::EvalStatus::kOk) {  // at the frame's point
//     Eigen::MatrixXd CB;
//     if (curvature.Apply(nu, mu, frame.basis, &CB)) { /* C B for these multipliers */ }
//   }
//
// Two ways to difference the AD Jacobians (forward differences), and Compute takes the one
// with fewer derivative evaluations, counted as rows x columns of each factor's Jacobian:
//  - per factor: each constraint factor's Jacobian along the factor's own w_f coordinates
//    (w_f + 1 evaluations of factor f alone). This gives C itself, for any multipliers and any
//    basis, and skips the factors whose multipliers are all zero when Compute is given them.
//    On a planar-chain knot (n = 48-72, factors reading 7-13 numbers) it needs about 5x less
//    derivative work than the other way (by the count below).
//  - along the basis: the whole component's Jacobian along the n columns of the frame's B (n
//    evaluations of every factor), stored as values over the Jacobians' fixed pattern. This
//    gives C B_0 for B_0 = the frame's basis, for any multipliers; for another basis B, Apply
//    returns (C B_0)(B_0^T B), exact on span(B_0). It wins where factors read more numbers
//    than the manifold has dimensions (a quadruped knot: n ~ 30, Newton-Euler factors reading
//    up to 42).
// Derivatives are with respect to the frame's coordinates y (scaled, when the frame has an
// inv_scale: y = s (.) p), as the frame's Jacobians are. Steps: h = 1.5e-8 max(1, |y_b|) per
// coordinate (per factor), h = 1.5e-8 max(1, |y|_inf) along a unit column of B (truncation
// O(h) times the third derivative, round-off O(eps / h) times the Jacobian's size).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "cmc/problem.hpp"
#include "cmc/sparse/component_frame.hpp"

namespace cmc::sparse {

class ConstraintCurvature {
 public:
  enum class Method { kAuto, kPerFactor, kAlongBasis };

  /// The second derivatives at the frame's point (the frame needs its Jacobians and basis).
  /// With multipliers (rows of h, rows of g), per-factor differences skip the factors whose
  /// multipliers are all zero, and Apply must then be given multipliers with the same zeros.
  /// kOk, or the status of a failed evaluation (then valid() is false). `method`: kAuto takes
  /// the way with fewer derivative evaluations (see the header).
  EvalStatus Compute(const Problem& problem, const ComponentFrame& F,
                     const Eigen::VectorXd* nu = nullptr, const Eigen::VectorXd* mu = nullptr,
                     Method method = Method::kAuto) {
    valid_ = false;
    if (F.component < 0 || F.component >= problem.num_components())
      return EvalStatus::kWrongSize;
    const Component& comp = problem.component(F.component);
    if (F.y.size() != comp.ambient_size ||
        (F.inv_scale.size() != 0 && F.inv_scale.size() != F.y.size()))
      return EvalStatus::kWrongSize;
    // Derivative evaluations of each way (AD work: rows x columns per factor evaluation).
    double per_factor = 0.0, along_basis = 0.0;
    for (const bool inequality : {false, true}) {
      const Eigen::VectorXd* weights = inequality ? mu : nu;
      for (const int id : inequality ? comp.inequality_factors : comp.equality_factors) {
        const FactorInfo& info = problem.factor(id);
        const double work = static_cast<double>(info.num_rows) * info.num_columns;
        along_basis += work * static_cast<double>(F.basis.cols());
        if (weights == nullptr || AnyNonzero(*weights, info.row_offset, info.num_rows))
          per_factor += work * (info.num_columns + 1);
      }
    }
    method_ = method != Method::kAuto           ? method
              : per_factor <= along_basis ? Method::kPerFactor
                                          : Method::kAlongBasis;
    const EvalStatus s = method_ == Method::kPerFactor ? PerFactor(problem, F, comp, nu, mu)
                                                       : AlongBasis(problem, F);
    if (s != EvalStatus::kOk) return s;
    at_ = F.y;
    rows_h_ = comp.num_equalities;
    rows_g_ = comp.num_inequalities;
    valid_ = true;
    return EvalStatus::kOk;
  }

  /// CB = C B (N x B.cols()) for multipliers nu (rows of h) and mu (rows of g): exact per
  /// factor; along the basis, (C B_0)(B_0^T B) unless B is B_0. C is symmetrized per factor
  /// (along the basis: the caller symmetrizes B^T C B). False (CB unset) when not valid(), on
  /// wrong sizes, or when a factor that Compute skipped has a nonzero multiplier here.
  bool Apply(const Eigen::VectorXd& nu, const Eigen::VectorXd& mu, const Eigen::MatrixXd& B,
             Eigen::MatrixXd* CB) {
    if (!valid_ || nu.size() != rows_h_ || mu.size() != rows_g_ || B.rows() != at_.size())
      return false;
    return method_ == Method::kPerFactor ? ApplyPerFactor(nu, mu, B, CB)
                                         : ApplyAlongBasis(nu, mu, B, CB);
  }

  bool valid() const { return valid_; }
  void Invalidate() { valid_ = false; }
  /// The way the last Compute took.
  Method method() const { return method_; }
  /// The point the differences were taken at (the frame's y).
  const Eigen::VectorXd& at() const { return at_; }

 private:
  static bool AnyNonzero(const Eigen::VectorXd& m, int offset, int rows) {
    if (m.size() < offset + rows) return true;  // (a wrong size: computed, then refused)
    for (int i = 0; i < rows; ++i)
      if (m[offset + i] != 0.0) return true;
    return false;
  }

  EvalStatus PerFactor(const Problem& problem, const ComponentFrame& F, const Component& comp,
                       const Eigen::VectorXd* nu, const Eigen::VectorXd* mu) {
    const bool scaled = F.inv_scale.size() == F.y.size();
    p_ = scaled ? Eigen::VectorXd(F.y.cwiseProduct(F.inv_scale)) : F.y;
    used_ = 0;
    for (const bool inequality : {false, true}) {
      const Eigen::VectorXd* weights = inequality ? mu : nu;
      for (const int id : inequality ? comp.inequality_factors : comp.equality_factors) {
        const FactorInfo& info = problem.factor(id);
        if (used_ == factors_.size()) factors_.emplace_back();
        Factor& f = factors_[used_++];  // (its buffers are reused)
        f.inequality = inequality;
        f.row_offset = info.row_offset;
        f.rows = info.num_rows;
        f.computed = weights == nullptr || AnyNonzero(*weights, f.row_offset, f.rows);
        if (!f.computed) continue;
        const int w = info.num_columns;
        f.coords.resize(static_cast<std::size_t>(w));
        for (std::size_t k = 0; k < info.variables.size(); ++k)
          for (int j = 0; j < info.block_sizes[k]; ++j)
            f.coords[static_cast<std::size_t>(info.column_offsets[k] + j)] =
                problem.local_offset(info.variables[k]) + j;
        const std::size_t block = static_cast<std::size_t>(f.rows) * static_cast<std::size_t>(w);
        values_.resize(static_cast<std::size_t>(std::max(f.rows, 1)));
        J0_.resize(block);
        Jb_.resize(block);
        f.dJ.resize(block * static_cast<std::size_t>(w));
        EvalStatus s = problem.EvaluateFactorLocal(id, p_, values_.data(), J0_.data());
        if (s != EvalStatus::kOk) return s;
        for (int b = 0; b < w; ++b) {
          const int idx = f.coords[static_cast<std::size_t>(b)];
          const double inv_b = scaled ? F.inv_scale[idx] : 1.0;
          const double h = 1.5e-8 * std::max(1.0, std::abs(F.y[idx]));  // in y
          const double saved = p_[idx];
          p_[idx] = saved + h * inv_b;
          s = problem.EvaluateFactorLocal(id, p_, values_.data(), Jb_.data());
          p_[idx] = saved;
          if (s != EvalStatus::kOk) return s;
          // dJ[b](i, a) = d^2 r_i / dy_a dy_b = inv_a inv_b d^2 r_i / dp_a dp_b.
          double* out = f.dJ.data() + block * static_cast<std::size_t>(b);
          for (int i = 0; i < f.rows; ++i)
            for (int a = 0; a < w; ++a) {
              const std::size_t q = static_cast<std::size_t>(i) * static_cast<std::size_t>(w) +
                                    static_cast<std::size_t>(a);
              const double inv_a =
                  scaled ? F.inv_scale[f.coords[static_cast<std::size_t>(a)]] : 1.0;
              out[q] = (Jb_[q] - J0_[q]) * inv_a / h;
            }
        }
      }
    }
    return EvalStatus::kOk;
  }

  bool ApplyPerFactor(const Eigen::VectorXd& nu, const Eigen::VectorXd& mu,
                      const Eigen::MatrixXd& B, Eigen::MatrixXd* CB) {
    for (std::size_t k = 0; k < used_; ++k) {
      const Factor& f = factors_[k];
      if (!f.computed && AnyNonzero(f.inequality ? mu : nu, f.row_offset, f.rows)) return false;
    }
    CB->setZero(B.rows(), B.cols());
    for (std::size_t k = 0; k < used_; ++k) {
      const Factor& f = factors_[k];
      const Eigen::VectorXd& m = f.inequality ? mu : nu;
      if (!f.computed || !AnyNonzero(m, f.row_offset, f.rows)) continue;
      const int w = static_cast<int>(f.coords.size());
      const std::size_t block = static_cast<std::size_t>(f.rows) * static_cast<std::size_t>(w);
      C_.setZero(w, w);
      for (int b = 0; b < w; ++b) {
        const double* d = f.dJ.data() + block * static_cast<std::size_t>(b);
        for (int i = 0; i < f.rows; ++i) {
          const double mi = m[f.row_offset + i];
          if (mi == 0.0) continue;
          const double* row = d + static_cast<std::size_t>(i) * static_cast<std::size_t>(w);
          for (int a = 0; a < w; ++a) C_(a, b) += mi * row[a];
        }
      }
      for (int b = 0; b < w; ++b)
        for (int a = 0; a < b; ++a) C_(a, b) = C_(b, a) = 0.5 * (C_(a, b) + C_(b, a));
      Bf_.resize(w, B.cols());
      for (int a = 0; a < w; ++a) Bf_.row(a) = B.row(f.coords[static_cast<std::size_t>(a)]);
      CBf_.noalias() = C_ * Bf_;
      for (int a = 0; a < w; ++a) CB->row(f.coords[static_cast<std::size_t>(a)]) += CBf_.row(a);
    }
    return true;
  }

  EvalStatus AlongBasis(const Problem& problem, const ComponentFrame& F) {
    const Eigen::MatrixXd& B = F.basis;
    const int nt = static_cast<int>(B.cols());
    const std::size_t nnz_h = static_cast<std::size_t>(F.eval.J_h_x.nonZeros());
    const std::size_t nnz_g = static_cast<std::size_t>(F.eval.J_g_x.nonZeros());
    dj_h_.resize(nnz_h * static_cast<std::size_t>(nt));
    dj_g_.resize(nnz_g * static_cast<std::size_t>(nt));
    const double eps = 1.5e-8 * std::max(1.0, F.y.cwiseAbs().maxCoeff());
    for (int k = 0; k < nt; ++k) {
      trial_ = F.y + eps * B.col(k);
      EvalStatus s =
          EvaluateScaled(problem, F.component, trial_, F.inv_scale, &unscaled_, &probe_, true);
      if (s == EvalStatus::kOk && (static_cast<std::size_t>(probe_.J_h_x.nonZeros()) != nnz_h ||
                                   static_cast<std::size_t>(probe_.J_g_x.nonZeros()) != nnz_g))
        s = EvalStatus::kWrongSize;
      if (s != EvalStatus::kOk) return s;
      const double* a = probe_.J_h_x.valuePtr();
      const double* b = F.eval.J_h_x.valuePtr();
      double* out = dj_h_.data() + nnz_h * static_cast<std::size_t>(k);
      for (std::size_t p = 0; p < nnz_h; ++p) out[p] = (a[p] - b[p]) / eps;
      a = probe_.J_g_x.valuePtr();
      b = F.eval.J_g_x.valuePtr();
      out = dj_g_.data() + nnz_g * static_cast<std::size_t>(k);
      for (std::size_t p = 0; p < nnz_g; ++p) out[p] = (a[p] - b[p]) / eps;
    }
    directions_ = B;
    J_h_ = F.eval.J_h_x;  // (the pattern the stored values are over)
    J_g_ = F.eval.J_g_x;
    return EvalStatus::kOk;
  }

  bool ApplyAlongBasis(const Eigen::VectorXd& nu, const Eigen::VectorXd& mu,
                       const Eigen::MatrixXd& B, Eigen::MatrixXd* CB) {
    const int k_old = static_cast<int>(directions_.cols());
    CBd_.setZero(directions_.rows(), k_old);
    const auto add = [&](const Eigen::SparseMatrix<double, Eigen::RowMajor>& J,
                         const std::vector<double>& dj, const Eigen::VectorXd& m) {
      const std::size_t nnz = static_cast<std::size_t>(J.nonZeros());
      const int* outer = J.outerIndexPtr();
      const int* inner = J.innerIndexPtr();
      for (int k = 0; k < k_old; ++k) {
        const double* v = dj.data() + nnz * static_cast<std::size_t>(k);
        double* col = CBd_.col(k).data();
        for (Eigen::Index i = 0; i < J.rows(); ++i) {
          const double mi = m[i];
          if (mi == 0.0) continue;
          for (int p = outer[i]; p < outer[i + 1]; ++p) col[inner[p]] += mi * v[p];
        }
      }
    };
    add(J_h_, dj_h_, nu);
    add(J_g_, dj_g_, mu);
    if (B.cols() == directions_.cols() && B == directions_) {
      *CB = CBd_;
    } else {
      internal::TransposeProduct(directions_, B, &rotation_);
      CB->noalias() = CBd_ * rotation_;
    }
    return true;
  }

  struct Factor {
    bool inequality = false;
    bool computed = false;    // false: skipped by Compute (zero multipliers)
    int row_offset = 0, rows = 0;
    std::vector<int> coords;  // column a of the factor's Jacobian: local coordinate coords[a]
    std::vector<double> dJ;   // [b][i][a]: d^2 r_i / dy_a dy_b, b-major
  };
  Method method_ = Method::kPerFactor;
  bool valid_ = false;
  Eigen::Index rows_h_ = 0, rows_g_ = 0;
  Eigen::VectorXd at_;
  // Per factor: the first used_ of factors_ are the last Compute's.
  std::vector<Factor> factors_;
  std::size_t used_ = 0;
  Eigen::VectorXd p_;
  std::vector<double> values_, J0_, Jb_;
  Eigen::MatrixXd C_, Bf_, CBf_;
  // Along the basis: the directions B_0, the differenced values over J's pattern per column.
  Eigen::MatrixXd directions_, CBd_, rotation_;
  std::vector<double> dj_h_, dj_g_;
  Eigen::SparseMatrix<double, Eigen::RowMajor> J_h_, J_g_;
  Eigen::VectorXd trial_, unscaled_;
  ComponentEvaluation probe_;
};

}  // namespace cmc::sparse
