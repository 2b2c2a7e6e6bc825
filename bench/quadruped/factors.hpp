// bench/quadruped/factors.hpp: the quadruped's per-knot equality factors (quadruped-spec.md
// section 2, the residuals and signs of the reference), as cmc::Problem functors over poses of
// 12 numbers (bench/quadruped/se3.hpp), twists, accelerations and wrenches of 6 (GTSAM's
// order: angular first) and joint scalars.
//
//   problem.AddEquality(quadruped::PoseKinematics{robot.joints[j]}, T[parent], T[child], q[j]);
//   problem.AddEquality(quadruped::NewtonEuler<2>{robot.links[i]}, T[i], V[i], A[i], F0, F1);
//
// Joint j: T_pc(q) = M_j Exp(S_j q) (parent COM <- child COM), T_cp = T_pc^-1.
#pragma once

#include <Eigen/Core>

#include <cmc/problem.hpp>

#include "robot.hpp"
#include "se3.hpp"

namespace quadruped {

namespace internal {

template <class T>
Pose<T> ParentFromChild(const Joint& j, const T& q) {
  const Vec6<T> xi = j.S.template cast<T>() * q;
  const Pose<double> M{j.M.linear(), j.M.translation()};
  return Compose(Cast<T>(M), Exp<T>(xi));
}

template <class T>
Pose<T> ChildFromParent(const Joint& j, const T& q) {
  return Inverse(ParentFromChild(j, q));
}

// cmc::BlockSizes<12, 6, 6, 6 x K>: a link's pose, twist, acceleration and K wrenches.
template <int K, int... S>
struct NewtonEulerBlocks {
  using type = typename NewtonEulerBlocks<K - 1, S..., 6>::type;
};
template <int... S>
struct NewtonEulerBlocks<0, S...> {
  using type = cmc::BlockSizes<S...>;
};

}  // namespace internal

/// E1: Log(T_C^-1 T_P M_j Exp(S_j q)).
struct PoseKinematics {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<12, 12, 1>;
  Joint joint;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& TP, const cmc::Vector<12, T>& TC,
                  const cmc::Vector<1, T>& q, cmc::Vector<6, T>& r) const {
    r = Log(Between(Unpack<T>(TC), Compose(Unpack<T>(TP), internal::ParentFromChild(joint, q[0]))));
    return true;
  }
};

/// E2: Ad_{T_cp(q)} V_P + S_j qd - V_C.
struct TwistKinematics {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<6, 6, 1, 1>;
  Joint joint;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& VP, const cmc::Vector<6, T>& VC,
                  const cmc::Vector<1, T>& q, const cmc::Vector<1, T>& qd,
                  cmc::Vector<6, T>& r) const {
    r = Adjoint(internal::ChildFromParent(joint, q[0]), VP) + joint.S.template cast<T>() * qd[0] -
        VC;
    return true;
  }
};

/// E3: Ad_{T_cp(q)} A_P + ad_{V_C}(S_j qd) + S_j qdd - A_C.
struct AccelKinematics {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<6, 6, 6, 1, 1, 1>;
  Joint joint;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& AP, const cmc::Vector<6, T>& AC,
                  const cmc::Vector<6, T>& VC, const cmc::Vector<1, T>& q,
                  const cmc::Vector<1, T>& qd, const cmc::Vector<1, T>& qdd,
                  cmc::Vector<6, T>& r) const {
    const Vec6<T> S = joint.S.template cast<T>();
    r = Adjoint(internal::ChildFromParent(joint, q[0]), AP) + LieBracket<T>(VC, S * qd[0]) +
        S * qdd[0] - AC;
    return true;
  }
};

/// E5: F_P + Ad_{T_cp(q)}^T F_C (the joint's wrenches on its parent and on its child, each in
/// that link's COM frame, are opposite).
struct WrenchEquivalence {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<6, 6, 1>;
  Joint joint;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& FP, const cmc::Vector<6, T>& FC,
                  const cmc::Vector<1, T>& q, cmc::Vector<6, T>& r) const {
    r = FP + AdjointTranspose(internal::ChildFromParent(joint, q[0]), Vec6<T>(FC));
    return true;
  }
};

/// E6: S_j^T F_C - tau.
struct JointTorque {
  static constexpr int kOutputSize = 1;
  using Blocks = cmc::BlockSizes<6, 1>;
  Joint joint;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& FC, const cmc::Vector<1, T>& tau,
                  cmc::Vector<1, T>& r) const {
    r[0] = joint.S.template cast<T>().dot(FC) - tau[0];
    return true;
  }
};

/// E4: ad_V^T G V - G A + sum_k F_k + (0; m R^T g), G = diag(I, m I_3), for a link with K
/// wrenches on it (joints and a contact), each in the link's COM frame.
template <int K>
struct NewtonEuler {
  static_assert(K == 1 || K == 2 || K == 4, "NewtonEuler: a link has 1, 2 or 4 wrenches");
  static constexpr int kOutputSize = 6;
  using Blocks = typename internal::NewtonEulerBlocks<K, 12, 6, 6>::type;
  Link link;
  Eigen::Vector3d gravity = Eigen::Vector3d(0.0, 0.0, -9.8);

  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, const cmc::Vector<6, T>& V,
                  const cmc::Vector<6, T>& A, const cmc::Vector<6, T>& F0,
                  cmc::Vector<6, T>& r) const {
    Balance(pose, V, A, &r);
    r += F0;
    return true;
  }
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, const cmc::Vector<6, T>& V,
                  const cmc::Vector<6, T>& A, const cmc::Vector<6, T>& F0,
                  const cmc::Vector<6, T>& F1, cmc::Vector<6, T>& r) const {
    Balance(pose, V, A, &r);
    r += F0 + F1;
    return true;
  }
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, const cmc::Vector<6, T>& V,
                  const cmc::Vector<6, T>& A, const cmc::Vector<6, T>& F0,
                  const cmc::Vector<6, T>& F1, const cmc::Vector<6, T>& F2,
                  const cmc::Vector<6, T>& F3, cmc::Vector<6, T>& r) const {
    Balance(pose, V, A, &r);
    r += F0 + F1 + F2 + F3;
    return true;
  }

 private:
  template <class T>
  void Balance(const cmc::Vector<12, T>& pose, const cmc::Vector<6, T>& V,
               const cmc::Vector<6, T>& A, cmc::Vector<6, T>* r) const {
    Vec6<T> GV, GA;
    for (int i = 0; i < 3; ++i) {
      GV[i] = link.inertia[i] * V[i];
      GA[i] = link.inertia[i] * A[i];
      GV[3 + i] = link.mass * V[3 + i];
      GA[3 + i] = link.mass * A[3 + i];
    }
    *r = LieBracketTranspose<T>(Vec6<T>(V), GV) - GA;
    const Mat3<T> R = cmc::PoseRotation<12, T>(pose);
    r->template tail<3>() += link.mass * (R.transpose() * gravity.template cast<T>());
  }
};

/// C1: p_w - (R p + t), the contact point p (in the lower link's COM frame) at its foothold.
struct ContactPoint {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<12>;
  Eigen::Vector3d point_in_com, foothold;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, cmc::Vector<3, T>& r) const {
    const Pose<T> p = Unpack<T>(pose);
    r = foothold.template cast<T>() - (p.R * point_in_com.template cast<T>() + p.t);
    return true;
  }
};

/// C2 on a twist: v + omega x p (the contact point does not move); C3 on an acceleration
/// (ContactAccel): a + alpha x p, the body-frame spatial acceleration of the contact point
/// (no omega x (omega x p) term, as the reference).
struct ContactVelocity {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<6>;
  Eigen::Vector3d point_in_com;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& V, cmc::Vector<3, T>& r) const {
    r = V.template tail<3>() +
        Vec3<T>(V.template head<3>()).cross(point_in_com.template cast<T>());
    return true;
  }
};
using ContactAccel = ContactVelocity;

/// C4: R f^c - lambda (the contact wrench's force in the world is lambda).
struct WorldContactForce {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<12, 6, 3>;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, const cmc::Vector<6, T>& F,
                  const cmc::Vector<3, T>& lambda, cmc::Vector<3, T>& r) const {
    r = cmc::PoseRotation<12, T>(pose) * F.template tail<3>() - lambda;
    return true;
  }
};

/// C5: tau^c - p x f^c (the contact wrench is a pure force at the contact point).
struct ContactZeroMoment {
  static constexpr int kOutputSize = 3;
  using Blocks = cmc::BlockSizes<6>;
  Eigen::Vector3d point_in_com;
  template <class T>
  bool operator()(const cmc::Vector<6, T>& F, cmc::Vector<3, T>& r) const {
    r = F.template head<3>() - point_in_com.template cast<T>().cross(Vec3<T>(F.template tail<3>()));
    return true;
  }
};

/// The value itself: knot 0's torso twist and a leaving foot's wrench (equalities), the
/// actuation and the final state (costs).
template <int N>
struct Value {
  static constexpr int kOutputSize = N;
  using Blocks = cmc::BlockSizes<N>;
  template <class T>
  bool operator()(const cmc::Vector<N, T>& x, cmc::Vector<N, T>& r) const {
    r = x;
    return true;
  }
};

/// Knot 0's torso pose: Log(Tbar^-1 T).
struct PosePrior {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<12>;
  Pose<double> target;
  template <class T>
  bool operator()(const cmc::Vector<12, T>& pose, cmc::Vector<6, T>& r) const {
    r = Log(Between(Cast<T>(target), Unpack<T>(pose)));
    return true;
  }
};

/// The contact redundancy r = sum_i H_i lambda_i over the four feet (fl, fr, rl, rr), with
/// the reference's H_i (quadruped-spec.md section 2): sum_i H_i lambda_i - r.
struct ContactRedundancy {
  static constexpr int kOutputSize = 6;
  using Blocks = cmc::BlockSizes<3, 3, 3, 3, 6>;
  double a = 0.325, b = 0.1575;  // nominal_a, nominal_b
  Eigen::Matrix<double, 6, 3> H(int leg) const {
    Eigen::Matrix<double, 6, 3> M;
    switch (leg) {
      case 0: M << 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, a, b, 0; break;
      case 1: M << 0, 0, -1, 0, 0, 0, 1, 0, 0, 0, -1, 0, 0, 0, 0, -a, -b, 0; break;
      case 2: M << 0, 0, -1, -1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, a, b, 0; break;
      default: M << 0, 0, 1, 0, 0, 0, -1, 0, 0, 0, 0, 0, 0, -1, 0, -a, -b, 0; break;
    }
    return M;
  }
  template <class T>
  bool operator()(const cmc::Vector<3, T>& l0, const cmc::Vector<3, T>& l1,
                  const cmc::Vector<3, T>& l2, const cmc::Vector<3, T>& l3,
                  const cmc::Vector<6, T>& red, cmc::Vector<6, T>& r) const {
    r = H(0).template cast<T>() * l0 + H(1).template cast<T>() * l1 +
        H(2).template cast<T>() * l2 + H(3).template cast<T>() * l3 - red;
    return true;
  }
};

}  // namespace quadruped
