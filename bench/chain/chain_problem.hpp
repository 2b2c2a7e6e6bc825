// bench/chain/chain_problem.hpp: the scalable benchmark, a planar chain of L
// links in maximal coordinates over K knots, written on cmc::Problem in the quadruped's own
// form (quadruped-spec.md section 2, in the plane): per knot, link poses, twists and twist
// accelerations, joint angles, velocities, accelerations and torques, joint wrenches on both
// sides, and the per-knot equalities that tie them (forward kinematics, twist and acceleration
// propagation, Newton-Euler, wrench equivalence, torque). Joint and torque limits are
// inequalities. Trapezoidal collocation, torque and terminal (reach) terms are least-squares
// costs, so each knot is its own constraint-connected component. The model, the task and the
// counts are in docs/chain.md.
//
//   chain::ChainOptions options;
//   options.links = 5;
//   options.knots = 10;
//   chain::Chain c = chain::BuildChain(options);      // finalized; c.error says why if not
//   const Eigen::VectorXd x0 = c.problem.initial_point();
//   c.problem.MaxViolation(x0);                        // ~1e-16: every knot is a static pose
//   chain::ChainCounts n = chain::MeasuredCounts(c.problem);   // == ExpectedCounts(5, 10)
//
// Benchmark code: it uses the library (cmc/problem.hpp) and is not part of it. The functors are
// templates on the scalar, so cmc's Jets (first derivatives) and the nested Jets of
// factor_hessians.hpp (second derivatives, for IPOPT) both go through the same code.
#pragma once

#include <cmath>
#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cmc/problem.hpp"
#include "factor_hessians.hpp"

namespace chain {

// ------------------------------------------------------------------------------ options, model

/// Everything that defines one benchmark instance. Defaults are the ones docs/chain.md reports.
struct ChainOptions {
  int links = 5;                 // L moving links (the base link 0 is fixed to the world)
  int knots = 10;                // K >= 2
  double total_length = 1.0;     // m, shared equally by the links (uniform rods)
  double total_mass = 1.0;       // kg, likewise
  double duration = 2.0;         // s, fixed: dt = duration / (K - 1)
  double gravity = 9.81;         // m/s^2, along -y
  double joint_limit = 2.0;      // rad: |q_j| <= joint_limit for every joint
  // Torque limit of joint j = ratio * the torque that holds its outboard chain straight and
  // horizontal against gravity. Below 1 the chain cannot simply lift itself: it must bend or
  // swing, so some limits are active at the optimum.
  double torque_limit_ratio = 0.5;
  double target_x = 0.6, target_y = 0.2;  // m: where the tip should be at the last knot
  double sigma_collocation = 1e-3;        // rad and rad/s: trapezoidal defects
  double sigma_torque = 1.0;              // N m sqrt(s): the torque cost approximates the
                                          // integral of |tau|^2 dt (per-knot sigma / sqrt(dt))
  double sigma_tip = 1e-2;                // m: terminal tip position
  double sigma_final_velocity = 1e-1;     // rad/s: terminal joint velocities
};

/// Where joint j sits: its origin (dx, dy) and rest angle phi in the parent's COM frame, and
/// the child's half length (the child's COM is `half` along the child's x axis from the joint).
/// The child-from-parent transform is T_pc(q) = Trans(dx, dy) Rot(phi + q) Trans(half, 0).
struct JointGeometry {
  double dx = 0.0, dy = 0.0, phi = 0.0, half = 0.0;
};

struct LinkInertia {
  double mass = 0.0, inertia = 0.0, length = 0.0;  // inertia about the COM (rod: m l^2 / 12)
};

/// Joint j (0-based) connects link j (parent) and link j + 1 (child); link 0 is the base.
struct ChainModel {
  int links = 0, knots = 0;
  double dt = 0.0, gravity = 0.0;
  std::vector<LinkInertia> link;     // L + 1 entries; link[0] (the base) has no dynamics
  std::vector<JointGeometry> joint;  // L entries
  std::vector<double> q_min, q_max, tau_max;  // L entries each
};

inline ChainModel MakeModel(const ChainOptions& o) {
  ChainModel m;
  m.links = o.links;
  m.knots = o.knots;
  m.dt = o.knots > 1 ? o.duration / (o.knots - 1) : 0.0;
  m.gravity = o.gravity;
  const double l = o.total_length / o.links, mass = o.total_mass / o.links;
  m.link.assign(static_cast<std::size_t>(o.links) + 1, LinkInertia{mass, mass * l * l / 12.0, l});
  m.link[0] = LinkInertia{0.0, 0.0, 0.0};
  for (int j = 0; j < o.links; ++j) {
    JointGeometry g;
    g.half = 0.5 * l;
    if (j == 0) {
      g.phi = -0.5 * M_PI;  // the base joint at the world origin; q = 0 hangs straight down
    } else {
      g.dx = 0.5 * l;  // the parent's distal end
    }
    m.joint.push_back(g);
    // Holding torque of the straight horizontal outboard chain: sum of m_i g (COM distance).
    double hold = 0.0;
    for (int i = j + 1; i <= o.links; ++i) hold += mass * o.gravity * ((i - j - 1) * l + 0.5 * l);
    m.tau_max.push_back(o.torque_limit_ratio * hold);
    m.q_min.push_back(-o.joint_limit);
    m.q_max.push_back(o.joint_limit);
  }
  return m;
}

// ------------------------------------------------------------------------------ planar algebra
// Pose (x, y, theta) of a COM frame in the world; twist (omega, v_x, v_y), twist acceleration
// (alpha, a_x, a_y) and wrench (tau, f_x, f_y) in the link's own COM frame, as GTDynamics orders
// them (angular first). Written out in scalars so that every Jet type, nested ones included,
// goes through plain +, -, * with double constants.

/// The parent-from-child inverse T_cp(q) = T_pc(q)^-1: R_cp = [c s; -s c] (c, s of phi + q) and
/// t_cp = -R_cp (dx, dy) - (half, 0).
template <class T>
struct ChildFromParent {
  T c, s, tx, ty;
};

template <class T>
ChildFromParent<T> MakeChildFromParent(const JointGeometry& j, const T& q) {
  using std::cos;
  using std::sin;
  const T a = q + j.phi;
  ChildFromParent<T> t{cos(a), sin(a), T(0.0), T(0.0)};
  t.tx = -(t.c * j.dx + t.s * j.dy) - j.half;
  t.ty = t.s * j.dx - t.c * j.dy;
  return t;
}

/// Ad_T (omega, v) = (omega, R v + omega (t_y, -t_x)): a twist of the parent in the child frame.
template <class T, class In>
void Adjoint(const ChildFromParent<T>& t, const In& xi, T* out) {
  out[0] = xi[0];
  out[1] = t.c * xi[1] + t.s * xi[2] + xi[0] * t.ty;
  out[2] = -t.s * xi[1] + t.c * xi[2] - xi[0] * t.tx;
}

/// Ad_T^T (tau, f) = (tau + t_y f_x - t_x f_y, R^T f): a child-frame wrench in the parent frame.
template <class T, class In>
void AdjointTranspose(const ChildFromParent<T>& t, const In& F, T* out) {
  out[0] = F[0] + t.ty * F[1] - t.tx * F[2];
  out[1] = t.c * F[1] - t.s * F[2];
  out[2] = t.s * F[1] + t.c * F[2];
}

// ------------------------------------------------------------------------------ equality factors
// Signs as in quadruped-spec.md section 2 (E1 ... E6); S_j = (1, 0, half) is joint j's screw in
// the child's COM frame (a rotation about the child's proximal end, (-half, 0)).

/// E1, forward kinematics: T_C = T_P T_pc(q). Angles are plain reals (never wrapped), so the
/// residual is (p_P + R(theta_P) t_pc(q) - p_C, theta_P + phi + q - theta_C): the zero set of
/// Log(T_C^-1 T_P T_pc) and its first-order equal, smooth everywhere (no atan2, no Log).
struct PoseKinematics {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 1>;
  JointGeometry j;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& P, const cmc::Vector<3, T>& C, const cmc::Vector<1, T>& q,
                  cmc::Vector<3, T>& r) const {
    using std::cos;
    using std::sin;
    const T a = q[0] + j.phi;
    const T tpx = cos(a) * j.half + j.dx, tpy = sin(a) * j.half + j.dy;  // t_pc(q)
    const T cp = cos(P[2]), sp = sin(P[2]);
    r[0] = P[0] + cp * tpx - sp * tpy - C[0];
    r[1] = P[1] + sp * tpx + cp * tpy - C[1];
    r[2] = P[2] + a - C[2];
    return true;
  }
};

/// E2: Ad_{T_cp(q)} V_P + S qd - V_C.
struct TwistPropagation {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 1, 1>;
  JointGeometry j;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& VP, const cmc::Vector<3, T>& VC,
                  const cmc::Vector<1, T>& q, const cmc::Vector<1, T>& qd,
                  cmc::Vector<3, T>& r) const {
    T ad[3];
    Adjoint(MakeChildFromParent(j, q[0]), VP, ad);
    r[0] = ad[0] + qd[0] - VC[0];
    r[1] = ad[1] - VC[1];
    r[2] = ad[2] + qd[0] * j.half - VC[2];
    return true;
  }
};

/// E3: Ad_{T_cp(q)} A_P + ad_{V_C}(S qd) + S qdd - A_C, with the planar bracket
/// ad_V(xi) = (0, omega_V J v_xi - omega_xi J v_V), J = [0 -1; 1 0].
struct AccelPropagation {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 3, 1, 1, 1>;
  JointGeometry j;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& AP, const cmc::Vector<3, T>& AC,
                  const cmc::Vector<3, T>& VC, const cmc::Vector<1, T>& q,
                  const cmc::Vector<1, T>& qd, const cmc::Vector<1, T>& qdd,
                  cmc::Vector<3, T>& r) const {
    T ad[3];
    Adjoint(MakeChildFromParent(j, q[0]), AP, ad);
    r[0] = ad[0] + qdd[0] - AC[0];
    r[1] = ad[1] + qd[0] * VC[2] - VC[0] * qd[0] * j.half - AC[1];
    r[2] = ad[2] - qd[0] * VC[1] + qdd[0] * j.half - AC[2];
    return true;
  }
};

/// E5: F_P + Ad_{T_cp(q)}^T F_C (the joint's wrench on the parent balances that on the child).
struct WrenchEquivalence {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 1>;
  JointGeometry j;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& FP, const cmc::Vector<3, T>& FC,
                  const cmc::Vector<1, T>& q, cmc::Vector<3, T>& r) const {
    T w[3];
    AdjointTranspose(MakeChildFromParent(j, q[0]), FC, w);
    for (int i = 0; i < 3; ++i) r[i] = FP[i] + w[i];
    return true;
  }
};

/// E6: S^T F_C - tau (the moment of the child-side wrench about the joint).
struct JointTorque {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 1>;
  double half = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& FC, const cmc::Vector<1, T>& tau,
                  cmc::Vector<1, T>& r) const {
    r[0] = FC[0] + FC[2] * half - tau[0];
    return true;
  }
};

/// The planar Newton-Euler terms of one link, shared by the two factor shapes below:
/// ad_V^T G V - G A + (0, m R^T g), G = diag(I, m, m), g = (0, -gravity) in the world.
/// (ad_V^T G V = (0, m omega v_y, -m omega v_x): the planar Coriolis term.)
template <class T>
void NewtonEulerTerms(const LinkInertia& b, double gravity, const cmc::Vector<3, T>& pose,
                      const cmc::Vector<3, T>& V, const cmc::Vector<3, T>& A,
                      cmc::Vector<3, T>& r) {
  using std::cos;
  using std::sin;
  const T c = cos(pose[2]), s = sin(pose[2]);
  r[0] = -(A[0] * b.inertia);
  r[1] = V[0] * V[2] * b.mass - A[1] * b.mass - s * (b.mass * gravity);
  r[2] = -(V[0] * V[1] * b.mass) - A[2] * b.mass - c * (b.mass * gravity);
}

/// E4 for a link with an outboard joint: terms + F_in (child side of its own joint) + F_out
/// (parent side of the next joint) = 0.
struct NewtonEuler {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 3, 3, 3>;
  LinkInertia b;
  double gravity = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& pose, const cmc::Vector<3, T>& V,
                  const cmc::Vector<3, T>& A, const cmc::Vector<3, T>& Fin,
                  const cmc::Vector<3, T>& Fout, cmc::Vector<3, T>& r) const {
    NewtonEulerTerms(b, gravity, pose, V, A, r);
    for (int i = 0; i < 3; ++i) r[i] = r[i] + Fin[i] + Fout[i];
    return true;
  }
};

/// E4 for the last link (no outboard joint).
struct NewtonEulerTip {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<3, 3, 3, 3>;
  LinkInertia b;
  double gravity = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& pose, const cmc::Vector<3, T>& V,
                  const cmc::Vector<3, T>& A, const cmc::Vector<3, T>& Fin,
                  cmc::Vector<3, T>& r) const {
    NewtonEulerTerms(b, gravity, pose, V, A, r);
    for (int i = 0; i < 3; ++i) r[i] = r[i] + Fin[i];
    return true;
  }
};

/// x - target: the fixed base (pose, twist, acceleration) and the knot-0 joint state.
template <int N>
struct FixedValue {
  static constexpr int kInputSize = N, kOutputSize = N;
  cmc::Vector<N> target = cmc::Vector<N>::Zero();
  template <class T>
  bool operator()(const cmc::Vector<N, T>& x, cmc::Vector<N, T>& r) const {
    for (int i = 0; i < N; ++i) r[i] = x[i] - target[i];
    return true;
  }
};

// ------------------------------------------------------------------------------ inequalities

/// (x - lo, hi - x) >= 0: a joint-angle or torque limit.
struct Bounds {
  static constexpr int kInputSize = 1, kOutputSize = 2;
  double lo = 0.0, hi = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& x, cmc::Vector<2, T>& g) const {
    g[0] = x[0] - lo;
    g[1] = -x[0] + hi;
    return true;
  }
};

// ------------------------------------------------------------------------------ costs

/// Trapezoidal collocation between knots k and k + 1: a_{k+1} - a_k - dt/2 (b_k + b_{k+1}),
/// for (a, b) = (q, qd) and (qd, qdd).
struct Trapezoid {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<1, 1, 1, 1>;
  double dt = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& a0, const cmc::Vector<1, T>& a1,
                  const cmc::Vector<1, T>& b0, const cmc::Vector<1, T>& b1,
                  cmc::Vector<1, T>& r) const {
    r[0] = a1[0] - a0[0] - (b0[0] + b1[0]) * (0.5 * dt);
    return true;
  }
};

/// r = x: the torque cost and the terminal joint velocities.
struct ScalarValue {
  static constexpr int kInputSize = 1, kOutputSize = 1;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& x, cmc::Vector<1, T>& r) const {
    r[0] = x[0];
    return true;
  }
};

/// Tip of the last link (its distal end, `half` along its x axis) minus the target.
struct TipTarget {
  static constexpr int kInputSize = 3, kOutputSize = 2;
  double half = 0.0, x = 0.0, y = 0.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& pose, cmc::Vector<2, T>& r) const {
    using std::cos;
    using std::sin;
    r[0] = pose[0] + cos(pose[2]) * half - x;
    r[1] = pose[1] + sin(pose[2]) * half - y;
    return true;
  }
};

// ------------------------------------------------------------------------------ knots

/// The handles of one knot. Links 0..L ([0] is the base), joints 0..L-1.
struct KnotVariables {
  std::vector<cmc::Variable<3>> pose, twist, accel;
  std::vector<cmc::Variable<1>> q, qd, qdd, tau;
  // F_{P(j),j}: the joint's wrench on its parent, in the parent's COM frame; F_{C(j),j}: on its
  // child, in the child's frame (quadruped-spec.md keeps both, so this does too).
  std::vector<cmc::Variable<3>> wrench_parent, wrench_child;
};

/// Values of one knot, same layout as KnotVariables.
struct KnotState {
  std::vector<Eigen::Vector3d> pose, twist, accel;
  std::vector<double> q, qd, qdd, tau;
  std::vector<Eigen::Vector3d> wrench_parent, wrench_child;
};

/// Closed-form forward kinematics and inverse dynamics (a planar recursive Newton-Euler pass in
/// maximal coordinates): from (q, qd, qdd) the poses, twists and accelerations outward, then the
/// wrenches and torques inward, with the same scalar formulas as the factors, so every
/// equality of the knot holds to round-off (the base at the identity, at rest).
inline KnotState InverseDynamics(const ChainModel& m, const std::vector<double>& q,
                                 const std::vector<double>& qd, const std::vector<double>& qdd) {
  const std::size_t L = static_cast<std::size_t>(m.links);
  KnotState s;
  s.pose.assign(L + 1, Eigen::Vector3d::Zero());
  s.twist.assign(L + 1, Eigen::Vector3d::Zero());
  s.accel.assign(L + 1, Eigen::Vector3d::Zero());
  s.q = q;
  s.qd = qd;
  s.qdd = qdd;
  s.tau.assign(L, 0.0);
  s.wrench_parent.assign(L, Eigen::Vector3d::Zero());
  s.wrench_child.assign(L, Eigen::Vector3d::Zero());
  for (std::size_t j = 0; j < L; ++j) {
    const JointGeometry& g = m.joint[j];
    const Eigen::Vector3d& P = s.pose[j];
    const double a = q[j] + g.phi;
    const double tpx = std::cos(a) * g.half + g.dx, tpy = std::sin(a) * g.half + g.dy;
    const double cp = std::cos(P[2]), sp = std::sin(P[2]);
    s.pose[j + 1] = Eigen::Vector3d(P[0] + cp * tpx - sp * tpy, P[1] + sp * tpx + cp * tpy,
                                    P[2] + a);
    const ChildFromParent<double> t = MakeChildFromParent(g, q[j]);
    double ad[3];
    Adjoint(t, s.twist[j], ad);
    Eigen::Vector3d& V = s.twist[j + 1];
    V = Eigen::Vector3d(ad[0] + qd[j], ad[1], ad[2] + qd[j] * g.half);
    Adjoint(t, s.accel[j], ad);
    s.accel[j + 1] = Eigen::Vector3d(ad[0] + qdd[j],
                                     ad[1] + qd[j] * V[2] - V[0] * qd[j] * g.half,
                                     ad[2] - qd[j] * V[1] + qdd[j] * g.half);
  }
  for (std::size_t i = L; i >= 1; --i) {  // link i, its own joint i - 1
    cmc::Vector<3> terms;
    NewtonEulerTerms(m.link[i], m.gravity, cmc::Vector<3>(s.pose[i]), cmc::Vector<3>(s.twist[i]),
                     cmc::Vector<3>(s.accel[i]), terms);
    if (i < L) terms += s.wrench_parent[i];
    const std::size_t j = i - 1;
    s.wrench_child[j] = -terms;
    const Eigen::Vector3d& F = s.wrench_child[j];
    s.tau[j] = F[0] + F[2] * m.joint[j].half;
    double w[3];
    AdjointTranspose(MakeChildFromParent(m.joint[j], q[j]), F, w);
    s.wrench_parent[j] = -Eigen::Vector3d(w[0], w[1], w[2]);
  }
  return s;
}

// ------------------------------------------------------------------------------ the problem

/// Scalar counts of a chain instance (the `problem` object of the JSON).
struct ChainCounts {
  long variables = 0, equality_rows = 0, inequality_rows = 0, components = 0;
  long manifold_dimension = 0;  // variables - equality_rows (the equality Jacobian has full rank)
  long cost_rows = 0;
};

inline bool operator==(const ChainCounts& a, const ChainCounts& b) {
  return a.variables == b.variables && a.equality_rows == b.equality_rows &&
         a.inequality_rows == b.inequality_rows && a.components == b.components &&
         a.manifold_dimension == b.manifold_dimension && a.cost_rows == b.cost_rows;
}

/// The formulas of docs/chain.md. Per knot: 9 (L + 1) + 10 L variables, 9 + 16 L equality rows
/// (+ 2 L at knot 0), 4 L inequality rows; manifold dimension 3 L per knot, L at knot 0.
inline ChainCounts ExpectedCounts(int links, int knots) {
  const long L = links, K = knots;
  ChainCounts n;
  n.variables = K * (19 * L + 9);
  n.equality_rows = K * (16 * L + 9) + 2 * L;
  n.inequality_rows = K * 4 * L;
  n.components = K;
  n.manifold_dimension = n.variables - n.equality_rows;  // = L (3 K - 2)
  n.cost_rows = 2 * L * (K - 1) + L * K + 2 + L;
  return n;
}

/// The same, read from a finalized problem.
inline ChainCounts MeasuredCounts(const cmc::Problem& p) {
  ChainCounts n;
  n.variables = p.ambient_size();
  n.components = p.num_components();
  for (int c = 0; c < p.num_components(); ++c) {
    n.equality_rows += p.component(c).num_equalities;
    n.inequality_rows += p.component(c).num_inequalities;
  }
  n.manifold_dimension = n.variables - n.equality_rows;
  n.cost_rows = p.num_cost_rows();
  return n;
}

/// A built chain: the problem (finalized when `error` is empty), the Hessian models of its
/// factors (for IPOPT), the model and every knot's handles.
struct Chain {
  ChainOptions options;
  ChainModel model;
  cmc::Problem problem;
  FactorHessians hessians;
  std::vector<KnotVariables> knots;
  std::vector<double> q_start;  // the knot-0 joint angles (and the static pose of the guess)
  std::string error;            // empty when the problem was built and finalized
};

/// Builds and finalizes the chain. Variables are added knot by knot, so component k is knot k.
/// The initial guess holds every knot at the static hanging pose q = 0 (qd = qdd = 0, wrenches
/// and torques from InverseDynamics): feasible for every equality and strictly inside every
/// limit, while the collocation costs are zero and only the terminal cost is not.
inline Chain BuildChain(const ChainOptions& o) {
  Chain c;
  c.options = o;
  if (o.links < 1 || o.knots < 2) {
    c.error = "need links >= 1 and knots >= 2";
    return c;
  }
  c.model = MakeModel(o);
  const ChainModel& m = c.model;
  cmc::Problem& p = c.problem;
  FactorHessians* h = &c.hessians;
  const std::size_t L = static_cast<std::size_t>(o.links);
  c.q_start.assign(L, 0.0);
  const std::vector<double> zero(L, 0.0);
  const KnotState guess = InverseDynamics(m, c.q_start, zero, zero);

  c.knots.resize(static_cast<std::size_t>(o.knots));
  for (int k = 0; k < o.knots; ++k) {
    KnotVariables& v = c.knots[static_cast<std::size_t>(k)];
    for (std::size_t i = 0; i <= L; ++i) {
      v.pose.push_back(p.AddVariable<3>(guess.pose[i]));
      v.twist.push_back(p.AddVariable<3>(guess.twist[i]));
      v.accel.push_back(p.AddVariable<3>(guess.accel[i]));
    }
    for (std::size_t j = 0; j < L; ++j) {
      v.q.push_back(p.AddVariable<1>(cmc::Vector<1>(guess.q[j])));
      v.qd.push_back(p.AddVariable<1>(cmc::Vector<1>(guess.qd[j])));
      v.qdd.push_back(p.AddVariable<1>(cmc::Vector<1>(guess.qdd[j])));
      v.tau.push_back(p.AddVariable<1>(cmc::Vector<1>(guess.tau[j])));
      v.wrench_parent.push_back(p.AddVariable<3>(guess.wrench_parent[j]));
      v.wrench_child.push_back(p.AddVariable<3>(guess.wrench_child[j]));
    }

    // The fixed base link (GTDynamics' priors on a fixed link: pose, twist, acceleration).
    AddEquality(&p, h, FixedValue<3>{}, v.pose[0]);
    AddEquality(&p, h, FixedValue<3>{}, v.twist[0]);
    AddEquality(&p, h, FixedValue<3>{}, v.accel[0]);
    for (std::size_t j = 0; j < L; ++j) {
      const JointGeometry& g = m.joint[j];
      AddEquality(&p, h, PoseKinematics{g}, v.pose[j], v.pose[j + 1], v.q[j]);
      AddEquality(&p, h, TwistPropagation{g}, v.twist[j], v.twist[j + 1], v.q[j], v.qd[j]);
      AddEquality(&p, h, AccelPropagation{g}, v.accel[j], v.accel[j + 1], v.twist[j + 1], v.q[j],
                  v.qd[j], v.qdd[j]);
      AddEquality(&p, h, WrenchEquivalence{g}, v.wrench_parent[j], v.wrench_child[j], v.q[j]);
      AddEquality(&p, h, JointTorque{g.half}, v.wrench_child[j], v.tau[j]);
    }
    for (std::size_t i = 1; i <= L; ++i) {  // link i: its joint i - 1, and joint i outboard
      if (i < L) {
        AddEquality(&p, h, NewtonEuler{m.link[i], m.gravity}, v.pose[i], v.twist[i], v.accel[i],
                    v.wrench_child[i - 1], v.wrench_parent[i]);
      } else {
        AddEquality(&p, h, NewtonEulerTip{m.link[i], m.gravity}, v.pose[i], v.twist[i],
                    v.accel[i], v.wrench_child[i - 1]);
      }
    }
    if (k == 0) {  // the start state (the quadruped's knot-0 state constraints)
      for (std::size_t j = 0; j < L; ++j) {
        FixedValue<1> q0;
        q0.target[0] = c.q_start[j];
        AddEquality(&p, h, q0, v.q[j]);
        AddEquality(&p, h, FixedValue<1>{}, v.qd[j]);
      }
    }
    for (std::size_t j = 0; j < L; ++j) {
      AddInequality(&p, h, Bounds{m.q_min[j], m.q_max[j]}, v.q[j]);
      AddInequality(&p, h, Bounds{-m.tau_max[j], m.tau_max[j]}, v.tau[j]);
    }
  }

  const double sigma_tau = o.sigma_torque / std::sqrt(m.dt);
  for (int k = 0; k < o.knots; ++k) {
    const KnotVariables& v = c.knots[static_cast<std::size_t>(k)];
    for (std::size_t j = 0; j < L; ++j) {
      if (k + 1 < o.knots) {
        const KnotVariables& w = c.knots[static_cast<std::size_t>(k) + 1];
        AddCost(&p, h, Trapezoid{m.dt}, o.sigma_collocation, v.q[j], w.q[j], v.qd[j], w.qd[j]);
        AddCost(&p, h, Trapezoid{m.dt}, o.sigma_collocation, v.qd[j], w.qd[j], v.qdd[j],
                w.qdd[j]);
      }
      AddCost(&p, h, ScalarValue{}, sigma_tau, v.tau[j]);
    }
  }
  const KnotVariables& last = c.knots.back();
  AddCost(&p, h, TipTarget{m.joint[L - 1].half, o.target_x, o.target_y}, o.sigma_tip,
          last.pose[L]);
  for (std::size_t j = 0; j < L; ++j) {
    AddCost(&p, h, ScalarValue{}, o.sigma_final_velocity, last.qd[j]);
  }
  if (!p.Finalize(&c.error) && c.error.empty()) c.error = "Finalize failed";
  return c;
}

/// Writes a knot's values (for instance an InverseDynamics result) into the flat point x.
inline void WriteKnot(const Chain& c, int k, const KnotState& s, Eigen::VectorXd* x) {
  const KnotVariables& v = c.knots[static_cast<std::size_t>(k)];
  const cmc::Problem& p = c.problem;
  auto put3 = [&](const cmc::Variable<3>& h, const Eigen::Vector3d& value) {
    x->segment<3>(p.variable_offset(h.id())) = value;
  };
  auto put1 = [&](const cmc::Variable<1>& h, double value) {
    (*x)[p.variable_offset(h.id())] = value;
  };
  for (std::size_t i = 0; i < v.pose.size(); ++i) {
    put3(v.pose[i], s.pose[i]);
    put3(v.twist[i], s.twist[i]);
    put3(v.accel[i], s.accel[i]);
  }
  for (std::size_t j = 0; j < v.q.size(); ++j) {
    put1(v.q[j], s.q[j]);
    put1(v.qd[j], s.qd[j]);
    put1(v.qdd[j], s.qdd[j]);
    put1(v.tau[j], s.tau[j]);
    put3(v.wrench_parent[j], s.wrench_parent[j]);
    put3(v.wrench_child[j], s.wrench_child[j]);
  }
}

/// The tip of the last link at knot k of the flat point x (world coordinates).
inline Eigen::Vector2d TipPosition(const Chain& c, const Eigen::VectorXd& x, int k) {
  const cmc::Variable<3>& v = c.knots[static_cast<std::size_t>(k)].pose.back();
  const Eigen::Vector3d pose = x.segment<3>(c.problem.variable_offset(v.id()));
  const double half = c.model.joint.back().half;
  return Eigen::Vector2d(pose[0] + std::cos(pose[2]) * half, pose[1] + std::sin(pose[2]) * half);
}

}  // namespace chain
