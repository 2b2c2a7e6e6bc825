// cmc/cone_projection.hpp: the projection of a vector onto a polyhedral cone {K theta >= 0},
// eq. 10 of the paper (the steepest feasible descent direction at a corner). Any K: duplicated,
// zero, nearly parallel or badly scaled rows, more rows than dimensions.
//
//   // theta* = argmin |theta - d|^2  s.t.  K theta >= 0      (K: rows = active constraints)
//   cmc::FlagList<4> active;                                 // warm start in, support out
//   cmc::QpInfo info = cmc::ProjectOntoCone(K, d, &theta, &active);
//
// Solved through its dual, an NNLS in the multipliers (nnls.hpp), on unit rows; the answer is
// then certified on K and d as given (internal/kkt.hpp) and, if the dual's cancellation
// theta = d + K^T mu left it short, polished on the active rows.
#pragma once

#include <Eigen/Core>

#include "cmc/internal/kkt.hpp"
#include "cmc/nnls.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc {

/// theta = argmin |theta - d|^2 s.t. K theta >= 0 (the projection of d onto the cone {K theta >=
/// 0}). Solved through its dual, an NNLS in the multipliers mu >= 0 with theta = d + K^T mu.
/// `active` (size rows(K)) is the warm start on entry and, on exit, the constraints with positive
/// multipliers. `multipliers` (optional) receives mu. kSolved certifies theta = d + K^T mu,
/// mu >= 0, K_i theta >= -1e-10 |K_i| |theta| and complementarity (internal::KktHolds).
template <class KMat, class DVec, class TVec, class Mask, class MuVec = BoundedVector<Dynamic>>
QpInfo ProjectOntoCone(const KMat& K, const DVec& d, TVec* theta, Mask* active,
                       MuVec* multipliers = nullptr) {
  constexpr int N = KMat::ColsAtCompileTime;
  constexpr int MaxRows = KMat::MaxRowsAtCompileTime;
  const int m = static_cast<int>(K.rows());
  BoundedVector<MaxRows> mu;
  const Vector<N> dv = d;
  const Vector<N> f = -dv;
  // The problem as asked, for the certificate: min 0.5 |theta|^2 - d^T theta s.t. K theta >= 0.
  const BoundedVector<MaxRows> zero = internal::Zeros<BoundedVector<MaxRows>>(m);
  auto qp = internal::MakeQpView(internal::IdentityHessianFor<KMat>{}, f, K, zero, false);
  // Unit-norm rows (the same cone) so that the NNLS treats every constraint alike.
  BoundedVector<MaxRows> scale(m);
  for (int i = 0; i < m; ++i) {
    scale[i] = internal::InverseRowNorm(K.row(i));
    qp.row_norm[i] = scale[i] > 0.0 ? 1.0 / scale[i] : 0.0;
  }
  MatrixMax<N, Dynamic, KMat::MaxColsAtCompileTime, MaxRows> Et(K.cols(), m);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < Et.rows(); ++j) Et(j, i) = K(i, j) * scale[i];
  // The normal equations first (fast); if their answer fails the certificate, the QR path
  // (accurate for nearly parallel rows), warm-started from what the first found.
  QpInfo info;
  Vector<N> t;
  BoundedVector<MaxRows> lambda;
  for (int pass = 0; pass < 2; ++pass) {
    info = internal::NnlsSolve(Et, f, &mu, active, -1, internal::kDualTolerance, pass == 0);
    t = dv;
    t.noalias() += internal::Mul(Et, mu);
    lambda = mu.cwiseProduct(scale);
    if (info.status == QpStatus::kNumericalFailure) continue;
    info.status = internal::Certify(qp, info.status, active, &t, &lambda);
    if (info.status == QpStatus::kSolved) break;
  }
  *theta = t;
  if (multipliers != nullptr) *multipliers = lambda;
  return info;
}

}  // namespace cmc
