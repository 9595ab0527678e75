// The controller's inverse kinematics and the operator's joint torque on the planar chain (controller.hpp):
// the formulas of comanip/control/ik.py (ArcIK, PlanarIK2, RedundantIK, PlanarChain.joint_torque).

#include "controller.hpp"

#include <algorithm>
#include <cmath>

namespace comanip {

namespace {

constexpr double TWO_PI = 2.0 * M_PI;

// angle + 2 pi k closest to ref (Python's round: half to even)
double wrap_near(double angle, double ref)
{
  return angle + TWO_PI * std::nearbyint((ref - angle) / TWO_PI);
}

// (x, y) scaled down to the norm `limit` if it is longer (the task errors' bound)
void clamp_norm(double& x, double& y, double limit)
{
  const double norm = std::hypot(x, y);
  if (norm > limit)
  {
    x = x * (limit / norm);
    y = y * (limit / norm);
  }
}

}  // namespace

void ControllerModel::solve_ik(ControllerData & d, const TaskReference & task) const
{
  if (s_.ik == IK_ARC)
  {
    // theta = theta0 + s / r on the handle's arc
    const double r = s_.arc_r;
    d.qa[0] = d.theta0 + task.position[0] / r;
    d.va[0] = task.velocity[0] / r;
    d.aa[0] = task.acceleration[0] / r;
    d.singular = false;
  }
  else if (s_.ik == IK_TWO_LINK)
    solve_two_link(d, task);
  else
    solve_redundant(d, task);
}

void ControllerModel::solve_two_link(ControllerData & d, const TaskReference & task) const
{
  // exact two-link IK on the current elbow branch; q' = J^+ x', q'' = J^+ (x'' - J' q'), with
  // J^+ = J^T (J J^T + lambda^2 I)^-1, lambda > 0 only near the stretched or folded singularity or out of reach
  const double L1 = s_.L1, L2 = s_.L2;
  const double dx = task.position[0] - s_.link_base_x, dy = task.position[1] - s_.link_base_y;
  const double d2 = dx * dx + dy * dy;
  double c2 = (d2 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2);
  const bool out_of_reach = c2 > 1.0 || c2 < -1.0;
  c2 = std::min(1.0, std::max(-1.0, c2));
  const double sn2 = d.elbow * std::sqrt(std::max(0.0, 1.0 - c2 * c2));
  const double psi2 = std::atan2(sn2, c2);
  const double psi1 = std::atan2(dy, dx) - std::atan2(L2 * sn2, L1 + L2 * c2);
  const double s1 = s_.s1, s2 = s_.s2;
  d.q1 = wrap_near(s1 * (psi1 - s_.bu), d.q1);
  d.q2 = wrap_near(s2 * (psi2 - s_.bw + s_.bu), d.q2);
  // the Jacobian in (psi1, psi2), then dpsi/dq = diag(s1, s2)
  const double a12 = psi1 + psi2;
  const double c1 = std::cos(psi1), sn1 = std::sin(psi1), c12 = std::cos(a12), s12 = std::sin(a12);
  const double j11 = -L1 * sn1 - L2 * s12, j12 = -L2 * s12;
  const double j21 = L1 * c1 + L2 * c12, j22 = L2 * c12;
  const double w = std::abs(sn2), thr = s_.threshold;
  double lam2 = 0.0;
  if (w < thr || out_of_reach)
  {
    lam2 = s_.lam_max * s_.lam_max * (w < thr ? 1.0 - (w / thr) * (w / thr) : 0.0);
    lam2 = std::max(lam2, 1e-12 * (L1 + L2) * (L1 + L2));
    d.singular = true;
  }
  else
    d.singular = false;
  const double a = j11 * j11 + j12 * j12 + lam2;
  const double b = j11 * j21 + j12 * j22;
  const double c = j21 * j21 + j22 * j22 + lam2;
  const double det = a * c - b * b;
  const double i11 = c / det, i12 = -b / det, i22 = a / det;
  const double p11 = j11 * i11 + j21 * i12, p12 = j11 * i12 + j21 * i22;
  const double p21 = j12 * i11 + j22 * i12, p22 = j12 * i12 + j22 * i22;
  const double vx = task.velocity[0], vy = task.velocity[1];
  const double w1 = p11 * vx + p12 * vy, w2 = p21 * vx + p22 * vy;  // psi'
  const double w12 = w1 + w2;
  // x'' = J psi'' + drift, drift = -(L1 e(psi1) psi1'^2 + L2 e(psi1 + psi2) (psi1' + psi2')^2)
  const double rx = task.acceleration[0] + L1 * c1 * w1 * w1 + L2 * c12 * w12 * w12;
  const double ry = task.acceleration[1] + L1 * sn1 * w1 * w1 + L2 * s12 * w12 * w12;
  const double g1 = p11 * rx + p12 * ry, g2 = p21 * rx + p22 * ry;
  d.qa[0] = d.q1;
  d.qa[1] = d.q2;
  d.va[0] = s1 * w1;
  d.va[1] = s2 * w2;
  d.aa[0] = s1 * g1;
  d.aa[1] = s2 * g2;
}

void ControllerModel::solve_redundant(ControllerData & d, const TaskReference & task) const
{
  // q'' = p + J^+ (t - J p), J^+ = J^T (J J^T + lambda^2 I)^-1, with the task term
  // t = x''_d - J' q' + K_d (x'_d - J q') + K_p (x_d - x(q)) (errors clamped) and the posture term
  // p = K_n (q_post - q) - D_n q'; the reference is the IK's state at this sample, which is then advanced by a
  // period with that constant acceleration
  const Eigen::VectorXd & q = d.ik_q;
  const Eigen::VectorXd & v = d.ik_v;
  const int nc = static_cast<int>(s_.chain.size());
  // forward kinematics along the chain: the rotated segments and the drift J' q'
  double phi = 0.0, om = 0.0, dx0 = 0.0, dy0 = 0.0;
  double rxs[MAX_ACTIVE], rys[MAX_ACTIVE];
  for (int j = 0; j < nc; ++j)
  {
    const double sg = s_.sigma[j];
    const int k = s_.chain[j];
    phi += sg * q[k];
    om += sg * v[k];
    const double c = std::cos(phi), s = std::sin(phi);
    const double rx = c * s_.seg_x[j] - s * s_.seg_y[j];
    const double ry = s * s_.seg_x[j] + c * s_.seg_y[j];
    rxs[j] = rx;
    rys[j] = ry;
    const double w2 = om * om;
    dx0 -= w2 * rx;
    dy0 -= w2 * ry;
  }
  // the Jacobian's columns from the suffix sums x - c_k = sum_{i >= k} r_i, with J q' and J J^T
  double sx = 0.0, sy = 0.0, jvx = 0.0, jvy = 0.0, a = 0.0, b = 0.0, c = 0.0;
  double colx[MAX_ACTIVE], coly[MAX_ACTIVE];  // per joint of the chain
  for (int j = nc - 1; j >= 0; --j)
  {
    sx += rxs[j];
    sy += rys[j];
    const double sg = s_.sigma[j];
    const double gx = -sg * sy, gy = sg * sx;
    colx[j] = gx;
    coly[j] = gy;
    const double vk = v[s_.chain[j]];
    jvx += gx * vk;
    jvy += gy * vk;
    a += gx * gx;
    b += gx * gy;
    c += gy * gy;
  }
  // the Jacobian's rows per active joint (zero for the joints off the chain)
  Eigen::VectorXd & jx = d.jx;
  Eigen::VectorXd & jy = d.jy;
  jx.setZero();
  jy.setZero();
  for (int j = 0; j < nc; ++j)
  {
    jx[s_.chain[j]] = colx[j];
    jy[s_.chain[j]] = coly[j];
  }
  double ptx = 0.0, pty = 0.0;
  Eigen::VectorXd & pt = d.scratch;
  for (int k = 0; k < na_; ++k)
  {
    const double pk = s_.kn * (d.posture[k] - q[k]) - s_.dn * v[k];
    pt[k] = pk;
    ptx += jx[k] * pk;
    pty += jy[k] * pk;
  }
  const double px = s_.base_x + sx, py = s_.base_y + sy;
  // task errors, clamped so that an unreachable target or a jump gives a bounded, smooth command
  double ex = task.position[0] - px, ey = task.position[1] - py;
  double evx = task.velocity[0] - jvx, evy = task.velocity[1] - jvy;
  clamp_norm(ex, ey, s_.emax);
  clamp_norm(evx, evy, s_.vmax_task);
  const double rx = task.acceleration[0] + s_.kd * evx + s_.kp * ex - dx0 - ptx;
  const double ry = task.acceleration[1] + s_.kd * evy + s_.kp * ey - dy0 - pty;
  // the damped inverse of J J^T (2 x 2), damped when its smallest singular value is below sig0
  const double tr = a + c, det0 = a * c - b * b;
  const double smin2 = 0.5 * (tr - std::sqrt(std::max(0.0, tr * tr - 4.0 * det0)));
  const double s02 = s_.sig0 * s_.sig0;
  double lam2 = 0.0;
  if (smin2 < s02)
  {
    lam2 = s_.lam_max * s_.lam_max * (1.0 - smin2 / s02);
    lam2 = std::max(lam2, 1e-12 * s_.reach * s_.reach);
    d.singular = true;
  }
  else
    d.singular = false;
  a += lam2;
  c += lam2;
  const double det = a * c - b * b;
  const double wx = (c * rx - b * ry) / det;
  const double wy = (a * ry - b * rx) / det;
  const double h = s_.dt, hh = 0.5 * h * h;
  for (int k = 0; k < na_; ++k)
  {
    const double ak = pt[k] + jx[k] * wx + jy[k] * wy;
    d.qa[k] = q[k];
    d.va[k] = v[k];
    d.aa[k] = ak;
  }
  for (int k = 0; k < na_; ++k)
  {
    const double vk = d.ik_v[k];
    d.ik_q[k] = d.ik_q[k] + h * vk + hh * d.aa[k];
    d.ik_v[k] = vk + h * d.aa[k];
  }
}

void ControllerModel::joint_torque(const Eigen::VectorXd & q, double fx, double fy, Eigen::VectorXd & out) const
{
  // tau_k = sigma_k perp(x - c_k) . F = sigma_k sum_{i >= k} (r_i x F), r_i the rotated segments; NaN when a
  // measured angle is not finite (the cycle is then flagged invalid)
  bool finite = true;
  for (int i = 0; i < n_; ++i)
    finite = finite && std::isfinite(q[i]);
  if (!finite)
  {
    out.setConstant(NAN);
    return;
  }
  const int nc = static_cast<int>(s_.chain.size());
  double moments[MAX_ACTIVE];
  double phi = 0.0;
  for (int j = 0; j < nc; ++j)
  {
    phi += s_.sigma[j] * q[s_.active[s_.chain[j]]];
    const double c = std::cos(phi), s = std::sin(phi);
    moments[j] = (c * s_.seg_x[j] - s * s_.seg_y[j]) * fy - (s * s_.seg_x[j] + c * s_.seg_y[j]) * fx;
  }
  out.setZero();
  double acc = 0.0;
  for (int j = nc - 1; j >= 0; --j)
  {
    acc += moments[j];
    out[s_.chain[j]] = s_.sigma[j] * acc;
  }
}

}  // namespace comanip
