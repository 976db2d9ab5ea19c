// tests/test_compression.cpp - BC1 codec, log scale, reordering and the compressed product.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <numeric>

#include "ci.hpp"
#include "fixtures.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/transport.hpp"
#include "stages/product.hpp"
#include "methods/metrics.hpp"
#include "stages/bc1.hpp"
#include "stages/compression.hpp"

using namespace radiosity;
using namespace radiosity::test;

namespace {
uint64_t make_block(uint32_t c0, uint32_t c1, uint32_t indices) { return uint64_t(indices) << 32 | uint64_t(c1) << 16 | c0; }
}  // namespace

TEST_CASE("the BC1 palette follows llvmpipe's rounding", "[bc1]") {
  uint8_t pal[4][3];
  bc1_palette(make_block(0xFFFF, 0x0000, 0), pal);  // white to black
  // c2 = 255 + (85 * -255 >> 8) = 255 - 85, c3 = 255 + (170 * -255 >> 8) = 255 - 170 (shifts floor)
  CHECK(int(pal[2][0]) == 170);
  CHECK(int(pal[3][0]) == 85);
  bc1_palette(make_block(0x0001, 0x0000, 0), pal);  // blue 1 (expands to 8) over black
  CHECK(int(pal[0][2]) == 8);
  CHECK(int(pal[2][2]) == 8 + ((85 * -8) >> 8));
  // colour0 <= colour1 is 3-colour mode: c2 the mean, c3 black.
  bc1_palette(make_block(0x0000, 0xFFFF, 0), pal);
  CHECK(int(pal[2][1]) == 127);
  CHECK(int(pal[3][1]) == 0);
}

TEST_CASE("BC1 encoding reproduces blocks that its palette can represent exactly", "[bc1]") {
  for (Encoder enc : {Encoder::kOwn, Encoder::kStb}) {
    CAPTURE(encoder_name(enc));
    // Two colours that 565 represents exactly (bit-replicated), in a checkerboard.
    const uint8_t a[3] = {255, 130, 66}, b[3] = {0, 32, 16};  // r5 31 / 0, g6 32 / 8, b5 8 / 2
    uint8_t tex[16][3], dec[16][3];
    for (int k = 0; k < 16; ++k) std::memcpy(tex[k], ((k + k / 4) & 1) ? a : b, 3);
    const uint64_t block = bc1_encode(tex, enc);
    CHECK((block & 0xFFFF) > (block >> 16 & 0xFFFF));  // 4-colour mode
    bc1_decode(block, dec);
    for (int k = 0; k < 16; ++k)
      for (int c = 0; c < 3; ++c) REQUIRE(int(dec[k][c]) == int(tex[k][c]));
    // A flat representable colour, black and white: exact, still in 4-colour mode.
    for (int v : {0, 255, 132}) {
      for (auto& t : tex) t[0] = t[2] = uint8_t(v == 132 ? 132 : v), t[1] = uint8_t(v == 132 ? 130 : v);  // 132 = r5 16
      const uint64_t flat = bc1_encode(tex, enc);
      CHECK((flat & 0xFFFF) > (flat >> 16 & 0xFFFF));
      bc1_decode(flat, dec);
      CAPTURE(v);
      CHECK(int(dec[5][0]) == int(tex[5][0]));
      CHECK(int(dec[5][1]) == int(tex[5][1]));
    }
  }
}

TEST_CASE("BC1 encoding of a smooth gradient stays within a few codes", "[bc1]") {
  uint8_t tex[16][3], dec[16][3];
  for (int k = 0; k < 16; ++k) tex[k][0] = tex[k][1] = tex[k][2] = uint8_t(100 + 4 * k);
  for (Encoder enc : {Encoder::kOwn, Encoder::kStb, Encoder::kSquish}) {
    bc1_decode(bc1_encode(tex, enc), dec);
    int worst = 0;
    for (int k = 0; k < 16; ++k)
      for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(int(dec[k][c]) - int(tex[k][c])));
    CAPTURE(encoder_name(enc), worst);
    CHECK(worst <= 10);  // range 60 over 4 palette entries: steps of 20, so at most 10 off
  }
}

TEST_CASE("forcing 4-colour mode keeps the texels of 4-colour, endpoint-only and flat blocks", "[bc1]") {
  for (uint64_t block : {make_block(0x5678, 0x1234, 0xE4E4E4E4u), make_block(0x1234, 0x5678, 0x11111111u),
                         make_block(0x4321, 0x4321, 0x00000000u), make_block(0x0000, 0x0000, 0x0u)}) {
    uint8_t before[16][3], after[16][3];
    bc1_decode(block, before);
    const uint64_t forced = bc1_force_four_colour(block);
    CHECK((forced & 0xFFFF) > (forced >> 16 & 0xFFFF));
    bc1_decode(forced, after);
    CHECK(std::memcmp(before, after, sizeof before) == 0);
  }
}

TEST_CASE("the log scale round trip stays within half a code and clips below its range", "[compression]") {
  CompressedTransport c;
  for (int ch = 0; ch < 3; ++ch) c.max[ch] = 2.0f, c.shift[ch] = 6.0f;
  const float half_code = 0.5f * 6.0f / 255.0f;  // in nats
  for (float v = 2.0f * std::exp(-5.9f); v <= 2.0f; v *= 1.01f) {
    const float code = std::round((std::log(v / 2.0f) + 6.0f) * 255.0f / 6.0f);
    const float back = c.decode(0, uint8_t(code));
    CAPTURE(v, code, back);
    REQUIRE(std::abs(std::log(back / v)) <= half_code + 1e-5f);
  }
  CHECK(c.decode(1, 0) == 0.0f);  // below the range
  CHECK(c.decode(1, 255) == Approx(2.0f));
}

TEST_CASE("the compressed product matches the dense product on the Cornell box", "[compression]") {
  const Precompute& p = cornell_precompute(600);
  const uint32_t n = p.t.n;
  std::vector<glm::vec3> exact(n), approx(n);
  multiply_dense(p.t, p.emitters, exact);
  const CompressedTransport c = compress(p.t, p.patches, {});
  multiply(c, p.emitters, approx);
  const double error = patch_error(p.patches, exact, approx);
  CAPTURE(error, c.bits_per_element(), c.bc1_rmse);
  CHECK(error < 0.03);
  // The paper's preset is worse by several times at twice the storage.
  const CompressedTransport paper = compress(p.t, p.patches, CompressOptions::paper());
  multiply(paper, p.emitters, approx);
  const double paper_error = patch_error(p.patches, exact, approx);
  CAPTURE(paper_error, paper.bits_per_element());
  CHECK(paper_error > 2.0 * error);
  CHECK(paper.bits_per_element() > c.bits_per_element());
}

namespace {
// The CPU kernels this machine can run: the portable one always, AVX2 and AVX-512 where present.
std::vector<Kernel> kernels_here() {
  std::vector<Kernel> k = {Kernel::kPortable};
  if (best_kernel() != Kernel::kPortable) k.push_back(Kernel::kAvx2);
  if (best_kernel() == Kernel::kAvx512) k.push_back(Kernel::kAvx512);
  return k;
}

// y = S x texel by texel in double precision from the decoded blocks plus the outliers, and per
// row the sum of the terms' magnitudes (the scale of float rounding in any summation order).
void texel_product(const CompressedTransport& c, std::span<const glm::vec3> x, std::vector<glm::dvec3>& y, std::vector<glm::dvec3>& mag) {
  y.assign(c.n, glm::dvec3(0.0));
  mag.assign(c.n, glm::dvec3(0.0));
  const uint32_t nb = c.padded / 4;
  for (uint32_t by = 0; by < nb; ++by)
    for (uint32_t bx = 0; bx < nb; ++bx) {
      uint8_t dec[16][3];
      bc1_decode(c.blocks[size_t(by) * nb + bx], dec);
      for (int k = 0; k < 16; ++k) {
        const uint32_t row = 4 * by + k / 4, col = 4 * bx + k % 4;
        if (row >= c.n || col >= c.n) continue;
        const uint32_t i = c.perm[row], j = c.perm[col];
        for (int ch = 0; ch < 3; ++ch) {
          const double term = double(c.row_scale[row][ch]) * c.column_scale[j][ch] * c.decode(ch, dec[k][ch]) * x[j][ch];
          y[i][ch] += term;
          mag[i][ch] += std::abs(term);
        }
      }
    }
  for (uint32_t i = 0; i < c.n; ++i)
    for (uint32_t q = c.outlier_begin[i]; q < c.outlier_begin[i + 1]; ++q) {
      const glm::dvec3 term = glm::dvec3(c.outlier_value[q]) * glm::dvec3(x[c.outlier_col[q]]);
      y[i] += term;
      mag[i] += glm::abs(term);
    }
}

// Largest |y - reference| over rows and channels, in units of the row's sum of magnitudes.
double worst_rounding(std::span<const glm::vec3> y, const std::vector<glm::dvec3>& ref, const std::vector<glm::dvec3>& mag) {
  double worst = 0.0;
  for (size_t i = 0; i < y.size(); ++i)
    for (int ch = 0; ch < 3; ++ch)
      if (mag[i][ch] > 0.0) worst = std::max(worst, std::abs(double(y[i][ch]) - ref[i][ch]) / mag[i][ch]);
      else if (y[i][ch] != 0.0f) worst = INFINITY;
  return worst;
}

// A compressed matrix of random content: random blocks (a share of them 3-colour), permutation,
// factors and outliers (with repeated and padding-adjacent columns).
CompressedTransport random_compressed(uint32_t n, double three_colour_share, uint64_t seed) {
  Rng rng(seed, 0);
  CompressedTransport c;
  c.n = n;
  c.padded = (n + 3) / 4 * 4;
  for (int ch = 0; ch < 3; ++ch) c.max[ch] = 0.01f * float(ch + 1), c.shift[ch] = 8.0f;
  c.perm.resize(n);
  std::iota(c.perm.begin(), c.perm.end(), 0u);
  for (uint32_t a = n - 1; a > 0; --a) std::swap(c.perm[a], c.perm[uint32_t(rng.uniform() * (a + 1)) % (a + 1)]);
  const uint32_t nb = c.padded / 4;
  c.blocks.resize(size_t(nb) * nb);
  for (uint64_t& b : c.blocks) {
    const uint64_t bits = rng.next();
    uint32_t e0 = uint32_t(bits & 0xFFFF), e1 = uint32_t(bits >> 16 & 0xFFFF);
    const bool three = rng.uniform() < three_colour_share;  // 3-colour mode: e0 <= e1
    if ((e0 <= e1) != three) std::swap(e0, e1);
    if (!three && e0 == e1) {  // equal endpoints are 3-colour mode
      if (e0 == 0) e0 = 1;
      else e1 = e0 - 1;
    }
    b = make_block(e0, e1, uint32_t(bits >> 32));
  }
  c.row_scale.resize(n);
  c.column_scale.resize(n);
  for (uint32_t a = 0; a < n; ++a) {
    c.row_scale[a] = glm::vec3(0.5f + float(rng.uniform()), 0.5f + float(rng.uniform()), 0.5f + float(rng.uniform()));
    c.column_scale[a] = glm::vec3(float(rng.uniform()), float(rng.uniform()), float(rng.uniform()));
  }
  c.outlier_begin.assign(n + 1, 0);
  for (uint32_t i = 0; i < n; ++i) {
    const uint32_t count = uint32_t(rng.uniform() * 20);  // 0-19: every step and tail of the outlier loops
    for (uint32_t q = 0; q < count; ++q) {
      c.outlier_col.push_back(q == 0 ? n - 1 : uint32_t(rng.uniform() * n) % n);
      c.outlier_value.push_back(glm::vec3(float(rng.uniform()), float(rng.uniform()), float(rng.uniform())));
    }
    c.outlier_begin[i + 1] = uint32_t(c.outlier_col.size());
  }
  return c;
}
}  // namespace

TEST_CASE("the CI rule: with CI=true a test that cannot run fails unless RADIOSITY_ALLOW_SKIP names it", "[ci]") {
  // tests/ci.hpp, as the test cases and scripts use it; the environment is put back afterwards.
  const char* ci = std::getenv("CI");
  const char* allow = std::getenv("RADIOSITY_ALLOW_SKIP");
  const std::string ci_was = ci ? ci : "", allow_was = allow ? allow : "";
  ::unsetenv("CI"), ::unsetenv("RADIOSITY_ALLOW_SKIP");
  CHECK(!must_run("avx512"));
  ::setenv("CI", "false", 1);
  CHECK(!must_run("avx512"));
  ::setenv("CI", "true", 1);
  CHECK(must_run("avx512"));
  ::setenv("RADIOSITY_ALLOW_SKIP", "sponza,avx512,mpi", 1);
  CHECK(!must_run("avx512"));
  CHECK(!must_run("sponza"));
  CHECK(must_run("avx2"));
  ::setenv("RADIOSITY_ALLOW_SKIP", "avx5120", 1);
  CHECK(must_run("avx512"));
  if (ci) ::setenv("CI", ci_was.c_str(), 1); else ::unsetenv("CI");
  if (allow) ::setenv("RADIOSITY_ALLOW_SKIP", allow_was.c_str(), 1); else ::unsetenv("RADIOSITY_ALLOW_SKIP");
}

TEST_CASE("in CI the AVX2 and AVX-512 kernels run, or the run says why not", "[compression][ci]") {
  // kernels_here() tests only the kernels this CPU has: on a machine without AVX2 or AVX-512 the
  // kernel tests below pass without running them. CI's machine has both (tests/ci.hpp: CI=true
  // makes a missing one fail, RADIOSITY_ALLOW_SKIP=avx2 / avx512 opts out on purpose).
  for (Kernel k : {Kernel::kAvx2, Kernel::kAvx512}) {
    const std::string name = k == Kernel::kAvx2 ? "avx2" : "avx512";
    CAPTURE(kernel_name(k), kernel_available(k), running_in_ci());
    if (kernel_available(k)) continue;
    if (must_run(name)) FAIL("the " << kernel_name(k) << " kernel cannot run on this CPU and CI=true: set RADIOSITY_ALLOW_SKIP=" << name << " to skip it on purpose");
    WARN("the " << kernel_name(k) << " kernel is not tested: this CPU lacks it");
  }
  SUCCEED();
}

TEST_CASE("every CPU kernel gives the texel-by-texel product of the decoded matrix within float rounding", "[compression]") {
  // Real S: our encoder, and libsquish (which writes 3-colour blocks); 300 patches.
  const Precompute& p = cornell_precompute(300);
  CompressOptions squish;
  squish.encoder = Encoder::kSquish;
  std::vector<glm::dvec3> ref, mag;
  for (const CompressOptions& o : {CompressOptions{}, squish}) {
    const CompressedTransport c = compress(p.t, p.patches, o);
    texel_product(c, p.emitters, ref, mag);
    for (Kernel k : kernels_here()) {
      CAPTURE(encoder_name(o.encoder), kernel_name(k), c.n);
      std::vector<glm::vec3> y(c.n);
      multiply(c, p.emitters, y, k);
      CHECK(worst_rounding(y, ref, mag) < 1e-5);
    }
  }
  // Random matrices, n of every residue mod 4 and not a multiple of 8 blocks, with no 3-colour
  // blocks, a few (most groups of 8 blocks clean), and many.
  for (uint32_t n : {61u, 62u, 63u, 64u, 97u}) {
    for (double share : {0.0, 0.02, 0.5}) {
      const CompressedTransport c = random_compressed(n, share, 1000 + n);
      std::vector<glm::vec3> x(n);
      Rng rng(7, 0);
      for (glm::vec3& v : x) v = glm::vec3(float(rng.uniform()), float(rng.uniform()), float(rng.uniform()));
      texel_product(c, x, ref, mag);
      for (Kernel k : kernels_here()) {
        CAPTURE(n, share, kernel_name(k));
        std::vector<glm::vec3> y(n);
        multiply(c, x, y, k);
        CHECK(worst_rounding(y, ref, mag) < 1e-5);
      }
    }
  }
}

TEST_CASE("the similarity order lowers the BC1 error below the patch order", "[compression]") {
  const Precompute& p = cornell_precompute(600);
  CompressOptions none, similar;
  none.order = Order::kNone;
  similar.order = Order::kSimilarity;
  const CompressedTransport a = compress(p.t, p.patches, none), b = compress(p.t, p.patches, similar);
  CAPTURE(a.bc1_rmse, b.bc1_rmse);
  CHECK(b.bc1_rmse * b.bc1_rmse * 2.0 < a.bc1_rmse * a.bc1_rmse);  // MSE at least 2x lower
  std::vector<uint8_t> seen(p.t.n, 0);
  for (uint32_t x : b.perm) seen.at(x)++;
  CHECK(std::all_of(seen.begin(), seen.end(), [](uint8_t v) { return v == 1; }));
}

TEST_CASE("compressing a permuted matrix and un-permuting gives the same product within the codec error", "[compression]") {
  // 600 patches: at 300 the codec error itself swings between 3.5% and 4.3% with the permutation and
  // small changes of the patch set, which would test the codec's noise rather than the invariance.
  const Precompute& p = cornell_precompute(600);
  const uint32_t n = p.t.n;
  // A random relabelling of the patches: S'_{q(i) q(j)} = S_ij.
  std::vector<uint32_t> q(n);
  std::iota(q.begin(), q.end(), 0u);
  uint64_t state = 12345;
  for (uint32_t k = n - 1; k > 0; --k) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    std::swap(q[k], q[(state >> 33) % (k + 1)]);
  }
  Transport t2;
  t2.n = n;
  Patches p2 = p.patches;
  for (int c = 0; c < 3; ++c) {
    t2.s[c].resize(size_t(n) * n);
    for (uint32_t i = 0; i < n; ++i)
      for (uint32_t j = 0; j < n; ++j) t2.s[c][size_t(q[i]) * n + q[j]] = p.t.s[c][size_t(i) * n + j];
  }
  for (uint32_t i = 0; i < n; ++i) p2.albedo[q[i]] = p.patches.albedo[i], p2.center[q[i]] = p.patches.center[i];
  std::vector<glm::vec3> x2(n), exact(n), y1(n), y2(n), y2back(n);
  for (uint32_t i = 0; i < n; ++i) x2[q[i]] = p.emitters[i];
  multiply_dense(p.t, p.emitters, exact);
  multiply(compress(p.t, p.patches, {}), p.emitters, y1);
  multiply(compress(t2, p2, {}), x2, y2);
  for (uint32_t i = 0; i < n; ++i) y2back[i] = y2[q[i]];
  const double e1 = patch_error(p.patches, exact, y1), e2 = patch_error(p.patches, exact, y2back);
  CAPTURE(e1, e2);
  CHECK(e1 < 0.04);
  CHECK(e2 < 0.04);
  CHECK(patch_error(p.patches, y1, y2back) < 0.06);
}

namespace {
// The decoded texture's contribution at S's entry (i, j), c's own arithmetic in double:
// row_scale[a] x column_scale[j] x decode(code) at texture row a = perm^-1(i), column b = perm^-1(j).
glm::dvec3 texel_at(const CompressedTransport& c, const std::vector<uint32_t>& inverse, uint32_t i, uint32_t j) {
  const uint32_t a = inverse[i], b = inverse[j], nb = c.padded / 4;
  uint8_t dec[16][3];
  bc1_decode(c.blocks[size_t(a / 4) * nb + b / 4], dec);
  const int texel = int(4 * (a % 4) + b % 4);
  glm::dvec3 v;
  for (int ch = 0; ch < 3; ++ch) v[ch] = double(c.row_scale[a][ch]) * c.column_scale[j][ch] * c.decode(ch, dec[texel][ch]);
  return v;
}

std::vector<CompressOptions> outlier_settings() {
  CompressOptions stb_many, plain;
  stb_many.encoder = Encoder::kStb;
  stb_many.outliers_per_row = 10;
  plain.order = Order::kNone;
  plain.normalize = false;
  plain.row_correction = false;
  return {CompressOptions{}, CompressOptions::paper(), stb_many, plain};
}
}  // namespace

TEST_CASE("outliers are exact: decoded texel plus stored outlier equals S at every outlier position", "[compression][outliers]") {
  // RADZ.md, OUTL: the writer stores each outlier as S_ij minus the decoded texel there, so
  // texel + outlier = S_ij to float rounding. The residual is one float subtraction of values no
  // larger than max(S_ij, texel): the bound is a few ulps of that, 1e-6 relative (2^-23 = 1.2e-7).
  const Precompute& p = cornell_precompute(200);
  const uint32_t n = p.t.n;
  for (const CompressOptions& o : outlier_settings()) {
    const CompressedTransport c = compress(p.t, p.patches, o);
    CAPTURE(n, c.outliers_per_row, encoder_name(o.encoder), order_name(o.order), o.normalize);
    REQUIRE(c.outlier_col.size() > size_t(n));  // at least one per row on average: the check has work
    std::vector<uint32_t> inverse(n);
    for (uint32_t a = 0; a < n; ++a) inverse[c.perm[a]] = a;
    double worst = 0.0;
    for (uint32_t i = 0; i < n; ++i)
      for (uint32_t q = c.outlier_begin[i]; q < c.outlier_begin[i + 1]; ++q) {
        const uint32_t j = c.outlier_col[q];
        const glm::dvec3 texel = texel_at(c, inverse, i, j);
        for (int ch = 0; ch < 3; ++ch) {
          const double s = p.t.s[ch][size_t(i) * n + j], back = texel[ch] + double(c.outlier_value[q][ch]);
          const double scale = std::max(std::abs(s), std::abs(texel[ch]));
          if (scale > 0.0) worst = std::max(worst, std::abs(back - s) / scale);
        }
      }
    CAPTURE(worst);
    CHECK(worst < 1e-6);
  }
}

TEST_CASE("each row's outliers are its largest entries by the sum of channels, ties to the lower column, in column order", "[compression][outliers]") {
  // compression.cpp, split_row and RADZ.md: k = outliers_for(n) per row, the k largest of
  // S_0 + S_1 + S_2 (as floats, summed in that order), ties broken by the smaller column, entries of 0
  // never kept, stored by strictly increasing column. The reference here sorts the whole row.
  const Precompute& p = cornell_precompute(200);
  const uint32_t n = p.t.n;
  for (const CompressOptions& o : outlier_settings()) {
    const CompressedTransport c = compress(p.t, p.patches, o);
    const uint32_t k = o.outliers_for(n);
    CAPTURE(n, k, encoder_name(o.encoder));
    REQUIRE(c.outliers_per_row == k);
    REQUIRE(c.outlier_begin.size() == size_t(n) + 1);
    for (uint32_t i = 0; i < n; ++i) {
      std::vector<std::pair<float, uint32_t>> v(n);
      for (uint32_t j = 0; j < n; ++j) {
        const size_t e = size_t(i) * n + j;
        v[j] = {p.t.s[0][e] + p.t.s[1][e] + p.t.s[2][e], j};
      }
      std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.first != b.first ? a.first > b.first : a.second < b.second; });
      std::vector<uint32_t> expected;
      for (uint32_t q = 0; q < k; ++q)
        if (v[q].first > 0.0f) expected.push_back(v[q].second);
      std::sort(expected.begin(), expected.end());
      const std::vector<uint32_t> stored(c.outlier_col.begin() + c.outlier_begin[i], c.outlier_col.begin() + c.outlier_begin[i + 1]);
      CAPTURE(i);
      REQUIRE(stored == expected);
    }
  }
}
