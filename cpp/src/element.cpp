#include "endoarch/element.hpp"

#include <cmath>

namespace endoarch {

using Vec4 = Eigen::Vector4d;
using Mat4 = Eigen::Matrix4d;

Mat3 skew(const Vec3& v) {
  Mat3 m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

Vec3 log_quat(const Quat& qin) {
  // q and -q are the same rotation: take w >= 0 so that the angle lies in [0, pi].
  const double sign = qin.w() < 0.0 ? -1.0 : 1.0;
  const Vec3 v = sign * qin.vec();
  const double w = sign * qin.w();
  const double nv = v.norm();
  if (nv < 1e-12) return (2.0 / w) * v;  // series of 2 atan2(nv, w) / nv
  return (2.0 * std::atan2(nv, w) / nv) * v;
}

Quat exp_quat(const Vec3& theta) {
  const double angle = theta.norm();
  if (angle < 1e-12) {
    Quat q(1.0, 0.5 * theta.x(), 0.5 * theta.y(), 0.5 * theta.z());
    return q.normalized();
  }
  const double s = std::sin(0.5 * angle) / angle;
  return Quat(std::cos(0.5 * angle), s * theta.x(), s * theta.y(), s * theta.z());
}

namespace {

// c(phi) = 1/phi^2 - (1 + cos phi) / (2 phi sin phi), the [psi]x^2 coefficient of J_r^{-1}(psi),
// and c'(phi)/phi. Series below 0.05 rad where the closed forms cancel catastrophically.
void jinv_coefficients(double phi, double& c, double& dc_over_phi) {
  if (phi < 0.05) {
    const double p2 = phi * phi;
    c = 1.0 / 12.0 + p2 / 720.0 + p2 * p2 / 30240.0 + p2 * p2 * p2 / 1209600.0;
    dc_over_phi = 1.0 / 360.0 + p2 / 7560.0 + p2 * p2 / 201600.0;
    return;
  }
  const double h = 0.5 * phi;
  const double sh = std::sin(h);
  const double cot = std::cos(h) / sh;
  c = 1.0 / (phi * phi) - 0.5 * cot / phi;
  const double dc = -2.0 / (phi * phi * phi) + 1.0 / (4.0 * phi * sh * sh) + cot / (2.0 * phi * phi);
  dc_over_phi = dc / phi;
}

// 4x3 matrix G(q) with q (x) (0, u) = G(q) u; quaternions as (w, x, y, z) 4-vectors.
Eigen::Matrix<double, 4, 3> quat_left_vec(const Quat& q) {
  Eigen::Matrix<double, 4, 3> g;
  g.row(0) = -q.vec().transpose();
  g.bottomRows<3>() = q.w() * Mat3::Identity() + skew(q.vec());
  return g;
}

Vec4 as_wxyz(const Quat& q) { return Vec4(q.w(), q.x(), q.y(), q.z()); }

// Quantities shared by the strain evaluation and the derivatives.
struct Kinematics {
  Quat q0, q1;     // q1 sign-aligned with q0
  Vec3 psi;        // relative rotation vector
  Vec4 s;          // q0 + q1 (unnormalised midpoint quaternion)
  Mat3 rm;         // midpoint rotation matrix
  Vec3 d;          // x1 - x0
  Vec3 b;          // R_m^T d
};

void kinematics(const Vec3& x0, const Quat& q0, const Vec3& x1, const Quat& q1, Kinematics& k) {
  k.q0 = q0;
  k.q1 = q1;
  if (q0.dot(q1) < 0.0) k.q1.coeffs() = -q1.coeffs();
  k.psi = log_quat(k.q0.conjugate() * k.q1);
  k.s = as_wxyz(k.q0) + as_wxyz(k.q1);
  k.rm = Quat(k.s(0), k.s(1), k.s(2), k.s(3)).normalized().toRotationMatrix();
  k.d = x1 - x0;
  k.b = k.rm.transpose() * k.d;
}

// Derivative with respect to s of R(s)^T y (world vector y held fixed); R(s) = rotation of s/|s|.
Eigen::Matrix<double, 3, 4> d_rotT_times(const Vec4& s, const Vec3& y, const Vec3& rty) {
  const double w = s(0);
  const Vec3 v = s.tail<3>();
  Eigen::Matrix<double, 3, 4> j;
  j.col(0) = 2.0 * w * y - 2.0 * v.cross(y);
  j.rightCols<3>() = -2.0 * y * v.transpose() + 2.0 * v.dot(y) * Mat3::Identity() +
                     2.0 * v * y.transpose() + 2.0 * w * skew(y);
  j -= 2.0 * rty * s.transpose();
  return j / s.squaredNorm();
}

// Derivative with respect to s of R(s) y (body vector y held fixed).
Eigen::Matrix<double, 3, 4> d_rot_times(const Vec4& s, const Vec3& y, const Vec3& ry) {
  const double w = s(0);
  const Vec3 v = s.tail<3>();
  Eigen::Matrix<double, 3, 4> j;
  j.col(0) = 2.0 * w * y + 2.0 * v.cross(y);
  j.rightCols<3>() = -2.0 * y * v.transpose() + 2.0 * v.dot(y) * Mat3::Identity() +
                     2.0 * v * y.transpose() - 2.0 * w * skew(y);
  j -= 2.0 * ry * s.transpose();
  return j / s.squaredNorm();
}

}  // namespace

Quat mid_frame(const Quat& q0, const Quat& q1) {
  const double sign = q0.dot(q1) < 0.0 ? -1.0 : 1.0;
  Quat s;
  s.coeffs() = q0.coeffs() + sign * q1.coeffs();
  return s.normalized();
}

Mat3 right_jacobian_inverse(const Vec3& psi) {
  double c, dc;
  jinv_coefficients(psi.norm(), c, dc);
  const Mat3 p = skew(psi);
  return Mat3::Identity() + 0.5 * p + c * p * p;
}

Mat3 right_jacobian_inverse_derivative(const Vec3& p, const Vec3& w) {
  double c, dc_over_phi;
  jinv_coefficients(p.norm(), c, dc_over_phi);
  const Mat3 pk = skew(p);
  return -0.5 * skew(w) + dc_over_phi * p * (pk * pk * w).transpose() + c * (skew(p.cross(w)) - skew(w) * pk);
}

void element_strain(const ElementParams& p, const Vec3& x0, const Quat& q0, const Vec3& x1,
                    const Quat& q1, ElementStrain& out) {
  Kinematics k;
  kinematics(x0, q0, x1, q1, k);
  const double l = p.rest_length;
  out.gamma = k.b / l - Vec3::UnitX() - p.rest_gamma;
  out.kappa = k.psi / l - p.rest_kappa;
  out.force = p.c_gamma.cwiseProduct(out.gamma);
  out.moment = p.c_kappa.cwiseProduct(out.kappa);
  out.mid_frame = Quat(k.s(0), k.s(1), k.s(2), k.s(3)).normalized();
  out.energy = 0.5 * l * (out.gamma.dot(out.force) + out.kappa.dot(out.moment));
}

void set_rest_strains(ElementParams& element, const Vec3& x0, const Quat& q0, const Vec3& x1,
                      const Quat& q1) {
  Kinematics k;
  kinematics(x0, q0, x1, q1, k);
  element.rest_gamma = k.b / element.rest_length - Vec3::UnitX();
  element.rest_kappa = k.psi / element.rest_length;
}

double element_energy_gradient_hessian(const ElementParams& p, const Vec3& x0, const Quat& q0,
                                       const Vec3& x1, const Quat& q1, Vec12& gradient,
                                       Mat12* hessian, ElementChord* chord) {
  Kinematics k;
  kinematics(x0, q0, x1, q1, k);
  const double l = p.rest_length;
  const Vec3 gamma = k.b / l - Vec3::UnitX() - p.rest_gamma;
  const Vec3 kappa = k.psi / l - p.rest_kappa;
  const Vec3 n = p.c_gamma.cwiseProduct(gamma);
  const Vec3 m = p.c_kappa.cwiseProduct(kappa);
  const double energy = 0.5 * l * (gamma.dot(n) + kappa.dot(m));

  // d s / d(theta0, theta1): q_k exp(theta_k) ~ q_k (x) (1, theta_k / 2)
  Eigen::Matrix<double, 4, 6> ds;
  ds.leftCols<3>() = 0.5 * quat_left_vec(k.q0);
  ds.rightCols<3>() = 0.5 * quat_left_vec(k.q1);

  // d b / d theta (3x6), d psi / d theta = [-J_l^{-1}, J_r^{-1}]
  const Eigen::Matrix<double, 3, 4> db_ds = d_rotT_times(k.s, k.d, k.b);
  const Eigen::Matrix<double, 3, 6> db_dtheta = db_ds * ds;
  double c, dc_over_phi;
  jinv_coefficients(k.psi.norm(), c, dc_over_phi);
  const Mat3 pk = skew(k.psi);
  const Mat3 pk2 = pk * pk;
  Eigen::Matrix<double, 3, 6> dpsi;
  dpsi.leftCols<3>() = -(Mat3::Identity() - 0.5 * pk + c * pk2);  // -J_l^{-1}
  dpsi.rightCols<3>() = Mat3::Identity() + 0.5 * pk + c * pk2;    //  J_r^{-1}

  const Vec3 rn = k.rm * n;
  const Vec6 g_theta = db_dtheta.transpose() * n + dpsi.transpose() * m;
  gradient.segment<3>(0) = -rn;
  gradient.segment<3>(3) = g_theta.head<3>();
  gradient.segment<3>(6) = rn;
  gradient.segment<3>(9) = g_theta.tail<3>();
  if (chord) {
    chord->b = k.b;
    chord->rm = k.rm;
    chord->db_dtheta = db_dtheta;
  }
  if (!hessian) return energy;

  // Material part: (1/l) (B_g^T C_g B_g + B_k^T C_k B_k) with B_g = [-R_m^T, Bt0, R_m^T, Bt1] and
  // B_k = [0, dpsi0, 0, dpsi1]. The shared columns are multiplied once (3x9 and 3x6) and scattered.
  Eigen::Matrix<double, 3, 9> xg;
  xg << k.rm.transpose(), db_dtheta;
  const Eigen::Matrix<double, 3, 9> cxg = p.c_gamma.asDiagonal() * xg;
  const Eigen::Matrix<double, 9, 9> yg = xg.transpose().lazyProduct(cxg) / l;
  const Eigen::Matrix<double, 3, 6> cdpsi = p.c_kappa.asDiagonal() * dpsi;
  Mat6 h_tt = (dpsi.transpose() * cdpsi) / l + yg.block<6, 6>(3, 3);
  const Mat3 yrr = yg.block<3, 3>(0, 0);
  const Eigen::Matrix<double, 3, 6> yrt = yg.block<3, 6>(0, 3);
  Mat12& h = *hessian;
  h.block<3, 3>(0, 0) = yrr;
  h.block<3, 3>(0, 6) = -yrr;
  h.block<3, 3>(6, 0) = -yrr;
  h.block<3, 3>(6, 6) = yrr;
  // position-rotation coupling from the material part: (-R, +R) rows times (theta0, theta1)
  Eigen::Matrix<double, 3, 6> h_at = yrt;

  // Geometric part of the stretch/shear term: n . d^2 b.
  // (a) theta-theta: F(s) = n . R(s)^T d = s^T P s / |s|^2.
  const double nd = n.dot(k.d);
  Mat4 pm;
  pm(0, 0) = nd;
  pm.block<1, 3>(0, 1) = -(k.d.cross(n)).transpose();
  pm.block<3, 1>(1, 0) = -(k.d.cross(n));
  pm.block<3, 3>(1, 1) = -nd * Mat3::Identity() + n * k.d.transpose() + k.d * n.transpose();
  const double ss = k.s.squaredNorm();
  const double f = n.dot(k.b);
  const Vec4 gf = 2.0 * (pm * k.s - f * k.s) / ss;
  const Mat4 hf = 2.0 * (pm - f * Mat4::Identity() - k.s * gf.transpose() - gf * k.s.transpose()) / ss;
  h_tt += ds.transpose() * hf * ds;
  h_tt.block<3, 3>(0, 0).diagonal().array() -= 0.25 * gf.dot(as_wxyz(k.q0));
  h_tt.block<3, 3>(3, 3).diagonal().array() -= 0.25 * gf.dot(as_wxyz(k.q1));
  // (b) position-rotation: d/dtheta (R_m n), sign - for node 0, + for node 1.
  h_at += d_rot_times(k.s, n, rn) * ds;
  h.block<3, 3>(0, 3) = -h_at.leftCols<3>();
  h.block<3, 3>(0, 9) = -h_at.rightCols<3>();
  h.block<3, 3>(6, 3) = h_at.leftCols<3>();
  h.block<3, 3>(6, 9) = h_at.rightCols<3>();
  h.block<3, 3>(3, 0) = -h_at.leftCols<3>().transpose();
  h.block<3, 3>(9, 0) = -h_at.rightCols<3>().transpose();
  h.block<3, 3>(3, 6) = h_at.leftCols<3>().transpose();
  h.block<3, 3>(9, 6) = h_at.rightCols<3>().transpose();

  // Geometric part of the twist/bending term: m . d^2 psi = sym(dpsi^T [M(-psi, m), M(psi, m)])
  // with w^T DJ_r^{-1}(p)[u] v = u^T M(p, w) v.
  Eigen::Matrix<double, 3, 6> mm;
  mm.leftCols<3>() = right_jacobian_inverse_derivative(-k.psi, m);
  mm.rightCols<3>() = right_jacobian_inverse_derivative(k.psi, m);
  const Mat6 kk = dpsi.transpose() * mm;
  h_tt += 0.5 * (kk + kk.transpose());

  h.block<3, 3>(3, 3) = h_tt.block<3, 3>(0, 0);
  h.block<3, 3>(3, 9) = h_tt.block<3, 3>(0, 3);
  h.block<3, 3>(9, 3) = h_tt.block<3, 3>(3, 0);
  h.block<3, 3>(9, 9) = h_tt.block<3, 3>(3, 3);
  return energy;
}

}  // namespace endoarch
