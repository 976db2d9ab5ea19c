// linalg.cpp - the one translation unit that owns OpenBLAS (BLAS sgemm, ssyrk, strsm; LAPACK sgesv, spotrf, spotri, dpotrf and dpotri), which picks
// its kernels for the running CPU, so the portable binary still uses AVX-512 where there is one.
#include "stages/linalg.hpp"

#include <cblas.h>

#include <algorithm>
#include <vector>

extern "C" void sgesv_(const int* n, const int* nrhs, float* a, const int* lda, int* ipiv, float* b,
                       const int* ldb, int* info);
extern "C" void spotrf_(const char* uplo, const int* n, float* a, const int* lda, int* info);
extern "C" void spotri_(const char* uplo, const int* n, float* a, const int* lda, int* info);
extern "C" void dpotrf_(const char* uplo, const int* n, double* a, const int* lda, int* info);
extern "C" void dpotri_(const char* uplo, const int* n, double* a, const int* lda, int* info);

namespace radiosity::linalg {

void multiply(uint32_t n, const float* a, const float* b, float* c) {
  const int k = int(n);
  cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, k, k, k, 1.0f, a, k, b, k, 0.0f, c, k);
}

void multiply_rect(uint32_t rows, uint32_t inner, uint32_t cols, const float* a, const float* b, float* c) {
  if (rows == 0 || cols == 0) return;
  cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, int(rows), int(cols), int(inner), 1.0f, a, int(inner), b, int(cols), 0.0f, c,
              int(cols));
}

bool solve_commuting(uint32_t n, float* m, float* b) {
  const int k = int(n);
  std::vector<int> pivots(n);
  int info = 0;
  sgesv_(&k, &k, m, &k, pivots.data(), b, &k, &info);
  return info == 0;
}

bool invert_spd(uint32_t n, double* m) {
  if (n == 0) return true;
  const int k = int(n);
  int info = 0;
  // Row-major storage is the column-major transpose; M is symmetric, so LAPACK's lower triangle
  // is our upper one, and the inverse comes back there.
  dpotrf_("L", &k, m, &k, &info);
  if (info != 0) return false;
  dpotri_("L", &k, m, &k, &info);
  if (info != 0) return false;
  // Mirror the upper triangle into the lower in 64 x 64 tiles (a column-order walk of a 1 GB
  // matrix misses the cache on every element).
  constexpr uint32_t kTile = 64;
  for (uint32_t bi = 0; bi < n; bi += kTile)
    for (uint32_t bj = 0; bj <= bi; bj += kTile)
      for (uint32_t i = bi; i < std::min(n, bi + kTile); ++i)
        for (uint32_t j = bj; j < std::min(i, bj + kTile); ++j) m[size_t(i) * n + j] = m[size_t(j) * n + i];
  return true;
}

namespace {
// Runs LAPACK on a small diagonal block with one thread: on a 256 x 256 block OpenBLAS's threaded
// spotrf / spotri spend longer synchronising their threads than the work takes (more, in
// development runs, than the whole rank-256 update of a 3,000 x 3,000 matrix).
template <class F>
int single_threaded(F&& f) {
  const int count = openblas_get_num_threads();
  openblas_set_num_threads(1);
  const int info = f();
  openblas_set_num_threads(count);
  return info;
}
}  // namespace

bool factor_block(int kb, float* a, int ld) {
  return single_threaded([&] {
           int info = 0;
           spotrf_("L", &kb, a, &ld, &info);
           return info;
         }) == 0;
}

bool invert_negate_block(int kb, float* a, int ld) {
  if (single_threaded([&] {
        int info = 0;
        spotri_("L", &kb, a, &ld, &info);
        return info;
      }) != 0)
    return false;
  for (int j = 0; j < kb; ++j)
    for (int i = j; i < kb; ++i) a[size_t(j) * size_t(ld) + size_t(i)] = -a[size_t(j) * size_t(ld) + size_t(i)];
  return true;
}

namespace {
// sweep_blocks' operations on one column-major n x n matrix (BLAS, OpenBLAS's threads).
struct BlasSweep {
  float* m;
  int n;
  float* at(uint32_t i, uint32_t j) const { return m + size_t(j) * size_t(n) + i; }
  bool factor(uint32_t k0, uint32_t kb) const { return factor_block(int(kb), at(k0, k0), n); }
  void solve(bool left, bool transpose, uint32_t k0, uint32_t kb, uint32_t r0, uint32_t c0, uint32_t rows, uint32_t cols) const {
    (void)kb;
    cblas_strsm(CblasColMajor, left ? CblasLeft : CblasRight, CblasLower, transpose ? CblasTrans : CblasNoTrans, CblasNonUnit, int(rows),
                int(cols), 1.0f, at(k0, k0), n, at(r0, c0), n);
  }
  void rank_update(bool transpose, uint32_t c0, uint32_t size, uint32_t r0, uint32_t a0, uint32_t k) const {
    cblas_ssyrk(CblasColMajor, CblasLower, transpose ? CblasTrans : CblasNoTrans, int(size), int(k), -1.0f, at(r0, a0), n, 1.0f,
                at(c0, c0), n);
  }
  void subtract_product(uint32_t r0, uint32_t c0, uint32_t rows, uint32_t cols, uint32_t k, uint32_t a_r0, uint32_t a_c0, uint32_t b_r0,
                        uint32_t b_c0) const {
    cblas_sgemm(CblasColMajor, CblasNoTrans, CblasNoTrans, int(rows), int(cols), int(k), -1.0f, at(a_r0, a_c0), n, at(b_r0, b_c0), n,
                1.0f, at(r0, c0), n);
  }
  bool invert(uint32_t k0, uint32_t kb) const { return invert_negate_block(int(kb), at(k0, k0), n); }
};
}  // namespace

bool invert_spd_sweep(uint32_t n, float* m, uint32_t block) {
  // Block size: the rank of each update. 256 keeps the triangular solves at 4 nb / n of the flops
  // (6% at n = 16,000) while each ssyrk stays a long, wide call (k = 256 is one OpenBLAS k-panel).
  // Row-major M is the column-major M^T = M, as sweep_blocks reads it.
  BlasSweep ops{m, int(n)};
  if (!sweep_blocks(n, block, ops)) return false;
  // M holds -M^-1 in the lower triangle (column-major): negate it and mirror it into the upper, in
  // 64 x 64 tiles as in invert_spd.
  constexpr uint32_t kTile = 64;
  for (uint32_t bj = 0; bj < n; bj += kTile)
    for (uint32_t bi = bj; bi < n; bi += kTile)
      for (uint32_t j = bj; j < std::min(n, bj + kTile); ++j)
        for (uint32_t i = std::max(bi, j); i < std::min(n, bi + kTile); ++i) {
          const float v = -m[size_t(j) * n + i];
          m[size_t(j) * n + i] = v, m[size_t(i) * n + j] = v;
        }
  return true;
}

int threads() { return openblas_get_num_threads(); }
void set_threads(int count) { openblas_set_num_threads(count); }

}  // namespace radiosity::linalg
