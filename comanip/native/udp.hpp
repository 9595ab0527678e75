// The robot link's controller side in C++ (issue 16): a RobotPort (robot_port.hpp) over UDP, speaking the
// packet format version 1 of comanip.link.packet (the Python codec, its specification) byte for byte:
//
//   offset size field
//   0      4    magic "CMNP"          4  2 version (1)      6  1 kind (1 MEASUREMENT, 2 COMMAND)    7  1 flags
//   8      2    joints                10 2 reserved (0)     12 4 seq      16 8 time [s] (sender's monotonic clock)
//   24     4    echo_seq (0xFFFFFFFF: none yet)   28 4 reserved (0)   32 8 echo_time   40 8 hold [s]
//   48     8m   payload f64: MEASUREMENT q[n], v[n], force[2]; COMMAND tau[n_active]
//   48+8m  4    CRC-32 (IEEE 802.3, zlib.crc32) of bytes [0, 48 + 8m)       little-endian throughout
//
// The port follows comanip.link.udp.UdpRobot, the Python specification, rule for rule (the class comment
// below); tests/test_robot_link_native.py holds the two equal. Nothing allocates after construction; the socket
// is the only I/O.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "robot_port.hpp"

namespace comanip {

class Rk4Plant;  // plant.hpp: here only the arm's kinematics (reset at q, v)

namespace link {

constexpr std::uint16_t VERSION = 1;
constexpr std::uint8_t MEASUREMENT = 1, COMMAND = 2;
constexpr std::uint8_t FORCE_FRESH = 1, WATCHDOG = 2, CLIPPED = 4, HOLDING = 8;  // MEASUREMENT flags
constexpr std::uint8_t HOLD = 1;                                                 // COMMAND flag
constexpr std::uint32_t NO_ECHO = 0xFFFFFFFFu;
constexpr int HEADER = 48, TRAILER = 4;

struct Header {
  std::uint16_t version = VERSION;
  std::uint8_t kind = 0, flags = 0;
  std::uint16_t joints = 0;
  std::uint32_t seq = 0;
  double time = 0.0;
  std::uint32_t echo_seq = NO_ECHO;
  double echo_time = 0.0, hold = 0.0;
};

// What a receiver found, in the order it checks (common.md).
enum Check : int { OK = 0, FOREIGN = 1, BAD_VERSION = 2, BAD_KIND = 3, BAD_JOINTS = 4, BAD_SIZE = 5, BAD_CRC = 6 };

std::uint32_t crc32(const std::uint8_t * data, std::size_t size);
// Encode into `out` (52 + 8m bytes); returns the size.
std::size_t encode(const Header & h, const double * payload, int m, std::uint8_t * out);
// Check a datagram for `kind` with `joints` joints and `m` payload values; on OK fill h and payload (m).
int decode(const std::uint8_t * data, std::size_t size, std::uint8_t kind, std::uint16_t joints, int m, Header & h,
           double * payload);

}  // namespace link

struct UdpCounters {
  // sent: commands sent (HOLD included); accepted, lost, duplicate, late, invalid: the measurements' sequence
  // and checks (comanip.link.packet); refused: packets of another version or joint count (the first one's
  // check, version and joints kept for the error); fault_periods, faults: periods read as a sensor fault, how
  // often one began; watchdog_periods, clipped_periods: periods whose measurement the robot flagged so.
  std::int64_t sent = 0, send_errors = 0, accepted = 0, lost = 0, duplicate = 0, late = 0, invalid = 0, refused = 0;
  std::int64_t fault_periods = 0, faults = 0, watchdog_periods = 0, clipped_periods = 0;
  int refused_check = 0, peer_version = 0, peer_joints = 0;
  double rtt_max = 0.0;
  std::uint8_t flags = 0;  // the newest measurement's
};

constexpr int RTT_BINS = 50000;  // 1 us bins up to 50 ms, the last one for anything later

// The controller's end of the link, the rules of comanip.link.udp.UdpRobot (its specification):
// read() drains the socket and keeps the newest valid measurement; a measurement `silent` periods old is
// advanced at its velocity (q + v * min(silent, timeout_periods) * dt; the handle at the measured q, v); from
// `timeout_periods` silent periods on, every period is a sensor fault (force NaN, fresh false); otherwise
// fresh is a new measurement flagged FORCE_FRESH. write() clips tau to the effort limits and sends it. The
// start's handshake (HOLD until the first measurement, then in phase) is driven from Python through
// send_hold(), drain() and wait_measurement() before the loop's thread starts; stop() sends HOLD three times.
class UdpPort : public RobotPort
{
public:
  // local: the address and port to bind (port 0: any free one); robot: where the commands go. `kinematics`:
  // a plant of the robot's arm (n joints); `limit`: the active joints' effort limits (na); dt: the period [s].
  UdpPort(const std::string & local_host, int local_port, const std::string & robot_host, int robot_port,
          Rk4Plant & kinematics, const std::vector<double> & limit, int timeout_periods, double dt);
  ~UdpPort() override;

  int n() const override { return n_; }
  int na() const override { return na_; }
  int local_port() const { return local_port_; }
  void start() override { stopped_ = false; }
  void stop() override;  // three COMMANDs with HOLD (a datagram may be lost), once per start
  void read(double * state, double * force, bool & fresh) override;
  std::uint32_t write(const double * tau, const double * u_ff) override;
  const double * applied_torque() const override { return sent_.data(); }
  bool saturated() const override { return saturated_; }
  const UdpCounters & counters() const { return c_; }

  // The start's handshake (the calling thread, before the loop's): one HOLD command; receive every datagram
  // waiting (true if a measurement was accepted); wait up to `timeout` [s] for the next accepted measurement
  // (true if one came); busy-wait until `phase` [s] after the newest measurement was received, then count the
  // periods from it.
  void send_hold() { send(link::HOLD); }
  bool drain();
  bool wait_measurement(double timeout);
  void start_in_phase(double phase);
  // The p quantile [s] of the round-trip times (upper bin edges; 0 before the first).
  double rtt_quantile(double p) const;

private:
  void send(std::uint8_t flags);
  bool accept(std::size_t size);

  int n_, na_, timeout_periods_, local_port_ = 0;
  double dt_;
  int fd_ = -1;
  std::vector<unsigned char> robot_addr_;  // a sockaddr_in
  Rk4Plant & kin_;
  std::vector<std::uint8_t> rx_, tx_;
  std::vector<double> payload_, sent_, limit_;
  std::vector<std::int64_t> rtt_;  // the histogram, RTT_BINS bins
  Eigen::VectorXd q_, v_;
  double force_[2] = {0.0, 0.0};
  bool have_ = false, saturated_ = false, stopped_ = false;
  int silent_ = 0;                            // periods since the last accepted measurement
  std::uint32_t seq_ = 0, newest_ = 0;       // ours (the next to send), the peer's newest accepted
  std::uint32_t last_echo_ = link::NO_ECHO;  // the newest command a measurement echoed
  double peer_time_ = 0.0, received_at_ = 0.0;
  UdpCounters c_;
};

}  // namespace comanip
