// The chain benchmark's problem (bench/chain/chain_problem.hpp): its counts against the formulas
// of docs/chain.md, the feasibility of its initial guess, its dynamics against the closed-form
// two-link arm, its factor Jacobians and second-order models against differences, and the rank
// of each knot's equality Jacobian, on small chains (2 links, 3 knots); and cmc's LM solving
// the (5, 10) chain to a stationary point (two solves, about a second).
#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include <Eigen/QR>
#include <catch2/catch.hpp>

#include <cmc/sparse/levenberg_marquardt.hpp>

#include "../bench/chain/chain_problem.hpp"

namespace {

chain::Chain SmallChain(int links = 2, int knots = 3) {
  chain::ChainOptions o;
  o.links = links;
  o.knots = knots;
  return chain::BuildChain(o);
}

// A point away from the static guess: at q = 0, qd = 0 many derivatives vanish and a wrong
// sign in a velocity term would go unseen.
Eigen::VectorXd Shaken(const cmc::Problem& p, unsigned seed, double scale) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Eigen::VectorXd x = p.initial_point();
  for (Eigen::Index i = 0; i < x.size(); ++i) x[i] += scale * u(rng);
  return x;
}

}  // namespace

TEST_CASE("chain: the counts match the formulas and each knot is one component") {
  for (const auto& lk : {std::pair<int, int>{2, 3}, {1, 2}, {4, 5}}) {
    const chain::Chain c = SmallChain(lk.first, lk.second);
    REQUIRE(c.error.empty());
    const chain::ChainCounts n = chain::MeasuredCounts(c.problem);
    const chain::ChainCounts e = chain::ExpectedCounts(lk.first, lk.second);
    CHECK(n.variables == e.variables);
    CHECK(n.equality_rows == e.equality_rows);
    CHECK(n.inequality_rows == e.inequality_rows);
    CHECK(n.cost_rows == e.cost_rows);
    CHECK(n.components == lk.second);
    CHECK(n.manifold_dimension == lk.first * (3L * lk.second - 2));
    CHECK(c.problem.free_variables().empty());
    // Component k holds exactly knot k's variables (collocation, a cost, joins nothing).
    for (int k = 0; k < lk.second; ++k) {
      const chain::KnotVariables& v = c.knots[static_cast<std::size_t>(k)];
      std::vector<int> ids;
      for (const auto* group : {&v.pose, &v.twist, &v.accel, &v.wrench_parent, &v.wrench_child}) {
        for (const auto& h : *group) ids.push_back(h.id());
      }
      for (const auto* group : {&v.q, &v.qd, &v.qdd, &v.tau}) {
        for (const auto& h : *group) ids.push_back(h.id());
      }
      std::sort(ids.begin(), ids.end());
      CHECK(c.problem.component(k).variables == ids);
    }
  }
}

TEST_CASE("chain: the initial guess is feasible to 1e-12 and strictly inside the limits") {
  const chain::Chain c = SmallChain();
  REQUIRE(c.error.empty());
  const Eigen::VectorXd x0 = c.problem.initial_point();
  CHECK(c.problem.MaxViolation(x0) <= 1e-12);
  cmc::ComponentEvaluation e;
  for (int k = 0; k < c.problem.num_components(); ++k) {
    REQUIRE(c.problem.EvaluateComponent(k, x0, &e, false) == cmc::EvalStatus::kOk);
    CHECK(e.h.lpNorm<Eigen::Infinity>() <= 1e-12);
    CHECK(e.g.minCoeff() > 1e-3);
  }
  // The guess is static: collocation and torque costs vanish, only the terminal cost remains.
  cmc::CostEvaluation costs;
  REQUIRE(c.problem.EvaluateCosts(x0, &costs, false) == cmc::EvalStatus::kOk);
  const Eigen::Vector2d tip = chain::TipPosition(c, x0, 2);
  CHECK(tip[0] == Approx(0.0).margin(1e-12));
  CHECK(tip[1] == Approx(-1.0).epsilon(1e-12));
  const double terminal = 0.5 * ((tip - Eigen::Vector2d(0.6, 0.2)) / 1e-2).squaredNorm();
  CHECK(costs.cost == Approx(terminal).epsilon(1e-12));
}

TEST_CASE("chain: inverse dynamics at a moving state satisfies every equality of a knot") {
  chain::Chain c = SmallChain(3, 3);
  REQUIRE(c.error.empty());
  const chain::KnotState s =
      chain::InverseDynamics(c.model, {0.4, -1.1, 0.7}, {1.5, -2.0, 0.3}, {-3.0, 0.5, 4.0});
  Eigen::VectorXd x = c.problem.initial_point();
  chain::WriteKnot(c, 1, s, &x);  // knot 1: no start-state rows
  cmc::ComponentEvaluation e;
  REQUIRE(c.problem.EvaluateComponent(1, x, &e, false) == cmc::EvalStatus::kOk);
  CHECK(e.h.lpNorm<Eigen::Infinity>() <= 1e-12);
  // This fast motion needs more torque than the limits allow: only inequality rows are violated.
  CHECK(e.g.minCoeff() < -0.1);
  CHECK(c.problem.MaxViolation(0, x) <= 1e-12);  // knot 0 untouched
  // The same state at knot 0 breaks its start-state rows (q = 0, qd = 0), worst |qd| = 2.
  chain::WriteKnot(c, 0, s, &x);
  REQUIRE(c.problem.EvaluateComponent(0, x, &e, false) == cmc::EvalStatus::kOk);
  CHECK(e.h.lpNorm<Eigen::Infinity>() == Approx(2.0).epsilon(1e-12));
}

TEST_CASE("chain: inverse dynamics equals the closed-form pendulum and two-link arm") {
  chain::ChainOptions o;
  o.links = 1;
  chain::ChainModel m = chain::MakeModel(o);
  {
    const double q = 0.7, qd = -1.3, qdd = 2.1;
    const chain::LinkInertia& b = m.link[1];
    const double theta = -0.5 * M_PI + q;  // q = 0 hangs down
    const double pivot = b.inertia + b.mass * b.length * b.length / 4.0;
    const double tau = pivot * qdd + b.mass * o.gravity * 0.5 * b.length * std::cos(theta);
    CHECK(chain::InverseDynamics(m, {q}, {qd}, {qdd}).tau[0] == Approx(tau).epsilon(1e-12));
  }
  // Two links: the textbook M(q) qdd + C(q, qd) + G(q) with absolute angle t1 of link 1.
  o.links = 2;
  m = chain::MakeModel(o);
  const double q1 = 0.4, q2 = -0.9, d1 = 0.8, d2 = -1.7, a1 = 1.1, a2 = 0.6;
  const double m1 = m.link[1].mass, m2 = m.link[2].mass, l1 = m.link[1].length;
  const double c1 = l1 / 2, c2 = m.link[2].length / 2, I1 = m.link[1].inertia;
  const double I2 = m.link[2].inertia, g = o.gravity, t1 = q1 - 0.5 * M_PI;
  const double M11 = m1 * c1 * c1 + I1 + m2 * (l1 * l1 + c2 * c2 + 2 * l1 * c2 * std::cos(q2)) + I2;
  const double M12 = m2 * (c2 * c2 + l1 * c2 * std::cos(q2)) + I2, M22 = m2 * c2 * c2 + I2;
  const double h = m2 * l1 * c2 * std::sin(q2);
  const double G1 = (m1 * c1 + m2 * l1) * g * std::cos(t1) + m2 * c2 * g * std::cos(t1 + q2);
  const double G2 = m2 * c2 * g * std::cos(t1 + q2);
  const chain::KnotState s = chain::InverseDynamics(m, {q1, q2}, {d1, d2}, {a1, a2});
  CHECK(s.tau[0] == Approx(M11 * a1 + M12 * a2 - h * (2 * d1 * d2 + d2 * d2) + G1).epsilon(1e-12));
  CHECK(s.tau[1] == Approx(M12 * a1 + M22 * a2 + h * d1 * d1 + G2).epsilon(1e-12));
}

TEST_CASE("chain: factor Jacobians match central differences") {
  const chain::Chain c = SmallChain();
  REQUIRE(c.error.empty());
  Eigen::VectorXd x = Shaken(c.problem, 7, 0.5);
  Eigen::VectorXd out, plus, minus;
  Eigen::MatrixXd J, unused;
  double worst = 0.0;
  for (int id = 0; id < c.problem.num_factors(); ++id) {
    REQUIRE(c.problem.EvaluateFactor(id, x, &out, &J) == cmc::EvalStatus::kOk);
    const std::vector<int> cols = chain::FactorColumns(c.problem, id);
    for (std::size_t j = 0; j < cols.size(); ++j) {
      const double x0 = x[cols[j]], step = 1e-6 * (1.0 + std::abs(x0));
      x[cols[j]] = x0 + step;
      c.problem.EvaluateFactor(id, x, &plus);
      x[cols[j]] = x0 - step;
      c.problem.EvaluateFactor(id, x, &minus);
      x[cols[j]] = x0;
      const Eigen::VectorXd fd = (plus - minus) / (2.0 * step);
      const double err = (fd - J.col(static_cast<Eigen::Index>(j))).lpNorm<Eigen::Infinity>() /
                         (1.0 + J.col(static_cast<Eigen::Index>(j)).lpNorm<Eigen::Infinity>());
      worst = std::max(worst, err);
    }
  }
  CHECK(worst < 1e-7);
}

TEST_CASE("chain: exact second derivatives match differences of the AD Jacobian") {
  const chain::Chain c = SmallChain();
  REQUIRE(c.error.empty());
  Eigen::VectorXd x = Shaken(c.problem, 11, 0.5);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double worst_h = 0.0, worst_j = 0.0, worst_symmetry = 0.0;
  int nonzero_hessians = 0;
  for (int id = 0; id < c.problem.num_factors(); ++id) {
    REQUIRE(c.hessians.Has(id));
    const cmc::FactorInfo& f = c.problem.factor(id);
    const int n = f.num_columns;
    std::vector<double> w(static_cast<std::size_t>(f.num_rows)), out(w.size());
    for (double& wi : w) wi = u(rng);
    std::vector<int> offsets;
    for (int v : f.variables) offsets.push_back(c.problem.variable_offset(v));
    std::vector<double> J(static_cast<std::size_t>(f.num_rows * n)), H(static_cast<std::size_t>(n * n));
    std::vector<double> Hd(H.size());
    REQUIRE(c.hessians.Evaluate(id, x.data(), offsets.data(), w.data(), out.data(), J.data(),
                                H.data()) == cmc::EvalStatus::kOk);
    REQUIRE(chain::DifferenceHessian(c.problem, id, &x, w.data(), Hd.data()));
    Eigen::VectorXd value;
    Eigen::MatrixXd Jad;
    c.problem.EvaluateFactor(id, x, &value, &Jad);
    const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
        Jn(J.data(), f.num_rows, n), Hn(H.data(), n, n), Hdn(Hd.data(), n, n);
    worst_j = std::max(worst_j, (Jn - Jad).lpNorm<Eigen::Infinity>());
    worst_h = std::max(worst_h, (Hn - Hdn).lpNorm<Eigen::Infinity>() / (1.0 + Hn.lpNorm<Eigen::Infinity>()));
    worst_symmetry = std::max(worst_symmetry, (Hn - Hn.transpose()).lpNorm<Eigen::Infinity>());
    if (Hn.lpNorm<Eigen::Infinity>() > 1e-3) ++nonzero_hessians;
  }
  CHECK(worst_j < 1e-12);
  CHECK(worst_h < 1e-6);
  CHECK(worst_symmetry == 0.0);
  // The kinematic and dynamic factors are nonlinear: the check compared real curvature.
  CHECK(nonzero_hessians > 20);
}

TEST_CASE("chain: each knot's equality Jacobian has full row rank") {
  const chain::Chain c = SmallChain();
  REQUIRE(c.error.empty());
  long dimension = 0;
  for (const Eigen::VectorXd& x : {Eigen::VectorXd(c.problem.initial_point()),
                                   Shaken(c.problem, 5, 1.0)}) {
    dimension = 0;
    cmc::ComponentEvaluation e;
    for (int k = 0; k < c.problem.num_components(); ++k) {
      REQUIRE(c.problem.EvaluateComponent(k, x, &e) == cmc::EvalStatus::kOk);
      const Eigen::MatrixXd Jt = Eigen::MatrixXd(e.J_h_x).transpose();
      Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(Jt);
      qr.setThreshold(1e-10);
      CHECK(qr.rank() == e.J_h_x.rows());
      dimension += e.J_h_x.cols() - qr.rank();
    }
    CHECK(dimension == chain::ExpectedCounts(2, 3).manifold_dimension);
  }
}

TEST_CASE("chain: split_by_scale makes every joint's q, qd, qdd tangent coordinates") {
  // K = 300: a short dt gives qdd a small scale (s = 5.7), within the pivot threshold.
  const chain::Chain c = SmallChain(5, 300);
  REQUIRE(c.error.empty());
  const cmc::Problem& p = c.problem;
  const Eigen::VectorXd x = p.initial_point();
  Eigen::VectorXd inv_scale;  // the LM's Jacobi scaling at x
  REQUIRE(cmc::sparse::LevenbergMarquardt::JacobiScaling(p, x, &inv_scale));
  // Knots 1..8 (knot 0's state is fixed by equalities): how many of the joints' q, qd, qdd
  // coordinates the split leaves basic.
  const auto basic_joint_coordinates = [&](bool split_by_scale) {
    int basic = 0;
    for (int k = 1; k <= 8; ++k) {
      cmc::sparse::ComponentFrame f;
      p.GatherComponent(k, inv_scale, &f.inv_scale);
      Eigen::VectorXd y;
      p.GatherComponent(k, x, &y);
      y.array() /= f.inv_scale.array();
      cmc::sparse::FrameOptions o;
      o.split_by_scale = split_by_scale;
      REQUIRE(cmc::IsUsable(cmc::sparse::Linearize(p, k, y, cmc::Tolerances{}, &f, o)));
      const cmc::Component& comp = p.component(k);
      std::vector<char> nonbasic(static_cast<std::size_t>(comp.ambient_size), 0);
      for (int i : f.reduction.nonbasic()) nonbasic[static_cast<std::size_t>(i)] = 1;
      const chain::KnotVariables& v = c.knots[static_cast<std::size_t>(k)];
      for (std::size_t j = 0; j < v.q.size(); ++j)
        for (const cmc::Variable<1>* var : {&v.q[j], &v.qd[j], &v.qdd[j]}) {
          const auto it = std::find(comp.variables.begin(), comp.variables.end(), var->id());
          REQUIRE(it != comp.variables.end());
          const int o2 = comp.variable_offsets[static_cast<std::size_t>(it - comp.variables.begin())];
          if (!nonbasic[static_cast<std::size_t>(o2)]) ++basic;
        }
    }
    return basic;
  };
  CHECK(basic_joint_coordinates(true) == 0);
  // Without it the Markowitz count keeps some qdd basic (three joints per knot, measured).
  CHECK(basic_joint_coordinates(false) > 0);
}

TEST_CASE("chain: cmc's LM reaches a stationary point of the (5, 10) chain through feasible iterates",
          "[sparse][lm]") {
  const chain::Chain c = SmallChain(5, 10);
  REQUIRE(c.error.empty());
  // cmc's settings on the chain benchmark (chain_trajectory --solver cmc): the Gauss-Newton
  // model, the graph retraction in the model's metric with the split by scale, the
  // second-order correction.
  const auto solve = [&](bool second_order_correction, Eigen::VectorXd* x, double* worst) {
    cmc::sparse::LevenbergMarquardt lm;
    lm.options.constraint_curvature = false;
    lm.options.max_iterations = 3000;
    lm.retraction.mutable_options().graph = true;
    lm.retraction.mutable_options().frame.split_by_scale = true;
    lm.model_metric = true;
    lm.second_order_correction = second_order_correction;
    lm.correct_accepted_steps = true;  // acts only with the correction
    *x = c.problem.initial_point();
    *worst = 0.0;
    return lm.Solve(c.problem, x, [&](const cmc::IterationSummary&, const Eigen::VectorXd& xi) {
      *worst = std::max(*worst, c.problem.MaxViolation(xi));
    });
  };
  Eigen::VectorXd x, x_plain;
  double worst = 0.0, worst_plain = 0.0;
  const cmc::Summary s = solve(true, &x, &worst);
  INFO(s.BriefReport());
  CHECK(s.termination == cmc::TerminationType::kConvergence);
  CHECK(s.gradient_norm <= s.gradient_tolerance);
  CHECK(worst <= 1e-9);
  CHECK(c.problem.MaxViolation(x) <= 1e-9);
  CHECK(s.final_cost < 0.1 * s.initial_cost);
  CHECK(s.corrected_steps > 0);  // accepted steps replaced by their correction (21, measured)
  // The correction acts here: without it the path differs (measured on 2026-12-24: the same
  // settings without it reach a higher minimum, 0.0431 against 0.0328).
  const cmc::Summary plain = solve(false, &x_plain, &worst_plain);
  CHECK(worst_plain <= 1e-9);
  CHECK((x_plain - x).norm() > 1e-6);
  CHECK(s.final_cost < plain.final_cost);
}
