// The live real-time loop compiled (the "native" backend of comanip.live): the period of
// comanip/live/loop.py (RealTimeLoop.run, the specification) on a std::thread of its own that never takes the
// GIL. Python only drains what the thread hands over (comanip/live/native.py): blocks of rows, events and the
// viewer's snapshot.
//
// Pacing: period k has the deadline t0 + (k + skipped) dt on CLOCK_MONOTONIC; the thread sleeps
// (clock_nanosleep, absolute) until `spin` before it and busy-waits the rest, at the scheduling priority of
// LoopSettings (SCHED_FIFO, a nice value, or unchanged). A late loop runs periods back to
// back while it is at most max_catchup behind, beyond that it skips the periods it lost (counted, an event);
// a stall of more than `watchdog` makes the next force sample NaN (the generator's fault stop), and the
// controller restarts at its reference once stopped. A controller handed over (replace_controller, an atomic
// pointer; Python keeps it alive) is taken at the next STOP. A stop request (or the duration) zeroes the
// operator's force and the loop runs until STOP, or eps_f + 0.5 s.
//
// Hand-over: rows go into a ring of preallocated blocks (Python's Recording arrays, RowArrays); a full block is
// marked FULL for Python, which writes it to the log and marks it FREE. A block still FULL when the loop needs
// it again is never waited for: the rows go to a scratch row and are counted (log overrun). Events go into a
// bounded single-producer ring (lost ones counted); the snapshot row under a mutex held for its copy only,
// which the loop only tries to take (busy: a later period publishes).
// Per period nothing is allocated and nothing is written to a file or a socket.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "controller.hpp"
#include "cycle.hpp"
#include "plant.hpp"
#include "robot_port.hpp"
#include "simulate.hpp"

namespace comanip {

double monotonic_now();  // CLOCK_MONOTONIC [s]

// The operator's newest force sample (set from Python, stamped with monotonic_now); zero once older than
// `timeout` or after clear(); close() refuses every later sample. One writer at a time (Python, under the GIL),
// read by the loop's thread without a lock (a sequence counter: a read overlapping a write is retried, and
// after a few retries the last sample read stays).
class ForceMailbox
{
public:
  explicit ForceMailbox(double timeout);
  void set(double fx, double fy);
  void clear();
  void close();
  // The current force into f (2); true while a sample is current.
  bool read(double now, double * f);
  double timeout() const { return timeout_; }

private:
  void store(double fx, double fy, double when);
  std::atomic<std::uint32_t> seq_{0};
  std::atomic<double> fx_{0.0}, fy_{0.0}, when_;
  std::atomic<bool> closed_{false};
  double timeout_;
  double last_[3] = {0.0, 0.0, 0.0};
};

// The simulated robot: the RK4 plant, pushed by the mailbox's force (the sensor reports it every period).
class SimulatedPort : public RobotPort
{
public:
  SimulatedPort(Rk4Plant & plant, ForceMailbox & mailbox);
  int n() const override { return plant_.n(); }
  int na() const override { return plant_.na(); }
  void stop() override { plant_.write_outputs(); }
  void read(double * state, double * force, bool & fresh) override;
  std::uint32_t write(const double * tau, const double * u_ff) override;
  void release() override { mailbox_.close(); }
  const double * applied_torque() const override { return plant_.applied_torque().data(); }
  bool saturated() const override { return saturated_; }

private:
  Rk4Plant & plant_;
  ForceMailbox & mailbox_;
  double f_[2] = {0.0, 0.0};
  bool saturated_ = false;
};

// Another port whose read blocks once, for `seconds`, at its `at`-th call: the watchdog's test.
class StallingPort : public RobotPort
{
public:
  StallingPort(RobotPort & inner, std::int64_t at, double seconds) : inner_(inner), at_(at), seconds_(seconds) {}
  int n() const override { return inner_.n(); }
  int na() const override { return inner_.na(); }
  void start() override { inner_.start(); }
  void stop() override { inner_.stop(); }
  void read(double * state, double * force, bool & fresh) override;
  std::uint32_t write(const double * tau, const double * u_ff) override { return inner_.write(tau, u_ff); }
  void release() override { inner_.release(); }
  const double * applied_torque() const override { return inner_.applied_torque(); }
  bool saturated() const override { return inner_.saturated(); }

private:
  RobotPort & inner_;
  std::int64_t at_, calls_ = 0;
  double seconds_;
};

struct LoopSettings {
  double dt = 1e-3, spin = 6e-4, watchdog = 0.1, max_catchup = 0.02, eps_f = 0.3, stop_margin = 0.5;
  int publish_every = 20;
  // the loop thread's scheduling: 0 unchanged; -20..-1 a nice value (a larger share of the CPU, woken first);
  // 1..99 SCHED_FIFO at that priority. Refused by the system (no privilege): unchanged, see priority_set.
  int priority = 0;
};

// Codes of LoopEvent (comanip/live/native.py names them).
enum LoopEventCode : std::int32_t { EV_OTG = 0, EV_SKIPPED = 1, EV_WATCHDOG = 2, EV_SWAP = 3, EV_RESTART = 4 };

// One event for Python: a generator's event (EV_OTG), or the loop's own at time t with its figures.
struct LoopEvent {
  Event otg;
  std::int32_t code, count;  // count: periods skipped
  double t, value;           // value: how late the period was [s]
};

// The run's counters (read by Python once the thread ended; `periods` also while it runs).
struct LoopCounters {
  std::int64_t periods = 0, missed = 0, skipped = 0, watchdog_stops = 0, swaps = 0;
  std::int64_t overrun_rows = 0, events_lost = 0;
  double jitter_max = 0.0, controller_sum = 0.0, controller_max = 0.0, work_sum = 0.0, wall = 0.0;
  bool diverged = false;
  bool priority_set = false;  // the thread runs at LoopSettings::priority
};

constexpr int JITTER_BINS = 50000;  // 1 us bins up to 50 ms, the last one for anything later
enum BlockState : int { BLOCK_FREE = 0, BLOCK_FULL = 1 };

class RealTimeLoop
{
public:
  // `kinematics`: a plant of the controller's arm, used only for the handle's position at a restart's
  // configuration (ControllerModel::reset takes it).
  RealTimeLoop(ControllerData & controller, RobotPort & port, Rk4Plant & kinematics, const LoopSettings & s,
               int blocks, int block_rows, int event_capacity);
  ~RealTimeLoop();

  int n() const { return n_; }
  int na() const { return na_; }
  int blocks() const { return static_cast<int>(blocks_.size()); }
  int block_rows() const { return block_rows_; }
  // Before start: block b's rows (block_rows rows) and the viewer's row (1 row).
  void bind_block(int b, const RowArrays & rows);
  void bind_display(const RowArrays & row);

  // Run periods on the loop's thread until `end_k` periods (< 0: until request_stop), then stop.
  void start(std::int64_t end_k);
  void join();
  bool done() const { return done_.load(std::memory_order_acquire); }
  bool stopping() const { return stopping_.load(std::memory_order_acquire); }
  void request_stop() { stop_.store(true, std::memory_order_release); }
  // From the next STOP on, run `data`'s controller (its model's eps_f), reset at the old reference. Returns
  // true when it replaces one handed over before and not taken yet (that one will never run).
  bool replace_controller(ControllerData * data, double eps_f);
  bool pending() const { return pending_.load(std::memory_order_acquire) != nullptr; }
  ControllerData * controller() const { return current_.load(std::memory_order_acquire); }

  // The oldest full block (-1: none yet), its first period and row count; release it once used.
  int full_block(std::int64_t & first_k, int & count) const;
  void release_block(int b);
  // Up to `capacity` events, oldest first; returns how many.
  int drain_events(LoopEvent * out, int capacity);
  // The newest snapshot into the bound display row (its time into t); its number (0: none yet).
  std::uint64_t copy_display(double & t);

  std::int64_t periods() const { return periods_.load(std::memory_order_acquire); }
  const LoopCounters & counters() const { return c_; }
  const std::vector<std::int64_t> & histogram() const { return hist_; }

private:
  void run(std::int64_t end_k);
  void record(const RowArrays & rows, int i, const double * state, const double * force,
              const double * measured, bool fresh, std::uint32_t status);
  void push_event(const LoopEvent & ev);
  void event(std::int32_t code, double t, double value, std::int32_t count);
  const RowArrays * next_rows(std::int64_t k, int & row);  // where period k's row goes
  void hand_block();
  void restart_at_stop(double t);

  std::atomic<ControllerData *> current_, pending_{nullptr};
  std::atomic<double> pending_eps_f_{0.0};
  RobotPort & port_;
  Rk4Plant & kin_;
  LoopSettings s_;
  int n_, na_, block_rows_;
  // the blocks, each FREE or FULL, their first period and rows; the block being filled (-1: none free)
  std::vector<RowArrays> blocks_;
  std::vector<std::atomic<int>> state_;
  std::vector<std::int64_t> first_k_;
  std::vector<int> count_;
  int filling_ = -1, produce_ = 0;  // the loop's
  int next_ = 0;                    // Python's: the next block it takes
  // a scratch row (log overrun) and the snapshot row, in storage of their own
  std::vector<double> scratch_d_, snap_d_;
  std::vector<std::int8_t> scratch_i_, snap_i_;
  std::unique_ptr<bool[]> scratch_b_, snap_b_;
  RowArrays scratch_, snap_, display_;
  double snap_t_ = 0.0;
  std::uint64_t snap_seq_ = 0;
  std::mutex snap_mutex_;
  // the events' ring (one producer: the loop; one consumer: Python)
  std::vector<LoopEvent> events_;
  std::atomic<std::int64_t> ev_head_{0}, ev_tail_{0};
  // per-period buffers
  std::vector<double> state_buf_;
  double force_[2] = {0.0, 0.0};
  Eigen::VectorXd q_ref_, zero_;
  std::vector<std::int64_t> hist_;
  LoopCounters c_;
  std::atomic<std::int64_t> periods_{0};
  std::atomic<bool> stop_{false}, stopping_{false}, done_{false};
  std::thread thread_;
};

}  // namespace comanip
