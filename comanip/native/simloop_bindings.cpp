// Python bindings of the simulator's compiled loop (simloop.hpp): no logic here. The Recording's arrays and the
// sensor's draws are numpy arrays bound once (their sizes checked here), and `run` releases the GIL.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>
#include <string>

#include "simloop.hpp"

namespace nb = nanobind;

namespace {

using comanip::OperatorSettings;
using comanip::SensorSettings;
using comanip::SimLoop;
template <typename T, int D>
using Arr = nb::ndarray<T, nb::ndim<D>, nb::c_contig, nb::device::cpu>;
using Bytes = nb::ndarray<nb::numpy, std::uint8_t, nb::ndim<1>>;

// the data of a recording's array of `rows` rows, each of `width` values (0: a 1-D array)
template <typename A>
auto rows_of(const char * name, A & a, std::size_t rows, std::size_t width)
{
  if (a.shape(0) != rows || (width > 0 && (a.ndim() != 2 || a.shape(1) != width)))
    throw std::invalid_argument(std::string("SimLoop.bind_rows: ") + name + " has the wrong shape for this loop");
  return a.data();
}

}  // namespace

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
                   return Bytes(reinterpret_cast<std::uint8_t *>(loop.events()),
                                {static_cast<std::size_t>(loop.event_capacity()) * sizeof(comanip::Event)});
                 },
                 nb::rv_policy::reference_internal);
}
