// The 2-D trajectory generator of otg.hpp: comanip.otg's OTG2D, formula for formula, in the same
// order of operations (compiled with -ffp-contract=off, as otg.cpp).
#include <cmath>

#include "otg.hpp"

namespace comanip {

namespace {

constexpr double PI = 3.141592653589793;
constexpr double TWO_PI = 2.0 * PI;
constexpr std::int32_t STOP = OTGPhase::STOP, FALL = OTGPhase::FALL, PHASE = OTGEventKind::PHASE,
                       NONE = OTGFault::NONE;

}  // namespace

void OTG::reset2(const double* position, double heading) {
  double x = position ? position[0] : x_;
  double y = position ? position[1] : y_;
  double psi = std::isfinite(heading) ? heading : heading_;
  psi = std::remainder(psi, TWO_PI);
  clear(0.0);
  fmax2_ = p_.force_max * p_.force_max;
  fin_[0] = fin_[1] = 0.0;
  psi_ = tgt_ = psi;
  om_ = 0.0;
  c_ = std::cos(psi);
  sn_ = std::sin(psi);
  turned_ = false;
  xb_ = x;  // position = (xb, yb) + s·(cos ψ, sin ψ) while ψ is constant
  yb_ = y;
  set_sign();
  x_ = x;
  y_ = y;
  vx_ = vy_ = ax_ = ay_ = 0.0;
  speed_ = speed_rate_ = s_ = 0.0;
  heading_ = psi;
  turn_rate_ = 0.0;
  fxy_[0] = fxy_[1] = 0.0;
  f_ = v_ = a_ = 0.0;
}

void OTG::update2(double t, double fx, double fy, bool fresh) {
  double m2 = fx * fx + fy * fy;
  if (fresh && m2 <= fmax2_) {  // false for NaN, inf, out of range, and after a fault
    tfresh_ = t;
    has_tfresh_ = true;
    if (filt_) {  // first-order filter; its state is fxy_
      fin_[0] = fx;
      fin_[1] = fy;
      double a = alpha_;
      fx = fxy_[0] + a * (fx - fxy_[0]);
      fy = fxy_[1] + a * (fy - fxy_[1]);
      m2 = fx * fx + fy * fy;
    }
    fxy_[0] = fx;
    fxy_[1] = fy;
    if (req_ ? (m2 < offp2_) : (m2 >= onp2_))
      slow2(t, NONE);
    else if (t >= t1_)
      slow2(t, NONE);
  } else {
    if (!live_) {
      slow2(t, NONE);
    } else if (fresh) {
      slow2(t, (std::isfinite(fx) && std::isfinite(fy)) ? OTGFault::OUT_OF_RANGE : OTGFault::NONFINITE);
    } else if (is_stale(t)) {
      slow2(t, OTGFault::STALE);
    } else {  // zero-order hold of the last sample
      if (filt_) {
        double a = alpha_;
        fxy_[0] += a * (fin_[0] - fxy_[0]);
        fxy_[1] += a * (fin_[1] - fxy_[1]);
      }
      slow2(t, NONE);
    }
    fx = fxy_[0];
    fy = fxy_[1];
    m2 = fx * fx + fy * fy;
  }
  double c = c_, sn = sn_;
  if (phase_ == STOP) {
    // zero speed: the direction is free; align it with the force if it is meaningful
    if (m2 >= dir2_) {
      double cr = c * fy - sn * fx;
      if (cr > 1e-12 || cr < -1e-12 || (((kx_ ? fx : fy) > 0.0) != ckp_)) {
        tgt_ = std::atan2(fy, fx);
        snap();
      }
    }
  } else {
    double om = om_;
    bool turning;
    if (m2 >= dir2_) {  // the force gives the direction
      double cr = c * fy - sn * fx;
      if (om != 0.0 || cr > 1e-12 || cr < -1e-12 || (((kx_ ? fx : fy) > 0.0) != ckp_)) {
        tgt_ = std::atan2(fy, fx);
        turning = true;
        if (phase_ != FALL && c * fx + sn * fy < cosrev_ * std::sqrt(m2)) reverse(t);
      } else {  // collinear, same sense: less than 1e-12 N across ψ
        turning = false;
        tgt_ = psi_;
      }
    } else {
      turning = om != 0.0 || psi_ != tgt_;
    }
    // the speed profile at t
    double z, w, speed, rate, s;
    core_eval(t, z, w, speed, rate, s);
    if (seg_ == REST && !turning && !turned_) {
      // straight CRUISE: only the position moves (the velocity was written at the segment's start)
      place(s, c, sn);
      s_ = s;
      t_ = t;
      if (has_pend_) publish();
      return;
    }
    if (seg_ == REST) {  // REST in CRUISE: the signed velocity
      speed = cs_;
      rate = 0.0;
    }
    double vx = speed * c, vy = speed * sn, ax, ay;
    if (om != 0.0) {
      double cross = speed * om;
      ax = rate * c - cross * sn;
      ay = rate * sn + cross * c;
    } else {
      ax = rate * c;
      ay = rate * sn;
    }
    if (turned_) {  // ψ changed since the last sample: Hermite rule, new anchor
      double h = t - t_;
      x_ = x_ + 0.5 * h * (vx_ + vx) + h * h * (ax_ - ax) / 12.0;
      y_ = y_ + 0.5 * h * (vy_ + vy) + h * h * (ay_ - ay) / 12.0;
      xb_ = x_ - s * c;
      yb_ = y_ - s * sn;
      turned_ = false;
      heading_ = psi_;
      turn_rate_ = om;
    } else {
      place(s, c, sn);
    }
    s_ = s;
    vx_ = vx;
    vy_ = vy;
    ax_ = ax;
    ay_ = ay;
    speed_ = speed;
    speed_rate_ = rate;
    if (turning) turn();
  }
  t_ = t;
  if (has_pend_) publish();
}

// At STOP (zero speed): ψ = θ_h at once, ψ̇ = 0; the position anchor moves to the stop.
void OTG::snap() {
  double tgt = tgt_;
  double s = s0_;  // at STOP, the REST segment's path length
  double x = xb_ + s * c_;
  double y = yb_ + s * sn_;
  turned_ = false;
  psi_ = tgt;
  om_ = 0.0;
  c_ = std::cos(tgt);
  sn_ = std::sin(tgt);
  xb_ = x - s * c_;
  yb_ = y - s * sn_;
  set_sign();
  heading_ = tgt;
  turn_rate_ = 0.0;
}

// ψ, ψ̇ for the next sample (published by the next update): x1 = ψ − θ_h, x2 = ψ̇, ψ̈ = fhan(x1, x2, Ω̇, dt),
// then |ψ̇| ≤ Ω.
void OTG::turn() {
  double h = p_.dt, r = r_, d = d_;
  double psi = psi_, om = om_;
  double x1 = psi - tgt_;
  if (x1 > PI)
    x1 -= TWO_PI;
  else if (x1 < -PI)
    x1 += TWO_PI;
  double y = x1 + h * om;
  double ay = y >= 0.0 ? y : -y;
  double a;
  if (ay > d0_)
    a = om + 0.5 * (std::sqrt(d * d + 8.0 * r * ay) - d) * (y > 0.0 ? 1.0 : -1.0);
  else
    a = om + y / h;
  double acc;
  if (a > d)
    acc = -r;
  else if (a < -d)
    acc = r;
  else
    acc = -r * a / d;
  psi += h * om;
  om += h * acc;
  om = om > omax_ ? omax_ : (om < -omax_ ? -omax_ : om);
  if (psi > PI)
    psi -= TWO_PI;
  else if (psi <= -PI)
    psi += TWO_PI;
  double e = tgt_ - psi;
  if (-1e-12 < e && e < 1e-12 && -1e-9 < om && om < 1e-9 && -d <= om_ && om_ <= d) {
    // landed: drop the rounding residue, unless ψ̇ → 0 would change ψ̇ by more than Ω̇·dt this cycle (then the
    // residue goes on the next one)
    psi = tgt_;
    om = 0.0;
  }
  turned_ = true;
  psi_ = psi;
  om_ = om;
  c_ = std::cos(psi);
  sn_ = std::sin(psi);
  set_sign();
  // keep position = (xb, yb) + s·(cos ψ, sin ψ) valid for the new ψ from this sample on (the next cycle uses
  // the Hermite rule; a stop within it uses this first-order anchor)
  xb_ = x_ - s_ * c_;
  yb_ = y_ - s_ * sn_;
}

// The position at path length s on the straight line of the anchor (xb, yb) along (c, sn) = (cos ψ, sin ψ).
void OTG::place(double s, double c, double sn) {
  x_ = xb_ + s * c;
  y_ = yb_ + s * sn;
}

// For the collinearity test: the larger component of (cos ψ, sin ψ) gives the sense.
void OTG::set_sign() {
  kx_ = std::fabs(c_) >= std::fabs(sn_);
  ckp_ = (kx_ ? c_ : sn_) > 0.0;
}

void OTG::slow2(double t, std::int32_t nfault) {
  double fx = fxy_[0], fy = fxy_[1];
  double m2 = fx * fx + fy * fy;
  int req = req_, nreq;
  if (nfault || !live_)
    nreq = 0;
  else if (req)
    nreq = m2 < offp2_ ? 0 : 1;
  else
    nreq = m2 >= onp2_ ? 1 : 0;
  if (t >= t1_) advance(t, req, nreq);
  if (nreq != req || nfault) apply(t, req, nreq, nfault);
  has_pend_ = true;
  if (seg_ == REST) {
    if (z0_ == 0.0) {  // STOP: the state at rest, once
      double s = s0_;
      place(s, c_, sn_);
      turned_ = false;
      om_ = 0.0;  // no turning at a standstill
      s_ = s;
      vx_ = vy_ = ax_ = ay_ = speed_ = speed_rate_ = turn_rate_ = 0.0;
    } else if (!turned_) {  // CRUISE: the velocity of a straight cycle (a turning cycle computes it in
      // update2, and its Hermite rule still needs the previous sample's)
      double v = cs_;
      double cross = v * om_;
      vx_ = v * c_;
      vy_ = v * sn_;
      ax_ = -cross * sn_;
      ay_ = cross * c_;
      speed_ = v;
      speed_rate_ = 0.0;
    }
  }
}

void OTG::raw(double t, std::int32_t kind, int prev, std::int32_t fault) {
  if (n_pend_ >= MAX_EVENTS) return;
  double z, w, speed, rate, s;
  core_eval(t, z, w, speed, rate, s);
  pend_[n_pend_++] = Raw{t, kind, phase_, prev, fault, speed, rate, s};
}

void OTG::reverse(double t) {
  int ph = phase_;
  raw(t, OTGEventKind::REVERSAL, ph, NONE);
  core_plan(t, false);
  raw(t, PHASE, ph, NONE);
  has_pend_ = true;
}

// This period's events, placed from the period's final position back along ψ (exact at te = t).
void OTG::publish() {
  double c = c_, sn = sn_, om = om_;
  double force = std::hypot(fxy_[0], fxy_[1]);
  n_events_ = 0;
  for (int i = 0; i < n_pend_; ++i) {
    const Raw& r = pend_[i];
    double back = s_ - r.s;
    double cross = r.speed * om;
    Event& e = add_event(r.t, r.kind, r.phase, r.previous, 0, r.fault, r.speed, r.rate, force);
    e.position[0] = x_ - back * c;
    e.position[1] = y_ - back * sn;
    e.velocity[0] = r.speed * c;
    e.velocity[1] = r.speed * sn;
    e.acceleration[0] = r.rate * c - cross * sn;
    e.acceleration[1] = r.rate * sn + cross * c;
  }
  n_pend_ = 0;
  has_pend_ = false;
}

}  // namespace comanip
