// Python bindings of the robot link's controller side (udp.hpp): the UDP robot port and the packet codec
// (for the tests, which play the robot from Python and cross-check comanip.link.packet). No logic here.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>
#include <vector>

#include "plant.hpp"
#include "udp.hpp"

namespace nb = nanobind;

namespace {

using comanip::UdpPort;
namespace link = comanip::link;
using In = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

}  // namespace

void bind_udp(nb::module_ & m)
{
  nb::class_<UdpPort, comanip::RobotPort>(m, "UdpPort")
    .def(nb::init<const std::string &, int, const std::string &, int, comanip::Rk4Plant &, const std::vector<double> &,
                  int, double>(),
         nb::arg("local_host"), nb::arg("local_port"), nb::arg("robot_host"), nb::arg("robot_port"),
         nb::arg("kinematics"), nb::arg("limit"), nb::arg("timeout_periods"), nb::arg("dt"), nb::keep_alive<1, 6>())
    .def_prop_ro("local_port", &UdpPort::local_port)
    .def("start", &UdpPort::start)
    .def("stop", &UdpPort::stop)
    .def("send_hold", &UdpPort::send_hold)
    .def("drain", &UdpPort::drain)
    .def("wait_measurement", &UdpPort::wait_measurement, nb::arg("timeout"), nb::call_guard<nb::gil_scoped_release>())
    .def("start_in_phase", &UdpPort::start_in_phase, nb::arg("phase"), nb::call_guard<nb::gil_scoped_release>())
    .def("rtt_quantile", &UdpPort::rtt_quantile, nb::arg("p"))
    .def_prop_ro("counters", [](const UdpPort & p) {
      const comanip::UdpCounters & c = p.counters();
      nb::dict d;
      d["sent"] = c.sent;
      d["send_errors"] = c.send_errors;
      d["accepted"] = c.accepted;
      d["lost"] = c.lost;
      d["duplicate"] = c.duplicate;
      d["late"] = c.late;
      d["invalid"] = c.invalid;
      d["refused"] = c.refused;
      d["refused_check"] = c.refused_check;
      d["peer_version"] = c.peer_version;
      d["peer_joints"] = c.peer_joints;
      d["fault_periods"] = c.fault_periods;
      d["faults"] = c.faults;
      d["watchdog_periods"] = c.watchdog_periods;
      d["clipped_periods"] = c.clipped_periods;
      d["rtt_max"] = c.rtt_max;
      d["flags"] = c.flags;
      return d;
    });

  m.attr("LINK_VERSION") = link::VERSION;
  m.def("link_encode",
        [](int kind, int flags, int joints, std::uint32_t seq, double time, std::uint32_t echo_seq, double echo_time,
           double hold, In payload) {
          link::Header h;
          h.kind = static_cast<std::uint8_t>(kind);
          h.flags = static_cast<std::uint8_t>(flags);
          h.joints = static_cast<std::uint16_t>(joints);
          h.seq = seq;
          h.time = time;
          h.echo_seq = echo_seq;
          h.echo_time = echo_time;
          h.hold = hold;
          const int mm = static_cast<int>(payload.shape(0));
          std::vector<std::uint8_t> out(static_cast<std::size_t>(link::HEADER + 8 * mm + link::TRAILER));
          const std::size_t size = link::encode(h, payload.data(), mm, out.data());
          return nb::bytes(reinterpret_cast<const char *>(out.data()), size);
        },
        nb::arg("kind"), nb::arg("flags"), nb::arg("joints"), nb::arg("seq"), nb::arg("time"), nb::arg("echo_seq"),
        nb::arg("echo_time"), nb::arg("hold"), nb::arg("payload"));
  m.def("link_decode",
        [](nb::bytes data, int kind, int joints, int values) {
          link::Header h;
          std::vector<double> payload(static_cast<std::size_t>(std::max(values, 0)));
          const int check = link::decode(reinterpret_cast<const std::uint8_t *>(data.c_str()), data.size(),
                                         static_cast<std::uint8_t>(kind), static_cast<std::uint16_t>(joints), values, h,
                                         payload.data());
          nb::dict d;
          d["version"] = h.version;
          d["kind"] = h.kind;
          d["flags"] = h.flags;
          d["joints"] = h.joints;
          d["seq"] = h.seq;
          d["time"] = h.time;
          d["echo_seq"] = h.echo_seq;
          d["echo_time"] = h.echo_time;
          d["hold"] = h.hold;
          nb::list p;
          for (double x : payload)
            p.append(x);
          return std::make_tuple(check, d, p);
        },
        nb::arg("data"), nb::arg("kind"), nb::arg("joints"), nb::arg("values"));
}
