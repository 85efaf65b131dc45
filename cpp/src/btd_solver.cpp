#include "endoarch/btd_solver.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstring>

#include "simd.hpp"



namespace endoarch {

void BlockTridiagonal::resize(int num_blocks) {
  diag.assign(num_blocks, Mat6::Zero());
  lower.assign(num_blocks, Mat6::Zero());
}

void BlockTridiagonal::multiply(const std::vector<Vec6>& x, std::vector<Vec6>& y) const {
  const int n = size();
  for (int i = 0; i < n; ++i) {
    Vec6 acc = diag[i] * x[i];
    if (i > 0) acc += lower[i] * x[i - 1];
    if (i + 1 < n) acc += lower[i + 1].transpose() * x[i + 1];
    y[i] = acc;
  }
}

namespace {

// Inverse of a symmetric 3x3 matrix (row-major array, upper triangle read) by L D L^T, with its
// pivots: the matrix is positive definite iff all three are positive. Pivots are far more
// robust than Sylvester's determinants for the badly scaled blocks of a slender rod. The inverse
// L^{-T} D^{-1} L^{-1} is written out entry by entry (symmetric, full array). T is double, or
// v2d for two independent matrices at once (the two ends of the twisted factorisation).
template <class T>
ENDOARCH_INLINE void ldlt_inverse3(const T m[3][3], T inv[3][3], T* pivots) {
  const T d0 = m[0][0];
  const T i0 = 1.0 / d0;
  const T l10 = m[0][1] * i0, l20 = m[0][2] * i0;
  const T d1 = m[1][1] - l10 * m[0][1];
  const T i1 = 1.0 / d1;
  const T l21 = (m[1][2] - l20 * m[0][1]) * i1;
  const T d2 = m[2][2] - l20 * m[0][2] - l21 * l21 * d1;
  const T i2 = 1.0 / d2;
  // L^{-1} = [[1, 0, 0], [-l10, 1, 0], [m20, -l21, 1]]
  const T m20 = l10 * l21 - l20;
  const T m20i2 = m20 * i2, l21i2 = l21 * i2;
  inv[0][0] = i0 + l10 * l10 * i1 + m20 * m20i2;
  inv[0][1] = inv[1][0] = -l10 * i1 - l21 * m20i2;
  inv[0][2] = inv[2][0] = m20i2;
  inv[1][1] = i1 + l21 * l21i2;
  inv[1][2] = inv[2][1] = -l21i2;
  inv[2][2] = i2;
  pivots[0] = d0;
  pivots[1] = d1;
  pivots[2] = d2;
}

// The inverse of a column-major 6x6 array (upper triangle of a read; full inverse written) and
// its six pivots, by 3x3 blocks [[A, B], [B^T, C]] and the Schur complement S = C - B^T A^{-1} B:
// a 6x6 Cholesky is this same elimination, but its serial chain of square roots and divisions
// costs several times more than these unrolled 3x3 steps.
template <class T>
ENDOARCH_INLINE void ldlt_inverse6(const T* a, T* out, T* pivots) {
  T am[3][3], b[3][3], ai[3][3], aib[3][3], sm[3][3], si[3][3], ur[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      if (i <= j) am[i][j] = a[i + 6 * j];  // ldlt_inverse3 reads the upper triangle only
      b[i][j] = a[i + 6 * (j + 3)];
    }
  ldlt_inverse3(am, ai, pivots);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) aib[i][j] = ai[i][0] * b[0][j] + ai[i][1] * b[1][j] + ai[i][2] * b[2][j];
  for (int i = 0; i < 3; ++i)
    for (int j = i; j < 3; ++j)
      sm[i][j] = a[(i + 3) + 6 * (j + 3)] - (b[0][i] * aib[0][j] + b[1][i] * aib[1][j] + b[2][i] * aib[2][j]);
  ldlt_inverse3(sm, si, pivots + 3);
  // upper right = -A^{-1} B S^{-1}; upper left = A^{-1} - (upper right) (A^{-1} B)^T
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) ur[i][j] = -(aib[i][0] * si[0][j] + aib[i][1] * si[1][j] + aib[i][2] * si[2][j]);
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i <= j; ++i) {
      const T v = ai[i][j] - (ur[i][0] * aib[j][0] + ur[i][1] * aib[j][1] + ur[i][2] * aib[j][2]);
      out[i + 6 * j] = v;
      out[j + 6 * i] = v;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      out[(i + 3) + 6 * j] = ur[j][i];
      out[i + 6 * (j + 3)] = ur[i][j];
      out[(i + 3) + 6 * (j + 3)] = si[i][j];
    }
}

ENDOARCH_INLINE bool positive(const double* pivots) {
  bool ok = true;
  for (int k = 0; k < 6; ++k) ok = ok && pivots[k] > 0.0 && pivots[k] < std::numeric_limits<double>::infinity();
  return ok;
}

// spd_inverse on a column-major 6x6 array; false unless positive definite.
ENDOARCH_INLINE bool spd_inverse6(const double* a, double* out) {
  double pivots[6];
  ldlt_inverse6(a, out, pivots);
  return positive(pivots);
}

// Two at once, lane-wise (the same operations, so each result is spd_inverse6's bit for bit);
// returns -1 if both are positive definite, else 0 (the first failed) or 1 (only the second).
ENDOARCH_INLINE int spd_inverse6_pair(const double* a0, const double* a1, double* out0, double* out1) {
  v2d a[36], out[36], pivots[6];
  for (int j = 0; j < 6; ++j)  // the upper triangle: all that ldlt_inverse6 reads
    for (int i = 0; i <= j; ++i) a[i + 6 * j] = v2d{a0[i + 6 * j], a1[i + 6 * j]};
  ldlt_inverse6(a, out, pivots);
  for (int k = 0; k < 36; ++k) {
    out0[k] = out[k][0];
    out1[k] = out[k][1];
  }
  double p0[6], p1[6];
  for (int k = 0; k < 6; ++k) {
    p0[k] = pivots[k][0];
    p1[k] = pivots[k][1];
  }
  if (!positive(p0)) return 0;
  return positive(p1) ? -1 : 1;
}
}  // namespace

bool spd_inverse(const Mat6& a, Mat6& inverse) {
  if (&a == &inverse) {
    const Mat6 copy = a;
    return spd_inverse6(copy.data(), inverse.data());
  }
  return spd_inverse6(a.data(), inverse.data());
}

namespace {

// One column of a 6x6 block (or a 6-vector): rows 0-3 and 4-5 in a 4- and a 2-lane vector.
struct Col6 {
  v4d t;
  v2d b;
  static ENDOARCH_INLINE Col6 load(const double* p) { return {load4(p), load2(p + 4)}; }
  static ENDOARCH_INLINE void store(double* p, const Col6& c) {
    put<false>(p, c.t);
    put<false>(p + 4, c.b);
  }
};
ENDOARCH_INLINE Col6 operator+(const Col6& x, const Col6& y) { return {x.t + y.t, x.b + y.b}; }
ENDOARCH_INLINE Col6 operator-(const Col6& x, const Col6& y) { return {x.t - y.t, x.b - y.b}; }
ENDOARCH_INLINE Col6 operator*(const Col6& x, double s) { return {x.t * s, x.b * s}; }

// m x for a column-major 6x6 m and x[k * stride], as a balanced sum of the scaled columns: the
// substitutions are a serial chain of these products (x_i needs x_{i-1}), so a short dependency
// chain matters more than the operation count.
ENDOARCH_INLINE Col6 matvec(const double* m, const double* x, int stride = 1) {
  return ((Col6::load(m) * x[0] + Col6::load(m + 6) * x[stride]) +
          (Col6::load(m + 12) * x[2 * stride] + Col6::load(m + 18) * x[3 * stride])) +
         (Col6::load(m + 24) * x[4 * stride] + Col6::load(m + 30) * x[5 * stride]);
}

// The twisted factorisation (see btd_solver.hpp): top_schur is a step of the chain from the top,
// bottom_schur one from the bottom; the Schur complements are symmetric and only their upper
// triangles are formed (all that spd_inverse6 reads). Two chains that overlap make both the
// factorisation and the substitutions faster than one chain (bench/rod_timing.py times both).
// schur = a - l w, upper triangle only (columns 0-1: rows 0-1, 2-3: rows 0-3, 4-5: all)
ENDOARCH_INLINE void schur_upper(const double* a, const double* l, const double* w, double* schur) {
  for (int j = 0; j < 2; ++j) {
    const double* x = w + 6 * j;
    const v2d acc = ((load2(l) * x[0] + load2(l + 6) * x[1]) + (load2(l + 12) * x[2] + load2(l + 18) * x[3])) +
                    (load2(l + 24) * x[4] + load2(l + 30) * x[5]);
    put<false>(schur + 6 * j, load2(a + 6 * j) - acc);
  }
  for (int j = 2; j < 4; ++j) {
    const double* x = w + 6 * j;
    const v4d acc = ((load4(l) * x[0] + load4(l + 6) * x[1]) + (load4(l + 12) * x[2] + load4(l + 18) * x[3])) +
                    (load4(l + 24) * x[4] + load4(l + 30) * x[5]);
    put<false>(schur + 6 * j, load4(a + 6 * j) - acc);
  }
  for (int j = 4; j < 6; ++j) Col6::store(schur + 6 * j, Col6::load(a + 6 * j) - matvec(l, w + 6 * j));
}

// (W's columns take the rows of L_k as strided scalars: no transpose needed on this side.)
ENDOARCH_INLINE void top_schur(int k, const Mat6* a_diag, const Mat6* lower, const Mat6* d_inv, Mat6* w,
                               double* schur) {
  const double* d = d_inv[k - 1].data();
  const double* l = lower[k].data();
  const double* ad = a_diag[k].data();
  double* wk = w[k].data();
  for (int j = 0; j < 6; ++j) Col6::store(wk + 6 * j, matvec(d, l + j, 6));
  schur_upper(ad, l, wk, schur);
}
ENDOARCH_INLINE void bottom_schur(int k, const Mat6* a_diag, const Mat6* lower, const Mat6* lower_t,
                                  const Mat6* d_inv, Mat6* w, double* schur) {
  const double* e = d_inv[k + 1].data();
  const double* lt = lower_t[k + 1].data();
  const double* l = lower[k + 1].data();
  const double* ad = a_diag[k].data();
  double* u = w[k + 1].data();
  for (int j = 0; j < 6; ++j) Col6::store(u + 6 * j, matvec(e, l + 6 * j));
  schur_upper(ad, lt, u, schur);
}

// lower_t[k] = lower[k]^T for k in [begin, end)
void transpose_lower(int begin, int end, const Mat6* lower, Mat6* lower_t) {
  for (int k = std::max(begin, 1); k < end; ++k) {
    const double* l = lower[k].data();
    double* lt = lower_t[k].data();
    for (int j = 0; j < 6; ++j)
      for (int i = 0; i < 6; ++i) lt[i + 6 * j] = l[j + 6 * i];
  }
}

int factor_body(int n, int m, const Mat6* a_diag, const Mat6* a_lower, Mat6* d_inv, Mat6* w,
                                Mat6* lower, Mat6* lower_t, Mat6* diag) {
  for (int k = 1; k < n; ++k) lower[k] = a_lower[k];
  transpose_lower(m + 1, n, lower, lower_t);  // the bottom chain's (the top's are made if refining)
  for (int k = 0; k < n; ++k) diag[k] = a_diag[k];
  alignas(32) double top[36] = {}, bottom[36] = {};  // upper triangles used (lower ones stay as set)
  for (int k = 0; k < m; ++k) {
    const int j = n - 1 - k;
    if (k == 0)
      std::memcpy(top, a_diag[0].data(), sizeof top);
    else
      top_schur(k, a_diag, lower, d_inv, w, top);
    if (j > m) {
      if (j == n - 1)
        std::memcpy(bottom, a_diag[n - 1].data(), sizeof bottom);
      else
        bottom_schur(j, a_diag, lower, lower_t, d_inv, w, bottom);
    }
    if (j > m) {
      const int failed = spd_inverse6_pair(top, bottom, d_inv[k].data(), d_inv[j].data());
      if (failed >= 0) return failed == 0 ? k : j;
    } else if (!spd_inverse6(top, d_inv[k].data())) {
      return k;
    }
  }
  // the meeting block: both Schur updates
  if (m > 0)
    top_schur(m, a_diag, lower, d_inv, w, top);
  else
    std::memcpy(top, a_diag[m].data(), sizeof top);
  if (m + 1 < n) {
    bottom_schur(m, a_diag, lower, lower_t, d_inv, w, bottom);
    const double* ad = a_diag[m].data();
    for (int j = 0; j < 6; ++j) Col6::store(top + 6 * j, Col6::load(top + 6 * j) - (Col6::load(ad + 6 * j) - Col6::load(bottom + 6 * j)));
  }
  if (!spd_inverse6(top, d_inv[m].data())) return m;
  return -1;
}

void substitute_body(int n, int m, const Mat6* d_inv, const Mat6* lower, const Mat6* lower_t,
                                     const Mat6* w, Vec6* x) {
  // forward from both ends: y_k = D_k^{-1} (b_k - L_k y_{k-1}), z_k = E_k^{-1} (b_k - L_{k+1}^T z_{k+1})
  alignas(32) double r[6], q[6];
  for (int k = 0; k < m; ++k) {
    const int j = n - 1 - k;
    if (k == 0)
      std::memcpy(r, x[0].data(), sizeof r);
    else
      Col6::store(r, Col6::load(x[k].data()) - matvec(lower[k].data(), x[k - 1].data()));
    if (j > m) {
      if (j == n - 1)
        std::memcpy(q, x[j].data(), sizeof q);
      else
        Col6::store(q, Col6::load(x[j].data()) - matvec(lower_t[j + 1].data(), x[j + 1].data()));
    }
    Col6::store(x[k].data(), matvec(d_inv[k].data(), r));
    if (j > m) Col6::store(x[j].data(), matvec(d_inv[j].data(), q));
  }
  // the meeting block
  Col6 rm = Col6::load(x[m].data());
  if (m > 0) rm = rm - matvec(lower[m].data(), x[m - 1].data());
  if (m + 1 < n) rm = rm - matvec(lower_t[m + 1].data(), x[m + 1].data());
  Col6::store(r, rm);
  Col6::store(x[m].data(), matvec(d_inv[m].data(), r));
  // backward, outwards: x_k = y_k - W_{k+1} x_{k+1} above m, x_k = z_k - U_k x_{k-1} below
  for (int k = 1; m - k >= 0 || m + k < n; ++k) {
    const int i = m - k, j = m + k;
    if (i >= 0) Col6::store(x[i].data(), Col6::load(x[i].data()) - matvec(w[i + 1].data(), x[i + 1].data()));
    if (j < n) Col6::store(x[j].data(), Col6::load(x[j].data()) - matvec(w[j].data(), x[j - 1].data()));
  }
}

// residual = b - A x (independent rows: no chain)
void residual_body(int n, const Mat6* diag, const Mat6* lower, const Mat6* lower_t,
                                   const Vec6* b, const Vec6* x, Vec6* residual) {
  for (int i = 0; i < n; ++i) {
    Col6 ax = matvec(diag[i].data(), x[i].data());
    if (i > 0) ax = ax + matvec(lower[i].data(), x[i - 1].data());
    if (i + 1 < n) ax = ax + matvec(lower_t[i + 1].data(), x[i + 1].data());
    Col6::store(residual[i].data(), Col6::load(b[i].data()) - ax);
  }
}


}  // namespace

void BlockTridiagonalLDLT::resize(int num_blocks) {
  d_inv_.assign(num_blocks, Mat6::Zero());
  w_.assign(num_blocks, Mat6::Zero());
  lower_.assign(num_blocks, Mat6::Zero());
  lower_t_.assign(num_blocks, Mat6::Zero());
  diag_.assign(num_blocks, Mat6::Zero());
  rhs_.assign(num_blocks, Vec6::Zero());
  residual_.assign(num_blocks, Vec6::Zero());
}

bool BlockTridiagonalLDLT::factor(const BlockTridiagonal& a) {
  const int n = a.size();
  if (static_cast<int>(d_inv_.size()) != n) resize(n);
  failed_block_ = -1;
  if (n == 0) return true;
  meet_ = n / 2;
  top_transposed_ = false;
  failed_block_ = factor_body(n, meet_, a.diag.data(), a.lower.data(), d_inv_.data(), w_.data(), lower_.data(),
                         lower_t_.data(), diag_.data());
  return failed_block_ < 0;
}

void BlockTridiagonalLDLT::substitute(std::vector<Vec6>& x) const {
  const int n = static_cast<int>(d_inv_.size());
  if (n == 0) return;
  substitute_body(n, meet_, d_inv_.data(), lower_.data(), lower_t_.data(), w_.data(), x.data());
}

void BlockTridiagonalLDLT::solve(const std::vector<Vec6>& b, std::vector<Vec6>& x, bool refine) {
  const int n = static_cast<int>(d_inv_.size());
  for (int i = 0; i < n; ++i) rhs_[i] = b[i];
  for (int i = 0; i < n; ++i) x[i] = rhs_[i];
  substitute(x);
  if (!refine) return;
  if (!top_transposed_) {  // the refinement's products need A_{k-1,k} above the meeting block too
    transpose_lower(1, meet_ + 1, lower_.data(), lower_t_.data());
    top_transposed_ = true;
  }
  residual_body(n, diag_.data(), lower_.data(), lower_t_.data(), rhs_.data(), x.data(), residual_.data());
  substitute(residual_);
  for (int i = 0; i < n; ++i) x[i] += residual_[i];
}

}  // namespace endoarch
