// gl/lpv.cpp - light propagation volumes (Kaplanyan & Dachsbacher, "Cascaded Light Propagation
// Volumes for Real-Time Indirect Illumination", I3D 2010 [KD10]), one cascade and one indirect
// bounce (the paper's primary target), in GL passes:
//
//   1. Reflective shadow maps (Dachsbacher & Stamminger 2005): each light's cube (or, directional,
//      orthographic) view of the scene storing per texel the surface point, its normal and the flux
//      it reflects, Phi = rho I(w) dOmega_texel (point, spot, cosine lights; dOmega of a cube texel =
//      (2/R)^2 (d_axis / d)^3) or rho E A_texel (directional).
//   2. Injection: every texel is a virtual point light whose radiant intensity is the clamped cosine
//      lobe I(w) = Phi / pi max(0, n . w), projected on 2-band real spherical harmonics, added to the
//      cell containing the point moved half a cell along n [KD10 sec. 3.2] (points drawn into a
//      flattened 2D atlas with additive blending, then copied into 3D textures).
//   3. Geometry volume: blocking potential B(w) = (A / s^2) max(0, -n . w) of surface samples
//      (area A, normal n; s the cell size), in SH, at the cells' corners [KD10 sec. 3.3]. The scene is
//      static, so it is injected once, on the CPU, from stratified samples of every triangle.
//   4. Propagation [KD10 sec. 3.4], per step and destination cell, gathering from the 6 neighbours:
//      for each face f of the destination except the one it shares with the source, the flux through
//      it is Phi_f = dOmega_f I_s(w_f) (1 - B(w_f)), with w_f from the source's centre to the face's
//      centre and dOmega_f the face's solid angle (0.4006696846 sr for the far face, 0.4234413544 sr
//      for each side face: together the 2 pi / 3 sr of the shared face), and is re-emitted as the
//      clamped cosine lobe Phi_f / pi max(0, n_f . w) around the face normal. [KD10] write dOmega_f /
//      (4 pi); we keep the intensity in W / sr so that, without occlusion, a step conserves flux
//      exactly (sum dOmega_f = 4 pi over the 6 neighbours). Like [KD10], no clamping of negative SH
//      lobes during propagation (the operator stays linear), and no occlusion on the first step (a
//      light's own surface would block it). Every step's result is added to the accumulated grid,
//      which starts as the injected one.
//   5. Lookup in the final image: radiance L(w) ~ I(w) / s^2 [KD10 sec. 3.5], so the irradiance at
//      p with normal n is E = max(0, sum_i c_i z_i(-n)) / s^2 (SH product integral with the clamped
//      cosine lobe around -n, z = (sqrt(pi) / 2, sqrt(pi / 3) (-n))), the grid sampled trilinearly
//      half a cell along n, as is usual against self-lighting.
//
// SH basis (x, y, z order): Y00 = 1 / (2 sqrt(pi)) = 0.282094792, Y1 = sqrt(3 / (4 pi)) (x, y, z) =
// 0.488602512 (x, y, z); clamped cosine lobe around n: (0.886226925, 1.023326708 n).
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/type_ptr.hpp>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "gl/passes.hpp"
#include "gl/runtime_state.hpp"
#include "stages/sampling.hpp"

namespace radiosity::gl {

const char* kLpvGlsl = R"(
layout(binding = 4) uniform sampler3D lpv_r;
layout(binding = 5) uniform sampler3D lpv_g;
layout(binding = 6) uniform sampler3D lpv_b;
uniform int use_lpv;
uniform vec3 lpv_origin;
uniform float lpv_cell;
uniform ivec3 lpv_dims;
vec3 lpv_irradiance(vec3 p, vec3 n) {
  vec3 uvw = (p + 0.5 * lpv_cell * n - lpv_origin) / (lpv_cell * vec3(lpv_dims));
  vec4 z = vec4(0.886226925, -1.023326708 * n);  // clamped cosine around -n: light arriving at the surface
  vec3 e = vec3(dot(texture(lpv_r, uvw), z), dot(texture(lpv_g, uvw), z), dot(texture(lpv_b, uvw), z));
  return max(e, vec3(0)) / (lpv_cell * lpv_cell);
}
)";

namespace {

// The RSM pass draws the mesh with the final image's vertex shader (kSceneVs).
const char* kRsmFs = R"(
in vec3 world;
in vec2 uv;
flat in vec3 face_normal;
flat in vec3 face_albedo;
flat in vec4 face_emission;  // w = 1: double-sided, its twin covers the back
// The material's albedo texture, as the final pass samples it (draw_mesh binds it per material).
layout(binding = 11) uniform sampler2D albedo_texture;
uniform int has_texture;
uniform vec3 albedo_factor;
uniform int light_index;
uniform vec3 forward;      // the cube face's axis
uniform float texel_term;  // cube: (2 / R)^2, a texel's solid angle at the face centre; directional: a texel's area
layout(location = 0) out vec4 out_position;
layout(location = 1) out vec4 out_normal;
layout(location = 2) out vec4 out_flux;
void main() {
  if (masked_out(uv)) discard;  // the holes of an alpha mask reflect nothing
  if (!gl_FrontFacing && face_emission.w > 0.5) discard;  // the twin triangle is this side's front
  vec3 n = normalize(face_normal);
  out_position = vec4(world, 1);
  out_normal = vec4(n, 0);
  out_flux = vec4(0);
  if (!gl_FrontFacing) return;  // one-sided surfaces: a back face absorbs
  LightData l = lights[light_index];
  float d;
  vec3 e = unshadowed(l, world, n, d);
  bool directional = int(l.pos_type.w) == 2;
  vec3 w = directional ? -normalize(l.dir_range.xyz) : normalize(l.pos_type.xyz - world);
  float c = max(dot(n, w), 1e-4);
  // The texel's footprint perpendicular to the light: E / cos x that area is the flux it receives.
  float along = directional ? 1.0 : dot(world - l.pos_type.xyz, forward) / max(d, 1e-20);
  float area = directional ? texel_term : texel_term * along * along * along * d * d;
  vec3 albedo = has_texture == 1 ? min(albedo_factor * texture(albedo_texture, uv).rgb, vec3(1)) : face_albedo;
  out_flux = vec4(albedo * (e / c) * area, 1);
}
)";

const char* kInjectVs = R"(#version 450 core
uniform int from_rsm;
uniform int rsm_size;
layout(binding = 8) uniform sampler2DArray rsm_position;
layout(binding = 9) uniform sampler2DArray rsm_normal;
layout(binding = 10) uniform sampler2DArray rsm_flux;
layout(std430, binding = 0) readonly buffer Injected { vec4 injected[]; };  // position, normal, flux
uniform vec3 origin;
uniform float cell;
uniform ivec3 dims;
flat out vec3 flux;
flat out vec3 nrm;
void main() {
  int k = gl_VertexID;
  vec3 p, n, f;
  if (from_rsm == 1) {
    ivec3 t = ivec3(k % rsm_size, (k / rsm_size) % rsm_size, k / (rsm_size * rsm_size));
    vec4 pw = texelFetch(rsm_position, t, 0);
    p = pw.xyz;
    n = texelFetch(rsm_normal, t, 0).xyz;
    f = pw.w > 0.0 ? texelFetch(rsm_flux, t, 0).rgb : vec3(0);
  } else {
    p = injected[3 * k].xyz;
    n = injected[3 * k + 1].xyz;
    f = injected[3 * k + 2].rgb;
  }
  flux = f;
  nrm = n;
  ivec3 c = ivec3(floor((p + 0.5 * cell * n - origin) / cell));
  if (f == vec3(0) || any(lessThan(c, ivec3(0))) || any(greaterThanEqual(c, dims))) {
    gl_Position = vec4(2, 2, 2, 1);  // outside the view: dropped
    return;
  }
  vec2 texel = vec2(c.x + c.z * dims.x, c.y) + 0.5;
  gl_Position = vec4(texel / vec2(dims.x * dims.z, dims.y) * 2.0 - 1.0, 0, 1);
}
)";

const char* kInjectFs = R"(#version 450 core
flat in vec3 flux;
flat in vec3 nrm;
layout(location = 0) out vec4 r;
layout(location = 1) out vec4 g;
layout(location = 2) out vec4 b;
void main() {
  vec4 lobe = vec4(0.886226925, 1.023326708 * nrm) / 3.14159265358979;  // Phi / pi max(0, n . w)
  r = flux.r * lobe;
  g = flux.g * lobe;
  b = flux.b * lobe;
}
)";

const char* kCopyCs = R"(#version 450 core
layout(local_size_x = 4, local_size_y = 4, local_size_z = 4) in;
layout(binding = 8) uniform sampler2D atlas_r;
layout(binding = 9) uniform sampler2D atlas_g;
layout(binding = 10) uniform sampler2D atlas_b;
layout(rgba32f, binding = 0) writeonly uniform image3D a_r;
layout(rgba32f, binding = 1) writeonly uniform image3D a_g;
layout(rgba32f, binding = 2) writeonly uniform image3D a_b;
layout(rgba32f, binding = 3) writeonly uniform image3D acc_r;
layout(rgba32f, binding = 4) writeonly uniform image3D acc_g;
layout(rgba32f, binding = 5) writeonly uniform image3D acc_b;
uniform ivec3 dims;
void main() {
  ivec3 c = ivec3(gl_GlobalInvocationID);
  if (any(greaterThanEqual(c, dims))) return;
  ivec2 t = ivec2(c.x + c.z * dims.x, c.y);
  vec4 r = texelFetch(atlas_r, t, 0), g = texelFetch(atlas_g, t, 0), b = texelFetch(atlas_b, t, 0);
  imageStore(a_r, c, r);
  imageStore(a_g, c, g);
  imageStore(a_b, c, b);
  imageStore(acc_r, c, r);
  imageStore(acc_g, c, g);
  imageStore(acc_b, c, b);
}
)";

const char* kPropagateCs = R"(#version 450 core
layout(local_size_x = 4, local_size_y = 4, local_size_z = 4) in;
layout(rgba32f, binding = 0) readonly uniform image3D src_r;
layout(rgba32f, binding = 1) readonly uniform image3D src_g;
layout(rgba32f, binding = 2) readonly uniform image3D src_b;
layout(rgba32f, binding = 3) writeonly uniform image3D dst_r;
layout(rgba32f, binding = 4) writeonly uniform image3D dst_g;
layout(rgba32f, binding = 5) writeonly uniform image3D dst_b;
layout(rgba32f, binding = 6) uniform image3D acc_r;
layout(rgba32f, binding = 7) uniform image3D acc_g;
layout(rgba32f, binding = 8) uniform image3D acc_b;
layout(binding = 7) uniform sampler3D gv;  // blocking potential at the cells' corners, (dims + 1)^3
uniform ivec3 dims;
uniform int occlusion;
const ivec3 axes[6] = ivec3[6](ivec3(1, 0, 0), ivec3(-1, 0, 0), ivec3(0, 1, 0), ivec3(0, -1, 0), ivec3(0, 0, 1), ivec3(0, 0, -1));
void main() {
  ivec3 c = ivec3(gl_GlobalInvocationID);
  if (any(greaterThanEqual(c, dims))) return;
  vec4 r = vec4(0), g = vec4(0), b = vec4(0);
  for (int k = 0; k < 6; ++k) {
    ivec3 d = axes[k];  // the direction of travel: from the source c - d into c
    ivec3 src = c - d;
    if (any(lessThan(src, ivec3(0))) || any(greaterThanEqual(src, dims))) continue;
    vec4 sr = imageLoad(src_r, src), sg = imageLoad(src_g, src), sb = imageLoad(src_b, src);
    if (sr == vec4(0) && sg == vec4(0) && sb == vec4(0)) continue;
    // Blocking potential on the shared face (in cell units its centre is src + 0.5 + d / 2; corner i
    // of the geometry volume is texel i).
    vec4 block = occlusion == 1 ? texture(gv, (vec3(src) + 1.0 + 0.5 * vec3(d)) / vec3(dims + 1)) : vec4(0);
    for (int f = 0; f < 6; ++f) {
      ivec3 nf = axes[f];
      if (nf == -d) continue;  // the face shared with the source
      vec3 w = normalize(vec3(d) + 0.5 * vec3(nf));  // source centre -> face centre
      float omega = nf == d ? 0.4006696846 : 0.4234413544;
      vec4 y = vec4(0.282094792, 0.488602512 * w);
      float vis = 1.0 - clamp(dot(block, y), 0.0, 1.0);
      vec4 lobe = vec4(0.886226925, 1.023326708 * vec3(nf)) * (omega * vis / 3.14159265358979);
      r += dot(sr, y) * lobe;
      g += dot(sg, y) * lobe;
      b += dot(sb, y) * lobe;
    }
  }
  imageStore(dst_r, c, r);
  imageStore(dst_g, c, g);
  imageStore(dst_b, c, b);
  imageStore(acc_r, c, imageLoad(acc_r, c) + r);
  imageStore(acc_g, c, imageLoad(acc_g, c) + g);
  imageStore(acc_b, c, imageLoad(acc_b, c) + b);
}
)";

const char* kLookupCs = R"(
layout(local_size_x = 64) in;
layout(std430, binding = 1) readonly buffer Points { vec4 points[]; };  // point, normal pairs
layout(std430, binding = 2) writeonly buffer Out { vec4 irradiance[]; };
uniform uint n;
void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= n) return;
  irradiance[i] = vec4(lpv_irradiance(points[2 * i].xyz, normalize(points[2 * i + 1].xyz)), 0);
}
)";

GLuint make_texture(const Api& gl, GLenum target, GLsizei w, GLsizei h, GLsizei d, bool linear) {
  GLuint t = 0;
  gl.GenTextures(1, &t);
  gl.BindTexture(target, t);
  if (target == GL_TEXTURE_2D) gl.TexImage2D(target, 0, GL_RGBA32F, w, h, 0, GL_RGBA, GL_FLOAT, nullptr);
  else gl.TexImage3D(target, 0, GL_RGBA32F, w, h, d, 0, GL_RGBA, GL_FLOAT, nullptr);
  gl.TexParameteri(target, GL_TEXTURE_MIN_FILTER, linear ? GL_LINEAR : GL_NEAREST);
  gl.TexParameteri(target, GL_TEXTURE_MAG_FILTER, linear ? GL_LINEAR : GL_NEAREST);
  gl.TexParameteri(target, GL_TEXTURE_MAX_LEVEL, 0);
  for (GLenum wrap : {GLenum(GL_TEXTURE_WRAP_S), GLenum(GL_TEXTURE_WRAP_T), GLenum(GL_TEXTURE_WRAP_R)})
    gl.TexParameteri(target, wrap, GL_CLAMP_TO_EDGE);
  return t;
}

void clear_texture(const Api& gl, GLuint t) {
  const float zero[4] = {0, 0, 0, 0};
  gl.ClearTexImage(t, 0, GL_RGBA, GL_FLOAT, zero);
}

void bind_images(const Api& gl, GLuint first_unit, const GLuint (&tex)[3], GLenum access) {
  for (GLuint c = 0; c < 3; ++c) gl.BindImageTexture(first_unit + c, tex[c], 0, GL_TRUE, 0, access, GL_RGBA32F);
}

void require_lpv(const Runtime::State& s) {
  if (s.lpv_dims.x == 0) throw Error("LPV: lpv_configure was not called");
}

// Copies the injection atlas into the current grid and the accumulated grid.
void copy_atlas(const Api& gl, Runtime::State& s) {
  gl.UseProgram(s.lpv_copy_program);
  for (GLuint c = 0; c < 3; ++c) {
    gl.ActiveTexture(GL_TEXTURE8 + c);
    gl.BindTexture(GL_TEXTURE_2D, s.lpv_atlas[c]);
  }
  s.lpv_current = 0;
  bind_images(gl, 0, s.lpv_grid[0], GL_WRITE_ONLY);
  bind_images(gl, 3, s.lpv_grid[2], GL_WRITE_ONLY);
  gl.Uniform3i(gl.GetUniformLocation(s.lpv_copy_program, "dims"), s.lpv_dims.x, s.lpv_dims.y, s.lpv_dims.z);
  gl.DispatchCompute(GLuint(s.lpv_dims.x + 3) / 4, GLuint(s.lpv_dims.y + 3) / 4, GLuint(s.lpv_dims.z + 3) / 4);
  gl.MemoryBarrier(GL_SHADER_IMAGE_ACCESS_BARRIER_BIT | GL_TEXTURE_FETCH_BARRIER_BIT | GL_TEXTURE_UPDATE_BARRIER_BIT);
}

// Draws `count` injection points (from the RSM arrays or the buffer of injected points) into the atlas.
void inject_points(const Api& gl, Runtime::State& s, bool from_rsm, GLsizei count) {
  const GLuint program = s.lpv_inject_program;
  gl.UseProgram(program);
  gl.Uniform1i(gl.GetUniformLocation(program, "from_rsm"), from_rsm ? 1 : 0);
  gl.Uniform1i(gl.GetUniformLocation(program, "rsm_size"), s.lpv.rsm_size);
  gl.Uniform3f(gl.GetUniformLocation(program, "origin"), s.lpv_origin.x, s.lpv_origin.y, s.lpv_origin.z);
  gl.Uniform1f(gl.GetUniformLocation(program, "cell"), s.lpv_cell);
  gl.Uniform3i(gl.GetUniformLocation(program, "dims"), s.lpv_dims.x, s.lpv_dims.y, s.lpv_dims.z);
  for (GLuint c = 0; c < 3; ++c) {
    gl.ActiveTexture(GL_TEXTURE8 + c);
    gl.BindTexture(GL_TEXTURE_2D_ARRAY, s.lpv_rsm[c]);
  }
  gl.BindFramebuffer(GL_FRAMEBUFFER, s.lpv_atlas_fbo);
  const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2};
  gl.DrawBuffers(3, bufs);
  gl.Viewport(0, 0, s.lpv_dims.x * s.lpv_dims.z, s.lpv_dims.y);
  gl.Disable(GL_DEPTH_TEST);
  gl.Enable(GL_BLEND);
  gl.BlendFunc(GL_ONE, GL_ONE);
  gl.BindVertexArray(s.lpv_points_vao);  // no attributes; the core profile needs a vertex array bound
  gl.DrawArrays(GL_POINTS, 0, count);
  gl.Disable(GL_BLEND);
  gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
  gl.MemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT | GL_FRAMEBUFFER_BARRIER_BIT);
}

}  // namespace

void bind_lpv(const Api& gl, GLuint program, const Runtime::State& s) {
  const bool on = s.lpv_dims.x > 0;
  gl.Uniform1i(gl.GetUniformLocation(program, "use_lpv"), on ? 1 : 0);
  if (!on) return;
  for (GLuint c = 0; c < 3; ++c) {
    gl.ActiveTexture(GL_TEXTURE4 + c);
    gl.BindTexture(GL_TEXTURE_3D, s.lpv_grid[2][c]);
  }
  gl.Uniform3f(gl.GetUniformLocation(program, "lpv_origin"), s.lpv_origin.x, s.lpv_origin.y, s.lpv_origin.z);
  gl.Uniform1f(gl.GetUniformLocation(program, "lpv_cell"), s.lpv_cell);
  gl.Uniform3i(gl.GetUniformLocation(program, "lpv_dims"), s.lpv_dims.x, s.lpv_dims.y, s.lpv_dims.z);
}

void delete_lpv(const Api& gl, Runtime::State& s) {
  for (GLuint p : {s.lpv_rsm_program, s.lpv_inject_program, s.lpv_copy_program, s.lpv_propagate_program, s.lpv_lookup_program})
    if (p) gl.DeleteProgram(p);
  std::vector<GLuint> textures(std::begin(s.lpv_atlas), std::end(s.lpv_atlas));
  for (auto& g : s.lpv_grid) textures.insert(textures.end(), std::begin(g), std::end(g));
  textures.insert(textures.end(), std::begin(s.lpv_rsm), std::end(s.lpv_rsm));
  textures.push_back(s.lpv_gv);
  for (GLuint t : textures)
    if (t) gl.DeleteTextures(1, &t);
  if (s.lpv_rsm_depth) gl.DeleteRenderbuffers(1, &s.lpv_rsm_depth);
  if (s.lpv_points_vao) gl.DeleteVertexArrays(1, &s.lpv_points_vao);
  s.lpv_points_vao = 0;
  for (GLuint f : {s.lpv_atlas_fbo, s.lpv_rsm_fbo})
    if (f) gl.DeleteFramebuffers(1, &f);
  s.lpv_dims = glm::ivec3(0);
  s.lpv_rsm_layers = 0;
  std::memset(s.lpv_atlas, 0, sizeof s.lpv_atlas);
  std::memset(s.lpv_grid, 0, sizeof s.lpv_grid);
  std::memset(s.lpv_rsm, 0, sizeof s.lpv_rsm);
  s.lpv_gv = s.lpv_rsm_depth = s.lpv_atlas_fbo = s.lpv_rsm_fbo = 0;
  s.lpv_rsm_program = s.lpv_inject_program = s.lpv_copy_program = s.lpv_propagate_program = s.lpv_lookup_program = 0;
}

void Runtime::lpv_configure(const LpvOptions& o) {
  if (o.grid < 2 || o.grid > 128) throw Error("--lpv-grid must be in 2..128, got " + std::to_string(o.grid));
  if (o.iterations < 0 || o.iterations > 1024) throw Error("--lpv-iterations must be in 0..1024, got " + std::to_string(o.iterations));
  if (o.rsm_size < 4 || o.rsm_size > 512) throw Error("--lpv-rsm must be in 4..512, got " + std::to_string(o.rsm_size));
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  delete_lpv(gl, s);
  s.lpv = o;
  // Cubic cells, G along the longest side; the grid centred on the bounds.
  const glm::vec3 extent = glm::max(s.bounds.extent(), glm::vec3(1e-6f * std::max(s.bounds.diagonal(), 1e-6f)));
  s.lpv_cell = std::max({extent.x, extent.y, extent.z}) / float(o.grid);
  s.lpv_dims = glm::clamp(glm::ivec3(glm::ceil(extent / s.lpv_cell - 1e-4f)), glm::ivec3(1), glm::ivec3(o.grid));
  s.lpv_origin = 0.5f * (s.bounds.lo + s.bounds.hi) - 0.5f * s.lpv_cell * glm::vec3(s.lpv_dims);
  const glm::ivec3 d = s.lpv_dims;
  GLint max_size = 0;
  gl.GetIntegerv(GL_MAX_TEXTURE_SIZE, &max_size);
  if (d.x * d.z > max_size) throw Error("LPV: a " + std::to_string(o.grid) + "-cell grid needs a " + std::to_string(d.x * d.z) +
                                        "-texel atlas, more than this GL's " + std::to_string(max_size));

  s.lpv_rsm_program = build_program(gl, kSceneVs, with_header(kRsmFs).c_str());
  s.lpv_inject_program = build_program(gl, kInjectVs, kInjectFs);
  s.lpv_copy_program = build_compute(gl, kCopyCs);
  s.lpv_propagate_program = build_compute(gl, kPropagateCs);
  s.lpv_lookup_program = build_compute(gl, with_header(kLookupCs).c_str());

  gl.GenVertexArrays(1, &s.lpv_points_vao);
  gl.GenFramebuffers(1, &s.lpv_atlas_fbo);
  gl.BindFramebuffer(GL_FRAMEBUFFER, s.lpv_atlas_fbo);
  for (int c = 0; c < 3; ++c) {
    s.lpv_atlas[c] = make_texture(gl, GL_TEXTURE_2D, d.x * d.z, d.y, 1, false);
    gl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + c, GL_TEXTURE_2D, s.lpv_atlas[c], 0);
    for (int k = 0; k < 3; ++k) s.lpv_grid[k][c] = make_texture(gl, GL_TEXTURE_3D, d.x, d.y, d.z, k == 2);
  }
  if (gl.CheckFramebufferStatus(GL_FRAMEBUFFER) != GL_FRAMEBUFFER_COMPLETE) throw Error("GL: the LPV injection framebuffer is incomplete");
  gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
  gl.GenFramebuffers(1, &s.lpv_rsm_fbo);
  gl.GenRenderbuffers(1, &s.lpv_rsm_depth);
  gl.BindRenderbuffer(GL_RENDERBUFFER, s.lpv_rsm_depth);
  gl.RenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, o.rsm_size, o.rsm_size);

  // Geometry volume: stratified samples over every triangle, about 4 per cell face's area, each
  // adding (A / s^2) x the clamped cosine lobe around -n to its nearest corner.
  const glm::ivec3 gd = d + 1;
  std::vector<glm::vec4> gv(size_t(gd.x) * gd.y * gd.z, glm::vec4(0.0f));
  const float s2 = s.lpv_cell * s.lpv_cell;
  for (uint32_t t = 0; t < uint32_t(s.corners.size() / 3); ++t) {
    const glm::vec3 a = s.corners[3 * t], b = s.corners[3 * t + 1], cc = s.corners[3 * t + 2];
    const glm::vec3 cr = glm::cross(b - a, cc - a);
    const float area = 0.5f * glm::length(cr);
    if (!(area > 0.0f)) continue;
    const glm::vec3 n = cr / (2.0f * area);
    const uint32_t k = std::clamp(uint32_t(std::ceil(4.0f * area / s2)), 1u, 1u << 20);
    const glm::vec4 lobe = glm::vec4(0.886226925f, -1.023326708f * n) * (area / float(k) / s2);
    Rng rng(1, t);
    for (uint32_t q = 0; q < k; ++q) {
      const float u = (float(q) + rng.uniform()) / float(k), v = rng.uniform();
      const glm::vec3 p = sample_triangle(a, b, cc, u, v);
      const glm::ivec3 c = glm::clamp(glm::ivec3(glm::floor((p - s.lpv_origin) / s.lpv_cell + 0.5f)), glm::ivec3(0), gd - 1);
      gv[(size_t(c.z) * gd.y + c.y) * gd.x + c.x] += lobe;
    }
  }
  s.lpv_gv = make_texture(gl, GL_TEXTURE_3D, gd.x, gd.y, gd.z, true);
  gl.TexImage3D(GL_TEXTURE_3D, 0, GL_RGBA32F, gd.x, gd.y, gd.z, 0, GL_RGBA, GL_FLOAT, gv.data());
  check(gl, "configuring the LPV");
  lpv_clear();
}

void Runtime::lpv_clear() {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  for (int c = 0; c < 3; ++c) {
    clear_texture(gl, s.lpv_atlas[c]);
    for (int k = 0; k < 3; ++k) clear_texture(gl, s.lpv_grid[k][c]);
  }
  s.lpv_current = 0;
  s.lpv_steps = 0;
  check(gl, "clearing the LPV");
}

void Runtime::lpv_inject(std::span<const glm::vec3> position, std::span<const glm::vec3> normal, std::span<const glm::vec3> flux) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  if (position.size() != normal.size() || position.size() != flux.size()) throw Error("lpv_inject: sizes differ");
  if (position.empty()) return;
  std::vector<glm::vec4> v(position.size() * 3);
  for (size_t k = 0; k < position.size(); ++k) {
    v[3 * k] = glm::vec4(position[k], 1.0f);
    v[3 * k + 1] = glm::vec4(glm::normalize(normal[k]), 0.0f);
    v[3 * k + 2] = glm::vec4(flux[k], 0.0f);
  }
  const GLuint buffer = make_buffer(gl, v.data(), v.size() * sizeof(glm::vec4));
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 0, buffer);
  inject_points(gl, s, false, GLsizei(position.size()));
  gl.DeleteBuffers(1, &buffer);
  copy_atlas(gl, s);
  s.lpv_steps = 0;
  check(gl, "injecting the RSM texels into the LPV");
}

void Runtime::lpv_propagate(int steps) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  const GLuint program = s.lpv_propagate_program;
  gl.UseProgram(program);
  gl.Uniform3i(gl.GetUniformLocation(program, "dims"), s.lpv_dims.x, s.lpv_dims.y, s.lpv_dims.z);
  gl.ActiveTexture(GL_TEXTURE7);
  gl.BindTexture(GL_TEXTURE_3D, s.lpv_gv);
  const GLint u_occlusion = gl.GetUniformLocation(program, "occlusion");
  for (int k = 0; k < steps; ++k) {
    const int src = s.lpv_current, dst = 1 - s.lpv_current;
    bind_images(gl, 0, s.lpv_grid[src], GL_READ_ONLY);
    bind_images(gl, 3, s.lpv_grid[dst], GL_WRITE_ONLY);
    bind_images(gl, 6, s.lpv_grid[2], GL_READ_WRITE);
    gl.Uniform1i(u_occlusion, s.lpv.occlusion && s.lpv_steps > 0 ? 1 : 0);
    gl.DispatchCompute(GLuint(s.lpv_dims.x + 3) / 4, GLuint(s.lpv_dims.y + 3) / 4, GLuint(s.lpv_dims.z + 3) / 4);
    gl.MemoryBarrier(GL_SHADER_IMAGE_ACCESS_BARRIER_BIT | GL_TEXTURE_FETCH_BARRIER_BIT);
    s.lpv_current = dst;
    s.lpv_steps++;
  }
  check(gl, "LPV propagation");
}

void Runtime::lpv_update() {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  lpv_clear();
  const int size = s.lpv.rsm_size;
  int layers = 0;
  for (const Light& l : s.lights) layers += l.type == Light::Type::kDirectional ? 1 : 6;
  if (layers > 0) {
    if (layers != s.lpv_rsm_layers) {
      for (GLuint& t : s.lpv_rsm) {
        if (t) gl.DeleteTextures(1, &t);
        t = make_texture(gl, GL_TEXTURE_2D_ARRAY, size, size, layers, false);
      }
      s.lpv_rsm_layers = layers;
    }
    // Reflective shadow maps: one layer per cube face (or directional view), nearest surfaces only.
    const GLuint program = s.lpv_rsm_program;
    gl.UseProgram(program);
    bind_lights(gl, program, s);
    const GLint u_vp = gl.GetUniformLocation(program, "view_proj"), u_index = gl.GetUniformLocation(program, "light_index"),
                u_forward = gl.GetUniformLocation(program, "forward"), u_texel = gl.GetUniformLocation(program, "texel_term");
    gl.BindFramebuffer(GL_FRAMEBUFFER, s.lpv_rsm_fbo);
    gl.FramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, s.lpv_rsm_depth);
    const GLenum bufs[3] = {GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2};
    gl.DrawBuffers(3, bufs);
    gl.Viewport(0, 0, size, size);
    gl.Enable(GL_DEPTH_TEST);
    gl.DepthFunc(GL_LESS);
    gl.Disable(GL_CULL_FACE);
    gl.ClearColor(0, 0, 0, 0);
    gl.BindVertexArray(s.vao);
    const float diag = std::max(s.bounds.diagonal(), 1e-6f);
    int layer = 0;
    for (size_t i = 0; i < s.lights.size(); ++i) {
      const Light& l = s.lights[i];
      gl.Uniform1i(u_index, GLint(i));
      auto draw = [&](const glm::mat4& vp) {
        for (int c = 0; c < 3; ++c) gl.FramebufferTextureLayer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + c, s.lpv_rsm[c], 0, layer);
        gl.UniformMatrix4fv(u_vp, 1, GL_FALSE, glm::value_ptr(vp));
        gl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
        draw_mesh(gl, s.lpv_rsm_program, s);
        ++layer;
      };
      if (l.type == Light::Type::kDirectional) {
        // The shadow pass's orthographic view over the bounds.
        const glm::vec3 dir = glm::length(l.direction) > 0.0f ? glm::normalize(l.direction) : glm::vec3(0, 0, -1);
        gl.Uniform3f(u_forward, dir.x, dir.y, dir.z);
        gl.Uniform1f(u_texel, (diag / float(size)) * (diag / float(size)));
        draw(directional_view_proj(dir, s.bounds));
      } else {
        const glm::mat4 proj = glm::perspective(glm::radians(90.0f), 1.0f, 1e-4f * diag, 4.0f * diag);
        gl.Uniform1f(u_texel, (2.0f / float(size)) * (2.0f / float(size)));
        for (int f = 0; f < 6; ++f) {
          const glm::vec3 fwd = cube_face_forward(f);
          gl.Uniform3f(u_forward, fwd.x, fwd.y, fwd.z);
          draw(proj * cube_face_view(f, l.position));
        }
      }
    }
    gl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    gl.MemoryBarrier(GL_TEXTURE_FETCH_BARRIER_BIT | GL_FRAMEBUFFER_BARRIER_BIT);
    inject_points(gl, s, true, GLsizei(layers) * size * size);
  }
  copy_atlas(gl, s);
  s.lpv_steps = 0;
  check(gl, "LPV injection");
  lpv_propagate(s.lpv.iterations);
}

std::vector<glm::vec3> Runtime::lpv_irradiance(std::span<const glm::vec3> points, std::span<const glm::vec3> normals) {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  if (points.size() != normals.size()) throw Error("lpv_irradiance: sizes differ");
  const uint32_t n = uint32_t(points.size());
  std::vector<glm::vec4> v(size_t(n) * 2);
  for (uint32_t i = 0; i < n; ++i) v[2 * i] = glm::vec4(points[i], 1.0f), v[2 * i + 1] = glm::vec4(normals[i], 0.0f);
  const GLuint in = make_buffer(gl, v.data(), v.size() * sizeof(glm::vec4)), out = make_buffer(gl, nullptr, size_t(n) * sizeof(glm::vec4));
  const GLuint program = s.lpv_lookup_program;
  gl.UseProgram(program);
  bind_lpv(gl, program, s);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 1, in);
  gl.BindBufferBase(GL_SHADER_STORAGE_BUFFER, 2, out);
  gl.Uniform1ui(gl.GetUniformLocation(program, "n"), n);
  gl.DispatchCompute((n + 63) / 64, 1, 1);
  gl.MemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT | GL_SHADER_STORAGE_BARRIER_BIT);
  std::vector<glm::vec3> e = read_vec4s(gl, out, n);
  gl.DeleteBuffers(1, &in);
  gl.DeleteBuffers(1, &out);
  check(gl, "LPV lookup");
  return e;
}

std::vector<float> Runtime::lpv_coefficients() {
  context_.make_current();
  const Api& gl = context_.api();
  State& s = *s_;
  require_lpv(s);
  const size_t cells = size_t(s.lpv_dims.x) * s.lpv_dims.y * s.lpv_dims.z;
  std::vector<float> out(cells * 12), channel(cells * 4);
  gl.PixelStorei(GL_PACK_ALIGNMENT, 4);
  for (int c = 0; c < 3; ++c) {
    gl.BindTexture(GL_TEXTURE_3D, s.lpv_grid[2][c]);
    gl.GetTexImage(GL_TEXTURE_3D, 0, GL_RGBA, GL_FLOAT, channel.data());
    for (size_t k = 0; k < cells; ++k) std::memcpy(&out[k * 12 + 4 * size_t(c)], &channel[k * 4], 16);
  }
  check(gl, "reading the LPV");
  return out;
}

glm::ivec3 Runtime::lpv_dims() const { return s_->lpv_dims; }
glm::vec3 Runtime::lpv_origin() const { return s_->lpv_origin; }
float Runtime::lpv_cell() const { return s_->lpv_cell; }

}  // namespace radiosity::gl
