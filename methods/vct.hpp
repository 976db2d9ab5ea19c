// vct.hpp - voxel cone tracing on the CPU (methods/vct.cpp; Crassin et al. 2011), a baseline.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

constexpr int kMaxVctGrid = 256;  // 256^3 voxels, 24 bytes each (level 0, the coverage, the face slot) and 14 of mips: 637 MB; 96 bytes per voxel holding samples, 24 per surface; and vct_inject's 32 bytes a voxel of work space
// The cones: 6 marched whole, or 26, each of the five side cones as five narrower ones (vct.cpp:
// about 4 times the cost, closer to the path tracer on every scene measured; RESULTS.md, issue 35).
constexpr int kVctConesWhole = 6, kVctConesSplit = 26;
// Indirect bounces the voxels carry (--vct-bounces): 1 is Crassin et al.'s method (the voxels hold
// the direct light's first reflection); k > 1 gathers k - 1 more times at the voxels' surfaces,
// the sky's light included; 0: until a pass adds under kVctConverged of the light, at most
// kMaxVctBounces.
constexpr int kMaxVctBounces = 64;
constexpr double kVctConverged = 0.01;
struct VctOptions {
  int grid = 64;  // voxels along the bounds' longest side (--vct-grid), 2..kMaxVctGrid
  int cones = kVctConesSplit;  // --vct-cones: kVctConesWhole or kVctConesSplit
  int bounces = 0;  // --vct-bounces: 0 (until converged) or 1..kMaxVctBounces
  uint64_t seed = 1;
};

// The voxelised scene: surface samples (point, normal, albedo, area, voxel, surface), each voxel's
// surfaces (its samples grouped by the axis their normal is closest to, signed: the area-weighted
// mean point and normal, where the bounces gather), each voxel's coverage
// (the area of the surfaces in it, the triangles clipped to its cell, over a cell face's, at most
// 1) and, per frame, the mip pyramid of premultiplied (radiance x alpha, alpha): level 0 `size`^3
// voxels of edge `cell` from `origin` (x fastest), alpha the coverage (isotropic), the radiance the
// mean of what the voxel holds, by side in `faces` (what a cone sees of it, vct.cpp), each next level
// half as many along each axis, down to 1, in six blocks of its voxels, one per direction of
// travel (+x, -x, +y, -y, +z, -z; vct.cpp).
struct VctVolume {
  int size = 0;
  glm::vec3 origin{0.0f};
  float cell = 0.0f;
  std::vector<glm::vec3> sample_point, sample_normal, sample_albedo;
  std::vector<float> sample_area;
  std::vector<uint32_t> sample_voxel, sample_surface;
  std::vector<glm::vec3> surface_point, surface_normal;
  std::vector<float> coverage;
  // Level 0's light by the side it leaves: per voxel holding samples, its slot (else UINT32_MAX),
  // and per slot six (sum of area x radiance x max(0, +-n_axis), sum of area x max(0, +-n_axis)),
  // for +x, -x, +y, -y, +z, -z: what each axis's faces show a cone looking at them (vct.cpp).
  std::vector<uint32_t> face_slot;
  std::vector<glm::vec4> faces;
  std::vector<std::vector<glm::vec4>> levels;
  size_t bytes() const;
};

// Static, once: the grid (the size rounded up to a power of two, at least `grid` voxels across the
// bounds' longest side) and its surface samples, about 4 per cell face of area on each triangle
// (at least one), stratified; albedo textures sampled. O(scene area / cell^2 + T).
// Pre: 2 <= options.grid <= kMaxVctGrid.
VctVolume vct_voxelize(const Scene& scene, const VctOptions& options);
// Per frame: the lights' direct light at the samples (shadow rays), reflected (albedo E / pi) into
// their voxels (area-weighted, and by side: `faces`), then the anisotropic mips (per direction,
// each voxel its 2 x 2 x 2 children composited front to back along it, the four columns averaged;
// Crassin et al. sec. 4.2, vct.cpp says why). Then, for `bounces` != 1, passes that gather at each
// voxel surface by vct_irradiance (six whole cones, the sky `sky` where they leave the grid) and
// inject albedo (E_direct + E_gathered) / pi again, one bounce more each: the sky's own bounces and
// the lights' second and later ones (a Jacobi iteration of the voxels' radiosity). No light and no
// sky: no radiance at any level (the coverages stay). Returns the passes beyond the first, and
// whether the last one added under kVctConverged of the light (bounces 0; a fixed count: false).
// O(samples x lights + passes x (voxels + samples + surfaces x cones)), 32 bytes a voxel of work
// space besides the volume.
// Pre: 0 <= bounces <= kMaxVctBounces.
struct VctInjected {
  int passes = 0;
  bool converged = false;
};
VctInjected vct_inject(VctVolume& volume, const RayScene& rays, std::span<const Light> lights, glm::vec3 sky = glm::vec3(0.0f), int bounces = 1);
// Irradiance at p with normal n from six 60-degree cones marched front to back through the mips,
// with `cones` kVctConesSplit the five around the normal each as five cones of 15 degrees (vct.cpp
// has the cones and weights), adding optical depths; the sky `sky` for the transmittance a
// cone has left when it leaves the grid (a closed room: near zero). The bounces are the voxels'
// (vct_inject): one, the direct light's first reflection, or more. A voxel reaching p's own plane
// sends p none (it still blocks).
glm::vec3 vct_irradiance(const VctVolume& volume, glm::vec3 p, glm::vec3 n, glm::vec3 sky, int cones = kVctConesSplit);
// The image: per pixel ss x ss primary rays (Embree), emission + albedo / pi x (the lights' direct
// light with shadow rays + vct_irradiance); a back face black; `sky` where no surface is hit.
std::vector<float> vct_render(const Scene& scene, const RayScene& rays, const VctVolume& volume, std::span<const Light> lights,
                              const Camera& camera, int width, int height, glm::vec3 sky, int supersample, int cones = kVctConesSplit);

}  // namespace radiosity
