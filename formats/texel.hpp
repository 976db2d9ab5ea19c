// texel.hpp - bilinear texture lookups on the CPU (the GL pass samples the same), inline so that
// the loops that take hundreds of them a triangle (simplify.cpp's texture integration) keep the
// lookup in registers: a call returned its colour through memory, and the stall was most of a
// lookup's cost.
#pragma once

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>

#include "formats/scene.hpp"

namespace radiosity::texel {

// sRGB-encoded 8-bit value to linear (IEC 61966-2-1), by table.
inline const std::array<float, 256>& srgb_table() {
  static const std::array<float, 256> table = [] {
    std::array<float, 256> t{};
    for (int i = 0; i < 256; ++i) t[i] = srgb_to_linear(float(i) / 255.0f);
    return t;
  }();
  return table;
}

inline int wrap(int i, int n, Texture::Wrap mode) {
  switch (mode) {
    case Texture::Wrap::kClamp: return std::clamp(i, 0, n - 1);
    case Texture::Wrap::kMirror: {
      const int period = 2 * n, m = ((i % period) + period) % period;
      return m < n ? m : period - 1 - m;
    }
    case Texture::Wrap::kRepeat: break;
  }
  // A power-of-two size (most textures) wraps by its mask: the same index, without the divisions.
  if ((n & (n - 1)) == 0) return i & (n - 1);
  return ((i % n) + n) % n;
}

// Bilinear over the 4 texels around uv (texel centres at (i + 0.5) / width, as GL samples) of a
// width x height image with the given wrap modes; `texel(i, j)` is the value at column i, row j.
// The value type is the texel's (a float, vec3 or vec4: the same per-channel arithmetic), so a
// caller reads only the channels it uses.
template <class Texel>
[[gnu::always_inline]] inline auto bilinear(int width, int height, Texture::Wrap wrap_s, Texture::Wrap wrap_t, glm::vec2 uv, Texel texel) {
  assert(width > 0 && height > 0);
  using Value = decltype(texel(0, 0));
  const float x = uv.x * float(width) - 0.5f, y = uv.y * float(height) - 0.5f;
  if (!std::isfinite(x) || !std::isfinite(y) || std::abs(x) > 1e9f || std::abs(y) > 1e9f) return Value(0.0f);
  const float fx = std::floor(x), fy = std::floor(y);
  const int x0 = int(fx), y0 = int(fy);
  const float ax = x - fx, ay = y - fy;
  // The two columns and rows, wrapped once each (repeat: the next one is the first's successor
  // modulo the size), not once per texel: the modulo's divisions were most of a lookup's cost.
  auto pair = [](int i, int n, Texture::Wrap mode, int out[2]) {
    out[0] = wrap(i, n, mode);
    out[1] = mode == Texture::Wrap::kRepeat ? (out[0] + 1 == n ? 0 : out[0] + 1) : wrap(i + 1, n, mode);
  };
  int xs[2], ys[2];
  pair(x0, width, wrap_s, xs);
  pair(y0, height, wrap_t, ys);
  Value out(0.0f);
  for (int k = 0; k < 4; ++k) {
    const int dx = k & 1, dy = k >> 1;
    const float w = (dx ? ax : 1.0f - ax) * (dy ? ay : 1.0f - ay);
    out += w * texel(xs[dx], ys[dy]);
  }
  return out;
}
// The same over a texture's bytes; `texel` turns one texel's 4 bytes into the value to filter.
template <class Texel>
[[gnu::always_inline]] inline auto bilinear(const Texture& t, glm::vec2 uv, Texel texel) {
  return bilinear(t.width, t.height, t.wrap_s, t.wrap_t, uv, [&](int i, int j) { return texel(&t.rgba[(size_t(j) * t.width + i) * 4]); });
}
}  // namespace radiosity::texel

namespace radiosity {
// sample_texture's RGB alone, the same values (the albedo's lookups, which never read alpha).
inline glm::vec3 sample_albedo(const Texture& t, glm::vec2 uv) {
  const std::array<float, 256>& lin = texel::srgb_table();
  return texel::bilinear(t, uv, [&](const uint8_t* px) { return glm::vec3(lin[px[0]], lin[px[1]], lin[px[2]]); });
}
}  // namespace radiosity
