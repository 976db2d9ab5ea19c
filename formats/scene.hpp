// scene.hpp - building and reading scenes (formats/scene.cpp, obj.cpp, gltf.cpp, image.cpp): the
// loaders behind load_scene, the builders tests and benchmarks use, and the materials' textures.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// Bilinear lookup at uv with the texture's wrap modes (the GL pass samples the same, mipmapped):
// linear RGB (sRGB decoded per texel before filtering) and alpha.
glm::vec4 sample_texture(const Texture& texture, glm::vec2 uv);

// A texture's mip pyramid for the CPU final image: linear RGB and alpha per texel, level 0 the
// texture, each next level the 2 x 2 box mean of the one before (as glGenerateMipmap), down to 1 x 1.
struct MipTexture {
  std::vector<std::vector<glm::vec4>> levels;
  std::vector<glm::ivec2> size;
  Texture::Wrap wrap_s = Texture::Wrap::kRepeat, wrap_t = Texture::Wrap::kRepeat;
};
MipTexture make_mip_texture(const Texture& texture);
// Trilinear lookup at level of detail `lod` (log2 of texels per sample; clamped to the pyramid), as
// GL_LINEAR_MIPMAP_LINEAR samples.
glm::vec4 sample_mip(const MipTexture& texture, glm::vec2 uv, float lod);
// An area filter over a sample's footprint, as GL's anisotropic filtering (EXT_texture_filter_
// anisotropic) approximates one: `axis_a`, `axis_b` the footprint's two axes in uv units (its whole
// extent along each). Up to kMaxAnisotropy trilinear taps evenly spread along the longer axis, each
// at the level whose bilinear texel spreads a value as a box as wide as the shorter axis does (the
// same variance: log2 of its length in texels less log2(sqrt 3); the longer's / kMaxAnisotropy when
// that is more). A footprint no longer than it is wide, or magnified (its longer axis within a
// texel), takes one tap: sample_mip at its level; one wider than kMaxAnisotropy times the texture
// reads the texture's mean.
inline constexpr int kMaxAnisotropy = 16;
glm::vec4 sample_footprint(const MipTexture& texture, glm::vec2 uv, glm::vec2 axis_a, glm::vec2 axis_b);

// The .radz scene fingerprint (formats/RADZ.md, FPRT): FNV-1a 64 over the files a loader read, in the
// order the spec lists, each as its size (u64, little-endian) followed by its bytes. Another tool with
// the same files computes the same value without reproducing this loader.
struct SourceHash {
  uint64_t value = 0xcbf29ce484222325ull;  // FNV-1a 64 offset basis
  void add_file(std::span<const uint8_t> bytes);
};

// Builds scenes in code (tests, benchmarks): the quad a b c d, counter-clockwise seen from its front,
// as two triangles; and an axis-aligned box [lo, hi] whose faces point inwards (a room) or outwards
// (a solid). `group` indexes scene.groups, which grows as needed. Call finish_scene afterwards.
// When scene.texcoords is not empty (a caller starts it with one uv per existing vertex), the quad's
// corners a b c d get uv (0,0) (1,0) (1,1) (0,1).
void add_quad(Scene& scene, glm::vec3 a, glm::vec3 b, glm::vec3 c, glm::vec3 d, uint32_t material, uint32_t group = 0);
void add_box(Scene& scene, glm::vec3 lo, glm::vec3 hi, uint32_t material, bool inward, uint32_t group = 0);
// The same surfaces with every triangle split into k x k similar triangles (midpoint lattice), for
// tests and benchmarks that need the same scene at another tessellation; finished (finish_scene).
Scene subdivide(const Scene& scene, int k);

Scene load_obj(const std::string& path);
Scene load_gltf(const std::string& path);

// Drops zero-area and duplicate triangles, validates indices and materials and fills bounds; both
// loaders end with it. `file` names the source in errors and warnings.
void finish_scene(Scene& scene, const std::string& file);

// Names joined for one warning line: "a, b and c" (the loaders say once what they do not model).
std::string name_list(const std::vector<std::string>& names);

// sRGB electro-optical transfer function (IEC 61966-2-1): display-encoded [0, 1] to linear.
float srgb_to_linear(float v);

// An image file as a material texture (OpenImageIO): 8-bit RGBA as Texture stores it. Throws Error
// when the file cannot be read or holds more than kMaxTexturePixels texels.
constexpr uint64_t kMaxTexturePixels = uint64_t(1) << 26;
Texture read_texture(const std::string& path);
// Mean linear RGB of a texture (sRGB decoded per texel).
glm::vec3 texture_mean(const Texture& texture);

}  // namespace radiosity
