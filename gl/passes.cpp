// gl/passes.cpp - the runtime's GL passes (paper 3.2): shadow maps, direct light on patches (compute),
// the compressed product sampled from the BC1 texture (compute), and the final image (raster).
#include "gl/passes.hpp"
#include "gl/runtime_state.hpp"
#include "gl/shading_glsl.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"

#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/type_ptr.hpp>

#include <algorithm>
#include <map>
#include <numeric>
#include <cmath>
#include <cstring>

namespace radiosity::gl {

namespace {

// std430 layout of one light (see kLightGlsl).
struct GpuLight {
  float position[3];
  float type;  // 0 point, 1 spot, 2 directional, 3 cosine
  float direction[3];
  float range;
  float intensity[3];
  float texel;  // world size of one shadow texel at unit distance (point/spot) or absolute (directional)
  float cos_outer, cos_inner, layer, bias;
  float view_proj[16];  // directional: world -> shadow clip space
};
static_assert(sizeof(GpuLight) == 128, "std430 layout");

// The light loop shared by the direct-light compute pass and the final image (same formulas as
// direct_from_lights in stages/lights.cpp), with shadow-map visibility.
}  // namespace

const char* kLightGlsl = R"(
struct LightData { vec4 pos_type; vec4 dir_range; vec4 intensity_texel; vec4 cones_layer_bias; mat4 view_proj; };
layout(std430, binding = 10) readonly buffer Lights { LightData lights[]; };
uniform int light_count;
layout(binding = 0) uniform samplerCubeArray cube_shadows;  // distance to the light
layout(binding = 1) uniform sampler2DArray flat_shadows;    // distance along a directional light

float cube_visibility(LightData l, vec3 p, float d) {
  vec3 dir = p - l.pos_type.xyz;
  vec3 t = normalize(abs(dir.x) < 0.9 * length(dir) ? cross(dir, vec3(1, 0, 0)) : cross(dir, vec3(0, 1, 0)));
  vec3 b = normalize(cross(dir, t));
  float r = 1.5 * l.intensity_texel.w * d;  // PCF footprint: 1.5 texels
  float lit = 0.0;
  for (int k = 0; k < 4; ++k) {
    vec2 o = vec2(k & 1, k >> 1) * 2.0 - 1.0;
    vec3 q = dir + r * (o.x * t + o.y * b) * 0.5;
    float stored = texture(cube_shadows, vec4(q, l.cones_layer_bias.z)).r;
    lit += (d - l.cones_layer_bias.w * d - 2.0 * l.intensity_texel.w * d <= stored) ? 0.25 : 0.0;
  }
  return lit;
}

float flat_visibility(LightData l, vec3 p) {
  vec4 q = l.view_proj * vec4(p, 1.0);
  vec2 uv = q.xy * 0.5 + 0.5;
  if (any(lessThan(uv, vec2(0))) || any(greaterThan(uv, vec2(1)))) return 1.0;
  float along = dot(p - l.pos_type.xyz, normalize(l.dir_range.xyz));  // as the shadow pass stored it
  vec2 texel = vec2(1.0) / vec2(textureSize(flat_shadows, 0).xy);
  float lit = 0.0;
  for (int k = 0; k < 4; ++k) {
    vec2 o = (vec2(k & 1, k >> 1) - 0.5) * 1.5 * texel;
    float stored = texture(flat_shadows, vec3(uv + o, l.cones_layer_bias.z)).r;
    lit += (along - l.cones_layer_bias.w - 2.0 * l.intensity_texel.w <= stored) ? 0.25 : 0.0;
  }
  return lit;
}

// Irradiance from light l at p with normal n, without visibility (light_unshadowed of
// gl/shading.glsl); `d` is the distance to it (0 for a directional light).
vec3 unshadowed(LightData l, vec3 p, vec3 n, out float d) {
  vec4 e = light_unshadowed(int(l.pos_type.w), l.pos_type.xyz, l.dir_range.xyz, l.dir_range.w, l.intensity_texel.rgb,
                            l.cones_layer_bias.x, l.cones_layer_bias.y, p, n);
  d = sqrt(e.w);
  return e.rgb;
}

// The light at p on a surface of geometric normal ng shaded with normal ns (the file's vertex
// normals, or ng): the cosine is the shading normal's, and a light behind the geometric surface
// gives nothing.
vec3 light_irradiance(vec3 p, vec3 ns, vec3 ng) {
  vec3 sum = vec3(0);
  for (int k = 0; k < light_count; ++k) {
    LightData l = lights[k];
    float d;
    vec3 e = unshadowed(l, p, ns, d);
    if (e == vec3(0)) continue;
    if (dot(ng, light_direction(int(l.pos_type.w), l.pos_type.xyz, l.dir_range.xyz, p)) <= 0.0) continue;
    sum += e * (int(l.pos_type.w) == kLightDirectional ? flat_visibility(l, p) : cube_visibility(l, p, d));
  }
  return sum;
}
vec3 light_irradiance(vec3 p, vec3 n) { return light_irradiance(p, n, n); }
)";

// Alpha masks in every pass that draws the mesh (draw_mesh sets these per material): mask_mode 0
// none, 1 alpha_factor alone, 2 alpha_factor x the mask texture's channel at uv; the point is kept
// where that is >= alpha_cutoff (Scene::covered_at on the CPU).
const char* kMaskGlsl = R"(
layout(binding = 12) uniform sampler2D mask_texture;
uniform int mask_mode;
uniform float alpha_cutoff;
uniform float alpha_factor;
uniform int alpha_channel;
bool masked_out(vec2 uv) {
  if (mask_mode == 0) return false;
  float a = alpha_factor;
  if (mask_mode == 2) a *= texture(mask_texture, uv)[alpha_channel];
  return a < alpha_cutoff;
}
)";

namespace {

const char* kShadowVs = R"(#version 450 core
layout(location = 0) in vec3 position;
layout(location = 4) in vec2 texcoord;
uniform mat4 view_proj;
out vec3 world;
out vec2 uv;
void main() { world = position; uv = texcoord; gl_Position = view_proj * vec4(position, 1.0); }
)";
const char* kShadowFs = R"(
in vec3 world;
in vec2 uv;
uniform vec3 light_pos;
uniform vec3 light_dir;  // directional: store the distance along it from the near plane
uniform int directional;
layout(location = 0) out float distance_out;
void main() {
  if (masked_out(uv)) discard;  // light passes the holes of an alpha mask
  distance_out = directional == 1 ? dot(world - light_pos, light_dir) : length(world - light_pos);
}
)";

const char* kDirectCs = R"(
layout(local_size_x = 64) in;
layout(std430, binding = 1) readonly buffer Samples { vec4 samples[]; };  // point, normal pairs
layout(std430, binding = 2) writeonly buffer Out { vec4 irradiance[]; };
uniform uint n;
uniform uint m;
uniform float offset;
void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= n) return;
  vec3 sum = vec3(0);
  for (uint q = 0; q < m; ++q) {
    vec3 p = samples[2 * (i * m + q)].xyz, nn = samples[2 * (i * m + q) + 1].xyz;
    sum += light_irradiance(p + offset * nn, nn);
  }
  irradiance[i] = vec4(sum / float(m), 0);
}
)";

const char* kMatvecCs = R"(
layout(local_size_x = 64) in;
layout(binding = 2) uniform sampler2D blocks;  // BC1 texture: texel (b, a) = row a, column b
layout(std430, binding = 1) readonly buffer X { vec4 x[]; };              // patch order
layout(std430, binding = 2) readonly buffer Perm { uint perm[]; };
layout(std430, binding = 3) readonly buffer RowScale { vec4 row_scale[]; };  // by texture row
layout(std430, binding = 4) readonly buffer ColScale { vec4 col_scale[]; };  // by patch
layout(std430, binding = 5) readonly buffer OutBegin { uint obegin[]; };
layout(std430, binding = 6) readonly buffer OutCol { uint ocol[]; };
layout(std430, binding = 7) readonly buffer OutVal { vec4 oval[]; };
layout(std430, binding = 8) writeonly buffer Y { vec4 y[]; };              // patch order
uniform uint n;
uniform vec3 maxv;
uniform vec3 shift;
shared vec3 partial[64];
void main() {
  uint a = gl_WorkGroupID.x, t = gl_LocalInvocationID.x;
  vec3 acc = vec3(0);
  for (uint b = t; b < n; b += 64u) {
    vec3 code = round(texelFetch(blocks, ivec2(b, a), 0).rgb * 255.0);
    // inverse of paper eq. (5); code 0 stands for zero (gl/shading.glsl)
    vec3 v = vec3(log_decode(code.r, maxv.r, shift.r), log_decode(code.g, maxv.g, shift.g), log_decode(code.b, maxv.b, shift.b));
    uint j = perm[b];
    acc += v * col_scale[j].rgb * x[j].rgb;
  }
  partial[t] = acc;
  barrier();
  for (uint s = 32u; s > 0u; s >>= 1) {
    if (t < s) partial[t] += partial[t + s];
    barrier();
  }
  if (t == 0u) {
    uint i = perm[a];
    vec3 sum = partial[0] * row_scale[a].rgb;
    for (uint q = obegin[i]; q < obegin[i + 1u]; ++q) sum += oval[q].rgb * x[ocol[q]].rgb;
    y[i] = vec4(sum, 0);
  }
}
)";

const char* kClassicCs = R"(#version 450 core
layout(local_size_x = 64) in;
layout(std430, binding = 1) readonly buffer F { float f[]; };      // n x n, row-major
layout(std430, binding = 2) readonly buffer Albedo { vec4 albedo[]; };
layout(std430, binding = 3) readonly buffer H1 { vec4 h1[]; };
layout(std430, binding = 4) readonly buffer Hin { vec4 hin[]; };
layout(std430, binding = 5) writeonly buffer Hout { vec4 hout[]; };
uniform uint n;
shared vec3 partial[64];
void main() {
  uint i = gl_WorkGroupID.x, t = gl_LocalInvocationID.x;
  vec3 acc = vec3(0);
  for (uint j = t; j < n; j += 64u) acc += f[i * n + j] * albedo[j].rgb * hin[j].rgb;
  partial[t] = acc;
  barrier();
  for (uint s = 32u; s > 0u; s >>= 1) {
    if (t < s) partial[t] += partial[t + s];
    barrier();
  }
  if (t == 0u) hout[i] = vec4(h1[i].rgb + partial[0], 0);
}
)";

const char* kDecodeCs = R"(#version 450 core
layout(local_size_x = 64) in;
layout(binding = 2) uniform sampler2D blocks;
layout(std430, binding = 1) writeonly buffer Out { uint texels[]; };
uniform uint size;
void main() {
  uint k = gl_GlobalInvocationID.x;
  if (k >= size * size) return;
  uvec3 c = uvec3(round(texelFetch(blocks, ivec2(k % size, k / size), 0).rgb * 255.0));
  texels[k] = c.r | (c.g << 8) | (c.b << 16);
}
)";

}  // namespace

const char* kSceneVs = R"(#version 450 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec3 albedo;
layout(location = 3) in vec4 emission;  // w: 1 if the material emits from both faces
layout(location = 4) in vec2 texcoord;
layout(location = 5) in float triangle;  // the scene's triangle index (exact in a float below 2^24)
layout(location = 6) in vec3 shading;    // the vertex's shading normal, on the face's side
uniform mat4 view_proj;
out vec3 world;
out vec2 uv;
out vec3 shading_normal;
flat out vec3 face_normal;
flat out vec3 face_albedo;
flat out vec4 face_emission;
flat out uint face_triangle;
invariant gl_Position;  // the depth pre-pass and the shading pass must rasterise identical depths
void main() {
  world = position;
  uv = texcoord;
  shading_normal = shading;
  face_normal = normal;
  face_albedo = albedo;
  face_emission = emission;
  face_triangle = uint(triangle + 0.5);
  gl_Position = view_proj * vec4(position, 1.0);
}
)";

namespace {

// The depth pre-pass: depth only, so that the shading pass runs its transfer lookup once per pixel
// instead of once per covering surface (Sponza's overdraw is several layers deep).
const char* kDepthFs = R"(
in vec2 uv;
void main() { if (masked_out(uv)) discard; }
)";

const char* kSceneFs = R"(
in vec3 world;
in vec2 uv;
in vec3 shading_normal;
flat in vec3 face_normal;
flat in vec3 face_albedo;
flat in vec4 face_emission;
flat in uint face_triangle;
layout(location = 0) out vec4 color;
layout(std430, binding = 13) readonly buffer ReceiverLight { vec4 receiver_light[]; };
uniform float offset;
uniform int use_transfer;  // 0: a Runtime without receivers
// The material's albedo texture (sRGB texels: sampling returns linear) times its factor, one draw per
// material; has_texture 0: face_albedo (the material's albedo) as it is.
layout(binding = 11) uniform sampler2D albedo_texture;
uniform int has_texture;
uniform vec3 albedo_factor;

vec3 transfer(vec3 p, vec3 n) {
  LookupWeights tw = transfer_weights_at(face_triangle, p, n);
  vec3 sum = vec3(0);
  for (uint k = 0u; k < tw.count; ++k) sum += tw.weight[k] * receiver_light[tw.receiver[k]].rgb;
  return sum;
}

void main() {
  if (masked_out(uv)) discard;
  // Patches are one-sided: the back of a surface is black, unless it is double-sided (w = 1): then
  // its twin (Scene::triangle_twin, the same surface wound the other way) shades this pixel.
  if (!gl_FrontFacing) {
    if (face_emission.w > 0.5) discard;
    color = vec4(0, 0, 0, 1);
    return;
  }
  vec3 ng = normalize(face_normal);
  vec3 ns = dot(shading_normal, shading_normal) > 0.0 ? normalize(shading_normal) : ng;
  vec3 e = light_irradiance(world + offset * ng, ns, ng);
  if (use_transfer == 1) e += transfer(world, ng);
  if (use_lpv == 1) e += lpv_irradiance(world, ng);
  vec3 albedo = has_texture == 1 ? min(albedo_factor * texture(albedo_texture, uv).rgb, vec3(1)) : face_albedo;
  color = vec4(face_emission.rgb + albedo / 3.14159265358979 * e, 1);
}
)";

// The transfer lookup's accessors (gl/shading.glsl) over the packed LookupTable.
const char* kTransferAccessGlsl = R"(
layout(std430, binding = 14) readonly buffer TransferU { uint table_u[]; };
layout(std430, binding = 15) readonly buffer TransferF { vec4 table_f[]; };
uniform uint off_entry, off_cut, off_voxel, off_nb_begin, off_nb, off_element;
uniform vec3 grid_origin;
uniform float grid_cell;
uniform ivec3 grid_dims;
uniform float cos_max;
uint tri_begin(uint t) { return table_u[t]; }
uint entry_voxel(uint e) { return table_u[off_entry + 3u * e]; }
uint entry_receiver(uint e) { return table_u[off_entry + 3u * e + 1u]; }
uint entry_cut(uint e) { return table_u[off_entry + 3u * e + 2u]; }
uint cut_first(uint c) { return table_u[off_cut + 3u * c]; }
uint cut_count(uint c) { return table_u[off_cut + 3u * c + 1u]; }
uint cut_sides(uint c) { return table_u[off_cut + 3u * c + 2u]; }
vec4 cut_plane(uint k) { return table_f[k]; }
uint receiver_voxel(uint r) { return table_u[off_voxel + r]; }
ivec3 grid_coords(uint v);
ivec3 receiver_cell(uint r) { return grid_coords(table_u[off_voxel + r]); }
vec3 receiver_center(uint r) { return table_f[off_element + 2u * r].xyz; }
vec3 receiver_normal(uint r) { return table_f[off_element + 2u * r + 1u].xyz; }
uint nb_begin(uint r) { return table_u[off_nb_begin + r]; }
uint nb(uint q) { return table_u[off_nb + q]; }
)";

}  // namespace

std::string with_header(const char* body) {
  return std::string("#version 450 core\n") + kShadingGlsl + kLightGlsl + kLpvGlsl + kMaskGlsl + body;
}

namespace {
// The final pass: with_header and the transfer lookup.
std::string with_transfer(const char* body) {
  return std::string("#version 450 core\n#define SHADING_TRANSFER 1\n") + kTransferAccessGlsl + kShadingGlsl + kLightGlsl + kLpvGlsl +
         kMaskGlsl + body;
}
}  // namespace

std::string with_mask(const char* body) { return std::string("#version 450 core\n") + kMaskGlsl + body; }

// A material texture as a GL texture: `internal_format` (GL_SRGB8_ALPHA8 for colour, GL_RGBA8 for
// masks), trilinear mipmaps with sample_footprint's level bias (a bilinear texel spreading a value as
// a box of the footprint's width: -log2(sqrt 3)), the texture's wrap modes. A mask takes the bias
// too: its alpha test then reads sharper levels, nearer the rays' test at the texture itself. Not
// GL's anisotropic filtering (ARB/EXT_texture_filter_anisotropic), the CPU image's other half:
// Mesa 22.3's llvmpipe has it, but it made the GL image worse. Sponza's sun view at 256 x 192, GL
// image against the path tracer in 8 x 8 blocks (RESULTS.md): 4.19% before, 4.03% with the bias,
// 4.20% with it off the masks, 4.56% with anisotropic filtering.
namespace {
GLuint upload_texture(const Api& gl, const Texture& t, GLenum internal_format) {
  auto wrap = [](Texture::Wrap w) {
    return GLint(w == Texture::Wrap::kClamp ? GL_CLAMP_TO_EDGE : w == Texture::Wrap::kMirror ? GL_MIRRORED_REPEAT : GL_REPEAT);
  };
  GLuint id = 0;
  gl.GenTextures(1, &id);
  gl.BindTexture(GL_TEXTURE_2D, id);
  gl.PixelStorei(GL_UNPACK_ALIGNMENT, 1);
  gl.TexImage2D(GL_TEXTURE_2D, 0, GLint(internal_format), t.width, t.height, 0, GL_RGBA, GL_UNSIGNED_BYTE, t.rgba.data());
  gl.PixelStorei(GL_UNPACK_ALIGNMENT, 4);
  gl.GenerateMipmap(GL_TEXTURE_2D);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, wrap(t.wrap_s));
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, wrap(t.wrap_t));
  gl.TexParameterf(GL_TEXTURE_2D, GL_TEXTURE_LOD_BIAS, -0.5f * std::log2(3.0f));
  return id;
}
}  // namespace

void draw_mesh(const Api& gl, GLuint program, const Runtime::State& s) {
  const GLint u_has_texture = gl.GetUniformLocation(program, "has_texture"), u_factor = gl.GetUniformLocation(program, "albedo_factor");
  const GLint u_mask = gl.GetUniformLocation(program, "mask_mode"), u_cutoff = gl.GetUniformLocation(program, "alpha_cutoff"),
              u_alpha = gl.GetUniformLocation(program, "alpha_factor"), u_channel = gl.GetUniformLocation(program, "alpha_channel");
  for (const Runtime::State::Draw& d : s.draws) {
    gl.Uniform1i(u_has_texture, d.texture >= 0 ? 1 : 0);
    gl.Uniform3f(u_factor, d.factor.r, d.factor.g, d.factor.b);
    gl.Uniform1i(u_mask, d.mask_mode);
    gl.Uniform1f(u_cutoff, d.alpha_cutoff);
    gl.Uniform1f(u_alpha, d.alpha_factor);
    gl.Uniform1i(u_channel, d.alpha_channel);
    gl.ActiveTexture(GL_TEXTURE11);
    gl.BindTexture(GL_TEXTURE_2D, d.texture >= 0 ? s.material_textures[size_t(d.texture)] : 0);
    gl.ActiveTexture(GL_TEXTURE12);
    gl.BindTexture(GL_TEXTURE_2D, d.mask_texture);
    gl.DrawArrays(GL_TRIANGLES, d.first, d.count);
  }
  gl.ActiveTexture(GL_TEXTURE0);
}

GLuint make_buffer(const Api& gl, const void* data, size_t bytes) {
  GLuint b = 0;
  gl.GenBuffers(1, &b);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, b);
  gl.BufferData(GL_SHADER_STORAGE_BUFFER, GLsizeiptr(std::max<size_t>(bytes, 16)), data, GL_DYNAMIC_DRAW);
  return b;
}

std::vector<glm::vec4> widen(std::span<const glm::vec3> v) {
  std::vector<glm::vec4> out(v.size());
  for (size_t i = 0; i < v.size(); ++i) out[i] = glm::vec4(v[i], 0.0f);
  return out;
}

namespace {
const Precomputed& no_precompute() {
  static const Precomputed none;  // immutable: no hidden state, just the empty arrays
  return none;
}
}  // namespace

Runtime::Runtime(Context& context, const Scene& scene, int shadow_size) : Runtime(context, scene, no_precompute(), shadow_size) {}

Runtime::Runtime(Context& context, const Scene& scene, const Precomputed& data, int shadow_size, uint32_t max_texture)
    : context_(context), s_(std::make_unique<State>()) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  s.shadow_size = shadow_size;
  s.bounds = scene.bounds;
  s.offset = 1e-4f * scene.bounds.diagonal();
  const Patches& p = data.patches;
  const CompressedTransport& t = data.transport;
  s.n = uint32_t(p.size());
  s.m = p.size() ? p.sample_begin[1] - p.sample_begin[0] : 0;
  s.padded = t.blocks.empty() ? 0 : t.padded;
  // The texture's side is the padded patch count; beyond the GL's limit (16,384 on llvmpipe) the
  // matrix stays on the CPU (multiply() refuses, naming the limit) and everything else still runs.
  GLint gl_max_texture = 0;
  gl.GetIntegerv(GL_MAX_TEXTURE_SIZE, &gl_max_texture);
  s.texture_limit = uint32_t(std::max(gl_max_texture, 0));
  if (max_texture > 0) s.texture_limit = std::min(s.texture_limit, max_texture);
  if (s.padded > s.texture_limit) s.padded = 0, s.too_large = true;
  std::memcpy(s.max, t.max, sizeof s.max);
  std::memcpy(s.shift, t.shift, sizeof s.shift);

  // Programs.
  s.shadow_program = build_program(gl, kShadowVs, with_mask(kShadowFs).c_str());
  s.direct_program = build_compute(gl, with_header(kDirectCs).c_str());
  s.matvec_program = build_compute(gl, (std::string("#version 450 core\n") + kShadingGlsl + kMatvecCs).c_str());
  s.decode_program = build_compute(gl, kDecodeCs);
  s.classic_program = build_compute(gl, kClassicCs);
  s.scene_program = build_program(gl, kSceneVs, with_transfer(kSceneFs).c_str());
  s.depth_program = build_program(gl, kSceneVs, with_mask(kDepthFs).c_str());

  // Mesh: one vertex per triangle corner, 20 floats (position, face normal, albedo, emission +
  // sidedness, uv, triangle index, shading normal, padding), triangles grouped by material so that
  // each material's texture is bound for its range.
  if (scene.triangle_count() >= (size_t(1) << 24)) throw Error("GL: at most 2^24 triangles (their index travels as a float)");
  constexpr int kFloats = 20;
  std::vector<float> v;
  v.reserve(scene.triangle_count() * 3 * kFloats);
  std::vector<uint32_t> order(scene.triangle_count());
  std::iota(order.begin(), order.end(), 0u);
  std::stable_sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) { return scene.triangle_material[a] < scene.triangle_material[b]; });
  for (uint32_t tri : order) {
    const glm::vec3 nn = glm::normalize(scene.cross(tri));
    const uint32_t material = scene.triangle_material[tri];
    const Material& mat = scene.materials[material];
    if (s.draws.empty() || s.draws.back().material != material)
      s.draws.push_back({material, GLint(v.size() / kFloats), 0, mat.albedo_texture, mat.albedo_factor,
                         mat.masked ? (mat.alpha_texture >= 0 && !scene.texcoords.empty() ? 2 : 1) : 0, 0, mat.alpha_cutoff,
                         mat.alpha_factor, mat.alpha_channel});
    s.draws.back().count += 3;
    const glm::vec3 a = mat.albedo;  // the material's mean (the RSM of LPV uses it; the scene pass samples the texture)
    for (int k = 0; k < 3; ++k) {
      const glm::vec3 pos = scene.vertex(tri, k), sn = scene.corner_normal(tri, k);
      const glm::vec2 uv = scene.texcoord(tri, k);
      const float row[kFloats] = {pos.x, pos.y, pos.z, nn.x, nn.y, nn.z, a.r, a.g, a.b,
                                  mat.emission.r, mat.emission.g, mat.emission.b, mat.double_sided ? 1.0f : 0.0f, uv.x, uv.y,
                                  float(tri), sn.x, sn.y, sn.z, 0.0f};
      v.insert(v.end(), row, row + kFloats);
    }
  }
  if (scene.texcoords.empty())
    for (Runtime::State::Draw& d : s.draws) d.texture = -1;
  // Mask textures: linear RGBA8 (alpha, or a grey map_d's value, is coverage as stored, no sRGB
  // decoding), mipmapped like the colour ones; one per texture that masks.
  std::map<int, GLuint> mask_of;
  for (Runtime::State::Draw& d : s.draws) {
    if (d.mask_mode != 2) continue;
    const int index = scene.materials[d.material].alpha_texture;
    auto [it, fresh] = mask_of.try_emplace(index, 0);
    if (fresh) {
      it->second = upload_texture(gl, scene.textures[size_t(index)], GL_RGBA8);
      s.mask_textures.push_back(it->second);
    }
    d.mask_texture = it->second;
  }
  // Material textures: sRGB 8-bit with mipmaps (sampling decodes to linear), the glTF wrap modes.
  for (const Texture& t : scene.textures) s.material_textures.push_back(upload_texture(gl, t, GL_SRGB8_ALPHA8));
  s.vertex_count = GLsizei(scene.triangle_count() * 3);
  s.corners.reserve(size_t(s.vertex_count));
  for (uint32_t tri = 0; tri < scene.triangle_count(); ++tri)
    for (int k = 0; k < 3; ++k) s.corners.push_back(scene.vertex(tri, k));
  gl.GenVertexArrays(1, &s.vao);
  gl.BindVertexArray(s.vao);
  gl.GenBuffers(1, &s.vbo);
  gl.BindBuffer(GL_ARRAY_BUFFER, s.vbo);
  gl.BufferData(GL_ARRAY_BUFFER, GLsizeiptr(v.size() * sizeof(float)), v.data(), GL_STATIC_DRAW);
  const GLsizei stride = kFloats * sizeof(float);
  const int sizes[7] = {3, 3, 3, 4, 2, 1, 3};
  for (int a = 0, off = 0; a < 7; off += sizes[a], ++a) {
    gl.EnableVertexAttribArray(GLuint(a));
    gl.VertexAttribPointer(GLuint(a), sizes[a], GL_FLOAT, GL_FALSE, stride, reinterpret_cast<void*>(size_t(off) * sizeof(float)));
  }

  // Patch data: sample points (direct light), albedo (classic bounces); the receivers' lookup
  // (LookupTable) and their light.
  std::vector<glm::vec4> samples(size_t(s.n) * s.m * 2);
  for (size_t q = 0; q < size_t(s.n) * s.m; ++q) {
    samples[2 * q] = glm::vec4(p.sample_point[q], 1.0f);
    samples[2 * q + 1] = glm::vec4(p.sample_normal[q], 0.0f);
  }
  s.samples_buffer = make_buffer(gl, samples.data(), samples.size() * sizeof(glm::vec4));
  const std::vector<glm::vec4> albedo = widen(p.albedo);
  s.albedo_buffer = make_buffer(gl, albedo.data(), albedo.size() * sizeof(glm::vec4));
  const Receivers& rc = data.receivers;
  s.out_buffer = make_buffer(gl, nullptr, std::max(size_t(s.n), rc.size()) * sizeof(glm::vec4));
  if (rc.kind == TransferKind::kGather && rc.samples > 0) {
    std::vector<glm::vec4> rs(rc.sample_point.size() * 2);
    for (size_t q = 0; q < rc.sample_point.size(); ++q) {
      rs[2 * q] = glm::vec4(rc.sample_point[q], 1.0f);
      rs[2 * q + 1] = glm::vec4(rc.sample_normal[q], 0.0f);
    }
    s.receiver_samples_buffer = make_buffer(gl, rs.data(), rs.size() * sizeof(glm::vec4));
    s.receiver_m = rc.samples;
  }
  s.x_buffer = make_buffer(gl, nullptr, size_t(s.n) * sizeof(glm::vec4));
  s.y_buffer = make_buffer(gl, nullptr, size_t(s.n) * sizeof(glm::vec4));
  s.receivers = uint32_t(data.receivers.size());
  if (s.receivers > 0) {
    if (data.receivers.pieces.begin.size() != scene.triangle_count() + 1)
      throw Error("GL: the receivers were made for " + std::to_string(data.receivers.pieces.begin.size() - 1) + " triangles, the scene has " +
                  std::to_string(scene.triangle_count()));
    s.table = lookup_table(data.receivers);
    s.table_u_buffer = make_buffer(gl, s.table.u.data(), s.table.u.size() * 4);
    s.table_f_buffer = make_buffer(gl, s.table.f.data(), s.table.f.size() * sizeof(glm::vec4));
    s.table.u = {};
    s.table.f = {};
  }
  s.rlight_buffer = make_buffer(gl, nullptr, size_t(s.receivers) * sizeof(glm::vec4));

  // The compressed transport: BC1 blocks as a DXT1 texture, factors and outliers as buffers.
  // (Methods that light the patches without the compressed matrix pass none: then no texture.)
  gl.GenTextures(1, &s.blocks_texture);
  gl.BindTexture(GL_TEXTURE_2D, s.blocks_texture);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
  gl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAX_LEVEL, 0);
  if (s.padded > 0) {
    gl.CompressedTexImage2D(GL_TEXTURE_2D, 0, GL_COMPRESSED_RGB_S3TC_DXT1_EXT, GLsizei(t.padded), GLsizei(t.padded), 0,
                            GLsizei(t.block_bytes()), t.blocks.data());
    check(gl, "uploading the BC1 texture");
  }
  s.perm_buffer = make_buffer(gl, t.perm.data(), t.perm.size() * 4);
  const std::vector<glm::vec4> rows = widen(t.row_scale), cols = widen(t.column_scale), vals = widen(t.outlier_value);
  s.row_buffer = make_buffer(gl, rows.data(), rows.size() * sizeof(glm::vec4));
  s.col_buffer = make_buffer(gl, cols.data(), cols.size() * sizeof(glm::vec4));
  s.obegin_buffer = make_buffer(gl, t.outlier_begin.data(), t.outlier_begin.size() * 4);
  s.ocol_buffer = make_buffer(gl, t.outlier_col.data(), t.outlier_col.size() * 4);
  s.oval_buffer = make_buffer(gl, vals.data(), vals.size() * sizeof(glm::vec4));

  // Shadow targets (resized by set_lights) and the lights buffer.
  gl.GenFramebuffers(1, &s.fbo);
  gl.GenRenderbuffers(1, &s.shadow_depth);
  gl.BindRenderbuffer(GL_RENDERBUFFER, s.shadow_depth);
  gl.RenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, shadow_size, shadow_size);
  s.lights_buffer = make_buffer(gl, nullptr, sizeof(GpuLight));
  set_lights({});
  check(gl, "creating the runtime");
}

Runtime::~Runtime() {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  for (GLuint p : {s.shadow_program, s.direct_program, s.matvec_program, s.decode_program, s.scene_program, s.depth_program, s.classic_program})
    gl.DeleteProgram(p);
  const GLuint classic[] = {s.f_buffer, s.albedo_buffer, s.h1_buffer, s.ha_buffer, s.hb_buffer};
  for (GLuint b : classic)
    if (b) gl.DeleteBuffers(1, &b);
  const GLuint buffers[] = {s.vbo, s.lights_buffer, s.samples_buffer, s.out_buffer, s.x_buffer, s.perm_buffer, s.row_buffer,
                            s.col_buffer, s.obegin_buffer, s.ocol_buffer, s.oval_buffer, s.y_buffer, s.table_u_buffer,
                            s.table_f_buffer, s.rlight_buffer, s.receiver_samples_buffer};
  gl.DeleteBuffers(GLsizei(std::size(buffers)), buffers);
  const GLuint textures[] = {s.cube_shadows, s.flat_shadows, s.blocks_texture};
  gl.DeleteTextures(GLsizei(std::size(textures)), textures);
  if (!s.material_textures.empty()) gl.DeleteTextures(GLsizei(s.material_textures.size()), s.material_textures.data());
  if (!s.mask_textures.empty()) gl.DeleteTextures(GLsizei(s.mask_textures.size()), s.mask_textures.data());
  gl.DeleteRenderbuffers(1, &s.shadow_depth);
  gl.DeleteFramebuffers(1, &s.fbo);
  gl.DeleteVertexArrays(1, &s.vao);
  delete_lpv(gl, s);
}

glm::vec3 cube_face_forward(int f) {
  const glm::vec3 fwd[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  return fwd[f];
}

glm::mat4 cube_face_view(int f, glm::vec3 eye) {
  const glm::vec3 up[6] = {{0, -1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}, {0, -1, 0}, {0, -1, 0}};
  return glm::lookAt(eye, eye + cube_face_forward(f), up[f]);
}

glm::mat4 directional_view_proj(glm::vec3 dir, const Bounds& bounds) {
  const float diag = std::max(bounds.diagonal(), 1e-6f);
  const glm::vec3 center = 0.5f * (bounds.lo + bounds.hi);
  const glm::vec3 up = std::abs(dir.y) < 0.9f ? glm::vec3(0, 1, 0) : glm::vec3(1, 0, 0);
  return glm::ortho(-0.5f * diag, 0.5f * diag, -0.5f * diag, 0.5f * diag, 0.0f, 2.0f * diag) * glm::lookAt(center - dir * diag, center, up);
}

void Runtime::set_lights(std::span<const Light> lights) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  if (lights.size() > size_t(kMaxLights)) throw Error("at most " + std::to_string(kMaxLights) + " lights are supported");
  const int size = s.shadow_size;
  int cubes = 0, flats = 0;
  for (const Light& l : lights) (l.type == Light::Type::kDirectional ? flats : cubes)++;
  // (Re)allocate the shadow arrays when the light counts change (a frame with the same lights
  // reuses them); at least one layer each so the samplers are always complete.
  cubes = std::max(cubes, 1), flats = std::max(flats, 1);
  if (cubes != s.cube_layers || flats != s.flat_layers) {
    for (GLuint* tex : {&s.cube_shadows, &s.flat_shadows}) {
      if (*tex) gl.DeleteTextures(1, tex);
      gl.GenTextures(1, tex);
    }
    gl.BindTexture(GL_TEXTURE_CUBE_MAP_ARRAY, s.cube_shadows);
    gl.TexImage3D(GL_TEXTURE_CUBE_MAP_ARRAY, 0, GL_R32F, size, size, 6 * cubes, 0, GL_RED, GL_FLOAT, nullptr);
    gl.BindTexture(GL_TEXTURE_2D_ARRAY, s.flat_shadows);
    gl.TexImage3D(GL_TEXTURE_2D_ARRAY, 0, GL_R32F, size, size, flats, 0, GL_RED, GL_FLOAT, nullptr);
    for (GLenum target : {GLenum(GL_TEXTURE_CUBE_MAP_ARRAY), GLenum(GL_TEXTURE_2D_ARRAY)}) {
      gl.BindTexture(target, target == GL_TEXTURE_CUBE_MAP_ARRAY ? s.cube_shadows : s.flat_shadows);
      gl.TexParameteri(target, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
      gl.TexParameteri(target, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
      gl.TexParameteri(target, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
      gl.TexParameteri(target, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    }
    s.cube_layers = cubes, s.flat_layers = flats;
  }

  const float diag = std::max(s.bounds.diagonal(), 1e-6f);
  const glm::vec3 center = 0.5f * (s.bounds.lo + s.bounds.hi);
  std::vector<GpuLight> gpu;
  gl.BindFramebuffer(GL_FRAMEBUFFER, s.fbo);
  gl.FramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, s.shadow_depth);
  gl.Viewport(0, 0, size, size);
  gl.Enable(GL_DEPTH_TEST);
  gl.DepthFunc(GL_LESS);
  gl.Disable(GL_CULL_FACE);
  gl.UseProgram(s.shadow_program);
  gl.BindVertexArray(s.vao);
  const GLint u_vp = gl.GetUniformLocation(s.shadow_program, "view_proj");
  const GLint u_pos = gl.GetUniformLocation(s.shadow_program, "light_pos");
  const GLint u_dir = gl.GetUniformLocation(s.shadow_program, "light_dir");
  const GLint u_directional = gl.GetUniformLocation(s.shadow_program, "directional");
  const float big = 1e30f;
  int cube_layer = 0, flat_layer = 0;
  for (const Light& l : lights) {
    GpuLight g{};
    std::memcpy(g.position, &l.position, 12);
    const glm::vec3 dir = glm::length(l.direction) > 0.0f ? glm::normalize(l.direction) : glm::vec3(0, 0, -1);
    std::memcpy(g.direction, &dir, 12);
    std::memcpy(g.intensity, &l.intensity, 12);
    g.range = l.range;
    g.cos_outer = std::cos(l.outer_cone);
    g.cos_inner = std::cos(l.inner_cone);
    if (l.type == Light::Type::kDirectional) {
      // Orthographic over the bounds, looking along the light from outside them.
      g.type = 2;
      g.layer = float(flat_layer);
      const glm::vec3 eye = center - dir * diag;
      const glm::mat4 vp = directional_view_proj(dir, s.bounds);
      std::memcpy(g.position, &eye, 12);  // distances are measured along the light from here
      std::memcpy(g.view_proj, glm::value_ptr(vp), 64);
      g.texel = diag / float(size);
      g.bias = 1e-3f * diag;
      gl.FramebufferTextureLayer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, s.flat_shadows, 0, flat_layer);
      gl.UniformMatrix4fv(u_vp, 1, GL_FALSE, glm::value_ptr(vp));
      gl.Uniform3f(u_pos, eye.x, eye.y, eye.z);
      gl.Uniform3f(u_dir, dir.x, dir.y, dir.z);
      gl.Uniform1i(u_directional, 1);
      gl.ClearColor(big, big, big, big);
      gl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
      draw_mesh(gl, s.shadow_program, s);
      ++flat_layer;
    } else {
      g.type = l.type == Light::Type::kSpot ? 1.0f : l.type == Light::Type::kCosine ? 3.0f : 0.0f;
      g.layer = float(cube_layer);
      g.texel = 2.0f / float(size);  // a 90-degree face spans 2 units at unit distance
      g.bias = 2e-3f;
      const glm::mat4 proj = glm::perspective(glm::radians(90.0f), 1.0f, 1e-3f * diag, 4.0f * diag);
      for (int f = 0; f < 6; ++f) {
        const glm::mat4 vp = proj * cube_face_view(f, l.position);
        gl.FramebufferTextureLayer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, s.cube_shadows, 0, 6 * cube_layer + f);
        gl.UniformMatrix4fv(u_vp, 1, GL_FALSE, glm::value_ptr(vp));
        gl.Uniform3f(u_pos, l.position.x, l.position.y, l.position.z);
        gl.Uniform1i(u_directional, 0);
        gl.ClearColor(big, big, big, big);
        gl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
        draw_mesh(gl, s.shadow_program, s);
      }
      ++cube_layer;
    }
    gpu.push_back(g);
  }
  s.lights.assign(lights.begin(), lights.end());
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, s.lights_buffer);
  gl.BufferData(GL_SHADER_STORAGE_BUFFER, GLsizeiptr(std::max<size_t>(gpu.size(), 1) * sizeof(GpuLight)), gpu.empty() ? nullptr : gpu.data(),
                GL_DYNAMIC_DRAW);
  gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
  check(gl, "rendering shadow maps");
}

void bind_lights(const Api& gl, GLuint program, const Runtime::State& s) {
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 10, s.lights_buffer);
  gl.Uniform1i(gl.GetUniformLocation(program, "light_count"), int(s.lights.size()));
  gl.ActiveTexture(GL_TEXTURE0);
  gl.BindTexture(GL_TEXTURE_CUBE_MAP_ARRAY, s.cube_shadows);
  gl.ActiveTexture(GL_TEXTURE1);
  gl.BindTexture(GL_TEXTURE_2D_ARRAY, s.flat_shadows);
}

std::vector<glm::vec3> read_vec4s(const Api& gl, GLuint buffer, uint32_t n) {
  std::vector<glm::vec4> raw(n);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, buffer);
  gl.GetBufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(n * sizeof(glm::vec4)), raw.data());
  std::vector<glm::vec3> out(n);
  for (uint32_t i = 0; i < n; ++i) out[i] = glm::vec3(raw[i]);
  return out;
}

namespace {
// The direct-light pass over `count` elements of m sample points each in `samples`.
std::vector<glm::vec3> direct_pass(const Api& gl, const Runtime::State& s, GLuint samples, uint32_t count, uint32_t m) {
  gl.UseProgram(s.direct_program);
  bind_lights(gl, s.direct_program, s);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 1, samples);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 2, s.out_buffer);
  gl.Uniform1ui(gl.GetUniformLocation(s.direct_program, "n"), count);
  gl.Uniform1ui(gl.GetUniformLocation(s.direct_program, "m"), m);
  gl.Uniform1f(gl.GetUniformLocation(s.direct_program, "offset"), s.offset);
  gl.DispatchCompute((count + 63) / 64, 1, 1);
  gl.MemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT | GL_SHADER_STORAGE_BARRIER_BIT);
  check(gl, "direct light pass");
  return read_vec4s(gl, s.out_buffer, count);
}
}  // namespace

std::vector<glm::vec3> Runtime::direct_light() {
  context_.make_current();
  return direct_pass(context_.api(), *s_, s_->samples_buffer, s_->n, s_->m);
}

std::vector<glm::vec3> Runtime::receiver_direct_light() {
  context_.make_current();
  if (!s_->receiver_samples_buffer) throw Error("GL: these receivers have no sample points of their own");
  return direct_pass(context_.api(), *s_, s_->receiver_samples_buffer, s_->receivers, s_->receiver_m);
}

std::vector<glm::vec3> Runtime::multiply(std::span<const glm::vec3> x) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  if (s.too_large)
    throw Error("GL multiply: the compressed matrix of " + std::to_string(s.n) + " patches is wider than this GL's largest texture (" +
                std::to_string(s.texture_limit) + " texels); use --matvec cpu");
  if (x.size() != s.n || s.padded == 0) throw Error("GL multiply: no compressed matrix of this size was uploaded");
  const std::vector<glm::vec4> xs = widen(x);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, s.x_buffer);
  gl.BufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(xs.size() * sizeof(glm::vec4)), xs.data());
  gl.UseProgram(s.matvec_program);
  gl.ActiveTexture(GL_TEXTURE2);
  gl.BindTexture(GL_TEXTURE_2D, s.blocks_texture);
  const GLuint bindings[] = {s.x_buffer, s.perm_buffer, s.row_buffer, s.col_buffer, s.obegin_buffer, s.ocol_buffer, s.oval_buffer, s.y_buffer};
  for (GLuint k = 0; k < 8; ++k) gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, k + 1, bindings[k]);
  gl.Uniform1ui(gl.GetUniformLocation(s.matvec_program, "n"), s.n);
  gl.Uniform3f(gl.GetUniformLocation(s.matvec_program, "maxv"), s.max[0], s.max[1], s.max[2]);
  gl.Uniform3f(gl.GetUniformLocation(s.matvec_program, "shift"), s.shift[0], s.shift[1], s.shift[2]);
  gl.DispatchCompute(s.n, 1, 1);
  gl.MemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT | GL_SHADER_STORAGE_BARRIER_BIT);
  check(gl, "matrix-vector pass");
  return read_vec4s(gl, s.y_buffer, s.n);
}

std::vector<glm::vec3> Runtime::classic_bounces(const FormFactors& f, std::span<const glm::vec3> h1, uint32_t bounces) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  if (f.n != s.n || h1.size() != s.n) throw Error("GL classic bounces: sizes do not match the patch count");
  // Uploaded again for another F (its key), not only another address: a new F may reuse one.
  if (s.uploaded_f != f.key()) {
    for (GLuint* b : {&s.f_buffer, &s.h1_buffer, &s.ha_buffer, &s.hb_buffer})
      if (*b) gl.DeleteBuffers(1, b), *b = 0;
    s.f_buffer = make_buffer(gl, f.f.data(), f.f.size() * sizeof(float));
    s.h1_buffer = make_buffer(gl, nullptr, size_t(s.n) * sizeof(glm::vec4));
    s.ha_buffer = make_buffer(gl, nullptr, size_t(s.n) * sizeof(glm::vec4));
    s.hb_buffer = make_buffer(gl, nullptr, size_t(s.n) * sizeof(glm::vec4));
    s.uploaded_f = f.key();
  }
  const std::vector<glm::vec4> h = widen(h1);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, s.h1_buffer);
  gl.BufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(h.size() * sizeof(glm::vec4)), h.data());
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, s.ha_buffer);
  gl.BufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(h.size() * sizeof(glm::vec4)), h.data());
  gl.UseProgram(s.classic_program);
  gl.Uniform1ui(gl.GetUniformLocation(s.classic_program, "n"), s.n);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 1, s.f_buffer);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 2, s.albedo_buffer);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 3, s.h1_buffer);
  GLuint in = s.ha_buffer, out = s.hb_buffer;
  for (uint32_t k = 0; k < bounces; ++k) {
    gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 4, in);
    gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 5, out);
    gl.DispatchCompute(s.n, 1, 1);
    gl.MemoryBarrier(GL_SHADER_STORAGE_BARRIER_BIT | GL_BUFFER_UPDATE_BARRIER_BIT);
    std::swap(in, out);
  }
  check(gl, "classic bounces pass");
  return read_vec4s(gl, in, s.n);
}

std::vector<uint8_t> Runtime::decoded_texels() {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  const size_t count = size_t(s.padded) * s.padded;
  GLuint out = make_buffer(gl, nullptr, count * 4);
  gl.UseProgram(s.decode_program);
  gl.ActiveTexture(GL_TEXTURE2);
  gl.BindTexture(GL_TEXTURE_2D, s.blocks_texture);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 1, out);
  gl.Uniform1ui(gl.GetUniformLocation(s.decode_program, "size"), s.padded);
  gl.DispatchCompute(GLuint((count + 63) / 64), 1, 1);
  gl.MemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT);
  std::vector<uint32_t> packed(count);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, out);
  gl.GetBufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(count * 4), packed.data());
  gl.DeleteBuffers(1, &out);
  check(gl, "decode pass");
  std::vector<uint8_t> texels(count * 3);
  for (size_t k = 0; k < count; ++k)
    for (int c = 0; c < 3; ++c) texels[3 * k + c] = uint8_t(packed[k] >> (8 * c));
  return texels;
}

Image Runtime::render(const Camera& camera, int out_width, int out_height, std::span<const glm::vec3> receiver_light, glm::vec3 sky,
                      int supersample) {
  // Rendered at supersample x the size and box-filtered down: each pixel is the mean over its area,
  // as the path tracer's jittered samples are (a visible emitter's edges would differ otherwise).
  const int ss = std::max(1, supersample);
  const int width = out_width * ss, height = out_height * ss;
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  if (receiver_light.size() != s.receivers) throw Error("render: receiver light size does not match the receiver count");
  const std::vector<glm::vec4> rl = widen(receiver_light);
  gl.BindBuffer(GL_SHADER_STORAGE_BUFFER, s.rlight_buffer);
  gl.BufferSubData(GL_SHADER_STORAGE_BUFFER, 0, GLsizeiptr(rl.size() * sizeof(glm::vec4)), rl.data());

  GLuint color = 0, depth = 0, fbo = 0;
  gl.GenTextures(1, &color);
  gl.BindTexture(GL_TEXTURE_2D, color);
  gl.TexImage2D(GL_TEXTURE_2D, 0, GL_RGBA32F, width, height, 0, GL_RGBA, GL_FLOAT, nullptr);
  gl.GenRenderbuffers(1, &depth);
  gl.BindRenderbuffer(GL_RENDERBUFFER, depth);
  gl.RenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, width, height);
  gl.GenFramebuffers(1, &fbo);
  gl.BindFramebuffer(GL_FRAMEBUFFER, fbo);
  gl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, color, 0);
  gl.FramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, depth);
  if (gl.CheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) throw Error("GL: the image framebuffer is incomplete");
  gl.Viewport(0, 0, width, height);
  gl.Enable(GL_DEPTH_TEST);
  gl.DepthFunc(GL_LESS);
  gl.ClearColor(sky.r, sky.g, sky.b, 1);  // what the camera sees where it sees no surface
  gl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);

  const float diag = std::max(s.bounds.diagonal(), 1e-6f);
  const float aspect = camera.aspect > 0.0f ? camera.aspect : float(width) / float(height);
  const float dist = glm::length(camera.eye - 0.5f * (s.bounds.lo + s.bounds.hi));
  const glm::mat4 vp = glm::perspective(camera.yfov, aspect, std::max(1e-4f * diag, 1e-3f * dist), dist + 2.0f * diag) *
                       glm::lookAt(camera.eye, camera.target, camera.up);
  gl.BindVertexArray(s.vao);
  gl.UseProgram(s.depth_program);
  gl.UniformMatrix4fv(gl.GetUniformLocation(s.depth_program, "view_proj"), 1, GL_FALSE, glm::value_ptr(vp));
  gl.ColorMask(GL_FALSE, GL_FALSE, GL_FALSE, GL_FALSE);
  draw_mesh(gl, s.depth_program, s);
  gl.ColorMask(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
  gl.DepthFunc(GL_LEQUAL);
  gl.DepthMask(GL_FALSE);
  const GLuint program = s.scene_program;
  gl.UseProgram(program);
  bind_lights(gl, program, s);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 13, s.rlight_buffer);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 14, s.table_u_buffer ? s.table_u_buffer : s.rlight_buffer);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 15, s.table_f_buffer ? s.table_f_buffer : s.rlight_buffer);
  gl.UniformMatrix4fv(gl.GetUniformLocation(program, "view_proj"), 1, GL_FALSE, glm::value_ptr(vp));
  const LookupTable& t = s.table;
  const std::pair<const char*, uint32_t> offsets[] = {{"off_entry", t.off_entry}, {"off_cut", t.off_cut}, {"off_voxel", t.off_voxel},
                                                      {"off_nb_begin", t.off_nb_begin}, {"off_nb", t.off_nb}, {"off_element", t.off_element}};
  for (const auto& [name, value] : offsets) gl.Uniform1ui(gl.GetUniformLocation(program, name), value);
  gl.Uniform3f(gl.GetUniformLocation(program, "grid_origin"), t.grid.origin.x, t.grid.origin.y, t.grid.origin.z);
  gl.Uniform1f(gl.GetUniformLocation(program, "grid_cell"), t.grid.cell);
  gl.Uniform3i(gl.GetUniformLocation(program, "grid_dims"), t.grid.dims.x, t.grid.dims.y, t.grid.dims.z);
  gl.Uniform1f(gl.GetUniformLocation(program, "cos_max"), t.cos_max);
  gl.Uniform1f(gl.GetUniformLocation(program, "offset"), s.offset);
  gl.Uniform1i(gl.GetUniformLocation(program, "use_transfer"), s.receivers > 0 ? 1 : 0);
  bind_lpv(gl, program, s);
  draw_mesh(gl, program, s);
  gl.DepthMask(GL_TRUE);
  gl.DepthFunc(GL_LESS);
  Image img;
  img.width = out_width;
  img.height = out_height;
  std::vector<float> rgba(size_t(width) * height * 4);
  gl.PixelStorei(GL_PACK_ALIGNMENT, 4);
  gl.ReadPixels(0, 0, width, height, GL_RGBA, GL_FLOAT, rgba.data());
  check(gl, "final image pass");
  gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
  gl.DeleteFramebuffers(1, &fbo);
  gl.DeleteRenderbuffers(1, &depth);
  gl.DeleteTextures(1, &color);
  img.rgb.assign(size_t(out_width) * out_height * 3, 0.0f);
  const float inv = 1.0f / float(ss * ss);
  for (int y = 0; y < height; ++y)  // GL rows run bottom to top
    for (int x = 0; x < width; ++x)
      for (int c = 0; c < 3; ++c)
        img.rgb[(size_t(y / ss) * out_width + x / ss) * 3 + c] += inv * rgba[(size_t(height - 1 - y) * width + x) * 4 + c];
  return img;
}

}  // namespace radiosity::gl
