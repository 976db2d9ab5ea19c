// transport.hpp - the transport's solvers and helpers beside transport() (stages/transport.cpp), and
// classical radiosity, the paper's baseline, on the same form factors.
#pragma once

#include <glm/glm.hpp>

#include <algorithm>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// The exact solve (bounces = inf) has two forms. Reciprocity (a_i F_ij = a_j F_ji, exact when the
// form factors are symmetrised) makes B = T A T^-1 symmetric for T = diag(sqrt(a rho)): B_ij =
// sqrt(rho_i rho_j) a_i F_ij / sqrt(a_i a_j). So (I - A)^-1 = T^-1 (I - B)^-1 T with I - B symmetric
// positive definite (it is similar to I - A, whose eigenvalues are real and positive when the
// spectral radius is below 1): a Cholesky factorisation and its inverse, n^3 flops per channel
// against 2.67 n^3 for the LU solve with n right-hand sides. Patches of zero albedo (t_i = 0) are
// left out of B: their columns of S are 0 and their rows S_iP = A_iP (I - A_PP)^-1 (the block form of
// the inverse with A's columns Z zero).
// Two ways to the inverse of I - B:
// - kSweep (the default): single precision, the block Gauss-Jordan sweep (linalg::sweep_blocks),
//   n^3 flops in one-block sgemm calls; the distributed solve runs the same sweep on its
//   block-cyclic matrices (distributed/distributed.hpp), block for block the same calls, and every
//   step before and after it by the helpers below, so the two give S in the same bits at every rank
//   count (dark patches, z of them, keep their rows and columns of M as the identity's in both,
//   so that both sweep the same n x n blocks). Every intermediate of the sweep of an M-matrix keeps its
//   sign (I - B has off-diagonals <= 0 and a non-negative inverse), so entries are computed without
//   cancellation, to a relative error of a few float roundings, except the diagonal of
//   S = (I - B)^-1 - I, where 1 + S_ii is rounded to 6e-8 of 1 before the 1 is taken away; it is
//   taken instead from S = (I - B)^-1 B, a sum of non-negative terms (spread_inverse in
//   stages/transport.cpp). Measured against a double Neumann series (tests/test_transport.cpp) it is as
//   accurate as the LU; without the diagonal's correction it was not (RESULTS.md, "Dense algebra").
// - kCholesky: double precision, LAPACK dpotrf + dpotri (linalg::invert_spd), the reference the
//   sweep is measured against; OpenBLAS runs it at a third of the single-precision rate here.
// kLu: S = (I - A)^-1 A by one float LU solve with n right-hand sides (sgesv), 8/3 n^3 flops; it
// does not need reciprocity.

// Bytes of n x n matrices the transport holds beside the caller's F: the three results, and three
// work matrices but for the sweep (whose rows of zero albedo add 2 z n floats, checked inside).
uint64_t transport_bytes(uint32_t n, const TransportOptions& options);

// One step of the power iteration for a non-negative matrix's Perron root (the transport's
// spectral radius, single-process and distributed): for y = A x, returns |y| / |x| and sets
// x <- y / |y|; returns 0 (x as it was) when y = 0.
double power_step(std::span<double> x, std::span<const double> y);

// The exact solve's arithmetic element by element, written once for transport() and the
// distributed transport (dist::transport), so that both give the same bits:
// B_ij = w_i w_j a_i F_ij (w = sqrt(rho / a)) from the lower element (i >= j) of F, in double;
// M = I - B, rounded to float.
inline double symmetric_coupling(double w_i, double w_j, float area_i, float f_ij) { return w_i * w_j * (double(area_i) * f_ij); }
// S_ij = M^-1_ij t_j / t_i (i != j, t = sqrt(a rho)) from the sweep's element -M^-1_ij.
inline float transport_entry(float negated_inverse, double t_i, double t_j) { return float(-double(negated_inverse) * t_j / t_i); }
// The diagonal S_ii = sum_l M^-1_il B_li (not M^-1_ii - 1, which cancels in float), in one order
// whatever holds the matrix: row i's terms over each kBlock-column block J, left to right, into
// parts[i blocks + J], then the parts in block order (diagonal_sum). From the lower block (bi, bj),
// bi >= bj, of which term(i, l) (i >= l) gives the term of element (i, l) (0 where either patch
// is dark): row i's part over block bj and, off the diagonal, row l's part over block bi.
template <class Term>
void diagonal_parts(uint32_t n, uint32_t nb, uint32_t bi, uint32_t bj, Term term, double* parts) {
  const uint32_t blocks = (n + nb - 1) / nb, i0 = bi * nb, i1 = std::min(n, i0 + nb), l0 = bj * nb, l1 = std::min(n, l0 + nb);
  for (uint32_t i = i0; i < i1; ++i) {
    double sum = 0.0;
    for (uint32_t l = l0; l < l1; ++l) sum += l <= i ? term(i, l) : term(l, i);
    parts[size_t(i) * blocks + bj] = sum;
  }
  if (bi == bj) return;
  for (uint32_t l = l0; l < l1; ++l) {
    double sum = 0.0;
    for (uint32_t i = i0; i < i1; ++i) sum += term(i, l);
    parts[size_t(l) * blocks + bi] = sum;
  }
}
inline double diagonal_sum(const double* row_parts, uint32_t blocks) {
  double sum = 0.0;
  for (uint32_t b = 0; b < blocks; ++b) sum += row_parts[b];
  return sum;
}

// Reference products for tests and benchmarks: y = S_c x per channel, dense float.
void multiply_dense(const Transport& t, std::span<const glm::vec3> x, std::span<glm::vec3> y);

// Classical radiosity, the paper's baseline: K Jacobi bounces with the float form factors,
// H_0 = H1, H_k+1 = H1 + F (rho H_k), all three channels in one pass over F per bounce. Returns H_K,
// the total irradiance after K bounces (H1 + S H1 with S of bounces = K + 1).
std::vector<glm::vec3> classic_bounces(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1,
                                       uint32_t bounces);

// One frame's S h1 as the one-shot that keeps nothing takes it (methods/patch.cpp; bench oneshot
// times the same): indirect_by_series within series_term_limit, else the dense S of `options`,
// formed into `dense` on the first such call and reused after it. done = false says the dense S
// gave indirect.
SeriesSum one_frame_indirect(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1, const TransportOptions& options,
                             std::shared_ptr<const Transport>& dense);

}  // namespace radiosity
