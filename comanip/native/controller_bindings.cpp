// Python bindings of the native controller (controller.hpp): no logic here. The data's input and output
// records are exposed as numpy views of its own storage, so that one period is one call, `update(data, t,
// fresh)`, which returns the period's scalars (status, speed, phase, state, fault, n_events).

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>

#include "arm_model.hpp"
#include "controller.hpp"

namespace nb = nanobind;

namespace {

using comanip::ControllerData;
using comanip::ControllerModel;
using comanip::ControllerSettings;
using View = nb::ndarray<nb::numpy, double, nb::ndim<1>>;
using Bytes = nb::ndarray<nb::numpy, std::uint8_t, nb::ndim<1>>;
using In = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Scalars = std::tuple<std::uint32_t, double, int, int, int, int>;

View view(double * data, Eigen::Index size)
{
  return View(data, {static_cast<std::size_t>(size)});
}

void same_model(const ControllerModel & model, const ControllerData & data)
{
  if (data.owner != &model)
    throw std::invalid_argument("NativeController: this data was made by another model; use model.create_data()");
}

Scalars scalars(std::uint32_t status, const comanip::CycleOutput & out)
{
  const comanip::TaskReference & t = out.task;
  return {status, t.speed, t.phase, t.state, t.fault, t.n_events};
}

// the generator's settings from a dict of comanip.otg.OTGParams' resolved values (the names of OTGSettings)
comanip::OTGSettings otg_settings(const nb::dict & p)
{
  auto get = [&](const char * name) { return nb::cast<double>(p[name]); };
  return comanip::OTGSettings{
    get("v0"), get("eps_r"), get("eps_f"), get("dt"), get("on_pos"), get("on_neg"), get("off_pos"),
    get("off_neg"), get("filter_tau"), get("stale_timeout"), get("force_max"), get("turn_rate_max"),
    get("turn_accel_max"), get("reverse_angle"), get("eps_switch")};
}

}  // namespace

void bind_controller(nb::module_ & m)
{
  nb::class_<ControllerSettings>(m, "ControllerSettings")
    .def(nb::init<>())
    .def_rw("dt", &ControllerSettings::dt)
    .def_rw("active", &ControllerSettings::active)
    .def_rw("passive", &ControllerSettings::passive)
    .def_rw("order", &ControllerSettings::order)
    .def_rw("damping", &ControllerSettings::damping)
    .def_rw("effort_limit", &ControllerSettings::effort_limit)
    .def_rw("compensate", &ControllerSettings::compensate)
    .def_rw("saturate", &ControllerSettings::saturate)
    .def_rw("ik", &ControllerSettings::ik)
    .def_rw("arc_sign", &ControllerSettings::arc_sign)
    .def_rw("arc_dx", &ControllerSettings::arc_dx)
    .def_rw("arc_dy", &ControllerSettings::arc_dy)
    .def_rw("arc_r", &ControllerSettings::arc_r)
    .def_rw("chain", &ControllerSettings::chain)
    .def_rw("sigma", &ControllerSettings::sigma)
    .def_rw("seg_x", &ControllerSettings::seg_x)
    .def_rw("seg_y", &ControllerSettings::seg_y)
    .def_rw("base_x", &ControllerSettings::base_x)
    .def_rw("base_y", &ControllerSettings::base_y)
    .def_rw("reach", &ControllerSettings::reach)
    .def_rw("L1", &ControllerSettings::L1)
    .def_rw("L2", &ControllerSettings::L2)
    .def_rw("link_base_x", &ControllerSettings::link_base_x)
    .def_rw("link_base_y", &ControllerSettings::link_base_y)
    .def_rw("bu", &ControllerSettings::bu)
    .def_rw("bw", &ControllerSettings::bw)
    .def_rw("s1", &ControllerSettings::s1)
    .def_rw("s2", &ControllerSettings::s2)
    .def_rw("threshold", &ControllerSettings::threshold)
    .def_rw("lam_max", &ControllerSettings::lam_max)
    .def_rw("sig0", &ControllerSettings::sig0)
    .def_rw("kp", &ControllerSettings::kp)
    .def_rw("kd", &ControllerSettings::kd)
    .def_rw("emax", &ControllerSettings::emax)
    .def_rw("vmax_task", &ControllerSettings::vmax_task)
    .def_rw("kn", &ControllerSettings::kn)
    .def_rw("dn", &ControllerSettings::dn)
    .def_rw("posture", &ControllerSettings::posture)
    .def_rw("axes", &ControllerSettings::axes)
    .def_rw("gains", &ControllerSettings::gains)
    .def_rw("valid", &ControllerSettings::valid)
    .def_rw("hold", &ControllerSettings::hold)
    .def_rw("guard", &ControllerSettings::guard)
    .def_rw("guard_schedule", &ControllerSettings::guard_schedule)
    .def_rw("guard_lo", &ControllerSettings::guard_lo)
    .def_rw("guard_hi", &ControllerSettings::guard_hi)
    .def_rw("guard_vmax", &ControllerSettings::guard_vmax)
    .def_rw("guard_look", &ControllerSettings::guard_look)
    .def_rw("guard_v0", &ControllerSettings::guard_v0)
    .def_rw("guard_lam2", &ControllerSettings::guard_lam2)
    .def_rw("guard_rate", &ControllerSettings::guard_rate);

  nb::class_<ControllerModel>(m, "ControllerModel")
    .def("__init__",
         [](ControllerModel * self, const comanip::ArmModel & arm, const ControllerSettings & s, const nb::dict & otg) {
           new (self) ControllerModel(arm, s, otg_settings(otg));
         },
         nb::arg("arm"), nb::arg("settings"), nb::arg("otg"))
    .def_prop_ro("n", &ControllerModel::n)
    .def_prop_ro("na", &ControllerModel::na)
    .def_prop_ro("dim", &ControllerModel::dim)
    .def("reset",
         [](const ControllerModel & model, ControllerData & data, In q0, In handle) {
           same_model(model, data);
           if (q0.shape(0) != static_cast<std::size_t>(model.n()) || handle.shape(0) != 2)
             throw std::invalid_argument("ControllerModel.reset: q0 needs n angles, handle 2 coordinates");
           model.reset(data, q0.data(), handle.data());
         },
         nb::arg("data"), nb::arg("q0"), nb::arg("handle"))
    .def("update",
         [](const ControllerModel & model, ControllerData & data, double t, bool fresh) {
           same_model(model, data);
           data.input.t = t;
           data.input.fresh = fresh;
           return scalars(model.update(data, data.input, data.output), data.output);
         },
         nb::arg("data"), nb::arg("t"), nb::arg("fresh"))
    .def("update_with_reference",
         [](const ControllerModel & model, ControllerData & data, double t, bool fresh, In position, In velocity,
            In acceleration, double speed, int phase, int state, int fault) {
           same_model(model, data);
           const std::size_t dim = static_cast<std::size_t>(model.dim());
           if (position.shape(0) != dim || velocity.shape(0) != dim || acceleration.shape(0) != dim)
             throw std::invalid_argument("ControllerModel.update_with_reference: the reference has dim values each");
           comanip::TaskReference task{};
           for (std::size_t k = 0; k < dim; ++k)
           {
             task.position[k] = position.data()[k];
             task.velocity[k] = velocity.data()[k];
             task.acceleration[k] = acceleration.data()[k];
           }
           task.speed = speed;
           task.phase = phase;
           task.state = state;
           task.fault = fault;
           data.input.t = t;
           data.input.fresh = fresh;
           return scalars(model.update_with_reference(data, data.input, task, data.output), data.output);
         },
         nb::arg("data"), nb::arg("t"), nb::arg("fresh"), nb::arg("position"), nb::arg("velocity"),
         nb::arg("acceleration"), nb::arg("speed"), nb::arg("phase"), nb::arg("state"), nb::arg("fault"));

  auto rw = nb::rv_policy::reference_internal;
  nb::class_<ControllerData>(m, "ControllerData")
    .def(nb::init<const ControllerModel &>(), nb::arg("model"), nb::keep_alive<1, 2>())
    .def_prop_ro("q", [](ControllerData & d) { return view(d.input.q.data(), d.input.q.size()); }, rw)
    .def_prop_ro("v", [](ControllerData & d) { return view(d.input.v.data(), d.input.v.size()); }, rw)
    .def_prop_ro("force", [](ControllerData & d) { return view(d.input.force, 2); }, rw)
    .def_prop_ro("tau", [](ControllerData & d) { return view(d.output.tau.data(), d.output.tau.size()); }, rw)
    .def_prop_ro("u", [](ControllerData & d) { return view(d.output.u.data(), d.output.u.size()); }, rw)
    .def_prop_ro("u_ff", [](ControllerData & d) { return view(d.output.u_ff.data(), d.output.u_ff.size()); }, rw)
    .def_prop_ro("u_fb", [](ControllerData & d) { return view(d.output.u_fb.data(), d.output.u_fb.size()); }, rw)
    .def_prop_ro("operator_torque",
                 [](ControllerData & d) { return view(d.output.operator_torque.data(), d.output.operator_torque.size()); },
                 rw)
    .def_prop_ro("q_ref", [](ControllerData & d) { return view(d.output.q_ref.data(), d.output.q_ref.size()); }, rw)
    .def_prop_ro("v_ref", [](ControllerData & d) { return view(d.output.v_ref.data(), d.output.v_ref.size()); }, rw)
    .def_prop_ro("error", [](ControllerData & d) { return view(d.output.error.data(), d.output.error.size()); }, rw)
    .def_prop_ro("v_error",
                 [](ControllerData & d) { return view(d.output.v_error.data(), d.output.v_error.size()); }, rw)
    .def_prop_ro("task_position", [](ControllerData & d) { return view(d.output.task.position, 2); }, rw)
    .def_prop_ro("task_velocity", [](ControllerData & d) { return view(d.output.task.velocity, 2); }, rw)
    .def_prop_ro("task_acceleration", [](ControllerData & d) { return view(d.output.task.acceleration, 2); }, rw)
    .def_prop_ro("events",
                 [](ControllerData & d) {
                   return Bytes(reinterpret_cast<std::uint8_t *>(d.output.task.events), {sizeof(d.output.task.events)});
                 },
                 rw)
    .def_prop_ro("singular", [](const ControllerData & d) { return d.singular; })
    .def_prop_ro("blocked", [](const ControllerData & d) { return d.blocked; });
}
