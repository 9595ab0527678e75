// The controller's cycle (controller.hpp): construction, reset, the period's chain of parts, the feedforward.
// The IK is in ik.cpp, the gain schedule and the workspace guard in schedule.cpp.

#include "controller.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include "arm_model.hpp"

#include <cfloat>
#include <cmath>
#include <stdexcept>
#include <string>

namespace comanip {

// The arm's Pinocchio model and what the feedforward's passive column of M needs of it: the joint that carries
// the passive coordinate, the joints of its subtree and each joint's motion subspace (a constant unit motion:
// the arm has revolute joints only, one coordinate each).
struct ArmDynamics {
  ArmDynamics(const pinocchio::Model & arm, int passive) : model(arm), in_subtree(arm.njoints, false)
  {
    const pinocchio::Data data(model);
    subspace.resize(model.njoints, pinocchio::Motion::Zero());
    for (int j = 1; j < model.njoints; ++j)
    {
      if (model.nvs[j] != 1)
        throw std::invalid_argument("ControllerModel: every joint of the arm must have one coordinate (revolute)");
      subspace[j] = pinocchio::Motion(data.joints[j].S().matrix().col(0));
      if (model.idx_vs[j] == passive)
        passive_joint = j;
      in_subtree[j] = j == passive_joint || (j > passive_joint && in_subtree[model.parents[j]]);
    }
  }
  pinocchio::Model model;
  int passive_joint = 0;
  std::vector<bool> in_subtree;  // per joint: in the passive joint's subtree (the passive one included)
  PINOCCHIO_ALIGNED_STD_VECTOR(pinocchio::Motion) subspace;
};

struct ArmDynamicsData {
  explicit ArmDynamicsData(const ArmDynamics & dynamics)
  : data(dynamics.model), acceleration(dynamics.model.njoints, pinocchio::Motion::Zero()),
    force(dynamics.model.njoints, pinocchio::Force::Zero()), m_p(Eigen::VectorXd::Zero(dynamics.model.nv))
  {
  }
  pinocchio::Data data;
  // the passive column's recursion: per joint the acceleration and force, and the column M[:, p]
  PINOCCHIO_ALIGNED_STD_VECTOR(pinocchio::Motion) acceleration;
  PINOCCHIO_ALIGNED_STD_VECTOR(pinocchio::Force) force;
  Eigen::VectorXd m_p;
};

namespace {

// Pinocchio's algorithms are called with the argument types of the instantiations precompiled into
// libpinocchio_default.so (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION declares them extern).
using CRef = Eigen::Ref<const Eigen::VectorXd>;

constexpr double TWO_PI = 2.0 * M_PI;

// x wrapped to (-pi, pi] (Python's round: half to even, as nearbyint in the default rounding mode); NaN and
// +-inf are returned as they are (the cycle flags them)
double wrap(double x)
{
  return std::isfinite(x) ? x - TWO_PI * std::nearbyint(x * (1.0 / TWO_PI)) : x;
}

void require(bool ok, const std::string & what)
{
  if (!ok)
    throw std::invalid_argument("ControllerModel: " + what);
}

// The passive column of the mass matrix, M[:, p]: what rnea computes for the arm without gravity, at rest
// (q' = 0), with the unit acceleration of the passive joint alone (comanip/control/feedforward.py), on the joint
// placements data.liMi of the rnea just run at the same q. At rest the velocity terms vanish and outside the
// passive joint's subtree the accelerations are zero, so the forward pass runs over that subtree only and the
// backward pass is the force's transport to the root: O(n), without the kinematics of a second rnea.
void passive_column(const ArmDynamics & dynamics, const pinocchio::Data & data, ArmDynamicsData & w)
{
  const pinocchio::Model & model = dynamics.model;
  const int p = dynamics.passive_joint;
  for (int j = 1; j < model.njoints; ++j)
  {
    if (!dynamics.in_subtree[j])
    {
      w.force[j].setZero();
      continue;
    }
    w.acceleration[j] = j == p ? dynamics.subspace[j] : data.liMi[j].actInv(w.acceleration[model.parents[j]]);
    w.force[j] = model.inertias[j] * w.acceleration[j];
  }
  for (int j = model.njoints - 1; j >= 1; --j)
  {
    w.m_p[model.idx_vs[j]] = dynamics.subspace[j].dot(w.force[j]);
    if (model.parents[j] > 0)
      w.force[model.parents[j]] += data.liMi[j].act(w.force[j]);
  }
  // rnea's rotor inertia term, armature .* a: with a = e_p, the passive joint's own
  const int ip = model.idx_vs[p];
  w.m_p[ip] += model.armature[ip];
}

}  // namespace

ControllerData::ControllerData(const ControllerModel & model)
: owner(&model), dynamics(std::make_shared<ArmDynamicsData>(model.dynamics())),
  otg(model.otg_settings(), model.dim())
{
  const int n = model.n(), na = model.na();
  input.q = Eigen::VectorXd::Zero(n);
  input.v = Eigen::VectorXd::Zero(n);
  for (auto * x : {&output.tau, &output.u, &output.u_ff, &output.u_fb, &output.operator_torque})
    *x = Eigen::VectorXd::Zero(na);
  for (auto * x : {&output.q_ref, &output.v_ref, &output.error, &output.v_error})
    *x = Eigen::VectorXd::Zero(n);
  for (auto * x : {&ik_q, &ik_v, &posture, &qa, &va, &aa, &aa_prev, &k_at, &q_prev, &v_prev, &jx, &jy, &scratch,
                   &ahead, &push})
    *x = Eigen::VectorXd::Zero(na);
  for (auto * x : {&qm, &vm, &am})
    *x = Eigen::VectorXd::Zero(n);
  K = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>::Zero(na, 2 * n);
  weights = Eigen::VectorXd::Zero(1 << model.settings().axes.size());
  x_error = Eigen::VectorXd::Zero(2 * n);
}

ControllerModel::ControllerModel(const ArmModel & arm, const ControllerSettings & s, const OTGSettings & otg)
: dynamics_(std::make_shared<const ArmDynamics>(arm.model, s.passive)), s_(s), otg_(otg)
{
  n_ = dynamics_->model.nv;
  na_ = n_ - 1;
  const auto nu = static_cast<std::size_t>(na_), nx = static_cast<std::size_t>(n_);
  require(na_ >= 1 && na_ <= MAX_ACTIVE, "the arm needs one passive and 1 to 64 active joints");
  require(s.dt > 0.0, "dt must be > 0 [s]");
  require(s.active.size() == nu && s.passive >= 0 && s.passive < n_, "one active index per active joint, a passive index");
  for (int i : s.active)
    require(i >= 0 && i < n_ && i != s.passive, "an active index is out of range");
  require(s.order.size() == nx, "the control order has one index per joint");
  require(s.damping.size() == nx, "one damping value per joint");
  require(s.effort_limit.size() == nu, "one effort limit per active joint");
  require(s.ik >= IK_ARC && s.ik <= IK_REDUNDANT, "ik is 0 (arc), 1 (two-link) or 2 (redundant)");
  require((s.ik == IK_ARC) == (na_ == 1), "the arc IK is for one active joint, the others for two or more");
  require(s.ik != IK_TWO_LINK || na_ == 2, "the two-link IK needs two active joints");
  if (na_ > 1)
  {
    require(!s.chain.empty() && s.sigma.size() == s.chain.size() && s.seg_x.size() == s.chain.size()
              && s.seg_y.size() == s.chain.size(), "one sign and one segment per joint of the chain");
    for (int k : s.chain)
      require(k >= 0 && k < na_, "a chain joint is not an active joint");
  }
  require(s.posture.empty() || s.posture.size() == nu, "the posture has one angle per active joint");
  require(s.axes.size() == nu && s.hold.size() == nu, "one schedule axis and one hold step per active joint");
  std::size_t points = 1;
  for (const auto & a : s.axes)
  {
    require(!a.empty(), "every schedule axis has a breakpoint");
    points *= a.size();
  }
  gain_size_ = na_ * 2 * n_;
  require(s.gains.size() == points * static_cast<std::size_t>(gain_size_), "na x 2n gains per grid point");
  require(s.valid.size() == points, "one valid flag per grid point");
  if (s.guard)
    require(s.guard_lo.size() == nu && s.guard_hi.size() == nu && s.guard_vmax.size() == nu,
            "the guard has one range and one speed bound per active joint");
  // grid strides (C order) and, per corner of a cell of the live axes, its row offset
  strides_.assign(nu, 1);
  for (int k = na_ - 2; k >= 0; --k)
    strides_[k] = strides_[k + 1] * static_cast<int>(s.axes[k + 1].size());
  for (int k = 0; k < na_; ++k)
    if (s.axes[k].size() > 1)
      live_.push_back(k);
  corner_offset_.assign(1, 0);
  for (int ax : live_)
  {
    const std::size_t m = corner_offset_.size();
    for (std::size_t c = 0; c < m; ++c)
      corner_offset_.push_back(corner_offset_[c] + strides_[ax]);
  }
  OTG check(otg_, dim());  // the generator's settings are checked by its own constructor
}

void ControllerModel::reset(ControllerData & d, const double * q0, const double * handle) const
{
  const double s0 = 0.0;
  d.otg.reset(na_ == 1 ? &s0 : handle, NAN);
  for (int k = 0; k < na_; ++k)
  {
    const double q = q0[s_.active[k]];
    d.ik_q[k] = q;
    d.ik_v[k] = 0.0;
    d.posture[k] = s_.posture.empty() ? q : s_.posture[k];
    d.q_prev[k] = q;
    d.v_prev[k] = 0.0;
  }
  d.theta0 = q0[s_.active[0]];
  d.singular = false;
  if (s_.ik == IK_TWO_LINK)
  {
    d.q1 = d.ik_q[0];
    d.q2 = d.ik_q[1];
    d.elbow = std::sin(s_.s2 * d.q2 + s_.bw - s_.bu) >= 0.0 ? 1.0 : -1.0;
  }
  d.qp = q0[s_.passive];
  d.vp = 0.0;
  d.ap_prev = 0.0;
  d.first = true;
  d.have_gain = false;
  d.blocked = false;
  d.stopped = true;
  CycleOutput & out = d.output;
  for (auto * x : {&out.tau, &out.u, &out.u_ff, &out.u_fb, &out.operator_torque, &out.error, &out.v_error,
                   &out.v_ref})
    x->setZero();
  for (int i = 0; i < n_; ++i)
    out.q_ref[i] = q0[i];
  out.t = 0.0;
  out.status = OK;
  out.task = TaskReference{};
  if (na_ > 1)
  {
    out.task.position[0] = handle[0];
    out.task.position[1] = handle[1];
  }
}

double ControllerModel::arc_force(const CycleInput & in) const
{
  // the signed force along the handle's arc at the measured angle: <F, t>, t = (dx/dtheta) / r
  const double psi = s_.arc_sign * in.q[s_.active[0]];
  double c = NAN, sn = NAN;  // a measured angle of +-inf or NaN: the force along the tangent is unknown
  if (std::isfinite(psi))
  {
    c = std::cos(psi);
    sn = std::sin(psi);
  }
  return s_.arc_sign * (in.force[0] * -(sn * s_.arc_dx + c * s_.arc_dy) + in.force[1] * (c * s_.arc_dx - sn * s_.arc_dy))
         / s_.arc_r;
}

void ControllerModel::task_input(ControllerData & d, const CycleInput & in, TaskInput & task_in) const
{
  const double fx = in.force[0], fy = in.force[1];
  task_in.t = in.t;
  task_in.fresh = in.fresh;
  if (na_ == 1)
  {
    const double f = arc_force(in);
    task_in.force[0] = f;
    task_in.force[1] = 0.0;
    if (s_.guard)
    {
      const double * q = d.q_prev.data();
      const double * v = d.v_prev.data();
      if (!d.blocked)
      {
        if (blocks(d, q, v))
          task_in.force[0] = 0.0;
      }
      else
      {
        const double push = std::copysign(s_.guard_rate, f);
        if (d.stopped && f != 0.0 && !violation(d, q, &push))
          d.blocked = false;
        else
          task_in.force[0] = 0.0;
      }
    }
    return;
  }
  task_in.force[0] = fx;
  task_in.force[1] = fy;
  const double * q = d.q_prev.data();
  if (!d.blocked)
  {
    if (blocks(d, q, d.v_prev.data()))
      task_in.force[0] = task_in.force[1] = 0.0;
  }
  else if (d.stopped && allowed(d, q, fx, fy))
    d.blocked = false;
  else
    task_in.force[0] = task_in.force[1] = 0.0;
}

std::uint32_t ControllerModel::update(ControllerData & d, const CycleInput & in, CycleOutput & out) const
{
  if (!(d.otg.time() <= in.t && in.t <= DBL_MAX))  // refused before anything changes
    return OTG_INVALID_TIME;
  TaskInput task_in{};
  task_input(d, in, task_in);
  d.otg.update(task_in, out.task);
  return follow(d, in, out.task, out);
}

std::uint32_t ControllerModel::update_with_reference(
  ControllerData & d, const CycleInput & in, const TaskReference & task, CycleOutput & out) const
{
  TaskInput task_in{};
  task_input(d, in, task_in);  // the guard's latch, as the whole cycle keeps it
  out.task = task;
  return follow(d, in, out.task, out);
}

std::uint32_t ControllerModel::follow(
  ControllerData & d, const CycleInput & in, const TaskReference & task, CycleOutput & out) const
{
  std::uint32_t status = task.fault != 0 ? FAULT : OK;
  d.stopped = task.phase == OTGPhase::STOP;  // the guard may release a latched block next period
  solve_ik(d, task);
  if (d.singular)
    status |= IK_SINGULAR;
  d.q_prev = d.qa;
  d.v_prev = d.va;
  feedforward(d, out.u_ff, out.q_ref, out.v_ref);
  // the held gain, interpolated again once the active reference has moved by more than the hold step
  bool stale = !d.have_gain;
  for (int k = 0; k < na_ && !stale; ++k)
  {
    const double step = d.qa[k] - d.k_at[k];
    stale = step > s_.hold[k] || -step > s_.hold[k];
  }
  if (stale)
  {
    interpolate_gain(d);
    d.k_at = d.qa;
    d.have_gain = true;
  }
  if (d.clamped)
    status |= SCHEDULE_CLAMPED;
  // x - x_d in model order, positions wrapped; then in the control order for the gain
  for (int i = 0; i < n_; ++i)
  {
    out.error[i] = wrap(in.q[i] - out.q_ref[i]);
    out.v_error[i] = in.v[i] - out.v_ref[i];
  }
  for (int c = 0; c < n_; ++c)
  {
    d.x_error[c] = out.error[s_.order[c]];
    d.x_error[n_ + c] = out.v_error[s_.order[c]];
  }
  out.u_fb.noalias() = d.K * d.x_error;
  // the operator's joint torque (J^T F)_active at the measured configuration
  if (na_ == 1)
    out.operator_torque[0] = s_.arc_r * arc_force(in);  // <F, dx/dtheta> = r <F, t>
  else
    joint_torque(in.q, in.force[0], in.force[1], out.operator_torque);
  bool invalid = false;
  for (int k = 0; k < na_; ++k)
    invalid = invalid || !std::isfinite(out.u_fb[k]) || !std::isfinite(out.operator_torque[k]);
  if (invalid)  // a measurement is not finite: feedforward only (the generator faults on a non-finite force)
  {
    out.u_fb.setZero();
    out.operator_torque.setZero();
    status |= MEASUREMENT_INVALID;
  }
  // U = U_d + K (x - x_d); tau = U - (J^T F)_active when compensating; clipped to the effort limits
  bool saturated = false;
  for (int k = 0; k < na_; ++k)
  {
    const double u = out.u_ff[k] + out.u_fb[k];
    out.u[k] = u;
    double cmd = s_.compensate ? u - out.operator_torque[k] : u;
    if (s_.saturate)
    {
      const double m = s_.effort_limit[k];
      if (cmd > m) { cmd = m; saturated = true; }
      else if (cmd < -m) { cmd = -m; saturated = true; }
    }
    out.tau[k] = cmd;
  }
  if (saturated)
    status |= SATURATED;
  if (d.blocked)
    status |= WORKSPACE_LIMITED;
  out.t = in.t;
  out.status = status;
  return status;
}

void ControllerModel::feedforward(
  ControllerData & d, Eigen::VectorXd & u_ff, Eigen::VectorXd & q_ref, Eigen::VectorXd & v_ref) const
{
  // the midpoint scheme of comanip/control/feedforward.py: the active reference extrapolated to the middle of
  // the period with the jerk (a[k] - a[k-1]) / dt (0 at the first period), the passive state with the previous
  // passive acceleration (at the first period: with the result of a first evaluation); there
  // a_p = -(rnea_p + d_p v_p) / M_pp and U_d = rnea_a + D_a v_a + M_ap a_p, with the column M[:, p] of
  // passive_column; then the passive reference is advanced over the period with that constant acceleration
  const double dt = s_.dt, h = 0.5 * dt, hh = 0.5 * h * h;
  const int p = s_.passive;
  // no previous acceleration at the first period: no jerk, and one more evaluation for the passive one
  const int passes = d.first ? 2 : 1;
  const bool jerk = !d.first;
  d.first = false;
  for (int k = 0; k < na_; ++k)
  {
    const int i = s_.active[k];
    const double a = d.aa[k], j = jerk ? (a - d.aa_prev[k]) / dt : 0.0;
    d.qm[i] = d.qa[k] + h * d.va[k] + hh * a;
    d.vm[i] = d.va[k] + h * a + hh * j;
    d.am[i] = a + h * j;
    d.aa_prev[k] = a;
  }
  d.am[p] = 0.0;
  const pinocchio::Model & model = dynamics_->model;
  ArmDynamicsData & dyn = *d.dynamics;
  const Eigen::VectorXd & tau = dyn.data.tau, & m_p = dyn.m_p;
  const double qp = d.qp, vp = d.vp;
  double ap = 0.0;
  for (int pass = 0; pass < passes; ++pass)
  {
    const double ap0 = d.ap_prev;
    d.qm[p] = qp + h * vp + hh * ap0;
    d.vm[p] = vp + h * ap0;
    pinocchio::rnea(model, dyn.data, CRef(d.qm), CRef(d.vm), CRef(d.am));
    passive_column(*dynamics_, dyn.data, dyn);
    ap = -(tau[p] + s_.damping[p] * d.vm[p]) / m_p[p];
    d.ap_prev = ap;
  }
  for (int k = 0; k < na_; ++k)
  {
    const int i = s_.active[k];
    u_ff[k] = tau[i] + s_.damping[i] * d.vm[i] + m_p[i] * ap;
    q_ref[i] = d.qa[k];
    v_ref[i] = d.va[k];
  }
  q_ref[p] = qp;
  v_ref[p] = vp;
  d.qp = qp + dt * (vp + 0.5 * dt * ap);
  d.vp = vp + dt * ap;
}

}  // namespace comanip
