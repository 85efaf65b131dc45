#include "endoarch/element.hpp"

#include "simd.hpp"

#include <cmath>
#include <cstddef>
#include <cstring>
#include <stdexcept>
#include <type_traits>
#include <utility>

namespace endoarch {

// Performance notes (one Newton iteration assembles every element, so this file is hot):
// - the kernel is one template over the number type T: double for one element, or a vector of
//   lanes (GCC/Clang vector extensions, simd.hpp) for a batch of consecutive elements: 8 with
//   AVX-512, 4 with AVX or the x86-64 baseline (there as pairs of SSE2 instructions), picked at
//   run time, so no -march flag is needed. Each lane runs the same operations in the same order
//   as the scalar instantiation (no FMA contraction anywhere), so batched and one-element results
//   agree bit for bit, on every machine. The batch's outputs reach the block rows of the global
//   gradient and Hessian through 4x4 transposes;
// - the Hessian is assembled from a few 3x3 blocks (unrolled products on plain arrays); no 6x6 or
//   12x12 products; the symmetric diagonal blocks are mirrored from their upper triangles, so the
//   Hessian is exactly symmetric;
// - the log map and the J_r^{-1} coefficients use series in the (small) relative rotation angle
//   instead of atan2/sin/cos, with the closed forms kept for large angles (one-element kernel
//   only: a batch with a large angle in any lane is handed back to it);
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

// ---- lane helpers: the only places where double and the lane vectors (v4d, v8d) differ -----
template <class T>
constexpr bool is_lanes = !std::is_same<T, double>::value;
// V{f(0), f(1), ..., f(N-1)}: built in registers (writing the lanes one by one into memory and
// loading the vector back stalls on store forwarding).
template <class V, class F, std::size_t... J>
ENDOARCH_INLINE V make_lanes(F f, std::index_sequence<J...>) {
  return V{f(static_cast<int>(J))...};
}
template <class V, class F>
ENDOARCH_INLINE V make_lanes(F f) {
  return make_lanes<V>(f, std::make_index_sequence<lane_count<V>>{});
}
ENDOARCH_INLINE double lane_sqrt(double x) { return std::sqrt(x); }
ENDOARCH_INLINE double sign_of(double d) { return d < 0.0 ? -1.0 : 1.0; }
ENDOARCH_INLINE void store(double& dst, double v) { dst = v; }
template <class T>
ENDOARCH_INLINE T splat(double v) {
  if constexpr (is_lanes<T>) {
    return make_lanes<T>([v](int) { return v; });
  } else {
    return v;
  }
}
template <class V, std::enable_if_t<is_lanes<V>, int> = 0>
ENDOARCH_INLINE V lane_sqrt(V x) {
  return make_lanes<V>([&x](int j) { return std::sqrt(x[j]); });
}
template <class V, std::enable_if_t<is_lanes<V>, int> = 0>
ENDOARCH_INLINE V sign_of(V d) {
  return make_lanes<V>([&d](int j) { return d[j] < 0.0 ? -1.0 : 1.0; });
}
template <class V, std::enable_if_t<is_lanes<V>, int> = 0>
ENDOARCH_INLINE void store(double (&dst)[lane_count<V>], V v) {
  std::memcpy(dst, &v, sizeof v);
}
template <class V>
ENDOARCH_INLINE bool all_below(V x, double bound) {
  bool all = true;
  for (int j = 0; j < lane_count<V>; ++j) all = all && x[j] < bound;
  return all;
}

// ---- series ------------------------------------------------------------------------------
// atan(sqrt(x)) / sqrt(x) = sum_k (-1)^k x^k / (2k + 1), for 0 <= x < kLogSeriesMaxT2: the
// truncation error of these ten terms is below x^10 / 21 < 1e-18.
constexpr double kLogSeriesMaxT2 = 0.02;
// c[0] x^(K-1) + ... + c[K-1] by Horner's rule
template <class T, int K>
ENDOARCH_INLINE T horner(T x, const double (&c)[K]) {
  T p = splat<T>(c[0]);
  for (int k = 1; k < K; ++k) p = p * x + c[k];
  return p;
}
template <class T>
ENDOARCH_INLINE T atan_ratio_series(T x) {
  static constexpr double kCoefficients[] = {-1.0 / 19.0, 1.0 / 17.0, -1.0 / 15.0, 1.0 / 13.0, -1.0 / 11.0,
                                             1.0 / 9.0,   -1.0 / 7.0, 1.0 / 5.0,   -1.0 / 3.0,  1.0};
  return horner(x, kCoefficients);
}

// Rotation vector of the quaternion (w, v) with w >= 0 (angle in [0, pi]) as psi = k v; returns k.
// 2 atan2(|v|, w) = 4 atan(t) with t = |v| / (w + |q|) = tan(angle / 4), so for small angles
// (t^2 < 0.02, angle < 0.56 rad) k = 4 (atan(t) / t) / (w + |q|): no atan2, no division by |v|,
// exact to round-off down to zero angle. The vector kernel has no closed form: false when some
// lane's angle is too large for the series.
ENDOARCH_INLINE bool log_factor(double w, double nv2, double& k) {
  const double den = w + std::sqrt(w * w + nv2);
  const double t2 = nv2 / (den * den);
  if (t2 < kLogSeriesMaxT2) {
    k = 4.0 * atan_ratio_series(t2) / den;
    return true;
  }
  const double nv = std::sqrt(nv2);
  k = nv < 1e-12 ? 2.0 / w : 2.0 * std::atan2(nv, w) / nv;  // (2 / w: series of 2 atan2(nv, w) / nv)
  return true;
}
template <class V, std::enable_if_t<is_lanes<V>, int> = 0>
ENDOARCH_INLINE bool log_factor(V w, V nv2, V& k) {
  const V den = w + lane_sqrt(w * w + nv2);
  const V t2 = nv2 / (den * den);
  if (!all_below(t2, kLogSeriesMaxT2)) return false;
  k = 4.0 * atan_ratio_series(t2) / den;
  return true;
}

// c(phi) = 1/phi^2 - (1 + cos phi) / (2 phi sin phi), the [psi]x^2 coefficient of J_r^{-1}(psi),
// and c'(phi)/phi, as functions of phi^2. c = sum_{n>=1} |B_2n| phi^(2n-2) / (2n)! (Bernoulli
// numbers); the successive terms shrink by ~(phi / 2 pi)^2, so below phi = 1 rad these
// truncated series are exact to round-off (the closed forms cancel catastrophically at small
// phi). The closed forms are kept above 1 rad (one-element kernel; the vector kernel only sees
// angles below 0.56 rad, see log_factor).
template <class T>
ENDOARCH_INLINE void jinv_series(T x, T& c, T& dc_over_phi) {
  static constexpr double kC[] = {1.39544646858125223e-19, 5.50900282836022953e-18, 2.17486869855806192e-16,
                                  8.58606205627784517e-15, 3.38968029632258272e-13, 1.33825365306846789e-11,
                                  5.28419013868749322e-10, 2.08767569878681002e-08, 8.26719576719576754e-07,
                                  3.30687830687830710e-05, 1.38888888888888894e-03, 1.0 / 12.0};
  static constexpr double kDcOverPhi[] = {
      8.48329689511072148e-20, 3.06998223087875510e-18, 1.10180056567204594e-16, 3.91476365740451102e-15,
      1.37376992900445523e-13, 4.74555241485161621e-12, 1.60590438368216133e-10, 5.28419013868749343e-09,
      1.67014055902944801e-07, 4.96031746031746031e-06, 1.32275132275132284e-04, 1.0 / 360.0};
  c = horner(x, kC);
  dc_over_phi = horner(x, kDcOverPhi);
}
ENDOARCH_INLINE void jinv_coefficients(double phi2, double& c, double& dc_over_phi) {
  if (phi2 < 1.0) return jinv_series(phi2, c, dc_over_phi);
  const double phi = std::sqrt(phi2);
  const double h = 0.5 * phi;
  const double sh = std::sin(h);
  const double cot = std::cos(h) / sh;
  c = 1.0 / (phi * phi) - 0.5 * cot / phi;
  const double dc = -2.0 / (phi * phi * phi) + 1.0 / (4.0 * phi * sh * sh) + cot / (2.0 * phi * phi);
  dc_over_phi = dc / phi;
}
template <class V, std::enable_if_t<is_lanes<V>, int> = 0>
ENDOARCH_INLINE void jinv_coefficients(V phi2, V& c, V& dc_over_phi) {
  jinv_series(phi2, c, dc_over_phi);
}

// ---- 3-vectors and 3x3 blocks on plain arrays (row-major), fully unrolled -------------------
template <class T>
struct V3 {
  T v[3];
  ENDOARCH_INLINE T& operator[](int i) { return v[i]; }
  ENDOARCH_INLINE const T& operator[](int i) const { return v[i]; }
};
template <class T>
struct M3 {
  T a[3][3];
};

template <class T>
ENDOARCH_INLINE T dot(const V3<T>& x, const V3<T>& y) {
  return x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
}
template <class T>
ENDOARCH_INLINE V3<T> cross(const V3<T>& x, const V3<T>& y) {
  return {{x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]}};
}
template <class T>
ENDOARCH_INLINE V3<T> matvec(const M3<T>& m, const V3<T>& x) {  // m x
  V3<T> r;
  for (int i = 0; i < 3; ++i) r[i] = m.a[i][0] * x[0] + m.a[i][1] * x[1] + m.a[i][2] * x[2];
  return r;
}
template <class T>
ENDOARCH_INLINE V3<T> matvec_t(const M3<T>& m, const V3<T>& x) {  // m^T x
  V3<T> r;
  for (int i = 0; i < 3; ++i) r[i] = m.a[0][i] * x[0] + m.a[1][i] * x[1] + m.a[2][i] * x[2];
  return r;
}
template <class T>
ENDOARCH_INLINE void skew_of(const V3<T>& v, M3<T>& m) {  // [v]x
  const T z = splat<T>(0.0);
  m.a[0][0] = z;     m.a[0][1] = -v[2]; m.a[0][2] = v[1];
  m.a[1][0] = v[2];  m.a[1][1] = z;     m.a[1][2] = -v[0];
  m.a[2][0] = -v[1]; m.a[2][1] = v[0];  m.a[2][2] = z;
}
template <class T>
ENDOARCH_INLINE void mul(const M3<T>& x, const M3<T>& y, M3<T>& out) {  // x y
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][0] * y.a[0][j] + x.a[i][1] * y.a[1][j] + x.a[i][2] * y.a[2][j];
}
template <class T>
ENDOARCH_INLINE void mul_tn(const M3<T>& x, const M3<T>& y, M3<T>& out) {  // x^T y
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[0][i] * y.a[0][j] + x.a[1][i] * y.a[1][j] + x.a[2][i] * y.a[2][j];
}
template <class T>
ENDOARCH_INLINE void mul_nt(const M3<T>& x, const M3<T>& y, M3<T>& out) {  // x y^T
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][0] * y.a[j][0] + x.a[i][1] * y.a[j][1] + x.a[i][2] * y.a[j][2];
}
template <class T>
ENDOARCH_INLINE void scale_cols(const M3<T>& x, const T* d, M3<T>& out) {  // x diag(d)
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = x.a[i][j] * d[j];
}
template <class T>
ENDOARCH_INLINE void scale_rows(const T* d, const M3<T>& x, M3<T>& out) {  // diag(d) x
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.a[i][j] = d[i] * x.a[i][j];
}
template <class T>
ENDOARCH_INLINE void add(M3<T>& x, const M3<T>& y) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) x.a[i][j] += y.a[i][j];
}
template <class T>
ENDOARCH_INLINE void sub(M3<T>& x, const M3<T>& y) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) x.a[i][j] -= y.a[i][j];
}
// x (a I + [e]x): row i is a x_i + x_i x e.
template <class T>
ENDOARCH_INLINE void mul_aie(const M3<T>& x, T a, const V3<T>& e, M3<T>& out) {
  for (int i = 0; i < 3; ++i) {
    const T x0 = x.a[i][0], x1 = x.a[i][1], x2 = x.a[i][2];
    out.a[i][0] = a * x0 + (x1 * e[2] - x2 * e[1]);
    out.a[i][1] = a * x1 + (x2 * e[0] - x0 * e[2]);
    out.a[i][2] = a * x2 + (x0 * e[1] - x1 * e[0]);
  }
}
// (a I + [e]x)^T x = a x - [e]x x: column j is a x_j - e x x_j.
template <class T>
ENDOARCH_INLINE void mul_aie_t(T a, const V3<T>& e, const M3<T>& x, M3<T>& out) {
  for (int j = 0; j < 3; ++j) {
    const T x0 = x.a[0][j], x1 = x.a[1][j], x2 = x.a[2][j];
    out.a[0][j] = a * x0 - (e[1] * x2 - e[2] * x1);
    out.a[1][j] = a * x1 - (e[2] * x0 - e[0] * x2);
    out.a[2][j] = a * x2 - (e[0] * x1 - e[1] * x0);
  }
}
// m += [v]x scaled by f
template <class T>
ENDOARCH_INLINE void add_skew(M3<T>& m, const V3<T>& v, T f) {
  m.a[0][1] -= f * v[2];
  m.a[0][2] += f * v[1];
  m.a[1][0] += f * v[2];
  m.a[1][2] -= f * v[0];
  m.a[2][0] -= f * v[1];
  m.a[2][1] += f * v[0];
}

// J_r^{-1}(p) = I + [p]x / 2 + c [p]x^2 = (1 - c |p|^2) I + [p]x / 2 + c p p^T.
template <class T>
ENDOARCH_INLINE void jr_inverse(const V3<T>& p, T phi2, T c, M3<T>& j) {
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) j.a[r][k] = (c * p[r]) * p[k];
  for (int r = 0; r < 3; ++r) j.a[r][r] += 1.0 - c * phi2;
  add_skew(j, p, splat<T>(0.5));
}

// N(p, w) = M(p, w) + [w]x / 2 (odd in p): M(p, w) = -[w]x / 2 + N, M(-p, w) = -[w]x / 2 - N.
// M = -[w]x/2 + dc/phi p ([p]x^2 w)^T + c ([p x w]x - [w]x [p]x), with [p]x^2 w = (p.w) p - |p|^2 w
// and [w]x [p]x = p w^T - (w.p) I.
template <class T>
ENDOARCH_INLINE void jinv_derivative_odd(const V3<T>& p, const V3<T>& w, T phi2, T c, T dc_over_phi, M3<T>& n) {
  const T pw = dot(p, w);
  V3<T> q;
  for (int i = 0; i < 3; ++i) q[i] = dc_over_phi * (pw * p[i] - phi2 * w[i]) - c * w[i];
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) n.a[i][k] = p[i] * q[k];
  for (int i = 0; i < 3; ++i) n.a[i][i] += c * pw;
  add_skew(n, cross(p, w), c);
}

// ---- the element kernel ------------------------------------------------------------------
template <class T>
struct ElementInput {
  V3<T> x0, x1;
  T q0[4], q1[4];  // (w, x, y, z)
  T l;
  V3<T> cg, ck, rg, rk;  // c_gamma, c_kappa, rest_gamma, rest_kappa
};

// Quantities shared by the strain evaluation and the derivatives.
template <class T>
struct Kinematics {
  T q0[4], q1[4];  // q1 sign-aligned with q0, (w, x, y, z)
  T rw;            // relative quaternion r = q0^* q1 = (rw, rv), rw >= 0
  V3<T> rv;
  V3<T> psi;       // relative rotation vector, log(r)
  T s[4];          // q0 + q1 (unnormalised midpoint quaternion), (w, x, y, z)
  T ss;            // |s|^2
  M3<T> rm;        // midpoint rotation matrix
  V3<T> d;         // x1 - x0
  V3<T> b;         // R_m^T d
};

template <class T>
ENDOARCH_INLINE bool kinematics(const ElementInput<T>& in, Kinematics<T>& k) {
  const T sg = sign_of(in.q0[0] * in.q1[0] + (in.q0[1] * in.q1[1] + in.q0[2] * in.q1[2] + in.q0[3] * in.q1[3]));
  for (int i = 0; i < 4; ++i) {
    k.q0[i] = in.q0[i];
    k.q1[i] = sg * in.q1[i];
  }
  // r = q0^* (x) q1
  const V3<T> v0 = {{k.q0[1], k.q0[2], k.q0[3]}}, v1 = {{k.q1[1], k.q1[2], k.q1[3]}};
  const T w0 = k.q0[0], w1 = k.q1[0];
  k.rw = w0 * w1 + dot(v0, v1);
  const V3<T> c01 = cross(v0, v1);
  for (int i = 0; i < 3; ++i) k.rv[i] = w0 * v1[i] - w1 * v0[i] - c01[i];
  T lf;
  if (!log_factor(k.rw, dot(k.rv, k.rv), lf)) return false;
  for (int i = 0; i < 3; ++i) k.psi[i] = lf * k.rv[i];
  for (int i = 0; i < 4; ++i) k.s[i] = k.q0[i] + k.q1[i];
  k.ss = k.s[0] * k.s[0] + k.s[1] * k.s[1] + k.s[2] * k.s[2] + k.s[3] * k.s[3];
  // Rotation matrix of s / |s| without the square root: R = I + (2 / |s|^2) (w [v]x + [v]x^2).
  const T f = 2.0 / k.ss;
  const T w = k.s[0], x = k.s[1], y = k.s[2], z = k.s[3];
  const T tx = f * x, ty = f * y, tz = f * z;
  const T twx = tx * w, twy = ty * w, twz = tz * w;
  const T txx = tx * x, txy = ty * x, txz = tz * x;
  const T tyy = ty * y, tyz = tz * y, tzz = tz * z;
  k.rm.a[0][0] = 1.0 - (tyy + tzz); k.rm.a[0][1] = txy - twz;         k.rm.a[0][2] = txz + twy;
  k.rm.a[1][0] = txy + twz;         k.rm.a[1][1] = 1.0 - (txx + tzz); k.rm.a[1][2] = tyz - twx;
  k.rm.a[2][0] = txz - twy;         k.rm.a[2][1] = tyz + twx;         k.rm.a[2][2] = 1.0 - (txx + tyy);
  for (int i = 0; i < 3; ++i) k.d[i] = in.x1[i] - in.x0[i];
  k.b = matvec_t(k.rm, k.d);
  return true;
}

// Strains, stress resultants and energy. b / l and psi / l (no multiplication by 1 / l), so that
// the rest state has zero strain to the last bit.
template <class T>
struct Strains {
  V3<T> gamma, kappa, n, m;
  T energy;
};
template <class T>
ENDOARCH_INLINE void strains(const ElementInput<T>& in, const Kinematics<T>& k, Strains<T>& s) {
  for (int i = 0; i < 3; ++i) {
    s.gamma[i] = k.b[i] / in.l - (i == 0 ? 1.0 : 0.0) - in.rg[i];
    s.kappa[i] = k.psi[i] / in.l - in.rk[i];
    s.n[i] = in.cg[i] * s.gamma[i];
    s.m[i] = in.ck[i] * s.kappa[i];
  }
  s.energy = 0.5 * in.l * (dot(s.gamma, s.n) + dot(s.kappa, s.m));
}

// Energy, gradient, chord and (if with_hessian) the Hessian into `out`: an ElementSingle for one
// element (T = double), an ElementBatch<N> for N (T a vector of N lanes), both through accessors
// (h(i, j), b(i), rm(i, j), db(i, j)) that name the entries.
template <class T, class Out>
ENDOARCH_INLINE bool element_kernel(const ElementInput<T>& in, bool with_hessian, Out& out) {
  Kinematics<T> k;
  if (!kinematics(in, k)) return false;
  Strains<T> st;
  strains(in, k, st);
  const V3<T>& n = st.n;
  const V3<T>& m = st.m;
  store(out.energy, st.energy);
  const T inv_l = 1.0 / in.l;

  // Body angular variation of the midpoint frame. With n = s/|s| and delta s = q_k (x) (0,
  // theta_k) / 2, delta R_m = R_m [delta omega]x with delta omega = 2 vec(s^* (x) delta s) / |s|^2
  // = Omega_k theta_k, Omega_k = (a_k I + [e_k]x) / |s|^2 where s^* (x) q_k = (a_k, e_k):
  // a_k = s . q_k, e_1 = -e_0 = vec(q0^* (x) q1) = rv. (Omega_0 + Omega_1 = I.)
  const T inv_ss = 1.0 / k.ss;
  // Only Omega_1 is formed; Omega_0 = I - Omega_1 is used through differences.
  const T q1sq = k.q1[0] * k.q1[0] + (k.q1[1] * k.q1[1] + k.q1[2] * k.q1[2] + k.q1[3] * k.q1[3]);
  const T a1 = (q1sq + k.rw) * inv_ss;
  V3<T> e1;
  for (int i = 0; i < 3; ++i) e1[i] = k.rv[i] * inv_ss;
  // d b / d theta_k = [b]x Omega_k (delta b = -[delta omega]x b), d b / d a_1 = -d b / d a_0 = R_m^T.
  M3<T> bx, db1;
  skew_of(k.b, bx);
  mul_aie(bx, a1, e1, db1);
  // d psi / d theta = [-J_l^{-1}, J_r^{-1}] = [-J_r^{-T}, J_r^{-1}]
  T c, dc_over_phi;
  const T phi2 = dot(k.psi, k.psi);
  jinv_coefficients(phi2, c, dc_over_phi);
  M3<T> jr;
  jr_inverse(k.psi, phi2, c, jr);

  const V3<T> rn = matvec(k.rm, n);
  const V3<T> nb = cross(n, k.b);  // = [b]x^T n
  const V3<T> o1nb = matvec_t(M3<T>{{{a1, -e1[2], e1[1]}, {e1[2], a1, -e1[0]}, {-e1[1], e1[0], a1}}}, nb);
  const V3<T> jm = matvec(jr, m), jtm = matvec_t(jr, m);
  for (int i = 0; i < 3; ++i) {
    store(out.gradient[i], -rn[i]);
    store(out.gradient[3 + i], (nb[i] - o1nb[i]) - jm[i]);
    store(out.gradient[6 + i], rn[i]);
    store(out.gradient[9 + i], o1nb[i] + jtm[i]);
    store(out.b(i), k.b[i]);
    for (int j = 0; j < 3; ++j) {
      store(out.rm(i, j), k.rm.a[i][j]);
      store(out.db(i, j), bx.a[i][j] - db1.a[i][j]);  // Omega_0 = I - Omega_1
      store(out.db(i, 3 + j), db1.a[i][j]);
    }
  }
  if (!with_hessian) return true;

  const T cg[3] = {in.cg[0] * inv_l, in.cg[1] * inv_l, in.cg[2] * inv_l};
  const T ck[3] = {in.ck[0] * inv_l, in.ck[1] * inv_l, in.ck[2] * inv_l};
  // Material part: (1/l) (B_g^T C_g B_g + B_k^T C_k B_k) with B_g = [-R_m^T, [b]x Omega_0, R_m^T,
  // [b]x Omega_1] and B_k = [0, -J_r^{-T}, 0, J_r^{-1}].
  // (a) position-position: Y = R_m C_g R_m^T / l.
  M3<T> rc, yrr;
  scale_cols(k.rm, cg, rc);
  mul_nt(rc, k.rm, yrr);
  // (b) position-rotation, with the geometric part d/dtheta (R_m n) = -R_m [n]x Omega_k:
  // d^2 U / d a_1 d theta_k = R_m (C_g [b]x / l - [n]x) Omega_k.
  M3<T> kx, rk, hat0, hat1;
  scale_rows(cg, bx, kx);
  add_skew(kx, n, splat<T>(-1.0));
  mul(k.rm, kx, rk);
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
  M3<T> wm, wo1, o1w, h00, h01, h11, t;
  // Q = [b]x^T C_g [b]x / l = sum_r cg_r row_r([b]x)^T row_r([b]x), written out
  const V3<T>& bb = k.b;
  wm.a[0][0] = cg[1] * bb[2] * bb[2] + cg[2] * bb[1] * bb[1];
  wm.a[1][1] = cg[0] * bb[2] * bb[2] + cg[2] * bb[0] * bb[0];
  wm.a[2][2] = cg[0] * bb[1] * bb[1] + cg[1] * bb[0] * bb[0];
  wm.a[0][1] = wm.a[1][0] = -cg[2] * bb[0] * bb[1];
  wm.a[0][2] = wm.a[2][0] = -cg[1] * bb[0] * bb[2];
  wm.a[1][2] = wm.a[2][1] = -cg[0] * bb[1] * bb[2];
  const T fb = dot(n, k.b);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) wm.a[i][j] += n[i] * k.b[j];
    wm.a[i][i] -= fb;
  }
  mul_aie(wm, a1, e1, wo1);
  mul_aie_t(a1, e1, wm, o1w);
  mul_aie_t(a1, e1, wo1, h11);
  {
    const T h2 = 0.5 * inv_ss;
    const V3<T>& tv = nb;    // t = n x b
    const V3<T>& u1 = o1nb;  // Omega_1^T t
    V3<T> u0, rvs, th, rh;   // Omega_0^T t, ...
    for (int i = 0; i < 3; ++i) {
      u0[i] = tv[i] - u1[i];
      rvs[i] = k.rv[i] * inv_ss;
      th[i] = tv[i] * h2;
      rh[i] = k.rv[i] * h2;
    }
    const T trv = dot(tv, k.rv) * h2;
    const T q0sq = k.q0[0] * k.q0[0] + (k.q0[1] * k.q0[1] + k.q0[2] * k.q0[2] + k.q0[3] * k.q0[3]);
    const T x0 = q0sq * h2, x1 = q1sq * h2, xr = k.rw * h2;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        const T hk = h11.a[i][j];
        const T x01 = th[i] * k.rv[j] + rh[i] * tv[j];
        h01.a[i][j] = wo1.a[i][j] - hk + x01 - rvs[i] * u1[j];
        h00.a[i][j] = wm.a[i][j] - wo1.a[i][j] - o1w.a[i][j] + hk - rvs[i] * u0[j];
        h11.a[i][j] = hk + rvs[i] * u1[j];
      }
    for (int i = 0; i < 3; ++i) {
      h01.a[i][i] -= trv;
      h00.a[i][i] += trv;
      h11.a[i][i] -= trv;
    }
    // + rw [t]x / (2|s|^2) in X_01, |q_k|^2 [t]x / (2|s|^2) in X_kk
    add_skew(h01, tv, xr);
    add_skew(h00, tv, x0);
    add_skew(h11, tv, x1);
  }
  M3<T> jc, cj;
  scale_cols(jr, ck, jc);
  scale_rows(ck, jr, cj);
  mul_nt(jc, jr, t);
  add(h00, t);
  mul(jc, jr, t);
  sub(h01, t);
  mul_tn(jr, cj, t);
  add(h11, t);

  // Geometric part of the twist/bending term: m . d^2 psi = sym(dpsi^T [M(-psi, m), M(psi, m)])
  // with w^T DJ_r^{-1}(p)[u] v = u^T M(p, w) v; M(+-psi, m) = -[m]x / 2 +- N.
  {
    M3<T> nn, m0, m1;
    jinv_derivative_odd(k.psi, m, phi2, c, dc_over_phi, nn);
    V3<T> mh;
    for (int i = 0; i < 3; ++i) mh[i] = -0.5 * m[i];
    skew_of(mh, m0);
    m1 = m0;
    sub(m0, nn);
    add(m1, nn);
    M3<T> t00, t11, t01a, t01b;
    mul(jr, m0, t00);     // -J_0^T M_0
    mul_tn(jr, m1, t11);  //  J_1^T M_1
    mul(jr, m1, t01a);    // -J_0^T M_1
    mul_tn(m0, jr, t01b); //  M_0^T J_1
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        h00.a[i][j] -= 0.5 * (t00.a[i][j] + t00.a[j][i]);
        h11.a[i][j] += 0.5 * (t11.a[i][j] + t11.a[j][i]);
        h01.a[i][j] += 0.5 * (t01b.a[i][j] - t01a.a[i][j]);
      }
  }

  // Store; the symmetric diagonal blocks from their upper triangles (exact symmetry).
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const T y = i <= j ? yrr.a[i][j] : yrr.a[j][i];
      store(out.h(i, j), y);
      store(out.h(i, j + 6), -y);
      store(out.h(i + 6, j), -y);
      store(out.h(i + 6, j + 6), y);
      store(out.h(i + 3, j + 3), i <= j ? h00.a[i][j] : h00.a[j][i]);
      store(out.h(i + 9, j + 9), i <= j ? h11.a[i][j] : h11.a[j][i]);
      store(out.h(i + 3, j + 9), h01.a[i][j]);
      store(out.h(i + 9, j + 3), h01.a[j][i]);
      // position-rotation coupling: (-R, +R) rows times (theta0, theta1)
      store(out.h(i, j + 3), -hat0.a[i][j]);
      store(out.h(i, j + 9), -hat1.a[i][j]);
      store(out.h(i + 6, j + 3), hat0.a[i][j]);
      store(out.h(i + 6, j + 9), hat1.a[i][j]);
      store(out.h(i + 3, j), -hat0.a[j][i]);
      store(out.h(i + 9, j), -hat1.a[j][i]);
      store(out.h(i + 3, j + 6), hat0.a[j][i]);
      store(out.h(i + 9, j + 6), hat1.a[j][i]);
    }
  return true;
}

// ---- one element -----------------------------------------------------------------------------
ElementInput<double> input_of(const ElementParams& p, const Vec3& x0, const Quat& q0, const Vec3& x1,
                              const Quat& q1) {
  ElementInput<double> in;
  for (int i = 0; i < 3; ++i) {
    in.x0[i] = x0(i);
    in.x1[i] = x1(i);
    in.cg[i] = p.c_gamma(i);
    in.ck[i] = p.c_kappa(i);
    in.rg[i] = p.rest_gamma(i);
    in.rk[i] = p.rest_kappa(i);
  }
  in.q0[0] = q0.w(), in.q0[1] = q0.x(), in.q0[2] = q0.y(), in.q0[3] = q0.z();
  in.q1[0] = q1.w(), in.q1[1] = q1.x(), in.q1[2] = q1.y(), in.q1[3] = q1.z();
  in.l = p.rest_length;
  return in;
}

// The kernel's output for one element. The accessors name the entries: h(i, j) of the 12x12
// Hessian, b(i), rm(i, j), db(i, j) of the chord.
struct ElementSingle {
  double energy;
  double gradient[12];
  double hessian[12][12];
  ElementChord chord;
  double& h(int i, int j) { return hessian[i][j]; }
  double& b(int i) { return chord.b(i); }
  double& rm(int i, int j) { return chord.rm(i, j); }
  double& db(int i, int j) { return chord.db_dtheta(i, j); }
};

Vec3 to_vec3(const V3<double>& v) { return Vec3(v[0], v[1], v[2]); }
V3<double> to_v3(const Vec3& v) { return {{v(0), v(1), v(2)}}; }
Mat3 to_mat3(const M3<double>& m) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = m.a[i][j];
  return r;
}

// ---- batches of 4 or 8 elements -------------------------------------------------------------
// The kernel's output for N elements, lane j of each entry being element e + j, laid out as
// the destinations are in memory: the Hessian as its three 6x6 blocks in column-major order
// (top-left, bottom-right, bottom-left; the top-right is the last one's transpose and not
// stored), the chord as ElementChord (b, then R_m and d b / d theta column-major). Each block
// then reaches its N destinations through 4x4 transposes (put_lanes).
template <int N>
struct alignas(64) ElementBatch {
  double energy[N];
  double gradient[12][N];
  double d0[36][N], d1[36][N], lo[36][N];
  double unused[N];
  double chord[30][N];
  double (&h(int i, int j))[N] {
    if (i < 6 && j < 6) return d0[i + 6 * j];
    if (i >= 6 && j >= 6) return d1[(i - 6) + 6 * (j - 6)];
    if (i >= 6) return lo[(i - 6) + 6 * j];
    return unused;
  }
  double (&b(int i))[N] { return chord[i]; }
  double (&rm(int i, int j))[N] { return chord[3 + i + 3 * j]; }
  double (&db(int i, int j))[N] { return chord[12 + i + 3 * j]; }
};
static_assert(sizeof(ElementChord) == 30 * sizeof(double) && offsetof(ElementChord, rm) == 3 * sizeof(double) &&
                  offsetof(ElementChord, db_dtheta) == 12 * sizeof(double),
              "ElementChord must be 30 contiguous doubles for the batched scatter");

// dst[j][k] = (or +=) src[k][j] for k < count, j < N: the transpose of a (count x N) block into
// N arrays, by 4x4 (and 2x4) transposes of 4-lane vectors.
// kShuffle = false: entry by entry (the x86-64 baseline has no 4-lane shuffles, and GCC lowers
// them through memory there).
template <bool kAdd, int N, bool kShuffle>
ENDOARCH_INLINE void put_lanes(const double (*src)[N], int count, double* const dst[N]) {
  if (!kShuffle) {
    for (int k = 0; k < count; ++k)
      for (int j = 0; j < N; ++j) dst[j][k] = kAdd ? dst[j][k] + src[k][j] : src[k][j];
    return;
  }
  for (int g = 0; g < N; g += 4) {
    double* const* d = dst + g;
    int k = 0;
    for (; k + 4 <= count; k += 4) {
      const v4d a = load4(src[k] + g), b = load4(src[k + 1] + g), c = load4(src[k + 2] + g),
                e = load4(src[k + 3] + g);
      const v4d t0 = ENDOARCH_SHUFFLE(a, b, 0, 4, 2, 6), t1 = ENDOARCH_SHUFFLE(a, b, 1, 5, 3, 7);
      const v4d t2 = ENDOARCH_SHUFFLE(c, e, 0, 4, 2, 6), t3 = ENDOARCH_SHUFFLE(c, e, 1, 5, 3, 7);
      put<kAdd>(d[0] + k, ENDOARCH_SHUFFLE(t0, t2, 0, 1, 4, 5));
      put<kAdd>(d[1] + k, ENDOARCH_SHUFFLE(t1, t3, 0, 1, 4, 5));
      put<kAdd>(d[2] + k, ENDOARCH_SHUFFLE(t0, t2, 2, 3, 6, 7));
      put<kAdd>(d[3] + k, ENDOARCH_SHUFFLE(t1, t3, 2, 3, 6, 7));
    }
    for (; k + 2 <= count; k += 2) {
      const v4d a = load4(src[k] + g), b = load4(src[k + 1] + g);
      const v4d t0 = ENDOARCH_SHUFFLE(a, b, 0, 4, 2, 6), t1 = ENDOARCH_SHUFFLE(a, b, 1, 5, 3, 7);
      put<kAdd>(d[0] + k, half(t0, 0));
      put<kAdd>(d[1] + k, half(t1, 0));
      put<kAdd>(d[2] + k, half(t0, 1));
      put<kAdd>(d[3] + k, half(t1, 1));
    }
    for (; k < count; ++k)
      for (int j = 0; j < 4; ++j) d[j][k] = kAdd ? d[j][k] + src[k][g + j] : src[k][g + j];
  }
}

// The N elements' inputs, lane j from element j (params[j]) between nodes j and j + 1.
template <class V>
ENDOARCH_INLINE void gather_input(const ElementParams* const* p, const Vec3* x, const Quat* q,
                                  ElementInput<V>& in) {
  for (int i = 0; i < 3; ++i) {
    in.x0[i] = make_lanes<V>([&](int j) { return x[j](i); });
    in.x1[i] = make_lanes<V>([&](int j) { return x[j + 1](i); });
    in.cg[i] = make_lanes<V>([&](int j) { return p[j]->c_gamma(i); });
    in.ck[i] = make_lanes<V>([&](int j) { return p[j]->c_kappa(i); });
    in.rg[i] = make_lanes<V>([&](int j) { return p[j]->rest_gamma(i); });
    in.rk[i] = make_lanes<V>([&](int j) { return p[j]->rest_kappa(i); });
  }
  // (w, x, y, z); Eigen stores (x, y, z, w)
  for (int i = 0; i < 4; ++i) {
    const int c = i == 0 ? 3 : i - 1;
    in.q0[i] = make_lanes<V>([&](int j) { return q[j].coeffs()(c); });
    in.q1[i] = make_lanes<V>([&](int j) { return q[j + 1].coeffs()(c); });
  }
  in.l = make_lanes<V>([&](int j) { return p[j]->rest_length; });
}

template <class V>
ENDOARCH_INLINE bool energy_body(const ElementParams* const* p, const Vec3* x, const Quat* q, double* energy) {
  ElementInput<V> in;
  gather_input(p, x, q, in);
  Kinematics<V> k;
  if (!kinematics(in, k)) return false;
  Strains<V> st;
  strains(in, k, st);
  std::memcpy(energy, &st.energy, sizeof st.energy);
  return true;
}

template <class V, bool kShuffle>
ENDOARCH_INLINE bool batch_body(const ElementParams* const* p, const Vec3* x, const Quat* q, Vec6* gradient,
                                Mat6* diag, Mat6* lower, ElementChord* chord, double* energy) {
  constexpr int N = lane_count<V>;
  ElementInput<V> in;
  gather_input(p, x, q, in);
  ElementBatch<N> out;
  if (!element_kernel(in, diag != nullptr, out)) return false;
  if (energy) std::memcpy(energy, out.energy, sizeof out.energy);
  double* g0[N];
  double* g1[N];
  double* c[N];
  for (int j = 0; j < N; ++j) {
    g0[j] = gradient[j].data();
    g1[j] = gradient[j + 1].data();
    c[j] = chord[j].b.data();
  }
  // each element's node-(e+1) part is written first, then the next element's part added, as a
  // loop over the elements one by one does
  put_lanes<false, N, kShuffle>(out.gradient + 6, 6, g1);
  put_lanes<true, N, kShuffle>(out.gradient, 6, g0);
  put_lanes<false, N, kShuffle>(out.chord, 30, c);
  if (diag) {
    double* h0[N];
    double* h1[N];
    double* hl[N];
    for (int j = 0; j < N; ++j) {
      h0[j] = diag[j].data();
      h1[j] = diag[j + 1].data();
      hl[j] = lower[j].data();
    }
    put_lanes<false, N, kShuffle>(out.d1, 36, h1);
    put_lanes<true, N, kShuffle>(out.d0, 36, h0);
    put_lanes<false, N, kShuffle>(out.lo, 36, hl);
  }
  return true;
}

// One clone per instruction set: AVX-512 takes 8 elements, AVX and the baseline 4.
#define ENDOARCH_ELEMENT_CLONES(ATTR, SUFFIX, V, SHUFFLE)                                                      \
  ATTR bool batch_##SUFFIX(const ElementParams* const* p, const Vec3* x, const Quat* q, Vec6* gradient, \
                           Mat6* diag, Mat6* lower, ElementChord* chord, double* energy) {              \
    return batch_body<V, SHUFFLE>(p, x, q, gradient, diag, lower, chord, energy);                              \
  }                                                                                                     \
  ATTR bool energy_##SUFFIX(const ElementParams* const* p, const Vec3* x, const Quat* q, double* energy) { \
    return energy_body<V>(p, x, q, energy);                                                             \
  }
#if ENDOARCH_AVX_DISPATCH
ENDOARCH_ELEMENT_CLONES(ENDOARCH_AVX512, avx512, v8d, true)
ENDOARCH_ELEMENT_CLONES(ENDOARCH_AVX, avx, v4d, true)
#endif
ENDOARCH_ELEMENT_CLONES(, baseline, v4d, false)
#undef ENDOARCH_ELEMENT_CLONES

}  // namespace

Vec3 log_quat(const Quat& qin) {
  // q and -q are the same rotation: take w >= 0 so that the angle lies in [0, pi].
  const double sign = qin.w() < 0.0 ? -1.0 : 1.0;
  const Vec3 v = sign * qin.vec();
  double k;
  log_factor(sign * qin.w(), v.squaredNorm(), k);
  return k * v;
}

Quat exp_quat(const Vec3& theta) {
  // Below 0.1 rad (the Newton steps and substep increments, nearly always) the series of
  // cos(a/2) and sin(a/2)/a to a^8 instead of sqrt, sin and cos: the first omitted term is below
  // 1e-19 relative.
  const double a2 = theta.squaredNorm();
  if (a2 < 1e-2) {
    const double c = 1.0 - a2 / 8.0 * (1.0 - a2 / 48.0 * (1.0 - a2 / 120.0 * (1.0 - a2 / 224.0)));
    const double s = 0.5 * (1.0 - a2 / 24.0 * (1.0 - a2 / 80.0 * (1.0 - a2 / 168.0 * (1.0 - a2 / 288.0))));
    return Quat(c, s * theta.x(), s * theta.y(), s * theta.z());
  }
  const double angle = std::sqrt(a2);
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
  jinv_coefficients(phi2, c, dc);
  M3<double> j;
  jr_inverse(to_v3(psi), phi2, c, j);
  return to_mat3(j);
}

Mat3 right_jacobian_inverse_derivative(const Vec3& p, const Vec3& w) {
  double c, dc_over_phi;
  const double phi2 = p.squaredNorm();
  jinv_coefficients(phi2, c, dc_over_phi);
  M3<double> n;
  jinv_derivative_odd(to_v3(p), to_v3(w), phi2, c, dc_over_phi, n);
  Mat3 m = to_mat3(n);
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
  const ElementInput<double> in = input_of(p, x0, q0, x1, q1);
  Kinematics<double> k;
  kinematics(in, k);
  Strains<double> s;
  strains(in, k, s);
  out.gamma = to_vec3(s.gamma);
  out.kappa = to_vec3(s.kappa);
  out.force = to_vec3(s.n);
  out.moment = to_vec3(s.m);
  out.mid_frame = Quat(k.s[0], k.s[1], k.s[2], k.s[3]).normalized();
  out.energy = s.energy;
}

void set_rest_strains(ElementParams& element, const Vec3& x0, const Quat& q0, const Vec3& x1,
                      const Quat& q1) {
  const ElementInput<double> in = input_of(element, x0, q0, x1, q1);
  Kinematics<double> k;
  kinematics(in, k);
  for (int i = 0; i < 3; ++i) {
    element.rest_gamma(i) = k.b[i] / element.rest_length - (i == 0 ? 1.0 : 0.0);
    element.rest_kappa(i) = k.psi[i] / element.rest_length;
  }
}

double element_energy_gradient_hessian(const ElementParams& p, const Vec3& x0, const Quat& q0,
                                       const Vec3& x1, const Quat& q1, Vec12& gradient,
                                       Mat12* hessian, ElementChord* chord) {
  ElementSingle out;
  element_kernel(input_of(p, x0, q0, x1, q1), hessian != nullptr, out);
  for (int i = 0; i < 12; ++i) gradient(i) = out.gradient[i];
  if (chord) *chord = out.chord;
  if (hessian)
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) (*hessian)(i, j) = out.hessian[i][j];
  return out.energy;
}

int element_batch_size() {
#if ENDOARCH_AVX_DISPATCH
  if (cpu_has_avx512()) return 8;
#endif
  return 4;
}

bool element_accumulate_batch(int count, const ElementParams* const* params, const Vec3* x, const Quat* q,
                              Vec6* gradient, Mat6* diag, Mat6* lower, ElementChord* chord, double* energy) {
#if ENDOARCH_AVX_DISPATCH
  if (count == 8 && cpu_has_avx512()) return batch_avx512(params, x, q, gradient, diag, lower, chord, energy);
  if (count == 4 && cpu_has_avx()) return batch_avx(params, x, q, gradient, diag, lower, chord, energy);
#endif
  if (count == 4) return batch_baseline(params, x, q, gradient, diag, lower, chord, energy);
  throw std::invalid_argument("element_accumulate_batch: count must be 4 or element_batch_size()");
}

bool element_energy_batch(int count, const ElementParams* const* params, const Vec3* x, const Quat* q,
                          double* energy) {
#if ENDOARCH_AVX_DISPATCH
  if (count == 8 && cpu_has_avx512()) return energy_avx512(params, x, q, energy);
  if (count == 4 && cpu_has_avx()) return energy_avx(params, x, q, energy);
#endif
  if (count == 4) return energy_baseline(params, x, q, energy);
  throw std::invalid_argument("element_energy_batch: count must be 4 or element_batch_size()");
}

}  // namespace endoarch
