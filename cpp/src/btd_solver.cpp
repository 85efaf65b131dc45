#include "endoarch/btd_solver.hpp"

#include <cmath>

namespace endoarch {

void BlockTridiagonal::resize(int num_blocks) {
  diag.assign(num_blocks, Mat6::Zero());
  lower.assign(num_blocks, Mat6::Zero());
}

void BlockTridiagonal::set_zero() {
  for (auto& b : diag) b.setZero();
  for (auto& b : lower) b.setZero();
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
// m x as a balanced sum of the scaled columns: the substitutions are a serial chain of these
// products (x_i needs x_{i-1}), so a short dependency chain matters more than the operation count.
inline Vec6 matvec(const Mat6& m, const Vec6& x) {
  return ((m.col(0) * x(0) + m.col(1) * x(1)) + (m.col(2) * x(2) + m.col(3) * x(3))) +
         (m.col(4) * x(4) + m.col(5) * x(5));
}

// Inverse of a symmetric 3x3 matrix (row-major array, upper triangle read) by L D L^T; false
// unless every pivot is positive (the matrix is positive definite). Pivots are far more robust
// than Sylvester's determinants for the badly scaled blocks of a slender rod. The inverse
// L^{-T} D^{-1} L^{-1} is written out entry by entry (symmetric, full array).
inline bool spd_inverse3(const double m[3][3], double inv[3][3]) {
  const double d0 = m[0][0];
  if (!(d0 > 0.0)) return false;
  const double i0 = 1.0 / d0;
  const double l10 = m[0][1] * i0, l20 = m[0][2] * i0;
  const double d1 = m[1][1] - l10 * m[0][1];
  if (!(d1 > 0.0)) return false;
  const double i1 = 1.0 / d1;
  const double l21 = (m[1][2] - l20 * m[0][1]) * i1;
  const double d2 = m[2][2] - l20 * m[0][2] - l21 * l21 * d1;
  if (!(d2 > 0.0) || !std::isfinite(d2)) return false;
  const double i2 = 1.0 / d2;
  // L^{-1} = [[1, 0, 0], [-l10, 1, 0], [m20, -l21, 1]]
  const double m20 = l10 * l21 - l20;
  const double m20i2 = m20 * i2, l21i2 = l21 * i2;
  inv[0][0] = i0 + l10 * l10 * i1 + m20 * m20i2;
  inv[0][1] = inv[1][0] = -l10 * i1 - l21 * m20i2;
  inv[0][2] = inv[2][0] = m20i2;
  inv[1][1] = i1 + l21 * l21i2;
  inv[1][2] = inv[2][1] = -l21i2;
  inv[2][2] = i2;
  return true;
}

// spd_inverse on a column-major 6x6 array (upper triangle of a read; full inverse written).
inline bool spd_inverse6(const double* a, double* out) {
  // By 3x3 blocks [[A, B], [B^T, C]] and the Schur complement S = C - B^T A^{-1} B: a 6x6
  // Cholesky is this same elimination, but its serial chain of square roots and divisions costs
  // several times more than these unrolled 3x3 steps.
  double am[3][3], b[3][3], ai[3][3], aib[3][3], sm[3][3], si[3][3], ur[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      am[i][j] = a[i + 6 * j];
      b[i][j] = a[i + 6 * (j + 3)];
    }
  if (!spd_inverse3(am, ai)) return false;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) aib[i][j] = ai[i][0] * b[0][j] + ai[i][1] * b[1][j] + ai[i][2] * b[2][j];
  for (int i = 0; i < 3; ++i)
    for (int j = i; j < 3; ++j)
      sm[i][j] = a[(i + 3) + 6 * (j + 3)] - (b[0][i] * aib[0][j] + b[1][i] * aib[1][j] + b[2][i] * aib[2][j]);
  if (!spd_inverse3(sm, si)) return false;
  // upper right = -A^{-1} B S^{-1}; upper left = A^{-1} - (upper right) (A^{-1} B)^T
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) ur[i][j] = -(aib[i][0] * si[0][j] + aib[i][1] * si[1][j] + aib[i][2] * si[2][j]);
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i <= j; ++i) {
      const double v = ai[i][j] - (ur[i][0] * aib[j][0] + ur[i][1] * aib[j][1] + ur[i][2] * aib[j][2]);
      out[i + 6 * j] = v;
      out[j + 6 * i] = v;
    }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      out[i + 6 * (j + 3)] = ur[i][j];
      out[(j + 3) + 6 * i] = ur[i][j];
      out[(i + 3) + 6 * (j + 3)] = si[i][j];
    }
  return true;
}
}  // namespace

bool spd_inverse(const Mat6& a, Mat6& inverse) {
  if (&a == &inverse) {
    const Mat6 copy = a;
    return spd_inverse6(copy.data(), inverse.data());
  }
  return spd_inverse6(a.data(), inverse.data());
}

void BlockTridiagonalLDLT::resize(int num_blocks) {
  d_inv_.assign(num_blocks, Mat6::Zero());
  w_.assign(num_blocks, Mat6::Zero());
  lower_.assign(num_blocks, Mat6::Zero());
  diag_.assign(num_blocks, Mat6::Zero());
  rhs_.assign(num_blocks, Vec6::Zero());
  residual_.assign(num_blocks, Vec6::Zero());
}

bool BlockTridiagonalLDLT::factor(const BlockTridiagonal& a) {
  const int n = a.size();
  if (static_cast<int>(d_inv_.size()) != n) resize(n);
  failed_block_ = -1;
  if (n == 0) return true;
  Mat6 schur = a.diag[0];
  for (int i = 0; i < n; ++i) {
    if (i > 0) {
      // W_i = D_{i-1}^{-1} A_{i-1,i} = D_{i-1}^{-1} lower[i]^T
      const Mat6& l = a.lower[i];
      Mat6& w = w_[i];
      const Mat6& d = d_inv_[i - 1];
      for (int j = 0; j < 6; ++j) w.col(j) = matvec(d, l.row(j).transpose());
      lower_[i] = l;
      // D_i = A_ii - lower[i] W_i is symmetric: only its upper triangle is formed (spd_inverse
      // reads no more), by columns of 2, 2, 4, 4, 6, 6 rows.
      const Mat6& ad = a.diag[i];
      schur.col(0).head<2>() = ad.col(0).head<2>() - l.topRows<2>() * w.col(0);
      schur.col(1).head<2>() = ad.col(1).head<2>() - l.topRows<2>() * w.col(1);
      schur.col(2).head<4>() = ad.col(2).head<4>() - l.topRows<4>() * w.col(2);
      schur.col(3).head<4>() = ad.col(3).head<4>() - l.topRows<4>() * w.col(3);
      schur.col(4) = ad.col(4) - matvec(l, w.col(4));
      schur.col(5) = ad.col(5) - matvec(l, w.col(5));
    }
    diag_[i] = a.diag[i];
    if (!spd_inverse6(schur.data(), d_inv_[i].data())) {
      failed_block_ = i;
      return false;
    }
  }
  return true;
}

void BlockTridiagonalLDLT::substitute(std::vector<Vec6>& x) const {
  const int n = static_cast<int>(d_inv_.size());
  if (n == 0) return;
  // forward: y_i = D_i^{-1} (b_i - A_{i,i-1} y_{i-1})
  x[0] = matvec(d_inv_[0], x[0]);
  for (int i = 1; i < n; ++i) {
    const Vec6 r = x[i] - matvec(lower_[i], x[i - 1]);
    x[i] = matvec(d_inv_[i], r);
  }
  // backward: x_i = y_i - W_{i+1} x_{i+1}
  for (int i = n - 2; i >= 0; --i) x[i] -= matvec(w_[i + 1], x[i + 1]);
}

void BlockTridiagonalLDLT::solve(const std::vector<Vec6>& b, std::vector<Vec6>& x) {
  const int n = static_cast<int>(d_inv_.size());
  for (int i = 0; i < n; ++i) rhs_[i] = b[i];
  for (int i = 0; i < n; ++i) x[i] = rhs_[i];
  substitute(x);
  // residual r = b - A x (independent rows: no chain)
  for (int i = 0; i < n; ++i) {
    Vec6 ax = matvec(diag_[i], x[i]);
    if (i > 0) ax += matvec(lower_[i], x[i - 1]);
    if (i + 1 < n) ax.noalias() += lower_[i + 1].transpose() * x[i + 1];
    residual_[i] = rhs_[i] - ax;
  }
  substitute(residual_);
  for (int i = 0; i < n; ++i) x[i] += residual_[i];
}

}  // namespace endoarch
