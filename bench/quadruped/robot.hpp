// bench/quadruped/robot.hpp: the Vision 60 quadruped model read from its URDF with liburdfdom
// (see README.md in this directory): links in centre-of-mass frames, joints as screws,
//
//   T_pc(q) = M_j Exp(S_j q)      (parent COM frame <- child COM frame)
//
// with M_j the rest transform and S_j = (omega; v) the screw axis in the child's COM frame
// (GTSAM's twist order), and the nominal stance (every q = 0, feet on the ground).
//
//   quadruped::Robot robot;
//   std::string why;
//   if (!quadruped::LoadVision60("bench/quadruped/vision60.urdf", &robot, &why)) fail(why);
//   Eigen::Isometry3d T = robot.joints[4].M * quadruped::Exp(robot.joints[4].S * q);
#pragma once

#include <array>
#include <cmath>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <urdf_parser/urdf_parser.h>

namespace quadruped {

using Vector6d = Eigen::Matrix<double, 6, 1>;

struct Link {
  std::string name, urdf_name;
  double mass = 0.0;
  Eigen::Vector3d inertia = Eigen::Vector3d::Zero();  // principal moments (ixx, iyy, izz)
  Eigen::Isometry3d rest = Eigen::Isometry3d::Identity();  // body COM frame <- COM frame, q = 0
};

struct Joint {
  std::string name, urdf_name;
  int parent = -1, child = -1;  // link ids
  Eigen::Isometry3d M = Eigen::Isometry3d::Identity();  // parent COM <- child COM at q = 0
  Vector6d S = Vector6d::Zero();                         // screw axis in the child COM frame
};

struct Robot {
  std::vector<Link> links;    // 0 body, 1-4 hips, 5-8 upper, 9-12 lower (legs fl, fr, rl, rr)
  std::vector<Joint> joints;  // 0-3 hips, 4-7 upper, 8-11 lower; joint j moves link j + 1
  // The foot point (the foot sphere's centre) in each lower leg's COM frame.
  Eigen::Vector3d contact_in_com = Eigen::Vector3d(0.14, 0.0, 0.0);
  double nominal_height = 0.0;  // torso COM height with every q = 0 and the feet at z = 0
  std::array<Eigen::Vector3d, 4> footholds{};  // of legs fl, fr, rl, rr in that stance

  static constexpr int kLegs = 4;
  int hip_joint(int leg) const { return leg; }
  int upper_joint(int leg) const { return 4 + leg; }
  int lower_joint(int leg) const { return 8 + leg; }
  int lower_link(int leg) const { return 9 + leg; }
  double total_mass() const {
    double m = 0.0;
    for (const Link& l : links) m += l.mass;
    return m;
  }
};

inline Eigen::Matrix3d Hat(const Eigen::Vector3d& w) {
  Eigen::Matrix3d W;
  W << 0.0, -w.z(), w.y(), w.z(), 0.0, -w.x(), -w.y(), w.x(), 0.0;
  return W;
}

/// The SE(3) exponential of a twist (omega; v), in double.
inline Eigen::Isometry3d Exp(const Vector6d& xi) {
  const Eigen::Vector3d w = xi.head<3>(), v = xi.tail<3>();
  const double theta = w.norm();
  const Eigen::Matrix3d W = Hat(w);
  Eigen::Matrix3d R, V;
  if (theta < 1e-8) {  // series: R = I + W, V = I + W / 2 to second order
    R = Eigen::Matrix3d::Identity() + W + 0.5 * W * W;
    V = Eigen::Matrix3d::Identity() + 0.5 * W + W * W / 6.0;
  } else {
    const double a = std::sin(theta) / theta, b = (1.0 - std::cos(theta)) / (theta * theta);
    const double c = (1.0 - a) / (theta * theta);
    R = Eigen::Matrix3d::Identity() + a * W + b * W * W;
    V = Eigen::Matrix3d::Identity() + b * W + c * W * W;
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = V * v;
  return T;
}

/// Ad_T xi = (R omega; t x (R omega) + R v).
inline Vector6d Adjoint(const Eigen::Isometry3d& T, const Vector6d& xi) {
  Vector6d out;
  out.head<3>() = T.linear() * xi.head<3>();
  out.tail<3>() = T.translation().cross(out.head<3>()) + T.linear() * xi.tail<3>();
  return out;
}

namespace internal {

inline Eigen::Isometry3d ToIsometry(const urdf::Pose& p) {
  double x, y, z, w;
  p.rotation.getQuaternion(x, y, z, w);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(w, x, y, z).normalized().toRotationMatrix();
  T.translation() = Eigen::Vector3d(p.position.x, p.position.y, p.position.z);
  return T;
}

}  // namespace internal

/// Reads the URDF and builds the model: links renamed and numbered as the paper's reference
/// does, COM frames (bMcom = bMlink * inertial origin), joints as screws (the joint frame is
/// the child's link frame at rest, jMc = that frame's inverse times the child's COM frame,
/// S = Ad(jMc^-1) (axis; 0)), and the nominal stance. False with `why` when the file cannot be
/// read or is not the Vision 60 (a link or joint is missing, a joint is not continuous, an
/// inertia is not diagonal in its frame).
inline bool LoadVision60(const std::string& path, Robot* robot, std::string* why) {
  const urdf::ModelInterfaceSharedPtr model = urdf::parseURDFFile(path);
  if (!model) {
    *why = "cannot parse " + path;
    return false;
  }
  // The reference's order: legs fl, fr, rl, rr are the URDF's 0, 2, 1, 3.
  const char* legs[4] = {"fl", "fr", "rl", "rr"};
  const int urdf_leg[4] = {0, 2, 1, 3};
  std::vector<std::pair<std::string, std::string>> names = {{"body", "body"}};
  for (const char* part : {"hip", "upper", "lower"})
    for (int l = 0; l < 4; ++l)
      names.push_back({std::string(legs[l]) + "_" + part, part + std::to_string(urdf_leg[l])});

  Robot r;
  std::map<std::string, int> id_of;  // URDF link name -> id
  for (const auto& [name, urdf_name] : names) {
    const urdf::LinkConstSharedPtr link = model->getLink(urdf_name);
    if (!link || !link->inertial) {
      *why = "link " + urdf_name + " (or its inertial) is missing";
      return false;
    }
    const urdf::Inertial& in = *link->inertial;
    if (in.ixy != 0.0 || in.ixz != 0.0 || in.iyz != 0.0) {
      *why = "link " + urdf_name + ": the inertia is not diagonal";
      return false;
    }
    Link l;
    l.name = name;
    l.urdf_name = urdf_name;
    l.mass = in.mass;
    l.inertia = Eigen::Vector3d(in.ixx, in.iyy, in.izz);
    id_of[urdf_name] = static_cast<int>(r.links.size());
    r.links.push_back(l);
  }
  // Rest poses: the link frames chained from the body, then each COM frame.
  std::vector<Eigen::Isometry3d> link_frame(r.links.size(), Eigen::Isometry3d::Identity());
  for (std::size_t i = 1; i < r.links.size(); ++i) {
    const urdf::LinkConstSharedPtr link = model->getLink(r.links[i].urdf_name);
    const urdf::JointSharedPtr& j = link->parent_joint;
    if (!j || j->type != urdf::Joint::CONTINUOUS || !id_of.count(j->parent_link_name)) {
      *why = "link " + r.links[i].urdf_name + ": no continuous joint from a known parent";
      return false;
    }
    const int parent = id_of[j->parent_link_name];
    if (parent >= static_cast<int>(i)) {
      *why = "link " + r.links[i].urdf_name + ": its parent comes later in the leg";
      return false;
    }
    link_frame[i] = link_frame[static_cast<std::size_t>(parent)] *
                    internal::ToIsometry(j->parent_to_joint_origin_transform);
    Joint jt;
    jt.urdf_name = j->name;
    jt.name = r.links[i].name;  // a joint is named after the link it moves
    jt.parent = parent;
    jt.child = static_cast<int>(i);
    Vector6d axis = Vector6d::Zero();
    axis.head<3>() = Eigen::Vector3d(j->axis.x, j->axis.y, j->axis.z);
    const Eigen::Isometry3d jMc = internal::ToIsometry(link->inertial->origin);
    jt.S = Adjoint(jMc.inverse(), axis);
    r.joints.push_back(jt);
  }
  for (std::size_t i = 0; i < r.links.size(); ++i) {
    const urdf::LinkConstSharedPtr link = model->getLink(r.links[i].urdf_name);
    r.links[i].rest = link_frame[i] * internal::ToIsometry(link->inertial->origin);
  }
  for (Joint& j : r.joints)
    j.M = r.links[static_cast<std::size_t>(j.parent)].rest.inverse() *
          r.links[static_cast<std::size_t>(j.child)].rest;

  // Nominal stance: torso COM at (0, 0, h0), identity rotation, every q = 0, h0 such that the
  // fl foot point is at z = 0.
  auto foot = [&](int leg) {
    const Eigen::Isometry3d T = r.joints[static_cast<std::size_t>(r.hip_joint(leg))].M *
                                r.joints[static_cast<std::size_t>(r.upper_joint(leg))].M *
                                r.joints[static_cast<std::size_t>(r.lower_joint(leg))].M;
    return Eigen::Vector3d(T * r.contact_in_com);
  };
  r.nominal_height = -foot(0).z();
  for (int leg = 0; leg < 4; ++leg)
    r.footholds[static_cast<std::size_t>(leg)] =
        foot(leg) + Eigen::Vector3d(0.0, 0.0, r.nominal_height);
  *robot = std::move(r);
  return true;
}

}  // namespace quadruped
