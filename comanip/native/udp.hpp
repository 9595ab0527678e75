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
// Each period read() takes the newest valid MEASUREMENT that arrived (non-blocking receive of every datagram
// waiting), counting the lost (sequence gaps), duplicate, late (reordered) and invalid ones and those of a
// refused peer (another version or joint count: the first such packet's figures are kept for the error
// message); the round-trip time comes from the measurement's echo of a command (now - echo_time - hold). The
// handle's position and velocity for the row are the arm's kinematics at the measured q, v. Until the first
// measurement the commands say HOLD (and the force is zero). After `timeout_periods` periods without a new
// measurement the force sample is NaN once (the generator's fault stop; zero after it while the link stays
// lost) and write() sends the controller's feedforward u_ff alone; stop() sends a COMMAND with HOLD. Nothing allocates
// after construction; the socket is the only I/O.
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
  std::int64_t received = 0, accepted = 0, lost = 0, duplicate = 0, late = 0, invalid = 0, refused = 0;
  std::int64_t sent = 0, send_errors = 0, missing_periods = 0, link_faults = 0;
  int refused_check = 0, peer_version = 0, peer_joints = 0;  // the first refused packet's
  double rtt_last = NAN, rtt_max = 0.0, rtt_sum = 0.0;
  std::int64_t rtt_count = 0;
  std::uint8_t flags = 0;  // the newest measurement's
};

class UdpPort : public RobotPort
{
public:
  // local: the address and port to bind (port 0: any free one); robot: where the commands go. `kinematics`:
  // a plant of the robot's arm (n joints, na active). timeout_periods >= 1.
  UdpPort(const std::string & local_host, int local_port, const std::string & robot_host, int robot_port,
          Rk4Plant & kinematics, int na, int timeout_periods);
  ~UdpPort() override;

  int n() const override { return n_; }
  int na() const override { return na_; }
  int local_port() const { return local_port_; }
  void start() override {}
  void stop() override;  // one COMMAND with HOLD
  void read(double * state, double * force, bool & fresh) override;
  std::uint32_t write(const double * tau, const double * u_ff) override;
  const double * applied_torque() const override { return sent_.data(); }
  bool saturated() const override { return (c_.flags & link::CLIPPED) != 0; }
  bool linked() const { return have_ && missing_ < timeout_periods_; }
  const UdpCounters & counters() const { return c_; }

private:
  void send(std::uint8_t flags, const double * tau);
  void take(const link::Header & h, double now);

  int n_, na_, timeout_periods_, local_port_ = 0;
  int fd_ = -1;
  std::vector<unsigned char> robot_addr_;  // a sockaddr_in
  Rk4Plant & kin_;
  std::vector<std::uint8_t> rx_, tx_;
  std::vector<double> payload_, sent_;
  Eigen::VectorXd q_, v_;
  double force_[2] = {0.0, 0.0};
  bool have_ = false, fresh_ = false;
  int missing_ = 0;
  std::uint32_t seq_ = 0, newest_ = 0;       // ours (the next to send), the peer's newest accepted
  double peer_time_ = 0.0, received_at_ = 0.0;
  UdpCounters c_;
};

}  // namespace comanip
