// The seam between the compiled real-time loop (realtime.hpp) and a robot, simulated or real (udp.hpp): the
// C++ statement of comanip.live.robot.RobotIO. Every call is made from the loop's thread; none may allocate,
// take the GIL or block beyond the robot's own I/O.
#pragma once

#include <cstdint>

namespace comanip {

class RobotPort
{
public:
  virtual ~RobotPort() = default;

  virtual int n() const = 0;   // joints (model order, passive included)
  virtual int na() const = 0;  // active joints

  // Before the first period and after the last one (the loop's thread).
  virtual void start() {}
  virtual void stop() {}

  // Measure: `state` (2n + 4) gets q, v, the handle's in-plane position and velocity (the layout of a
  // Recording's plant_state row), `force` (2) the force sensor's reading [N] in the plane's basis; `fresh`:
  // the force is a new sample. A NaN force is an invalid sample (the generator's fault stop).
  virtual void read(double * state, double * force, bool & fresh) = 0;

  // Apply the active torques tau (na) [N m] for the coming period; u_ff (na): the controller's feedforward
  // alone, what a robot link sends instead while it has lost the robot's measurements. Returns Status flags
  // (cycle.hpp): SATURATED (the robot clipped them), DIVERGED (a simulated plant left its limits: the run ends).
  virtual std::uint32_t write(const double * tau, const double * u_ff) = 0;

  // The operator lets go (the loop is stopping): the force is zero from now on.
  virtual void release() {}

  // The torques the last write applied (na), after the robot's limits; whether it clipped them.
  virtual const double * applied_torque() const = 0;
  virtual bool saturated() const = 0;
};

}  // namespace comanip
