// visibility.hpp - ray casting against the full-resolution scene; Embree stays inside visibility.cpp.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <memory>
#include <span>

namespace radiosity {

struct Scene;

struct Ray {
  glm::vec3 origin;
  glm::vec3 dir;  // need not be unit length; t is measured in units of |dir|
  float tnear = 0.0f;
  float tfar = 1e30f;
};

// A shadow ray towards a point q: Ray{p, q - p, ...} with t in units of |q - p|, stopping short of
// q (kShadowStop, a share of the distance) so that the surface q lies on does not shadow it.
constexpr float kShadowStop = 1.0f - 1e-4f;

// The shadow ray from p to q, leaving p past `eps`, a distance (RayScene::epsilon, a share of the
// scene's size): tnear = eps / |q - p| in the ray's units. A tnear of eps itself would be eps |q - p|
// in distance, scaling with the square of the scene's size: below float's resolution at the
// surface in a millimetre scene (the ray meets its own surface), metres past nearby occluders at 1e5.
inline Ray shadow_ray(glm::vec3 p, glm::vec3 q, float eps) {
  const float d = glm::length(q - p);
  return Ray{p, q - p, d > 0.0f ? eps / d : 0.0f, kShadowStop};
}

struct Hit {
  uint32_t triangle = UINT32_MAX;  // UINT32_MAX: the ray left the scene
  float t = 0.0f;
  bool front = false;  // hit the counter-clockwise (front) side of the triangle
  float u = 0.0f, v = 0.0f;  // barycentrics: the point is corner 0 + u (corner 1 - 0) + v (corner 2 - 0)
};

// A ray-tracing acceleration structure over every triangle of a scene (Embree 3, BVH built once).
// Thread-safe for queries; holds no reference to the Scene after construction.
class RayScene {
 public:
  explicit RayScene(const Scene& scene);
  ~RayScene();
  RayScene(const RayScene&) = delete;
  RayScene& operator=(const RayScene&) = delete;

  // Closest hit for each ray (hits.size() == rays.size()), traced in packets of 16; `coherent` when
  // neighbouring rays run nearly parallel from nearby origins (a camera's), which Embree traces faster.
  void intersect(std::span<const Ray> rays, std::span<Hit> hits, bool coherent = false) const;
  // For each ray, whether anything lies between tnear and tfar (visible[k] = 0 when occluded).
  // coherent: a hint to Embree, as for intersect (neighbouring rays of similar direction and origin).
  void occluded(std::span<const Ray> rays, std::span<uint8_t> visible, bool coherent = false) const;
  // Offset that keeps a ray leaving a surface from hitting that surface again (scene-relative).
  float epsilon() const { return epsilon_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  float epsilon_ = 1e-5f;
};

}  // namespace radiosity
