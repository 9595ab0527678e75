// The arm's Pinocchio model rebuilt in C++ from the Python model's joints, placements and inertias (comanip
// loads revolute joints only). Shared by the compiled parts that take the arm (plant.cpp, controller.cpp); its
// constructor is defined once, in plant.cpp, so that Pinocchio's model-building templates stay in one file.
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

  pinocchio::Model model;
};

}  // namespace comanip
