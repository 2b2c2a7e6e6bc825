// bench/quadruped/jump_problem.hpp: the Vision 60 forward jump over a hurdle as a
// cmc::Problem, built as the paper's reference builds it (quadruped-spec.md sections 1-3):
// 71 knots in four phases (ground, rear feet only, flight, landing), per knot every link's
// pose, twist and acceleration, every joint's angle, velocity, acceleration, torque and its
// wrenches on both links, per contact foot its wrench and world force, the contact redundancy
// at four-contact knots, and one time step per phase.
//
//   quadruped::Jump jump;
//   std::string why;
//   if (!quadruped::BuildJump(robot, quadruped::JumpOptions{}, &jump, &why)) fail(why);
//   quadruped::JumpCounts n = quadruped::MeasuredCounts(jump);   // 32,194 variables, ...
//
// Poses are cmc's 12 numbers with 6 orthonormality rows each (docs/problem.md, "Poses"): the
// ambient size is the reference's 32,194 plus 6 per pose (37,732), the equality rows its
// 29,934 plus 6 per pose (35,472), and the manifold dimension is the same, 2,260.
// This file builds the variables, the equalities, the inequalities and the costs; the initial
// guess comes next (bench/quadruped/README.md).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include <cmc/problem.hpp>
#include <cmc/sparse/component_projection.hpp>

#include "factors.hpp"
#include "robot.hpp"

namespace quadruped {

/// The hurdle: h(x) = 0.1 (cos(2 pi (x - 0.75) / 0.3) + 1) for |x - 0.75| <= 0.15, else 0
/// (continuously differentiable, 0.2 m high at x = 0.75).
struct Hurdle {
  double center = 0.75, width = 0.3, height = 0.2;
  template <class T>
  T operator()(const T& x) const {
    using std::cos;
    const T u = x - center;
    if (u > 0.5 * width || u < -0.5 * width) return T(0.0);
    return 0.5 * height * (cos(2.0 * M_PI * u / width) + 1.0);
  }
};

/// Clearance g = z(P) - h(x(P)) >= 0 of a point P = R p + t of a link.
struct Clearance {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<12>;
  Eigen::Vector3d point_in_com;
  Hurdle hurdle;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, cmc::Vector<1, T>& g) const {
    const Pose<T> p = Unpack<T>(pose);
    const Vec3<T> P = p.R * point_in_com.template cast<T>() + p.t;
    g[0] = P.z() - hurdle(P.x());
    return true;
  }
};

/// Friction cone mu^2 lambda_z |lambda_z| - lambda_x^2 - lambda_y^2 >= 0 on a world force.
struct FrictionCone {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3>;
  double mu = 1.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& l, cmc::Vector<1, T>& g) const {
    using std::abs;
    g[0] = mu * mu * l.z() * abs(l.z()) - l.x() * l.x() - l.y() * l.y();
    return true;
  }
};

/// Torso pose collocation: Log(T_{k+1}^-1 T_k Exp(dt (V_k + V_{k+1}) / 2)).
struct PoseCollocation {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<12, 12, 6, 6, 1>;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& T0, const cmc::Vector<12, T>& T1,
                  const cmc::Vector<6, T>& V0, const cmc::Vector<6, T>& V1,
                  const cmc::Vector<1, T>& dt, cmc::Vector<6, T>& r) const {
    const Vec6<T> xi = 0.5 * dt[0] * (V0 + V1);
    r = Log(Between(Unpack<T>(T1), Compose(Unpack<T>(T0), Exp<T>(xi))));
    return true;
  }
};

/// Trapezoidal collocation of an N-vector x with derivative y: x_k + dt (y_k + y_{k+1}) / 2 -
/// x_{k+1}.
template <int N>
struct Trapezoid {
  static constexpr int kOutputSize = N;
  using Blocks = cmc::BlockSizes<N, N, N, N, 1>;
  template <class T>
  bool operator()(const cmc::Vector<N, T>& x0, const cmc::Vector<N, T>& x1,
                  const cmc::Vector<N, T>& y0, const cmc::Vector<N, T>& y1,
                  const cmc::Vector<1, T>& dt, cmc::Vector<N, T>& r) const {
    r = x0 + 0.5 * dt[0] * (y0 + y1) - x1;
    return true;
  }
};

/// The reference's time-step scaling of a jerk, max(0.02 / dt, 1).
template <class T>
T JerkScale(const T& dt) {
  return dt < 0.02 ? T(0.02 / dt) : T(1.0);
}

/// Torque jerk (tau_{k+1} - tau_k) max(0.02 / dt, 1).
struct TorqueJerk {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<1, 1, 1>;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& t0, const cmc::Vector<1, T>& t1,
                  const cmc::Vector<1, T>& dt, cmc::Vector<1, T>& r) const {
    r[0] = (t1[0] - t0[0]) * JerkScale(dt[0]);
    return true;
  }
};

/// Contact-force jerk ramp(max(0.02 / dt, 1) |lambda_{k+1} - lambda_k| - threshold); the norm
/// is taken only where the ramp is positive, so AD never sees sqrt at zero.
struct ForceJerk {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<3, 3, 1>;
  double threshold = 30.0;
  template <class T>
  bool operator()(const cmc::Vector<3, T>& l0, const cmc::Vector<3, T>& l1,
                  const cmc::Vector<1, T>& dt, cmc::Vector<1, T>& r) const {
    using std::sqrt;
    const T scale = JerkScale(dt[0]);
    const T s2 = (l1 - l0).squaredNorm() * scale * scale;
    r[0] = s2 > threshold * threshold ? T(sqrt(s2) - threshold) : T(0.0);
    return true;
  }
};

/// Left-right symmetry of a joint pair: q_L + q_R (hips, whose axes mirror) or q_R - q_L.
struct Symmetry {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<1, 1>;
  bool sum = false;
  template <class T>
  bool operator()(const cmc::Vector<1, T>& left, const cmc::Vector<1, T>& right,
                  cmc::Vector<1, T>& r) const {
    r[0] = sum ? T(left[0] + right[0]) : T(right[0] - left[0]);
    return true;
  }
};

/// Inter-knot clearance: phi(g) at P_r = r P_{k+1} + (1 - r) P_k, g = z - h(x), with the
/// reference's smooth barrier phi(g) = 0 (g >= 0), e^2 / (2 b) (e = -g < b), e - b / 2.
struct InterKnotClearance {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<12, 12>;
  Eigen::Vector3d point_in_com;
  double ratio = 0.5, barrier = 5e-3;
  Hurdle hurdle;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& T0, const cmc::Vector<12, T>& T1,
                  cmc::Vector<1, T>& r) const {
    const Pose<T> a = Unpack<T>(T0), b = Unpack<T>(T1);
    const Vec3<T> p = point_in_com.template cast<T>();
    const Vec3<T> P = ratio * (b.R * p + b.t) + (1.0 - ratio) * (a.R * p + a.t);
    const T e = hurdle(P.x()) - P.z();
    if (e <= 0.0) {
      r[0] = T(0.0);
    } else if (e < barrier) {
      r[0] = e * e / (2.0 * barrier);
    } else {
      r[0] = e - 0.5 * barrier;
    }
    return true;
  }
};

struct JumpOptions {
  std::array<int, 4> steps{{20, 10, 20, 20}};      // steps per phase
  std::array<double, 4> dt{{0.01, 0.02, 0.02, 0.02}};  // initial time steps
  std::array<double, 4> dt_min{{0.01, 0.001, 0.01, 0.01}};
  double jump_length = 1.5;  // landing footholds: the nominal ones + (jump_length, 0, 0)
  double friction = 1.0;
  Hurdle hurdle;
};

/// One knot's variables (contact blocks only for the feet in its contact set).
struct Knot {
  int phase = 0;                    // of the step that starts here (the last knot: 3)
  std::vector<int> contacts;        // legs in contact (union at boundary knots)
  std::vector<int> leaving;         // legs whose contact ends here (zero wrench rows)
  std::array<Eigen::Vector3d, 4> footholds{};
  std::array<cmc::Variable<12>, 13> T;
  std::array<cmc::Variable<6>, 13> V, A;
  std::array<cmc::Variable<1>, 12> q, qd, qdd, tau;
  std::array<cmc::Variable<6>, 12> F_parent, F_child;  // the joint's wrench on each link
  std::array<cmc::Variable<6>, 4> F_contact;           // per leg in contact
  std::array<cmc::Variable<3>, 4> lambda;              // world contact force, per leg
  cmc::Variable<6> redundancy;                         // four-contact knots only
  bool in_contact(int leg) const {
    for (int c : contacts)
      if (c == leg) return true;
    return false;
  }
  bool is_leaving(int leg) const {
    for (int c : leaving)
      if (c == leg) return true;
    return false;
  }
};

struct Jump {
  cmc::Problem problem;
  std::vector<Knot> knots;
  std::array<cmc::Variable<1>, 4> dt;
  std::array<int, 4> first_step{};  // the first step of each phase
  // Per factor id, the reference's tolerance of a constraint (quadruped-spec.md sections 2 and
  // 3.1: 1e-2 for the equalities, 1e-3 for the zero-moment rows and the clearances, 0.1 for the
  // joint limits, friction cones and time-step bounds); 1 for costs. What the baselines divide
  // constraints by, and what the paper's scaled violations use.
  std::vector<double> tolerances;
  void SetTolerance(cmc::FactorId id, double tol) {
    if (id.id < 0) return;  // no factor was added (rejected, or bounds that are all infinite)
    if (tolerances.size() <= static_cast<std::size_t>(id.id))
      tolerances.resize(static_cast<std::size_t>(id.id) + 1, 1e-2);
    tolerances[static_cast<std::size_t>(id.id)] = tol;
  }
};

struct JumpCounts {
  long variables = 0;         // the reference's (6 per pose)
  long ambient = 0;           // cmc's (12 per pose)
  long equality_rows = 0;     // the reference's (no orthonormality rows)
  long cmc_equality_rows = 0; // with them
  long inequality_rows = 0, components = 0, manifold_dimension = 0;
  // Per knot (its component): the reference's variables and equality rows.
  std::vector<long> knot_variables, knot_equality_rows, knot_inequality_rows;
};

namespace internal {

inline void Phases(const JumpOptions& o, Jump* jump) {
  int k = 0;
  for (int p = 0; p < 4; ++p) {
    jump->first_step[static_cast<std::size_t>(p)] = k;
    k += o.steps[static_cast<std::size_t>(p)];
  }
}

}  // namespace internal

/// The contact set of the phase robot of phase p (the set its steps' costs use).
inline std::vector<int> PhaseContacts(int p) {
  if (p == 1) return {2, 3};
  if (p == 2) return {};
  return {0, 1, 2, 3};
}

/// The costs of quadruped-spec.md section 3.2, each 0.5 |r / sigma|^2.
inline void AddJumpCosts(const Robot& robot, const JumpOptions& o, const Pose<double>& start,
                         Jump* jump) {
  cmc::Problem& P = jump->problem;
  const int K = static_cast<int>(jump->knots.size());
  auto knot = [&](int k) -> const Knot& { return jump->knots[static_cast<std::size_t>(k)]; };
  for (int k = 0; k + 1 < K; ++k) {
    const Knot& a = knot(k);
    const Knot& b = knot(k + 1);
    const int p = a.phase;
    const cmc::Variable<1>& dt = jump->dt[static_cast<std::size_t>(p)];
    P.AddCost(PoseCollocation{}, 2e-3, a.T[0], b.T[0], a.V[0], b.V[0], dt);
    P.AddCost(Trapezoid<6>{}, 2e-3, a.V[0], b.V[0], a.A[0], b.A[0], dt);
    const std::vector<int> stance = PhaseContacts(p);
    for (int j = 0; j < 12; ++j) {
      const std::size_t s = static_cast<std::size_t>(j);
      const int leg = j % 4;
      const bool swing = std::find(stance.begin(), stance.end(), leg) == stance.end();
      if (swing) {
        P.AddCost(Trapezoid<1>{}, 1e-2, a.q[s], b.q[s], a.qd[s], b.qd[s], dt);
        P.AddCost(Trapezoid<1>{}, 1e-2, a.qd[s], b.qd[s], a.qdd[s], b.qdd[s], dt);
      }
      P.AddCost(TorqueJerk{}, 3.0, a.tau[s], b.tau[s], dt);
    }
    if (p != 2) {
      for (int leg : stance)
        P.AddCost(ForceJerk{}, 10.0, a.lambda[static_cast<std::size_t>(leg)],
                  b.lambda[static_cast<std::size_t>(leg)], dt);
    }
    // Clearance between the knots, of the points that are not the phase robot's stance feet.
    for (double r : {0.25, 0.5, 0.75}) {
      const Eigen::Vector3d body_front(0.44, 0.0, -0.095), body_back(-0.44, 0.0, -0.095);
      for (const Eigen::Vector3d& pt : {body_front, body_back})
        P.AddCost(InterKnotClearance{pt, r, 5e-3, o.hurdle}, 1e-3, a.T[0], b.T[0]);
      for (int leg = 0; leg < 4; ++leg) {
        const std::size_t upper = static_cast<std::size_t>(robot.upper_joint(leg) + 1);
        const std::size_t lower = static_cast<std::size_t>(robot.lower_link(leg));
        P.AddCost(InterKnotClearance{Eigen::Vector3d(-0.125, 0.0, 0.0), r, 5e-3, o.hurdle}, 1e-3,
                  a.T[upper], b.T[upper]);
        if (std::find(stance.begin(), stance.end(), leg) == stance.end())
          P.AddCost(InterKnotClearance{robot.contact_in_com, r, 5e-3, o.hurdle}, 1e-3,
                    a.T[lower], b.T[lower]);
      }
    }
  }
  for (int k = 0; k < K; ++k) {
    const Knot& a = knot(k);
    for (int j = 0; j < 12; ++j) P.AddCost(Value<1>{}, 10.0, a.tau[static_cast<std::size_t>(j)]);
    // Symmetry of the fl/fr and rl/rr pairs: hips q_L + q_R, upper and lower q_R - q_L.
    for (int base : {0, 4, 8}) {
      for (int pair : {0, 2}) {
        const std::size_t l = static_cast<std::size_t>(base + pair), r = l + 1;
        P.AddCost(Symmetry{base == 0}, 0.1, a.q[l], a.q[r]);
      }
    }
  }
  const Knot& last = knot(K - 1);
  for (int j = 0; j < 12; ++j) {
    P.AddCost(Value<1>{}, 2e-3, last.q[static_cast<std::size_t>(j)]);
    P.AddCost(Value<1>{}, 1e-2, last.qd[static_cast<std::size_t>(j)]);
  }
  P.AddCost(Value<6>{}, 2e-3, last.V[0]);
  Pose<double> target = start;
  target.t.x() += o.jump_length;
  P.AddCost(PosePrior{target}, 2e-3, last.T[0]);
}

/// Builds the jump's variables, equalities, inequalities and costs (see the file comment). The
/// initial values are the nominal stance at every knot (the initial guess replaces them).
inline bool BuildJump(const Robot& robot, const JumpOptions& o, Jump* jump, std::string* why) {
  internal::Phases(o, jump);
  const int num_steps = o.steps[0] + o.steps[1] + o.steps[2] + o.steps[3];
  const int K = num_steps + 1;
  const int b1 = jump->first_step[1], b2 = jump->first_step[2], b3 = jump->first_step[3];
  cmc::Problem& P = jump->problem;
  jump->knots.assign(static_cast<std::size_t>(K), Knot{});
  jump->tolerances.clear();

  // Rest poses of the nominal stance, for the initial values.
  std::vector<Pose<double>> rest(13);
  rest[0] = {Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.0, 0.0, robot.nominal_height)};
  for (const Joint& j : robot.joints)
    rest[static_cast<std::size_t>(j.child)] =
        Compose(rest[static_cast<std::size_t>(j.parent)], Pose<double>{j.M.linear(),
                                                                       j.M.translation()});
  const cmc::Vector<6> zero6 = cmc::Vector<6>::Zero();
  const cmc::Vector<1> zero1 = cmc::Vector<1>::Zero();

  for (int k = 0; k < K; ++k) {
    Knot& kn = jump->knots[static_cast<std::size_t>(k)];
    kn.phase = k < b1 ? 0 : k < b2 ? 1 : k < b3 ? 2 : 3;
    // Contact sets (quadruped-spec.md section 1): the boundary knots take the union of the
    // two phases' sets, and the legs whose contact ends there get zero-wrench rows.
    if (k < b1 || k >= b3) kn.contacts = {0, 1, 2, 3};
    else if (k == b1) kn.contacts = {0, 1, 2, 3}, kn.leaving = {0, 1};
    else if (k < b2) kn.contacts = {2, 3};
    else if (k == b2) kn.contacts = {2, 3}, kn.leaving = {2, 3};
    for (int leg = 0; leg < 4; ++leg) {
      kn.footholds[static_cast<std::size_t>(leg)] = robot.footholds[static_cast<std::size_t>(leg)];
      if (k >= b3) kn.footholds[static_cast<std::size_t>(leg)].x() += o.jump_length;
    }

    for (int i = 0; i < 13; ++i) {
      const std::size_t s = static_cast<std::size_t>(i);
      kn.T[s] = P.AddVariable<12>(cmc::PackPose(rest[s].R, rest[s].t));
      kn.V[s] = P.AddVariable<6>(zero6);
      kn.A[s] = P.AddVariable<6>(zero6);
    }
    for (int j = 0; j < 12; ++j) {
      const std::size_t s = static_cast<std::size_t>(j);
      kn.q[s] = P.AddVariable<1>(zero1);
      kn.qd[s] = P.AddVariable<1>(zero1);
      kn.qdd[s] = P.AddVariable<1>(zero1);
      kn.tau[s] = P.AddVariable<1>(zero1);
      kn.F_parent[s] = P.AddVariable<6>(zero6);
      kn.F_child[s] = P.AddVariable<6>(zero6);
    }
    for (int leg : kn.contacts) {
      kn.F_contact[static_cast<std::size_t>(leg)] = P.AddVariable<6>(zero6);
      kn.lambda[static_cast<std::size_t>(leg)] = P.AddVariable<3>(cmc::Vector<3>::Zero());
    }
    if (kn.contacts.size() == 4) kn.redundancy = P.AddVariable<6>(zero6);

    // Equalities.
    for (int i = 0; i < 13; ++i)
      P.AddEquality(cmc::RotationOrthonormality<>{}, kn.T[static_cast<std::size_t>(i)]);
    for (int j = 0; j < 12; ++j) {
      const std::size_t s = static_cast<std::size_t>(j);
      const Joint& jt = robot.joints[s];
      const std::size_t pa = static_cast<std::size_t>(jt.parent);
      const std::size_t ch = static_cast<std::size_t>(jt.child);
      P.AddEquality(PoseKinematics{jt}, kn.T[pa], kn.T[ch], kn.q[s]);
      P.AddEquality(TwistKinematics{jt}, kn.V[pa], kn.V[ch], kn.q[s], kn.qd[s]);
      P.AddEquality(AccelKinematics{jt}, kn.A[pa], kn.A[ch], kn.V[ch], kn.q[s], kn.qd[s],
                    kn.qdd[s]);
      P.AddEquality(WrenchEquivalence{jt}, kn.F_parent[s], kn.F_child[s], kn.q[s]);
      P.AddEquality(JointTorque{jt}, kn.F_child[s], kn.tau[s]);
    }
    // Newton-Euler per link: the body has its four hips' wrenches, a hip and an upper leg
    // their joint's and the next joint's, a lower leg its joint's and its contact's.
    P.AddEquality(NewtonEuler<4>{robot.links[0]}, kn.T[0], kn.V[0], kn.A[0], kn.F_parent[0],
                  kn.F_parent[1], kn.F_parent[2], kn.F_parent[3]);
    for (int leg = 0; leg < 4; ++leg) {
      const std::size_t hip = static_cast<std::size_t>(robot.hip_joint(leg));
      const std::size_t up = static_cast<std::size_t>(robot.upper_joint(leg));
      const std::size_t lo = static_cast<std::size_t>(robot.lower_joint(leg));
      for (std::size_t j : {hip, up}) {
        const std::size_t link = j + 1;
        P.AddEquality(NewtonEuler<2>{robot.links[link]}, kn.T[link], kn.V[link], kn.A[link],
                      kn.F_child[j], kn.F_parent[j + 4]);
      }
      const std::size_t link = lo + 1;
      const std::size_t l = static_cast<std::size_t>(leg);
      if (kn.in_contact(leg)) {
        P.AddEquality(NewtonEuler<2>{robot.links[link]}, kn.T[link], kn.V[link], kn.A[link],
                      kn.F_child[lo], kn.F_contact[l]);
        P.AddEquality(ContactPoint{robot.contact_in_com, kn.footholds[l]}, kn.T[link]);
        P.AddEquality(ContactVelocity{robot.contact_in_com}, kn.V[link]);
        P.AddEquality(ContactAccel{robot.contact_in_com}, kn.A[link]);
        P.AddEquality(WorldContactForce{}, kn.T[link], kn.F_contact[l], kn.lambda[l]);
        if (kn.is_leaving(leg)) {
          P.AddEquality(Value<6>{}, kn.F_contact[l]);
        } else {
          jump->SetTolerance(
              P.AddEquality(ContactZeroMoment{robot.contact_in_com}, kn.F_contact[l]), 1e-3);
        }
      } else {
        P.AddEquality(NewtonEuler<1>{robot.links[link]}, kn.T[link], kn.V[link], kn.A[link],
                      kn.F_child[lo]);
      }
    }
    if (kn.contacts.size() == 4)
      P.AddEquality(ContactRedundancy{}, kn.lambda[0], kn.lambda[1], kn.lambda[2], kn.lambda[3],
                    kn.redundancy);
    if (k == 0) {
      P.AddEquality(PosePrior{rest[0]}, kn.T[0]);
      P.AddEquality(Value<6>{}, kn.V[0]);
    }

    // Inequalities: joint limits, clearance of the points that are not feet in contact, the
    // friction cones of the feet that stay.
    for (int j = 0; j < 12; ++j) {
      const int leg = j % 4;
      const bool left = leg == 0 || leg == 2;
      double lo, hi;
      if (j < 4) {
        lo = left ? -0.1 : -M_PI / 2.0;
        hi = left ? M_PI / 2.0 : 0.1;
      } else if (j < 8) {
        lo = -1.0, hi = 4.0;
      } else {
        lo = -0.76, hi = M_PI;
      }
      jump->SetTolerance(
          P.AddBounds(kn.q[static_cast<std::size_t>(j)], cmc::Vector<1>(lo), cmc::Vector<1>(hi)),
          0.1);
    }
    const Eigen::Vector3d body_front(0.44, 0.0, -0.095), body_back(-0.44, 0.0, -0.095);
    jump->SetTolerance(P.AddInequality(Clearance{body_front, o.hurdle}, kn.T[0]), 1e-3);
    jump->SetTolerance(P.AddInequality(Clearance{body_back, o.hurdle}, kn.T[0]), 1e-3);
    for (int leg = 0; leg < 4; ++leg) {
      const std::size_t upper = static_cast<std::size_t>(robot.upper_joint(leg) + 1);
      const std::size_t lower = static_cast<std::size_t>(robot.lower_link(leg));
      jump->SetTolerance(
          P.AddInequality(Clearance{Eigen::Vector3d(-0.125, 0.0, 0.0), o.hurdle}, kn.T[upper]),
          1e-3);
      if (!kn.in_contact(leg))
        jump->SetTolerance(
            P.AddInequality(Clearance{robot.contact_in_com, o.hurdle}, kn.T[lower]), 1e-3);
      else if (!kn.is_leaving(leg))
        jump->SetTolerance(
            P.AddInequality(FrictionCone{o.friction}, kn.lambda[static_cast<std::size_t>(leg)]),
            0.1);
    }
  }
  for (int p = 0; p < 4; ++p) {
    const std::size_t s = static_cast<std::size_t>(p);
    jump->dt[s] = P.AddVariable<1>(cmc::Vector<1>(o.dt[s]));
    jump->SetTolerance(P.AddBounds(jump->dt[s], cmc::Vector<1>(o.dt_min[s]),
                                   cmc::Vector<1>(std::numeric_limits<double>::infinity())),
                       0.1);
  }
  AddJumpCosts(robot, o, rest[0], jump);
  jump->tolerances.resize(static_cast<std::size_t>(P.num_factors()), 1e-2);
  for (int id = 0; id < P.num_factors(); ++id)
    if (P.factor(id).kind == cmc::FactorKind::kCost)
      jump->tolerances[static_cast<std::size_t>(id)] = 1.0;
  if (!P.IsValid(why)) return false;
  if (!P.Finalize()) {
    if (why != nullptr) *why = "Finalize failed";
    return false;
  }
  return true;
}

// InitialGuess's metric: a force or torque entry counts 1 / kForceScale of a kinematic one.
inline constexpr double kForceScale = 100.0;

/// The result of InitialGuess: per knot, the projection's outcome.
struct GuessReport {
  std::vector<cmc::RetractionResult> knots;
  double max_violation = 0.0;  // over the whole problem at the guess
  int iterations() const {      // the projections' iterations over all knots
    int n = 0;
    for (const cmc::RetractionResult& r : knots) n += r.iterations;
    return n;
  }
  bool ok() const {
    for (const cmc::RetractionResult& r : knots)
      if (!r.ok()) return false;
    return true;
  }
};

/// The per-knot feasible initial guess, in the reference's spirit (quadruped-spec.md section
/// 3.4) but with cmc's own projection instead of penalty solves: a torso motion integrated
/// from constant world accelerations (take-off, rear-leg push, flight), the landing knots
/// lowered onto the shifted footholds, joint angles warm-started from the previous knot and
/// interpolated to zero for the swing legs, every link's pose, twist and acceleration by the
/// screw model, the weight shared among the contact feet; then each knot's component moved
/// onto its constraint set by cmc's projection, stopped at its first feasible iterate
/// (ComponentProjection::FeasiblePoint). The nearest feasible point is not needed here and can
/// be far along the curved set: on the push-off knots the guess is 20 (scaled) units from the
/// set, and Project (nearest = true) takes 4.7x the iterations for a guess of the same cost
/// (`quadruped_jump --guess feasible|nearest` prints both). The knots are
/// consistent on their own, not with each other: the collocation costs are what the solve
/// lowers.
inline GuessReport InitialGuess(const Robot& robot, const JumpOptions& o, const Jump& jump,
                                Eigen::VectorXd* x, bool nearest = false,
                                const cmc::sparse::ComponentProjection& projection =
                                    cmc::sparse::ComponentProjection()) {
  const cmc::Problem& P = jump.problem;
  *x = P.initial_point();
  GuessReport report;
  const int K = static_cast<int>(jump.knots.size());
  const int b1 = jump.first_step[1], b2 = jump.first_step[2], b3 = jump.first_step[3];
  auto set = [&](const auto& var, const auto& value) {
    x->segment(P.variable_offset(var.id()), var.size()) = value;
  };
  auto get = [&](const auto& var) {
    return Eigen::VectorXd(x->segment(P.variable_offset(var.id()), var.size()));
  };
  // The torso's reference motion.
  std::vector<Pose<double>> torso(static_cast<std::size_t>(K));
  std::vector<Vec6<double>> twist(static_cast<std::size_t>(K)), accel(static_cast<std::size_t>(K));
  torso[0] = {Eigen::Matrix3d::Identity(), Eigen::Vector3d(0.0, 0.0, robot.nominal_height)};
  twist[0].setZero();
  for (int k = 0; k < K; ++k) {
    const std::size_t s = static_cast<std::size_t>(k);
    Vec6<double> aw;
    if (k < b1) aw << 0.0, -5.0, 0.0, 3.0, 0.0, 5.0;
    else if (k < b2) aw << 0.0, 5.0, 0.0, 5.0, 0.0, 5.0;
    else aw << 0.0, 0.0, 0.0, 0.0, 0.0, -9.8;
    accel[s] = Adjoint<double>(Inverse(torso[s]), aw);
    if (k + 1 < K) {
      const double dt = o.dt[static_cast<std::size_t>(jump.knots[s].phase)];
      torso[s + 1] = Compose(torso[s], Exp<double>(dt * twist[s]));
      twist[s + 1] = twist[s] + dt * accel[s];
    }
  }
  for (int k = b3; k < K; ++k) {  // landing: from 0.3 m above the shifted stance, at rest
    const std::size_t s = static_cast<std::size_t>(k);
    const double frac = static_cast<double>(k - b3) / static_cast<double>(K - 1 - b3);
    torso[s] = {Eigen::Matrix3d::Identity(),
                Eigen::Vector3d(o.jump_length, 0.0, robot.nominal_height + 0.3 * (1.0 - frac))};
    twist[s].setZero();
    accel[s].setZero();
  }

  // The projection's metric (see below): 1 / s per entry of the flat point.
  Eigen::VectorXd inv_scale = Eigen::VectorXd::Ones(P.ambient_size());
  auto cheap = [&](const auto& var) {
    if (var.valid())
      inv_scale.segment(P.variable_offset(var.id()), var.size()).setConstant(kForceScale);
  };
  for (const Knot& kn : jump.knots) {
    for (int j = 0; j < 12; ++j) {
      const std::size_t js = static_cast<std::size_t>(j);
      cheap(kn.F_parent[js]);
      cheap(kn.F_child[js]);
      cheap(kn.tau[js]);
    }
    for (int leg : kn.contacts) {
      cheap(kn.F_contact[static_cast<std::size_t>(leg)]);
      cheap(kn.lambda[static_cast<std::size_t>(leg)]);
    }
    cheap(kn.redundancy);
  }
  std::array<double, 12> q_prev{}, q_at_b1{}, q_at_b2{};
  cmc::sparse::ComponentProjection::Workspace ws;
  const double weight = robot.total_mass() * 9.8;
  // Knots in order, then the landing knots backwards from the last (as the reference).
  std::vector<int> order;
  for (int k = 0; k < b3; ++k) order.push_back(k);
  for (int k = K - 1; k >= b3; --k) order.push_back(k);
  report.knots.assign(static_cast<std::size_t>(K), cmc::RetractionResult{});
  for (int k : order) {
    const std::size_t s = static_cast<std::size_t>(k);
    const Knot& kn = jump.knots[s];
    if (k == K - 1) q_prev.fill(0.0);
    std::array<double, 12> q = q_prev;
    for (int j = 0; j < 12; ++j) {
      const std::size_t js = static_cast<std::size_t>(j);
      const bool front = j % 4 < 2;
      if (k > b1 && k <= b2 && front)
        q[js] = q_at_b1[js] * static_cast<double>(b2 - k) / static_cast<double>(b2 - b1);
      if (k > b2 && k < b3)
        q[js] = q_at_b2[js] * static_cast<double>(b3 - k) / static_cast<double>(b3 - b2);
    }
    // Links by the screw model, joints at rest in velocity and acceleration.
    std::array<Pose<double>, 13> T;
    std::array<Vec6<double>, 13> V, A;
    T[0] = torso[s];
    V[0] = twist[s];
    A[0] = accel[s];
    for (int j = 0; j < 12; ++j) {
      const Joint& jt = robot.joints[static_cast<std::size_t>(j)];
      const std::size_t pa = static_cast<std::size_t>(jt.parent);
      const std::size_t ch = static_cast<std::size_t>(jt.child);
      const Pose<double> pc = internal::ParentFromChild(jt, q[static_cast<std::size_t>(j)]);
      T[ch] = Compose(T[pa], pc);
      V[ch] = Adjoint<double>(Inverse(pc), V[pa]);
      A[ch] = Adjoint<double>(Inverse(pc), A[pa]);
    }
    for (int i = 0; i < 13; ++i) {
      const std::size_t is = static_cast<std::size_t>(i);
      set(kn.T[is], cmc::PackPose(T[is].R, T[is].t));
      set(kn.V[is], V[is]);
      set(kn.A[is], A[is]);
    }
    for (int j = 0; j < 12; ++j) {
      const std::size_t js = static_cast<std::size_t>(j);
      set(kn.q[js], cmc::Vector<1>(q[js]));
      set(kn.qd[js], cmc::Vector<1>(0.0));
      set(kn.qdd[js], cmc::Vector<1>(0.0));
    }
    for (int leg : kn.contacts) {
      const std::size_t l = static_cast<std::size_t>(leg);
      const double share = kn.is_leaving(leg) ? 0.0 : weight / static_cast<double>(kn.contacts.size() - kn.leaving.size());
      set(kn.lambda[l], Eigen::Vector3d(0.0, 0.0, share));
    }
    // Project the knot, in a metric where forces and torques (tens of newtons from zero) are
    // cheap to move against the kinematics: in the problem's units the nearest point trades
    // newtons for radians one to one, and its Newton iteration crawls (multipliers of the
    // size of the forces times the kinematics' curvature).
    const int c = P.component_of(kn.T[0].id());
    Eigen::VectorXd z, y;
    P.GatherComponent(c, inv_scale, &ws.project_inv_scale);
    P.GatherComponent(c, *x, &z);
    z.array() /= ws.project_inv_scale.array();  // the scaled point s (.) z, s = 1 / inv_scale
    report.knots[s] = nearest ? projection.Project(P, c, z, &y, &ws)
                              : projection.FeasiblePoint(P, c, z, &y, &ws);
    if (report.knots[s].ok()) {
      y.array() *= ws.project_inv_scale.array();
      P.ScatterComponent(c, y, x);
    }
    for (int j = 0; j < 12; ++j)
      q_prev[static_cast<std::size_t>(j)] = get(kn.q[static_cast<std::size_t>(j)])[0];
    if (k == b1) q_at_b1 = q_prev;
    if (k == b2) q_at_b2 = q_prev;
  }
  report.max_violation = P.MaxViolation(*x);
  return report;
}

/// The counts of a built jump (cmc's and the reference's, see JumpCounts).
inline JumpCounts MeasuredCounts(const Jump& jump) {
  const cmc::Problem& P = jump.problem;
  JumpCounts n;
  n.ambient = P.ambient_size();
  long poses = 0;
  for (int v = 0; v < P.num_variables(); ++v)
    if (P.variable_size(v) == cmc::kPoseSize) ++poses;
  n.variables = n.ambient - 6 * poses;
  for (int c = 0; c < P.num_components(); ++c) {
    n.cmc_equality_rows += P.component(c).num_equalities;
    n.inequality_rows += P.component(c).num_inequalities;
  }
  n.equality_rows = n.cmc_equality_rows - 6 * poses;
  n.components = P.num_components();
  n.manifold_dimension = n.ambient - n.cmc_equality_rows;
  for (const Knot& kn : jump.knots) {
    const cmc::Component& c = P.component(P.component_of(kn.T[0].id()));
    n.knot_variables.push_back(c.ambient_size - 6 * 13);
    n.knot_equality_rows.push_back(c.num_equalities - 6 * 13);
    n.knot_inequality_rows.push_back(c.num_inequalities);
  }
  return n;
}

}  // namespace quadruped
