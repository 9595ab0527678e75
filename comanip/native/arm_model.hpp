// The arm's Pinocchio model rebuilt in C++ from the Python model's joints, placements and inertias (comanip
// loads revolute joints only). Shared by the compiled parts that take the arm (plant.cpp, controller.cpp); its
// constructor is defined once, in plant.cpp, so that Pinocchio's model-building templates stay in one file.
//
// Pinocchio's URDF parser makes a joint about -x, -y or -z a RevoluteUnaligned joint (it matches +x, +y, +z
// only: pinocchio issue #1523). Here such a joint becomes the RX, RY or RZ joint whose frame is turned half a
// turn, F = Rz(pi) for -x and -y, Rx(pi) for -z (F maps the axis to its opposite), as the parser's maintainers
// propose there: the same q, the same joint-space dynamics (M, rnea, aba to round-off), and Pinocchio's
// specialised joint algorithms. The body's frame is then the URDF body frame times F, so its inertia, its
// children's placements and a frame fixed on it (the plant's handle) are carried over (body_placement).
#pragma once

#include <pinocchio/multibody.hpp>

#include <vector>

namespace comanip {

class ArmModel
{
public:
  ArmModel(
    const std::vector<int> & parents,
    const std::vector<int> & kinds,           // 0 RX, 1 RY, 2 RZ, 3 RevoluteUnaligned
    const Eigen::MatrixXd & axes,             // (njoints-1) x 3: axis of each RevoluteUnaligned joint
    const std::vector<Eigen::Matrix4d> & placements,  // joint placements in their parent
    const Eigen::VectorXd & masses,
    const Eigen::MatrixXd & levers,           // (njoints-1) x 3: centre of mass in the joint frame
    const std::vector<Eigen::Matrix3d> & rotational_inertias,  // about the centre of mass
    const Eigen::VectorXd & armature,
    const Eigen::Vector3d & gravity);

  int n() const { return model.nv; }

  // a placement given in the URDF frame of joint `joint`'s body (1-based), in that body's frame here
  pinocchio::SE3 body_placement(int joint, const pinocchio::SE3 & placement) const
  {
    return turn[static_cast<std::size_t>(joint - 1)].actInv(placement);
  }

  pinocchio::Model model;
  std::vector<pinocchio::SE3> turn;  // per joint: the body's frame here in its URDF frame (F or the identity)
};

}  // namespace comanip
