// cmc/least_distance.hpp: least-distance programming (LDP), u = argmin |u|^2 s.t. G u >= b, the
// form every strictly convex QP of cmc is brought to (qp.hpp). Any scale: the answer for (G, s b)
// is s times the answer for (G, b), and scaling a row of (G, b) changes nothing.
//
//   cmc::Vector<2> u;
//   cmc::FlagList<3> active;                    // warm start in, active rows out
//   cmc::QpInfo info = cmc::SolveLeastDistance(G, b, &u, &active);
//   // kSolved: u certified; kInfeasible: no u satisfies G u >= b (to round-off)
//
// Method (Lawson & Hanson 1974, ch. 23): the dual NNLS  min |E mu - e_{p+1}|, mu >= 0  with
// E = [G^T; b^T] gives u = -r_G / r_{p+1} from its residual r = E mu - e_{p+1}, and r = 0 proves
// infeasibility (G^T mu = 0, b^T mu = 1: Farkas). Round-off needs the data normalized first:
// rows of G to unit norm, b divided by its largest positive entry (none positive: u = 0 is the
// answer), then each column of E to unit norm. Then |r| = 1 / sqrt(1 + |u|^2) compares with the
// round-off of E mu - e_{p+1}, about eps (1 + sum_j mu_j), and infeasibility is |r| below a
// small multiple of that, independent of how large b is. The answer is then certified on (G, b)
// as given (internal/kkt.hpp) and polished on the active rows when the dual fell short.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Core>

#include "cmc/internal/kkt.hpp"
#include "cmc/nnls.hpp"
#include "cmc/qp_status.hpp"
#include "cmc/types.hpp"

namespace cmc {
namespace internal {

// |r| below this many round-offs of E mu - e_{p+1} means r = 0: the constraints are inconsistent,
// by a margin of about 1 / sum(mu) in units of the unit rows; kInfeasible needs that margin above
// kMinInfeasibility (10 times the tolerance of a solution's certificate).
inline constexpr double kInfeasibleRoundoffs = 64.0;
inline constexpr double kMinInfeasibility = 1e-9;

// z = argmin |E_P z_P - f| on the flagged columns by a fresh Householder QR (backward stable:
// its residual is at round-off level when f is in their span). Used to decide a near-zero dual
// residual, which the normal equations of NnlsGram would leave at cond^2 eps.
template <class EMat, class FVec, class ZVec, class Mask>
void LeastSquaresOnColumns(const EMat& E, const FVec& f, const Mask& on, ZVec* z) {
  constexpr int R = EMat::RowsAtCompileTime;
  constexpr int MaxC = EMat::MaxColsAtCompileTime;
  NnlsQr<R, MaxC> qr;
  qr.Reset(E, f);
  for (int j = 0; j < E.cols(); ++j)
    if (on[j]) qr.Add(j);
  qr.Solve(z);
}

// The LDP through its dual, before any certificate: *u and *lambda (u = G^T lambda) on kSolved
// and kMaxIterations, zero otherwise. `active` is the NNLS warm start and passive set.
template <class GMat, class BVec, class UVec, class Mask, class LVec>
QpInfo LeastDistanceDual(const GMat& G, const BVec& b, UVec* u, Mask* active, LVec* lambda) {
  constexpr int P = GMat::ColsAtCompileTime;
  constexpr int MaxP = GMat::MaxColsAtCompileTime;
  constexpr int MaxM = GMat::MaxRowsAtCompileTime;
  const int p = static_cast<int>(G.cols());
  const int m = static_cast<int>(G.rows());
  QpInfo info;
  internal::SetZero(u, p);
  internal::SetZero(lambda, m);
  if (active->size() != m) internal::SetConstant(active, m, false);
  if (!internal::AllFinite(G) || !internal::AllFinite(b)) {
    info.status = QpStatus::kNumericalFailure;
    return info;
  }
  // Unit rows; beta = the largest normalized right-hand side.
  BoundedVector<MaxM> scale(m);
  double beta = 0.0;
  for (int i = 0; i < m; ++i) {
    scale[i] = InverseRowNorm(G.row(i));
    if (scale[i] > 0.0) {
      beta = std::max(beta, b[i] * scale[i]);
    } else if (b[i] > 0.0) {  // 0 >= b_i > 0
      info.status = QpStatus::kInfeasible;
      return info;
    }
  }
  if (!(beta > 0.0)) {  // G 0 >= b: u = 0
    internal::SetConstant(active, m, false);
    return info;
  }
  using EMat = MatrixMax<SizeAdd(P, 1), Dynamic, SizeAdd(MaxP, 1), MaxM>;
  EMat E(p + 1, m);
  for (int i = 0; i < m; ++i) {
    if (scale[i] == 0.0) {  // a zero row with b_i <= 0 holds everywhere: a column that never enters
      internal::SetZero(E.col(i));
      continue;
    }
    for (int j = 0; j < p; ++j) E(j, i) = G(i, j) * scale[i];
    E(p, i) = b[i] * scale[i] / beta;
    const double c = InverseRowNorm(E.col(i).transpose());
    E.col(i) *= c;
    scale[i] *= c;
  }
  if (!internal::AllFinite(E)) {
    info.status = QpStatus::kNumericalFailure;
    return info;
  }
  Vector<SizeAdd(P, 1)> f = Vector<SizeAdd(P, 1)>::Zero(p + 1);
  f[p] = 1.0;
  BoundedVector<MaxM> mu;
  info = Nnls(E, f, &mu, active, -1, kDualTolerance);
  if (info.status == QpStatus::kNumericalFailure) return info;
  Vector<SizeAdd(P, 1)> r = f;
  r.noalias() = internal::Mul(E, mu) - f;
  // |r| = 1 / sqrt(1 + |u|^2) when feasible, 0 when not. Near zero, recompute mu on the passive
  // set by QR (backward stable) before deciding, whichever factorization the NNLS ended on; kept
  // (round-off negatives set to 0) only if its residual is smaller.
  if (internal::Norm(r) <= 1e-6 * (1.0 + mu.sum())) {
    BoundedVector<MaxM> z;
    LeastSquaresOnColumns(E, f, *active, &z);
    z = z.cwiseMax(0.0);
    Vector<SizeAdd(P, 1)> rz = f;
    rz.noalias() = internal::Mul(E, z) - f;
    if (internal::Norm(rz) < internal::Norm(r)) {
      mu = z;
      r = rz;
    }
  }
  const double total = mu.sum();  // unit columns: the scale of the round-off of E mu
  const double roundoff = std::numeric_limits<double>::epsilon() * (1.0 + total);
  if (internal::Norm(r) <= kInfeasibleRoundoffs * std::sqrt(static_cast<double>(p + 1)) * roundoff) {
    // r = 0 to round-off: mu is a Farkas vector, so every u violates some unit row by about
    // 1 / sum(mu) or more. Claim infeasibility only when that margin is well above what the
    // certificate of a solution tolerates; below it the problem is feasible or not by round-off.
    info.status =
        total <= 1.0 / kMinInfeasibility ? QpStatus::kInfeasible : QpStatus::kNumericalFailure;
    return info;
  }
  const double rp = -r[p];  // = |r|^2 > 0 in exact arithmetic
  if (!(rp > 0.0)) {
    info.status = QpStatus::kNumericalFailure;
    return info;
  }
  const double factor = beta / rp;
  for (int j = 0; j < p; ++j) (*u)[j] = factor * r[j];
  for (int i = 0; i < m; ++i) (*lambda)[i] = factor * mu[i] * scale[i];
  return info;
}

// The fallback when the dual's answer x could not be certified (a gradient large against H makes
// the dual's polytope tiny and far away; see PrimalActiveSet): a feasible point, then the primal
// active-set method from there. kInfeasible when finding the point proves the rows inconsistent;
// on anything but kSolved the arguments are left as they were.
template <class Qp, class Mask, class XVec, class LVec>
QpStatus PrimalFallback(const Qp& qp, Mask* working, XVec* x, LVec* lambda) {
  constexpr int MaxM = LVec::MaxRowsAtCompileTime;
  const int m = qp.rows();
  const XVec zero = internal::Zeros<XVec>(x->size());
  XVec xf = *x;
  LVec lf = internal::Zeros<LVec>(m);
  Mask w = *working;
  // The feasible start: x itself if it passes the certificate's row test, else the point of
  // A x >= b nearest to 0 (an LDP on the data as given: the shift b - A x would round the
  // description of a small polytope near x), else the one nearest to x.
  const auto feasible = [&](const XVec& y) {
    for (int i = 0; i < m; ++i)
      if (internal::RowDot(qp.A, i, y) - qp.b[i] <
          -kKktTolerance * (qp.row_norm[i] * internal::Norm(y) + std::abs(qp.b[i])))
        return false;
    return true;
  };
  if (!feasible(xf)) {
    QpStatus phase = QpStatus::kNumericalFailure;
    const int starts = x->isZero(0.0) ? 1 : 2;
    for (int from = 0; from < starts && phase != QpStatus::kSolved; ++from) {
      const XVec origin = from == 0 ? zero : *x;
      BoundedVector<MaxM> shifted = qp.b;
      if (from == 1) shifted.noalias() -= internal::Mul(qp.A, origin);
      XVec v;
      LVec mu;
      w = *working;
      phase = LeastDistanceDual(qp.A, shifted, &v, &w, &mu).status;
      if (phase == QpStatus::kInfeasible) return QpStatus::kInfeasible;
      if (phase != QpStatus::kSolved && phase != QpStatus::kMaxIterations) continue;
      auto ldp = MakeQpView(decltype(qp.H){}, zero, qp.A, shifted, false);  // H = I
      ldp.row_norm = qp.row_norm;
      phase = Certify(ldp, phase, &w, &v, &mu);
      xf = origin + v;
    }
    if (phase != QpStatus::kSolved) return QpStatus::kNumericalFailure;
  }
  if (!PrimalActiveSet(qp, &w, &xf, &lf)) return QpStatus::kNumericalFailure;
  if (!KktHolds(qp, xf, lf) && !PolishActiveSet(qp, &w, &xf, &lf))
    return QpStatus::kNumericalFailure;
  *x = xf;
  *lambda = lf;
  *working = w;
  return QpStatus::kSolved;
}

}  // namespace internal

/// Least-distance program: u = argmin |u|^2 s.t. G u >= b. Returns kInfeasible when no u
/// satisfies the constraints (to round-off). `active` (size rows(G)) is the warm start on entry
/// and the rows with positive multipliers on exit. `lambda` (optional) receives the multipliers
/// (>= 0, u = G^T lambda). kSolved certifies the KKT conditions on (G, b) as given, each to 1e-10
/// of the sizes of its terms (internal::KktHolds); on kNumericalFailure u is the uncertified
/// dual answer (zero when the data are not finite).
template <class GMat, class BVec, class UVec, class Mask>
QpInfo SolveLeastDistance(const GMat& G, const BVec& b, UVec* u, Mask* active,
                          BoundedVector<GMat::MaxRowsAtCompileTime>* lambda = nullptr) {
  constexpr int P = GMat::ColsAtCompileTime;
  constexpr int MaxM = GMat::MaxRowsAtCompileTime;
  Vector<P> uv;
  BoundedVector<MaxM> lam;
  QpInfo info = internal::LeastDistanceDual(G, b, &uv, active, &lam);
  if (info.status == QpStatus::kSolved || info.status == QpStatus::kMaxIterations) {
    const Vector<P> zero = internal::Zeros<Vector<P>>(G.cols());
    const auto qp = internal::MakeQpView(internal::IdentityHessianFor<GMat>{}, zero, G, b);
    info.status = internal::Certify(qp, info.status, active, &uv, &lam);
    if (info.status != QpStatus::kSolved) {
      const QpStatus fallback = internal::PrimalFallback(qp, active, &uv, &lam);
      if (fallback != QpStatus::kNumericalFailure) info.status = fallback;
    }
  }
  *u = uv;
  if (lambda != nullptr) *lambda = lam;
  return info;
}

}  // namespace cmc
