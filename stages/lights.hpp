// lights.hpp - direct light by ray casting on the CPU (stages/lights.cpp): the emitters through F, the
// punctual lights with shadow rays, and the emitters as cosine lights for the per-frame methods.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

struct Ray;

// Irradiance at each patch from the emitters' first flight: H1_i = sum_j F_ij pi L_j (a Lambertian
// emitter of radiance L has radiosity pi L; reciprocity form of the gathering sum).
std::vector<glm::vec3> direct_from_emitters(const FormFactors& f, const Patches& patches);

// The unshadowed irradiance from one punctual light at point p with normal n (the formulas above,
// and I max(0, d . -w) cos(theta) / d^2 for a cosine light; 0 when p faces away or lies outside the
// cone, range or hemisphere), and the shadow ray that decides visibility.
glm::vec3 light_irradiance(const Light& light, glm::vec3 p, glm::vec3 n, float eps, Ray* shadow);
// The same with what it derives from a light (the cones' cosines, the unit direction) computed once:
// for the loops that evaluate one light at many points.
struct PreparedLight {
  int type = 0;  // light_type_code: gl/shading.glsl's kLight* numbers
  glm::vec3 position{0.0f}, direction{0.0f, 0.0f, -1.0f};  // direction unit length
  float range = 0.0f, cos_outer = 0.0f, cos_inner = 1.0f;
  glm::vec3 intensity{0.0f};
};
PreparedLight prepare_light(const Light& light);
glm::vec3 light_irradiance(const PreparedLight& light, glm::vec3 p, glm::vec3 n, float eps, Ray* shadow);
// The light at p on a surface of geometric normal ng shaded with normal ns (the file's vertex
// normals, or ng): light_irradiance's, with its cosine at ns, and nothing from a light behind the
// geometric surface (one a smooth normal would reach): the rule of the final image, the bake, the
// per-pixel baselines (gl/passes.cpp's light_irradiance has it in GLSL).
glm::vec3 surface_light(const PreparedLight& light, glm::vec3 p, glm::vec3 ns, glm::vec3 ng, float eps, Ray* shadow);
glm::vec3 surface_light(const Light& light, glm::vec3 p, glm::vec3 ns, glm::vec3 ng, float eps, Ray* shadow);
// The light type as gl/shading.glsl numbers it: 0 point, 1 spot, 2 directional, 3 cosine.
int light_type_code(Light::Type type);

// The emitters as `count` cosine lights for the per-frame methods, which have no form
// factors: points stratified over the emissive triangles in proportion to their power (area x
// brightest channel of L), each standing for an equal share. A point on triangle t chosen with
// probability density p(x) (per area) carries intensity L_t / (count p(x)) along the normal, so the
// lights' total flux sum(pi I) is the emitters' flux sum(pi L A) exactly. Points sit eps above the
// surface; a double-sided emitter gives two lights per point, one per face. Deterministic per seed.
std::vector<Light> emitter_lights(const Scene& scene, uint32_t count, uint64_t seed);

// The lights' direct irradiance at points, the mean over each element's `m` consecutive sample
// points (direct_from_lights's formula and shadow rays). With `seen`, per element and light (at
// element x lights + light), of its sample points that face the light: kLightSeen where some see
// it, kLightHidden where some do not (both where they differ, 0 where none faces it); for the
// per-pixel gather's far hits (GatherOptions::light_state).
constexpr uint8_t kLightSeen = 1, kLightHidden = 2;
std::vector<glm::vec3> direct_at_samples(std::span<const glm::vec3> points, std::span<const glm::vec3> normals, uint32_t m,
                                         const RayScene& rays, std::span<const Light> lights, std::vector<uint8_t>* seen = nullptr);

// The direct irradiance on each patch from what does not move: the emitters (emitter_irradiance)
// and a uniform sky of radiance `sky`, pi sky times the patch's sky visibility.
std::vector<glm::vec3> fixed_irradiance(const Precomputed& d, glm::vec3 sky);

}  // namespace radiosity
