// comanip._native's plant part and the module definition: the nonlinear plant's control period (ABA, RK4), the
// arm's compiled model (ArmModel, shared with the controller: arm_model.hpp) and the log's message texts. The
// trajectory generator (otg*.cpp) and the control cycle (controller.cpp, ik.cpp, schedule.cpp) are bound in
// their own files.
//
// The Python plant (comanip/sim/plant.py) spends most of a 1 ms period in interpreter overhead around four
// `aba` calls; this module runs the same period in one call. The model is rebuilt here from the Python
// model's own joints, placements and inertias (comanip only loads revolute joints), and the tests check
// that it gives Pinocchio's Python `aba` to round-off on every robot comanip ships.
//
// Per period (`step`):
//   1. clip the active torques to the effort limits (zero-order hold over the period);
//   2. turn the operator's in-plane force into the handle frame at the start of the period and hold it
//      there: a spatial force on the handle's parent joint, in that joint's frame (ABA's `fext`);
//   3. `substeps` classic RK4 steps of  M q̈ + h = S u − D q̇ + Jᵀ F  (ABA on each stage);
//   4. the divergence checks, and the handle's kinematics at the new state for the next period.
// No allocation happens in `step`: every buffer is sized in the constructor.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include "arm_model.hpp"

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <charconv>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace nb = nanobind;

namespace {

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using VecX = Eigen::VectorXd;
// Pinocchio's algorithms are called with the argument types of the instantiations compiled into
// libpinocchio_default.so (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION declares them extern): vectors as
// Eigen::Ref<const VectorXd>, so this file instantiates none of them itself.
using CRef = Eigen::Ref<const VecX>;
using Mat6X = Eigen::Matrix<double, 6, Eigen::Dynamic>;
// a float64 vector owned by Python, shared with the plant (no copy per call)
using Vec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Mat = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using MatC = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Vec64 = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// Joint kinds, as the Python side encodes them.
enum JointKind { RX = 0, RY = 1, RZ = 2, REVOLUTE_UNALIGNED = 3 };

// Divergence codes returned by `step` (bits 1.. of the result; bit 0 is "saturated").
enum Status { OK = 0, NOT_FINITE = 1, TOO_FAST = 2, RUNAWAY = 3 };

pinocchio::SE3 to_se3(const Eigen::Matrix4d & h)
{
  return pinocchio::SE3(h.topLeftCorner<3, 3>(), h.topRightCorner<3, 1>());
}

}  // namespace

// comanip::ArmModel (arm_model.hpp): its one definition, so that the model-building templates stay here.
comanip::ArmModel::ArmModel(
  const std::vector<int> & parents, const std::vector<int> & kinds, const Eigen::MatrixXd & axes,
  const std::vector<Eigen::Matrix4d> & placements, const Eigen::VectorXd & masses, const Eigen::MatrixXd & levers,
  const std::vector<Eigen::Matrix3d> & rotational_inertias, const Eigen::VectorXd & armature,
  const Eigen::Vector3d & gravity)
{
  const std::size_t nj = parents.size();
  if (kinds.size() != nj || placements.size() != nj || rotational_inertias.size() != nj
      || static_cast<std::size_t>(masses.size()) != nj || static_cast<std::size_t>(levers.rows()) != nj
      || static_cast<std::size_t>(axes.rows()) != nj)
    throw std::invalid_argument("ArmModel: one parent, kind, axis, placement and inertia per joint");
  for (std::size_t k = 0; k < nj; ++k)
  {
    const pinocchio::SE3 placement = to_se3(placements[k]);
    const std::string name = "j" + std::to_string(k + 1);
    pinocchio::JointIndex id;
    switch (kinds[k])
    {
    case RX: id = model.addJoint(parents[k], pinocchio::JointModelRX(), placement, name); break;
    case RY: id = model.addJoint(parents[k], pinocchio::JointModelRY(), placement, name); break;
    case RZ: id = model.addJoint(parents[k], pinocchio::JointModelRZ(), placement, name); break;
    case REVOLUTE_UNALIGNED:
      id = model.addJoint(
        parents[k], pinocchio::JointModelRevoluteUnaligned(axes.row(k).transpose()), placement, name);
      break;
    default: throw std::invalid_argument("ArmModel: unsupported joint kind " + std::to_string(kinds[k]));
    }
    model.inertias[id] = pinocchio::Inertia(masses[k], levers.row(k).transpose(), rotational_inertias[k]);
  }
  if (armature.size() != model.nv)
    throw std::invalid_argument("ArmModel: one armature value per joint");
  model.armature = armature;
  model.gravity = pinocchio::Motion(gravity, Eigen::Vector3d::Zero());
}

namespace {

using comanip::ArmModel;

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
    int substeps)
  : model_(arm.model)
  {
    const std::size_t nj = static_cast<std::size_t>(model_.njoints - 1);
    if (!(dt > 0) || substeps < 1)
      throw std::invalid_argument("Rk4Plant: dt must be > 0 and substeps >= 1");
    n_ = model_.nv;
    if (damping.size() != n_)
      throw std::invalid_argument("Rk4Plant: one damping value per joint");
    if (handle_joint < 1 || handle_joint > static_cast<int>(nj))
      throw std::invalid_argument("Rk4Plant: the handle's parent joint is not in the model");
    handle_joint_ = handle_joint;
    jMf_ = to_se3(handle_placement);
    handle_frame_ = model_.addFrame(
      pinocchio::Frame("handle", handle_joint, jMf_, pinocchio::OP_FRAME));
    data_ = Data(model_);
    if (plane_basis.rows() != 3 || plane_basis.cols() != 2)
      throw std::invalid_argument("Rk4Plant: the plane basis is 3 x 2");
    basis_ = plane_basis;
    origin_ = plane_origin;
    neg_damping_ = -damping;
    active_ = active;
    for (int i : active_)
      if (i < 0 || i >= n_)
        throw std::invalid_argument("Rk4Plant: an active index is out of range");
    if (effort_limit.size() != 0 && effort_limit.size() != static_cast<Eigen::Index>(active_.size()))
      throw std::invalid_argument("Rk4Plant: one effort limit per active joint, or none");
    umax_ = effort_limit;
    h_ = dt / substeps;
    substeps_ = substeps;
    q_ = VecX::Zero(n_);
    v_ = VecX::Zero(n_);
    q0_ = VecX::Zero(n_);
    su_ = VecX::Zero(n_);
    tau_ = VecX::Zero(n_);
    for (auto * x : {&qs_, &vs_}) *x = VecX::Zero(n_);
    for (auto & a : acc_) a = VecX::Zero(n_);
    for (auto & a : vel_) a = VecX::Zero(n_);
    fext_.assign(model_.njoints, pinocchio::Force::Zero());
    J6_ = Mat6X::Zero(6, n_);
    jac_ = Eigen::MatrixXd::Zero(2, n_);
    update_kinematics();
  }

  int n() const { return n_; }

  void set_limits(double max_velocity, double max_excursion)
  {
    max_velocity_ = max_velocity;
    max_excursion_ = max_excursion;
  }

  // Set the state (and the origin of the excursion check) and the handle's kinematics there.
  void reset(const VecX & q, const VecX & v)
  {
    if (q.size() != n_ || v.size() != n_)
      throw std::invalid_argument("Rk4Plant.reset: q and v need one value per joint");
    q_ = q;
    v_ = v;
    q0_ = q;
    update_kinematics();
    write_outputs();
  }

  // The Python arrays `step` writes into (bound once: no conversion per period): the state `x` (q then v,
  // 2n values), the handle's kinematics `kin` (position 2, velocity 2, Jacobian 2 x n row-major) and the
  // applied torques `u_applied` (one per active joint) and force `f_applied` (2).
  void bind(Vec x, Vec kin, Vec u_applied, Vec f_applied)
  {
    if (x.shape(0) != static_cast<std::size_t>(2 * n_) || kin.shape(0) != static_cast<std::size_t>(4 + 2 * n_)
        || u_applied.shape(0) != active_.size() || f_applied.shape(0) != 2)
      throw std::invalid_argument(
        "Rk4Plant.bind: x needs 2n values, kin 4 + 2n, u_applied one per active joint, f_applied 2");
    x_ = x;
    kin_ = kin;
    u_applied_ = u_applied;
    f_applied_ = f_applied;
    write_outputs();
  }

  // One control period: active torques u [N m] (held), the operator's in-plane force f = (fx, fy) [N].
  // Writes the bound arrays; returns saturated (bit 0) | status << 1.
  int step(Vec u, Vec f)
  {
    const std::size_t m = active_.size();
    if (!x_.is_valid())
      throw std::invalid_argument("Rk4Plant.step: bind the output arrays first");
    if (u.shape(0) != m || f.shape(0) != 2)
      throw std::invalid_argument("Rk4Plant.step: u needs one torque per active joint, f two components");
    const double fx = f.data()[0], fy = f.data()[1];
    f_applied_.data()[0] = fx;
    f_applied_.data()[1] = fy;
    const double * ud = u.data();
    double * ua = u_applied_.data();
    bool saturated = false;
    for (std::size_t k = 0; k < m; ++k)
    {
      double val = ud[k];
      if (umax_.size())
      {
        const double lim = umax_[static_cast<Eigen::Index>(k)];
        if (val > lim) { val = lim; saturated = true; }
        else if (val < -lim) { val = -lim; saturated = true; }
      }
      ua[k] = val;
      su_[active_[k]] = val;
    }
    // the force, turned into the handle frame at the start of the period and held there
    const Eigen::Vector3d f_world = basis_.col(0) * fx + basis_.col(1) * fy;
    const Eigen::Vector3d f_handle = R_handle_.transpose() * f_world;
    fext_[handle_joint_] = jMf_.act(pinocchio::Force(f_handle, Eigen::Vector3d::Zero()));

    const double h = h_;
    for (int s = 0; s < substeps_; ++s)
    {
      // classic RK4 on (q, v); stage k's velocity is vel_[k], its acceleration acc_[k]
      vel_[0] = v_;
      accel(q_, vel_[0], acc_[0]);
      qs_.noalias() = q_ + 0.5 * h * vel_[0];
      vel_[1].noalias() = v_ + 0.5 * h * acc_[0];
      accel(qs_, vel_[1], acc_[1]);
      qs_.noalias() = q_ + 0.5 * h * vel_[1];
      vel_[2].noalias() = v_ + 0.5 * h * acc_[1];
      accel(qs_, vel_[2], acc_[2]);
      qs_.noalias() = q_ + h * vel_[2];
      vel_[3].noalias() = v_ + h * acc_[2];
      accel(qs_, vel_[3], acc_[3]);
      q_ += (h / 6.0) * (vel_[0] + vel_[3]) + (h / 3.0) * (vel_[1] + vel_[2]);
      v_ += (h / 6.0) * (acc_[0] + acc_[3]) + (h / 3.0) * (acc_[1] + acc_[2]);
    }
    const int status = check();
    if (status == OK)
      update_kinematics();
    write_outputs();
    return (saturated ? 1 : 0) | (status << 1);
  }

  // Forward dynamics with the plant's damping, torque S u and the held force: for the tests.
  VecX acceleration(const VecX & q, const VecX & v)
  {
    VecX a(n_);
    accel(q, v, a);
    return a;
  }

private:
  void accel(const VecX & q, const VecX & v, VecX & a)
  {
    tau_.noalias() = su_ + neg_damping_.cwiseProduct(v);
    a = pinocchio::aba(model_, data_, CRef(q), CRef(v), CRef(tau_), fext_);
  }

  int check() const
  {
    for (int i = 0; i < n_; ++i)
      if (!std::isfinite(q_[i]) || !std::isfinite(v_[i]))
        return NOT_FINITE;
    for (int i = 0; i < n_; ++i)
      if (std::abs(v_[i]) > max_velocity_)
        return TOO_FAST;
    for (int i : active_)
      if (std::abs(q_[i] - q0_[i]) > max_excursion_)
        return RUNAWAY;
    return OK;
  }

  void write_outputs()
  {
    if (!x_.is_valid())
      return;
    double * xd = x_.data();
    for (int i = 0; i < n_; ++i)
    {
      xd[i] = q_[i];
      xd[n_ + i] = v_[i];
    }
    double * kd = kin_.data();
    kd[0] = pos_[0];
    kd[1] = pos_[1];
    kd[2] = vel_h_[0];
    kd[3] = vel_h_[1];
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < n_; ++c)
        kd[4 + r * n_ + c] = jac_(r, c);
  }

  void update_kinematics()
  {
    pinocchio::computeFrameJacobian(
      model_, data_, q_, handle_frame_, pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    jac_.noalias() = basis_.transpose() * J6_.topRows<3>();
    pos_.noalias() = basis_.transpose() * (data_.oMf[handle_frame_].translation() - origin_);
    R_handle_ = data_.oMf[handle_frame_].rotation();
    vel_h_.noalias() = jac_ * v_;
  }

  Model model_;
  Data data_;
  int n_ = 0;
  pinocchio::JointIndex handle_joint_ = 0;
  pinocchio::FrameIndex handle_frame_ = 0;
  pinocchio::SE3 jMf_;
  Eigen::Matrix<double, 3, 2> basis_;
  Eigen::Vector3d origin_;
  Eigen::Matrix3d R_handle_ = Eigen::Matrix3d::Identity();  // handle frame's orientation at the state
  VecX neg_damping_, umax_, q_, v_, q0_, su_, tau_, qs_, vs_;
  VecX acc_[4], vel_[4];
  std::vector<pinocchio::Force> fext_;
  std::vector<int> active_;
  Vec x_, kin_, u_applied_, f_applied_;
  double h_ = 0.0;
  int substeps_ = 1;
  double max_velocity_ = INFINITY, max_excursion_ = INFINITY;
  Mat6X J6_;
  Eigen::MatrixXd jac_;
  Eigen::Vector2d pos_ = Eigen::Vector2d::Zero(), vel_h_ = Eigen::Vector2d::Zero();
};

// The log's message texts, one per row of `block`: pieces[0] num(r,0) pieces[1] ... num(r,c-1) pieces[c]
// table[codes[r]] tail, every number printed as printf's "%.<precision>g" (std::to_chars in the general
// format: the same text, C locale). `table` holds the rows' flag texts by code (the state messages' flags).
nb::list format_rows(MatC block, const std::vector<std::string> & pieces, int precision, Vec64 codes,
                     const std::vector<nb::bytes> & table, const std::string & tail)
{
  const std::size_t rows = block.shape(0), cols = block.shape(1);
  if (pieces.size() != cols + 1 || codes.shape(0) != rows || precision < 1 || precision > 17)
    throw std::invalid_argument(
      "format_rows: one piece per number plus one, one code per row, a precision in 1..17");
  const double * d = block.data();
  const std::int64_t * code = codes.data();
  std::string buf;
  nb::list out;
  char num[48];
  for (std::size_t r = 0; r < rows; ++r)
  {
    buf.clear();
    for (std::size_t c = 0; c < cols; ++c)
    {
      buf += pieces[c];
      const auto res =
        std::to_chars(num, num + sizeof(num), d[r * cols + c], std::chars_format::general, precision);
      buf.append(num, res.ptr);
    }
    buf += pieces[cols];
    const std::int64_t k = code[r];
    if (k < 0 || static_cast<std::size_t>(k) >= table.size())
      throw std::invalid_argument("format_rows: a code is outside the table");
    buf.append(table[k].c_str(), table[k].size());
    buf += tail;
    out.append(nb::bytes(buf.data(), buf.size()));
  }
  return out;
}

}  // namespace

void bind_otg(nb::module_& m);  // otg_bindings.cpp
void bind_controller(nb::module_& m);  // controller_bindings.cpp

NB_MODULE(_native, m)
{
  m.doc() = "comanip's compiled per-period code on Pinocchio: the plant's RK4 step, the feedforward's inverse dynamics.";
  m.attr("pinocchio_version") = PINOCCHIO_VERSION;
  m.def("format_rows", &format_rows, nb::arg("block"), nb::arg("pieces"), nb::arg("precision"), nb::arg("codes"),
        nb::arg("table"), nb::arg("tail"));
  nb::class_<ArmModel>(m, "ArmModel")
    .def(
      nb::init<
        const std::vector<int> &, const std::vector<int> &, const Eigen::MatrixXd &,
        const std::vector<Eigen::Matrix4d> &, const Eigen::VectorXd &, const Eigen::MatrixXd &,
        const std::vector<Eigen::Matrix3d> &, const Eigen::VectorXd &, const Eigen::Vector3d &>(),
      nb::arg("parents"), nb::arg("kinds"), nb::arg("axes"), nb::arg("placements"), nb::arg("masses"),
      nb::arg("levers"), nb::arg("rotational_inertias"), nb::arg("armature"), nb::arg("gravity"))
    .def_prop_ro("n", &ArmModel::n);
  nb::class_<Rk4Plant>(m, "Rk4Plant")
    .def(
      nb::init<
        const ArmModel &, const Eigen::VectorXd &, const std::vector<int> &, const Eigen::VectorXd &, int,
        const Eigen::Matrix4d &, const Eigen::MatrixXd &, const Eigen::Vector3d &, double, int>(),
      nb::arg("model"), nb::arg("damping"), nb::arg("active"), nb::arg("effort_limit"), nb::arg("handle_joint"),
      nb::arg("handle_placement"), nb::arg("plane_basis"), nb::arg("plane_origin"), nb::arg("dt"),
      nb::arg("substeps"))
    .def_prop_ro("n", &Rk4Plant::n)
    .def("set_limits", &Rk4Plant::set_limits, nb::arg("max_velocity"), nb::arg("max_excursion"))
    .def("reset", &Rk4Plant::reset, nb::arg("q"), nb::arg("v"))
    .def("bind", &Rk4Plant::bind, nb::arg("x"), nb::arg("kin"), nb::arg("u_applied"), nb::arg("f_applied"))
    .def("step", &Rk4Plant::step, nb::arg("u"), nb::arg("f"))
    .def("acceleration", &Rk4Plant::acceleration, nb::arg("q"), nb::arg("v"));
  bind_otg(m);
  bind_controller(m);
}
