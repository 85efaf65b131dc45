// General sparse path: CHOLMOD (SuiteSparse) Cholesky of the same symmetric system. A chain does
// not need it (the block-tridiagonal solver is O(N) and allocation free); it is here for coupled
// instruments and as an independent cross-check of the block solver. The symbolic analysis is done
// once per sparsity pattern; factor() refactors numerically.
#pragma once

#include "endoarch/btd_solver.hpp"

#include <memory>
#include <vector>

namespace endoarch {

class CholmodSolver {
 public:
  CholmodSolver();
  ~CholmodSolver();
  CholmodSolver(const CholmodSolver&) = delete;
  CholmodSolver& operator=(const CholmodSolver&) = delete;
  CholmodSolver(CholmodSolver&&) noexcept;
  CholmodSolver& operator=(CholmodSolver&&) noexcept;

  // Returns false when the matrix is not positive definite.
  bool factor(const BlockTridiagonal& a);
  void solve(const std::vector<Vec6>& b, std::vector<Vec6>& x);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace endoarch
