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
// Inverse of a symmetric 3x3 matrix by L D L^T; false unless every pivot is positive (the
// matrix is positive definite). Pivots are far more robust than Sylvester's determinants for the
// badly scaled blocks of a slender rod.
bool spd_inverse3(const Mat3& m, Mat3& inverse) {
  const double d0 = m(0, 0);
  if (!(d0 > 0.0)) return false;
  const double l10 = m(1, 0) / d0, l20 = m(2, 0) / d0;
  const double d1 = m(1, 1) - l10 * l10 * d0;
  if (!(d1 > 0.0)) return false;
  const double l21 = (m(2, 1) - l20 * l10 * d0) / d1;
  const double d2 = m(2, 2) - l20 * l20 * d0 - l21 * l21 * d1;
  if (!(d2 > 0.0) || !std::isfinite(d2)) return false;
  Mat3 li;  // L^{-1}
  li << 1.0, 0.0, 0.0, -l10, 1.0, 0.0, l10 * l21 - l20, -l21, 1.0;
  inverse.noalias() = li.transpose() * Eigen::Vector3d(1.0 / d0, 1.0 / d1, 1.0 / d2).asDiagonal() * li;
  return true;
}
}  // namespace

bool spd_inverse(const Mat6& a, Mat6& inverse) {
  // By 3x3 blocks [[A, B], [B^T, C]] and the Schur complement S = C - B^T A^{-1} B: a 6x6
  // Cholesky is this same elimination, but its serial chain of square roots and divisions costs
  // several times more than these unrolled 3x3 steps.
  const Mat3 bb = a.topRightCorner<3, 3>();
  Mat3 a_inv, s_inv;
  if (!spd_inverse3(a.topLeftCorner<3, 3>(), a_inv)) return false;
  const Mat3 a_inv_b = a_inv * bb;
  const Mat3 schur = a.bottomRightCorner<3, 3>() - bb.transpose() * a_inv_b;
  if (!spd_inverse3(schur, s_inv)) return false;
  const Mat3 upper_right = -a_inv_b * s_inv;
  inverse.topLeftCorner<3, 3>() = a_inv - upper_right * a_inv_b.transpose();
  inverse.topRightCorner<3, 3>() = upper_right;
  inverse.bottomLeftCorner<3, 3>() = upper_right.transpose();
  inverse.bottomRightCorner<3, 3>() = s_inv;
  return true;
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
  Mat6 schur = a.diag[0];
  for (int i = 0; i < n; ++i) {
    if (i > 0) {
      // W_i = D_{i-1}^{-1} A_{i-1,i} = D_{i-1}^{-1} lower[i]^T
      w_[i].noalias() = d_inv_[i - 1] * a.lower[i].transpose();
      lower_[i] = a.lower[i];
      schur.noalias() = a.diag[i] - a.lower[i] * w_[i];
    }
    diag_[i] = a.diag[i];
    if (!spd_inverse(schur, d_inv_[i])) {
      failed_block_ = i;
      return false;
    }
  }
  return true;
}

void BlockTridiagonalLDLT::substitute(std::vector<Vec6>& x) const {
  const int n = static_cast<int>(d_inv_.size());
  // forward: y_i = D_i^{-1} (b_i - A_{i,i-1} y_{i-1})
  for (int i = 0; i < n; ++i) {
    Vec6 r = x[i];
    if (i > 0) r.noalias() -= lower_[i] * x[i - 1];
    x[i].noalias() = d_inv_[i] * r;
  }
  // backward: x_i = y_i - W_{i+1} x_{i+1}
  for (int i = n - 2; i >= 0; --i) x[i].noalias() -= w_[i + 1] * x[i + 1];
}

void BlockTridiagonalLDLT::solve(const std::vector<Vec6>& b, std::vector<Vec6>& x) {
  const int n = static_cast<int>(d_inv_.size());
  for (int i = 0; i < n; ++i) rhs_[i] = b[i];
  for (int i = 0; i < n; ++i) x[i] = rhs_[i];
  substitute(x);
  for (int i = 0; i < n; ++i) {
    Vec6 ax = diag_[i] * x[i];
    if (i > 0) ax.noalias() += lower_[i] * x[i - 1];
    if (i + 1 < n) ax.noalias() += lower_[i + 1].transpose() * x[i + 1];
    residual_[i] = rhs_[i] - ax;
  }
  substitute(residual_);
  for (int i = 0; i < n; ++i) x[i] += residual_[i];
}

}  // namespace endoarch
