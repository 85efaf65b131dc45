#include "endoarch/btd_solver.hpp"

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

void BlockTridiagonalLDLT::resize(int num_blocks) {
  d_.assign(num_blocks, Eigen::LLT<Mat6>());
  w_.assign(num_blocks, Mat6::Zero());
  lower_.assign(num_blocks, Mat6::Zero());
}

bool BlockTridiagonalLDLT::factor(const BlockTridiagonal& a) {
  const int n = a.size();
  if (static_cast<int>(d_.size()) != n) resize(n);
  failed_block_ = -1;
  Mat6 schur = a.diag[0];
  for (int i = 0; i < n; ++i) {
    if (i > 0) {
      // W_i = D_{i-1}^{-1} A_{i-1,i} = D_{i-1}^{-1} lower[i]^T
      w_[i] = d_[i - 1].solve(a.lower[i].transpose());
      lower_[i] = a.lower[i];
      schur.noalias() = a.diag[i] - a.lower[i] * w_[i];
    }
    d_[i].compute(schur);
    if (d_[i].info() != Eigen::Success) {
      failed_block_ = i;
      return false;
    }
  }
  return true;
}

void BlockTridiagonalLDLT::solve(const std::vector<Vec6>& b, std::vector<Vec6>& x) const {
  const int n = static_cast<int>(d_.size());
  // forward: y_i = D_i^{-1} (b_i - A_{i,i-1} y_{i-1})
  for (int i = 0; i < n; ++i) {
    Vec6 r = b[i];
    if (i > 0) r.noalias() -= lower_[i] * x[i - 1];
    x[i] = d_[i].solve(r);
  }
  // backward: x_i = y_i - W_{i+1} x_{i+1}
  for (int i = n - 2; i >= 0; --i) x[i].noalias() -= w_[i + 1] * x[i + 1];
}

}  // namespace endoarch
