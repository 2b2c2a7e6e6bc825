// Peer solvers for hs_suite: NLopt SLSQP and (with CMC_HAVE_IPOPT) IPOPT. See hs_peers.hpp.
#include "hs_peers.hpp"

#include <nlopt.hpp>

#ifdef CMC_HAVE_IPOPT
#include <IpIpoptApplication.hpp>
#include <IpIpoptData.hpp>
#include <IpTNLP.hpp>
#endif

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <new>
#include <stdexcept>

namespace hs {
namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// Fills f / max_violation from the returned point so every peer is judged by the same code.
void Finish(const Problem& p, PeerResult& r) {
  r.f = p.objective.Evaluate(r.x.data());
  r.max_violation = MaxViolation(p, r.x.data());
}

// ---------------------------------------------------------------------------------------------
// NLopt SLSQP

struct SlsqpFunction {
  const Expression* expression;
  double sign;      // +1 for the objective and equalities; -1 turns g >= 0 into -g <= 0
  int* counter;     // objective evaluation count (null for constraints)
};

double SlsqpCallback(const std::vector<double>& x, std::vector<double>& grad, void* data) {
  const auto* fn = static_cast<const SlsqpFunction*>(data);
  if (fn->counter) ++*fn->counter;
  double value = 0.0;
  if (grad.empty()) {
    value = fn->expression->Evaluate(x.data());
  } else {
    // First-order mode of the second-order evaluator (null Hessian => no O(n^2) work).
    Eigen::VectorXd g;
    fn->expression->EvaluateSecondOrder(x.data(), &value, &g, nullptr);
    for (std::size_t i = 0; i < grad.size(); ++i) grad[i] = fn->sign * g[static_cast<Eigen::Index>(i)];
  }
  return fn->sign * value;
}

std::string NloptResultName(nlopt::result r) {
  switch (r) {
    case nlopt::SUCCESS: return "SUCCESS";
    case nlopt::STOPVAL_REACHED: return "STOPVAL_REACHED";
    case nlopt::FTOL_REACHED: return "FTOL_REACHED";
    case nlopt::XTOL_REACHED: return "XTOL_REACHED";
    case nlopt::MAXEVAL_REACHED: return "MAXEVAL_REACHED";
    case nlopt::MAXTIME_REACHED: return "MAXTIME_REACHED";
    case nlopt::FAILURE: return "FAILURE";
    case nlopt::INVALID_ARGS: return "INVALID_ARGS";
    case nlopt::OUT_OF_MEMORY: return "OUT_OF_MEMORY";
    case nlopt::ROUNDOFF_LIMITED: return "ROUNDOFF_LIMITED";
    case nlopt::FORCED_STOP: return "FORCED_STOP";
    default: return "UNKNOWN(" + std::to_string(static_cast<int>(r)) + ")";
  }
}

}  // namespace

PeerResult SolveWithSlsqp(const Problem& p) {
  constexpr double kEqualityTol = 1e-10;
  constexpr double kInequalityTol = 1e-10;
  constexpr int kMaxEval = 2000;

  PeerResult r;
  r.solver = "nlopt-slsqp";
  r.solver_success = false;
  r.iterations = 0;
  r.evaluations = 0;
  // NLopt rejects a start outside the bounds, so clip x0 first.
  r.x = p.x0;
  for (int i = 0; i < p.n; ++i) r.x[i] = std::min(std::max(r.x[i], p.lb[i]), p.ub[i]);

  int objective_evals = 0;
  // NLopt keeps raw pointers to these, so they must outlive optimize().
  SlsqpFunction objective{&p.objective, 1.0, &objective_evals};
  std::vector<SlsqpFunction> constraints;
  constraints.reserve(p.eq.size() + p.ineq.size());
  for (const Expression& e : p.eq) constraints.push_back({&e, 1.0, nullptr});
  for (const Expression& e : p.ineq) constraints.push_back({&e, -1.0, nullptr});

  const auto start = Clock::now();
  std::vector<double> x = r.x;
  try {
    nlopt::opt opt(nlopt::LD_SLSQP, static_cast<unsigned>(p.n));
    opt.set_lower_bounds(p.lb);
    opt.set_upper_bounds(p.ub);
    opt.set_min_objective(SlsqpCallback, &objective);
    for (std::size_t i = 0; i < constraints.size(); ++i) {
      if (i < p.eq.size()) opt.add_equality_constraint(SlsqpCallback, &constraints[i], kEqualityTol);
      else opt.add_inequality_constraint(SlsqpCallback, &constraints[i], kInequalityTol);
    }
    opt.set_xtol_rel(1e-10);
    opt.set_ftol_rel(1e-12);
    opt.set_maxeval(kMaxEval);
    double f = 0.0;
    const nlopt::result result = opt.optimize(x, f);
    r.status = NloptResultName(result);
    // MAXEVAL/MAXTIME are "positive" NLopt codes but not convergence.
    r.solver_success = result == nlopt::SUCCESS || result == nlopt::STOPVAL_REACHED ||
                       result == nlopt::FTOL_REACHED || result == nlopt::XTOL_REACHED;
  } catch (const nlopt::roundoff_limited&) {
    r.status = "ROUNDOFF_LIMITED";
  } catch (const nlopt::forced_stop&) {
    r.status = "FORCED_STOP";
  } catch (const std::invalid_argument& e) {
    r.status = std::string("INVALID_ARGS: ") + e.what();
  } catch (const std::bad_alloc&) {
    r.status = "OUT_OF_MEMORY";
  } catch (const std::runtime_error& e) {
    r.status = std::string("FAILURE: ") + e.what();
  } catch (const std::exception& e) {
    r.status = std::string("EXCEPTION: ") + e.what();
  } catch (...) {
    r.status = "EXCEPTION: unknown";
  }
  r.time_s = Seconds(start);
  // optimize() updates x in place, also when it throws (x is then its last/best point).
  if (static_cast<int>(x.size()) == p.n) r.x = x;
  r.evaluations = objective_evals;
  r.iterations = objective_evals;
  Finish(p, r);
  return r;
}

#ifdef CMC_HAVE_IPOPT

namespace {

using Ipopt::Index;
using Ipopt::Number;

// The problem as an IPOPT TNLP with dense Jacobian and dense lower-triangular Hessian (n <= 15).
class HsTnlp : public Ipopt::TNLP {
 public:
  explicit HsTnlp(const Problem& p) : p_(p), m_(static_cast<Index>(p.eq.size() + p.ineq.size())) {}

  const std::vector<double>& x() const { return x_; }
  Ipopt::SolverReturn status() const { return status_; }
  bool finalized() const { return finalized_; }
  int iterations() const { return iterations_; }
  int objective_evaluations() const { return objective_evals_; }

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override {
    n = p_.n;
    m = m_;
    nnz_jac_g = m_ * p_.n;
    nnz_h_lag = p_.n * (p_.n + 1) / 2;
    index_style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l,
                       Number* g_u) override {
    // IPOPT's default "no bound" magnitude is 1e19 (nlp_lower/upper_bound_inf).
    for (Index i = 0; i < n; ++i) {
      x_l[i] = std::isfinite(p_.lb[i]) ? p_.lb[i] : -1e19;
      x_u[i] = std::isfinite(p_.ub[i]) ? p_.ub[i] : 1e19;
    }
    const Index num_eq = static_cast<Index>(p_.eq.size());
    for (Index i = 0; i < m; ++i) {
      g_l[i] = 0.0;
      g_u[i] = i < num_eq ? 0.0 : 1e19;
    }
    return true;
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number*, Number*, Index,
                          bool init_lambda, Number*) override {
    if (!init_x || init_z || init_lambda) return false;  // we only have a primal start
    std::copy(p_.x0.begin(), p_.x0.begin() + n, x);
    return true;
  }

  bool eval_f(Index, const Number* x, bool, Number& obj_value) override {
    ++objective_evals_;
    obj_value = p_.objective.Evaluate(x);
    return std::isfinite(obj_value);  // false makes IPOPT cut the step back
  }

  bool eval_grad_f(Index n, const Number* x, bool, Number* grad_f) override {
    double value;
    p_.objective.EvaluateSecondOrder(x, &value, &g_, nullptr);
    std::copy(g_.data(), g_.data() + n, grad_f);
    return g_.allFinite();
  }

  bool eval_g(Index, const Number* x, bool, Index m, Number* g) override {
    for (Index i = 0; i < m; ++i) {
      g[i] = Constraint(i).Evaluate(x);
      if (!std::isfinite(g[i])) return false;
    }
    return true;
  }

  bool eval_jac_g(Index n, const Number* x, bool, Index m, Index, Index* iRow, Index* jCol,
                  Number* values) override {
    if (values == nullptr) {  // structure: dense, row-major
      for (Index i = 0, k = 0; i < m; ++i)
        for (Index j = 0; j < n; ++j, ++k) { iRow[k] = i; jCol[k] = j; }
      return true;
    }
    for (Index i = 0; i < m; ++i) {
      double value;
      Constraint(i).EvaluateSecondOrder(x, &value, &g_, nullptr);
      if (!g_.allFinite()) return false;
      std::copy(g_.data(), g_.data() + n, values + i * n);
    }
    return true;
  }

  bool eval_h(Index n, const Number* x, bool, Number obj_factor, Index m, const Number* lambda,
              bool, Index, Index* iRow, Index* jCol, Number* values) override {
    if (values == nullptr) {  // structure: dense lower triangle, row by row
      for (Index i = 0, k = 0; i < n; ++i)
        for (Index j = 0; j <= i; ++j, ++k) { iRow[k] = i; jCol[k] = j; }
      return true;
    }
    // Hessian of L = obj_factor * f + sum_i lambda_i * c_i (IPOPT's sign convention).
    double value;
    lagrangian_h_.setZero(n, n);
    if (obj_factor != 0.0) {
      p_.objective.EvaluateSecondOrder(x, &value, &g_, &h_);
      lagrangian_h_ += obj_factor * h_;
    }
    for (Index i = 0; i < m; ++i) {
      if (lambda[i] == 0.0) continue;
      Constraint(i).EvaluateSecondOrder(x, &value, &g_, &h_);
      lagrangian_h_ += lambda[i] * h_;
    }
    if (!lagrangian_h_.allFinite()) return false;
    for (Index i = 0, k = 0; i < n; ++i)
      for (Index j = 0; j <= i; ++j, ++k) values[k] = lagrangian_h_(i, j);
    return true;
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number,
                             Number, Number, Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations_ = iter;
    return true;
  }

  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number*,
                         const Number*, Index, const Number*, const Number*, Number,
                         const Ipopt::IpoptData* ip_data,
                         Ipopt::IpoptCalculatedQuantities*) override {
    finalized_ = true;
    status_ = status;
    x_.assign(x, x + n);
    if (ip_data) iterations_ = ip_data->iter_count();
  }

 private:
  const Expression& Constraint(Index i) const {
    const Index num_eq = static_cast<Index>(p_.eq.size());
    return i < num_eq ? p_.eq[i] : p_.ineq[i - num_eq];
  }

  const Problem& p_;
  const Index m_;
  Eigen::VectorXd g_;
  Eigen::MatrixXd h_, lagrangian_h_;
  std::vector<double> x_;
  Ipopt::SolverReturn status_ = Ipopt::UNASSIGNED;
  bool finalized_ = false;
  int iterations_ = 0;
  int objective_evals_ = 0;
};

std::string IpoptStatusName(Ipopt::ApplicationReturnStatus s) {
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
  return "UNKNOWN(" + std::to_string(static_cast<int>(s)) + ")";
}

}  // namespace

PeerResult SolveWithIpopt(const Problem& p) {
  PeerResult r;
  r.solver = "ipopt";
  r.solver_success = false;
  r.iterations = 0;
  r.evaluations = 0;
  r.x = p.x0;

  // Timed from creating the application, so IPOPT's set-up cost is part of its time.
  const auto start = Clock::now();
  try {
    auto* tnlp = new HsTnlp(p);  // owned by `nlp`; the raw pointer reads the results back
    Ipopt::SmartPtr<Ipopt::TNLP> nlp = tnlp;
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
    app->Options()->SetNumericValue("tol", 1e-10);
    // No bound relaxation: iterates stay strictly inside the bounds (HS110's log needs it) and
    // the returned x satisfies the bounds exactly.
    app->Options()->SetNumericValue("bound_relax_factor", 0.0);
    app->Options()->SetIntegerValue("print_level", 0);
    app->Options()->SetStringValue("sb", "yes");
    app->Options()->SetIntegerValue("max_iter", 3000);
    app->Options()->SetStringValue("hessian_approximation", "exact");
    // "" skips reading an ipopt.opt that may lie around in the working directory.
    Ipopt::ApplicationReturnStatus status = app->Initialize("");
    if (status == Ipopt::Solve_Succeeded) status = app->OptimizeTNLP(nlp);
    r.status = IpoptStatusName(status);
    r.solver_success =
        status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level;
    if (tnlp->finalized() && static_cast<int>(tnlp->x().size()) == p.n) r.x = tnlp->x();
    r.iterations = tnlp->iterations();
    r.evaluations = tnlp->objective_evaluations();
  } catch (const std::exception& e) {
    r.status = std::string("EXCEPTION: ") + e.what();
  } catch (...) {
    // Ipopt::IpoptException does not derive from std::exception.
    r.status = "EXCEPTION: unknown";
  }
  r.time_s = Seconds(start);
  Finish(p, r);
  return r;
}

bool IpoptAvailable() { return true; }

#else

bool IpoptAvailable() { return false; }

#endif  // CMC_HAVE_IPOPT

}  // namespace hs
