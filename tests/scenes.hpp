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

inline Scene finished(Scene s) {
  finish_scene(s, "test");
  return s;
}

}  // namespace radiosity::test
