// gl/passes.hpp - the runtime's GL passes (paper 3.2): shadow maps, direct light on patches, the
// compressed product S x sampled from a BC1 texture, and the final image.
#pragma once

#include <span>
#include <vector>

#include "gl/gl.hpp"
#include "radiosity.hpp"
#include "stages/transport.hpp"

namespace radiosity::gl {

struct Image {
  int width = 0, height = 0;
  std::vector<float> rgb;  // linear radiance, rows top to bottom
};

// Light propagation volumes (Kaplanyan & Dachsbacher, "Cascaded Light Propagation Volumes for
// Real-Time Indirect Illumination", I3D 2010; one cascade). Formulas and conventions in gl/lpv.cpp.
struct LpvOptions {
  int grid = 16;          // cells along the longest side of the scene's bounds (cubic cells)
  int iterations = 32;    // propagation steps (light moves one cell per step: twice across the grid)
  int rsm_size = 32;      // reflective shadow map: texels per cube face (or per side, directional)
  bool occlusion = true;  // the geometry volume's blocking potential (never on the first step)
};

class Runtime {
 public:
  // Uploads the scene (one vertex per triangle corner, with the triangle's normal and material) and
  // the precomputed data. The context must stay alive and current while the Runtime is used.
  // max_texture: the widest BC1 texture of S to upload, 0 for the GL's GL_MAX_TEXTURE_SIZE (a
  // smaller value is taken below it: tests reach the too-wide path with a small matrix). A matrix
  // wider than that stays on the CPU: multiply() refuses, naming the limit; the other passes run.
  Runtime(Context& context, const Scene& scene, const Precomputed& data, int shadow_size = 512, uint32_t max_texture = 0);
  // The per-frame methods' runtime (LPV): the scene and its lights only, no patches, receivers or
  // matrix (render takes an empty receiver_light).
  Runtime(Context& context, const Scene& scene, int shadow_size = 512);
  ~Runtime();
  Runtime(const Runtime&) = delete;
  Runtime& operator=(const Runtime&) = delete;

  // Renders one shadow map per light: a cube of distances for point and spot lights, an
  // orthographic depth map over the scene bounds for directional lights. At most kMaxLights.
  void set_lights(std::span<const Light> lights);
  static constexpr int kMaxLights = 64;

  // Irradiance on each patch from the lights, the mean over its sample points, with shadow-map
  // visibility (4-tap PCF). Same formulas as direct_from_lights.
  std::vector<glm::vec3> direct_light();
  // The same on a final gather's receivers, from their own sample points.
  std::vector<glm::vec3> receiver_direct_light();

  // indirect = S x with S sampled from the BC1 texture (GL_COMPRESSED_RGB_S3TC_DXT1_EXT, decoded by
  // the driver), log decode, row and column factors and outliers, one work group per texture row.
  std::vector<glm::vec3> multiply(std::span<const glm::vec3> x);

  // Classical radiosity in the GL pass: K Jacobi bounces H_k+1 = H1 + F (rho H_k) with the float form
  // factors in a storage buffer, one work group per row, all channels in one pass over F per
  // bounce (same as classic_bounces). Uploads F on the first call (n^2 floats). Returns H_K.
  std::vector<glm::vec3> classic_bounces(const FormFactors& f, std::span<const glm::vec3> h1, uint32_t bounces);

  // The texture's texels as the driver decodes them (P x P x 3 codes, row by row), for tests.
  std::vector<uint8_t> decoded_texels();

  // The final image: per pixel, emission + albedo / pi (direct light from the lights with shadow
  // maps, cosine at the shading normal + the receivers' irradiance `receiver_light`, from
  // receiver_light(), through the transfer lookup transfer_at, which this pass runs from the same
  // text, gl/shading.glsl); `sky` where the camera sees no surface. Each pixel averages
  // supersample x supersample samples at the centres of a regular grid over its area (a box
  // filter), as FinalImage::render does on the CPU (stages/final_image.hpp). When an LPV is configured, its lookup
  // (lpv_irradiance) joins the irradiance. A Runtime made without receivers (an empty Precomputed)
  // takes an empty `receiver_light` and has no transfer term.
  Image render(const Camera& camera, int width, int height, std::span<const glm::vec3> receiver_light, glm::vec3 sky = glm::vec3(0.0f),
               int supersample = 2);

  // ---- Light propagation volume (gl/lpv.cpp), the per-frame baseline of `--method lpv` ----
  // Allocates the grid over the scene's bounds and injects the geometry volume (static geometry:
  // once). Throws Error for options outside grid 2..128, iterations 0..1024, rsm 4..512.
  void lpv_configure(const LpvOptions& options);
  // One frame: clear, reflective shadow maps from the lights of set_lights, injection, propagation.
  void lpv_update();
  // The steps of lpv_update, for tests: clear the grid; inject virtual point lights (flux, normal);
  // run `steps` propagation steps, adding each step's result to the accumulated grid.
  void lpv_clear();
  void lpv_inject(std::span<const glm::vec3> position, std::span<const glm::vec3> normal, std::span<const glm::vec3> flux);
  void lpv_propagate(int steps);
  // Irradiance from the accumulated grid at points with normals (the final image's lookup).
  std::vector<glm::vec3> lpv_irradiance(std::span<const glm::vec3> points, std::span<const glm::vec3> normals);
  // The accumulated grid: per cell (x fastest, then y, z) and colour, the 4 SH coefficients
  // (c00, c1x, c1y, c1z); and where it lies.
  std::vector<float> lpv_coefficients();
  glm::ivec3 lpv_dims() const;
  glm::vec3 lpv_origin() const;
  float lpv_cell() const;

  struct State;  // defined in gl/runtime_state.hpp, for the passes' own files only

 private:
  Context& context_;
  std::unique_ptr<State> s_;
};

}  // namespace radiosity::gl
