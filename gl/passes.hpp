// gl/passes.hpp - the runtime's GL passes (paper 3.2): shadow maps, direct light on patches, the
// compressed product S x sampled from a BC1 texture, and the final image.
#pragma once

#include <span>
#include <vector>

#include "gl/gl.hpp"
#include "radiosity.hpp"

namespace radiosity::gl {

struct Image {
  int width = 0, height = 0;
  std::vector<float> rgb;  // linear radiance, rows top to bottom
};

class Runtime {
 public:
  // Uploads the scene (one vertex per triangle corner, with the triangle's normal and material) and
  // the precomputed data. The context must stay alive and current while the Runtime is used.
  Runtime(Context& context, const Scene& scene, const Precomputed& data, int shadow_size = 512);
  ~Runtime();
  Runtime(const Runtime&) = delete;
  Runtime& operator=(const Runtime&) = delete;

  // Renders one shadow map per light: a cube of distances for point and spot lights, an
  // orthographic depth map over the scene bounds for directional lights. At most kMaxLights.
  void set_lights(std::span<const Light> lights);
  static constexpr int kMaxLights = 16;

  // Irradiance on each patch from the lights, the mean over its sample points, with shadow-map
  // visibility (4-tap PCF). Same formulas as direct_from_lights.
  std::vector<glm::vec3> direct_light();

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
  // maps + the patch irradiance `patch_light` transferred with the voxel lookup of
  // transfer_weights). `patch_light` is typically the emitters' direct light plus the indirect.
  // Each pixel averages supersample x supersample samples over its area (a box filter).
  Image render(const Camera& camera, int width, int height, std::span<const glm::vec3> patch_light, int supersample = 3);

 private:
  struct State;
  Context& context_;
  std::unique_ptr<State> s_;
};

}  // namespace radiosity::gl
