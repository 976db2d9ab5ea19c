// tests/test_transport.cpp - the multi-bounce matrix S against explicit sums, series and furnaces.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>

#include "fixtures.hpp"
#include "stages/linalg.hpp"
#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "stages/transport.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {

struct Setup {
  Scene scene;
  Patches patches;
  FormFactors f;
};

Setup closed_box(float albedo, glm::vec3 emission, uint32_t budget = 96) {
  Setup s;
  add_box(s.scene, {0, 0, 0}, {1, 1, 1}, add_material(s.scene, glm::vec3(albedo), emission), /*inward=*/true);
  s.scene = finished(s.scene);
  SimplifyOptions so;
  so.patch_budget = budget;
  s.patches = simplify(s.scene, so);
  RayScene rays(s.scene);
  FormFactorOptions fo;
  fo.rays_per_patch = 4096;
  s.f = form_factors(s.patches, rays, fo);
  return s;
}

Setup cornell(uint32_t budget) {
  const Precompute& p = cornell_precompute(budget);
  return Setup{p.scene, p.patches, p.f};
}

// A_c = F diag(rho_c) as doubles.
std::vector<double> coloured(const Setup& s, int c) {
  const uint32_t n = s.f.n;
  std::vector<double> a(size_t(n) * n);
  for (uint32_t i = 0; i < n; ++i)
    for (uint32_t j = 0; j < n; ++j) a[size_t(i) * n + j] = double(s.f(i, j)) * s.patches.albedo[j][c];
  return a;
}

std::vector<double> product(uint32_t n, const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> c(size_t(n) * n, 0.0);
  for (uint32_t i = 0; i < n; ++i)
    for (uint32_t k = 0; k < n; ++k) {
      const double x = a[size_t(i) * n + k];
      if (x == 0.0) continue;
      for (uint32_t j = 0; j < n; ++j) c[size_t(i) * n + j] += x * b[size_t(k) * n + j];
    }
  return c;
}

// S h1 by the dense transport of `bounces` (0: the exact solve), as the frame's product gives it.
std::vector<glm::vec3> dense_product(const Setup& s, std::span<const glm::vec3> h1, uint32_t bounces) {
  TransportOptions to;
  to.bounces = bounces;
  const Transport t = transport(s.f, s.patches, to);
  std::vector<glm::vec3> sh(s.f.n);
  multiply_dense(t, h1, sh);
  return sh;
}

double max_abs_difference(const std::vector<float>& s, const std::vector<double>& ref) {
  double worst = 0.0;
  for (size_t q = 0; q < ref.size(); ++q) worst = std::max(worst, std::abs(double(s[q]) - ref[q]));
  return worst;
}

}  // namespace

TEST_CASE("k-bounce transport matches the explicit sums A + ... + A^(k-1)", "[transport]") {
  const Setup s = cornell(150);
  const uint32_t n = s.f.n;
  for (int c : {0, 2}) {
    const std::vector<double> a = coloured(s, c);
    std::vector<double> sum(size_t(n) * n, 0.0), power = a;
    for (uint32_t k = 2; k <= 9; ++k) {
      for (size_t q = 0; q < sum.size(); ++q) sum[q] += power[q];  // sum = A + ... + A^(k-1)
      power = product(n, power, a);
      if (k != 2 && k != 3 && k != 4 && k != 6 && k != 9) continue;
      TransportOptions o;
      o.bounces = k;
      const Transport t = transport(s.f, s.patches, o);
      CAPTURE(c, k);
      CHECK(max_abs_difference(t.s[c], sum) < 1e-5);
    }
    TransportOptions one;
    one.bounces = 1;
    const Transport t1 = transport(s.f, s.patches, one);
    CHECK(max_abs_difference(t1.s[c], std::vector<double>(size_t(n) * n, 0.0)) == 0.0);  // direct light only
  }
}

TEST_CASE("the exact transport matches a long Neumann series for albedo 0.5", "[transport]") {
  const Setup s = closed_box(0.5f, glm::vec3(0.0f));
  const uint32_t n = s.f.n;
  const std::vector<double> a = coloured(s, 1);
  std::vector<double> sum(size_t(n) * n, 0.0), power = a;
  for (int k = 1; k <= 60; ++k) {  // 0.5^60 ~ 1e-18
    for (size_t q = 0; q < sum.size(); ++q) sum[q] += power[q];
    power = product(n, power, a);
  }
  const Transport t = transport(s.f, s.patches, {});
  CHECK(t.spectral_radius[1] == Approx(0.5).epsilon(0.01));
  CHECK(max_abs_difference(t.s[1], sum) < 1e-5);
}

TEST_CASE("furnace: a closed box of albedo 0.9 and uniform emission has B = E / (1 - rho)", "[transport]") {
  const float rho = 0.9f, radiance = 2.0f;
  const Setup s = closed_box(rho, glm::vec3(radiance));
  const Transport t = transport(s.f, s.patches, {});
  const uint32_t n = s.f.n;
  const std::vector<glm::vec3> h1 = direct_from_emitters(s.f, s.patches);
  std::vector<glm::vec3> indirect(n);
  multiply_dense(t, h1, indirect);
  const float e = float(M_PI) * radiance;  // emitted radiosity
  for (uint32_t i = 0; i < n; ++i) {
    const glm::vec3 b = s.patches.emission[i] * float(M_PI) + s.patches.albedo[i] * (h1[i] + indirect[i]);
    CAPTURE(i);
    REQUIRE(b.g == Approx(e / (1.0f - rho)).epsilon(0.01));
  }
}

TEST_CASE("a closed box of albedo 1 is refused: its transport cannot converge", "[transport]") {
  const Setup s = closed_box(1.0f, glm::vec3(0.0f), 54);
  CHECK_THROWS_WITH(transport(s.f, s.patches, {}), Catch::Matchers::Contains("does not converge"));
  TransportOptions finite;
  finite.bounces = 4;  // a finite sum is always defined
  CHECK_NOTHROW(transport(s.f, s.patches, finite));
}

TEST_CASE("the exact solve on the symmetric form (sweep in float, Cholesky in double) equals the LU solve to float rounding, zero-albedo patches included",
          "[transport]") {
  // Reciprocity makes T A T^-1 symmetric for T = diag(sqrt(a rho)) (radiosity.hpp, TransportSolver).
  // Every 7th patch loses its red albedo, so the red channel takes the block form for rows and
  // columns of zero albedo; green and blue have none. Reference: the Neumann series in double
  // precision, summed until its terms are below 1e-13.
  Setup s = cornell(300);
  REQUIRE(s.f.reciprocal);
  for (size_t i = 0; i < s.patches.size(); i += 7) s.patches.albedo[i].r = 0.0f;
  TransportOptions lu, chol, sweep;
  lu.solver = TransportSolver::kLu;
  chol.solver = TransportSolver::kCholesky;
  sweep.solver = TransportSolver::kSweep;
  const Transport a = transport(s.f, s.patches, lu), b = transport(s.f, s.patches, chol), w = transport(s.f, s.patches, sweep);
  CHECK(!a.cholesky);
  CHECK(b.cholesky);
  CHECK(w.cholesky);
  const uint32_t n = s.f.n;
  for (int c = 0; c < 3; ++c) {
    const std::vector<double> ac = coloured(s, c);
    std::vector<double> ref(size_t(n) * n, 0.0), power = ac;
    for (int k = 0; k < 400; ++k) {
      double largest_term = 0.0;
      for (size_t q = 0; q < ref.size(); ++q) ref[q] += power[q], largest_term = std::max(largest_term, std::abs(power[q]));
      if (largest_term < 1e-13) break;
      power = product(n, power, ac);
    }
    // Per row, sum_j |S_ij - ref_ij| / sum_j ref_ij: the relative error of S x for x = 1; and the
    // worst relative error of a diagonal entry (the one the sweep takes from M^-1 B, not M^-1 - I).
    double worst_lu = 0.0, worst_chol = 0.0, worst_sweep = 0.0, largest = 0.0, diag_lu = 0.0, diag_sweep = 0.0;
    for (uint32_t i = 0; i < n; ++i) {
      double row = 0.0, e_lu = 0.0, e_chol = 0.0, e_sweep = 0.0;
      for (uint32_t j = 0; j < n; ++j) {
        const size_t q = size_t(i) * n + j;
        row += ref[q], largest = std::max(largest, ref[q]);
        e_lu += std::abs(a.s[c][q] - ref[q]), e_chol += std::abs(b.s[c][q] - ref[q]), e_sweep += std::abs(w.s[c][q] - ref[q]);
      }
      if (row > 0.0)
        worst_lu = std::max(worst_lu, e_lu / row), worst_chol = std::max(worst_chol, e_chol / row),
        worst_sweep = std::max(worst_sweep, e_sweep / row);
      const size_t d = size_t(i) * n + i;
      if (ref[d] > 0.0)
        diag_lu = std::max(diag_lu, std::abs(a.s[c][d] - ref[d]) / ref[d]), diag_sweep = std::max(diag_sweep, std::abs(w.s[c][d] - ref[d]) / ref[d]);
    }
    CAPTURE(c, largest, worst_lu, worst_chol, worst_sweep, diag_lu, diag_sweep, max_abs_difference(a.s[c], ref),
            max_abs_difference(b.s[c], ref), max_abs_difference(w.s[c], ref));
    CHECK(max_abs_difference(b.s[c], ref) < 1e-6 * largest);
    CHECK(worst_chol < 1e-6);  // as the LU solve (1.2-1.7e-7 here); float Cholesky gave 5e-4
    CHECK(max_abs_difference(w.s[c], ref) < 1e-6 * largest);
    CHECK(worst_sweep < 1e-6);
    CHECK(diag_sweep < 1e-5);
    if (c == 0)
      for (size_t i = 0; i < n; i += 7)
        for (uint32_t j = 0; j < n; ++j) {
          REQUIRE(b.s[c][size_t(j) * n + i] == 0.0f);  // zero albedo: nothing reflected from i
          REQUIRE(w.s[c][size_t(j) * n + i] == 0.0f);
        }
  }
}

TEST_CASE("the block sweep inverts the second-difference matrix exactly as its closed form, for every block size", "[transport]") {
  // M = tridiag(-1, 2, -1) (n x n) is symmetric positive definite with the known inverse
  // (M^-1)_ij = min(i, j) (n + 1 - max(i, j)) / (n + 1), 1-based (the discrete Green's function of
  // -u'' on n interior points). Block sizes that divide n and that do not, one (every step scalar)
  // and n (one block) exercise each of linalg::sweep_blocks' branches: a pivot block with swept
  // columns before it, rows after it, both (the cross term R2 x R1), and a short last block.
  constexpr uint32_t n = 40;
  for (uint32_t block : {1u, 3u, 7u, 8u, 16u, 40u, 256u}) {
    std::vector<float> m(size_t(n) * n, 0.0f);
    for (uint32_t i = 0; i < n; ++i) {
      m[size_t(i) * n + i] = 2.0f;
      if (i + 1 < n) m[size_t(i) * n + i + 1] = m[size_t(i + 1) * n + i] = -1.0f;
    }
    REQUIRE(linalg::invert_spd_sweep(n, m.data(), block));
    double worst = 0.0;
    for (uint32_t i = 1; i <= n; ++i)
      for (uint32_t j = 1; j <= n; ++j) {
        const double exact = double(std::min(i, j)) * double(n + 1 - std::max(i, j)) / double(n + 1);
        worst = std::max(worst, std::abs(m[size_t(i - 1) * n + (j - 1)] - exact) / exact);
      }
    CAPTURE(block, worst);
    CHECK(worst < 1e-4);  // cond(M) ~ 4 n^2 / pi^2 = 650: a few hundred float roundings at most
  }
}

TEST_CASE("the block sweep refuses a matrix that is not positive definite", "[transport]") {
  // [[1, 2], [2, 1]] has eigenvalues 3 and -1; with one-row blocks the second pivot, 1 - 4 = -3, fails.
  std::vector<float> m = {1.0f, 2.0f, 2.0f, 1.0f};
  CHECK_FALSE(linalg::invert_spd_sweep(2, m.data(), 1));
}

TEST_CASE("classical radiosity after K Jacobi bounces equals H1 + S H1 with S of K + 1 bounces, and the explicit series", "[transport][classic]") {
  // radiosity.hpp, classic_bounces: H_0 = H1, H_k+1 = H1 + A H_k, so H_K = sum_{i=0..K} A^i H1 =
  // H1 + S H1 for S = A + ... + A^K, the transport of bounces = K + 1. Checked against that dense
  // transport and against the series summed here in double. Float rounding of ~200-term dot
  // products repeated K times stays below 1e-6 of the largest value; 1e-5 is the bound (an
  // off-by-one in K changes H by A^(K+1) H1, at K = 8 and albedo <= 0.8 still ~1e-2 of H).
  const Setup s = cornell(200);
  const uint32_t n = s.f.n;
  const std::vector<glm::vec3> h1 = direct_from_emitters(s.f, s.patches);
  for (uint32_t k : {0u, 1u, 4u, 8u}) {
    CAPTURE(n, k);
    const std::vector<glm::vec3> h = classic_bounces(s.f, s.patches, h1, k);
    const std::vector<glm::vec3> sh = dense_product(s, h1, k + 1);
    double top = 0.0, worst_dense = 0.0, worst_series = 0.0;
    for (int c = 0; c < 3; ++c) {
      // The series in double: term_{i+1} = A term_i.
      const std::vector<double> a = coloured(s, c);
      std::vector<double> term(n), sum(n);
      for (uint32_t i = 0; i < n; ++i) term[i] = sum[i] = h1[i][c];
      for (uint32_t b = 0; b < k; ++b) {
        std::vector<double> next(n, 0.0);
        for (uint32_t i = 0; i < n; ++i)
          for (uint32_t j = 0; j < n; ++j) next[i] += a[size_t(i) * n + j] * term[j];
        term = next;
        for (uint32_t i = 0; i < n; ++i) sum[i] += term[i];
      }
      for (uint32_t i = 0; i < n; ++i) {
        top = std::max(top, sum[i]);
        worst_dense = std::max(worst_dense, std::abs(double(h[i][c]) - (double(h1[i][c]) + sh[i][c])));
        worst_series = std::max(worst_series, std::abs(double(h[i][c]) - sum[i]));
      }
    }
    REQUIRE(top > 0.0);
    CAPTURE(worst_dense / top, worst_series / top);
    CHECK(worst_dense / top < 1e-5);
    CHECK(worst_series / top < 1e-5);
  }
}

// indirect_by_series (radiosity.hpp): one frame's S h1 summed term by term, S never formed.
namespace {
// The largest |a - b| over every channel, and the largest |b|.
std::pair<double, double> worst_difference(const std::vector<glm::vec3>& a, const std::vector<glm::vec3>& b) {
  double worst = 0.0, top = 0.0;
  for (size_t i = 0; i < b.size(); ++i)
    for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(double(a[i][c]) - b[i][c])), top = std::max(top, double(std::abs(b[i][c])));
  return {worst, top};
}
}  // namespace

TEST_CASE("one frame's series equals S h1: the exact transport's to float rounding, k bounces' term for term", "[transport][series]") {
  // The exact sum stops where each patch's tail is below 2^-20 of its sum (1e-6); the sweep's S is a few
  // float roundings from the true inverse. 1e-5 of the largest value bounds both; a term too few
  // (k bounces) or an early stop leaves A^k h1, ~1e-2 of it on this box.
  const Setup s = cornell(200);
  const uint32_t n = s.f.n;
  const std::vector<glm::vec3> h1 = direct_from_emitters(s.f, s.patches);
  for (uint32_t k : {0u, 1u, 2u, 5u}) {
    CAPTURE(n, k);
    const std::vector<glm::vec3> sh = dense_product(s, h1, k);
    const SeriesSum sum = indirect_by_series(s.f, s.patches, h1, k, series_term_limit(n));
    CHECK(sum.done);
    if (k > 0) CHECK(sum.terms == k - 1);
    const auto [worst, top] = worst_difference(sum.indirect, sh);
    CHECK(worst <= 1e-5 * top);
    if (k == 0) CHECK(top > 0.0);
  }
}

TEST_CASE("furnace: the series gives B = E / (1 - rho) in a closed box of albedo 0.9", "[transport][series]") {
  const float rho = 0.9f, radiance = 2.0f;
  const Setup s = closed_box(rho, glm::vec3(radiance));
  const std::vector<glm::vec3> h1 = direct_from_emitters(s.f, s.patches);
  const SeriesSum sum = indirect_by_series(s.f, s.patches, h1, 0, series_term_limit(s.f.n));
  REQUIRE(sum.done);
  // Term m is 0.9^m h1 and the indirect sum 9 h1, so the tail 0.9^m 9 h1 falls below 2^-20 of it
  // after log(2^-20) / log(0.9) = 132 terms.
  CAPTURE(sum.terms);
  CHECK(sum.terms >= 125);
  CHECK(sum.terms <= 140);
  const float e = float(M_PI) * radiance;
  for (uint32_t i = 0; i < s.f.n; ++i) {
    const glm::vec3 b = s.patches.emission[i] * float(M_PI) + s.patches.albedo[i] * (h1[i] + sum.indirect[i]);
    CAPTURE(i);
    REQUIRE(b.g == Approx(e / (1.0f - rho)).epsilon(0.01));
  }
}

TEST_CASE("the series is refused where the light it sums cannot converge (albedo 1, closed), and stops at its term limit saying so", "[transport][series]") {
  const Setup s = closed_box(1.0f, glm::vec3(1.0f), 54);
  const std::vector<glm::vec3> h1 = direct_from_emitters(s.f, s.patches);
  // Refused within the row's term limit (256 here), not left to run to it.
  CHECK_THROWS_WITH(indirect_by_series(s.f, s.patches, h1, 0, series_term_limit(s.f.n)), Catch::Matchers::Contains("does not converge"));
  CHECK(indirect_by_series(s.f, s.patches, h1, 4, 100000).terms == 3);  // a finite sum is always defined
  const Setup half = closed_box(0.5f, glm::vec3(1.0f));
  const std::vector<glm::vec3> h = direct_from_emitters(half.f, half.patches);
  const SeriesSum cut = indirect_by_series(half.f, half.patches, h, 0, 3);
  CHECK(!cut.done);
  CHECK(cut.terms == 3);
  // k bounces beyond the limit are known at once, before any product.
  const SeriesSum many = indirect_by_series(half.f, half.patches, h, 300, 256);
  CHECK(!many.done);
  CHECK(many.terms == 0);
  // A direct light that is not finite is refused, not summed into NaN.
  std::vector<glm::vec3> bad = h;
  bad[0].g = std::nanf("");
  CHECK_THROWS_WITH(indirect_by_series(half.f, half.patches, bad, 0, 256), Catch::Matchers::Contains("not finite"));
}
