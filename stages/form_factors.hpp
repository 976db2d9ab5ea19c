// form_factors.hpp - the form-factor estimator's pieces (stages/form_factors.cpp), shared with the
// final gather and the distributed precompute, and the dense stages' memory check (stages/memory.cpp).
#pragma once

#include <glm/glm.hpp>

#include <algorithm>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// form_factors (radiosity.hpp), the estimator in full.
// Estimator: cosine-weighted hemisphere shooting (Malley's method; Cohen & Wallace, "Radiosity and
// Realistic Image Synthesis", sec. 4.9.4): R rays leave patch i from points stratified over its
// clipped geometry, in a stratified cosine-weighted distribution around the local surface normal
// (positions and directions paired as a Latin hypercube); a ray that hits the front of patch j adds
// 1/R to F_ij. F_ij is then an unbiased estimate of the area-to-area form factor, with visibility
// exact (Embree on the full-resolution triangles), no singularity for touching patches, never
// negative, and row sums <= 1 by construction (a ray is counted once). Rays that hit a back face are
// absorbed: patches are one-sided.
// With symmetrize, each pair is replaced by the mean of its two estimates, G = (A_i F_ij + A_j F_ji)/2,
// F_ij = G / A_i, F_ji = G / A_j (exact reciprocity, lower variance); then a symmetric diagonal
// scaling F_ij <- x_i x_j F_ij (Sinkhorn-Knopp) brings every row sum back to the patch's own
// estimate of the energy that does not escape (1 in a closed room), keeping reciprocity exact.
// Deterministic for a seed, whatever the thread count (one RNG stream per patch).
// Throws Error when n x n floats would not fit in available memory (message suggests --patches).

struct Ray;
struct Hit;
struct Rng;

// One step of the symmetric Sinkhorn-Knopp scaling that restores the row sums r after the
// reciprocity average (Knight 2008): x_i <- x_i sqrt(r_i / (x_i (F x)_i)) for fx = F x, rows with
// nothing to scale left alone. Returns the largest relative row-sum error before the step.
double sinkhorn_step(std::span<double> x, std::span<const double> fx, std::span<const double> row_sum);

// The sums over a row of F in one order on every process grid (the distributed form factors sum
// the same parts on the ranks that hold them, dist::form_factors): each block of kSumBlock columns
// (the grid's nb) left to right, then the blocks' parts in order. term(j): the row's term j.
constexpr uint32_t kSumBlock = 256;
template <class Term>
double blocked_sum(uint32_t n, Term term) {
  double total = 0.0;
  for (uint32_t j0 = 0; j0 < n; j0 += kSumBlock) {
    double part = 0.0;
    for (uint32_t j = j0; j < std::min(n, j0 + kSumBlock); ++j) part += term(j);
    total += part;
  }
  return total;
}

// The estimator's pieces, shared with the distributed precompute (distributed/distributed.hpp), which computes
// each rank's rows with them: the strata per axis s for n patches (s x s rays per patch, at least
// rays_per_patch or max(1024, 4 n)), and row i of F before symmetrisation, written to row[0, n),
// with the patch's sky fraction in *sky; returns the rays that hit a back face. Row i depends on
// (patches, scene, i, s, seed) only, so any process computes the same row. The scratch holds the
// rays, hits and counts between calls (Ray and Hit are complete in stages/visibility.hpp).
struct FormFactorScratch {
  std::vector<Ray> rays;
  std::vector<Hit> hits;
  std::vector<uint32_t> counts, perm;
};
uint32_t form_factor_strata(uint32_t n, const FormFactorOptions& options);
uint64_t form_factor_row(const Patches& patches, const RayScene& rays, uint32_t i, uint32_t s, uint64_t seed,
                         FormFactorScratch& scratch, float* row, float* sky);

// The rays form_factors casts from patch i (the final gather casts them from its receivers): s x s
// of them, ray k from the k-th of s^2 equal-area strata of the patch's clipped geometry, leaving in
// direction stratum perm(k) of an s x s grid of the unit square (jittered, perm random) warped to
// the cosine-weighted hemisphere, tnear = eps. `perm` is scratch; `out` gets the rays (unit
// directions) and `cosines`, when given, each one's cosine to the normal where it starts.
void cosine_rays(const Patches& patches, uint32_t i, uint32_t s, float eps, Rng& rng, std::vector<uint32_t>& perm,
                 std::vector<Ray>& out, std::vector<float>* cosines = nullptr);

// Bytes the dense stages need for n patches, and the memory available now: /proc/meminfo's
// MemAvailable shared among `sharers` processes (the ranks of one node), and at most what this
// process's address-space limit (ulimit -v) leaves beside what it maps already.
size_t available_memory_bytes(uint32_t sharers = 1);
void check_memory(uint64_t bytes_needed, const std::string& what);

}  // namespace radiosity
