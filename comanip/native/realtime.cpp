// The compiled real-time loop (realtime.hpp): the period of comanip/live/loop.py (RealTimeLoop.run), step for
// step, on its own thread.

#include "realtime.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <stdexcept>

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

namespace comanip {

double monotonic_now()
{
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

namespace {

void sleep_until(double t)
{
  timespec ts;
  ts.tv_sec = static_cast<time_t>(std::floor(t));
  ts.tv_nsec = static_cast<long>((t - std::floor(t)) * 1e9);
  if (ts.tv_nsec >= 1000000000L)
  {
    ts.tv_sec += 1;
    ts.tv_nsec -= 1000000000L;
  }
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR)
  {
  }
}

// the calling thread's scheduling (LoopSettings::priority); true if the system took it
bool set_priority(int priority)
{
  if (priority > 0)
  {
    sched_param p{};
    p.sched_priority = priority;
    return pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
  }
  if (priority < 0)
    return setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), priority) == 0;
  return true;
}

// a one-row RowArrays over storage of its own (d: doubles, i: int8, b: bools)
RowArrays own_row(int n, int na, std::vector<double> & d, std::vector<std::int8_t> & i, std::unique_ptr<bool[]> & b)
{
  d.assign(static_cast<std::size_t>((2 * n + 4) + 2 * n + 2 * na + na + 4 + 1), 0.0);
  i.assign(2, 0);
  b.reset(new bool[3]{false, false, true});
  RowArrays r;
  double * p = d.data();
  r.plant_state = p;
  r.reference = p += 2 * n + 4;
  r.torques = p += 2 * n;
  r.tau = p += 2 * na;
  r.forces = p += na;
  r.ref_speed = p + 4;
  r.phase = i.data();
  r.state = i.data() + 1;
  r.saturated = b.get();
  r.fault = b.get() + 1;
  r.fresh = b.get() + 2;
  r.rows = 1;
  return r;
}

// row i of src into row j of dst
void copy_row(const RowArrays & src, int i, const RowArrays & dst, int j, int n, int na)
{
  auto rows = [](const double * a, int row, int width, double * b, int brow) {
    std::copy_n(a + static_cast<std::ptrdiff_t>(row) * width, width, b + static_cast<std::ptrdiff_t>(brow) * width);
  };
  rows(src.plant_state, i, 2 * n + 4, dst.plant_state, j);
  rows(src.reference, i, 2 * n, dst.reference, j);
  rows(src.torques, i, 2 * na, dst.torques, j);
  rows(src.tau, i, na, dst.tau, j);
  rows(src.forces, i, 4, dst.forces, j);
  dst.ref_speed[j] = src.ref_speed[i];
  dst.phase[j] = src.phase[i];
  dst.state[j] = src.state[i];
  dst.saturated[j] = src.saturated[i];
  dst.fault[j] = src.fault[i];
  dst.fresh[j] = src.fresh[i];
}

}  // namespace

// ------------------------------------------------------------------------------------------------ mailbox
ForceMailbox::ForceMailbox(double timeout) : when_(-INFINITY), timeout_(timeout)
{
  if (!(timeout > 0.0))
    throw std::invalid_argument("ForceMailbox: the timeout is a time [s] > 0");
  last_[2] = -INFINITY;
}

void ForceMailbox::store(double fx, double fy, double when)
{
  const std::uint32_t s = seq_.load(std::memory_order_relaxed);
  seq_.store(s + 1, std::memory_order_relaxed);  // odd: a write in progress
  std::atomic_thread_fence(std::memory_order_release);
  fx_.store(fx, std::memory_order_relaxed);
  fy_.store(fy, std::memory_order_relaxed);
  when_.store(when, std::memory_order_relaxed);
  seq_.store(s + 2, std::memory_order_release);
}

void ForceMailbox::set(double fx, double fy)
{
  if (!closed_.load(std::memory_order_acquire))
    store(fx, fy, monotonic_now());
}

void ForceMailbox::clear() { store(0.0, 0.0, -INFINITY); }

void ForceMailbox::close()
{
  closed_.store(true, std::memory_order_release);
  clear();
}

bool ForceMailbox::read(double now, double * f)
{
  for (int attempt = 0; attempt < 8; ++attempt)
  {
    const std::uint32_t s0 = seq_.load(std::memory_order_acquire);
    if (s0 & 1u)
      continue;
    const double x = fx_.load(std::memory_order_relaxed), y = fy_.load(std::memory_order_relaxed),
                 w = when_.load(std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_acquire);
    if (seq_.load(std::memory_order_relaxed) == s0)
    {
      last_[0] = x;
      last_[1] = y;
      last_[2] = w;
      break;
    }
  }
  if (now - last_[2] > timeout_)
  {
    f[0] = f[1] = 0.0;
    return false;
  }
  f[0] = last_[0];
  f[1] = last_[1];
  return true;
}

// ------------------------------------------------------------------------------------------------ ports
SimulatedPort::SimulatedPort(Rk4Plant & plant, ForceMailbox & mailbox) : plant_(plant), mailbox_(mailbox) {}

void SimulatedPort::read(double * state, double * force, bool & fresh)
{
  const int n = plant_.n();
  std::copy_n(plant_.q().data(), n, state);
  std::copy_n(plant_.v().data(), n, state + n);
  std::copy_n(plant_.handle_position().data(), 2, state + 2 * n);
  std::copy_n(plant_.handle_velocity().data(), 2, state + 2 * n + 2);
  mailbox_.read(monotonic_now(), f_);
  force[0] = f_[0];
  force[1] = f_[1];
  fresh = true;  // the sensor reports every period: the newest sample, or zero once it is too old
}

std::uint32_t SimulatedPort::write(const double * tau, const double *)
{
  const std::uint32_t r = plant_.advance(tau, f_[0], f_[1]);
  saturated_ = (r & SATURATED) != 0;
  return r;
}

void StallingPort::read(double * state, double * force, bool & fresh)
{
  if (calls_++ == at_)
  {
    timespec ts{static_cast<time_t>(seconds_), static_cast<long>((seconds_ - std::floor(seconds_)) * 1e9)};
    nanosleep(&ts, nullptr);
  }
  inner_.read(state, force, fresh);
}

// ------------------------------------------------------------------------------------------------ the loop
RealTimeLoop::RealTimeLoop(ControllerData & controller, RobotPort & port, Rk4Plant & kinematics,
                           const LoopSettings & s, int blocks, int block_rows, int event_capacity)
: current_(&controller), port_(port), kin_(kinematics), s_(s), n_(port.n()), na_(port.na()), block_rows_(block_rows),
  blocks_(static_cast<std::size_t>(std::max(blocks, 0))), state_(static_cast<std::size_t>(std::max(blocks, 0))),
  first_k_(blocks_.size(), 0), count_(blocks_.size(), 0)
{
  const ControllerModel & cm = *controller.owner;
  if (cm.n() != n_ || cm.na() != na_ || kinematics.n() != n_)
    throw std::invalid_argument("RealTimeLoop: the controller, the robot and the kinematics have different joints");
  if (blocks < 2 || block_rows < 1 || event_capacity < 2 * MAX_EVENTS)
    throw std::invalid_argument("RealTimeLoop: at least two blocks of one row, events for two periods");
  if (!(s.dt > 0.0) || !(s.spin >= 0.0 && s.spin < s.dt) || !(s.watchdog >= s.dt) || !(s.max_catchup >= s.dt)
      || s.publish_every < 1 || s.priority < -20 || s.priority > 99)
    throw std::invalid_argument("RealTimeLoop: dt > 0, spin in [0, dt), watchdog and max_catchup >= dt, "
                                "publish_every >= 1, priority in -20..99");
  for (auto & st : state_)
    st.store(BLOCK_FREE);
  scratch_ = own_row(n_, na_, scratch_d_, scratch_i_, scratch_b_);
  snap_ = own_row(n_, na_, snap_d_, snap_i_, snap_b_);
  events_.resize(static_cast<std::size_t>(event_capacity));
  state_buf_.assign(static_cast<std::size_t>(2 * n_ + 4), 0.0);
  q_ref_ = Eigen::VectorXd::Zero(n_);
  zero_ = Eigen::VectorXd::Zero(n_);
  hist_.assign(JITTER_BINS, 0);
}

RealTimeLoop::~RealTimeLoop()
{
  request_stop();
  if (thread_.joinable())
    thread_.join();
}

void RealTimeLoop::bind_block(int b, const RowArrays & rows)
{
  if (thread_.joinable() || b < 0 || b >= blocks() || rows.rows != block_rows_)
    throw std::invalid_argument("RealTimeLoop.bind_block: before start, a block index and block_rows rows");
  blocks_[static_cast<std::size_t>(b)] = rows;
}

void RealTimeLoop::bind_display(const RowArrays & row)
{
  if (thread_.joinable() || row.rows != 1)
    throw std::invalid_argument("RealTimeLoop.bind_display: before start, one row");
  display_ = row;
}

void RealTimeLoop::start(std::int64_t end_k)
{
  for (const RowArrays & b : blocks_)
    if (b.plant_state == nullptr)
      throw std::invalid_argument("RealTimeLoop.start: bind every block first");
  if (display_.plant_state == nullptr)
    throw std::invalid_argument("RealTimeLoop.start: bind the display row first");
  if (thread_.joinable() || done())
    throw std::invalid_argument("RealTimeLoop.start: a loop runs once");
  thread_ = std::thread([this, end_k] { run(end_k); });
}

void RealTimeLoop::join()
{
  if (thread_.joinable())
    thread_.join();
}

bool RealTimeLoop::replace_controller(ControllerData * data, double eps_f)
{
  if (data == nullptr || data->owner->n() != n_ || data->owner->na() != na_)
    throw std::invalid_argument("RealTimeLoop.replace_controller: a controller of the loop's joints");
  pending_eps_f_.store(eps_f, std::memory_order_relaxed);
  return pending_.exchange(data, std::memory_order_acq_rel) != nullptr;
}

int RealTimeLoop::full_block(std::int64_t & first_k, int & count) const
{
  const std::size_t b = static_cast<std::size_t>(next_);
  if (state_[b].load(std::memory_order_acquire) != BLOCK_FULL)
    return -1;
  first_k = first_k_[b];
  count = count_[b];
  return next_;
}

void RealTimeLoop::release_block(int b)
{
  if (b != next_ || state_[static_cast<std::size_t>(b)].load(std::memory_order_acquire) != BLOCK_FULL)
    throw std::invalid_argument("RealTimeLoop.release_block: release the block full_block returned");
  next_ = (next_ + 1) % blocks();
  state_[static_cast<std::size_t>(b)].store(BLOCK_FREE, std::memory_order_release);
}

int RealTimeLoop::drain_events(LoopEvent * out, int capacity)
{
  const std::int64_t tail = ev_tail_.load(std::memory_order_relaxed);
  const std::int64_t head = ev_head_.load(std::memory_order_acquire);
  const int m = static_cast<int>(std::min<std::int64_t>(head - tail, capacity));
  const std::int64_t cap = static_cast<std::int64_t>(events_.size());
  for (int j = 0; j < m; ++j)
    out[j] = events_[static_cast<std::size_t>((tail + j) % cap)];
  ev_tail_.store(tail + m, std::memory_order_release);
  return m;
}

std::uint64_t RealTimeLoop::copy_display(double & t)
{
  std::lock_guard<std::mutex> lock(snap_mutex_);
  if (snap_seq_ > 0)
    copy_row(snap_, 0, display_, 0, n_, na_);
  t = snap_t_;
  return snap_seq_;
}

void RealTimeLoop::push_event(const LoopEvent & ev)
{
  const std::int64_t head = ev_head_.load(std::memory_order_relaxed);
  if (head - ev_tail_.load(std::memory_order_acquire) >= static_cast<std::int64_t>(events_.size()))
  {
    ++c_.events_lost;
    return;
  }
  events_[static_cast<std::size_t>(head % static_cast<std::int64_t>(events_.size()))] = ev;
  ev_head_.store(head + 1, std::memory_order_release);
}

void RealTimeLoop::event(std::int32_t code, double t, double value, std::int32_t count)
{
  LoopEvent ev{};
  ev.code = code;
  ev.t = t;
  ev.value = value;
  ev.count = count;
  push_event(ev);
}

const RowArrays * RealTimeLoop::next_rows(std::int64_t k, int & row)
{
  if (filling_ < 0 && state_[static_cast<std::size_t>(produce_)].load(std::memory_order_acquire) == BLOCK_FREE)
  {
    filling_ = produce_;
    first_k_[static_cast<std::size_t>(filling_)] = k;
    count_[static_cast<std::size_t>(filling_)] = 0;
  }
  if (filling_ < 0)  // Python has not taken that block yet: never wait, the row is lost (counted)
  {
    ++c_.overrun_rows;
    row = 0;
    return &scratch_;
  }
  row = count_[static_cast<std::size_t>(filling_)];
  return &blocks_[static_cast<std::size_t>(filling_)];
}

void RealTimeLoop::hand_block()
{
  if (filling_ < 0 || count_[static_cast<std::size_t>(filling_)] == 0)
    return;
  state_[static_cast<std::size_t>(filling_)].store(BLOCK_FULL, std::memory_order_release);
  produce_ = (filling_ + 1) % blocks();
  filling_ = -1;
}

void RealTimeLoop::record(const RowArrays & rows, int i, const double * state, const double * force,
                          const double * measured, bool fresh, std::uint32_t status)
{
  const CycleOutput & out = current_.load(std::memory_order_relaxed)->output;
  const int n = n_, na = na_;
  std::copy_n(state, 2 * n + 4, rows.plant_state + static_cast<std::ptrdiff_t>(i) * (2 * n + 4));
  record_command(rows, i, out);
  double * fr = rows.forces + static_cast<std::ptrdiff_t>(i) * 4;  // (force, force_meas)
  std::copy_n(force, 2, fr);
  std::copy_n(measured, 2, fr + 2);
  rows.fresh[i] = fresh;
  std::copy_n(port_.applied_torque(), na, rows.tau + static_cast<std::ptrdiff_t>(i) * na);
  rows.saturated[i] = port_.saturated() || (status & SATURATED) != 0;
}

void RealTimeLoop::restart_at_stop(double t)
{
  // a new controller, or a restart after a fault stop: at the reference, never in motion
  ControllerData * cd = current_.load(std::memory_order_relaxed);
  q_ref_ = cd->output.q_ref;
  ControllerData * next = pending_.exchange(nullptr, std::memory_order_acq_rel);
  if (next != nullptr)
  {
    current_.store(next, std::memory_order_release);
    s_.eps_f = pending_eps_f_.load(std::memory_order_relaxed);
    ++c_.swaps;
    event(EV_SWAP, t, 0.0, 0);
    cd = next;
  }
  else
    event(EV_RESTART, t, 0.0, 0);
  kin_.reset(q_ref_, zero_);
  cd->owner->reset(*cd, q_ref_.data(), kin_.handle_position().data());
}

void RealTimeLoop::run(std::int64_t end_k)
{
  const double dt = s_.dt;
  const int last_bin = JITTER_BINS - 1;
  std::int64_t stop_by = INT64_MAX;  // the period by which a requested stop must have ended
  bool stopping = false, fault_next = false;
  double * state = state_buf_.data();
  double measured[2];
  c_.priority_set = set_priority(s_.priority);
  port_.start();
  const double t0 = monotonic_now() + 2 * dt;  // the first deadline
  std::int64_t k = 0, skipped = 0, next_publish = 0;
  for (;;)
  {
    if (!stopping && ((end_k >= 0 && k >= end_k) || stop_.load(std::memory_order_acquire)))
    {
      stopping = true;
      stopping_.store(true, std::memory_order_release);
      stop_by = k + static_cast<std::int64_t>(std::nearbyint((s_.eps_f + s_.stop_margin) / dt));
      port_.release();
    }
    double deadline = t0 + static_cast<double>(k + skipped) * dt;
    if (deadline - monotonic_now() > s_.spin)
      sleep_until(deadline - s_.spin);
    double start = monotonic_now();
    while (start < deadline)
      start = monotonic_now();
    double late = start - deadline;
    if (late > c_.jitter_max)  // the worst lateness, stalls included
      c_.jitter_max = late;
    if (late > s_.max_catchup)  // a stall: drop the periods it took
    {
      const std::int64_t lost = static_cast<std::int64_t>(late / dt);
      skipped += lost;
      c_.skipped = skipped;
      deadline += static_cast<double>(lost) * dt;
      event(EV_SKIPPED, static_cast<double>(k) * dt, late, static_cast<std::int32_t>(lost));
      if (late > s_.watchdog)
      {
        fault_next = true;
        ++c_.watchdog_stops;
        event(EV_WATCHDOG, static_cast<double>(k) * dt, late, 0);
      }
      late -= static_cast<double>(lost) * dt;
    }
    const std::int64_t b = static_cast<std::int64_t>(late * 1e6);  // after a stall: how late it runs after the skip
    ++hist_[static_cast<std::size_t>(b < last_bin ? std::max<std::int64_t>(b, 0) : last_bin)];
    // one control period
    const double t = static_cast<double>(k) * dt;
    int i = 0;
    const RowArrays * rows = next_rows(k, i);
    bool fresh = true;
    port_.read(state, force_, fresh);
    ControllerData & cd = *current_.load(std::memory_order_relaxed);
    CycleInput & in = cd.input;
    in.t = t;
    in.fresh = fresh;
    for (int j = 0; j < n_; ++j)
    {
      in.q[j] = state[j];
      in.v[j] = state[n_ + j];
    }
    if (stopping)
      force_[0] = force_[1] = 0.0;
    if (fault_next)  // the watchdog: an invalid sample makes the generator latch a fault and stop
    {
      measured[0] = measured[1] = NAN;
      fault_next = false;
    }
    else
    {
      measured[0] = force_[0];
      measured[1] = force_[1];
    }
    in.force[0] = measured[0];
    in.force[1] = measured[1];
    const double c0 = monotonic_now();
    const std::uint32_t cstatus = cd.owner->update(cd, in, cd.output);
    const double c1 = monotonic_now();
    const TaskReference & task = cd.output.task;
    for (int e = 0; e < task.n_events; ++e)
    {
      LoopEvent ev{};
      ev.otg = task.events[e];
      ev.code = EV_OTG;
      ev.t = task.events[e].t;
      push_event(ev);
    }
    const std::uint32_t wstatus = port_.write(cd.output.tau.data(), cd.output.u_ff.data());
    if (wstatus & DIVERGED)  // the row of this period is not recorded, as in the Python loop
    {
      c_.diverged = true;
      break;
    }
    record(*rows, i, state, force_, measured, fresh, cstatus);
    // the viewer's snapshot; never a wait: while Python copies the previous one (its thread may be preempted
    // holding the lock), this one is left out and the next period publishes
    if (k >= next_publish && snap_mutex_.try_lock())
    {
      copy_row(*rows, i, snap_, 0, n_, na_);
      snap_t_ = t;
      ++snap_seq_;
      snap_mutex_.unlock();
      next_publish = k + s_.publish_every;
    }
    ++k;
    periods_.store(k, std::memory_order_release);
    if (filling_ >= 0 && ++count_[static_cast<std::size_t>(filling_)] == block_rows_)
      hand_block();
    const bool at_stop = task.phase == OTGPhase::STOP;
    if (at_stop && (pending_.load(std::memory_order_acquire) != nullptr || task.fault))
      restart_at_stop(t);
    if (stopping && (at_stop || k >= stop_by))
      break;
    const double end = monotonic_now();
    const double ctime = c1 - c0;
    c_.controller_sum += ctime;
    c_.controller_max = std::max(c_.controller_max, ctime);
    c_.work_sum += end - start;
    if (end > deadline + dt)
      ++c_.missed;
  }
  c_.wall = std::max(monotonic_now() - t0, 0.0);
  c_.periods = k;
  hand_block();
  port_.stop();
  done_.store(true, std::memory_order_release);
}

}  // namespace comanip
