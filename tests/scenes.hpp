// tests/scenes.hpp - small scenes with known answers, built in code.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>

#include "radiosity.hpp"

namespace radiosity::test {

// A file name in this suite's folder under the system's temporary directory.
inline std::string temp_path(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / "radiosity-tests";
  std::filesystem::create_directories(dir);
  return (dir / name).string();
}

// Adds a material and returns its index.
inline uint32_t add_material(Scene& s, glm::vec3 albedo, glm::vec3 emission = glm::vec3(0.0f), const std::string& name = "m") {
  s.materials.push_back(Material{name, albedo, emission, false});
  return uint32_t(s.materials.size() - 1);
}

// Adds the quad a b c d (counter-clockwise seen from its front) as two triangles in group `group`.
inline void add_quad(Scene& s, glm::vec3 a, glm::vec3 b, glm::vec3 c, glm::vec3 d, uint32_t material, uint32_t group = 0) {
  uint32_t base = uint32_t(s.positions.size());
  s.positions.insert(s.positions.end(), {a, b, c, d});
  s.triangles.push_back({base, base + 1, base + 2});
  s.triangles.push_back({base, base + 2, base + 3});
  for (int k = 0; k < 2; ++k) {
    s.triangle_material.push_back(material);
    s.triangle_group.push_back(group);
  }
  while (s.groups.size() <= group) s.groups.push_back("g" + std::to_string(s.groups.size()));
}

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

// An axis-aligned box [lo, hi]; faces point inwards (a room) or outwards (a solid).
inline void add_box(Scene& s, glm::vec3 lo, glm::vec3 hi, uint32_t material, bool inward, uint32_t group = 0) {
  glm::vec3 p[8];
  for (int k = 0; k < 8; ++k) p[k] = {k & 1 ? hi.x : lo.x, k & 2 ? hi.y : lo.y, k & 4 ? hi.z : lo.z};
  // Each face listed counter-clockwise seen from outside.
  const int faces[6][4] = {{0, 4, 6, 2}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 2, 3, 1}, {4, 5, 7, 6}};
  for (const auto& f : faces) {
    if (inward) add_quad(s, p[f[3]], p[f[2]], p[f[1]], p[f[0]], material, group);
    else add_quad(s, p[f[0]], p[f[1]], p[f[2]], p[f[3]], material, group);
  }
}

inline Scene finished(Scene s) {
  finish_scene(s, "test");
  return s;
}

}  // namespace radiosity::test
