// bench/hs/hs_cmc.hpp: an hs::Problem as a cmc problem: one CMC (run-time sizes) whose
// equality functor stacks the `eq` expressions and whose inequality functor stacks the `ineq`
// expressions and the finite bounds (x_i - lb_i >= 0, ub_i - x_i >= 0), plus the objective as a
// scalar cost. Values go through the expression's templated evaluator; Jacobians are analytic
// (the expression's forward-mode gradient), through cmc's optional Jacobian() hook.
#pragma once

#include <utility>
#include <vector>

#include <cmc/cmc.hpp>

#include "hs_problem.hpp"

namespace hs {

// Rows: expressions first, then lower bounds (x_i - lb_i), then upper bounds (ub_i - x_i).
struct ExpressionRows {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = cmc::Dynamic;
  const std::vector<Expression>* expressions = nullptr;
  std::vector<std::pair<int, double>> lower, upper;
  int n = 0;

  int input_size() const { return n; }
  int output_size() const {
    return static_cast<int>(expressions->size() + lower.size() + upper.size());
  }

  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& x, cmc::Vector<cmc::Dynamic, T>& out) const {
    int k = 0;
    for (const Expression& e : *expressions) out[k++] = e.Evaluate(x.data());
    for (const auto& [i, b] : lower) out[k++] = x[i] - b;
    for (const auto& [i, b] : upper) out[k++] = b - x[i];
    return true;
  }

  bool Jacobian(const Eigen::VectorXd& x, Eigen::VectorXd& y, Eigen::MatrixXd& J) const {
    J.setZero(output_size(), n);
    Eigen::VectorXd grad;
    int k = 0;
    for (const Expression& e : *expressions) {
      e.EvaluateSecondOrder(x.data(), &y[k], &grad, nullptr);
      J.row(k++) = grad.transpose();
    }
    for (const auto& [i, b] : lower) {
      y[k] = x[i] - b;
      J(k++, i) = 1.0;
    }
    for (const auto& [i, b] : upper) {
      y[k] = b - x[i];
      J(k++, i) = -1.0;
    }
    return true;
  }
};

struct ObjectiveCost {
  static constexpr int kInputSize = cmc::Dynamic;
  static constexpr int kOutputSize = 1;
  const Expression* objective = nullptr;
  int n = 0;
  int input_size() const { return n; }

  template <class T>
  bool operator()(const cmc::Vector<cmc::Dynamic, T>& x, cmc::Vector<1, T>& f) const {
    f[0] = objective->Evaluate(x.data());
    return true;
  }
  bool Jacobian(const Eigen::VectorXd& x, cmc::Vector<1>& f, cmc::Matrix<1, cmc::Dynamic>& J) const {
    Eigen::VectorXd grad;
    objective->EvaluateSecondOrder(x.data(), &f[0], &grad, nullptr);
    J = grad.transpose();
    return true;
  }
};

using ProblemCmc = cmc::Cmc<cmc::Equalities<ExpressionRows>, cmc::Inequalities<ExpressionRows>>;

inline ProblemCmc MakeCmc(const Problem& p) {
  ExpressionRows eq;
  eq.expressions = &p.eq;
  eq.n = p.n;
  ExpressionRows in;
  in.expressions = &p.ineq;
  in.n = p.n;
  for (int i = 0; i < p.n; ++i) {
    if (std::isfinite(p.lb[i])) in.lower.emplace_back(i, p.lb[i]);
    if (std::isfinite(p.ub[i])) in.upper.emplace_back(i, p.ub[i]);
  }
  return ProblemCmc{cmc::Equalities{eq}, cmc::Inequalities{in}};
}

inline ObjectiveCost MakeCost(const Problem& p) { return ObjectiveCost{&p.objective, p.n}; }

}  // namespace hs
