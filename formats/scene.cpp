// formats/scene.cpp - what every loader shares: the error type, dispatch by extension, and the clean-up
// that makes a loaded scene safe for the stages (finite, indexed, no zero-area or duplicate faces).
#include <algorithm>
#include <cassert>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <tuple>

#include "radiosity.hpp"
#include "formats/scene.hpp"
#include "formats/texel.hpp"
#include "formats/files.hpp"

namespace radiosity {

using texel::bilinear;
using texel::srgb_table;

Error::Error(const std::string& file_, int line_, const std::string& message)
    : std::runtime_error((file_.empty() ? std::string() : file_ + (line_ > 0 ? ":" + std::to_string(line_) : std::string()) + ": ") + message),
      file(file_),
      line(line_) {}

void write_file_atomic(const std::string& path, std::span<const uint8_t> bytes) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(path, 0, "cannot write file");
    out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
    if (!out.flush()) {
      out.close();
      std::remove(tmp.c_str());
      throw Error(path, 0, "write failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw Error(path, 0, "cannot rename temporary file");
  }
}

std::string name_list(const std::vector<std::string>& names) {
  std::string out;
  for (size_t k = 0; k < names.size(); ++k) out += (k == 0 ? "" : k + 1 == names.size() ? " and " : ", ") + names[k];
  return out;
}

glm::vec3 Scene::corner_normal(uint32_t t, int k) const {
  const glm::vec3 ng = glm::normalize(cross(t));
  if (normals.empty()) return ng;
  const glm::vec3 n = normals[triangles[t][k]];
  const float len = glm::length(n);
  if (!(len > 0.0f) || !std::isfinite(len)) return ng;
  return glm::dot(n, ng) < 0.0f ? -n / len : n / len;
}

glm::vec3 Scene::shading_normal(uint32_t t, float u, float v) const {
  if (normals.empty()) return glm::normalize(cross(t));
  const glm::vec3 n = (1.0f - u - v) * corner_normal(t, 0) + u * corner_normal(t, 1) + v * corner_normal(t, 2);
  const float len = glm::length(n);
  return len > 0.0f ? n / len : glm::normalize(cross(t));
}

void add_quad(Scene& s, glm::vec3 a, glm::vec3 b, glm::vec3 c, glm::vec3 d, uint32_t material, uint32_t group) {
  const uint32_t base = uint32_t(s.positions.size());
  s.positions.insert(s.positions.end(), {a, b, c, d});
  // A scene with texture coordinates gets the quad's unit square: a at uv (0, 0), c at (1, 1).
  if (!s.texcoords.empty()) s.texcoords.insert(s.texcoords.end(), {{0, 0}, {1, 0}, {1, 1}, {0, 1}});
  s.triangles.push_back({base, base + 1, base + 2});
  s.triangles.push_back({base, base + 2, base + 3});
  s.triangle_material.insert(s.triangle_material.end(), {material, material});
  s.triangle_group.insert(s.triangle_group.end(), {group, group});
  while (s.groups.size() <= group) s.groups.push_back("g" + std::to_string(s.groups.size()));
}

void add_box(Scene& s, glm::vec3 lo, glm::vec3 hi, uint32_t material, bool inward, uint32_t group) {
  glm::vec3 p[8];
  for (int k = 0; k < 8; ++k) p[k] = {k & 1 ? hi.x : lo.x, k & 2 ? hi.y : lo.y, k & 4 ? hi.z : lo.z};
  // Each face counter-clockwise seen from outside.
  const int faces[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
  for (const auto& f : faces) {
    if (inward) add_quad(s, p[f[3]], p[f[2]], p[f[1]], p[f[0]], material, group);
    else add_quad(s, p[f[0]], p[f[1]], p[f[2]], p[f[3]], material, group);
  }
}

Scene subdivide(const Scene& s, int k) {
  assert(k >= 1);
  Scene out = s;
  out.positions.clear();
  out.normals.clear();
  out.texcoords.clear();
  out.triangles.clear();
  out.triangle_material.clear();
  out.triangle_group.clear();
  out.triangle_twin.clear();
  out.twins_begin = UINT32_MAX;
  for (uint32_t t = 0; t < std::min<size_t>(s.triangle_count(), s.twins_begin); ++t) {  // twins are made again
    const glm::vec3 a = s.vertex(t, 0), b = s.vertex(t, 1), c = s.vertex(t, 2);
    const glm::vec2 ta = s.texcoord(t, 0), tb = s.texcoord(t, 1), tc = s.texcoord(t, 2);
    struct Corner { glm::vec3 p; glm::vec2 uv; };
    auto at = [&](int i, int j) {
      const float u = float(i) / k, v = float(j) / k;
      return Corner{a + (b - a) * u + (c - a) * v, ta + (tb - ta) * u + (tc - ta) * v};
    };
    auto add = [&](Corner p, Corner q, Corner r) {
      const uint32_t base = uint32_t(out.positions.size());
      out.positions.insert(out.positions.end(), {p.p, q.p, r.p});
      if (!s.texcoords.empty()) out.texcoords.insert(out.texcoords.end(), {p.uv, q.uv, r.uv});
      out.triangles.push_back({base, base + 1, base + 2});
      out.triangle_material.push_back(s.triangle_material[t]);
      out.triangle_group.push_back(s.triangle_group[t]);
    };
    // Row i, column j of the barycentric lattice: one upright triangle, and one inverted beside it.
    for (int i = 0; i < k; ++i)
      for (int j = 0; i + j < k; ++j) {
        add(at(i, j), at(i + 1, j), at(i, j + 1));
        if (i + j + 1 < k) add(at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
      }
  }
  out.warnings.clear();
  finish_scene(out, "subdivided");
  return out;
}

MipTexture make_mip_texture(const Texture& t) {
  const std::array<float, 256>& lin = srgb_table();
  MipTexture m;
  m.wrap_s = t.wrap_s, m.wrap_t = t.wrap_t;
  std::vector<glm::vec4> level(size_t(t.width) * t.height);
  for (size_t i = 0; i < level.size(); ++i)
    level[i] = glm::vec4(lin[t.rgba[4 * i]], lin[t.rgba[4 * i + 1]], lin[t.rgba[4 * i + 2]], float(t.rgba[4 * i + 3]) / 255.0f);
  glm::ivec2 size(t.width, t.height);
  m.levels.push_back(std::move(level));
  m.size.push_back(size);
  while (size.x > 1 || size.y > 1) {
    const glm::ivec2 next(std::max(1, size.x / 2), std::max(1, size.y / 2));
    const std::vector<glm::vec4>& from = m.levels.back();
    std::vector<glm::vec4> to(size_t(next.x) * next.y);
    for (int y = 0; y < next.y; ++y)
      for (int x = 0; x < next.x; ++x) {
        glm::vec4 sum(0.0f);
        for (int k = 0; k < 4; ++k) {
          const int sx = std::min(2 * x + (k & 1), size.x - 1), sy = std::min(2 * y + (k >> 1), size.y - 1);
          sum += from[size_t(sy) * size.x + sx];
        }
        to[size_t(y) * next.x + x] = 0.25f * sum;
      }
    m.levels.push_back(std::move(to));
    m.size.push_back(next);
    size = next;
  }
  return m;
}

glm::vec4 sample_mip(const MipTexture& m, glm::vec2 uv, float lod) {
  const int top = int(m.levels.size()) - 1;
  if (!(lod > 0.0f)) lod = 0.0f;  // also NaN
  lod = std::min(lod, float(top));
  const int l0 = int(lod), l1 = std::min(l0 + 1, top);
  const float a = lod - float(l0);
  auto at = [&](int l) {
    const glm::ivec2 sz = m.size[size_t(l)];
    const std::vector<glm::vec4>& px = m.levels[size_t(l)];
    return bilinear(sz.x, sz.y, m.wrap_s, m.wrap_t, uv, [&](int i, int j) { return px[size_t(j) * sz.x + i]; });
  };
  const glm::vec4 v0 = at(l0);
  return a > 0.0f ? glm::mix(v0, at(l1), a) : v0;
}

glm::vec4 sample_footprint(const MipTexture& m, glm::vec2 uv, glm::vec2 a, glm::vec2 b) {
  const glm::vec2 texels(m.size[0]);
  float la = glm::length(a * texels), lb = glm::length(b * texels);
  if (la < lb) std::swap(a, b), std::swap(la, lb);  // a: the longer axis
  // A footprint wider than the whole texture kMaxAnisotropy times over (or not finite) reads its
  // mean: the pyramid's 1 x 1 top, whatever uv (taps far out of [0, 1] would leave float precision).
  const float widest = float(std::max(m.size[0].x, m.size[0].y));
  if (!(la < float(kMaxAnisotropy) * widest)) return sample_mip(m, glm::vec2(0.5f), float(m.levels.size()));
  // Taps along the longer axis, one per shorter axis' length (at least a texel: a magnified texture
  // needs no more taps than the texels the footprint spans), each standing for a box of that width w.
  // The level: a texel of width s of the 2 x 2 box pyramid, read bilinearly, spreads a value with
  // variance s^2 / 12 + s^2 / 6 = s^2 / 4 (its box, then the tent between texel centres), a box of
  // width w with w^2 / 12: they match at s = w / sqrt(3), the level log2(w) - log2(sqrt(3)). The
  // level of w itself (GL's) would filter the texture with three times the box's variance.
  const float ratio = la / std::max(lb, 1.0f);
  const int taps = ratio > 1.0f ? int(std::min(std::ceil(ratio), float(kMaxAnisotropy))) : 1;
  const float lod = std::log2(std::max(std::max(lb, la / float(kMaxAnisotropy)), 1e-30f)) - 0.5f * std::log2(3.0f);
  if (taps == 1) return sample_mip(m, uv, lod);
  glm::vec4 sum(0.0f);
  for (int i = 0; i < taps; ++i) sum += sample_mip(m, uv + a * ((float(i) + 0.5f) / float(taps) - 0.5f), lod);
  return sum / float(taps);
}

glm::vec4 sample_texture(const Texture& t, glm::vec2 uv) {
  const std::array<float, 256>& lin = srgb_table();
  return bilinear(t, uv, [&](const uint8_t* px) { return glm::vec4(lin[px[0]], lin[px[1]], lin[px[2]], float(px[3]) / 255.0f); });
}

namespace {
// One channel's stored value (/ 255), no sRGB decoding: what an alpha or mask channel means.
float sample_stored(const Texture& t, glm::vec2 uv, int channel) {
  return bilinear(t, uv, [channel](const uint8_t* px) { return float(px[channel]) / 255.0f; });
}
}  // namespace

glm::vec3 texture_mean(const Texture& t) {
  const std::array<float, 256>& lin = srgb_table();
  double sum[3] = {0, 0, 0};
  const size_t count = size_t(t.width) * t.height;
  for (size_t i = 0; i < count; ++i)
    for (int c = 0; c < 3; ++c) sum[c] += lin[t.rgba[4 * i + c]];
  return count ? glm::vec3(float(sum[0] / count), float(sum[1] / count), float(sum[2] / count)) : glm::vec3(1.0f);
}

size_t Scene::texture_bytes() const {
  size_t b = 0;
  for (const Texture& t : textures) b += t.bytes();
  return b;
}

glm::vec3 Scene::albedo_at(uint32_t t, float u, float v) const {
  const Material& m = materials[triangle_material[t]];
  if (m.albedo_texture < 0 || texcoords.empty()) return m.albedo;
  return glm::min(m.albedo_factor * sample_albedo(textures[size_t(m.albedo_texture)], uv_at(t, u, v)), glm::vec3(1.0f));
}

bool Scene::covered_at(uint32_t t, float u, float v) const {
  const Material& m = materials[triangle_material[t]];
  if (!m.masked) return true;
  float alpha = m.alpha_factor;
  if (m.alpha_texture >= 0 && !texcoords.empty()) {
      const Texture& tex = textures[size_t(m.alpha_texture)];
    // Alpha and a grey map_d are coverage as stored, not sRGB-decoded colour.
    alpha *= sample_stored(tex, uv_at(t, u, v), m.alpha_channel);
  }
  return alpha >= m.alpha_cutoff;
}

glm::vec3 Scene::cross(uint32_t t) const {
  glm::vec3 a = vertex(t, 0), b = vertex(t, 1), c = vertex(t, 2);
  return glm::cross(b - a, c - a);
}

float Scene::total_area() const {
  double sum = 0.0;
  for (uint32_t t = 0; t < triangles.size(); ++t) sum += area(t);
  return float(sum);
}

Scene load_scene(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (!std::filesystem::exists(path)) throw Error(path, 0, "no such file");
  if (ext == ".obj") return load_obj(path);
  if (ext == ".gltf" || ext == ".glb") return load_gltf(path);
  throw Error(path, 0, "unknown scene format '" + ext + "' (expected .obj, .gltf or .glb)");
}

void finish_scene(Scene& scene, const std::string& file) {
  for (size_t i = 0; i < scene.positions.size(); ++i) {
    const glm::vec3& p = scene.positions[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
      throw Error(file, 0, "vertex " + std::to_string(i) + " has a non-finite coordinate");
    // Areas and squared distances are products of two coordinates: beyond 1e18 they overflow
    // single precision (3.4e38) and every triangle would look degenerate.
    if (std::max({std::abs(p.x), std::abs(p.y), std::abs(p.z)}) > 1e18f)
      throw Error(file, 0, "vertex " + std::to_string(i) + " has a coordinate beyond 1e18 in magnitude (areas would overflow single precision)");
  }
  if (!scene.normals.empty() && scene.normals.size() != scene.positions.size())
    throw Error(file, 0, "normal count does not match vertex count");
  if (!scene.texcoords.empty() && scene.texcoords.size() != scene.positions.size())
    throw Error(file, 0, "texture coordinate count does not match vertex count");
  for (size_t i = 0; i < scene.texcoords.size(); ++i)
    if (!std::isfinite(scene.texcoords[i].x) || !std::isfinite(scene.texcoords[i].y))
      throw Error(file, 0, "vertex " + std::to_string(i) + " has a non-finite texture coordinate");
  for (const Material& m : scene.materials)
    if (m.albedo_texture >= int(scene.textures.size()) || m.alpha_texture >= int(scene.textures.size()) || m.alpha_channel < 0 ||
        m.alpha_channel > 3)
      throw Error(file, 0, "material '" + m.name + "' names a texture that does not exist");
  for (Material& m : scene.materials) {
    for (int c = 0; c < 3; ++c)
      if (!std::isfinite(m.albedo[c]) || !std::isfinite(m.emission[c]) || m.albedo[c] < 0.0f ||
          m.emission[c] < 0.0f)
        throw Error(file, 0, "material '" + m.name + "' has a negative or non-finite colour");
    if (glm::any(glm::greaterThan(m.albedo, glm::vec3(1.0f)))) {
      scene.warnings.push_back(file + ": material '" + m.name + "' has albedo above 1; clamped to 1");
      m.albedo = glm::min(m.albedo, glm::vec3(1.0f));
    }
  }

  for (const Light& l : scene.lights) {
    const bool finite = std::isfinite(l.position.x + l.position.y + l.position.z) && std::isfinite(l.direction.x + l.direction.y + l.direction.z) &&
                        std::isfinite(l.range) && std::isfinite(l.inner_cone) && std::isfinite(l.outer_cone);
    if (!finite || !(glm::all(glm::greaterThanEqual(l.intensity, glm::vec3(0.0f))) && std::isfinite(l.intensity.r + l.intensity.g + l.intensity.b)))
      throw Error(file, 0, "light '" + l.name + "' has a negative or non-finite intensity, or a non-finite position, direction, range or cone");
  }

  // A scene finished before (subdivide, tests) drops its twins first; they are made again below.
  // Triangles added after that finish (after the twins) stay.
  if (scene.twins_begin < scene.triangles.size()) {
    size_t twins = 0;
    for (uint32_t t = 0; t < scene.twins_begin && t < scene.triangle_twin.size(); ++t) twins += scene.triangle_twin[t] != UINT32_MAX;
    const auto first = std::ptrdiff_t(scene.twins_begin), last = std::ptrdiff_t(scene.twins_begin + twins);
    scene.triangles.erase(scene.triangles.begin() + first, scene.triangles.begin() + last);
    scene.triangle_material.erase(scene.triangle_material.begin() + first, scene.triangle_material.begin() + last);
    if (scene.triangle_group.size() >= size_t(last))
      scene.triangle_group.erase(scene.triangle_group.begin() + first, scene.triangle_group.begin() + last);
  }
  scene.triangle_twin.clear();
  scene.twins_begin = UINT32_MAX;

  // Drop zero-area triangles, and exact duplicates: the same three positions with the same winding
  // (CornellBox-Original.obj repeats a side face where the box bottom should be; two coplanar copies
  // would double that surface's area and z-fight). Opposite windings stay: a zero-thickness wall
  // seen from both sides is two surfaces.
  using Key = std::array<float, 9>;
  auto canonical = [&](uint32_t t) {
    std::array<glm::vec3, 3> v = {scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2)};
    auto less = [](const glm::vec3& a, const glm::vec3& b) { return std::tie(a.x, a.y, a.z) < std::tie(b.x, b.y, b.z); };
    int first = int(std::min_element(v.begin(), v.end(), less) - v.begin());
    std::rotate(v.begin(), v.begin() + first, v.end());  // keeps the winding
    return Key{v[0].x, v[0].y, v[0].z, v[1].x, v[1].y, v[1].z, v[2].x, v[2].y, v[2].z};
  };
  const uint32_t nt = uint32_t(scene.triangles.size());
  std::vector<std::pair<Key, uint32_t>> keys;
  keys.reserve(nt);
  size_t degenerate = 0, duplicate = 0;
  const uint32_t nm = uint32_t(scene.materials.size());
  for (uint32_t t = 0; t < nt; ++t) {
    for (int k = 0; k < 3; ++k)
      if (scene.triangles[t][k] >= scene.positions.size())
        throw Error(file, 0, "triangle " + std::to_string(t) + " has vertex index out of range");
    if (scene.triangle_material[t] >= nm)
      throw Error(file, 0, "triangle " + std::to_string(t) + " has material index out of range");
    // A triangle whose area is below float rounding of its own coordinates is degenerate.
    glm::vec3 c = scene.cross(t);
    float len2 = glm::dot(c, c);
    glm::vec3 e = glm::max(glm::abs(scene.vertex(t, 1) - scene.vertex(t, 0)),
                           glm::abs(scene.vertex(t, 2) - scene.vertex(t, 0)));
    float scale = glm::dot(e, e);
    if (!(len2 > 1e-12f * scale * scale) || !std::isfinite(len2)) {
      ++degenerate;
      continue;
    }
    keys.push_back({canonical(t), t});
  }
  std::sort(keys.begin(), keys.end());
  std::vector<uint8_t> keep(nt, 0);
  for (size_t k = 0; k < keys.size(); ++k) {
    if (k > 0 && keys[k].first == keys[k - 1].first) {
      ++duplicate;
      continue;
    }
    keep[keys[k].second] = 1;
  }
  if (degenerate + duplicate > 0) {
    size_t w = 0;
    for (uint32_t t = 0; t < nt; ++t) {
      if (!keep[t]) continue;
      scene.triangles[w] = scene.triangles[t];
      scene.triangle_material[w] = scene.triangle_material[t];
      if (!scene.triangle_group.empty()) scene.triangle_group[w] = scene.triangle_group[t];
      ++w;
    }
    scene.triangles.resize(w);
    scene.triangle_material.resize(w);
    if (!scene.triangle_group.empty()) scene.triangle_group.resize(w);
  }
  if (degenerate) scene.warnings.push_back(file + ": dropped " + std::to_string(degenerate) + " zero-area triangle(s)");
  if (duplicate) scene.warnings.push_back(file + ": dropped " + std::to_string(duplicate) + " duplicate triangle(s)");
  if (scene.triangles.empty()) throw Error(file, 0, "scene has no triangles");
  if (scene.triangle_group.empty()) {
    scene.groups = {"all"};
    scene.triangle_group.assign(scene.triangles.size(), 0);
  }
  // Double-sided materials: a twin of opposite winding per triangle (see Scene::triangle_twin).
  const uint32_t originals = uint32_t(scene.triangles.size());
  scene.triangle_twin.assign(originals, UINT32_MAX);
  scene.twins_begin = originals;
  for (uint32_t t = 0; t < originals; ++t) {
    if (!scene.materials[scene.triangle_material[t]].double_sided) continue;
    const glm::uvec3 v = scene.triangles[t];
    scene.triangle_twin[t] = uint32_t(scene.triangles.size());
    scene.triangle_twin.push_back(t);
    scene.triangles.push_back({v[0], v[2], v[1]});
    scene.triangle_material.push_back(scene.triangle_material[t]);
    scene.triangle_group.push_back(scene.triangle_group[t]);
  }

  Bounds b{glm::vec3(INFINITY), glm::vec3(-INFINITY)};
  for (const glm::uvec3& t : scene.triangles)
    for (int k = 0; k < 3; ++k) {
      b.lo = glm::min(b.lo, scene.positions[t[k]]);
      b.hi = glm::max(b.hi, scene.positions[t[k]]);
    }
  scene.bounds = b;
}

std::string base64(std::span<const uint8_t> data) {
  static const char* t = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((data.size() + 2) / 3 * 4);
  for (size_t i = 0; i < data.size(); i += 3) {
    const uint32_t v = uint32_t(data[i]) << 16 | (i + 1 < data.size() ? uint32_t(data[i + 1]) << 8 : 0u) | (i + 2 < data.size() ? data[i + 2] : 0u);
    out += t[v >> 18 & 63];
    out += t[v >> 12 & 63];
    out += i + 1 < data.size() ? t[v >> 6 & 63] : '=';
    out += i + 2 < data.size() ? t[v & 63] : '=';
  }
  return out;
}

}  // namespace radiosity
