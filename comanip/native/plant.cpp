// comanip._native's plant part and the module definition: the nonlinear plant's control period (ABA, RK4), the
// arm's compiled model (ArmModel, shared with the controller: arm_model.hpp) and the log's message texts. The
// trajectory generator (otg*.cpp) and the control cycle (controller.cpp, ik.cpp, schedule.cpp) are bound in
// their own files; the simulator's loop (simulate.cpp) is bound here.
//
// Rk4Plant (plant.hpp) is the native backend of comanip.sim.plant.PlantModel, whose Python backend is
// the specification. The model is rebuilt here from the Python model's own joints, placements and inertias
// (comanip only loads revolute joints), and the tests check that it gives Pinocchio's Python `aba` to
// round-off on every robot comanip ships.
//
// Per period (`advance`):
//   1. clip the active torques to the effort limits (zero-order hold over the period);
//   2. turn the operator's in-plane force into the handle frame at the start of the period and hold it
//      there: a spatial force on the handle's parent joint, in that joint's frame (ABA's `fext`);
//   3. `substeps` classic RK4 steps of  M q̈ + h = S u − D q̇ + Jᵀ F  (ABA on each stage);
//   4. the divergence checks, and the handle's kinematics at the new state for the next period.
// No allocation happens in `advance`: every buffer is sized in the constructor.

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include "arm_model.hpp"
#include "plant.hpp"
#include "simulate.hpp"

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
  turn.assign(nj, pinocchio::SE3::Identity());
  for (std::size_t k = 0; k < nj; ++k)
  {
    if (parents[k] < 0 || parents[k] > static_cast<int>(k))
      throw std::invalid_argument("ArmModel: joint " + std::to_string(k + 1) + "'s parent must come before it");
    // the joint's placement in its parent's body frame here (turned, if the parent's is)
    const pinocchio::SE3 in_parent = parents[k] > 0 ? body_placement(parents[k], to_se3(placements[k]))
                                                    : to_se3(placements[k]);
    int kind = kinds[k];
    if (kind == REVOLUTE_UNALIGNED)  // about exactly -x, -y or -z: that axis's joint, its frame turned by F
      for (int a = 0; a < 3; ++a)
        if (axes.row(k).transpose() == -Eigen::Vector3d::Unit(a))
        {
          const Eigen::Vector3d diagonal = a == 2 ? Eigen::Vector3d(1, -1, -1) : Eigen::Vector3d(-1, -1, 1);
          turn[k] = pinocchio::SE3(Eigen::Matrix3d(diagonal.asDiagonal()), Eigen::Vector3d::Zero());
          kind = a;
        }
    const pinocchio::SE3 placement = in_parent * turn[k];
    const std::string name = "j" + std::to_string(k + 1);
    pinocchio::JointIndex id;
    switch (kind)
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
    const pinocchio::Inertia inertia(masses[k], levers.row(k).transpose(), rotational_inertias[k]);
    model.inertias[id] = inertia.se3ActionInverse(turn[k]);  // in the body's frame here
  }
  if (armature.size() != model.nv)
    throw std::invalid_argument("ArmModel: one armature value per joint");
  model.armature = armature;
  model.gravity = pinocchio::Motion(gravity, Eigen::Vector3d::Zero());
}

// The plant's Pinocchio side: the rebuilt model with the handle frame, its data, the external forces.
struct comanip::PlantDynamics {
  Model model;
  Data data;
  pinocchio::JointIndex handle_joint = 0;
  pinocchio::FrameIndex handle_frame = 0;
  pinocchio::SE3 jMf;
  std::vector<pinocchio::Force> fext;
  Mat6X J6;
};

namespace comanip {

Rk4Plant::Rk4Plant(
  const ArmModel & arm, const Eigen::VectorXd & damping, const std::vector<int> & active,
  const Eigen::VectorXd & effort_limit, int handle_joint, const Eigen::Matrix4d & handle_placement,
  const Eigen::MatrixXd & plane_basis, const Eigen::Vector3d & plane_origin, double dt, int substeps)
: dyn_(std::make_unique<PlantDynamics>())
{
  PlantDynamics & d = *dyn_;
  d.model = arm.model;
  const std::size_t nj = static_cast<std::size_t>(d.model.njoints - 1);
  if (!(dt > 0) || substeps < 1)
    throw std::invalid_argument("Rk4Plant: dt must be > 0 and substeps >= 1");
  n_ = d.model.nv;
  if (damping.size() != n_)
    throw std::invalid_argument("Rk4Plant: one damping value per joint");
  if (handle_joint < 1 || handle_joint > static_cast<int>(nj))
    throw std::invalid_argument("Rk4Plant: the handle's parent joint is not in the model");
  d.handle_joint = handle_joint;
  d.jMf = arm.body_placement(handle_joint, to_se3(handle_placement));
  d.handle_frame = d.model.addFrame(pinocchio::Frame("handle", handle_joint, d.jMf, pinocchio::OP_FRAME));
  d.data = Data(d.model);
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
  for (auto * x : {&q_, &v_, &q0_, &su_, &tau_, &qs_}) *x = VecX::Zero(n_);
  ua_ = VecX::Zero(static_cast<Eigen::Index>(active_.size()));
  for (auto & a : acc_) a = VecX::Zero(n_);
  for (auto & a : vel_) a = VecX::Zero(n_);
  d.fext.assign(d.model.njoints, pinocchio::Force::Zero());
  d.J6 = Mat6X::Zero(6, n_);
  jac_ = Eigen::MatrixXd::Zero(2, n_);
  update_kinematics();
}

Rk4Plant::~Rk4Plant() = default;

void Rk4Plant::set_limits(double max_velocity, double max_excursion)
{
  max_velocity_ = max_velocity;
  max_excursion_ = max_excursion;
}

void Rk4Plant::reset(const VecX & q, const VecX & v)
{
  if (q.size() != n_ || v.size() != n_)
    throw std::invalid_argument("Rk4Plant.reset: q and v need one value per joint");
  q_ = q;
  v_ = v;
  q0_ = q;
  update_kinematics();
  write_outputs();
}

void Rk4Plant::bind(double * x, double * kin, double * u_applied, double * f_applied)
{
  x_ = x;
  kin_ = kin;
  u_applied_ = u_applied;
  f_applied_ = f_applied;
  write_outputs();
}

std::uint32_t Rk4Plant::advance(const double * u, double fx, double fy)
{
  PlantDynamics & d = *dyn_;
  f_[0] = fx;
  f_[1] = fy;
  bool saturated = false;
  for (std::size_t k = 0; k < active_.size(); ++k)
  {
    const Eigen::Index i = static_cast<Eigen::Index>(k);
    double val = u[k];
    if (umax_.size())
    {
      const double lim = umax_[i];
      if (val > lim) { val = lim; saturated = true; }
      else if (val < -lim) { val = -lim; saturated = true; }
    }
    ua_[i] = val;
    su_[active_[k]] = val;
  }
  // the force, turned into the handle frame at the start of the period and held there
  const Eigen::Vector3d f_world = basis_.col(0) * fx + basis_.col(1) * fy;
  const Eigen::Vector3d f_handle = R_handle_.transpose() * f_world;
  d.fext[d.handle_joint] = d.jMf.act(pinocchio::Force(f_handle, Eigen::Vector3d::Zero()));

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
  const bool bad = diverged();
  if (!bad)
    update_kinematics();
  return (saturated ? SATURATED : OK) | (bad ? DIVERGED : OK);
}

VecX Rk4Plant::acceleration(const VecX & q, const VecX & v)
{
  VecX a(n_);
  accel(q, v, a);
  return a;
}

void Rk4Plant::accel(const VecX & q, const VecX & v, VecX & a)
{
  PlantDynamics & d = *dyn_;
  tau_.noalias() = su_ + neg_damping_.cwiseProduct(v);
  a = pinocchio::aba(d.model, d.data, CRef(q), CRef(v), CRef(tau_), d.fext);
}

bool Rk4Plant::diverged() const
{
  for (int i = 0; i < n_; ++i)
    if (!std::isfinite(q_[i]) || !std::isfinite(v_[i]) || std::abs(v_[i]) > max_velocity_)
      return true;
  for (int i : active_)
    if (std::abs(q_[i] - q0_[i]) > max_excursion_)
      return true;
  return false;
}

void Rk4Plant::write_outputs()
{
  if (x_ == nullptr)
    return;
  for (int i = 0; i < n_; ++i)
  {
    x_[i] = q_[i];
    x_[n_ + i] = v_[i];
  }
  kin_[0] = pos_[0];
  kin_[1] = pos_[1];
  kin_[2] = vel_h_[0];
  kin_[3] = vel_h_[1];
  for (int r = 0; r < 2; ++r)
    for (int c = 0; c < n_; ++c)
      kin_[4 + r * n_ + c] = jac_(r, c);
  for (int k = 0; k < na(); ++k)
    u_applied_[k] = ua_[k];
  f_applied_[0] = f_[0];
  f_applied_[1] = f_[1];
}

void Rk4Plant::update_kinematics()
{
  PlantDynamics & d = *dyn_;
  pinocchio::computeFrameJacobian(d.model, d.data, q_, d.handle_frame, pinocchio::LOCAL_WORLD_ALIGNED, d.J6);
  jac_.noalias() = basis_.transpose() * d.J6.topRows<3>();
  pos_.noalias() = basis_.transpose() * (d.data.oMf[d.handle_frame].translation() - origin_);
  R_handle_ = d.data.oMf[d.handle_frame].rotation();
  vel_h_.noalias() = jac_ * v_;
}

}  // namespace comanip

namespace {

using comanip::ArmModel;
using comanip::Rk4Plant;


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

namespace {


using comanip::OperatorSettings;
using comanip::SensorSettings;
using comanip::SimLoop;
template <typename T, int D>
using Arr = nb::ndarray<T, nb::ndim<D>, nb::c_contig, nb::device::cpu>;
using EventBytes = nb::ndarray<nb::numpy, std::uint8_t, nb::ndim<1>>;

// the data of a recording's array of `rows` rows, each of `width` values (0: a 1-D array)
template <typename A>
auto rows_of(const char * name, A & a, std::size_t rows, std::size_t width)
{
  if (a.shape(0) != rows || (width > 0 && (a.ndim() != 2 || a.shape(1) != width)))
    throw std::invalid_argument(std::string("SimLoop.bind_rows: ") + name + " has the wrong shape for this loop");
  return a.data();
}

}  // namespace

// The simulator's compiled loop (simulate.hpp): the Recording's arrays and the sensor's draws are bound
// once (their sizes checked here), and `run` releases the GIL.
void bind_simloop(nb::module_ & m)
{
  nb::class_<OperatorSettings>(m, "OperatorSettings")
    .def(nb::init<>())
    .def_rw("kind", &OperatorSettings::kind)
    .def_rw("direction", &OperatorSettings::direction)
    .def_rw("angle", &OperatorSettings::angle)
    .def_rw("rate", &OperatorSettings::rate)
    .def_rw("amplitude", &OperatorSettings::amplitude)
    .def_rw("period", &OperatorSettings::period)
    .def_rw("phase", &OperatorSettings::phase)
    .def_rw("offset", &OperatorSettings::offset)
    .def_rw("level", &OperatorSettings::level)
    .def_rw("t_on", &OperatorSettings::t_on)
    .def_rw("t_off", &OperatorSettings::t_off)
    .def_rw("t_start", &OperatorSettings::t_start)
    .def_rw("rise", &OperatorSettings::rise)
    .def_rw("t_end", &OperatorSettings::t_end)
    .def_rw("times", &OperatorSettings::times)
    .def_rw("values", &OperatorSettings::values)
    .def_rw("second", &OperatorSettings::second)
    .def_rw("planar", &OperatorSettings::planar)
    .def_rw("goal_x", &OperatorSettings::goal_x)
    .def_rw("goal_y", &OperatorSettings::goal_y)
    .def_rw("stiffness", &OperatorSettings::stiffness)
    .def_rw("damping", &OperatorSettings::damping)
    .def_rw("f_max", &OperatorSettings::f_max)
    .def_rw("release_distance", &OperatorSettings::release_distance)
    .def_rw("release_speed", &OperatorSettings::release_speed)
    .def_rw("regrab_distance", &OperatorSettings::regrab_distance)
    .def_rw("lag", &OperatorSettings::lag);

  nb::class_<SensorSettings>(m, "SensorSettings")
    .def(nb::init<>())
    .def_rw("ideal", &SensorSettings::ideal)
    .def_rw("noise", &SensorSettings::noise)
    .def_rw("bias_x", &SensorSettings::bias_x)
    .def_rw("bias_y", &SensorSettings::bias_y)
    .def_rw("alpha", &SensorSettings::alpha)
    .def_rw("dropout", &SensorSettings::dropout)
    .def_rw("lag", &SensorSettings::lag)
    .def_rw("fault_start", &SensorSettings::fault_start)
    .def_rw("fault_end", &SensorSettings::fault_end)
    .def_rw("fault_nan", &SensorSettings::fault_nan);

  nb::class_<SimLoop>(m, "SimLoop")
    .def(nb::init<comanip::ControllerData &, comanip::Rk4Plant &, const OperatorSettings &, const SensorSettings &,
                  double, int, int>(),
         nb::arg("controller"), nb::arg("plant"), nb::arg("operator"), nb::arg("sensor"), nb::arg("dt"),
         nb::arg("first_active"), nb::arg("event_capacity"), nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>())
    .def("bind_rows",
         [](SimLoop & loop, Arr<double, 2> plant_state, Arr<double, 2> reference, Arr<double, 2> torques,
            Arr<double, 2> tau, Arr<double, 2> forces, Arr<double, 1> ref_speed, Arr<std::int8_t, 1> phase,
            Arr<std::int8_t, 1> state, Arr<bool, 1> saturated, Arr<bool, 1> fault, Arr<bool, 1> fresh) {
           const std::size_t r = plant_state.shape(0), n = static_cast<std::size_t>(loop.n()),
                             na = static_cast<std::size_t>(loop.na());
           comanip::RowArrays a;
           a.plant_state = rows_of("plant_state", plant_state, r, 2 * n + 4);
           a.reference = rows_of("reference", reference, r, 2 * n);
           a.torques = rows_of("torques", torques, r, 2 * na);
           a.tau = rows_of("tau", tau, r, na);
           a.forces = rows_of("forces", forces, r, 4);
           a.ref_speed = rows_of("ref_speed", ref_speed, r, 0);
           a.phase = rows_of("phase", phase, r, 0);
           a.state = rows_of("state", state, r, 0);
           a.saturated = rows_of("saturated", saturated, r, 0);
           a.fault = rows_of("fault", fault, r, 0);
           a.fresh = rows_of("fresh", fresh, r, 0);
           a.rows = static_cast<int>(r);
           loop.bind_rows(a);
         },
         nb::arg("plant_state"), nb::arg("reference"), nb::arg("torques"), nb::arg("tau"), nb::arg("forces"),
         nb::arg("ref_speed"), nb::arg("phase"), nb::arg("state"), nb::arg("saturated"), nb::arg("fault"),
         nb::arg("fresh"), nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>(), nb::keep_alive<1, 4>(),
         nb::keep_alive<1, 5>(), nb::keep_alive<1, 6>(), nb::keep_alive<1, 7>(), nb::keep_alive<1, 8>(),
         nb::keep_alive<1, 9>(), nb::keep_alive<1, 10>(), nb::keep_alive<1, 11>(), nb::keep_alive<1, 12>())
    .def("bind_draws",
         [](SimLoop & loop, Arr<double, 2> normals, Arr<double, 1> uniforms) {
           if (normals.shape(1) != 2 || normals.shape(0) != uniforms.shape(0))
             throw std::invalid_argument("SimLoop.bind_draws: two normals and one uniform per period");
           loop.bind_draws(normals.data(), uniforms.data(), static_cast<int>(uniforms.shape(0)));
         },
         nb::arg("normals"), nb::arg("uniforms"), nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>())
    .def("run",
         [](SimLoop & loop, std::int64_t k0, int row0, int count, int draw0) {
           nb::gil_scoped_release release;
           return loop.run(k0, row0, count, draw0);
         },
         nb::arg("k0"), nb::arg("row0"), nb::arg("count"), nb::arg("draw0"))
    .def_prop_ro("stop", &SimLoop::stop)
    .def_prop_ro("n_events", &SimLoop::n_events)
    .def_prop_ro("plant_time", &SimLoop::plant_time)
    .def_prop_ro("plant_saturated", &SimLoop::plant_saturated)
    .def_prop_ro("events",
                 [](SimLoop & loop) {
                   return EventBytes(reinterpret_cast<std::uint8_t *>(loop.events()),
                                {static_cast<std::size_t>(loop.event_capacity()) * sizeof(comanip::Event)});
                 },
                 nb::rv_policy::reference_internal);
}

void bind_otg(nb::module_& m);  // otg_bindings.cpp
void bind_controller(nb::module_& m);  // controller_bindings.cpp
void bind_realtime(nb::module_& m);  // realtime_bindings.cpp
void bind_udp(nb::module_& m);  // udp_bindings.cpp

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
    .def("bind",
         [](Rk4Plant & p, Vec x, Vec kin, Vec u_applied, Vec f_applied) {
           const std::size_t n = static_cast<std::size_t>(p.n()), na = static_cast<std::size_t>(p.na());
           if (x.shape(0) != 2 * n || kin.shape(0) != 4 + 2 * n || u_applied.shape(0) != na || f_applied.shape(0) != 2)
             throw std::invalid_argument(
               "Rk4Plant.bind: x needs 2n values, kin 4 + 2n, u_applied one per active joint, f_applied 2");
           p.bind(x.data(), kin.data(), u_applied.data(), f_applied.data());
         },
         nb::arg("x"), nb::arg("kin"), nb::arg("u_applied"), nb::arg("f_applied"), nb::keep_alive<1, 2>(),
         nb::keep_alive<1, 3>(), nb::keep_alive<1, 4>(), nb::keep_alive<1, 5>())
    .def("step",
         [](Rk4Plant & p, Vec u, Vec f) {
           if (!p.bound())
             throw std::invalid_argument("Rk4Plant.step: bind the output arrays first");
           if (u.shape(0) != static_cast<std::size_t>(p.na()) || f.shape(0) != 2)
             throw std::invalid_argument("Rk4Plant.step: u needs one torque per active joint, f two components");
           const std::uint32_t status = p.advance(u.data(), f.data()[0], f.data()[1]);
           p.write_outputs();
           return status;
         },
         nb::arg("u"), nb::arg("f"))
    .def("acceleration", &Rk4Plant::acceleration, nb::arg("q"), nb::arg("v"));
  bind_otg(m);
  bind_controller(m);
  bind_simloop(m);
  bind_realtime(m);
  bind_udp(m);
}
