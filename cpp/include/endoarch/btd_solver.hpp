// Block-tridiagonal symmetric matrices with 6x6 blocks (one block row per node of a chain) and
// their O(N) block LDL^T factorisation. Storage is allocated once (resize) and reused: factor()
// and solve() do no heap allocation.
#pragma once

#include "endoarch/rod.hpp"

#include <Eigen/LU>
#include <vector>

namespace endoarch {

struct BlockTridiagonal {
  std::vector<Mat6> diag;   // A_ii
  std::vector<Mat6> lower;  // lower[i] = A_{i,i-1} for i >= 1 (lower[0] unused)

  void resize(int num_blocks);
  int size() const { return static_cast<int>(diag.size()); }
  // y = A x
  void multiply(const std::vector<Vec6>& x, std::vector<Vec6>& y) const;
};

// Block L D L^T eliminated from both ends at once ("twisted"), meeting at block m = n / 2.
// With L_k = A_{k,k-1}:
//   from the top, k < m:     D_0 = A_00,  W_k = D_{k-1}^{-1} L_k^T,  D_k = A_kk - L_k W_k
//   from the bottom, k > m:  E_{n-1} = A_{n-1,n-1},  U_k = E_k^{-1} L_k,  E_k = A_kk - L_{k+1}^T U_{k+1}
//   the meeting block:       M = A_mm - L_m W_m - L_{m+1}^T U_{m+1}
// The two chains are independent, so the CPU overlaps them (each is a serial sequence of 6x6
// steps), and the two pivot inversions of a step run as the two lanes of one SIMD computation.
// Each pivot block is inverted explicitly (by 3x3 blocks, see spd_inverse; the 6x6 products then
// vectorise well); factor() returns false (and leaves the failing block index in
// failed_block()) when some pivot is not positive definite -- A is positive definite iff all
// are -- which is how the Newton solver detects an indefinite Hessian and regularises it.
// Inverse of a symmetric positive definite 6x6 matrix (by 3x3-block L D L^T pivots); false if not
// positive definite. Only the upper triangle of `a` is read; the full inverse is written (`a`
// and `inverse` may be the same object).
bool spd_inverse(const Mat6& a, Mat6& inverse);

class BlockTridiagonalLDLT {
 public:
  void resize(int num_blocks);
  bool factor(const BlockTridiagonal& a);
  // x = A^{-1} b (x may alias b). Multiplying by explicit 6x6 inverses leaves a residual ~10x
  // that of triangular solves on these ill-conditioned systems (EA l^2 / EI ~ 1e5): a few 1e-9 of
  // |b| on the test system. refine = true adds one step of iterative refinement (one product, one
  // more O(N) substitution: twice the cost) for ~1e-10. Newton does not need it: in
  // bench/step_timing.py's scenario it takes as many iterations without it, as robustly.
  void solve(const std::vector<Vec6>& b, std::vector<Vec6>& x, bool refine = false);
  int failed_block() const { return failed_block_; }

 private:
  void substitute(std::vector<Vec6>& x) const;  // in place
  std::vector<Mat6> diag_;            // copy of A_ii for the refinement residual
  std::vector<Vec6> rhs_, residual_;
  std::vector<Mat6> d_inv_;           // D_k^{-1} (k < m), M^{-1}, E_k^{-1} (k > m)
  std::vector<Mat6> w_;               // W_k (1 <= k <= m), U_k (k > m); w_[0] unused
  std::vector<Mat6> lower_;           // copy of A_{i,i-1} for the forward pass
  std::vector<Mat6> lower_t_;         // A_{k-1,k} = A_{k,k-1}^T: below the meeting block (the
                                      // bottom chain), above it only once a refinement needs them
  bool top_transposed_ = false;
  int failed_block_ = -1;
  int meet_ = 0;                      // the block where the two elimination chains meet
};

}  // namespace endoarch
