// Python bindings of the trajectory generator (otg.hpp); no logic here. comanip/otg/native.py builds the OTG
// contract on them: its TaskInput / TaskReference records are views of the buffers below, so that one period is
// one call, `OTG.update(input_buffer, output_buffer, t, fresh)`, that copies no array.
#include <cstddef>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include "otg.hpp"

namespace nb = nanobind;

namespace {

using comanip::OTG;
using comanip::OTGSettings;

// The storage of one TaskInput (its force is viewed by a numpy array) and of one TaskReference.
struct InputBuffer {
  explicit InputBuffer(int d) : dim(d) { in.fresh = true; }
  int dim;
  comanip::TaskInput in{};
};

struct OutputBuffer {
  explicit OutputBuffer(int d) : dim(d) {}
  int dim;
  comanip::TaskReference out{};
};

// a numpy view of n values at p, kept alive by `owner`
template <class T>
nb::ndarray<nb::numpy, T, nb::ndim<1>> view(T* p, std::size_t n, nb::handle owner) {
  std::size_t shape[1] = {n};
  return nb::ndarray<nb::numpy, T, nb::ndim<1>>(p, 1, shape, owner);
}

}  // namespace

void bind_otg(nb::module_& m) {
  m.attr("OTG_MAX_EVENTS") = comanip::MAX_EVENTS;
  m.attr("OTG_EVENT_SIZE") = sizeof(comanip::Event);
  m.attr("OTG_INVALID_TIME") = comanip::OTG_INVALID_TIME;

  nb::class_<OTGSettings>(m, "OTGSettings")
    .def(nb::init<>())
    .def_rw("v0", &OTGSettings::v0)
    .def_rw("eps_r", &OTGSettings::eps_r)
    .def_rw("eps_f", &OTGSettings::eps_f)
    .def_rw("dt", &OTGSettings::dt)
    .def_rw("on_pos", &OTGSettings::on_pos)
    .def_rw("on_neg", &OTGSettings::on_neg)
    .def_rw("off_pos", &OTGSettings::off_pos)
    .def_rw("off_neg", &OTGSettings::off_neg)
    .def_rw("filter_tau", &OTGSettings::filter_tau)
    .def_rw("stale_timeout", &OTGSettings::stale_timeout)
    .def_rw("force_max", &OTGSettings::force_max)
    .def_rw("turn_rate_max", &OTGSettings::turn_rate_max)
    .def_rw("turn_accel_max", &OTGSettings::turn_accel_max)
    .def_rw("reverse_angle", &OTGSettings::reverse_angle)
    .def_rw("eps_switch", &OTGSettings::eps_switch);

  nb::class_<InputBuffer>(m, "OTGInputBuffer")
    .def(nb::init<int>(), nb::arg("dim"))
    .def_ro("dim", &InputBuffer::dim)
    .def_prop_ro("force", [](nb::handle self) {
      InputBuffer& b = nb::cast<InputBuffer&>(self);
      return view<double>(b.in.force, static_cast<std::size_t>(b.dim), self);
    });

  nb::class_<OutputBuffer>(m, "OTGOutputBuffer")
    .def(nb::init<int>(), nb::arg("dim"))
    .def_ro("dim", &OutputBuffer::dim)
    .def_prop_ro("position", [](nb::handle self) {
      OutputBuffer& b = nb::cast<OutputBuffer&>(self);
      return view<const double>(b.out.position, static_cast<std::size_t>(b.dim), self);
    })
    .def_prop_ro("velocity", [](nb::handle self) {
      OutputBuffer& b = nb::cast<OutputBuffer&>(self);
      return view<const double>(b.out.velocity, static_cast<std::size_t>(b.dim), self);
    })
    .def_prop_ro("acceleration", [](nb::handle self) {
      OutputBuffer& b = nb::cast<OutputBuffer&>(self);
      return view<const double>(b.out.acceleration, static_cast<std::size_t>(b.dim), self);
    })
    .def_prop_ro("event_bytes", [](nb::handle self) {  // the events as raw bytes: numpy gives them EVENT_DTYPE
      OutputBuffer& b = nb::cast<OutputBuffer&>(self);
      return view<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(b.out.events),
                                      sizeof(b.out.events), self);
    })
    .def_prop_ro("speed", [](const OutputBuffer& b) { return b.out.speed; })
    .def_prop_ro("phase", [](const OutputBuffer& b) { return b.out.phase; })
    .def_prop_ro("state", [](const OutputBuffer& b) { return b.out.state; })
    .def_prop_ro("fault", [](const OutputBuffer& b) { return b.out.fault; })
    .def_prop_ro("n_events", [](const OutputBuffer& b) { return b.out.n_events; });

  nb::class_<OTG>(m, "OTG")
    .def(nb::init<const OTGSettings&, int>(), nb::arg("settings"), nb::arg("dim"))
    .def(nb::init<const OTG&>(), nb::arg("other"))  // an independent copy of a run's state
    .def(
      "reset",
      [](OTG& o, const std::vector<double>& position, double heading) {
        o.reset(position.empty() ? nullptr : position.data(), heading);
      },
      nb::arg("position"), nb::arg("heading"))
    .def(
      "update",
      [](OTG& o, InputBuffer& in, OutputBuffer& out, double t, bool fresh) {
        if (in.dim != o.dim() || out.dim != o.dim()) throw nb::value_error("the records' dimension is not the OTG's");
        in.in.t = t;
        in.in.fresh = fresh;
        return o.update(in.in, out.out);
      },
      nb::arg("input"), nb::arg("output"), nb::arg("t"), nb::arg("fresh"))
    .def_prop_ro("dim", &OTG::dim)
    .def_prop_ro("time", &OTG::time)
    .def_prop_ro("force", &OTG::force)
    .def_prop_ro("sense", &OTG::sense)
    .def_prop_ro("force_xy", [](nb::handle self) {
      return view<const double>(nb::cast<OTG&>(self).force_xy(), 2, self);
    })
    .def_prop_ro("heading", &OTG::heading)
    .def_prop_ro("turn_rate", &OTG::turn_rate)
    .def_prop_ro("path_length", &OTG::path_length)
    .def_prop_ro("speed_rate", &OTG::speed_rate)
    .def_prop_ro("speed", &OTG::speed)
    .def_prop_ro("phase", &OTG::phase)
    .def_prop_ro("fault", &OTG::fault);
}
