// linalg.hpp - the dense algebra the transport stage needs; OpenBLAS stays inside linalg.cpp.
// All matrices are row-major float, n x n unless said otherwise.
#pragma once

#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

namespace radiosity::linalg {

// C = A * B, row-major (C must not alias A or B): one threaded sgemm, OpenBLAS choosing its own
// k-blocking, so not the bits of multiply_blocked below, nor the ranks'.
void multiply(uint32_t n, const float* a, const float* b, float* c);

// Solves M X = B for X where M and B commute (true for M = I - A, B = A), which lets row-major buffers
// go to column-major LAPACK unchanged: LAPACK then solves M^T Y = B^T, and Y^T = X. M is overwritten
// by its LU factors, B by X. Returns false when M is singular.
bool solve_commuting(uint32_t n, float* m, float* b);

// Replaces the symmetric positive definite M (both triangles given) by its inverse: a Cholesky
// factorisation and its inverse (LAPACK dpotrf + dpotri, n^3 / 3 + 2 n^3 / 3 flops), the result
// mirrored into both triangles. Double precision: the reference the float sweep below is measured
// against (TransportSolver in radiosity.hpp; in float, Minv_ii - 1 cancels: 5e-4 of a row's light on
// a Cornell box). Returns false (M destroyed) when M is not positive definite.
bool invert_spd(uint32_t n, double* m);

// Replaces the symmetric positive definite M (n x n, row-major, both triangles given) by M^-1 (both
// triangles), in single precision, by the block Gauss-Jordan sweep (sweep_blocks below) with blocks
// of `block` rows (256 unless a test asks for another): n^3 flops in all (+ 4 block n^2 for the
// triangular solves), the same count as spotrf + spotri, in one-block level-3 calls where OpenBLAS's
// spotri runs strtri and slauum at a fraction of its sgemm rate here (RESULTS.md, "Dense algebra").
// Returns false (M destroyed) when M is not positive definite.
bool invert_spd_sweep(uint32_t n, float* m, uint32_t block = 256);
// The same sweep, leaving -M^-1 in the lower triangle (column-major terms) and the upper one as it
// was: the transport's solve (stages/transport.cpp), whose spread reads the lower triangle alone.
bool sweep_lower(uint32_t n, float* m, uint32_t block = 256);

// The block size of the transport's sweep, single-process and distributed (the grid's nb,
// dist::make_grid), and of every sum that must come out in the same bits on every grid.
constexpr uint32_t kBlock = 256;

// C = A B for column-major n x n matrices by multiply_blocks (kBlock blocks, each step one
// single-threaded sgemm, the blocks in parallel): the same bits as the distributed product
// (dist::multiply). C must not alias A or B.
void multiply_blocked(uint32_t n, const float* a, const float* b, float* c);

// In-place transpose of the n x n matrix m (row-major <-> column-major), in 64 x 64 tile pairs.
void transpose_square(uint32_t n, float* m);

// Per-block kernels on column-major blocks, each on one OpenBLAS thread (inside a OneThread scope;
// the callers run them in parallel over blocks with parallel_blocks):
// X (rows x cols, leading dimension ldx) <- op(L)^-1 X (left) or X op(L)^-1, L lower triangular.
void block_solve(bool left, bool transpose, int rows, int cols, const float* l, int ldl, float* x, int ldx);
// C (rows x cols) <- beta C + alpha op(A) op(B), inner dimension k (OpenBLAS sgemm).
void block_product(bool transpose_a, bool transpose_b, int rows, int cols, int k, float alpha, const float* a, int lda, const float* b,
                   int ldb, float beta, float* c, int ldc);
// body(0 .. count - 1) on the calling process's threads (TBB), one task per block.
void parallel_blocks(size_t count, const std::function<void(size_t)>& body);
// OpenBLAS on one thread while alive (the previous count restored after).
class OneThread {
 public:
  OneThread();
  ~OneThread();
  OneThread(const OneThread&) = delete;
  OneThread& operator=(const OneThread&) = delete;

 private:
  int saved_;
};

// The block Gauss-Jordan sweep (Goodnight 1979, "A tutorial on the SWEEP operator"; block form:
// Higham, "Accuracy and Stability of Numerical Algorithms", 14.4), written once for the
// single-process matrix (invert_spd_sweep) and the distributed one (distributed/distributed.cpp).
// Sweeping pivot block K with the rest R,
//   M_KK <- -M_KK^-1,   M_RK <- M_RK M_KK^-1,   M_RR <- M_RR - M_RK M_KK^-1 M_KR,
// turns M into -M^-1 after every block is swept. With M_KK = L L^T and G = L^-1 M_KR, the update is
// M_RR -= G^T G. No pivoting: every pivot block is a Schur complement of M, hence positive
// definite. Everything is in column-major terms on the lower triangle (element (i, j), i >= j; the
// upper one is never read, a diagonal block's upper half may hold anything), in nb x nb blocks.
//
// The same bits at every rank count: every operation is one call on one block, with the same
// shapes, operands and order on every process grid, the single process being the 1 x 1 grid:
// each update C_IJ -= op(A) op(B) one sgemm of inner dimension kb (not ssyrk, whose diagonal
// blocks take another kernel, nor one call over a panel of blocks, where OpenBLAS would choose
// the k-blocking and threads by the panel's size); each triangular solve one strsm on one block.
// Then an element's value depends on the block's values alone, not on which process holds the
// block or how many threads run beside it (RESULTS.md, "The same .radz at any rank count").
// Storage supplies the blocks:
//   bool holds(bi, bj)                 this process holds block (bi, bj)
//   float* block(bi, bj); int ld()     its first element; its columns ld() apart
//   bool factor(k, kb, float* l)       block (k, k) = L L^T on its holder (factor_block), L copied
//                                      to l (kb x kb, column-major, ld kb) on every process; false
//                                      on every process when not positive definite
//   void share_cross(k, kb, row, col)  the cross copied to every process from the blocks' holders:
//                                      row + b nb kb holds block (k, b), b < k (kb x size b, ld kb),
//                                      col + b nb kb block (b, k), b > k (size b x kb, ld size b)
//   bool invert(k, kb)                 block (k, k) <- -(L L^T)^-1 on its holder
//                                      (invert_negate_block); false on every process when singular
// Afterwards M's lower triangle holds -M^-1. Call inside a OneThread scope.
template <class Storage>
bool sweep_blocks(uint32_t n, uint32_t nb, Storage& st) {
  const uint32_t blocks = (n + nb - 1) / nb;
  const auto size = [&](uint32_t b) { return int(n - b * nb < nb ? n - b * nb : nb); };
  std::vector<float> l(size_t(nb) * nb), row(size_t(nb) * n), col(size_t(nb) * n);
  std::vector<uint32_t> cross;
  std::vector<std::pair<uint32_t, uint32_t>> updates;
  const int ld = st.ld();
  for (uint32_t k = 0; k < blocks; ++k) {
    const int kb = size(k);
    if (!st.factor(k, uint32_t(kb), l.data())) return false;
    cross.clear(), updates.clear();
    for (uint32_t b = 0; b < blocks; ++b)
      if (b != k && (b < k ? st.holds(k, b) : st.holds(b, k))) cross.push_back(b);
    for (uint32_t bj = 0; bj < blocks; ++bj)
      for (uint32_t bi = bj; bi < blocks; ++bi)
        if (bi != k && bj != k && st.holds(bi, bj)) updates.push_back({bi, bj});
    const auto row_of = [&](uint32_t b) { return row.data() + size_t(b) * nb * size_t(kb); };
    const auto col_of = [&](uint32_t b) { return col.data() + size_t(b) * nb * size_t(kb); };
    // G = L^-1 M_KR in its two parts, G_1 = L^-1 M_K,J (J < K) and G_2^T = M_I,K L^-T (I > K),
    // each block copied into the cross.
    parallel_blocks(cross.size(), [&](size_t t) {
      const uint32_t b = cross[t];
      const int sb = size(b);
      const bool before = b < k;
      float* x = before ? st.block(k, b) : st.block(b, k);
      const int rows = before ? kb : sb, cols = before ? sb : kb;
      block_solve(before, !before, rows, cols, l.data(), kb, x, ld);
      float* to = before ? row_of(b) : col_of(b);
      for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) to[size_t(j) * size_t(rows) + size_t(i)] = x[size_t(j) * size_t(ld) + size_t(i)];
    });
    st.share_cross(k, uint32_t(kb), row.data(), col.data());
    // M_RR -= G^T G on the lower triangle: R1 x R1 (G_1I^T G_1J), R2 x R2 (G_2I^T G_2J^T^T) and
    // R2 x R1 (G_2I^T G_1J), one product of inner dimension kb per block.
    parallel_blocks(updates.size(), [&](size_t t) {
      const auto [bi, bj] = updates[t];
      const int rows = size(bi), cols = size(bj);
      float* c = st.block(bi, bj);
      if (bi < k) block_product(true, false, rows, cols, kb, -1.0f, row_of(bi), kb, row_of(bj), kb, 1.0f, c, ld);
      else if (bj > k) block_product(false, true, rows, cols, kb, -1.0f, col_of(bi), rows, col_of(bj), cols, 1.0f, c, ld);
      else block_product(false, false, rows, cols, kb, -1.0f, col_of(bi), rows, row_of(bj), kb, 1.0f, c, ld);
    });
    // M_RK <- M_RK M_KK^-1 = G^T L^-1 (and its mirror M_KR <- L^-T G).
    parallel_blocks(cross.size(), [&](size_t t) {
      const uint32_t b = cross[t];
      const bool before = b < k;
      if (before) block_solve(true, true, kb, size(b), l.data(), kb, st.block(k, b), ld);
      else block_solve(false, false, size(b), kb, l.data(), kb, st.block(b, k), ld);
    });
    // M_KK <- -M_KK^-1: later blocks' updates subtract from it like from any other entry.
    if (!st.invert(k, uint32_t(kb))) return false;
  }
  return true;
}

// C = A B (C += A B when `accumulate`) for column-major A (rows x n), B and C (n x n, C rows x n)
// in nb x nb blocks, in the same bits on every process grid: each block C_IJ = A_I0 B_0J (or
// C_IJ += A_I0 B_0J), then C_IJ += A_IK B_KJ for K = 1, 2, ... in turn, one sgemm of inner
// dimension size K per step (sweep_blocks: why). Storage supplies:
//   bool holds(i, j)                   this process holds block (i, j) of C
//   float* c_block(i, j); int ldc()
//   void share(k)                      A's block column k and B's block row k made available
//                                      (single process: nothing to do; distributed: the SUMMA
//                                      broadcasts along the process rows and columns)
//   const float* a_block(i, k), b_block(k, j); int lda(), ldb()   (step k's panels)
// C must not alias A or B. Call inside a OneThread scope.
template <class Storage>
void multiply_blocks(uint32_t rows_n, uint32_t n, uint32_t nb, bool accumulate, Storage& st) {
  const uint32_t row_blocks = (rows_n + nb - 1) / nb, blocks = (n + nb - 1) / nb;
  const auto size = [&](uint32_t b, uint32_t total) { return int(total - b * nb < nb ? total - b * nb : nb); };
  std::vector<std::pair<uint32_t, uint32_t>> mine;
  for (uint32_t bj = 0; bj < blocks; ++bj)
    for (uint32_t bi = 0; bi < row_blocks; ++bi)
      if (st.holds(bi, bj)) mine.push_back({bi, bj});
  for (uint32_t k = 0; k < blocks; ++k) {
    st.share(k);
    parallel_blocks(mine.size(), [&](size_t t) {
      const auto [bi, bj] = mine[t];
      block_product(false, false, size(bi, rows_n), size(bj, n), size(k, n), 1.0f, st.a_block(bi, k), st.lda(), st.b_block(k, bj),
                    st.ldb(), k == 0 && !accumulate ? 0.0f : 1.0f, st.c_block(bi, bj), st.ldc());
    });
  }
}

// The pivot block's two steps on the process that holds it (sweep_blocks' factor and invert):
// the lower triangle of the kb x kb column-major block at a (leading dimension ld) becomes L
// (M = L L^T; false: not positive definite), then from L -(L L^T)^-1 (false: singular). LAPACK
// spotrf / spotri, one thread.
bool factor_block(int kb, float* a, int ld);
bool invert_negate_block(int kb, float* a, int ld);

// Number of threads the library uses (for reports), and setting it (ranks sharing a node's cores).
int threads();
void set_threads(int count);

}  // namespace radiosity::linalg
