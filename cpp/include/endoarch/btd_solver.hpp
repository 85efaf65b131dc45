// Block-tridiagonal symmetric matrices with 6x6 blocks (one block row per node of a chain) and
// their O(N) block LDL^T factorisation. Storage is allocated once (resize) and reused: factor()
// and solve() do no heap allocation.
#pragma once

#include "endoarch/rod.hpp"

#include <Eigen/Cholesky>
#include <vector>

namespace endoarch {

struct BlockTridiagonal {
  std::vector<Mat6> diag;   // A_ii
  std::vector<Mat6> lower;  // lower[i] = A_{i,i-1} for i >= 1 (lower[0] unused)

  void resize(int num_blocks);
  int size() const { return static_cast<int>(diag.size()); }
  void set_zero();
  // y = A x
  void multiply(const std::vector<Vec6>& x, std::vector<Vec6>& y) const;
};

// A = L D L^T with unit block-lower-bidiagonal L and block-diagonal D:
//   D_0 = A_00,  W_i = D_{i-1}^{-1} A_{i-1,i},  D_i = A_ii - A_{i,i-1} W_i.
// Each D_i is factored by a fixed-size Cholesky; factor() returns false (and leaves the
// failing block index in failed_block()) when some D_i is not positive definite, which is how
// the Newton solver detects an indefinite Hessian and regularises it.
class BlockTridiagonalLDLT {
 public:
  void resize(int num_blocks);
  bool factor(const BlockTridiagonal& a);
  void solve(const std::vector<Vec6>& b, std::vector<Vec6>& x) const;  // x may alias b
  int failed_block() const { return failed_block_; }

 private:
  std::vector<Eigen::LLT<Mat6>> d_;  // factored D_i
  std::vector<Mat6> w_;               // W_i (w_[0] unused)
  std::vector<Mat6> lower_;           // copy of A_{i,i-1} for the forward pass
  int failed_block_ = -1;
};

}  // namespace endoarch
