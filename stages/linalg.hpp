// linalg.hpp - the dense algebra the transport stage needs; OpenBLAS stays inside linalg.cpp.
// All matrices are row-major float, n x n unless said otherwise.
#pragma once

#include <cstdint>

namespace radiosity::linalg {

// C = A * B (C must not alias A or B).
void multiply(uint32_t n, const float* a, const float* b, float* c);

// C = A * B for A rows x inner, B inner x cols, C rows x cols (row-major; C must not alias A or B).
void multiply_rect(uint32_t rows, uint32_t inner, uint32_t cols, const float* a, const float* b, float* c);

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
// of `block` rows (256 unless a test asks for another), ssyrk / sgemm for the updates. n^3 flops in
// all (+ 4 block n^2 for the triangular solves), the same count as spotrf + spotri, but in a few
// large level-3 calls where OpenBLAS's spotri runs strtri and slauum at a fraction of its sgemm rate
// here (RESULTS.md, "Dense algebra"). Returns false (M destroyed) when M is not positive definite.
bool invert_spd_sweep(uint32_t n, float* m, uint32_t block = 256);

// The block Gauss-Jordan sweep (Goodnight 1979, "A tutorial on the SWEEP operator"; block form:
// Higham, "Accuracy and Stability of Numerical Algorithms", 14.4), written once for the
// single-process matrix (invert_spd_sweep, BLAS) and the distributed one (distributed/distributed.cpp, PBLAS).
// Sweeping pivot block K with the rest R,
//   M_KK <- -M_KK^-1,   M_RK <- M_RK M_KK^-1,   M_RR <- M_RR - M_RK M_KK^-1 M_KR,
// turns M into -M^-1 after every block is swept. With M_KK = L L^T and G = L^-1 M_KR, the update is
// M_RR -= G^T G: one symmetric rank-`block` update of the whole matrix per block. No pivoting: every
// pivot block is a Schur complement of M, hence positive definite. Everything is in column-major
// terms on the lower triangle (element (i, j), i >= j; the upper one is never read), in global
// indices; Ops supplies the operations on its storage:
//   bool factor(k0, kb)                        M_KK = L L^T (K = [k0, k0 + kb)); false: not positive definite
//   void solve(left, transpose, k0, kb, r0, c0, rows, cols)
//                                              X = M[r0.., c0..] (rows x cols) <- op(L)^-1 X (left) or X op(L)^-1
//   void rank_update(transpose, c0, size, r0, a0, k)
//                                              lower M[c0.., c0..] (size x size) -= X X^T (X = M[r0.., a0..],
//                                              size x k) or X^T X (X k x size)
//   void subtract_product(r0, c0, rows, cols, k, a_r0, a_c0, b_r0, b_c0)
//                                              M[r0.., c0..] -= M[a_r0.., a_c0..] M[b_r0.., b_c0..]
//   bool invert(k0, kb)                        M_KK <- -(L L^T)^-1 from its factor
// Afterwards M's lower triangle holds -M^-1.
template <class Ops>
bool sweep_blocks(uint32_t n, uint32_t block, Ops& ops) {
  for (uint32_t k0 = 0; k0 < n; k0 += block) {
    const uint32_t kb = n - k0 < block ? n - k0 : block, k1 = k0 + kb, before = k0, after = n - k1;
    if (!ops.factor(k0, kb)) return false;
    // G = L^-1 M_KR in its two parts: G_1 = L^-1 M_K,R1 (kb x before, rows K of the swept columns)
    // and G_2^T = M_R2,K L^-T (after x kb).
    if (before) ops.solve(true, false, k0, kb, k0, 0, kb, before);
    if (after) ops.solve(false, true, k0, kb, k1, k0, after, kb);
    // M_RR -= G^T G on the lower triangle: R1 x R1, R2 x R2 and R2 x R1.
    if (before) ops.rank_update(true, 0, before, k0, 0, kb);
    if (after) ops.rank_update(false, k1, after, k1, k0, kb);
    if (before && after) ops.subtract_product(k1, 0, after, before, kb, k1, k0, k0, 0);
    // M_RK <- M_RK M_KK^-1 = G^T L^-1 (and its mirror M_KR <- L^-T G).
    if (before) ops.solve(true, true, k0, kb, k0, 0, kb, before);
    if (after) ops.solve(false, false, k0, kb, k1, k0, after, kb);
    // M_KK <- -M_KK^-1: later blocks' updates subtract from it like from any other entry.
    if (!ops.invert(k0, kb)) return false;
  }
  return true;
}

// The pivot block's two steps on one process, for either Ops: the lower triangle of the kb x kb
// column-major block at a (leading dimension ld) becomes L (M = L L^T; false: not positive
// definite), then from L -(L L^T)^-1 (false: singular). LAPACK spotrf / spotri, one thread.
bool factor_block(int kb, float* a, int ld);
bool invert_negate_block(int kb, float* a, int ld);

// Number of threads the library uses (for reports), and setting it (ranks sharing a node's cores).
int threads();
void set_threads(int count);

}  // namespace radiosity::linalg
