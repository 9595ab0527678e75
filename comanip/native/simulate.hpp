// The simulator's per-period loop in C++ (the "native" loop of comanip.sim): operator -> sensor -> controller
// update -> record the row -> plant step, the order and arithmetic of comanip/sim/simulate.py (PeriodLoop), which is the
// specification this code is tested against (tests/test_sim_loop.py).
//
// SimLoop::run runs up to `count` periods without returning to Python, writing the Recording's preallocated
// rows, and stops early at a divergence of the plant or when this block's event buffer cannot take another
// period's events. The operator's profiles and the virtual operator, and the force sensor, are compiled here;
// the sensor's random draws come from Python (random.Random(seed), in the order the Python sensor draws them),
// so that seeded runs are the same on both loops.
#pragma once

#include <cstdint>
#include <vector>

#include "controller.hpp"
#include "cycle.hpp"
#include "plant.hpp"

namespace comanip {

enum OperatorKind : int { OP_SINE = 0, OP_STEP = 1, OP_RAMP = 2, OP_TABLE = 3, OP_CSV = 4, OP_GOAL = 5 };
enum DirectionKind : int { DIR_TANGENT = 0, DIR_FIXED = 1, DIR_ROTATING = 2 };

// The operator (comanip.sim.operators): an open-loop profile along a direction, or the virtual operator.
struct OperatorSettings {
  int kind = OP_SINE;
  int direction = DIR_TANGENT;
  double angle = 0.0, rate = 0.0;                                   // [rad], [rad/s]
  double amplitude = 0.0, period = 1.0, phase = 0.0, offset = 0.0;  // sine
  double level = 0.0, t_on = 0.0, t_off = 0.0;                      // step (level also: ramp)
  double t_start = 0.0, rise = 1.0, t_end = 0.0;                    // ramp (t_start also: goal)
  std::vector<double> times, values, second;                        // table; csv (second: fy when planar)
  bool planar = false;                                              // csv: (fx, fy) columns
  // the virtual operator
  double goal_x = 0.0, goal_y = 0.0, stiffness = 0.0, damping = 0.0, f_max = 0.0;
  double release_distance = 0.0, release_speed = 0.0, regrab_distance = 0.0;
  int lag = 0;                                                      // reaction delay [periods]
};

// The force sensor (comanip.sim.sensor.ForceSensor).
struct SensorSettings {
  bool ideal = true;                   // passes the force through
  double noise = 0.0, bias_x = 0.0, bias_y = 0.0, alpha = 1.0, dropout = 0.0;
  int lag = 0;                         // latency [periods]
  std::vector<double> fault_start, fault_end;
  std::vector<int> fault_nan;          // 1: "nan", 0: "dropout"
};

// The Recording's arrays (row-major, `rows` rows each).
struct RowArrays {
  double * plant_state = nullptr;      // (q, v, handle position, handle velocity): 2n + 4
  double * reference = nullptr;        // (q_ref, v_ref): 2n
  double * torques = nullptr;          // (u_ff, tau_cmd): 2 na
  double * tau = nullptr;              // applied: na
  double * forces = nullptr;           // (force, force_meas): 4
  double * ref_speed = nullptr;
  std::int8_t * phase = nullptr;
  std::int8_t * state = nullptr;
  bool * saturated = nullptr;
  bool * fault = nullptr;
  bool * fresh = nullptr;
  int rows = 0;
};

// The controller's part of row i (Recording.record_command): the reference (q_ref, v_ref), the torques (u_ff,
// tau_cmd) and the generator's scalars (speed, phase, state, fault). Both compiled loops record through it.
void record_command(const RowArrays & rows, int i, const CycleOutput & out);

// Why SimLoop::run returned.
enum LoopStop : int { LOOP_DONE = 0, LOOP_DIVERGED = 1, LOOP_EVENTS_FULL = 2 };

class SimLoop {
public:
  SimLoop(ControllerData & controller, Rk4Plant & plant, const OperatorSettings & op, const SensorSettings & sensor,
          double dt, int first_active, int event_capacity);

  int n() const { return n_; }
  int na() const { return na_; }
  void bind_rows(const RowArrays & rows) { rows_ = rows; }
  // This block's sensor draws: 2 normals (noise) and 1 uniform (dropout) per period, from index 0.
  void bind_draws(const double * normals, const double * uniforms, int capacity);

  // Periods k0 .. k0 + count - 1 into rows row0 ..., the sensor's draws from index draw0. Returns the periods
  // run (the one that diverged included); `stop()` says why it returned, `events()` holds their events.
  int run(std::int64_t k0, int row0, int count, int draw0);

  int stop() const { return stop_; }
  int n_events() const { return n_events_; }
  Event * events() { return events_.data(); }
  int event_capacity() const { return static_cast<int>(events_.size()); }
  double plant_time() const { return plant_time_; }
  bool plant_saturated() const { return plant_saturated_; }

private:
  void operator_force(double t, double & fx, double & fy);
  double magnitude(double t) const;
  // the sensor's measurement of (fx, fy) at t; returns fresh
  bool measure(double t, double fx, double fy, int draw, double & mx, double & my);

  ControllerData & cd_;
  const ControllerModel & cm_;
  Rk4Plant & plant_;
  OperatorSettings op_;
  SensorSettings sensor_;
  double dt_;
  int first_active_, n_, na_;
  RowArrays rows_;
  const double * normals_ = nullptr;
  const double * uniforms_ = nullptr;
  int draws_ = 0;
  std::vector<Event> events_;
  int n_events_ = 0;
  int stop_ = LOOP_DONE;
  double plant_time_ = 0.0;
  bool plant_saturated_ = false;
  // the virtual operator: what it saw (x, y, vx, vy) over its delay (a ring of lag + 1), its grip
  std::vector<double> seen_;
  int seen_count_ = 0, seen_head_ = 0;
  bool holding_ = true;
  // the sensor: its latency queue (fx, fy; a ring of lag + 1), the filter's state, the last sample
  std::vector<double> queue_;
  int queue_count_ = 0, queue_head_ = 0;
  bool filtered_set_ = false;
  double filtered_[2] = {0.0, 0.0}, last_[2] = {0.0, 0.0};
};

}  // namespace comanip
