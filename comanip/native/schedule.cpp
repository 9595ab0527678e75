// The controller's gain schedule and workspace guard (controller.hpp): the formulas of
// comanip/control/schedule.py (GainSchedule: multilinear interpolation on the grid, clamped; excluded_weight)
// and comanip/control/guard.py (WorkspaceGuard: the block test, its latch and release).

#include "controller.hpp"

#include <algorithm>
#include <cmath>

namespace comanip {

int ControllerModel::cell_weights(ControllerData & d, const double * qa, bool & clamped) const
{
  // the cell holding qa (clamped to the grid) and its corners' multilinear weights; corner bit b <-> live
  // axis b: each axis doubles the list, the lower corners first (the order of corner_offset_)
  int base = 0, nw = 1;
  d.weights[0] = 1.0;
  clamped = false;
  for (std::size_t b = 0; b < live_.size(); ++b)
  {
    const int ax = live_[b];
    const std::vector<double> & br = s_.axes[ax];
    const double x = qa[ax];
    int i;
    double w;
    if (x <= br.front())
    {
      clamped = clamped || x < br.front();
      i = 0;
      w = 0.0;
    }
    else if (x >= br.back())
    {
      clamped = clamped || x > br.back();
      i = static_cast<int>(br.size()) - 2;
      w = 1.0;
    }
    else
    {
      i = static_cast<int>(std::upper_bound(br.begin(), br.end(), x) - br.begin()) - 1;
      w = (x - br[i]) / (br[i + 1] - br[i]);
    }
    base += i * strides_[ax];
    const double w1 = 1.0 - w;
    for (int k = 0; k < nw; ++k)
    {
      const double c = d.weights[k];
      d.weights[k] = c * w1;
      d.weights[nw + k] = c * w;
    }
    nw += nw;
  }
  return base;
}

void ControllerModel::interpolate_gain(ControllerData & d) const
{
  // K(qa) = sum over the cell's corners of weight x corner gain; a grid with no live axis is its one gain
  const double * g = s_.gains.data();
  double * K = d.K.data();
  if (live_.empty())
  {
    std::copy(g, g + gain_size_, K);
    return;
  }
  bool clamped;
  const int base = cell_weights(d, d.qa.data(), clamped);
  d.clamped = clamped;
  std::fill(K, K + gain_size_, 0.0);
  for (std::size_t c = 0; c < corner_offset_.size(); ++c)
  {
    const double w = d.weights[static_cast<Eigen::Index>(c)];
    const double * row = g + static_cast<std::size_t>(base + corner_offset_[c]) * gain_size_;
    for (int e = 0; e < gain_size_; ++e)
      K[e] += w * row[e];
  }
}

double ControllerModel::excluded_weight(ControllerData & d, const double * qa) const
{
  // the share of the interpolated gain at qa that comes from left-out grid points
  if (!s_.guard_schedule || live_.empty())
    return 0.0;
  bool clamped;
  const int base = cell_weights(d, qa, clamped);
  double w = 0.0;
  for (std::size_t c = 0; c < corner_offset_.size(); ++c)
    w += d.weights[static_cast<Eigen::Index>(c)] * (s_.valid[base + corner_offset_[c]] ? 0.0 : 1.0);
  return w;
}

bool ControllerModel::violation(ControllerData & d, const double * qa, const double * va) const
{
  // a joint would reach its limit within the stop, or moves faster than its bound; or the predicted reference
  // takes a positive share of its gain from left-out points, not less than now
  const double look = s_.guard_look;
  for (int k = 0; k < na_; ++k)
  {
    const double q = qa[k], v = va[k], p = q + v * look;
    if ((p > s_.guard_hi[k] && v > 0.0) || (p < s_.guard_lo[k] && v < 0.0))
      return true;
    if (v > s_.guard_vmax[k] || -v > s_.guard_vmax[k])
      return true;
  }
  if (!s_.guard_schedule)
    return false;
  for (int k = 0; k < na_; ++k)
    d.ahead[k] = qa[k] + va[k] * look;
  const double w = excluded_weight(d, d.ahead.data());
  return w > 0.0 && w >= excluded_weight(d, qa);
}

bool ControllerModel::blocks(ControllerData & d, const double * qa, const double * va) const
{
  // latch a block if the previous reference (qa, va) calls for one
  if (violation(d, qa, va))
  {
    d.blocked = true;
    return true;
  }
  return false;
}

bool ControllerModel::allowed(ControllerData & d, const double * qa, double fx, double fy) const
{
  // would a motion along the force, q' = J^T (J J^T + lambda^2 I)^-1 V0 F/|F| at qa, move every joint out of
  // trouble?
  const double m = std::hypot(fx, fy);
  if (m == 0.0)
    return false;
  const double ux = s_.guard_v0 * fx / m, uy = s_.guard_v0 * fy / m;
  // the handle's Jacobian at qa: column k = sigma_k perp(x - c_k) (zero off the chain)
  const int nc = static_cast<int>(s_.chain.size());
  double cx[MAX_ACTIVE], cy[MAX_ACTIVE];
  double phi = 0.0, x = s_.base_x, y = s_.base_y;
  for (int j = 0; j < nc; ++j)
  {
    phi += s_.sigma[j] * qa[s_.chain[j]];
    const double c = std::cos(phi), s = std::sin(phi);
    cx[j] = x;
    cy[j] = y;
    x += c * s_.seg_x[j] - s * s_.seg_y[j];
    y += s * s_.seg_x[j] + c * s_.seg_y[j];
  }
  d.jx.setZero();
  d.jy.setZero();
  for (int j = 0; j < nc; ++j)
  {
    d.jx[s_.chain[j]] = s_.sigma[j] * (cy[j] - y);
    d.jy[s_.chain[j]] = s_.sigma[j] * (x - cx[j]);
  }
  const double a = d.jx.squaredNorm() + s_.guard_lam2, b = d.jx.dot(d.jy), dd = d.jy.squaredNorm() + s_.guard_lam2;
  const double det = a * dd - b * b;
  const double wx = (dd * ux - b * uy) / det, wy = (-b * ux + a * uy) / det;
  d.push = d.jx * wx + d.jy * wy;
  return !violation(d, qa, d.push.data());
}

}  // namespace comanip
