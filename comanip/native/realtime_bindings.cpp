// Python bindings of the compiled real-time loop (realtime.hpp, robot_port.hpp): no logic here. A block's rows
// are a Recording's arrays (bound once, their shapes checked here); `join` releases the GIL.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/tuple.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "realtime.hpp"

namespace nb = nanobind;

namespace {

using namespace comanip;
template <typename T, int D>
using Arr = nb::ndarray<T, nb::ndim<D>, nb::c_contig, nb::device::cpu>;
using Bytes = nb::ndarray<nb::numpy, std::uint8_t, nb::ndim<1>, nb::c_contig>;
using Hist = nb::ndarray<nb::numpy, const std::int64_t, nb::ndim<1>>;
using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// the data of the recording's array `name`: `rows` rows of `width` values (0: a 1-D array)
template <typename T, int D>
T * column(nb::handle rec, const char * name, std::size_t rows, std::size_t width)
{
  auto a = nb::cast<Arr<T, D>>(rec.attr(name));
  if (a.shape(0) != rows || (D == 2 && a.shape(D - 1) != width))
    throw std::invalid_argument(std::string("RealTimeLoop: the recording's ") + name + " has the wrong shape");
  return a.data();
}

RowArrays recording_rows(const RealTimeLoop & loop, nb::handle rec)
{
  const std::size_t r = nb::cast<std::size_t>(rec.attr("rows")), n = static_cast<std::size_t>(loop.n()),
                    na = static_cast<std::size_t>(loop.na());
  RowArrays a;
  a.plant_state = column<double, 2>(rec, "plant_state", r, 2 * n + 4);
  a.reference = column<double, 2>(rec, "reference", r, 2 * n);
  a.torques = column<double, 2>(rec, "torques", r, 2 * na);
  a.tau = column<double, 2>(rec, "tau", r, na);
  a.forces = column<double, 2>(rec, "forces", r, 4);
  a.ref_speed = column<double, 1>(rec, "ref_speed", r, 0);
  a.phase = column<std::int8_t, 1>(rec, "phase", r, 0);
  a.state = column<std::int8_t, 1>(rec, "state", r, 0);
  a.saturated = column<bool, 1>(rec, "saturated", r, 0);
  a.fault = column<bool, 1>(rec, "fault", r, 0);
  a.fresh = column<bool, 1>(rec, "fresh", r, 0);
  a.rows = static_cast<int>(r);
  return a;
}

}  // namespace

void bind_realtime(nb::module_ & m)
{
  m.def("monotonic_now", &monotonic_now);
  m.attr("LOOP_EVENT_SIZE") = sizeof(LoopEvent);
  m.attr("JITTER_BINS") = JITTER_BINS;

  nb::class_<ForceMailbox>(m, "ForceMailbox")
    .def(nb::init<double>(), nb::arg("timeout"))
    .def("set_force", &ForceMailbox::set, nb::arg("fx"), nb::arg("fy"))
    .def("clear", &ForceMailbox::clear)
    .def("close", &ForceMailbox::close)
    .def("read",
         [](ForceMailbox & box) {
           double f[2];
           const bool current = box.read(monotonic_now(), f);
           return std::make_tuple(f[0], f[1], current);
         })
    .def_prop_ro("timeout", &ForceMailbox::timeout);

  // read and write from Python: the tests' way to drive a port one period at a time (the loop calls them on
  // its own thread)
  nb::class_<RobotPort>(m, "RobotPort")
    .def_prop_ro("n", &RobotPort::n)
    .def_prop_ro("na", &RobotPort::na)
    .def("read",
         [](RobotPort & p) {
           std::vector<double> state(static_cast<std::size_t>(2 * p.n() + 4));
           double force[2];
           bool fresh = true;
           p.read(state.data(), force, fresh);
           nb::list s;
           for (double x : state)
             s.append(x);
           return std::make_tuple(s, force[0], force[1], fresh);
         })
    .def("write",
         [](RobotPort & p, In1 tau, In1 u_ff) {
           if (tau.shape(0) != static_cast<std::size_t>(p.na()) || u_ff.shape(0) != static_cast<std::size_t>(p.na()))
             throw std::invalid_argument("RobotPort.write: tau and u_ff need one torque per active joint");
           return p.write(tau.data(), u_ff.data());
         },
         nb::arg("tau"), nb::arg("u_ff"))
    .def_prop_ro("applied_torque",
                 [](const RobotPort & p) {
                   nb::list out;
                   for (int j = 0; j < p.na(); ++j)
                     out.append(p.applied_torque()[j]);
                   return out;
                 })
    .def_prop_ro("saturated", &RobotPort::saturated);
  nb::class_<SimulatedPort, RobotPort>(m, "SimulatedPort")
    .def(nb::init<Rk4Plant &, ForceMailbox &>(), nb::arg("plant"), nb::arg("mailbox"), nb::keep_alive<1, 2>(),
         nb::keep_alive<1, 3>());
  nb::class_<StallingPort, RobotPort>(m, "StallingPort")
    .def(nb::init<RobotPort &, std::int64_t, double>(), nb::arg("inner"), nb::arg("at"), nb::arg("seconds"),
         nb::keep_alive<1, 2>());

  nb::class_<LoopSettings>(m, "LoopSettings")
    .def(nb::init<>())
    .def_rw("dt", &LoopSettings::dt)
    .def_rw("spin", &LoopSettings::spin)
    .def_rw("watchdog", &LoopSettings::watchdog)
    .def_rw("max_catchup", &LoopSettings::max_catchup)
    .def_rw("eps_f", &LoopSettings::eps_f)
    .def_rw("stop_margin", &LoopSettings::stop_margin)
    .def_rw("publish_every", &LoopSettings::publish_every)
    .def_rw("priority", &LoopSettings::priority);

  nb::class_<RealTimeLoop>(m, "RealTimeLoop")
    .def(nb::init<ControllerData &, RobotPort &, Rk4Plant &, const LoopSettings &, int, int, int>(),
         nb::arg("controller"), nb::arg("port"), nb::arg("kinematics"), nb::arg("settings"), nb::arg("blocks"),
         nb::arg("block_rows"), nb::arg("event_capacity"), nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>(),
         nb::keep_alive<1, 4>())
    .def("bind_block", [](RealTimeLoop & l, int b, nb::handle rec) { l.bind_block(b, recording_rows(l, rec)); },
         nb::arg("b"), nb::arg("rec"), nb::keep_alive<1, 3>())
    .def("bind_display", [](RealTimeLoop & l, nb::handle rec) { l.bind_display(recording_rows(l, rec)); },
         nb::arg("rec"), nb::keep_alive<1, 2>())
    .def("start", &RealTimeLoop::start, nb::arg("end_k"))
    .def("join", &RealTimeLoop::join, nb::call_guard<nb::gil_scoped_release>())
    .def_prop_ro("done", &RealTimeLoop::done)
    .def_prop_ro("stopping", &RealTimeLoop::stopping)
    .def_prop_ro("pending", &RealTimeLoop::pending)
    .def_prop_ro("periods", &RealTimeLoop::periods)
    .def("request_stop", &RealTimeLoop::request_stop)
    .def("replace_controller", &RealTimeLoop::replace_controller, nb::arg("data"), nb::arg("eps_f"))
    .def("full_block",
         [](const RealTimeLoop & l) {
           std::int64_t first_k = 0;
           int count = 0;
           const int b = l.full_block(first_k, count);
           return std::make_tuple(b, first_k, count);
         })
    .def("release_block", &RealTimeLoop::release_block, nb::arg("b"))
    .def("drain_events",
         [](RealTimeLoop & l, Bytes out) {
           return l.drain_events(reinterpret_cast<LoopEvent *>(out.data()),
                                 static_cast<int>(out.shape(0) / sizeof(LoopEvent)));
         },
         nb::arg("out"))
    .def("copy_display",
         [](RealTimeLoop & l) {
           double t = 0.0;
           const std::uint64_t seq = l.copy_display(t);
           return std::make_tuple(seq, t);
         })
    .def_prop_ro("histogram",
                 [](const RealTimeLoop & l) { return Hist(l.histogram().data(), {l.histogram().size()}); },
                 nb::rv_policy::reference_internal)
    .def_prop_ro("counters", [](const RealTimeLoop & l) {
      const LoopCounters & c = l.counters();
      nb::dict d;
      d["periods"] = c.periods;
      d["missed"] = c.missed;
      d["skipped"] = c.skipped;
      d["watchdog_stops"] = c.watchdog_stops;
      d["swaps"] = c.swaps;
      d["overrun_rows"] = c.overrun_rows;
      d["events_lost"] = c.events_lost;
      d["jitter_max"] = c.jitter_max;
      d["controller_sum"] = c.controller_sum;
      d["controller_max"] = c.controller_max;
      d["work_sum"] = c.work_sum;
      d["wall"] = c.wall;
      d["diverged"] = c.diverged;
      d["priority_set"] = c.priority_set;
      return d;
    });
}
