// transport.cpp - paper 3.1 step 3 (and 2.1): the multi-bounce matrix S per colour channel, a
// geometric series of A = F diag(rho) for k bounces or the exact (I - A)^-1, and classical radiosity.
#include "radiosity.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <sys/resource.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <fstream>
#include <sstream>
#include <numeric>
#include <tuple>

#include "gl/shading.hpp"
#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "stages/form_factors.hpp"
#include "stages/transport.hpp"

namespace radiosity {

// =============================================================================================
// Stage 3: multi-bounce transport (paper 2.1, 3.1 step 3)
// =============================================================================================

namespace {

// One float row against a double vector, summed in double in SIMD lanes (target_clones, as dot1
// below): a single running sum waits on each addition in turn (120 such products of 4,491 x 4,491,
// the power iterations' of Sponza's three channels, took 0.8 s of its transport).
__attribute__((target_clones("avx512f", "avx2", "default"))) double dot_mixed(const float* row, const double* x, uint32_t n) {
  double a = 0.0;
#pragma omp simd reduction(+ : a)
  for (uint32_t j = 0; j < n; ++j) a += double(row[j]) * x[j];
  return a;
}

// y = M x for a dense row-major n x n matrix, rows in parallel.
void matvec(uint32_t n, const float* m, const double* x, double* y) {
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i) y[i] = dot_mixed(m + size_t(i) * n, x, n);
  });
}

// Perron root of a non-negative matrix by power iteration from the all-ones vector; the estimate
// |A x| / |x| approaches it from below for non-negative A.
double spectral_radius(uint32_t n, const float* a, int iterations) {
  std::vector<double> x(n, 1.0), y(n);
  double rho = 0.0;
  for (int it = 0; it < iterations; ++it) {
    matvec(n, a, x.data(), y.data());
    rho = power_step(x, y);
    if (rho == 0.0) break;
  }
  return rho;
}

}  // namespace

namespace {

// The symmetric form's index sets for channel c (TransportSolver in radiosity.hpp).
struct SymmetricForm {
  std::vector<uint32_t> lit, dark;  // P (albedo > 0) and Z, ascending
  std::vector<double> t;            // t_k = sqrt(a_k rho_k) over P
  std::vector<double> w;            // w_k = sqrt(rho_k / a_k) over P: B_kl = w_k w_l g_kl
};

SymmetricForm symmetric_form(const Patches& patches, int c) {
  SymmetricForm p;
  for (uint32_t i = 0; i < patches.size(); ++i) (patches.albedo[i][c] > 0.0f ? p.lit : p.dark).push_back(i);
  for (uint32_t i : p.lit) {
    p.t.push_back(std::sqrt(double(patches.area[i]) * patches.albedo[i][c]));
    p.w.push_back(std::sqrt(double(patches.albedo[i][c]) / patches.area[i]));
  }
  return p;
}

// M = I - B over P (m x m, row-major, into out), B_kl = w_k w_l (a_i F_ij + a_j F_ji) / 2 for i = P_k,
// j = P_l: the mean of the two triangles, equal to float rounding, so M is exactly symmetric. In
// 64 x 64 tiles, so that the transposed read F_ji stays in cache. T: float for the sweep, double for
// the Cholesky reference.
template <class T>
void symmetric_matrix(const FormFactors& f, const Patches& patches, const SymmetricForm& p, T* out) {
  const uint32_t n = f.n, m = uint32_t(p.lit.size());
  constexpr uint32_t kTile = 64;
  const uint32_t tiles = (m + kTile - 1) / kTile;
  tbb::parallel_for(uint32_t(0), tiles * tiles, [&](uint32_t tile) {
    const uint32_t bk = tile / tiles * kTile, bl = tile % tiles * kTile;
    for (uint32_t k = bk; k < std::min(m, bk + kTile); ++k) {
      const uint32_t i = p.lit[k];
      const double a_i = patches.area[i];
      for (uint32_t l = bl; l < std::min(m, bl + kTile); ++l) {
        const uint32_t j = p.lit[l];
        const double g = 0.5 * (a_i * f.f[size_t(i) * n + j] + double(patches.area[j]) * f.f[size_t(j) * n + i]);
        out[size_t(k) * m + l] = T((k == l ? 1.0 : 0.0) - p.w[k] * p.w[l] * g);
      }
    }
  });
}

// The exact S of channel c on the symmetric form (TransportSolver in radiosity.hpp), from F and the
// caller's A = F diag(rho_c) in `a`; S goes to `s` (n x n). Peak: m^2 doubles for the factorisation.
// *lit: the patches of non-zero albedo (the order of the factorisation).
bool exact_symmetric(const FormFactors& f, const Patches& patches, int c, const std::vector<float>& a, std::vector<float>& s,
                     uint32_t* lit_count) {
  const uint32_t n = f.n;
  const SymmetricForm p = symmetric_form(patches, c);
  const std::vector<uint32_t>& lit = p.lit;
  const std::vector<uint32_t>& dark = p.dark;
  const std::vector<double>& t = p.t;
  const uint32_t m = uint32_t(lit.size());
  *lit_count = m;
  std::vector<double> mm(size_t(m) * m);
  symmetric_matrix(f, patches, p, mm.data());
  if (!linalg::invert_spd(m, mm.data())) return false;
  s.assign(size_t(n) * n, 0.0f);
  // S_ij = Minv_kl t_l / t_k - delta_ij on P x P.
  tbb::parallel_for(uint32_t(0), m, [&](uint32_t k) {
    float* row = &s[size_t(lit[k]) * n];
    const double* mk = &mm[size_t(k) * m];
    for (uint32_t l = 0; l < m; ++l) row[lit[l]] = float((mk[l] - (k == l ? 1.0 : 0.0)) * t[l] / t[k]);
  });
  // Rows of Z: S_iP = A_iP (I - A_PP)^-1 = ((A_iP T^-1) Minv) T, row by row.
  tbb::parallel_for(size_t(0), dark.size(), [&](size_t r) {
    std::vector<double> x(m), y(m, 0.0);
    for (uint32_t l = 0; l < m; ++l) x[l] = a[size_t(dark[r]) * n + lit[l]] / t[l];
    for (uint32_t l = 0; l < m; ++l)
      if (x[l] != 0.0)
        for (uint32_t q = 0; q < m; ++q) y[q] += x[l] * mm[size_t(l) * m + q];
    float* row = &s[size_t(dark[r]) * n];
    for (uint32_t l = 0; l < m; ++l) row[lit[l]] = float(y[l] * t[l]);
  });
  return true;
}

// Perron root of B = I - M (non-negative, similar to A_PP, whose eigenvalues with 0 are A's: A's
// columns over Z are zero) by power iteration, as spectral_radius.
double spectral_radius_symmetric(uint32_t m, const float* mm, int iterations) {
  std::vector<double> x(m, 1.0), y(m);
  double rho = 0.0;
  for (int it = 0; it < iterations && m > 0; ++it) {
    matvec(m, mm, x.data(), y.data());
    for (uint32_t k = 0; k < m; ++k) y[k] = x[k] - y[k];
    rho = power_step(x, y);
    if (rho == 0.0) break;
  }
  return rho;
}

// S of channel c by the block sweep (TransportSolver::kSweep), into s (n x n, row-major): the same
// steps as the distributed transport (dist::transport), with the same helpers (transport.hpp) and
// the same one-block calls (linalg::sweep_blocks, multiply_blocks), so that S comes out in the same
// bits: M = I - B over all n patches (a dark patch's row and column the identity's) from F's lower
// triangle, swept to -M^-1 in place; the diagonal from S = M^-1 B; the rest spread from the lower
// triangle; rows of Z from S_ZP = A_ZP (I + S_PP). Returns false when M is not positive definite.
bool sweep_channel(const FormFactors& f, const Patches& patches, int c, std::vector<float>& s, double* radius) {
  const uint32_t n = f.n, nb = linalg::kBlock, blocks = (n + nb - 1) / nb;
  std::vector<double> t(n), w(n);
  std::vector<uint32_t> dark;
  std::vector<uint8_t> lit(n);
  for (uint32_t i = 0; i < n; ++i) {
    const double rho = patches.albedo[i][c];
    t[i] = std::sqrt(double(patches.area[i]) * rho);
    w[i] = std::sqrt(rho / double(patches.area[i]));
    lit[i] = patches.albedo[i][c] > 0.0f;
    if (!lit[i]) dark.push_back(i);
  }
  const auto fij = [&](uint32_t i, uint32_t j) { return f.f[size_t(i) * n + j]; };
  // M, symmetric: element (i, j) from F's lower element (max, min), both triangles written (the
  // power iteration reads whole rows).
  s.resize(size_t(n) * n);
  constexpr uint32_t kTile = 64;
  const uint32_t tiles = (n + kTile - 1) / kTile;
  tbb::parallel_for(uint32_t(0), tiles * tiles, [&](uint32_t tile) {
    const uint32_t bi = tile / tiles * kTile, bj = tile % tiles * kTile;
    for (uint32_t i = bi; i < std::min(n, bi + kTile); ++i)
      for (uint32_t j = bj; j < std::min(n, bj + kTile); ++j) {
        const uint32_t hi = std::max(i, j), lo = std::min(i, j);
        double value = i == j ? 1.0 : 0.0;
        if (lit[hi] && lit[lo]) value -= symmetric_coupling(w[hi], w[lo], patches.area[hi], fij(hi, lo));
        s[size_t(i) * n + j] = float(value);
      }
  });
  *radius = spectral_radius_symmetric(n, s.data(), 40);
  if (*radius >= 1.0 - 1e-4) return true;  // the caller refuses it
  if (!linalg::sweep_lower(n, s.data(), nb)) return false;
  // Column-major from here: element (i, j) at j n + i; the lower triangle holds -M^-1.
  const auto raw = [&](uint32_t i, uint32_t j) { return s[size_t(j) * n + i]; };
  std::vector<double> parts(size_t(n) * blocks, 0.0), diagonal(n);
  std::vector<std::pair<uint32_t, uint32_t>> lower;
  for (uint32_t bj = 0; bj < blocks; ++bj)
    for (uint32_t bi = bj; bi < blocks; ++bi) lower.push_back({bi, bj});
  tbb::parallel_for(size_t(0), lower.size(), [&](size_t k) {
    diagonal_parts(n, nb, lower[k].first, lower[k].second,
                   [&](uint32_t i, uint32_t l) {
                     return lit[i] && lit[l] ? -double(raw(i, l)) * symmetric_coupling(w[i], w[l], patches.area[i], fij(i, l)) : 0.0;
                   },
                   parts.data());
  });
  for (uint32_t i = 0; i < n; ++i) diagonal[i] = diagonal_sum(&parts[size_t(i) * blocks], blocks);
  // S off the diagonal from the lower triangle, each pair (i, j), i > j, read once and both
  // entries written: row-major when no rows of Z follow, else column-major (the rows of Z are
  // made on it, as the ranks make them), transposed at the end.
  const bool column_major = !dark.empty();
  tbb::parallel_for(uint32_t(0), tiles, [&](uint32_t ti) {
    for (uint32_t tj = 0; tj <= ti; ++tj)
      for (uint32_t i = ti * kTile; i < std::min(n, (ti + 1) * kTile); ++i)
        for (uint32_t j = tj * kTile; j < std::min(ti == tj ? i : n, (tj + 1) * kTile); ++j) {
          const float v = raw(i, j);
          const bool both = lit[i] && lit[j];
          const float sij = both ? transport_entry(v, t[i], t[j]) : 0.0f, sji = both ? transport_entry(v, t[j], t[i]) : 0.0f;
          s[column_major ? size_t(j) * n + i : size_t(i) * n + j] = sij;
          s[column_major ? size_t(i) * n + j : size_t(j) * n + i] = sji;
        }
  });
  for (uint32_t i = 0; i < n; ++i) s[size_t(i) * n + i] = lit[i] ? float(diagonal[i]) : 0.0f;
  if (!column_major) return true;
  // Rows of Z: S_ZP = A_ZP (I - A_PP)^-1 = A_ZP (I + S_PP); A's columns of Z are zero and so are S's
  // rows of Z so far, so Y = X + X S over all columns with X = A_Z (z x n, column-major).
  const uint32_t z = uint32_t(dark.size());
  std::vector<float> x(size_t(z) * n), y;
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t l) {
    for (uint32_t r = 0; r < z; ++r) x[size_t(l) * z + r] = fij(dark[r], l) * patches.albedo[l][c];
  });
  y = x;
  struct Product {
    const float *a, *b;
    float* c;
    uint32_t z, n, nb;
    bool holds(uint32_t, uint32_t) const { return true; }
    void share(uint32_t) const {}
    const float* a_block(uint32_t i, uint32_t k) const { return a + size_t(k) * nb * z + size_t(i) * nb; }
    const float* b_block(uint32_t k, uint32_t j) const { return b + size_t(j) * nb * n + size_t(k) * nb; }
    float* c_block(uint32_t i, uint32_t j) const { return c + size_t(j) * nb * z + size_t(i) * nb; }
    int lda() const { return int(z); }
    int ldb() const { return int(n); }
    int ldc() const { return int(z); }
  } product{x.data(), s.data(), y.data(), z, n, nb};
  {
    linalg::OneThread one;
    linalg::multiply_blocks(z, n, nb, true, product);
  }
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t l) {
    for (uint32_t r = 0; r < z; ++r) s[size_t(l) * n + dark[r]] = y[size_t(l) * z + r];
  });
  linalg::transpose_square(n, s.data());
  return true;
}

}  // namespace

uint64_t transport_bytes(uint32_t n, const TransportOptions& options) {
  const bool sweep = options.bounces == 0 && options.solver == TransportSolver::kSweep;
  return uint64_t(sweep ? 3 : 6) * n * n * sizeof(float);
}

Transport transport(const FormFactors& f, const Patches& patches, const TransportOptions& options) {
  assert(f.n == patches.size());
  const uint32_t n = f.n;
  const size_t nn = size_t(n) * n;
  Transport out;
  out.n = n;
  out.bounces = options.bounces;
  const bool sweep = options.bounces == 0 && options.solver == TransportSolver::kSweep;
  const bool symmetric = options.bounces == 0 && options.solver == TransportSolver::kCholesky;
  if ((sweep || symmetric) && !f.reciprocal)
    throw Error("the symmetric transport (Cholesky or sweep) needs reciprocal, symmetrised form factors");
  // Beside the caller's F (already taken from the memory available): the sweep holds the three
  // results (each channel's M in its own) and the rows of zero albedo, X and Y (2 z n floats); the others
  // three results and three work matrices (A, the work matrix, the power; the Cholesky solve's
  // A and m^2 <= n^2 doubles are two of them).
  uint64_t needed = transport_bytes(n, options);
  if (sweep) {
    uint64_t dark_rows = 0;
    for (int c = 0; c < 3; ++c) {
      uint64_t z = 0;
      for (uint32_t i = 0; i < n; ++i) z += patches.albedo[i][c] > 0.0f ? 0 : 1;
      dark_rows = std::max(dark_rows, 2 * z * n);
    }
    needed += dark_rows * sizeof(float);
  }
  check_memory(needed, "the transport matrices (" + std::to_string(n) + " patches)");
  std::vector<float> a(sweep ? 0 : nn), work(symmetric || sweep ? 0 : nn), power(symmetric || sweep ? 0 : nn);
  const auto t0 = std::chrono::steady_clock::now();
  Progress progress("transport", 3, options.progress);
  // The series converges only if the spectral radius is below 1 (Neumann series).
  const auto check_converges = [&](int c) {
    if (out.spectral_radius[c] >= 1.0 - 1e-4)
      throw Error("the transport does not converge: spectral radius of F diag(albedo) is " + std::to_string(out.spectral_radius[c]) +
                  " in channel " + "RGB"[c] + " (albedo 1 in a closed scene); lower the albedo or use --bounces K");
  };
  for (int c = 0; c < 3; ++c) {
    std::vector<float>& s = out.s[c];
    if (sweep) {
      // The symmetric form in single precision (TransportSolver::kSweep): M = I - B built in S's own
      // storage, swept to M^-1 there and spread to S; no A.
      if (!sweep_channel(f, patches, c, s, &out.spectral_radius[c])) throw Error("the transport matrix I - A is not positive definite");
      check_converges(c);
      // The sweep of all n x n (dark rows and columns too) and the product of the z rows of Z.
      const double z = double(std::count_if(patches.albedo.begin(), patches.albedo.end(), [&](const glm::vec3& a) { return !(a[c] > 0.0f); }));
      out.gflop += (double(n) * n * n + 2.0 * z * n * n) * 1e-9;
      out.cholesky = true;
      progress.advance();
      continue;
    }
    // A_c = F diag(rho_c).
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      for (uint32_t j = 0; j < n; ++j) a[size_t(i) * n + j] = f.f[size_t(i) * n + j] * patches.albedo[j][c];
    });
    out.spectral_radius[c] = spectral_radius(n, a.data(), 40);
    if (options.bounces == 0) {
      check_converges(c);
      if (symmetric) {
        // The symmetric form (TransportSolver above): S = T^-1 (I - B)^-1 T - I on the patches P of
        // non-zero albedo, S_iP = A_iP (I - A_PP)^-1 for the rest, columns of the rest 0.
        uint32_t lit = 0;
        if (!exact_symmetric(f, patches, c, a, s, &lit)) throw Error("the transport matrix I - A is not positive definite");
        const double m = lit;
        out.gflop += (m * m * m + 2.0 * (double(n) - m) * m * m) * 1e-9;  // double-precision flops
        out.cholesky = true;
      } else {
        // S = (I - A)^-1 A: one LU solve with A as the right-hand side (2/3 n^3 + 2 n^3 flops).
        s = a;
        for (size_t k = 0; k < nn; ++k) work[k] = -a[k];
        for (uint32_t i = 0; i < n; ++i) work[size_t(i) * n + i] += 1.0f;
        if (!linalg::solve_commuting(n, work.data(), s.data())) throw Error("the transport matrix I - A is singular");
        out.gflop += (2.0 / 3.0 + 2.0) * double(n) * n * n * 1e-9;
      }
    } else if (options.bounces == 1) {
      s.assign(nn, 0.0f);
    } else {
      // Q_m = A + ... + A^m with m = k - 1, by binary powering from the top bit of m:
      // doubling Q_2m = Q_m + A^m Q_m, A^2m = (A^m)^2; increment Q_m+1 = A (I + Q_m), A^m+1 = A A^m.
      // Column-major from here, as the distributed product holds its blocks, and every product by
      // linalg::multiply_blocked: the same bits as the ranks' (dist::multiply). Transposed back at the end.
      const uint32_t m = options.bounces - 1;
      int top = 31;
      while (!(m >> top & 1u)) --top;
      linalg::transpose_square(n, a.data());
      s = a;      // Q_1
      power = a;  // A^1
      for (int bit = top - 1; bit >= 0; --bit) {
        const bool last = bit == 0;  // the increment step below needs only A, not A^2m
        linalg::multiply_blocked(n, power.data(), s.data(), work.data());
        for (size_t k = 0; k < nn; ++k) s[k] += work[k];
        out.gflop += 2.0 * double(n) * n * n * 1e-9;
        if (!last) {
          linalg::multiply_blocked(n, power.data(), power.data(), work.data());
          std::swap(power, work);
          out.gflop += 2.0 * double(n) * n * n * 1e-9;
        }
        if (m >> bit & 1u) {
          for (uint32_t i = 0; i < n; ++i) s[size_t(i) * n + i] += 1.0f;  // I + Q_m
          linalg::multiply_blocked(n, a.data(), s.data(), work.data());
          std::swap(s, work);
          out.gflop += 2.0 * double(n) * n * n * 1e-9;
          if (bit > 0) {
            linalg::multiply_blocked(n, a.data(), power.data(), work.data());
            std::swap(power, work);
            out.gflop += 2.0 * double(n) * n * n * 1e-9;
          }
        }
      }
      linalg::transpose_square(n, s.data());
    }
    progress.advance();
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

namespace {
// Three dot products of one float row with three vectors. target_clones picks AVX-512, AVX2 or
// baseline SSE2 code at load time, so the default x86-64 build still uses the wide units.
__attribute__((target_clones("avx512f", "avx2", "default"))) void dot3(const float* row, const float* x0,
                                                                        const float* x1, const float* x2, uint32_t n,
                                                                        float out[3]) {
  float a = 0.0f, b = 0.0f, c = 0.0f;
#pragma omp simd reduction(+ : a, b, c)
  for (uint32_t j = 0; j < n; ++j) {
    a += row[j] * x0[j];
    b += row[j] * x1[j];
    c += row[j] * x2[j];
  }
  out[0] = a, out[1] = b, out[2] = c;
}

__attribute__((target_clones("avx512f", "avx2", "default"))) float dot1(const float* row, const float* x, uint32_t n) {
  float a = 0.0f;
#pragma omp simd reduction(+ : a)
  for (uint32_t j = 0; j < n; ++j) a += row[j] * x[j];
  return a;
}
}  // namespace

void multiply_dense(const Transport& t, std::span<const glm::vec3> x, std::span<glm::vec3> y) {
  assert(x.size() == t.n && y.size() == t.n);
  const uint32_t n = t.n;
  std::vector<float> xs[3];
  for (int c = 0; c < 3; ++c) {
    xs[c].resize(n);
    for (uint32_t j = 0; j < n; ++j) xs[c][j] = x[j][c];
  }
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i)
      for (int c = 0; c < 3; ++c) y[i][c] = dot1(t.s[c].data() + size_t(i) * n, xs[c].data(), n);
  });
}

namespace {
// One reflection through F for the three channels in one pass: y_i = sum_j F_ij rho_j x_j
// (classic_bounces' and indirect_by_series' step). b is the caller's work space (rho x per channel,
// structure of arrays for dot3).
void reflect_once(const FormFactors& f, const Patches& patches, const std::vector<glm::vec3>& x, std::vector<float> (&b)[3],
                  std::vector<glm::vec3>& y) {
  const uint32_t n = f.n;
  for (auto& v : b) v.resize(n);
  y.resize(n);
  for (uint32_t j = 0; j < n; ++j)
    for (int c = 0; c < 3; ++c) b[c][j] = patches.albedo[j][c] * x[j][c];
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      float acc[3];
      dot3(f.f.data() + size_t(i) * n, b[0].data(), b[1].data(), b[2].data(), n, acc);
      y[i] = glm::vec3(acc[0], acc[1], acc[2]);
    }
  });
}
}  // namespace

std::vector<glm::vec3> classic_bounces(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1,
                                       uint32_t bounces) {
  const uint32_t n = f.n;
  assert(h1.size() == n);
  std::vector<glm::vec3> h(h1.begin(), h1.end()), next(n);
  std::vector<float> b[3];
  for (uint32_t k = 0; k < bounces; ++k) {
    reflect_once(f, patches, h, b, next);  // H_k+1 = H1 + F (rho H_k)
    for (uint32_t i = 0; i < n; ++i) h[i] = h1[i] + next[i];
  }
  return h;
}

SeriesSum indirect_by_series(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1, uint32_t bounces,
                             uint32_t max_terms) {
  constexpr double kSeriesTolerance = 0x1p-20;  // of each patch's sum, per channel: ~1e-6, the sweep's S to a few roundings
  const uint32_t n = f.n;
  assert(h1.size() == n && patches.size() == n);
  SeriesSum out;
  out.indirect.assign(n, glm::vec3(0.0f));
  for (const glm::vec3& x : h1)
    if (!std::isfinite(x.r) || !std::isfinite(x.g) || !std::isfinite(x.b)) throw Error("the direct light on the patches is not finite (NaN or infinity): the light overflows 32-bit floats; lower the lights' intensity or the emitters' radiance");
  const uint32_t wanted = bounces == 0 ? UINT32_MAX : bounces - 1;  // products: k - 1 terms, or until the tail is below rounding
  if (bounces != 0 && wanted > max_terms) {  // known at once: the caller forms S
    out.done = false;
    return out;
  }
  std::vector<float> b[3];  // reflect_once's work space
  std::vector<glm::vec3> term(h1.begin(), h1.end()), next(n);
  std::vector<glm::dvec3> sum(n, glm::dvec3(0.0));  // summed in double: ~100 terms, each rounded once
  // The area-weighted 1-norm of a term (all terms are non-negative): with reciprocal F it shrinks
  // by at most the largest albedo a term, sum_i a_i (A x)_i = sum_j rho_j a_j x_j sum_i F_ji, so its
  // ratio tracks the spectral radius from the first terms (the plain 1-norm can grow at first).
  auto norm = [&](const std::vector<glm::vec3>& v) {
    glm::dvec3 s(0.0);
    for (uint32_t i = 0; i < n; ++i) s += double(patches.area[i]) * glm::abs(glm::dvec3(v[i]));
    return s;
  };
  glm::dvec3 previous = norm(term);
  int below = 0;  // consecutive terms whose tail was below the tolerance everywhere
  while (out.terms < wanted) {
    if (out.terms == max_terms) {
      out.done = false;
      break;
    }
    reflect_once(f, patches, term, b, next);  // term m = F (rho term m-1)
    std::swap(term, next);
    ++out.terms;
    for (uint32_t i = 0; i < n; ++i) sum[i] += glm::dvec3(term[i]);
    if (bounces != 0) continue;
    // The tail left after this term, |term| (r + r^2 + ...) = |term| r / (1 - r) with r the ratio of
    // the last two terms' norms per channel, against every patch's own sum: a patch that only the
    // fifth bounce reaches is summed as closely as a lit one. Two terms in a row must pass, so that
    // a stop cannot fall where the light is still reaching patches it had not reached.
    const glm::dvec3 now = norm(term);
    glm::dvec3 tail(0.0);
    bool small = true;
    for (int c = 0; c < 3; ++c) {
      if (now[c] == 0.0) continue;  // this channel's light is all summed (or there was none)
      const double r = now[c] / previous[c];
      if (out.terms >= 40 && r >= 1.0 - 1e-4)
        throw Error("the transport does not converge: spectral radius of F diag(albedo) is about " + std::to_string(r) + " in channel " +
                    "RGB"[c] + " (albedo 1 in a closed scene); lower the albedo or use --bounces K");
      if (!(r < 1.0)) small = false;
      else tail[c] = r / (1.0 - r);
    }
    for (uint32_t i = 0; i < n && small; ++i)
      for (int c = 0; c < 3; ++c)
        if (double(term[i][c]) * tail[c] > kSeriesTolerance * sum[i][c]) small = false;
    previous = now;
    below = small ? below + 1 : 0;
    if (below == 2) break;
  }
  for (uint32_t i = 0; i < n; ++i) out.indirect[i] = glm::vec3(sum[i]);
  return out;
}

SeriesSum one_frame_indirect(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1, const TransportOptions& options,
                             std::shared_ptr<const Transport>& dense) {
  SeriesSum sum = indirect_by_series(f, patches, h1, options.bounces, series_term_limit(f.n));
  if (sum.done) return sum;
  if (!dense) dense = std::make_shared<const Transport>(transport(f, patches, options));
  sum.indirect.resize(h1.size());
  multiply_dense(*dense, h1, sum.indirect);
  return sum;
}

}  // namespace radiosity
