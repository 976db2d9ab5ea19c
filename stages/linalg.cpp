// linalg.cpp - the one translation unit that owns OpenBLAS (BLAS sgemm, strsm; LAPACK sgesv, spotrf, spotri, dpotrf and dpotri), which picks
// its kernels for the running CPU, so the portable binary still uses AVX-512 where there is one.
#include "stages/linalg.hpp"

#include <cblas.h>

#include <tbb/parallel_for.h>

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

void block_solve(bool left, bool transpose, int rows, int cols, const float* l, int ldl, float* x, int ldx) {
  if (rows == 0 || cols == 0) return;
  cblas_strsm(CblasColMajor, left ? CblasLeft : CblasRight, CblasLower, transpose ? CblasTrans : CblasNoTrans, CblasNonUnit, rows, cols,
              1.0f, l, ldl, x, ldx);
}

void block_product(bool transpose_a, bool transpose_b, int rows, int cols, int k, float alpha, const float* a, int lda, const float* b,
                   int ldb, float beta, float* c, int ldc) {
  if (rows == 0 || cols == 0) return;
  cblas_sgemm(CblasColMajor, transpose_a ? CblasTrans : CblasNoTrans, transpose_b ? CblasTrans : CblasNoTrans, rows, cols, k, alpha, a,
              lda, b, ldb, beta, c, ldc);
}

void parallel_blocks(size_t count, const std::function<void(size_t)>& body) {
  tbb::parallel_for(tbb::blocked_range<size_t>(0, count, 1), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t t = r.begin(); t != r.end(); ++t) body(t);
  });
}

OneThread::OneThread() : saved_(openblas_get_num_threads()) { openblas_set_num_threads(1); }
OneThread::~OneThread() { openblas_set_num_threads(saved_); }

namespace {
// sweep_blocks' storage for one column-major n x n matrix: every block here.
struct LocalBlocks {
  float* m;
  uint32_t n, nb;
  bool holds(uint32_t, uint32_t) const { return true; }
  float* block(uint32_t bi, uint32_t bj) const { return m + size_t(bj) * nb * n + size_t(bi) * nb; }
  int ld() const { return int(n); }
  bool factor(uint32_t k, uint32_t kb, float* l) const {
    float* b = block(k, k);
    if (!factor_block(int(kb), b, int(n))) return false;
    for (uint32_t j = 0; j < kb; ++j) std::copy_n(b + size_t(j) * n, kb, l + size_t(j) * kb);
    return true;
  }
  void share_cross(uint32_t, uint32_t, float*, float*) const {}
  bool invert(uint32_t k, uint32_t kb) const { return invert_negate_block(int(kb), block(k, k), int(n)); }
};
}  // namespace

namespace {
// multiply_blocks' storage for column-major n x n matrices on one process.
struct LocalProduct {
  const float *a, *b;
  float* c;
  uint32_t n, nb;
  bool holds(uint32_t, uint32_t) const { return true; }
  void share(uint32_t) const {}
  const float* a_block(uint32_t i, uint32_t k) const { return a + size_t(k) * nb * n + size_t(i) * nb; }
  const float* b_block(uint32_t k, uint32_t j) const { return b + size_t(j) * nb * n + size_t(k) * nb; }
  float* c_block(uint32_t i, uint32_t j) const { return c + size_t(j) * nb * n + size_t(i) * nb; }
  int lda() const { return int(n); }
  int ldb() const { return int(n); }
  int ldc() const { return int(n); }
};
}  // namespace

void multiply_blocked(uint32_t n, const float* a, const float* b, float* c) {
  LocalProduct st{a, b, c, n, kBlock};
  OneThread one;
  multiply_blocks(n, n, kBlock, false, st);
}

bool sweep_lower(uint32_t n, float* m, uint32_t block) {
  // Block size: the rank of each update. 256 keeps the triangular solves at 4 nb / n of the flops
  // (6% at n = 16,000) while each block's sgemm stays a long call (k = 256 is one OpenBLAS k-panel).
  LocalBlocks blocks{m, n, block};
  OneThread one;
  return sweep_blocks(n, block, blocks);
}

void transpose_square(uint32_t n, float* m) {
  constexpr uint32_t kTile = 64;
  const uint32_t tiles = (n + kTile - 1) / kTile;
  tbb::parallel_for(uint32_t(0), tiles, [&](uint32_t bi) {
    for (uint32_t bj = 0; bj <= bi; ++bj)
      for (uint32_t i = bi * kTile; i < std::min(n, (bi + 1) * kTile); ++i)
        for (uint32_t j = bj * kTile; j < std::min(bi == bj ? i : n, (bj + 1) * kTile); ++j)
          std::swap(m[size_t(i) * n + j], m[size_t(j) * n + i]);
  });
}

bool invert_spd_sweep(uint32_t n, float* m, uint32_t block) {
  // Row-major M is the column-major M^T = M, as sweep_blocks reads it.
  if (!sweep_lower(n, m, block)) return false;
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
