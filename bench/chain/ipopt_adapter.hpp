// bench/chain/ipopt_adapter.hpp: IPOPT as the peer on a finalized cmc::Problem.
// The variables are the problem's flat point; the constraints are every equality row (= 0) and
// every inequality row (>= 0), component by component, with the sparse Jacobians the Problem
// assembles from its factors; the objective is sum_k 0.5 |r_k / sigma_k|^2 over the cost factors,
// with its gradient. The Lagrangian Hessian is exact: per factor a dense block over its own
// columns (the pattern is the union of those blocks), the Gauss-Newton part J_r^T J_r of each
// cost plus the second derivatives of every constraint and residual from forward-over-forward
// AD (factor_hessians.hpp). A factor without a second-order model falls back to central
// differences of its AD Jacobian; SolveWithIpopt reports how many factors did.
//
//   chain::Chain c = chain::BuildChain(options);
//   chain::IpoptSettings s;                                      // tol 1e-8, exact Hessian
//   chain::IpoptRun run = chain::SolveWithIpopt(c.problem, &c.hessians,
//                                               c.problem.initial_point(), s);
//   std::printf("%s in %d iterations, cost %g\n", run.status.c_str(), run.iterations, run.cost);
//
// Benchmark only: this header includes IPOPT's, and nothing under include/cmc includes it.
#pragma once

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdint>
#include <exception>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <IpDenseVector.hpp>
#include <IpIpoptApplication.hpp>
#include <IpIpoptData.hpp>
#include <IpIteratesVector.hpp>
#include <IpTNLP.hpp>

#include "cmc/problem.hpp"
#include "factor_hessians.hpp"

namespace chain {

struct IpoptSettings {
  double tol = 1e-8;
  int max_iter = 3000;
  double max_cpu_time = 1e6;       // s
  int print_level = 0;             // IPOPT's own log (5 is its default verbosity)
  std::string linear_solver = "mumps";  // what Debian's coinor-libipopt links (MUMPS 5.5)
  std::string mu_strategy = "adaptive";
  // Any other IPOPT option as text, e.g. {"derivative_test", "second-order"} (the adapter's
  // own check of its Jacobian and Hessian assembly).
  std::vector<std::pair<std::string, std::string>> string_options;
};

struct IpoptRun {
  std::string status = "not run";  // IPOPT's ApplicationReturnStatus, by name
  bool success = false;            // Solve_Succeeded or Solved_To_Acceptable_Level
  int iterations = 0;
  double time_s = 0.0;             // wall time: TNLP set-up (patterns) + OptimizeTNLP
  double cpu_time_s = 0.0;         // process CPU time over the same span (a loaded machine
                                   // stretches wall time; IPOPT here is single-threaded)
  double cost = 0.0;               // the objective at the returned x (recomputed by cmc)
  double max_violation = 0.0;      // Problem::MaxViolation at the returned x, problem units
  double max_iterate_inf_pr = 0.0; // max over iterations of IPOPT's own inf_pr
  // max over the iterates of the regular phase of Problem::MaxViolation (problem units), read
  // from IPOPT's current x in the intermediate callback; the callback's time is not in time_s.
  double max_iterate_violation = 0.0;
  double callback_time_s = 0.0;
  int checked_iterates = 0;
  int restoration_iterations = 0;
  int difference_hessian_factors = 0;  // factors whose Hessian came from differences
  long jacobian_nonzeros = 0, hessian_nonzeros = 0;
  Eigen::VectorXd x;
};

inline const char* IpoptStatusName(Ipopt::ApplicationReturnStatus s) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return "Solve_Succeeded";
    case Ipopt::Solved_To_Acceptable_Level: return "Solved_To_Acceptable_Level";
    case Ipopt::Infeasible_Problem_Detected: return "Infeasible_Problem_Detected";
    case Ipopt::Search_Direction_Becomes_Too_Small: return "Search_Direction_Becomes_Too_Small";
    case Ipopt::Diverging_Iterates: return "Diverging_Iterates";
    case Ipopt::User_Requested_Stop: return "User_Requested_Stop";
    case Ipopt::Feasible_Point_Found: return "Feasible_Point_Found";
    case Ipopt::Maximum_Iterations_Exceeded: return "Maximum_Iterations_Exceeded";
    case Ipopt::Restoration_Failed: return "Restoration_Failed";
    case Ipopt::Error_In_Step_Computation: return "Error_In_Step_Computation";
    case Ipopt::Maximum_CpuTime_Exceeded: return "Maximum_CpuTime_Exceeded";
    case Ipopt::Not_Enough_Degrees_Of_Freedom: return "Not_Enough_Degrees_Of_Freedom";
    case Ipopt::Invalid_Problem_Definition: return "Invalid_Problem_Definition";
    case Ipopt::Invalid_Option: return "Invalid_Option";
    case Ipopt::Invalid_Number_Detected: return "Invalid_Number_Detected";
    case Ipopt::Unrecoverable_Exception: return "Unrecoverable_Exception";
    case Ipopt::NonIpopt_Exception_Thrown: return "NonIpopt_Exception_Thrown";
    case Ipopt::Insufficient_Memory: return "Insufficient_Memory";
    case Ipopt::Internal_Error: return "Internal_Error";
  }
  return "Unknown";
}

/// The TNLP. Built once per solve; every pattern and scatter map is computed in the
/// constructor, so the eval_* callbacks only write values.
class ProblemTnlp : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  /// `hessians` may be nullptr (every factor then uses differences). The problem must be
  /// finalized and outlive the TNLP.
  ProblemTnlp(const cmc::Problem& p, const FactorHessians* hessians, const Eigen::VectorXd& x0)
      : p_(p), h_(hessians), x0_(x0), n_(p.ambient_size()) {
    const int C = p.num_components();
    evals_.resize(static_cast<std::size_t>(C));
    // Constraints: component by component, its equality rows, then its inequality rows.
    int row = 0;
    long nnz = 0;
    for (int c = 0; c < C; ++c) {
      const cmc::Component& comp = p.component(c);
      row_h_.push_back(row);
      row += comp.num_equalities;
      row_g_.push_back(row);
      row += comp.num_inequalities;
      std::vector<int> to_global(static_cast<std::size_t>(comp.ambient_size));
      for (std::size_t i = 0; i < comp.variables.size(); ++i) {
        const int v = comp.variables[i];
        for (int j = 0; j < p.variable_size(v); ++j) {
          to_global[static_cast<std::size_t>(comp.variable_offsets[i] + j)] = p.variable_offset(v) + j;
        }
      }
      // The first evaluation writes the CSR pattern, fixed from then on (problem.md).
      cmc::ComponentEvaluation& e = evals_[static_cast<std::size_t>(c)];
      status_ok_ = status_ok_ && p.EvaluateComponent(c, x0_, &e, true) == cmc::EvalStatus::kOk;
      for (const auto* J : {&e.J_h_x, &e.J_g_x}) {
        const int base = J == &e.J_h_x ? row_h_.back() : row_g_.back();
        for (int r = 0; r < J->rows(); ++r) {
          for (int k = J->outerIndexPtr()[r]; k < J->outerIndexPtr()[r + 1]; ++k) {
            jac_row_.push_back(base + r);
            jac_col_.push_back(to_global[static_cast<std::size_t>(J->innerIndexPtr()[k])]);
          }
        }
      }
      nnz += comp.num_nonzeros_h + comp.num_nonzeros_g;
    }
    m_ = row;
    (void)nnz;

    // Hessian: the union of every factor's dense lower triangle over its own columns.
    const int F = p.num_factors();
    col_start_.assign(static_cast<std::size_t>(F) + 1, 0);
    block_start_.assign(static_cast<std::size_t>(F) + 1, 0);
    std::vector<std::int64_t> keys;
    for (int f = 0; f < F; ++f) {
      const std::vector<int> cols = FactorColumns(p, f);
      cols_.insert(cols_.end(), cols.begin(), cols.end());
      col_start_[static_cast<std::size_t>(f) + 1] = static_cast<int>(cols_.size());
      const cmc::FactorInfo& info = p.factor(f);
      for (std::size_t k = 0; k < info.variables.size(); ++k) {
        offsets_.push_back(p.variable_offset(info.variables[k]));
      }
      block_start_[static_cast<std::size_t>(f) + 1] = static_cast<int>(offsets_.size());
      for (std::size_t a = 0; a < cols.size(); ++a) {
        for (std::size_t b = 0; b <= a; ++b) keys.push_back(Key(cols[a], cols[b]));
      }
      if (h_ == nullptr || !h_->Has(f)) ++difference_factors_;
      max_cols_ = std::max(max_cols_, static_cast<int>(cols.size()));
      max_rows_ = std::max(max_rows_, info.num_rows);
    }
    std::vector<std::int64_t> unique = keys;
    std::sort(unique.begin(), unique.end());
    unique.erase(std::unique(unique.begin(), unique.end()), unique.end());
    for (std::int64_t k : unique) {
      hess_row_.push_back(static_cast<Index>(k / n_));
      hess_col_.push_back(static_cast<Index>(k % n_));
    }
    hess_pos_.reserve(keys.size());
    for (std::int64_t k : keys) {
      hess_pos_.push_back(static_cast<int>(std::lower_bound(unique.begin(), unique.end(), k) -
                                           unique.begin()));
    }
    scratch_x_ = x0_;
  }

  bool setup_ok() const { return status_ok_; }
  int difference_hessian_factors() const { return difference_factors_; }
  long jacobian_nonzeros() const { return static_cast<long>(jac_row_.size()); }
  long hessian_nonzeros() const { return static_cast<long>(hess_row_.size()); }
  int iterations() const { return iterations_; }
  double max_inf_pr() const { return max_inf_pr_; }
  int restoration_iterations() const { return restoration_iterations_; }
  const Eigen::VectorXd& solution() const { return x_final_; }
  bool finalized() const { return finalized_; }

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = n_;
    m = m_;
    nnz_jac_g = static_cast<Index>(jac_row_.size());
    nnz_h_lag = static_cast<Index>(hess_row_.size());
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index, Number* g_l,
                       Number* g_u) override {
    // No variable bounds; magnitudes past nlp_{lower,upper}_bound_inf (1e19) mean "none".
    std::fill(x_l, x_l + n, -2e19);
    std::fill(x_u, x_u + n, 2e19);
    for (std::size_t c = 0; c < evals_.size(); ++c) {
      const cmc::Component& comp = p_.component(static_cast<int>(c));
      std::fill(g_l + row_h_[c], g_l + row_h_[c] + comp.num_equalities, 0.0);
      std::fill(g_u + row_h_[c], g_u + row_h_[c] + comp.num_equalities, 0.0);
      std::fill(g_l + row_g_[c], g_l + row_g_[c] + comp.num_inequalities, 0.0);
      std::fill(g_u + row_g_[c], g_u + row_g_[c] + comp.num_inequalities, 2e19);
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number*, Number*, Index,
                          bool init_lambda, Number*) override {
    if (!init_x || init_z || init_lambda) return false;  // a primal start only
    std::copy(x0_.data(), x0_.data() + n, x);
    return true;
  }

  bool eval_f(Index n, const Number* x, bool, Number& obj_value) override {
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    if (p_.EvaluateCosts(xm, &costs_, false) != cmc::EvalStatus::kOk) return false;
    obj_value = costs_.cost;
    return true;
  }

  bool eval_grad_f(Index n, const Number* x, bool, Number* grad_f) override {
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    if (p_.EvaluateCosts(xm, &costs_, true) != cmc::EvalStatus::kOk) return false;
    std::fill(grad_f, grad_f + n, 0.0);
    for (int k = 0; k < costs_.num_costs(); ++k) {
      const int f = p_.costs()[static_cast<std::size_t>(k)].factor;
      const auto J = costs_.Jacobian(k);
      const auto r = costs_.Residual(k);
      const int* cols = cols_.data() + col_start_[static_cast<std::size_t>(f)];
      for (int j = 0; j < J.cols(); ++j) grad_f[cols[j]] += J.col(j).dot(r);
    }
    return true;
  }

  bool eval_g(Index n, const Number* x, bool, Index, Number* g) override {
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    for (std::size_t c = 0; c < evals_.size(); ++c) {
      cmc::ComponentEvaluation& e = evals_[c];
      if (p_.EvaluateComponent(static_cast<int>(c), xm, &e, false) != cmc::EvalStatus::kOk) {
        return false;
      }
      std::copy(e.h.data(), e.h.data() + e.h.size(), g + row_h_[c]);
      std::copy(e.g.data(), e.g.data() + e.g.size(), g + row_g_[c]);
    }
    return true;
  }

  bool eval_jac_g(Index n, const Number* x, bool, Index, Index, Index* iRow, Index* jCol,
                  Number* values) override {
    if (values == nullptr) {
      std::copy(jac_row_.begin(), jac_row_.end(), iRow);
      std::copy(jac_col_.begin(), jac_col_.end(), jCol);
      return true;
    }
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    Number* out = values;
    for (std::size_t c = 0; c < evals_.size(); ++c) {
      cmc::ComponentEvaluation& e = evals_[c];
      if (p_.EvaluateComponent(static_cast<int>(c), xm, &e, true) != cmc::EvalStatus::kOk) {
        return false;
      }
      out = std::copy(e.J_h_x.valuePtr(), e.J_h_x.valuePtr() + e.J_h_x.nonZeros(), out);
      out = std::copy(e.J_g_x.valuePtr(), e.J_g_x.valuePtr() + e.J_g_x.nonZeros(), out);
    }
    return true;
  }

  // Hessian of L = obj_factor * f + sum_i lambda_i c_i (IPOPT's convention).
  bool eval_h(Index n, const Number* x, bool, Number obj_factor, Index, const Number* lambda,
              bool, Index, Index* iRow, Index* jCol, Number* values) override {
    if (values == nullptr) {
      std::copy(hess_row_.begin(), hess_row_.end(), iRow);
      std::copy(hess_col_.begin(), hess_col_.end(), jCol);
      return true;
    }
    const Eigen::Map<const Eigen::VectorXd> xm(x, n);
    std::fill(values, values + hess_row_.size(), 0.0);
    if (p_.EvaluateCosts(xm, &costs_, true) != cmc::EvalStatus::kOk) return false;
    std::vector<double>& w = w_;
    std::vector<double>& out = out_;
    std::vector<double>& H = H_;
    w.resize(static_cast<std::size_t>(max_rows_));
    out.resize(static_cast<std::size_t>(max_rows_));
    H.resize(static_cast<std::size_t>(max_cols_) * static_cast<std::size_t>(max_cols_));
    std::size_t pos = 0;  // into hess_pos_, factor by factor
    bool scratch_holds_x = false;
    for (int f = 0; f < p_.num_factors(); ++f) {
      const cmc::FactorInfo& info = p_.factor(f);
      const int S = info.num_columns;
      bool zero = true;
      if (info.kind == cmc::FactorKind::kCost) {
        // d2 (0.5 |r / s|^2) = (J/s)^T (J/s) + sum_i (r_i / s^2) d2 r_i.
        const auto r = costs_.Residual(info.cost_index);  // whitened: r / s
        for (int i = 0; i < info.num_rows; ++i) {
          w[static_cast<std::size_t>(i)] = obj_factor * r[i] / info.sigma;
          zero = zero && w[static_cast<std::size_t>(i)] == 0.0;
        }
      } else {
        const int base = (info.kind == cmc::FactorKind::kEquality ? row_h_ : row_g_)
                             [static_cast<std::size_t>(info.component)] +
                         info.row_offset;
        for (int i = 0; i < info.num_rows; ++i) {
          w[static_cast<std::size_t>(i)] = lambda[base + i];
          zero = zero && lambda[base + i] == 0.0;
        }
      }
      if (!zero) {
        bool ok;
        if (h_ != nullptr && h_->Has(f)) {
          ok = h_->Evaluate(f, x, offsets_.data() + block_start_[static_cast<std::size_t>(f)],
                            w.data(), out.data(), nullptr, H.data()) == cmc::EvalStatus::kOk;
        } else {
          if (!scratch_holds_x) {  // once per call: DifferenceHessian restores what it moves
            std::copy(x, x + n, scratch_x_.data());
            scratch_holds_x = true;
          }
          ok = DifferenceHessian(p_, f, &scratch_x_, w.data(), H.data());
        }
        if (!ok) return false;
        for (int a = 0; a < S; ++a) {
          for (int b = 0; b <= a; ++b) values[hess_pos_[pos++]] += H[static_cast<std::size_t>(a * S + b)];
        }
      } else {
        pos += static_cast<std::size_t>(S * (S + 1) / 2);
      }
      if (info.kind == cmc::FactorKind::kCost) {  // the Gauss-Newton part
        const auto J = costs_.Jacobian(info.cost_index);
        std::size_t q = pos - static_cast<std::size_t>(S * (S + 1) / 2);
        for (int a = 0; a < S; ++a) {
          for (int b = 0; b <= a; ++b) values[hess_pos_[q++]] += obj_factor * J.col(a).dot(J.col(b));
        }
      }
    }
    return true;
  }

  bool intermediate_callback(Ipopt::AlgorithmMode mode, Index iter, Number, Number inf_pr,
                             Number, Number, Number, Number, Number, Number, Index,
                             const Ipopt::IpoptData* ip_data,
                             Ipopt::IpoptCalculatedQuantities*) override {
    const auto start = std::chrono::steady_clock::now();
    iterations_ = iter;
    max_inf_pr_ = std::max(max_inf_pr_, inf_pr);
    if (mode == Ipopt::RestorationPhaseMode) ++restoration_iterations_;
    // IPOPT's inf_pr is its own measure (slack form, after its scaling). The violation in the
    // problem's units, cmc's measure, needs the iterate: with no variable bounds and no fixed
    // variables IPOPT's internal x is the TNLP's x, a DenseVector (in the restoration phase it
    // is a compound vector, and those iterates are skipped).
    if (mode == Ipopt::RegularMode && ip_data != nullptr && Ipopt::IsValid(ip_data->curr())) {
      const auto* x = dynamic_cast<const Ipopt::DenseVector*>(Ipopt::GetRawPtr(ip_data->curr()->x()));
      if (x != nullptr && x->Dim() == n_) {
        if (x->IsHomogeneous()) {
          scratch_x_.setConstant(x->Scalar());
        } else {
          std::copy(x->Values(), x->Values() + n_, scratch_x_.data());
        }
        max_iterate_violation_ = std::max(max_iterate_violation_, p_.MaxViolation(scratch_x_));
        ++checked_iterates_;
      }
    }
    callback_time_ += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return true;
  }
  double max_iterate_violation() const { return max_iterate_violation_; }
  int checked_iterates() const { return checked_iterates_; }
  double callback_time() const { return callback_time_; }

  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number*,
                         const Number*, Index, const Number*, const Number*, Number,
                         const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) override {
    x_final_ = Eigen::Map<const Eigen::VectorXd>(x, n);
    finalized_ = true;
  }

 private:
  std::int64_t Key(int a, int b) const {  // lower triangle: row >= column
    return static_cast<std::int64_t>(std::max(a, b)) * n_ + std::min(a, b);
  }

  const cmc::Problem& p_;
  const FactorHessians* h_;
  Eigen::VectorXd x0_;
  int n_ = 0, m_ = 0;
  bool status_ok_ = true;
  std::vector<cmc::ComponentEvaluation> evals_;  // one per component (problem.md: keep one each)
  cmc::CostEvaluation costs_;
  std::vector<int> row_h_, row_g_;
  std::vector<Index> jac_row_, jac_col_, hess_row_, hess_col_;
  std::vector<int> cols_, col_start_, offsets_, block_start_, hess_pos_;
  int max_cols_ = 1, max_rows_ = 1, difference_factors_ = 0;
  std::vector<double> w_, out_, H_;
  Eigen::VectorXd scratch_x_;
  int iterations_ = 0, restoration_iterations_ = 0;
  double max_inf_pr_ = 0.0, max_iterate_violation_ = 0.0, callback_time_ = 0.0;
  int checked_iterates_ = 0;
  Eigen::VectorXd x_final_;
  bool finalized_ = false;
};

/// One IPOPT solve of `p` from x0. Never throws: IPOPT's exceptions become the status.
inline IpoptRun SolveWithIpopt(const cmc::Problem& p, const FactorHessians* hessians,
                               const Eigen::VectorXd& x0, const IpoptSettings& s) {
  IpoptRun run;
  run.x = x0;
  if (!p.finalized() || x0.size() != p.ambient_size()) {
    run.status = "bad problem (not finalized, or x0 of the wrong size)";
    return run;
  }
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  const std::clock_t cpu_start = std::clock();
  try {
    auto* tnlp = new ProblemTnlp(p, hessians, x0);  // owned by `nlp`
    Ipopt::SmartPtr<Ipopt::TNLP> nlp = tnlp;
    run.difference_hessian_factors = tnlp->difference_hessian_factors();
    run.jacobian_nonzeros = tnlp->jacobian_nonzeros();
    run.hessian_nonzeros = tnlp->hessian_nonzeros();
    if (!tnlp->setup_ok()) {
      run.status = "a factor failed at x0";
      return run;
    }
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
    app->Options()->SetNumericValue("tol", s.tol);
    app->Options()->SetStringValue("hessian_approximation", "exact");
    app->Options()->SetStringValue("mu_strategy", s.mu_strategy);
    app->Options()->SetStringValue("linear_solver", s.linear_solver);
    app->Options()->SetIntegerValue("max_iter", s.max_iter);
    app->Options()->SetNumericValue("max_cpu_time", s.max_cpu_time);
    app->Options()->SetIntegerValue("print_level", s.print_level);
    app->Options()->SetStringValue("sb", "yes");
    for (const auto& o : s.string_options) app->Options()->SetStringValue(o.first, o.second);
    Ipopt::ApplicationReturnStatus status = app->Initialize("");  // "": no ipopt.opt file
    if (status == Ipopt::Solve_Succeeded) status = app->OptimizeTNLP(nlp);
    run.status = IpoptStatusName(status);
    run.success = status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level;
    if (tnlp->finalized()) run.x = tnlp->solution();
    run.iterations = tnlp->iterations();
    run.max_iterate_inf_pr = tnlp->max_inf_pr();
    run.restoration_iterations = tnlp->restoration_iterations();
    run.max_iterate_violation = tnlp->max_iterate_violation();
    run.checked_iterates = tnlp->checked_iterates();
    run.callback_time_s = tnlp->callback_time();
  } catch (const std::exception& e) {
    run.status = std::string("exception: ") + e.what();
  } catch (...) {
    run.status = "exception (IPOPT)";  // Ipopt::IpoptException is not a std::exception
  }
  run.time_s = std::chrono::duration<double>(Clock::now() - start).count() - run.callback_time_s;
  run.cpu_time_s =
      static_cast<double>(std::clock() - cpu_start) / CLOCKS_PER_SEC - run.callback_time_s;
  cmc::CostEvaluation costs;
  run.cost = p.EvaluateCosts(run.x, &costs, false) == cmc::EvalStatus::kOk
                 ? costs.cost
                 : std::numeric_limits<double>::infinity();
  run.max_violation = p.MaxViolation(run.x);
  return run;
}

}  // namespace chain
