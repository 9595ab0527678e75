// The robot link's controller side (udp.hpp): the packet codec and the UDP robot port.

#include "udp.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include "plant.hpp"
#include "realtime.hpp"  // monotonic_now

namespace comanip {
namespace link {

namespace {

// little-endian stores and loads (the format's byte order, whatever the host's)
template <typename T>
void put(std::uint8_t * p, T v)
{
  std::uint64_t u = 0;
  std::memcpy(&u, &v, sizeof(T));
  for (std::size_t i = 0; i < sizeof(T); ++i)
    p[i] = static_cast<std::uint8_t>(u >> (8 * i));
}

template <typename T>
T get(const std::uint8_t * p)
{
  std::uint64_t u = 0;
  for (std::size_t i = 0; i < sizeof(T); ++i)
    u |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  T v;
  std::memcpy(&v, &u, sizeof(T));
  return v;
}

struct CrcTable {
  std::uint32_t t[256];
  CrcTable()
  {
    for (std::uint32_t i = 0; i < 256; ++i)
    {
      std::uint32_t c = i;
      for (int k = 0; k < 8; ++k)
        c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
  }
};
const CrcTable CRC;

const std::uint8_t MAGIC[4] = {'C', 'M', 'N', 'P'};

}  // namespace

std::uint32_t crc32(const std::uint8_t * data, std::size_t size)
{
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < size; ++i)
    c = CRC.t[(c ^ data[i]) & 0xFFu] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

std::size_t encode(const Header & h, const double * payload, int m, std::uint8_t * out)
{
  std::memcpy(out, MAGIC, 4);
  put<std::uint16_t>(out + 4, h.version);
  out[6] = h.kind;
  out[7] = h.flags;
  put<std::uint16_t>(out + 8, h.joints);
  put<std::uint16_t>(out + 10, 0);
  put<std::uint32_t>(out + 12, h.seq);
  put<double>(out + 16, h.time);
  put<std::uint32_t>(out + 24, h.echo_seq);
  put<std::uint32_t>(out + 28, 0);
  put<double>(out + 32, h.echo_time);
  put<double>(out + 40, h.hold);
  for (int j = 0; j < m; ++j)
    put<double>(out + HEADER + 8 * j, payload[j]);
  const std::size_t body = static_cast<std::size_t>(HEADER + 8 * m);
  put<std::uint32_t>(out + body, crc32(out, body));
  return body + TRAILER;
}

int decode(const std::uint8_t * data, std::size_t size, std::uint8_t kind, std::uint16_t joints, int m, Header & h,
           double * payload)
{
  if (size < static_cast<std::size_t>(HEADER + TRAILER) || std::memcmp(data, MAGIC, 4) != 0)
    return FOREIGN;
  h.version = get<std::uint16_t>(data + 4);
  if (h.version != VERSION)
    return BAD_VERSION;
  h.kind = data[6];
  if (h.kind != kind)
    return BAD_KIND;
  h.joints = get<std::uint16_t>(data + 8);
  if (h.joints != joints)
    return BAD_JOINTS;
  const std::size_t body = static_cast<std::size_t>(HEADER + 8 * m);
  if (size != body + TRAILER || get<std::uint32_t>(data + body) != crc32(data, body))
    return BAD_CRC;
  h.flags = data[7];
  h.seq = get<std::uint32_t>(data + 12);
  h.time = get<double>(data + 16);
  h.echo_seq = get<std::uint32_t>(data + 24);
  h.echo_time = get<double>(data + 32);
  h.hold = get<double>(data + 40);
  for (int j = 0; j < m; ++j)
    payload[j] = get<double>(data + HEADER + 8 * j);
  return OK;
}

}  // namespace link

namespace {

sockaddr_in address(const std::string & host, int port, const char * what)
{
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<std::uint16_t>(port));
  if (port < 0 || port > 65535 || inet_pton(AF_INET, host.c_str(), &a.sin_addr) != 1)
    throw std::invalid_argument(std::string("UdpPort: the ") + what + " address " + host + ":" + std::to_string(port)
                                + " is not an IPv4 address and port (e.g. 127.0.0.1:9870)");
  return a;
}

}  // namespace

UdpPort::UdpPort(const std::string & local_host, int local_port, const std::string & robot_host, int robot_port,
                 Rk4Plant & kinematics, const std::vector<double> & limit, int timeout_periods, double dt)
: n_(kinematics.n()), na_(static_cast<int>(limit.size())), timeout_periods_(timeout_periods), dt_(dt),
  kin_(kinematics), limit_(limit)
{
  if (na_ < 1 || na_ > n_ || timeout_periods < 1 || !(dt > 0.0))
    throw std::invalid_argument("UdpPort: 1..n effort limits (the active joints'), a timeout of at least one "
                                "period, a period > 0");
  const sockaddr_in local = address(local_host, local_port, "local");
  const sockaddr_in robot = address(robot_host, robot_port, "robot's");
  robot_addr_.resize(sizeof(robot));
  std::memcpy(robot_addr_.data(), &robot, sizeof(robot));
  fd_ = socket(AF_INET, SOCK_DGRAM, 0);
  if (fd_ < 0)
    throw std::runtime_error(std::string("UdpPort: no UDP socket: ") + std::strerror(errno));
  if (bind(fd_, reinterpret_cast<const sockaddr *>(&local), sizeof(local)) != 0
      || fcntl(fd_, F_SETFL, fcntl(fd_, F_GETFL) | O_NONBLOCK) != 0)
  {
    const std::string why = std::strerror(errno);
    close(fd_);
    throw std::runtime_error("UdpPort: cannot listen on " + local_host + ":" + std::to_string(local_port) + ": "
                             + why + " (another port, or stop what uses it)");
  }
  sockaddr_in bound{};
  socklen_t len = sizeof(bound);
  getsockname(fd_, reinterpret_cast<sockaddr *>(&bound), &len);
  local_port_ = ntohs(bound.sin_port);
  rx_.assign(65536, 0);  // a UDP datagram's largest payload: nothing is cut
  tx_.assign(static_cast<std::size_t>(link::HEADER + 8 * na_ + link::TRAILER), 0);
  payload_.assign(static_cast<std::size_t>(2 * n_ + 2), 0.0);
  sent_.assign(static_cast<std::size_t>(na_), 0.0);
  rtt_.assign(RTT_BINS, 0);
  q_ = Eigen::VectorXd::Zero(n_);
  v_ = Eigen::VectorXd::Zero(n_);
}

UdpPort::~UdpPort()
{
  if (fd_ >= 0)
    close(fd_);
}

bool UdpPort::accept(std::size_t size)
{
  link::Header h;
  const int check = link::decode(rx_.data(), size, link::MEASUREMENT, static_cast<std::uint16_t>(n_), 2 * n_ + 2, h,
                                 payload_.data());
  if (check == link::BAD_VERSION || check == link::BAD_JOINTS)  // the peer is refused (Python raises)
  {
    if (c_.refused++ == 0)
    {
      c_.refused_check = check;
      c_.peer_version = h.version;
      c_.peer_joints = h.joints;
    }
    return false;
  }
  if (check != link::OK)
  {
    ++c_.invalid;
    return false;
  }
  const std::int32_t d = have_ ? static_cast<std::int32_t>(h.seq - newest_) : 1;  // serial arithmetic
  if (d == 0)
  {
    ++c_.duplicate;
    return false;
  }
  if (d < 0)
  {
    ++c_.late;
    return false;
  }
  c_.lost += d - 1;
  ++c_.accepted;
  const double now = monotonic_now();
  have_ = true;
  newest_ = h.seq;
  peer_time_ = h.time;
  received_at_ = now;
  c_.flags = h.flags;
  for (int j = 0; j < n_; ++j)
  {
    q_[j] = payload_[static_cast<std::size_t>(j)];
    v_[j] = payload_[static_cast<std::size_t>(n_ + j)];
  }
  force_[0] = payload_[static_cast<std::size_t>(2 * n_)];
  force_[1] = payload_[static_cast<std::size_t>(2 * n_ + 1)];
  if (h.echo_seq != link::NO_ECHO && h.echo_seq != last_echo_)  // echoes a new command: a round-trip time
  {
    last_echo_ = h.echo_seq;
    const double rtt = now - h.echo_time - h.hold;
    c_.rtt_max = std::max(c_.rtt_max, rtt);
    const std::int64_t b = static_cast<std::int64_t>(rtt * 1e6);
    ++rtt_[static_cast<std::size_t>(std::min<std::int64_t>(std::max<std::int64_t>(b, 0), RTT_BINS - 1))];
  }
  return true;
}

bool UdpPort::drain()
{
  bool got = false;
  for (;;)
  {
    const ssize_t size = recv(fd_, rx_.data(), rx_.size(), 0);
    if (size >= 0)
      got = accept(static_cast<std::size_t>(size)) || got;
    else if (errno != ECONNREFUSED)  // an ICMP error of an earlier send: nothing received, go on
      return got;                    // nothing more waiting (EAGAIN), or an error the next period sees again
  }
}

bool UdpPort::wait_measurement(double timeout)
{
  const std::int64_t accepted = c_.accepted;
  const double deadline = monotonic_now() + timeout;
  while (c_.accepted == accepted)
  {
    const double remaining = deadline - monotonic_now();
    if (remaining <= 0.0 || c_.refused)
      return false;
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(std::ceil(remaining * 1e3))) > 0)
      drain();
  }
  return true;
}

void UdpPort::start_in_phase(double phase)
{
  const double until = received_at_ + phase;
  while (monotonic_now() < until)
  {
  }
  silent_ = 0;
}

void UdpPort::read(double * state, double * force, bool & fresh)
{
  if (drain())
  {
    silent_ = 0;
    kin_.reset(q_, v_);  // the handle's position and velocity at the measured state
  }
  else
    ++silent_;
  // a measurement `silent` periods old is advanced to now at its velocity
  const double ahead = static_cast<double>(std::min(silent_, timeout_periods_)) * dt_;
  for (int j = 0; j < n_; ++j)
  {
    state[j] = q_[j] + v_[j] * ahead;
    state[n_ + j] = v_[j];
  }
  std::copy_n(kin_.handle_position().data(), 2, state + 2 * n_);
  std::copy_n(kin_.handle_velocity().data(), 2, state + 2 * n_ + 2);
  if (c_.flags & link::WATCHDOG)
    ++c_.watchdog_periods;
  if (c_.flags & link::CLIPPED)
    ++c_.clipped_periods;
  if (silent_ >= timeout_periods_)  // a sensor fault: the generator latches it and stops
  {
    if (silent_ == timeout_periods_)
      ++c_.faults;
    ++c_.fault_periods;
    force[0] = force[1] = NAN;
    fresh = false;
  }
  else
  {
    force[0] = force_[0];
    force[1] = force_[1];
    fresh = silent_ == 0 && (c_.flags & link::FORCE_FRESH) != 0;
  }
}

void UdpPort::send(std::uint8_t flags)
{
  link::Header h;
  h.kind = link::COMMAND;
  h.flags = flags;
  h.joints = static_cast<std::uint16_t>(na_);
  h.seq = seq_++;
  h.time = monotonic_now();
  if (have_)
  {
    h.echo_seq = newest_;
    h.echo_time = peer_time_;
    h.hold = h.time - received_at_;
  }
  const std::size_t size = link::encode(h, sent_.data(), na_, tx_.data());
  ++c_.sent;
  if (sendto(fd_, tx_.data(), size, 0, reinterpret_cast<const sockaddr *>(robot_addr_.data()),
             static_cast<socklen_t>(robot_addr_.size())) != static_cast<ssize_t>(size))
    ++c_.send_errors;  // the robot's port is closed, or the network is down: its watchdog stops it
}

std::uint32_t UdpPort::write(const double * tau, const double *)
{
  bool clipped = false;
  for (int j = 0; j < na_; ++j)
  {
    const double lim = limit_[static_cast<std::size_t>(j)];
    sent_[static_cast<std::size_t>(j)] = std::min(std::max(tau[j], -lim), lim);
    clipped = clipped || sent_[static_cast<std::size_t>(j)] != tau[j];
  }
  saturated_ = clipped || (c_.flags & link::CLIPPED) != 0;
  send(0);
  return saturated_ ? SATURATED : 0u;
}

void UdpPort::stop()
{
  if (stopped_)
    return;
  stopped_ = true;
  for (int i = 0; i < 3; ++i)
    send(link::HOLD);
}

double UdpPort::rtt_quantile(double p) const
{
  std::int64_t total = 0;
  for (std::int64_t c : rtt_)
    total += c;
  if (total == 0)
    return 0.0;
  const double target = p * static_cast<double>(total);  // the first bin whose cumulative count reaches it
  std::int64_t cum = 0;
  for (int b = 0; b < RTT_BINS; ++b)
  {
    cum += rtt_[static_cast<std::size_t>(b)];
    if (static_cast<double>(cum) >= target)
      return static_cast<double>(b + 1) * 1e-6;
  }
  return static_cast<double>(RTT_BINS) * 1e-6;
}

}  // namespace comanip
