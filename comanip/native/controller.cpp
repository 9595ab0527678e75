// The controller's cycle (controller.hpp): construction, reset, the period's chain of parts, the feedforward.
// The IK is in ik.cpp, the gain schedule and the workspace guard in schedule.cpp.

#include "controller.hpp"

#include <pinocchio/multibody.hpp>

#include "arm_model.hpp"

#include <cfloat>
#include <cmath>
#include <stdexcept>
#include <string>

namespace comanip {

// The arm's inverse dynamics in its motion plane. Every joint axis is parallel to the plane's normal n (the arm's
// planarity, checked when it is loaded and again here), so each body turns about n and its points move in
// parallel planes: the torques about the joint axes, what rnea computes, depend only on the in-plane projections
// of the bodies' positions, accelerations and forces and on each inertia about n. Newton-Euler in the plane is
// rnea's recursion with three components per body instead of six: coordinates in an in-plane basis (e1, e2) with
// e1 x e2 = n, angles and moments about n, vectors in the world's orientation (no per-joint frames).
// The arm's Pinocchio model is read once, at its neutral configuration (q = 0); the cycle uses Pinocchio no more.

// One body and the joint that moves it.
struct PlanarBody {
  int parent = 0;             // parent joint (0: the base)
  int index = 0;              // the joint's coordinate in q, v (model order)
  double sign = 1.0;          // +1: the joint's axis along the normal, -1: against it
  double dx = 0.0, dy = 0.0;  // the joint's axis from the parent's axis at q = 0 [m]
  double cx = 0.0, cy = 0.0;  // the body's centre of mass from its joint's axis at q = 0 [m]
  double mass = 0.0;          // [kg]
  double inertia = 0.0;       // about the normal through the centre of mass [kg m^2]
  double armature = 0.0;      // the rotor inertia rnea adds on the joint's own acceleration [kg m^2]
};

// The arm's planar model, from its Pinocchio model: the bodies in Pinocchio's order (a parent before its
// children) and gravity in the plane.
struct ArmDynamics {
  ArmDynamics(const pinocchio::Model & model, int passive_index)
  : n(model.nv), passive(passive_index), bodies(model.njoints)
  {
    const pinocchio::Data data(model);
    // each joint's placement and axis in the world at q = 0 (a revolute joint's own motion is the identity there)
    std::vector<pinocchio::SE3> placement(model.njoints, pinocchio::SE3::Identity());
    std::vector<Eigen::Vector3d> axis(model.njoints, Eigen::Vector3d::Zero());
    for (int j = 1; j < model.njoints; ++j)
    {
      if (model.nvs[j] != 1 || model.nqs[j] != 1)
        throw std::invalid_argument("ControllerModel: every joint of the arm must have one coordinate (revolute)");
      placement[j] = placement[model.parents[j]] * model.jointPlacements[j];
      axis[j] = (placement[j].rotation() * data.joints[j].S().matrix().col(0).tail<3>()).normalized();
    }
    const Eigen::Vector3d normal = axis[1];
    const Eigen::Vector3d e1 = normal.unitOrthogonal();
    const Eigen::Vector3d e2 = normal.cross(e1);
    // the arm's loading refuses axes more than 1e-9 (|sin|) apart; this only guards against another caller
    for (int j = 2; j < model.njoints; ++j)
      if (axis[j].cross(normal).norm() > 1e-6)
        throw std::invalid_argument("ControllerModel: a joint axis is not parallel to the first one: the controller "
                                    "needs a planar arm (load it with comanip.model, which checks it)");
    gx = model.gravity.linear().dot(e1);
    gy = model.gravity.linear().dot(e2);
    for (int j = 1; j < model.njoints; ++j)
    {
      PlanarBody & b = bodies[j];
      const pinocchio::SE3 & M = placement[j];
      const pinocchio::Inertia & Y = model.inertias[j];
      b.parent = model.parents[j];
      b.index = model.idx_vs[j];
      b.sign = axis[j].dot(normal) > 0.0 ? 1.0 : -1.0;
      const Eigen::Vector3d d = M.translation() - placement[b.parent].translation();
      const Eigen::Vector3d c = M.rotation() * Y.lever();
      b.dx = d.dot(e1);
      b.dy = d.dot(e2);
      b.cx = c.dot(e1);
      b.cy = c.dot(e2);
      b.mass = Y.mass();
      const Eigen::Vector3d nj = M.rotation().transpose() * normal;  // the normal in the body's frame
      b.inertia = nj.dot(Y.inertia().matrix() * nj);
      b.armature = model.armature[b.index];
    }
  }
  int n = 0, passive = 0;
  double gx = 0.0, gy = 0.0;        // gravity in the plane [m/s^2]
  std::vector<PlanarBody> bodies;   // per joint of Pinocchio's model (entry 0: the base, unused)
};

// Two evaluations of the inverse dynamics at one configuration, side by side (one per lane of a Pair, the same
// operations on both): lane 0 rnea(q, v, a) with gravity, lane 1 rnea_0(q, 0, e_p) without, the passive column
// M[:, p] of the mass matrix.
using Pair = Eigen::Array2d;

// The recursion's state of one body.
struct PlanarBodyState {
  double angle = 0.0;          // the body's angle from q = 0 [rad]
  double c = 1.0, s = 0.0;     // its cos and sin
  double px = 0.0, py = 0.0;   // the joint's axis from the parent's axis [m]
  double rx = 0.0, ry = 0.0;   // the centre of mass from the joint's axis [m]
  Pair qdd = Pair::Zero();     // the joint's own acceleration: (a_j, 1 at the passive joint else 0) [rad/s^2]
  Pair w = Pair::Zero(), alpha = Pair::Zero();  // angular velocity and acceleration [rad/s, rad/s^2]
  Pair ax = Pair::Zero(), ay = Pair::Zero();    // the acceleration of the joint's axis [m/s^2] (gravity: upwards)
  Pair fx = Pair::Zero(), fy = Pair::Zero(), moment = Pair::Zero();  // the joint's load: force [N], moment [N m]
};

struct ArmDynamicsData {
  explicit ArmDynamicsData(const ArmDynamics & dynamics)
  : bodies(dynamics.bodies.size()), tau(Eigen::VectorXd::Zero(dynamics.n)), m_p(Eigen::VectorXd::Zero(dynamics.n))
  {
  }
  std::vector<PlanarBodyState> bodies;  // per joint (entry 0: the base)
  Eigen::VectorXd tau;   // the inverse dynamics at the midpoint (n)
  Eigen::VectorXd m_p;   // the passive column of the mass matrix M[:, p] (n)
};

namespace {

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

// rnea(q, v, a) with gravity into w.tau and rnea_0(q, 0, e_p) = M[:, p] into w.m_p (q, v, a in model order).
// The forward pass turns each body's segments with its parent's and its own angle, and carries the angular
// velocity and acceleration and the axis' acceleration from the base (moving up at -g); each body's centre of
// mass then needs the force m a_c and, about the body's axis, the moment I alpha + r x m a_c. The backward pass
// adds each body's force and moment (about the parent's axis: + p x f) into its parent's. In the plane
// u x w = u_x w_y - u_y w_x (along the normal) and alpha x u = alpha (-u_y, u_x).
void planar_inverse_dynamics(const ArmDynamics & dynamics, const Eigen::VectorXd & q, const Eigen::VectorXd & v,
                             const Eigen::VectorXd & a, ArmDynamicsData & w)
{
  const std::vector<PlanarBody> & bodies = dynamics.bodies;
  const int nb = static_cast<int>(bodies.size());
  w.bodies[0].ax = Pair(-dynamics.gx, 0.0);
  w.bodies[0].ay = Pair(-dynamics.gy, 0.0);
  for (int j = 1; j < nb; ++j)
  {
    const PlanarBody & b = bodies[j];
    const PlanarBodyState & parent = w.bodies[b.parent];
    PlanarBodyState & x = w.bodies[j];
    x.angle = parent.angle + b.sign * q[b.index];
    x.c = std::cos(x.angle);
    x.s = std::sin(x.angle);
    x.px = parent.c * b.dx - parent.s * b.dy;  // turned with the parent body
    x.py = parent.s * b.dx + parent.c * b.dy;
    x.rx = x.c * b.cx - x.s * b.cy;            // turned with the body
    x.ry = x.s * b.cx + x.c * b.cy;
    const Pair w2 = parent.w * parent.w;
    x.ax = parent.ax - parent.alpha * x.py - w2 * x.px;
    x.ay = parent.ay + parent.alpha * x.px - w2 * x.py;
    x.w = parent.w + b.sign * Pair(v[b.index], 0.0);
    x.qdd = Pair(a[b.index], b.index == dynamics.passive ? 1.0 : 0.0);
    x.alpha = parent.alpha + b.sign * x.qdd;
    const Pair wb2 = x.w * x.w;
    x.fx = b.mass * (x.ax - x.alpha * x.ry - wb2 * x.rx);
    x.fy = b.mass * (x.ay + x.alpha * x.rx - wb2 * x.ry);
    x.moment = b.inertia * x.alpha + x.rx * x.fy - x.ry * x.fx;
  }
  for (int j = nb - 1; j >= 1; --j)
  {
    const PlanarBody & b = bodies[j];
    const PlanarBodyState & x = w.bodies[j];
    const Pair tau = b.sign * x.moment + b.armature * x.qdd;
    w.tau[b.index] = tau[0];
    w.m_p[b.index] = tau[1];
    if (b.parent > 0)
    {
      PlanarBodyState & parent = w.bodies[b.parent];
      parent.fx += x.fx;
      parent.fy += x.fy;
      parent.moment += x.moment + x.px * x.fy - x.py * x.fx;
    }
  }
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
  n_ = dynamics_->n;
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
  // a_p = -(rnea_p + d_p v_p) / M_pp and U_d = rnea_a + D_a v_a + M_ap a_p, with the column
  // M[:, p] = rnea_0(q, 0, e_p) (gravity-free, at rest) on the same kinematics; then the passive reference is
  // advanced over the period with that constant acceleration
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
  const ArmDynamics & arm = *dynamics_;
  ArmDynamicsData & dyn = *d.dynamics;
  const Eigen::VectorXd & tau = dyn.tau, & m_p = dyn.m_p;
  const double qp = d.qp, vp = d.vp;
  double ap = 0.0;
  for (int pass = 0; pass < passes; ++pass)
  {
    const double ap0 = d.ap_prev;
    d.qm[p] = qp + h * vp + hh * ap0;
    d.vm[p] = vp + h * ap0;
    planar_inverse_dynamics(arm, d.qm, d.vm, d.am, dyn);  // tau and M[:, p]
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
