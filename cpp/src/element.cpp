#include "endoarch/element.hpp"

#include <cmath>

namespace endoarch {

using Vec4 = Eigen::Vector4d;

// Performance notes (one Newton iteration assembles every element, so this file is hot):
// - the Hessian is assembled from a few 3x3 blocks (unrolled products on plain arrays); no 6x6 or
//   12x12 products, no blocked GEMM; the symmetric diagonal blocks are mirrored from their upper
//   triangles, so the Hessian is exactly symmetric;
// - the log map and the J_r^{-1} coefficients use series in the (small) relative rotation angle
//   instead of atan2/sin/cos (coefficients once per element), with the closed forms kept for large
//   angles;
// - the derivatives of the midpoint frame use its body angular variation
//   delta omega = Omega_k theta_k with Omega_0 + Omega_1 = I (see below) instead of the 4x6 chain
//   through s = q0 + q1, and the geometric stretch/shear term n . d^2 b is written in closed form
//   in the same variables instead of through the 4x4 Hessian of n . R(s)^T d.

Mat3 skew(const Vec3& v) {
  Mat3 m;
  m << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return m;
}

namespace {

// atan(sqrt(x)) / sqrt(x) = sum_k (-1)^k x^k / (2k + 1), for 0 <= x < kLogSeriesMaxT2: the
// truncation error of these ten terms is below x^10 / 21 < 1e-18.
constexpr double kLogSeriesMaxT2 = 0.02;
inline double atan_ratio_series(double x) {
  double p = -1.0 / 19.0;
  p = p * x + 1.0 / 17.0;
  p = p * x - 1.0 / 15.0;
  p = p * x + 1.0 / 13.0;
  p = p * x - 1.0 / 11.0;
  p = p * x + 1.0 / 9.0;
  p = p * x - 1.0 / 7.0;
  p = p * x + 1.0 / 5.0;
  p = p * x - 1.0 / 3.0;
  return p * x + 1.0;
}

// Rotation vector of the quaternion (w, v) with w >= 0 (angle in [0, pi]).
// 2 atan2(|v|, w) = 4 atan(t) with t = |v| / (w + |q|) = tan(angle / 4), so for small angles
// (t^2 < 0.02, angle < 0.56 rad) psi = 4 (atan(t) / t) v / (w + |q|): no atan2, no division by
// |v|, exact to round-off down to zero angle.
inline Vec3 log_wv(double w, const Vec3& v) {
  const double nv2 = v.squaredNorm();
  const double den = w + std::sqrt(w * w + nv2);
  const double t2 = nv2 / (den * den);
  if (t2 < kLogSeriesMaxT2) return (4.0 * atan_ratio_series(t2) / den) * v;
  const double nv = std::sqrt(nv2);
  if (nv < 1e-12) return (2.0 / w) * v;  // series of 2 atan2(nv, w) / nv
  return (2.0 * std::atan2(nv, w) / nv) * v;
}

// c(phi) = 1/phi^2 - (1 + cos phi) / (2 phi sin phi), the [psi]x^2 coefficient of J_r^{-1}(psi),
// and c'(phi)/phi, as functions of phi^2. c = sum_{n>=1} |B_2n| phi^(2n-2) / (2n)! (Bernoulli
// numbers); the successive terms shrink by ~(phi / 2 pi)^2, so below phi = 1 rad these
// truncated series are exact to round-off (the closed forms cancel catastrophically at small
// phi). The closed forms are kept above 1 rad.
void jinv_coefficients_sq(double phi2, double& c, double& dc_over_phi) {
  if (phi2 < 1.0) {
    const double x = phi2;
    double s = 1.39544646858125223e-19;
    s = s * x + 5.50900282836022953e-18;
    s = s * x + 2.17486869855806192e-16;
    s = s * x + 8.58606205627784517e-15;
    s = s * x + 3.38968029632258272e-13;
    s = s * x + 1.33825365306846789e-11;
    s = s * x + 5.28419013868749322e-10;
    s = s * x + 2.08767569878681002e-08;
    s = s * x + 8.26719576719576754e-07;
    s = s * x + 3.30687830687830710e-05;
    s = s * x + 1.38888888888888894e-03;
    c = s * x + 1.0 / 12.0;
    double d = 8.48329689511072148e-20;
    d = d * x + 3.06998223087875510e-18;
    d = d * x + 1.10180056567204594e-16;
    d = d * x + 3.91476365740451102e-15;
    d = d * x + 1.37376992900445523e-13;
    d = d * x + 4.74555241485161621e-12;
    d = d * x + 1.60590438368216133e-10;
    d = d * x + 5.28419013868749343e-09;
    d = d * x + 1.67014055902944801e-07;
    d = d * x + 4.96031746031746031e-06;
    d = d * x + 1.32275132275132284e-04;
    dc_over_phi = d * x + 1.0 / 360.0;
    return;
  }
  const double phi = std::sqrt(phi2);
  const double h = 0.5 * phi;
  const double sh = std::sin(h);
  const double cot = std::cos(h) / sh;
  c = 1.0 / (phi * phi) - 0.5 * cot / phi;
  const double dc = -2.0 / (phi * phi * phi) + 1.0 / (4.0 * phi * sh * sh) + cot / (2.0 * phi * phi);
  dc_over_phi = dc / phi;
}

// J_r^{-1}(p) = I + [p]x / 2 + c [p]x^2 = (1 - c |p|^2) I + [p]x / 2 + c p p^T.
inline Mat3 jr_inverse(const Vec3& p, double phi2, double c) {
  Mat3 j = (c * p) * p.transpose();
  j.diagonal().array() += 1.0 - c * phi2;
  const Vec3 h = 0.5 * p;
  j(0, 1) -= h.z();
  j(0, 2) += h.y();
  j(1, 0) += h.z();
  j(1, 2) -= h.x();
  j(2, 0) -= h.y();
  j(2, 1) += h.x();
  return j;
}

// N(p, w) = M(p, w) + [w]x / 2 (odd in p): M(p, w) = -[w]x / 2 + N, M(-p, w) = -[w]x / 2 - N.
// M = -[w]x/2 + dc/phi p ([p]x^2 w)^T + c ([p x w]x - [w]x [p]x), with [p]x^2 w = (p.w) p - |p|^2 w
// and [w]x [p]x = p w^T - (w.p) I.
inline Mat3 jinv_derivative_odd(const Vec3& p, const Vec3& w, double phi2, double c, double dc_over_phi) {
  const double pw = p.dot(w);
  const Vec3 p2w = pw * p - phi2 * w;
  Mat3 n = p * (dc_over_phi * p2w - c * w).transpose();
  n.diagonal().array() += c * pw;
  const Vec3 cx = c * p.cross(w);
  n(0, 1) -= cx.z();
  n(0, 2) += cx.y();
  n(1, 0) += cx.z();
  n(1, 2) -= cx.x();
  n(2, 0) -= cx.y();
  n(2, 1) += cx.x();
  return n;
}

// a I + [e]x
inline Mat3 scaled_identity_plus_skew(double a, const Vec3& e) {
  Mat3 m;
  m << a, -e.z(), e.y(), e.z(), a, -e.x(), -e.y(), e.x(), a;
  return m;
}

// Plain row-major 3x3 blocks and fully unrolled products for the Hessian.
struct M3 {
  double a[3][3];
};
inline void to_m3(const Mat3& m, M3& out) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = m(i, j);
}
inline void mul(const M3& x, const M3& y, M3& out) {  // x y
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][0] * y.a[0][j] + x.a[i][1] * y.a[1][j] + x.a[i][2] * y.a[2][j];
}
inline void mul_tn(const M3& x, const M3& y, M3& out) {  // x^T y
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[0][i] * y.a[0][j] + x.a[1][i] * y.a[1][j] + x.a[2][i] * y.a[2][j];
}
inline void mul_nt(const M3& x, const M3& y, M3& out) {  // x y^T
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][0] * y.a[j][0] + x.a[i][1] * y.a[j][1] + x.a[i][2] * y.a[j][2];
}
inline void scale_cols(const M3& x, const double* d, M3& out) {  // x diag(d)
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][j] * d[j];
}
inline void scale_rows(const double* d, const M3& x, M3& out) {  // diag(d) x
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = d[i] * x.a[i][j];
}
inline void add(M3& x, const M3& y) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) x.a[i][j] += y.a[i][j];
}
inline void sub(M3& x, const M3& y) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) x.a[i][j] -= y.a[i][j];
}

// x (a I + [e]x): row i is a x_i + x_i x e.
inline void mul_aie(const M3& x, double a, const Vec3& e, M3& out) {
  for (int i = 0; i < 3; ++i) {
    const double x0 = x.a[i][0], x1 = x.a[i][1], x2 = x.a[i][2];
    out.a[i][0] = a * x0 + (x1 * e.z() - x2 * e.y());
    out.a[i][1] = a * x1 + (x2 * e.x() - x0 * e.z());
    out.a[i][2] = a * x2 + (x0 * e.y() - x1 * e.x());
  }
}
// (a I + [e]x)^T x = a x - [e]x x: column j is a x_j - e x x_j.
inline void mul_aie_t(double a, const Vec3& e, const M3& x, M3& out) {
  for (int j = 0; j < 3; ++j) {
    const double x0 = x.a[0][j], x1 = x.a[1][j], x2 = x.a[2][j];
    out.a[0][j] = a * x0 - (e.y() * x2 - e.z() * x1);
    out.a[1][j] = a * x1 - (e.z() * x0 - e.x() * x2);
    out.a[2][j] = a * x2 - (e.x() * x1 - e.y() * x0);
  }
}

inline Vec4 as_wxyz(const Quat& q) { return Vec4(q.w(), q.x(), q.y(), q.z()); }

// Quantities shared by the strain evaluation and the derivatives.
struct Kinematics {
  Quat q0, q1;     // q1 sign-aligned with q0
  double rw;       // relative quaternion r = q0^* q1 = (rw, rv), rw >= 0
  Vec3 rv;
  Vec3 psi;        // relative rotation vector, log(r)
  Vec4 s;          // q0 + q1 (unnormalised midpoint quaternion), (w, x, y, z)
  double ss;       // |s|^2
  Mat3 rm;         // midpoint rotation matrix
  Vec3 d;          // x1 - x0
  Vec3 b;          // R_m^T d
};

void kinematics(const Vec3& x0, const Quat& q0, const Vec3& x1, const Quat& q1, Kinematics& k) {
  k.q0 = q0;
  k.q1 = q1;
  if (q0.dot(q1) < 0.0) k.q1.coeffs() = -q1.coeffs();
  // r = q0^* (x) q1
  const Vec3 v0 = k.q0.vec(), v1 = k.q1.vec();
  const double w0 = k.q0.w(), w1 = k.q1.w();
  k.rw = w0 * w1 + v0.dot(v1);
  k.rv = w0 * v1 - w1 * v0 - v0.cross(v1);
  k.psi = log_wv(k.rw, k.rv);
  k.s = as_wxyz(k.q0) + as_wxyz(k.q1);
  k.ss = k.s.squaredNorm();
  // Rotation matrix of s / |s| without the square root: R = I + (2 / |s|^2) (w [v]x + [v]x^2).
  const double f = 2.0 / k.ss;
  const double w = k.s(0), x = k.s(1), y = k.s(2), z = k.s(3);
  const double tx = f * x, ty = f * y, tz = f * z;
  const double twx = tx * w, twy = ty * w, twz = tz * w;
  const double txx = tx * x, txy = ty * x, txz = tz * x;
  const double tyy = ty * y, tyz = tz * y, tzz = tz * z;
  k.rm << 1.0 - (tyy + tzz), txy - twz, txz + twy,
          txy + twz, 1.0 - (txx + tzz), tyz - twx,
          txz - twy, tyz + twx, 1.0 - (txx + tyy);
  k.d = x1 - x0;
  k.b.noalias() = k.rm.transpose().lazyProduct(k.d);
}

}  // namespace

Vec3 log_quat(const Quat& qin) {
  // q and -q are the same rotation: take w >= 0 so that the angle lies in [0, pi].
  const double sign = qin.w() < 0.0 ? -1.0 : 1.0;
  return log_wv(sign * qin.w(), sign * qin.vec());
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

Quat mid_frame(const Quat& q0, const Quat& q1) {
  const double sign = q0.dot(q1) < 0.0 ? -1.0 : 1.0;
  Quat s;
  s.coeffs() = q0.coeffs() + sign * q1.coeffs();
  return s.normalized();
}

Mat3 right_jacobian_inverse(const Vec3& psi) {
  double c, dc;
  const double phi2 = psi.squaredNorm();
  jinv_coefficients_sq(phi2, c, dc);
  return jr_inverse(psi, phi2, c);
}

Mat3 right_jacobian_inverse_derivative(const Vec3& p, const Vec3& w) {
  double c, dc_over_phi;
  const double phi2 = p.squaredNorm();
  jinv_coefficients_sq(phi2, c, dc_over_phi);
  Mat3 m = jinv_derivative_odd(p, w, phi2, c, dc_over_phi);
  const Vec3 h = 0.5 * w;
  m(0, 1) += h.z();
  m(0, 2) -= h.y();
  m(1, 0) -= h.z();
  m(1, 2) += h.x();
  m(2, 0) += h.y();
  m(2, 1) -= h.x();
  return m;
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
  const double inv_l = 1.0 / l;
  // b / l and psi / l exactly as in set_rest_strains, so that the rest state has zero strain to
  // the last bit (no multiplication by 1 / l here).
  const Vec3 gamma = k.b / l - Vec3::UnitX() - p.rest_gamma;
  const Vec3 kappa = k.psi / l - p.rest_kappa;
  const Vec3 n = p.c_gamma.cwiseProduct(gamma);
  const Vec3 m = p.c_kappa.cwiseProduct(kappa);
  const double energy = 0.5 * l * (gamma.dot(n) + kappa.dot(m));

  // Body angular variation of the midpoint frame. With n = s/|s| and delta s = q_k (x) (0,
  // theta_k) / 2, delta R_m = R_m [delta omega]x with delta omega = 2 vec(s^* (x) delta s) / |s|^2
  // = Omega_k theta_k, Omega_k = (a_k I + [e_k]x) / |s|^2 where s^* (x) q_k = (a_k, e_k):
  // a_k = s . q_k, e_1 = -e_0 = vec(q0^* (x) q1) = rv. (Omega_0 + Omega_1 = I.)
  const double inv_ss = 1.0 / k.ss;
  // Only Omega_1 is formed; Omega_0 = I - Omega_1 is used through differences.
  const double a1 = (k.q1.squaredNorm() + k.rw) * inv_ss;
  const Vec3 e1 = k.rv * inv_ss;
  const Mat3 om1 = scaled_identity_plus_skew(a1, e1);
  // d b / d theta_k = [b]x Omega_k (delta b = -[delta omega]x b), d b / d a_1 = -d b / d a_0 = R_m^T.
  const Mat3 bx = skew(k.b);
  Eigen::Matrix<double, 3, 6> db_dtheta;
  db_dtheta.rightCols<3>().noalias() = bx.lazyProduct(om1);
  db_dtheta.leftCols<3>() = bx - db_dtheta.rightCols<3>();  // Omega_0 = I - Omega_1
  // d psi / d theta = [-J_l^{-1}, J_r^{-1}] = [-J_r^{-T}, J_r^{-1}]
  double c, dc_over_phi;
  const double phi2 = k.psi.squaredNorm();
  jinv_coefficients_sq(phi2, c, dc_over_phi);
  const Mat3 jr = jr_inverse(k.psi, phi2, c);

  Vec3 rn;
  rn.noalias() = k.rm.lazyProduct(n);
  const Vec3 nb = n.cross(k.b);  // = [b]x^T n
  gradient.segment<3>(0) = -rn;
  Vec3 o1nb;
  o1nb.noalias() = om1.transpose().lazyProduct(nb);
  gradient.segment<3>(3).noalias() = (nb - o1nb) - jr.lazyProduct(m);
  gradient.segment<3>(6) = rn;
  gradient.segment<3>(9).noalias() = o1nb + jr.transpose().lazyProduct(m);
  if (chord) {
    chord->b = k.b;
    chord->rm = k.rm;
    chord->db_dtheta = db_dtheta;
  }
  if (!hessian) return energy;

  // The Hessian is built from 3x3 blocks in plain arrays with fully unrolled products (cheaper
  // here than Eigen's partially vectorised fixed-size 3x3 product kernels).
  M3 rm, bxm, jrm;
  to_m3(k.rm, rm);
  to_m3(bx, bxm);
  to_m3(jr, jrm);
  const double cg[3] = {p.c_gamma.x() * inv_l, p.c_gamma.y() * inv_l, p.c_gamma.z() * inv_l};
  const double ck[3] = {p.c_kappa.x() * inv_l, p.c_kappa.y() * inv_l, p.c_kappa.z() * inv_l};
  // Material part: (1/l) (B_g^T C_g B_g + B_k^T C_k B_k) with B_g = [-R_m^T, [b]x Omega_0, R_m^T,
  // [b]x Omega_1] and B_k = [0, -J_r^{-T}, 0, J_r^{-1}].
  // (a) position-position: Y = R_m C_g R_m^T / l.
  M3 rc, yrr;
  scale_cols(rm, cg, rc);
  mul_nt(rc, rm, yrr);
  // (b) position-rotation, with the geometric part d/dtheta (R_m n) = -R_m [n]x Omega_k:
  // d^2 U / d a_1 d theta_k = R_m (C_g [b]x / l - [n]x) Omega_k.
  M3 zb, kx, rk, hat0, hat1;
  scale_rows(cg, bxm, zb);
  kx = zb;
  kx.a[0][1] += n.z();
  kx.a[0][2] -= n.y();
  kx.a[1][0] -= n.z();
  kx.a[1][2] += n.x();
  kx.a[2][0] += n.y();
  kx.a[2][1] -= n.x();
  mul(rm, kx, rk);
  mul_aie(rk, a1, e1, hat1);
  hat0 = rk;
  sub(hat0, hat1);  // Omega_0 = I - Omega_1
  // (c) rotation-rotation, stretch/shear, material and geometric (n . d^2 b). With delta b =
  // b x delta omega and t = n x b, the second variation of n . b is
  //   n . ((b x dw2) x dw1) + t . delta_2(delta_1 omega)
  // = dw2^T (n b^T - (n.b) I) dw1 + t . [2 vec(ds2^* ds1) + 2 vec(s^* d2s) - 2 (s.ds2) dw1] / |s|^2,
  // ds_k = q_k (0, theta_k) / 2, d2s = -q_k (theta.theta) / 4 (both on node k). So block (j, k) is
  //   Omega_j^T W Omega_k + X_jk / (2|s|^2) - delta_jk (t . e_k) / (2|s|^2) I
  //   - sigma_j rv (Omega_k^T t)^T / |s|^2,
  // W = Q + n b^T - (n.b) I, Q = [b]x^T C_g [b]x / l (the material part), e_1 = -e_0 = rv,
  // sigma_0 = 1, sigma_1 = -1, X_kk = |q_k|^2 [t]x and, with q0^* q1 = (rw, rv),
  // X_01 = t rv^T + rv t^T - (t . rv) I + rw [t]x.
  M3 wm, wo1, o1w, h00, h01, h11, t;
  // Q = [b]x^T C_g [b]x / l = sum_r cg_r row_r([b]x)^T row_r([b]x), written out
  const Vec3& bb = k.b;
  wm.a[0][0] = cg[1] * bb.z() * bb.z() + cg[2] * bb.y() * bb.y();
  wm.a[1][1] = cg[0] * bb.z() * bb.z() + cg[2] * bb.x() * bb.x();
  wm.a[2][2] = cg[0] * bb.y() * bb.y() + cg[1] * bb.x() * bb.x();
  wm.a[0][1] = wm.a[1][0] = -cg[2] * bb.x() * bb.y();
  wm.a[0][2] = wm.a[2][0] = -cg[1] * bb.x() * bb.z();
  wm.a[1][2] = wm.a[2][1] = -cg[0] * bb.y() * bb.z();
  const double fb = n.dot(k.b);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) wm.a[i][j] += n(i) * k.b(j);
    wm.a[i][i] -= fb;
  }
  mul_aie(wm, a1, e1, wo1);
  mul_aie_t(a1, e1, wm, o1w);
  mul_aie_t(a1, e1, wo1, h11);
  {
    const double h2 = 0.5 * inv_ss;
    const Vec3& tv = nb;        // t = n x b
    const Vec3 u1 = o1nb;       // Omega_1^T t
    const Vec3 u0 = tv - u1;    // Omega_0^T t
    const Vec3 rvs = k.rv * inv_ss;
    const double trv = tv.dot(k.rv) * h2;
    const double x0 = k.q0.squaredNorm() * h2, x1 = k.q1.squaredNorm() * h2, xr = k.rw * h2;
    const Vec3 th = tv * h2, rh = k.rv * h2;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const double hk = h11.a[i][j];
        const double x01 = th(i) * k.rv(j) + rh(i) * tv(j);
        h01.a[i][j] = wo1.a[i][j] - hk + x01 - rvs(i) * u1(j);
        h00.a[i][j] = wm.a[i][j] - wo1.a[i][j] - o1w.a[i][j] + hk - rvs(i) * u0(j);
        h11.a[i][j] = hk + rvs(i) * u1(j);
      }
    for (int i = 0; i < 3; ++i) {
      h01.a[i][i] -= trv;
      h00.a[i][i] += trv;
      h11.a[i][i] -= trv;
    }
    // + rw [t]x / (2|s|^2) in X_01, |q_k|^2 [t]x / (2|s|^2) in X_kk
    const double sk[3][3] = {{0.0, -tv.z(), tv.y()}, {tv.z(), 0.0, -tv.x()}, {-tv.y(), tv.x(), 0.0}};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        h01.a[i][j] += xr * sk[i][j];
        h00.a[i][j] += x0 * sk[i][j];
        h11.a[i][j] += x1 * sk[i][j];
      }
  }
  M3 jc, cj;
  scale_cols(jrm, ck, jc);
  scale_rows(ck, jrm, cj);
  mul_nt(jc, jrm, t);
  add(h00, t);
  mul(jc, jrm, t);
  sub(h01, t);
  mul_tn(jrm, cj, t);
  add(h11, t);

  // Geometric part of the twist/bending term: m . d^2 psi = sym(dpsi^T [M(-psi, m), M(psi, m)])
  // with w^T DJ_r^{-1}(p)[u] v = u^T M(p, w) v; M(+-psi, m) = -[m]x / 2 +- N.
  {
    M3 nn, m0, m1;
    to_m3(jinv_derivative_odd(k.psi, m, phi2, c, dc_over_phi), nn);
    to_m3(skew(-0.5 * m), m0);
    m1 = m0;
    sub(m0, nn);
    add(m1, nn);
    M3 t00, t11, t01a, t01b;
    mul(jrm, m0, t00);     // -J_0^T M_0
    mul_tn(jrm, m1, t11);  //  J_1^T M_1
    mul(jrm, m1, t01a);    // -J_0^T M_1
    mul_tn(m0, jrm, t01b); //  M_0^T J_1
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        h00.a[i][j] -= 0.5 * (t00.a[i][j] + t00.a[j][i]);
        h11.a[i][j] += 0.5 * (t11.a[i][j] + t11.a[j][i]);
        h01.a[i][j] += 0.5 * (t01b.a[i][j] - t01a.a[i][j]);
      }
  }

  // Scatter; the symmetric diagonal blocks from their upper triangles (exact symmetry).
  Mat12& h = *hessian;
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 3; ++i) {
      const double y = i <= j ? yrr.a[i][j] : yrr.a[j][i];
      h(i, j) = y;
      h(i, j + 6) = -y;
      h(i + 6, j) = -y;
      h(i + 6, j + 6) = y;
      h(i + 3, j + 3) = i <= j ? h00.a[i][j] : h00.a[j][i];
      h(i + 9, j + 9) = i <= j ? h11.a[i][j] : h11.a[j][i];
      h(i + 3, j + 9) = h01.a[i][j];
      h(i + 9, j + 3) = h01.a[j][i];
      // position-rotation coupling: (-R, +R) rows times (theta0, theta1)
      h(i, j + 3) = -hat0.a[i][j];
      h(i, j + 9) = -hat1.a[i][j];
      h(i + 6, j + 3) = hat0.a[i][j];
      h(i + 6, j + 9) = hat1.a[i][j];
      h(i + 3, j) = -hat0.a[j][i];
      h(i + 9, j) = -hat1.a[j][i];
      h(i + 3, j + 6) = hat0.a[j][i];
      h(i + 9, j + 6) = hat1.a[j][i];
    }
  return energy;
}

}  // namespace endoarch
