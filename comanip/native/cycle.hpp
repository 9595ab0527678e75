// The per-cycle contract in C++ (comanip/cycle.py is its Python statement): a model built once, its data
// holding every buffer, and `status = model.update(data, input, output)` once per control period, with no
// allocation, no exception and no I/O inside `update`. The records below have the layout of the Python ones
// (EVENT_DTYPE in particular), so that the bindings copy nothing but the arrays' pointers.
#pragma once

#include <cstdint>

namespace comanip {

// Status flags of one period (comanip.cycle.Status).
enum Status : std::uint32_t {
  OK = 0,
  FAULT = 1,
  MEASUREMENT_INVALID = 2,
  SATURATED = 4,
  IK_SINGULAR = 8,
  SCHEDULE_CLAMPED = 16,
  WORKSPACE_LIMITED = 32,
  DIVERGED = 64,
};

// The plant (plant.hpp) takes the torque and force of comanip.cycle.PlantInput and writes the arrays of
// comanip.cycle.PlantOutput, which the bindings bind once (Rk4Plant::bind): its records are those arrays.

constexpr int MAX_EVENTS = 8;

// One event of the trajectory generator: the layout of comanip.cycle.EVENT_DTYPE (104 bytes, no padding).
struct Event {
  double t;
  std::int32_t kind, phase, previous, state, sense, fault;
  double speed, speed_rate, force;
  double position[2], velocity[2], acceleration[2];
};

// Input of a trajectory generator (dim 1: the signed tangential force; dim 2: the in-plane force).
struct TaskInput {
  double t;
  double force[2];
  bool fresh;
};

// Output of a trajectory generator, input of an IK: the interaction point's reference.
struct TaskReference {
  double position[2], velocity[2], acceleration[2];
  double speed;
  std::int32_t phase, state, fault;
  std::int32_t n_events;
  Event events[MAX_EVENTS];
};

}  // namespace comanip
