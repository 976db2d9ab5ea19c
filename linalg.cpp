// linalg.cpp - the one translation unit that owns OpenBLAS (BLAS sgemm and LAPACK sgesv), which picks
// its kernels for the running CPU, so the portable binary still uses AVX-512 where there is one.
#include "linalg.hpp"

#include <cblas.h>

#include <vector>

extern "C" void sgesv_(const int* n, const int* nrhs, float* a, const int* lda, int* ipiv, float* b,
                       const int* ldb, int* info);

namespace radiosity::linalg {

void multiply(uint32_t n, const float* a, const float* b, float* c) {
  const int k = int(n);
  cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, k, k, k, 1.0f, a, k, b, k, 0.0f, c, k);
}

bool solve_commuting(uint32_t n, float* m, float* b) {
  const int k = int(n);
  std::vector<int> pivots(n);
  int info = 0;
  sgesv_(&k, &k, m, &k, pivots.data(), b, &k, &info);
  return info == 0;
}

int threads() { return openblas_get_num_threads(); }

}  // namespace radiosity::linalg
