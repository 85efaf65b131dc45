#include "endoarch/sparse_solver.hpp"

#include <cholmod.h>

#include <stdexcept>

namespace endoarch {

struct CholmodSolver::Impl {
  cholmod_common common;
  cholmod_sparse* matrix = nullptr;  // upper triangle (stype = 1), compressed columns
  cholmod_factor* factor = nullptr;
  cholmod_dense* rhs = nullptr;
  int num_blocks = -1;

  Impl() {
    cholmod_start(&common);
    common.print = 0;
    // The chain is already ordered along the wire (banded): no fill-reducing permutation needed.
    common.nmethods = 1;
    common.method[0].ordering = CHOLMOD_NATURAL;
    common.postorder = 0;
  }
  ~Impl() {
    release();
    cholmod_finish(&common);
  }
  void release() {
    if (factor) cholmod_free_factor(&factor, &common);
    if (matrix) cholmod_free_sparse(&matrix, &common);
    if (rhs) cholmod_free_dense(&rhs, &common);
  }

  // Pattern of the upper triangle of a block-tridiagonal matrix with 6x6 blocks: column j of
  // block J holds all rows of block J-1 and rows 0..j of block J.
  void build_pattern(int blocks) {
    release();
    num_blocks = blocks;
    const size_t n = static_cast<size_t>(6 * blocks);
    size_t nnz = 0;
    for (int jb = 0; jb < blocks; ++jb)
      for (int c = 0; c < 6; ++c) nnz += (jb > 0 ? 6 : 0) + c + 1;
    matrix = cholmod_allocate_sparse(n, n, nnz, /*sorted=*/1, /*packed=*/1, /*stype=*/1,
                                     CHOLMOD_REAL, &common);
    if (!matrix) throw std::runtime_error("CHOLMOD: out of memory allocating the matrix");
    auto* colp = static_cast<int*>(matrix->p);
    auto* rowi = static_cast<int*>(matrix->i);
    int k = 0;
    for (int jb = 0; jb < blocks; ++jb)
      for (int c = 0; c < 6; ++c) {
        colp[6 * jb + c] = k;
        if (jb > 0)
          for (int r = 0; r < 6; ++r) rowi[k++] = 6 * (jb - 1) + r;
        for (int r = 0; r <= c; ++r) rowi[k++] = 6 * jb + r;
      }
    colp[n] = k;
    factor = cholmod_analyze(matrix, &common);
    if (!factor) throw std::runtime_error("CHOLMOD: symbolic analysis failed");
    rhs = cholmod_zeros(n, 1, CHOLMOD_REAL, &common);
  }
};

CholmodSolver::CholmodSolver() : impl_(std::make_unique<Impl>()) {}
CholmodSolver::~CholmodSolver() = default;
CholmodSolver::CholmodSolver(CholmodSolver&&) noexcept = default;
CholmodSolver& CholmodSolver::operator=(CholmodSolver&&) noexcept = default;

bool CholmodSolver::factor(const BlockTridiagonal& a) {
  Impl& s = *impl_;
  if (s.num_blocks != a.size()) s.build_pattern(a.size());
  auto* values = static_cast<double*>(s.matrix->x);
  int k = 0;
  for (int jb = 0; jb < a.size(); ++jb)
    for (int c = 0; c < 6; ++c) {
      // rows of block jb-1: A_{jb-1, jb}(r, c) = lower[jb](c, r)
      if (jb > 0)
        for (int r = 0; r < 6; ++r) values[k++] = a.lower[jb](c, r);
      for (int r = 0; r <= c; ++r) values[k++] = a.diag[jb](r, c);
    }
  cholmod_factorize(s.matrix, s.factor, &s.common);
  return s.common.status == CHOLMOD_OK && s.factor->minor == s.factor->n;
}

void CholmodSolver::solve(const std::vector<Vec6>& b, std::vector<Vec6>& x) {
  Impl& s = *impl_;
  auto* r = static_cast<double*>(s.rhs->x);
  for (int i = 0; i < s.num_blocks; ++i)
    for (int c = 0; c < 6; ++c) r[6 * i + c] = b[i](c);
  cholmod_dense* sol = cholmod_solve(CHOLMOD_A, s.factor, s.rhs, &s.common);
  if (!sol) throw std::runtime_error("CHOLMOD: solve failed");
  const auto* v = static_cast<const double*>(sol->x);
  for (int i = 0; i < s.num_blocks; ++i)
    for (int c = 0; c < 6; ++c) x[i](c) = v[6 * i + c];
  cholmod_free_dense(&sol, &s.common);
}

}  // namespace endoarch
