// The event-controlled trajectory generator (comanip.otg's OTG1D, OTG2D and speed profile are its specification):
// one force sample per control period in, the interaction point's reference out, in 1-D (the signed arc length
// of a one-joint arm) or in 2-D (the motion plane). The arithmetic is that of the Python generators, in the
// same order, so that both give the same numbers to round-off.
//
//   OTG otg(settings, dim);              // settings: the validated comanip.otg.OTGParams, resolved
//   otg.reset(position, heading);        // back to STOP (position: dim values, nullptr: where the ref is now)
//   std::uint32_t st = otg.update(in, out);   // Status::OK or Status::FAULT (latched); OTG_INVALID_TIME
//
// `update` allocates nothing, throws nothing and does no I/O. A time that goes backwards or is not finite is
// refused with OTG_INVALID_TIME and changes nothing (the Python wrapper raises InvalidParameter then).
#pragma once

#include <cstdint>

#include "cycle.hpp"

namespace comanip {

// Every OTGParams field the generator uses, with the defaults already resolved (OTGParams.validate).
struct OTGSettings {
  double v0;              // cruise speed V_0 [m/s]
  double eps_r, eps_f;    // rise and fall times [s]
  double dt;              // control period [s]
  double on_pos, on_neg;  // on levels of the thresholds [N]
  double off_pos, off_neg;  // off levels [N]
  double filter_tau;      // first-order filter time constant [s], 0: no filter
  double stale_timeout;   // longest time without a fresh sample [s]
  double force_max;       // largest plausible |F| [N]
  double turn_rate_max;   // 2-D: Ω [rad/s]
  double turn_accel_max;  // 2-D: Ω̇ [rad/s²]
  double reverse_angle;   // 2-D: stop and restart beyond this angle [rad]
  double eps_switch;      // longest switch of the progress rate [s]
};

// The codes of comanip.otg's Phase, MotionState, EventKind and Fault (their values), as the records hold them.
struct OTGPhase {
  enum : std::int32_t { STOP = 0, RISE = 1, CRUISE = 2, FALL = 3 };
  // MotionState: MOTION (1) in RISE and CRUISE, IMMOBILITY (0) in FALL and STOP
  static std::int32_t state(std::int32_t phase) { return (phase == RISE || phase == CRUISE) ? 1 : 0; }
};
struct OTGEventKind {
  enum : std::int32_t { RISING = 0, FALLING = 1, REVERSAL = 2, PHASE = 3, FAULT = 4 };
};
struct OTGFault {
  enum : std::int32_t { NONE = 0, NONFINITE = 1, STALE = 2, OUT_OF_RANGE = 3 };
};

// Returned by OTG::update for a time that goes backwards or is not finite (not a cycle.hpp Status flag).
constexpr std::uint32_t OTG_INVALID_TIME = 1u << 31;

class OTG {
 public:
  // dim: 1 or 2 (anything else throws std::invalid_argument). Starts at STOP at the origin, heading 0.
  OTG(const OTGSettings& settings, int dim);

  // Back to STOP, faults cleared, filter and thresholds' memory cleared. `position` (dim values, finite) or
  // nullptr: where the reference is now; `heading` (2-D) [rad], a non-finite value: the current heading.
  void reset(const double* position, double heading);

  // One control period: in.t [s] non-decreasing, in.force (dim values) [N], in.fresh. Writes every field of
  // `out` (this period's events in out.events[:out.n_events]).
  std::uint32_t update(const TaskInput& in, TaskReference& out);

  // Read-only state beside the TaskReference (the Python generators' extra outputs).
  int dim() const { return dim_; }
  double time() const { return t_; }                // time of the last update (-inf before the first) [s]
  double force() const { return f_; }               // 1-D: the filtered force [N]
  int sense() const { return sg_; }                 // 1-D: +1 / -1, sense of the current or last motion
  const double* force_xy() const { return fxy_; }   // 2-D: the filtered force (2 values) [N]
  double heading() const { return heading_; }       // 2-D: ψ [rad]
  double turn_rate() const { return turn_rate_; }   // 2-D: ψ̇ [rad/s]
  double path_length() const { return s_; }         // 2-D: path length travelled [m]; 1-D: the arc length
  double speed_rate() const { return speed_rate_; } // dV_p/dt [m/s²]
  double speed() const { return speed_; }           // V_p [m/s]
  std::int32_t phase() const { return phase_; }     // the phase of the profile (comanip.otg.Phase)
  std::int32_t fault() const { return fault_; }     // the latched fault (comanip.otg.Fault), 0 if none

 private:
  enum Segment { REST = 0, LIN = 1, RAMP = 2 };
  // An event recorded during a 2-D cycle, published at its end (its position needs the cycle's final one).
  struct Raw {
    double t;
    std::int32_t kind, phase, previous, fault;
    double speed, rate, s;
  };

  // the speed profile (comanip.otg.profile)
  void core_reset(double t, double s);
  void core_eval(double t, double& z, double& w, double& speed, double& rate, double& s) const;
  bool core_step(double& te, int& old_phase, int& new_phase);
  void start_lin(double t, double z, double s);
  int core_plan(double t, bool up);

  // shared by both generators (the automaton of comanip.otg.base: ends of transients, new requests, events)
  void clear(double s);
  bool is_stale(double t);
  void latch(std::int32_t fault);
  void advance(double t, int req, int nreq);
  void apply(double t, int req, int nreq, std::int32_t nfault);
  // what each generator does there: record an event (1-D at once, 2-D pending until the cycle's end), start a
  // motion from STOP, restart it at the end of a fall, resume it during a FALL
  void record(double t, std::int32_t kind, int prev, int sense, std::int32_t fault);
  void aim(int req);
  void restart(int req);
  bool resumes(int req);
  // the scalar fields of an event record (its motion fields are per generator)
  Event& add_event(double t, std::int32_t kind, std::int32_t phase, std::int32_t prev, std::int32_t sense,
                   std::int32_t fault, double speed, double rate, double force);

  // 1-D
  void update1(double t, double f, bool fresh);
  void slow1(double t, std::int32_t nfault);
  void event1(double t, std::int32_t kind, int prev, int sense, std::int32_t fault);

  // 2-D
  void reset2(const double* position, double heading);
  void update2(double t, double fx, double fy, bool fresh);
  void slow2(double t, std::int32_t nfault);
  void raw(double t, std::int32_t kind, int prev, std::int32_t fault);
  void reverse(double t);
  void snap();
  void turn();
  void set_sign();
  void place(double s, double c, double sn);
  void publish();

  void write(TaskReference& out) const;

  OTGSettings p_;
  int dim_;
  // profile constants
  double V0_, epsr_, epsf_, wr_, wf_, tsw_, qa_, qb_, qc_, q30_;
  // profile state: segment, its start/end, progress and rate, position coefficients
  int seg_, phase_, sg_;
  bool up_, rterm_;
  double t0_, t1_, z0_, w0_, hk_, ka_, wt_, s0_, sA_, cs_, s2_, s3_;
  double sp_[11];
  // generator state
  double alpha_;
  bool filt_, live_, has_tfresh_;
  double tfresh_, fmax_, fmin_, fin_[2];
  int req_;
  std::int32_t fault_;
  // the current output (kept here: the 2-D Hermite rule needs the previous sample's)
  double t_, s_, v_, a_, speed_, speed_rate_, f_, fxy_[2], x_, y_, vx_, vy_, ax_, ay_, heading_, turn_rate_;
  // this period's events
  Event events_[MAX_EVENTS];
  int n_events_;
  bool published_;  // 2-D: the events of this period are in events_ (else the previous ones stay cleared)
  // 2-D state: direction ψ and its rate, target θ_h, anchor of the straight position, pending events
  double onp2_, offp2_, dir2_, fmax2_, omax_, r_, d_, d0_, cosrev_;
  double psi_, tgt_, om_, c_, sn_, xb_, yb_;
  bool turned_, kx_, ckp_;
  Raw pend_[MAX_EVENTS];
  int n_pend_;
  bool has_pend_;
};

}  // namespace comanip
