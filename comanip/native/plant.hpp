// The nonlinear plant's control period (plant.cpp): M q'' + h = S u - D q' + J^T F, `substeps` classic RK4
// steps on Pinocchio's ABA, the force held in the handle frame over the period. Pinocchio's types stay in
// plant.cpp (PlantDynamics), so that the simulator's loop (simulate.cpp) compiles without its headers.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <memory>
#include <vector>

#include "cycle.hpp"

namespace comanip {

class ArmModel;         // arm_model.hpp
struct PlantDynamics;   // plant.cpp: the Pinocchio model, data, handle frame and external forces

class Rk4Plant
{
public:
  Rk4Plant(
    const ArmModel & arm,
    const Eigen::VectorXd & damping,
    const std::vector<int> & active,          // indices (in v) of the actuated joints
    const Eigen::VectorXd & effort_limit,     // one per active joint; empty: no saturation
    int handle_joint,
    const Eigen::Matrix4d & handle_placement, // handle frame in its parent joint's frame
    const Eigen::MatrixXd & plane_basis,      // 3 x 2: the plane's in-plane axes in the world
    const Eigen::Vector3d & plane_origin,
    double dt,
    int substeps);
  ~Rk4Plant();

  int n() const { return n_; }
  int na() const { return static_cast<int>(active_.size()); }
  const std::vector<int> & active() const { return active_; }

  void set_limits(double max_velocity, double max_excursion);
  // Set the state (and the origin of the excursion check) and the handle's kinematics there.
  void reset(const Eigen::VectorXd & q, const Eigen::VectorXd & v);

  // One control period: active torques u[na] [N m] (held), the operator's in-plane force (fx, fy) [N].
  // Returns the Status flags SATURATED (a torque was clipped) and DIVERGED (the state is not finite, a joint
  // turns faster than max_velocity or an active joint left its start by more than max_excursion: the handle's
  // kinematics are then those of the previous state). No allocation; the bound arrays are not written (call
  // write_outputs).
  std::uint32_t advance(const double * u, double fx, double fy);

  // The state and, when the period did not diverge, the handle's kinematics there.
  const Eigen::VectorXd & q() const { return q_; }
  const Eigen::VectorXd & v() const { return v_; }
  const Eigen::Vector2d & handle_position() const { return pos_; }
  const Eigen::Vector2d & handle_velocity() const { return vel_h_; }
  const Eigen::MatrixXd & handle_jacobian() const { return jac_; }  // 2 x n
  const Eigen::VectorXd & applied_torque() const { return ua_; }    // na, after saturation

  // The arrays the plant mirrors its state into (write_outputs): x (q then v, 2n), kin (position 2, velocity
  // 2, Jacobian 2 x n row-major), the applied torques (na) and force (2). Null: not bound.
  void bind(double * x, double * kin, double * u_applied, double * f_applied);
  bool bound() const { return x_ != nullptr; }
  void write_outputs();

  // Forward dynamics with the plant's damping, torque S u and the held force: for the tests.
  Eigen::VectorXd acceleration(const Eigen::VectorXd & q, const Eigen::VectorXd & v);

private:
  void accel(const Eigen::VectorXd & q, const Eigen::VectorXd & v, Eigen::VectorXd & a);
  bool diverged() const;
  void update_kinematics();

  std::unique_ptr<PlantDynamics> dyn_;
  int n_ = 0;
  Eigen::Matrix<double, 3, 2> basis_;
  Eigen::Vector3d origin_;
  Eigen::Matrix3d R_handle_ = Eigen::Matrix3d::Identity();  // handle frame's orientation at the state
  Eigen::VectorXd neg_damping_, umax_, q_, v_, q0_, su_, tau_, qs_, ua_;
  Eigen::VectorXd acc_[4], vel_[4];
  std::vector<int> active_;
  double * x_ = nullptr;
  double * kin_ = nullptr;
  double * u_applied_ = nullptr;
  double * f_applied_ = nullptr;
  double f_[2] = {0.0, 0.0};
  double h_ = 0.0;
  int substeps_ = 1;
  double max_velocity_ = INFINITY, max_excursion_ = INFINITY;
  Eigen::MatrixXd jac_;
  Eigen::Vector2d pos_ = Eigen::Vector2d::Zero(), vel_h_ = Eigen::Vector2d::Zero();
};

}  // namespace comanip
