// The robot link's controller side (udp.hpp): the packet codec and the UDP robot port.

#include "udp.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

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
                 Rk4Plant & kinematics, int na, int timeout_periods)
: n_(kinematics.n()), na_(na), timeout_periods_(timeout_periods), kin_(kinematics)
{
  if (na < 1 || na > n_ || timeout_periods < 1)
    throw std::invalid_argument("UdpPort: 1..n active joints, a timeout of at least one period");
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
  rx_.assign(65536, 0);
  tx_.assign(static_cast<std::size_t>(link::HEADER + 8 * na_ + link::TRAILER), 0);
  payload_.assign(static_cast<std::size_t>(2 * n_ + 2), 0.0);
  sent_.assign(static_cast<std::size_t>(na_), 0.0);
  q_ = Eigen::VectorXd::Zero(n_);
  v_ = Eigen::VectorXd::Zero(n_);
}

UdpPort::~UdpPort()
{
  if (fd_ >= 0)
    close(fd_);
}

void UdpPort::take(const link::Header & h, double now)
{
  newest_ = h.seq;
  peer_time_ = h.time;
  received_at_ = now;
  have_ = true;
  ++c_.accepted;
  c_.flags = h.flags;
  fresh_ = (h.flags & link::FORCE_FRESH) != 0;
  for (int j = 0; j < n_; ++j)
  {
    q_[j] = payload_[static_cast<std::size_t>(j)];
    v_[j] = payload_[static_cast<std::size_t>(n_ + j)];
  }
  force_[0] = payload_[static_cast<std::size_t>(2 * n_)];
  force_[1] = payload_[static_cast<std::size_t>(2 * n_ + 1)];
  if (h.echo_seq != link::NO_ECHO)
  {
    const double rtt = now - h.echo_time - h.hold;
    c_.rtt_last = rtt;
    c_.rtt_max = std::max(c_.rtt_max, rtt);
    c_.rtt_sum += rtt;
    ++c_.rtt_count;
  }
}

void UdpPort::read(double * state, double * force, bool & fresh)
{
  bool got = false;
  link::Header h;
  for (;;)
  {
    const ssize_t size = recv(fd_, rx_.data(), rx_.size(), 0);
    if (size < 0)
      break;  // nothing more waiting (EAGAIN), or an error the next period sees again
    ++c_.received;
    const int check = link::decode(rx_.data(), static_cast<std::size_t>(size), link::MEASUREMENT,
                                   static_cast<std::uint16_t>(n_), 2 * n_ + 2, h, payload_.data());
    if (check == link::BAD_VERSION || check == link::BAD_JOINTS)
    {
      if (c_.refused++ == 0)
      {
        c_.refused_check = check;
        c_.peer_version = h.version;
        c_.peer_joints = h.joints;
      }
      continue;
    }
    if (check != link::OK)
    {
      ++c_.invalid;
      continue;
    }
    const std::int32_t d = static_cast<std::int32_t>(h.seq - newest_);  // serial arithmetic
    if (have_ && d == 0)
      ++c_.duplicate;
    else if (have_ && d < 0)
      ++c_.late;
    else
    {
      if (have_)
        c_.lost += d - 1;
      take(h, monotonic_now());
      got = true;
    }
  }
  if (got)
  {
    missing_ = 0;
    kin_.reset(q_, v_);  // the handle's position and velocity at the measured state
  }
  else if (have_)
  {
    fresh_ = false;
    ++c_.missing_periods;
    if (missing_ <= timeout_periods_ && ++missing_ == timeout_periods_)
      ++c_.link_faults;
  }
  std::copy_n(q_.data(), n_, state);
  std::copy_n(v_.data(), n_, state + n_);
  std::copy_n(kin_.handle_position().data(), 2, state + 2 * n_);
  std::copy_n(kin_.handle_velocity().data(), 2, state + 2 * n_ + 2);
  fresh = true;
  if (!have_ || missing_ > timeout_periods_)  // no robot yet (the commands say HOLD), or lost after the stop
    force[0] = force[1] = 0.0;
  else if (missing_ == timeout_periods_)  // the link just got lost: one invalid sample, the fault stop
    force[0] = force[1] = NAN;
  else
  {
    force[0] = force_[0];
    force[1] = force_[1];
    fresh = fresh_;
  }
}

void UdpPort::send(std::uint8_t flags, const double * tau)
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
  const std::size_t size = link::encode(h, tau, na_, tx_.data());
  if (sendto(fd_, tx_.data(), size, 0, reinterpret_cast<const sockaddr *>(robot_addr_.data()),
             static_cast<socklen_t>(robot_addr_.size())) == static_cast<ssize_t>(size))
    ++c_.sent;
  else
    ++c_.send_errors;
}

std::uint32_t UdpPort::write(const double * tau, const double * u_ff)
{
  if (!have_)  // no measurement yet: the robot stays on its brakes
  {
    send(link::HOLD, sent_.data());
    return 0u;
  }
  const double * u = linked() ? tau : u_ff;  // without measurements, no feedback on stale ones
  std::copy_n(u, na_, sent_.data());
  send(0, sent_.data());
  return saturated() ? SATURATED : 0u;
}

void UdpPort::stop()
{
  std::fill(sent_.begin(), sent_.end(), 0.0);
  send(link::HOLD, sent_.data());
}

}  // namespace comanip
