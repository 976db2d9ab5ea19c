// vpl.hpp - instant radiosity (methods/vpl.cpp), a per-frame baseline without precomputation; light
// propagation volumes are a GL pass (gl/lpv.cpp, gl::Runtime::lpv_*).
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// Instant radiosity (Keller, "Instant Radiosity", SIGGRAPH 1997): light paths leave the lights, and
// every diffuse hit leaves a virtual point light (VPL) that then lights the image like a small
// Lambertian emitter, with ray-traced visibility (Embree).
struct VplOptions {
  uint32_t paths = 256;       // light paths, shared among the emitters and lights by power
  uint32_t max_bounces = 64;  // VPLs per path at most (Russian roulette by albedo ends most sooner)
  // The usual clamping against the 1/d^2 spikes of VPLs near the receiver: the distance in the
  // geometry term is at least this (world units); < 0: 0.02 x the scene's diagonal; 0: none. Only
  // bounce VPLs are clamped, never the direct light. It removes energy near corners (a bias).
  float clamp = -1.0f;
  uint32_t spp = 4;           // primary rays per pixel (stratified when a square: the GL pass's 3 x 3 box filter's role)
  uint64_t seed = 1;
  glm::vec3 sky{0.0f};        // radiance where the camera sees no surface (VPL lights nothing with it)
};

struct Vpls {
  // The direct light: the punctual lights as given, and the emitters as cosine lights (one per path
  // that starts on an emitter, emitter_lights).
  std::vector<Light> direct;
  // Bounce VPLs (struct of arrays): where, facing which way, and the flux they reflect
  // (incident flux x albedo); radiant intensity flux / pi max(0, normal . w).
  std::vector<glm::vec3> position, normal, flux;
  float clamp = 0.0f;            // the clamping distance in effect
  size_t size() const { return position.size(); }
};

// Traces the light paths. Paths go to each source in proportion to its power (brightest channel:
// emitters pi L A, point 4 pi I, spot 2 pi (1 - cos outer) I, directional E pi (diagonal / 2)^2, at
// least one each); a path starting with flux Phi leaves VPL flux Phi rho at each front-face hit,
// continues with probability max(rho) in a cosine-distributed direction (flux Phi rho / max(rho)),
// and ends at a back face, a miss or max_bounces. Deterministic per seed (one stream per path).
Vpls trace_vpls(const Scene& scene, const RayScene& rays, std::span<const Light> lights, const VplOptions& options);

// Irradiance at points with normals: the direct lights (light_irradiance) plus every VPL,
//   E_j = flux_j max(0, n_j . -w) max(0, n . w) / (pi max(d^2, clamp^2)),
// each with a shadow ray.
std::vector<glm::vec3> vpl_irradiance(const Vpls& vpls, const RayScene& rays, std::span<const glm::vec3> points,
                                      std::span<const glm::vec3> normals);

// The image: per pixel the mean over `spp` jittered rays of emission + albedo / pi x vpl_irradiance
// at the first hit (same camera and one-sided surfaces as the path tracer). Linear RGB, top row first.
std::vector<float> render_vpl(const Scene& scene, const RayScene& rays, const Vpls& vpls, const Camera& camera, int width,
                              int height, const VplOptions& options);

}  // namespace radiosity
