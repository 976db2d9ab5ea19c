// tests/scenes.hpp - small scenes with known answers, built in code.
#pragma once

#include <array>

#include <cmath>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "radiosity.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"

namespace radiosity::test {

// A file name in this process's own folder under the system's temporary directory. ctest runs
// each TEST_CASE as its own process, several at once: a folder shared between them let two cases
// write the same file at the same time (CI saw one read the other's half-written rule.radz).
// The folder is removed when the process exits normally.
inline std::string temp_path(const std::string& name) {
  struct Folder {
    std::filesystem::path path = std::filesystem::temp_directory_path() / ("radiosity-tests-" + std::to_string(::getpid()));
    Folder() { std::filesystem::create_directories(path); }
    ~Folder() { std::error_code ignored; std::filesystem::remove_all(path, ignored); }
  };
  static const Folder folder;
  return (folder.path / name).string();
}

// Adds a material and returns its index.
inline uint32_t add_material(Scene& s, glm::vec3 albedo, glm::vec3 emission = glm::vec3(0.0f), const std::string& name = "m") {
  s.materials.push_back(Material{name, albedo, emission, false});
  return uint32_t(s.materials.size() - 1);
}

// A material whose albedo is `factor` x texture `texture` of s.textures (the texture added apart).
inline uint32_t add_textured_material(Scene& s, glm::vec3 factor, int texture = 0) {
  const uint32_t m = add_material(s, glm::vec3(0.5f));
  s.materials[m].albedo_factor = factor;
  s.materials[m].albedo_texture = texture;
  return m;
}

// A w x h opaque texture whose texel (x, y) (rows top to bottom) is the sRGB bytes rgb(x, y) returns
// (a std::array<uint8_t, 3>).
template <class Rgb> Texture make_texture(int w, int h, Rgb rgb) {
  Texture t;
  t.width = w, t.height = h;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::array<uint8_t, 3> c = rgb(x, y);
      t.rgba.insert(t.rgba.end(), {c[0], c[1], c[2], 255});
    }
  return t;
}

// add_quad and add_box come from radiosity.hpp.

// Adds a disk as a fan of `segments` triangles facing along `normal`.
inline void add_disk(Scene& s, glm::vec3 center, glm::vec3 normal, float radius, int segments, uint32_t material, uint32_t group = 0) {
  glm::vec3 n = glm::normalize(normal);
  glm::vec3 t = glm::normalize(std::abs(n.x) < 0.9f ? glm::cross(n, glm::vec3(1, 0, 0)) : glm::cross(n, glm::vec3(0, 1, 0)));
  glm::vec3 b = glm::cross(n, t);
  uint32_t c = uint32_t(s.positions.size());
  s.positions.push_back(center);
  for (int k = 0; k < segments; ++k) {
    float a = 6.28318531f * float(k) / float(segments);
    s.positions.push_back(center + radius * (std::cos(a) * t + std::sin(a) * b));
  }
  for (int k = 0; k < segments; ++k) {
    s.triangles.push_back({c, c + 1 + uint32_t(k), c + 1 + uint32_t((k + 1) % segments)});
    s.triangle_material.push_back(material);
    s.triangle_group.push_back(group);
  }
  while (s.groups.size() <= group) s.groups.push_back("g" + std::to_string(s.groups.size()));
}

// The triangle of `s` that holds point p on a surface facing n (within 1e-5 of its plane, inside it
// to rounding), or UINT32_MAX: how a test that picks points by coordinates finds their triangle.
inline uint32_t triangle_at(const Scene& s, glm::vec3 p, glm::vec3 n) {
  for (uint32_t t = 0; t < s.triangle_count(); ++t) {
    const glm::vec3 c = s.cross(t);
    if (glm::dot(glm::normalize(c), glm::normalize(n)) < 0.99f) continue;
    const glm::vec3 a = s.vertex(t, 0), e1 = s.vertex(t, 1) - a, e2 = s.vertex(t, 2) - a, d = p - a;
    if (std::abs(glm::dot(d, glm::normalize(c))) > 1e-5f) continue;
    const float cc = glm::dot(c, c);
    const float u = glm::dot(glm::cross(d, e2), c) / cc, v = glm::dot(glm::cross(e1, d), c) / cc;
    if (u >= -1e-5f && v >= -1e-5f && u + v <= 1.0f + 1e-5f) return t;
  }
  return UINT32_MAX;
}

// The paper's transfer (the patches themselves as receivers), with no emitters or sky.
inline Receivers patch_receivers(const Scene& s, const Patches& p, const RayScene& rays) {
  TransferOptions o;
  o.kind = TransferKind::kPatches;
  return make_receivers(s, p, rays, std::vector<glm::vec3>(p.size(), glm::vec3(0.0f)), std::vector<float>(p.size(), 0.0f), o);
}

inline Scene finished(Scene s) {
  finish_scene(s, "test");
  return s;
}

}  // namespace radiosity::test
