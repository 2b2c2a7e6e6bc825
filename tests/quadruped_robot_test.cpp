// Tests of the Vision 60 model (bench/quadruped/robot.hpp) read from its URDF: names, ids,
// masses and inertias as the URDF gives them, the rest transforms and screw axes and the
// nominal stance against values computed independently from the URDF (the reference
// material's quadruped specification, section 0), and the screw model's own consistency.
#include <cmath>
#include <string>

#include <catch2/catch.hpp>

#include "../bench/quadruped/robot.hpp"

namespace {

quadruped::Robot Load() {
  quadruped::Robot robot;
  std::string why;
  const bool loaded = quadruped::LoadVision60(CMC_VISION60_URDF, &robot, &why);
  INFO(why);
  REQUIRE(loaded);
  return robot;
}

Eigen::Matrix3d RotY(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).matrix(); }

}  // namespace

TEST_CASE("Vision 60: links and joints as the reference numbers them", "[quadruped]") {
  const quadruped::Robot r = Load();
  REQUIRE(r.links.size() == 13);
  REQUIRE(r.joints.size() == 12);
  const char* urdf[13] = {"body",   "hip0",   "hip2",   "hip1",   "hip3",   "upper0", "upper2",
                          "upper1", "upper3", "lower0", "lower2", "lower1", "lower3"};
  const char* name[13] = {"body",     "fl_hip",   "fr_hip",   "rl_hip",  "rr_hip",
                          "fl_upper", "fr_upper", "rl_upper", "rr_upper", "fl_lower",
                          "fr_lower", "rl_lower", "rr_lower"};
  for (int i = 0; i < 13; ++i) {
    CHECK(r.links[static_cast<std::size_t>(i)].urdf_name == urdf[i]);
    CHECK(r.links[static_cast<std::size_t>(i)].name == name[i]);
  }
  const char* joint_urdf[12] = {"8", "10", "9", "11", "0", "4", "2", "6", "1", "5", "3", "7"};
  for (int j = 0; j < 12; ++j) {
    const quadruped::Joint& jt = r.joints[static_cast<std::size_t>(j)];
    CHECK(jt.urdf_name == joint_urdf[j]);
    CHECK(jt.child == j + 1);
    CHECK(jt.parent == (j < 4 ? 0 : j - 3));
  }
  CHECK(std::abs(r.total_mass() - 26.3) < 1e-12);
  CHECK(r.links[0].mass == 12.0);
  CHECK(r.links[0].inertia.isApprox(Eigen::Vector3d(0.0986, 0.8105, 0.8369)));
  CHECK(r.links[2].mass == 2.75);
  CHECK(r.links[6].mass == 0.625);
  CHECK(r.links[12].mass == 0.2);
  CHECK(r.links[12].inertia.isApprox(Eigen::Vector3d(0.0000121, 0.0013127167, 0.0013127167)));
}

TEST_CASE("Vision 60: rest transforms and screw axes", "[quadruped]") {
  const quadruped::Robot r = Load();
  for (int leg = 0; leg < 4; ++leg) {
    const double sx = leg < 2 ? 1.0 : -1.0, sy = leg % 2 == 0 ? 1.0 : -1.0;
    const quadruped::Joint& hip = r.joints[static_cast<std::size_t>(r.hip_joint(leg))];
    const quadruped::Joint& upper = r.joints[static_cast<std::size_t>(r.upper_joint(leg))];
    const quadruped::Joint& lower = r.joints[static_cast<std::size_t>(r.lower_joint(leg))];
    CHECK((hip.M.translation() - Eigen::Vector3d(0.325 * sx, 0.1575 * sy, 0.0)).norm() < 1e-12);
    CHECK(hip.M.linear().isApprox(Eigen::Matrix3d::Identity()));
    CHECK((upper.M.translation() - Eigen::Vector3d(-0.207198, 0.0, -0.059928)).norm() < 1e-6);
    CHECK((upper.M.linear() - RotY(-0.5)).norm() < 1e-12);
    CHECK((lower.M.translation() - Eigen::Vector3d(-0.023523, 0.0, -0.096449)).norm() < 1e-6);
    CHECK((lower.M.linear() - RotY(0.76)).norm() < 1e-12);
    quadruped::Vector6d s_hip, s_upper, s_lower;
    s_hip << 1, 0, 0, 0, 0, 0;
    s_upper << 0, -1, 0, 0, 0, -0.125;
    s_lower << 0, 1, 0, 0, 0, -0.14;
    CHECK((hip.S - s_hip).norm() < 1e-12);
    CHECK((upper.S - s_upper).norm() < 1e-12);
    CHECK((lower.S - s_lower).norm() < 1e-12);
  }
}

TEST_CASE("Vision 60: each joint turns its child about a fixed axis through the joint",
          "[quadruped]") {
  // The joint's position is fixed in both COM frames, whatever q: in the child's it is -c (c:
  // the child's COM in its link frame, the joint frame at rest), so M Exp(S q) (-c) must not
  // depend on q; and the rotation is by q about the axis.
  const quadruped::Robot r = Load();
  for (const quadruped::Joint& j : r.joints) {
    const Eigen::Vector3d axis = j.S.head<3>();
    // The point on the axis nearest the COM, in the child COM frame: the joint origin.
    const Eigen::Vector3d w = axis, v = j.S.tail<3>();
    const Eigen::Vector3d on_axis = w.cross(v) / w.squaredNorm();
    const Eigen::Vector3d at0 = j.M * on_axis;
    for (double q : {-1.3, -0.2, 0.4, 2.0}) {
      const Eigen::Isometry3d T = j.M * quadruped::Exp(j.S * q);
      CHECK((T * on_axis - at0).norm() < 1e-12);
      const Eigen::Matrix3d turned = j.M.linear().transpose() * T.linear();
      CHECK((turned - Eigen::AngleAxisd(q, axis).matrix()).norm() < 1e-12);
    }
  }
  // Exp near zero (the series branch) agrees with the closed form just above it.
  quadruped::Vector6d xi;
  xi << 0.3, -0.2, 0.1, 1.0, 2.0, -0.5;
  const Eigen::Isometry3d a = quadruped::Exp(xi * 1e-9), b = quadruped::Exp(xi * 1.0001e-8);
  CHECK((a.translation() - xi.tail<3>() * 1e-9).norm() < 1e-16);
  CHECK((b.translation() - xi.tail<3>() * 1.0001e-8).norm() < 1e-15);
}

TEST_CASE("Vision 60: the nominal stance puts every foot on the ground", "[quadruped]") {
  const quadruped::Robot r = Load();
  CHECK(std::abs(r.nominal_height - 0.191838939) < 1e-9);
  const double x_front = 0.278693553, x_rear = -0.371306447;
  for (int leg = 0; leg < 4; ++leg) {
    const Eigen::Vector3d& f = r.footholds[static_cast<std::size_t>(leg)];
    CHECK(std::abs(f.x() - (leg < 2 ? x_front : x_rear)) < 1e-9);
    CHECK(std::abs(f.y() - (leg % 2 == 0 ? 0.1575 : -0.1575)) < 1e-12);
    CHECK(std::abs(f.z()) < 1e-12);
  }
  CHECK(std::abs(0.5 * (r.footholds[0].x() - r.footholds[2].x()) - 0.325) < 1e-12);
  CHECK(std::abs(0.5 * (r.footholds[0].y() - r.footholds[1].y()) - 0.1575) < 1e-12);

  std::string why;
  quadruped::Robot none;
  CHECK_FALSE(quadruped::LoadVision60("no/such/file.urdf", &none, &why));
  CHECK(!why.empty());
}
