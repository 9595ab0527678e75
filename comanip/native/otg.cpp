// The trajectory generator of otg.hpp (work in progress: the interface is final).
#include "otg.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace comanip {

OTG::OTG(const OTGSettings& settings, int dim) : p_(settings), dim_(dim) {
  if (dim != 1 && dim != 2) throw std::invalid_argument("comanip OTG: dim must be 1 or 2");
  reset(nullptr, 0.0);
}

void OTG::reset(const double*, double) {}

std::uint32_t OTG::update(const TaskInput&, TaskReference&) { return Status::OK; }

}  // namespace comanip
