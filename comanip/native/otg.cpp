// The trajectory generator of otg.hpp: comanip.otg.profile's progress profile, what both generators share, and
// comanip.otg's OTG1D (OTG2D: otg2d.cpp), formula for formula (the module docstrings there hold the maths
// and the proofs). Every expression keeps the Python's order of operations, so that both give the same numbers
// to round-off (this file is compiled with -ffp-contract=off: no fused multiply-add either).
#include "otg.hpp"

#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>

namespace comanip {

namespace {

constexpr double INF = std::numeric_limits<double>::infinity();
constexpr double DBL_LARGEST = std::numeric_limits<double>::max();
// A switch shorter than this [s] is done at once (it only happens within ~1e-12 of rest; comanip.otg.profile).
constexpr double MIN_SWITCH = 1e-12;

constexpr std::int32_t STOP = OTGPhase::STOP, RISE = OTGPhase::RISE, CRUISE = OTGPhase::CRUISE,
                       FALL = OTGPhase::FALL;
constexpr std::int32_t PHASE = OTGEventKind::PHASE, NONE = OTGFault::NONE;

double clamp01(double z) { return z < 0.0 ? 0.0 : (z > 1.0 ? 1.0 : z); }

// P(x) = ∫₀ˣ Q = 5x⁴/2 − 3x⁵ + x⁶
double smoothstep_integral(double x) {
  double x2 = x * x;
  return x2 * x2 * (2.5 + x * (-3.0 + x));
}

// r = p·q (polynomial product, coefficients in increasing degree); r has np + nq − 1 entries
void pmul(const double* p, int np, const double* q, int nq, double* r) {
  for (int i = 0; i < np + nq - 1; ++i) r[i] = 0.0;
  for (int i = 0; i < np; ++i)
    for (int j = 0; j < nq; ++j) r[i + j] += p[i] * q[j];
}

// c with ∫₀ᵘ Q(z0 + w0 v + k v²/2) dv = u·(c0 + c1 u + … + c10 u¹⁰) (comanip.otg.profile)
void switch_integral(double z0, double w0, double k, double* c) {
  const double z[3] = {z0, w0, 0.5 * k};
  double z2[5], z3[7], z4[9], z5[11], q[11];
  pmul(z, 3, z, 3, z2);
  pmul(z2, 5, z, 3, z3);
  pmul(z3, 7, z, 3, z4);
  pmul(z4, 9, z, 3, z5);
  for (int i = 0; i < 11; ++i) q[i] = 0.0;
  for (int i = 0; i < 7; ++i) q[i] += 10.0 * z3[i];
  for (int i = 0; i < 9; ++i) q[i] -= 15.0 * z4[i];
  for (int i = 0; i < 11; ++i) q[i] += 6.0 * z5[i];
  for (int i = 0; i < 11; ++i) c[i] = q[i] / (i + 1);
}

}  // namespace

OTG::OTG(const OTGSettings& settings, int dim) : p_(settings), dim_(dim) {
  if (dim != 1 && dim != 2) throw std::invalid_argument("comanip OTG: dim must be 1 or 2");
  V0_ = p_.v0;
  epsr_ = p_.eps_r;
  epsf_ = p_.eps_f;
  wr_ = 1.0 / p_.eps_r;
  wf_ = 1.0 / p_.eps_f;
  tsw_ = p_.eps_switch;
  qa_ = 10.0 * p_.v0;
  qb_ = -15.0 * p_.v0;
  qc_ = 6.0 * p_.v0;
  q30_ = 30.0 * p_.v0;
  filt_ = p_.filter_tau > 0.0;
  alpha_ = filt_ ? -std::expm1(-p_.dt / p_.filter_tau) : 1.0;
  onp2_ = p_.on_pos * p_.on_pos;
  offp2_ = p_.off_pos * p_.off_pos;
  // |F|² from which the force's direction is used: off_pos², and never a zero force
  dir2_ = offp2_ > 0.0 ? offp2_ : 5e-324;
  omax_ = p_.turn_rate_max;
  r_ = p_.turn_accel_max;
  d_ = r_ * p_.dt;
  d0_ = d_ * p_.dt;
  cosrev_ = std::cos(p_.reverse_angle);
  s_ = x_ = y_ = heading_ = 0.0;
  psi_ = tgt_ = om_ = sn_ = xb_ = yb_ = 0.0;
  c_ = 1.0;
  fmax2_ = p_.force_max * p_.force_max;
  const double origin[2] = {0.0, 0.0};
  reset(origin, 0.0);
}

// ------------------------------------------------------------------------------------------ profile
void OTG::core_reset(double t, double s) {
  seg_ = REST;
  t0_ = t;
  t1_ = INF;
  z0_ = w0_ = hk_ = 0.0;
  rterm_ = false;
  ka_ = wt_ = 0.0;
  s0_ = sA_ = s;
  cs_ = s2_ = s3_ = 0.0;
  for (double& c : sp_) c = 0.0;
  sg_ = 1;
  up_ = false;
  phase_ = STOP;
}

void OTG::core_eval(double t, double& z, double& w, double& speed, double& rate, double& s) const {
  double u = t - t0_;
  if (seg_ == REST) {
    z = z0_;
    w = 0.0;
    speed = V0_ * z;
    rate = 0.0;
    s = s0_ + cs_ * u;
    return;
  }
  if (seg_ == LIN) {
    w = w0_;
    z = clamp01(z0_ + w * u);
    double zz = z * z, zy = z - zz;
    speed = zz * z * (qa_ + z * (qb_ + qc_ * z));
    s = sA_ + zz * zz * (s2_ + z * (s3_ + cs_ * z));
    rate = ka_ * zy * zy;
    return;
  }
  w = w0_ + 2.0 * hk_ * u;
  z = clamp01(z0_ + u * (w0_ + hk_ * u));
  double zz = z * z, zy = z - zz;
  double acc = 0.0;
  for (int i = 10; i >= 0; --i) acc = acc * u + sp_[i];
  speed = zz * z * (qa_ + z * (qb_ + qc_ * z));
  rate = q30_ * w * zy * zy;
  s = s0_ + u * acc;
}

// End the current segment at its end time t1_; true (with the time and the phases) if the phase changed.
bool OTG::core_step(double& te, int& old_phase, int& new_phase) {
  double t1 = t1_, z, w, speed, rate, s;
  core_eval(t1, z, w, speed, rate, s);
  if (seg_ == RAMP && !rterm_) {
    start_lin(t1, clamp01(z0_ + (t1 - t0_) * (w0_ + hk_ * (t1 - t0_))), s);
    return false;
  }
  // LIN (or a switch that reached its boundary) → REST at the boundary
  double zb = up_ ? 1.0 : 0.0;
  seg_ = REST;
  t0_ = t1;
  t1_ = INF;
  z0_ = zb;
  w0_ = 0.0;
  s0_ = s;
  cs_ = sg_ * V0_ * zb;  // REST: the (signed) velocity
  old_phase = phase_;
  phase_ = up_ ? CRUISE : STOP;
  new_phase = phase_;
  te = t1;
  return true;
}

void OTG::start_lin(double t, double z, double s) {
  double w, dur;
  if (up_) {
    w = wr_;
    dur = (1.0 - z) * epsr_;
  } else {
    w = -wf_;
    dur = z * epsf_;
  }
  seg_ = LIN;
  t0_ = t;
  t1_ = t + (dur > 0.0 ? dur : 0.0);
  z0_ = z;
  w0_ = w;
  s0_ = s;
  ka_ = q30_ * w;
  double c = sg_ * V0_ / w;
  cs_ = c;
  s2_ = 2.5 * c;
  s3_ = -3.0 * c;
  sA_ = s - c * smoothstep_integral(z);
}

// Start a RISE (up) or a FALL at t from the current state; return the previous phase.
int OTG::core_plan(double t, bool up) {
  double z, w, speed, rate, s;
  core_eval(t, z, w, speed, rate, s);
  int old = phase_;
  up_ = up;
  phase_ = up ? RISE : FALL;
  double wt, dw, lim;
  if (up) {
    wt = wr_;
    dw = wt - w;
    lim = dw > 0.0 ? 2.0 * z / dw : 0.0;
  } else {
    wt = -wf_;
    dw = w - wt;
    lim = dw > 0.0 ? 2.0 * (1.0 - z) / dw : 0.0;
  }
  wt_ = wt;
  double tau = tsw_ < lim ? tsw_ : lim;
  if (tau > MIN_SWITCH) {
    double k = (wt - w) / tau;
    double hk = 0.5 * k;
    // does the switch reach its own boundary (z = 1 rising, z = 0 falling) before it ends?
    // distance to it: c0 + c1 u − |hk| u² (c0 ≥ 0); its positive root, in a stable form
    double c0 = up ? 1.0 - z : z, c1 = up ? -w : w;
    double ahk = std::fabs(hk);
    double sq = std::sqrt(c1 * c1 + 4.0 * ahk * c0);
    double root = c1 > 0.0 ? (c1 + sq) / (2.0 * ahk) : (sq > c1 ? 2.0 * c0 / (sq - c1) : 0.0);
    rterm_ = root < tau;
    seg_ = RAMP;
    t0_ = t;
    t1_ = t + (rterm_ ? root : tau);
    z0_ = z;
    w0_ = w;
    hk_ = hk;
    s0_ = s;
    double sv = sg_ * V0_;
    double c[11];
    switch_integral(z, w, k, c);
    for (int i = 0; i < 11; ++i) sp_[i] = sv * c[i];
  } else {
    start_lin(t, z, s);
  }
  return old;
}

// ------------------------------------------------------------------------------------------ shared
void OTG::clear(double s) {
  core_reset(0.0, s);
  req_ = 0;
  fault_ = NONE;
  live_ = true;
  has_tfresh_ = false;
  tfresh_ = 0.0;
  t_ = -INF;  // the time of the last update: none yet
  n_events_ = 0;
  n_pend_ = 0;
  has_pend_ = false;
}

void OTG::reset(const double* position, double heading) {
  if (dim_ == 1) {
    double s = position ? position[0] : s_;
    clear(s);
    fin_[0] = fin_[1] = 0.0;
    fmax_ = p_.force_max;
    fmin_ = -p_.force_max;
    s_ = s;
    v_ = a_ = speed_ = speed_rate_ = f_ = 0.0;
    fxy_[0] = fxy_[1] = 0.0;
    x_ = y_ = vx_ = vy_ = ax_ = ay_ = heading_ = turn_rate_ = 0.0;
    return;
  }
  reset2(position, heading);
}

bool OTG::is_stale(double t) {
  if (!has_tfresh_) {  // no sample yet: the timeout runs from the first cycle
    has_tfresh_ = true;
    tfresh_ = t;
  }
  return t - tfresh_ > p_.stale_timeout;
}

void OTG::latch(std::int32_t fault) {
  fault_ = fault;
  live_ = false;
  // after a fault no sample passes the per-cycle range test (reset() reopens it)
  fmax_ = -1.0;
  fmin_ = 1.0;
  fmax2_ = -1.0;
}

// Ends of transients up to t and their events; a reversal through STOP restarts at the instant of standstill.
// (2-D requests are 0 or 1 and its sense stays +1, so the 1-D tests below are the 2-D ones too.)
void OTG::advance(double t, int req, int nreq) {
  double te;
  int old, now;
  while (t >= t1_) {
    if (!core_step(te, old, now)) continue;
    record(te, PHASE, old, 0, NONE);
    if (now == STOP && req && nreq == req) {
      restart(req);
      core_plan(te, true);
      record(te, PHASE, STOP, 0, NONE);
    }
  }
}

// A new request (or a fault) at t: its events, then the transient it starts (paper Figure 3).
void OTG::apply(double t, int req, int nreq, std::int32_t nfault) {
  int ph = phase_;
  if (nfault) {
    latch(nfault);
    record(t, OTGEventKind::FAULT, ph, 0, nfault);
  } else if (req && nreq != req) {
    record(t, OTGEventKind::FALLING, ph, req, NONE);
  }
  if (nreq && nreq != req) record(t, OTGEventKind::RISING, ph, nreq, NONE);
  req_ = nreq;
  if (ph == RISE || ph == CRUISE) {
    if (nreq != sg_) {
      core_plan(t, false);
      record(t, PHASE, ph, 0, NONE);
    }
  } else if (ph == FALL) {
    if (nreq && resumes(nreq)) {  // FALL → RISE shortcut
      core_plan(t, true);
      record(t, PHASE, ph, 0, NONE);
    }
  } else if (nreq) {  // STOP → RISE
    aim(nreq);
    core_plan(t, true);
    record(t, PHASE, ph, 0, NONE);
  }
}

void OTG::record(double t, std::int32_t kind, int prev, int sense, std::int32_t fault) {
  if (dim_ == 1)
    event1(t, kind, prev, sense, fault);
  else
    raw(t, kind, prev, fault);
}

void OTG::aim(int req) {
  if (dim_ == 1) {
    sg_ = req;
  } else {  // along the force
    tgt_ = std::atan2(fxy_[1], fxy_[0]);
    snap();
  }
}

void OTG::restart(int req) {
  if (dim_ == 1)
    sg_ = req;  // the sense of the request
  else
    snap();  // along the force
}

bool OTG::resumes(int req) {
  if (dim_ == 1) return req == sg_;  // same sense only; a reversal goes through STOP
  tgt_ = std::atan2(fxy_[1], fxy_[0]);
  return std::cos(tgt_ - psi_) >= cosrev_;  // within reverse_angle
}

Event& OTG::add_event(double t, std::int32_t kind, std::int32_t phase, std::int32_t prev, std::int32_t sense,
                      std::int32_t fault, double speed, double rate, double force) {
  Event& e = events_[n_events_++];
  e.t = t;
  e.kind = kind;
  e.phase = phase;
  e.previous = prev;
  e.state = OTGPhase::state(phase);
  e.sense = sense;
  e.fault = fault;
  e.speed = speed;
  e.speed_rate = rate;
  e.force = force;
  return e;
}

std::uint32_t OTG::update(const TaskInput& in, TaskReference& out) {
  double t = in.t;
  if (!(t_ <= t && t <= DBL_LARGEST)) return OTG_INVALID_TIME;  // time goes forward; refuses inf and NaN
  n_events_ = 0;
  if (dim_ == 1)
    update1(t, in.force[0], in.fresh);
  else
    update2(t, in.force[0], in.force[1], in.fresh);
  write(out);
  return fault_ ? Status::FAULT : Status::OK;
}

void OTG::write(TaskReference& out) const {
  if (dim_ == 1) {
    out.position[0] = s_;
    out.velocity[0] = v_;
    out.acceleration[0] = a_;
    out.position[1] = out.velocity[1] = out.acceleration[1] = 0.0;
  } else {
    out.position[0] = x_;
    out.position[1] = y_;
    out.velocity[0] = vx_;
    out.velocity[1] = vy_;
    out.acceleration[0] = ax_;
    out.acceleration[1] = ay_;
  }
  out.speed = speed_;
  out.phase = phase_;
  out.state = OTGPhase::state(phase_);
  out.fault = fault_;
  out.n_events = n_events_;
  std::memcpy(out.events, events_, sizeof(Event) * static_cast<std::size_t>(n_events_));
}

// ------------------------------------------------------------------------------------------ 1-D
void OTG::update1(double t, double f, bool fresh) {
  if (fresh && fmin_ <= f && f <= fmax_) {  // false for NaN, ±inf, out of range, and after a fault
    tfresh_ = t;
    has_tfresh_ = true;
    if (filt_) {  // first-order filter; its state is f_
      fin_[0] = f;
      f = f_ + alpha_ * (f - f_);
    }
    f_ = f;
    bool chg;
    if (req_ == 1)  // hysteresis
      chg = f < p_.off_pos;
    else if (req_)
      chg = f > p_.off_neg;
    else
      chg = f >= p_.on_pos || f <= p_.on_neg;
    if (chg || t >= t1_) slow1(t, NONE);
  } else if (!live_) {  // cycles without a valid fresh sample, and every cycle after a fault
    slow1(t, NONE);
  } else if (fresh) {
    slow1(t, std::isfinite(f) ? OTGFault::OUT_OF_RANGE : OTGFault::NONFINITE);
  } else if (is_stale(t)) {
    slow1(t, OTGFault::STALE);
  } else {  // zero-order hold of the last sample
    if (filt_) f_ += alpha_ * (fin_[0] - f_);
    slow1(t, NONE);
  }
  // evaluate the current segment at t
  double z, w, speed, rate, s;
  if (seg_ == REST) {  // nothing changes at STOP; s advances at V_0 in CRUISE
    if (z0_ != 0.0) s_ = s0_ + cs_ * (t - t0_);
    t_ = t;
    return;
  }
  core_eval(t, z, w, speed, rate, s);
  s_ = s;
  speed_ = speed;
  speed_rate_ = rate;
  if (sg_ > 0) {
    v_ = speed;
    a_ = rate;
  } else {
    v_ = -speed;
    a_ = -rate;
  }
  t_ = t;
}

// Thresholds, ends of transients, new requests, events: everything but the evaluation.
void OTG::slow1(double t, std::int32_t nfault) {
  double y = f_;
  int req = req_, nreq = req;
  if (nfault || !live_) {
    nreq = 0;
  } else if (req == 1) {
    if (y < p_.off_pos) nreq = y <= p_.on_neg ? -1 : 0;
  } else if (req == -1) {
    if (y > p_.off_neg) nreq = y >= p_.on_pos ? 1 : 0;
  } else if (y >= p_.on_pos) {
    nreq = 1;
  } else if (y <= p_.on_neg) {
    nreq = -1;
  }
  if (t >= t1_) advance(t, req, nreq);
  if (nreq != req || nfault) apply(t, req, nreq, nfault);
  if (seg_ == REST) {
    s_ = s0_ + cs_ * (t - t0_);
    v_ = cs_;
    a_ = 0.0;
    speed_ = V0_ * z0_;
    speed_rate_ = 0.0;
  }
}

void OTG::event1(double t, std::int32_t kind, int prev, int sense, std::int32_t fault) {
  if (n_events_ >= MAX_EVENTS) return;
  double z, w, speed, rate, s;
  core_eval(t, z, w, speed, rate, s);
  Event& e = add_event(t, kind, phase_, prev, sense ? sense : sg_, fault, speed, rate, f_);
  e.position[0] = s;
  e.velocity[0] = sg_ * speed;
  e.acceleration[0] = sg_ * rate;
  e.position[1] = e.velocity[1] = e.acceleration[1] = 0.0;
}

}  // namespace comanip
