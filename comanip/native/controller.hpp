// The co-manipulation controller's cycle in C++ (the "native" backend of comanip.control): the same formulas as
// the Python controller (comanip/control/controller.py, ik.py, feedforward.py, schedule.py, guard.py), which is
// the specification this code is tested against (tests/test_backends.py).
//
// Per period (ControllerModel::update):
//   1. force preprocessing: with one active joint the signed force along the handle's arc at the measured angle;
//      the workspace guard's filter (it hides the force from the generator before a joint limit, a singularity
//      or a left-out cell of the gain schedule);
//   2. the trajectory generator (comanip::OTG, otg.hpp);
//   3. the IK (arc; exact two-link; redundant with a null-space posture task);
//   4. the feedforward: the passive joint's reference integrated by the midpoint scheme, U_d from the active
//      rows (one rnea per period and, on its joint placements, the passive column of M: O(n));
//   5. the gain, interpolated multilinearly on the schedule's grid (clamped) and held until the reference has
//      moved by the hold step;
//   6. U = U_d + K (x - x_d) with wrapped position errors, (J^T F)_active at the measured configuration,
//      tau = U - (J^T F)_active (compensation), clipped to the effort limits (saturation); the Status flags.
// The model is built once (ControllerModel); the data (ControllerData) holds every buffer and state; `update`
// allocates nothing, throws nothing and does no I/O. Pinocchio's headers stay in controller.cpp (the arm's
// dynamics are held through ArmDynamics there), so that the other parts compile without them.
#pragma once

#include <Eigen/Core>

#include <cstdint>
#include <memory>
#include <vector>

#include "cycle.hpp"
#include "otg.hpp"

namespace comanip {

class ArmModel;        // arm_model.hpp
struct ArmDynamics;    // controller.cpp: the arm's Pinocchio model
struct ArmDynamicsData;  // controller.cpp: its Pinocchio data

// Most active joints the controller takes (its per-period scratch on the chain is on the stack).
constexpr int MAX_ACTIVE = 64;

enum IKKind : int { IK_ARC = 0, IK_TWO_LINK = 1, IK_REDUNDANT = 2 };

// Everything the Python model computed (geometry, schedule, limits), handed over once.
struct ControllerSettings {
  double dt = 0.0;                 // control period [s]
  std::vector<int> active;         // model indices of the active joints (na)
  int passive = -1;                // model index of the passive joint
  std::vector<int> order;          // control order: model index of each coordinate (active..., passive)
  std::vector<double> damping;     // viscous damping per joint (n)
  std::vector<double> effort_limit;  // per active joint (na)
  bool compensate = true;          // tau = U - (J^T F)_active
  bool saturate = true;            // clip tau to the effort limits

  int ik = IK_ARC;
  // arc (one active joint): the axis' sign along the plane's normal, the handle's offset from the axis at
  // theta = 0 [m] and the radius [m]
  double arc_sign = 1.0, arc_dx = 0.0, arc_dy = 0.0, arc_r = 1.0;
  // planar chain (two or more active joints): the joints that carry the handle (indices into the active
  // joints), their signs, the in-plane segments from each axis to the next (the last: to the handle) at q = 0
  std::vector<int> chain;
  std::vector<double> sigma, seg_x, seg_y;
  double base_x = 0.0, base_y = 0.0, reach = 0.0;
  // exact two-link IK (comanip.control.ik.PlanarIK2)
  double L1 = 0.0, L2 = 0.0, link_base_x = 0.0, link_base_y = 0.0, bu = 0.0, bw = 0.0, s1 = 1.0, s2 = 1.0;
  double threshold = 0.02;         // |sin psi2| below which the two-link inverse is damped
  double lam_max = 0.0;            // largest damping [m] (both IKs)
  // redundant IK (comanip.control.ik.RedundantIK)
  double sig0 = 0.0, kp = 0.0, kd = 0.0, emax = 0.0, vmax_task = 0.0, kn = 0.0, dn = 0.0;
  std::vector<double> posture;     // fixed posture (na), or empty: the posture is the reset configuration

  // gain schedule: breakpoints per active joint, the gains at the grid points (C order over the grid, then the
  // na x 2n gain row-major), whether each point was designed (1) or left out (0), the hold step per joint
  std::vector<std::vector<double>> axes;
  std::vector<double> gains;
  std::vector<int> valid;
  std::vector<double> hold;

  // workspace guard (comanip.control.guard.WorkspaceGuard); `guard` false: none
  bool guard = false;
  bool guard_schedule = false;     // the schedule left points out: keep the reference away from their cells
  std::vector<double> guard_lo, guard_hi, guard_vmax;  // per active joint (limits with the margin)
  double guard_look = 0.0, guard_v0 = 0.0, guard_lam2 = 0.0, guard_rate = 0.0;
};

// Input of one period (comanip.cycle.CycleInput).
struct CycleInput {
  double t = 0.0;
  Eigen::VectorXd q, v;            // measured state (n), model order
  double force[2] = {0.0, 0.0};    // in-plane force at the handle [N]
  bool fresh = true;
};

// Output of one period (comanip.cycle.CycleOutput).
struct CycleOutput {
  double t = 0.0;
  Eigen::VectorXd tau, u, u_ff, u_fb, operator_torque;  // (na)
  Eigen::VectorXd q_ref, v_ref, error, v_error;          // (n), model order
  TaskReference task{};
  std::uint32_t status = OK;
};

class ControllerModel;

// Every buffer and state of one run of a ControllerModel.
struct ControllerData {
  explicit ControllerData(const ControllerModel & model);

  const ControllerModel * owner;   // the model this data was made for
  CycleInput input;
  CycleOutput output;
  std::shared_ptr<ArmDynamicsData> dynamics;  // rnea's workspaces
  OTG otg;
  // IK state: the arc's angle at s = 0; the two-link branch and last angles; the redundant IK's (q, v)
  double theta0 = 0.0, elbow = 1.0, q1 = 0.0, q2 = 0.0;
  Eigen::VectorXd ik_q, ik_v, posture;
  bool singular = false;
  // the active reference of this period (na)
  Eigen::VectorXd qa, va, aa;
  // feedforward: the passive reference at the next sample, the previous passive acceleration and active
  // acceleration (for the jerk), the midpoint (q, v, a)
  double qp = 0.0, vp = 0.0, ap_prev = 0.0;
  bool first = true;
  Eigen::VectorXd aa_prev, qm, vm, am;
  // gain schedule: the held gain (na x 2n, row-major), where it was interpolated, the cell weights
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> K;
  Eigen::VectorXd k_at, weights, x_error;
  bool have_gain = false, clamped = false;
  // guard: the latch, the previous period's active reference, the generator stopped (phase STOP) then
  bool blocked = false;
  Eigen::VectorXd q_prev, v_prev, jx, jy, scratch, ahead, push;
  bool stopped = true;
};

class ControllerModel {
public:
  ControllerModel(const ArmModel & arm, const ControllerSettings & settings, const OTGSettings & otg);

  int n() const { return n_; }
  int na() const { return na_; }
  int dim() const { return na_ == 1 ? 1 : 2; }
  const ControllerSettings & settings() const { return s_; }
  const OTGSettings & otg_settings() const { return otg_; }
  const ArmDynamics & dynamics() const { return *dynamics_; }

  // Start again at rest at q0 (n): the generator at STOP at `handle` (the handle's in-plane position at q0;
  // its arc length 0 in 1-D), the IK and the passive reference at q0.
  void reset(ControllerData & data, const double * q0, const double * handle) const;

  // One period: the whole cycle.
  std::uint32_t update(ControllerData & data, const CycleInput & in, CycleOutput & out) const;
  // One period given the generator's output of this period (everything but the generator; the guard's state
  // is still kept, and `task` is copied to out.task).
  std::uint32_t update_with_reference(
    ControllerData & data, const CycleInput & in, const TaskReference & task, CycleOutput & out) const;

private:
  // the signed force along the handle's arc at the measured angle (one active joint)
  double arc_force(const CycleInput & in) const;
  // the generator's input of this period (the force along the arc in 1-D; the guard's filter)
  void task_input(ControllerData & d, const CycleInput & in, TaskInput & task_in) const;
  std::uint32_t follow(ControllerData & d, const CycleInput & in, const TaskReference & task, CycleOutput & out) const;
  // parts (ik.cpp, schedule.cpp, guard.cpp)
  void solve_ik(ControllerData & d, const TaskReference & task) const;
  void solve_two_link(ControllerData & d, const TaskReference & task) const;
  void solve_redundant(ControllerData & d, const TaskReference & task) const;
  void feedforward(ControllerData & d, Eigen::VectorXd & u_ff, Eigen::VectorXd & q_ref, Eigen::VectorXd & v_ref) const;
  void joint_torque(const Eigen::VectorXd & q, double fx, double fy, Eigen::VectorXd & out) const;
  // the cell of `qa` (clamped), its corners' weights into d.weights; returns the cell's first grid row
  int cell_weights(ControllerData & d, const double * qa, bool & clamped) const;
  void interpolate_gain(ControllerData & d) const;
  double excluded_weight(ControllerData & d, const double * qa) const;
  bool violation(ControllerData & d, const double * qa, const double * va) const;
  bool blocks(ControllerData & d, const double * qa, const double * va) const;
  bool allowed(ControllerData & d, const double * qa, double fx, double fy) const;

  std::shared_ptr<const ArmDynamics> dynamics_;
  ControllerSettings s_;
  OTGSettings otg_;
  int n_ = 0, na_ = 0;
  std::vector<int> live_;          // axes with more than one breakpoint
  std::vector<int> strides_;       // grid strides per axis (rows of `gains`)
  std::vector<int> corner_offset_; // per corner of a cell (bit b: live axis b upper), its grid-row offset
  int gain_size_ = 0;              // na x 2n
};

}  // namespace comanip
