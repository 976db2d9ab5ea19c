// tests/test_metrics.cpp - the error metrics every accuracy test relies on (image_error,
// patch_error in radiosity.cpp), checked against answers worked out by hand from their formulas:
//   full   = sqrt(sum (image - reference)^2 / sum reference^2) over all pixels and channels,
//   blocks = the same over 8 x 8 block means (partial border blocks: the mean of what they hold),
//            both images clamped at `cap` first.
#include <catch2/catch.hpp>

#include <cmath>
#include <vector>

#include "radiosity.hpp"
#include "methods/metrics.hpp"

using namespace radiosity;

namespace {
std::vector<float> flat(int w, int h, float v) { return std::vector<float>(size_t(w) * h * 3, v); }
}  // namespace

TEST_CASE("image error: a uniform 10% excess is 0.1 at full resolution and over blocks", "[metrics]") {
  // Every value 0.55 against 0.5: each difference is 0.05 = 0.1 x the reference, so both ratios are
  // exactly 0.1 (to double rounding of float inputs: 0.55f and 0.5f differ from the decimals by < 3e-8).
  const int w = 24, h = 16;
  const ImageError e = image_error(flat(w, h, 0.55f), flat(w, h, 0.5f), w, h);
  CAPTURE(e.full, e.blocks);
  CHECK(e.full == Approx(0.1).epsilon(1e-6));
  CHECK(e.blocks == Approx(0.1).epsilon(1e-6));
  // 1.1 against 1.0: full 0.1; with the default cap of 1 both block means clamp to 1 (blocks 0),
  // with a cap of 2 they do not (0.1 again).
  const ImageError capped = image_error(flat(w, h, 1.1f), flat(w, h, 1.0f), w, h);
  CHECK(capped.full == Approx(0.1).epsilon(1e-6));
  CHECK(capped.blocks == 0.0);
  const ImageError uncapped = image_error(flat(w, h, 1.1f), flat(w, h, 1.0f), w, h, 2.0f);
  CHECK(uncapped.blocks == Approx(0.1).epsilon(1e-6));
}

TEST_CASE("image error: a +-delta checkerboard inside every 8 x 8 block has block error 0 and full error delta", "[metrics]") {
  // Reference 0.5 everywhere; the image alternates 0.5 + 0.05 and 0.5 - 0.05 pixel by pixel, so each
  // 8 x 8 block (32 of each) has the reference's mean: blocks = 0 to rounding (block sums of 64
  // floats in double: < 1e-15), full = 0.05 / 0.5 = 0.1.
  const int w = 32, h = 16;
  std::vector<float> img(size_t(w) * h * 3), ref = flat(w, h, 0.5f);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) img[(size_t(y) * w + x) * 3 + c] = (x + y) % 2 ? 0.55f : 0.45f;
  const ImageError e = image_error(img, ref, w, h);
  CAPTURE(e.full, e.blocks);
  CHECK(e.full == Approx(0.1).epsilon(1e-6));
  CHECK(e.blocks < 1e-9);
}

TEST_CASE("image error: a partial border block is the mean of the pixels it holds", "[metrics]") {
  // 12 x 8 pixels: one full block (x 0..7) and one partial block of 4 x 8 (x 8..11). The image
  // equals the reference (0.5) but for +0.1 on every pixel of the partial block. Block means
  // differ by 0 and 0.1, so blocks = sqrt(0.1^2 / (0.5^2 + 0.5^2)) = 0.1 / (0.5 sqrt 2); a divisor of 64
  // instead of the block's 32 pixels would halve the second difference. full = sqrt(32 x 0.01 / (96 x 0.25)).
  const int w = 12, h = 8;
  std::vector<float> img = flat(w, h, 0.5f), ref = flat(w, h, 0.5f);
  for (int y = 0; y < h; ++y)
    for (int x = 8; x < w; ++x)
      for (int c = 0; c < 3; ++c) img[(size_t(y) * w + x) * 3 + c] = 0.6f;
  const ImageError e = image_error(img, ref, w, h);
  CAPTURE(e.full, e.blocks);
  CHECK(e.blocks == Approx(0.1 / (0.5 * std::sqrt(2.0))).epsilon(1e-5));
  CHECK(e.full == Approx(std::sqrt(32.0 * 0.01 / (96.0 * 0.25))).epsilon(1e-5));
}

TEST_CASE("image error: the cap clamps both images before the block means, not the full-resolution error", "[metrics]") {
  // One 8 x 8 block: the reference has a visible emitter (pixel 0 at 9.0, the rest 0.5); the image
  // has the emitter at 5.0. Capped at 1 both emitter pixels are 1: the block means are equal
  // (blocks 0) while full = 4 / sqrt(9^2 + 63 x 0.25) per channel.
  const int w = 8, h = 8;
  std::vector<float> img = flat(w, h, 0.5f), ref = flat(w, h, 0.5f);
  for (int c = 0; c < 3; ++c) img[c] = 5.0f, ref[c] = 9.0f;
  const ImageError e = image_error(img, ref, w, h);
  CAPTURE(e.full, e.blocks);
  CHECK(e.blocks < 1e-12);
  CHECK(e.full == Approx(4.0 / std::sqrt(81.0 + 63.0 * 0.25)).epsilon(1e-6));
}

TEST_CASE("image error against a black reference is 0, not a division by zero", "[metrics]") {
  const ImageError e = image_error(flat(8, 8, 0.3f), flat(8, 8, 0.0f), 8, 8);
  CHECK(e.full == 0.0);
  CHECK(e.blocks == 0.0);
}

TEST_CASE("patch error is area-weighted: a 10% error on a quarter of the area is 0.05", "[metrics]") {
  // Areas 1 and 3, exact values 1, the smaller patch off by 0.1 in every channel:
  // sqrt(1 x 3 x 0.01 / ((1 + 3) x 3)) = 0.05; unweighted it would be sqrt(0.03 / 6) = 0.0707.
  Patches p;
  p.area = {1.0f, 3.0f};
  const std::vector<glm::vec3> exact = {glm::vec3(1.0f), glm::vec3(1.0f)}, approx = {glm::vec3(1.1f), glm::vec3(1.0f)};
  CHECK(patch_error(p, exact, approx) == Approx(0.05).epsilon(1e-5));
}
