// pathtrace.hpp - the reference path tracer (methods/pathtrace.cpp), which every method is measured
// against.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

struct PathTraceOptions {
  uint32_t spp = 64;         // samples per pixel
  uint32_t max_depth = 64;   // path vertices at most (Russian roulette ends most paths long before)
  uint64_t seed = 1;
  bool progress = false;
  glm::vec3 sky{0.0f};       // uniform radiance of every direction that leaves the scene (--sky)
};

// A diffuse path tracer with next-event estimation (one emissive triangle sampled by power, combined
// with cosine-weighted BSDF sampling by the power heuristic; and every punctual light), Russian
// roulette after 3 bounces, the same one-sided surfaces, camera and lights as the GL pass, cosines
// at the shading normals (Scene::shading_normal), the sky where a ray leaves the scene (the
// camera's own rays too). Deterministic per seed, whatever the thread count. Linear RGB, rows top
// to bottom.
std::vector<float> path_trace(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const Camera& camera,
                              int width, int height, const PathTraceOptions& options);

// The same path tracer's estimate of the irradiance at points with (unit) normals: options.spp
// cosine-weighted paths from each point (stratified), E = pi x their mean radiance, which counts
// every emitter, bounce and the sky; `with_lights` adds the punctual lights' direct irradiance at
// the point (a shadow ray each), which the paths themselves never reach. For the energy audit
// (`radiosity bench transfer`). Deterministic per seed.
std::vector<glm::vec3> path_traced_irradiance(const Scene& scene, const RayScene& rays, std::span<const Light> lights,
                                              std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                                              const PathTraceOptions& options, bool with_lights);

}  // namespace radiosity
