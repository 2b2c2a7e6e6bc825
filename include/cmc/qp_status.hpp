// cmc/qp_status.hpp: what the small QP kernels of cmc (nnls.hpp, cone_projection.hpp,
// least_distance.hpp, qp.hpp) report.
//
//   cmc::QpInfo info = cmc::ProjectOntoCone(K, d, &theta, &active);
//   if (info.status != cmc::QpStatus::kSolved) std::puts(cmc::ToString(info.status));
//
// kSolved is a certificate, not a hope: the answer passed a KKT check of the problem as it was
// asked (see internal/kkt.hpp), with tolerances relative to the sizes of the data.
#pragma once

namespace cmc {

enum class QpStatus {
  kSolved,            // KKT conditions certified (relative tolerance 1e-10, internal/kkt.hpp)
  kInfeasible,        // the constraints have no common point, to round-off (Farkas certificate)
  kMaxIterations,     // iteration cap reached; the returned point is the last iterate
  kIndefinite,        // the Hessian is not (numerically) positive definite
  kNumericalFailure,  // non-finite data, or an answer that failed its KKT check
};

inline const char* ToString(QpStatus s) {
  switch (s) {
    case QpStatus::kSolved: return "solved";
    case QpStatus::kInfeasible: return "infeasible";
    case QpStatus::kMaxIterations: return "iteration cap reached";
    case QpStatus::kIndefinite: return "Hessian not positive definite";
    case QpStatus::kNumericalFailure: return "numerical failure";
  }
  return "unknown";
}

struct QpInfo {
  QpStatus status = QpStatus::kSolved;
  int iterations = 0;
};

}  // namespace cmc
