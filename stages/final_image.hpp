// final_image.hpp - the final image on the CPU (stages/final_image.cpp): what the GL pass draws, from
// Embree primary rays; and the lit scene per triangle corner for the baked glTF.
#pragma once

#include <glm/glm.hpp>

#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"
#include "formats/scene.hpp"
#include "stages/receivers.hpp"
#include "stages/sampling.hpp"

namespace radiosity {

// What one view keeps between frames that differ only in their lights (ImageOptions::view_cache;
// FrameRenderer holds one): the first pass's samples (`surface`: per sample its pixel, point,
// normals, albedo, emission; per pixel and triangle the transfer lookup's weights and the gather
// site), so a relit frame casts no primary rays, reads no texture and takes no lookup weights; and
// the per-pixel gather's paths (gather_paths of its anchors and of the sites that take their own
// rays), so it casts no gather rays, only the lights' shadow rays at the pixels and at the hits.
// `view` is what both depend on (the camera, the image size, the sampling and gather options, the
// receivers; bit for bit), compared at every frame: another view starts anew. What could exceed
// `limit` bytes is not kept: the surface first, then the paths (GatherPaths::bound of the sites to
// be traced: 4 bytes a hit, 20 where the frame's lights are tested at the hits); 256 rays from
// every second pixel of Sponza's sun view at 256 x 192 keep 100 MB of paths. Paths kept with the
// hits' points serve every frame of the view; paths kept without them (a frame without lights)
// serve frames without lights, and one with lights traces them anew, with. The refined pixels,
// which the frame's own light picks, are shaded anew.
struct ViewSurface;  // final_image.cpp
struct ViewCache {
  std::vector<uint32_t> view;
  std::shared_ptr<const ViewSurface> surface;  // null: not kept
  GatherPaths anchors, own;
  bool valid = false;  // anchors and own hold this view's gather paths
  bool over = false;   // this view's paths would not fit: its frames trace them anew without keeping
  bool surface_over = false;  // nor would its surface: its frames shade it anew without keeping
  size_t reused = 0;          // frames that took the kept paths
  size_t surface_reused = 0;  // frames that took the kept surface
  size_t limit = size_t(1) << 30;
  size_t surface_bytes() const;
  // What it holds: the surface and the paths, the latter whether or not they are complete yet.
  size_t held() const { return surface_bytes() + anchors.bytes() + own.bytes(); }
  size_t bytes() const { return valid ? held() : surface_bytes(); }
  // Empty for another view (its limit kept).
  void clear() { *this = ViewCache{{}, nullptr, {}, {}, false, false, false, 0, 0, limit}; }
  // The paths dropped, the surface kept; `too_big`: this view's paths do not fit.
  void clear_paths(bool too_big) { anchors = {}, own = {}, valid = false, over = too_big, reused = 0; }
};

struct ImageOptions {
  int supersample = 2;    // samples per pixel along each axis, at the centres of a regular grid
  glm::vec3 sky{0.0f};    // radiance where the camera sees no surface (--sky)
  // One sample (the pixel's centre) for a pixel whose neighbours lie on its own surface; false:
  // every pixel its whole grid, the GL pass's samples exactly.
  bool adaptive = true;
  // A first bounce gathered per pixel (0: none): `gather` cosine-weighted rays (rounded down to a
  // square, stratified) from each pixel's point where the lookup is taken (gather_at), each ray
  // that meets the front of a surface bringing the radiosity of the receiver there
  // (gather_radiosity, albedo x irradiance), one that leaves the scene pi x sky; the lookup then
  // carries gather_base alone (the receivers' light less what their own gather brings: the
  // emitters' next-event part). The receivers' light is right on average over a receiver's sample
  // points; this follows the surface within a receiver (a crevice, a moulding's sunlit face, a wall
  // a few centimetres from the eye) where the camera looks. Both spans per receiver; empty: none.
  uint32_t gather = 0;
  // The gather's rays leave every gather_spacing-th pixel along each axis; the pixels between take
  // their irradiance from those on their own plane (FinalImage::render). 1: every pixel its own.
  uint32_t gather_spacing = 4;
  // A site takes the anchors within gather_radius x their rays' harmonic mean hit distance (in the
  // scene, on its own plane), that radius kept within [1.5, gather_window] x gather_spacing pixels.
  float gather_radius = 0.05f;
  uint32_t gather_window = 3;
  std::span<const glm::vec3> gather_radiosity, gather_base;
  // The lights' direct light at each gather ray's hit, with a shadow ray (gather_at's `lights`):
  // gather_radiosity then leaves it out. Beyond gather_lights_near receiver cells, where the
  // receiver's sample points agree (gather_light_state), the hit takes theirs (GatherOptions).
  bool gather_lights = false;
  float gather_lights_near = INFINITY;
  std::span<const uint8_t> gather_light_state;
  // The emitters' direct light at each gather site by next-event estimation, this many shadow rays
  // (gather_at's emitters); 0: the receivers' next-event light through the lookup (gather_base).
  uint32_t gather_emitter_rays = 0;
  // What a view keeps between frames that change only their lights (ViewCache); null: all anew.
  ViewCache* view_cache = nullptr;
};

// The image gl::Runtime::render draws, from Embree primary rays on all cores: per sample, the first
// hit's emission + albedo / pi x (the lights' direct light with shadow rays, its cosine at the
// shading normal and nothing from behind the geometric surface, + the receivers' light through
// transfer_at); the albedo texture area-filtered over the sample's footprint on the surface
// (sample_footprint: up to 16 trilinear taps along its longer axis, at the shorter's level); a
// back face black; `sky` where no surface is hit. The box filter over ss x ss samples per pixel
// where a pixel's four neighbours' centres lie on another surface (an edge: another plane or
// material, a silhouette, the sky), its centre alone elsewhere (options.adaptive; the texture level
// of the whole pixel); per pixel and triangle, one transfer lookup and one shadow ray per light at
// the mean of its samples there (each sample keeps its own cosine). Then (options.adaptive) a pixel
// whose samples or whose neighbours differ by more than twice the image's RMS luminance is shaded
// again from (ss + 1)^2 Hammersley points with a shadow ray each: a sub-pixel sliver of sunlight or
// a shadow edge inside a pixel gets its share of the pixel, not 0, 1/2 or 1 of it.
// Holds the scene's textures as mip pyramids, so a frame loop builds it once. Linear RGB, rows top
// to bottom. `receivers` may be null (no transfer term).
class FinalImage {
 public:
  FinalImage(const Scene& scene, const RayScene& rays);
  std::vector<float> render(const Receivers* receivers, std::span<const glm::vec3> receiver_light, std::span<const Light> lights,
                            const Camera& camera, int width, int height, const ImageOptions& options) const;

 private:
  const Scene& scene_;
  const RayScene& rays_;
  std::vector<MipTexture> textures_;  // by Scene::textures index
  std::vector<std::array<glm::vec3, 2>> uv_gradient_;  // per triangle: gradients of u and v in its plane (0: none)
  std::vector<glm::vec3> normal_, corner_normal_;  // per triangle: unit geometric normal; 3 shading normals
  std::vector<uint8_t> flat_;                      // per triangle: its shading normals are its face normal
  Emitters emitters_;                              // for the per-pixel gather's next-event light
};

// The lit scene per triangle corner, the bake's COLOR_0 (write_lightmapped_glb): emission + albedo / pi x (the lights'
// direct irradiance at the corner, cosine at its shading normal, with a shadow ray + the receivers'
// light through transfer_at), the material's mean albedo (a vertex colour cannot hold a texture).
// Each corner is taken a millionth of the way towards the triangle's centroid, inside its triangle.
std::vector<glm::vec3> bake_corners(const Scene& scene, const Receivers& receivers, std::span<const glm::vec3> receiver_light,
                                    const RayScene& rays, std::span<const Light> lights);

}  // namespace radiosity
