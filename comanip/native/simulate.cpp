// The simulator's per-period loop (simulate.hpp): the same steps, in the same order and with the same
// arithmetic, as comanip/sim/simulate.py (PeriodLoop), comanip/sim/operators.py and comanip/sim/sensor.py.

#include "simulate.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace comanip {

namespace {

constexpr double PI = 3.141592653589793;

// deque(maxlen=cap).append(x) on a ring of records of `width` values; returns the oldest record
const double * ring_push(std::vector<double> & ring, int width, int & head, int & count, const double * x)
{
  const int cap = static_cast<int>(ring.size()) / width;
  int slot;
  if (count < cap)
    slot = (head + count++) % cap;
  else
  {
    slot = head;
    head = (head + 1) % cap;
  }
  std::copy(x, x + width, ring.begin() + slot * width);
  return ring.data() + head * width;
}

// bisect.bisect_right(ts, t) - 1
std::size_t segment(const std::vector<double> & ts, double t)
{
  return static_cast<std::size_t>(std::upper_bound(ts.begin(), ts.end(), t) - ts.begin()) - 1;
}

}  // namespace

void record_command(const RowArrays & rows, int i, const CycleOutput & out)
{
  const auto n = out.q_ref.size(), na = out.tau.size();
  double * ref = rows.reference + static_cast<std::ptrdiff_t>(i) * (2 * n);
  std::copy_n(out.q_ref.data(), n, ref);
  std::copy_n(out.v_ref.data(), n, ref + n);
  double * tq = rows.torques + static_cast<std::ptrdiff_t>(i) * (2 * na);
  std::copy_n(out.u_ff.data(), na, tq);
  std::copy_n(out.tau.data(), na, tq + na);
  const TaskReference & task = out.task;
  rows.ref_speed[i] = task.speed;
  rows.phase[i] = static_cast<std::int8_t>(task.phase);
  rows.state[i] = static_cast<std::int8_t>(task.state);
  rows.fault[i] = task.fault != 0;
}

SimLoop::SimLoop(ControllerData & controller, Rk4Plant & plant, const OperatorSettings & op,
                 const SensorSettings & sensor, double dt, int first_active, int event_capacity)
: cd_(controller), cm_(*controller.owner), plant_(plant), op_(op), sensor_(sensor), dt_(dt),
  first_active_(first_active), n_(plant.n()), na_(plant.na())
{
  if (cm_.n() != n_ || cm_.na() != na_)
    throw std::invalid_argument("SimLoop: the controller and the plant have different joints");
  if (first_active < 0 || first_active >= n_)
    throw std::invalid_argument("SimLoop: the first active joint is not a joint of the plant");
  if (event_capacity < MAX_EVENTS)
    throw std::invalid_argument("SimLoop: the event buffer must take one period's events");
  if (op_.lag < 0 || sensor_.lag < 0)
    throw std::invalid_argument("SimLoop: a delay is a whole number of periods >= 0");
  if ((op_.kind == OP_TABLE && (op_.times.empty() || op_.values.size() != op_.times.size()))
      || (op_.kind == OP_CSV && (op_.times.size() < 2 || op_.values.size() != op_.times.size()
                                 || (op_.planar && op_.second.size() != op_.times.size()))))
    throw std::invalid_argument("SimLoop: the operator's table needs one value per time");
  if (sensor_.fault_end.size() != sensor_.fault_start.size() || sensor_.fault_nan.size() != sensor_.fault_start.size())
    throw std::invalid_argument("SimLoop: each sensor fault needs a start, an end and a kind");
  events_.resize(static_cast<std::size_t>(event_capacity));
  seen_.assign(static_cast<std::size_t>(4 * (op_.lag + 1)), 0.0);
  queue_.assign(static_cast<std::size_t>(2 * (sensor_.lag + 1)), 0.0);
}

void SimLoop::bind_draws(const double * normals, const double * uniforms, int capacity)
{
  normals_ = normals;
  uniforms_ = uniforms;
  draws_ = capacity;
}

double SimLoop::magnitude(double t) const
{
  const OperatorSettings & o = op_;
  switch (o.kind)
  {
  case OP_SINE: return o.offset + o.amplitude * std::sin(2.0 * PI * t / o.period + o.phase);
  case OP_STEP: return (o.t_on <= t && t < o.t_off) ? o.level : 0.0;
  case OP_RAMP:
    if (t < o.t_start || t >= o.t_end)
      return 0.0;
    return o.level * std::min(1.0, (t - o.t_start) / o.rise);
  default:  // OP_TABLE: held at both ends
  {
    const std::vector<double> & ts = o.times;
    const std::vector<double> & vs = o.values;
    if (t <= ts.front())
      return vs.front();
    if (t >= ts.back())
      return vs.back();
    const std::size_t i = segment(ts, t);
    const double w = (t - ts[i]) / (ts[i + 1] - ts[i]);
    return vs[i] + w * (vs[i + 1] - vs[i]);
  }
  }
}

void SimLoop::operator_force(double t, double & fx, double & fy)
{
  const OperatorSettings & o = op_;
  const Eigen::MatrixXd & jac = plant_.handle_jacobian();
  const double jx = jac(0, first_active_), jy = jac(1, first_active_);
  double norm = std::hypot(jx, jy);
  if (norm == 0.0)
    norm = 1.0;
  const double tx = jx / norm, ty = jy / norm;  // the handle's tangent
  if (o.kind == OP_GOAL)
  {
    const Eigen::Vector2d & p = plant_.handle_position();
    const Eigen::Vector2d & v = plant_.handle_velocity();
    const double now[4] = {p[0], p[1], v[0], v[1]};
    const double * s = ring_push(seen_, 4, seen_head_, seen_count_, now);  // what it saw `delay` ago
    fx = fy = 0.0;
    if (t < o.t_start)
      return;
    const double ex = o.goal_x - s[0], ey = o.goal_y - s[1];
    const double dist = std::hypot(ex, ey);
    if (holding_ && dist < o.release_distance && std::hypot(s[2], s[3]) < o.release_speed)
      holding_ = false;
    else if (!holding_ && dist > o.regrab_distance)
      holding_ = true;
    if (!holding_)
      return;
    fx = o.stiffness * ex - o.damping * s[2];
    fy = o.stiffness * ey - o.damping * s[3];
    const double f = std::hypot(fx, fy);
    if (f > o.f_max)
    {
      fx = fx * o.f_max / f;
      fy = fy * o.f_max / f;
    }
    return;
  }
  double f;
  if (o.kind == OP_CSV)
  {
    const std::vector<double> & ts = o.times;
    if (t < ts.front() || t > ts.back())
    {
      fx = fy = 0.0;
      return;
    }
    const std::size_t i = std::min(segment(ts, t), ts.size() - 2);
    const double w = (t - ts[i]) / (ts[i + 1] - ts[i]);
    f = o.values[i] + w * (o.values[i + 1] - o.values[i]);
    if (o.planar)
    {
      fx = f;
      fy = o.second[i] + w * (o.second[i + 1] - o.second[i]);
      return;
    }
  }
  else
    f = magnitude(t);
  if (o.direction == DIR_TANGENT)
  {
    fx = f * tx;
    fy = f * ty;
    return;
  }
  const double a = o.angle + (o.direction == DIR_ROTATING ? o.rate * t : 0.0);
  fx = f * std::cos(a);
  fy = f * std::sin(a);
}

bool SimLoop::measure(double t, double fx, double fy, int draw, double & mx, double & my)
{
  const SensorSettings & p = sensor_;
  if (p.ideal)
  {
    mx = fx;
    my = fy;
    return true;
  }
  const double now[2] = {fx, fy};
  const double * lagged = ring_push(queue_, 2, queue_head_, queue_count_, now);
  double x = lagged[0], y = lagged[1];
  if (p.noise > 0)
  {
    x += normals_[2 * draw];
    y += normals_[2 * draw + 1];
  }
  x += p.bias_x;
  y += p.bias_y;
  if (!filtered_set_)
  {
    filtered_[0] = x;
    filtered_[1] = y;
    filtered_set_ = true;
  }
  else
  {
    filtered_[0] += p.alpha * (x - filtered_[0]);
    filtered_[1] += p.alpha * (y - filtered_[1]);
  }
  const bool lost = p.dropout > 0 && uniforms_[draw] < p.dropout;
  int fault = -1;  // -1 none, 1 nan, 0 dropout: the first fault whose window holds t
  for (std::size_t k = 0; k < p.fault_start.size(); ++k)
    if (p.fault_start[k] <= t && t < p.fault_end[k])
    {
      fault = p.fault_nan[k];
      break;
    }
  if (fault == 1)
  {
    mx = my = NAN;
    return true;
  }
  if (lost || fault == 0)
  {
    mx = last_[0];
    my = last_[1];
    return false;
  }
  last_[0] = filtered_[0];
  last_[1] = filtered_[1];
  mx = last_[0];
  my = last_[1];
  return true;
}

int SimLoop::run(std::int64_t k0, int row0, int count, int draw0)
{
  stop_ = LOOP_DONE;
  n_events_ = 0;
  if (rows_.plant_state == nullptr || row0 < 0 || count < 0 || row0 + count > rows_.rows)
    throw std::invalid_argument("SimLoop.run: bind the recording's rows, and stay within them");
  if (!sensor_.ideal && (sensor_.noise > 0 || sensor_.dropout > 0) && (draw0 < 0 || draw0 + count > draws_))
    throw std::invalid_argument("SimLoop.run: the sensor needs one draw per period of the block");
  const int n = n_, na = na_;
  CycleInput & in = cd_.input;
  CycleOutput & out = cd_.output;
  int done = 0;
  for (; done < count; ++done)
  {
    if (n_events_ + MAX_EVENTS > static_cast<int>(events_.size()))
    {
      stop_ = LOOP_EVENTS_FULL;
      break;
    }
    const std::int64_t k = k0 + done;
    const double t = static_cast<double>(k) * dt_;
    const int i = row0 + done;
    double fx, fy, mx, my;
    operator_force(t, fx, fy);
    const bool fresh = measure(t, fx, fy, draw0 + done, mx, my);
    in.t = t;
    in.fresh = fresh;
    in.q = plant_.q();
    in.v = plant_.v();
    in.force[0] = mx;
    in.force[1] = my;
    const std::uint32_t status = cm_.update(cd_, in, out);
    // record before stepping: the row is the state at t and what was applied from t on
    double * ps = rows_.plant_state + static_cast<std::ptrdiff_t>(i) * (2 * n + 4);
    for (int j = 0; j < n; ++j)
    {
      ps[j] = plant_.q()[j];
      ps[n + j] = plant_.v()[j];
    }
    ps[2 * n] = plant_.handle_position()[0];
    ps[2 * n + 1] = plant_.handle_position()[1];
    ps[2 * n + 2] = plant_.handle_velocity()[0];
    ps[2 * n + 3] = plant_.handle_velocity()[1];
    record_command(rows_, i, out);
    double * fr = rows_.forces + static_cast<std::ptrdiff_t>(i) * 4;
    fr[0] = fx;
    fr[1] = fy;
    fr[2] = mx;
    fr[3] = my;
    const TaskReference & task = out.task;
    rows_.fresh[i] = fresh;
    for (int e = 0; e < task.n_events; ++e)
      events_[static_cast<std::size_t>(n_events_++)] = task.events[e];
    const std::uint32_t r = plant_.advance(out.tau.data(), fx, fy);
    plant_time_ += dt_;
    plant_saturated_ = (r & SATURATED) != 0;
    double * ta = rows_.tau + static_cast<std::ptrdiff_t>(i) * na;
    for (int j = 0; j < na; ++j)
      ta[j] = plant_.applied_torque()[j];
    rows_.saturated[i] = plant_saturated_ || (status & SATURATED) != 0;
    if (r & DIVERGED)
    {
      stop_ = LOOP_DIVERGED;
      ++done;
      break;
    }
  }
  plant_.write_outputs();
  return done;
}

}  // namespace comanip
