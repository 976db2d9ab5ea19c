// gl/runtime_state.hpp - what the runtime's GL passes share (gl/passes.cpp, gl/lpv.cpp): the
// Runtime's objects and a few helpers. Internal to gl/.
#pragma once

#include <glm/glm.hpp>

#include <span>
#include <string>
#include <vector>

#include "gl/passes.hpp"
#include "stages/receivers.hpp"

namespace radiosity::gl {

struct Runtime::State {
  GLuint vao = 0, vbo = 0;
  GLsizei vertex_count = 0;
  // The mesh's triangles grouped by material: one draw per material, its albedo texture bound.
  struct Draw {
    uint32_t material;
    GLint first;
    GLsizei count;
    int texture;  // index into material_textures (Scene::textures), -1: none
    glm::vec3 factor;  // Material::albedo_factor
    int mask_mode;     // 0 none, 1 alpha_factor alone, 2 times mask_texture (kMaskGlsl)
    GLuint mask_texture;
    float alpha_cutoff, alpha_factor;
    int alpha_channel;
  };
  std::vector<Draw> draws;
  std::vector<GLuint> material_textures;  // by Scene::textures index (sRGB, for albedo)
  std::vector<GLuint> mask_textures;      // linear copies of the textures that masks sample (Draw::mask_texture)
  GLuint shadow_program = 0, direct_program = 0, matvec_program = 0, decode_program = 0, scene_program = 0, depth_program = 0, classic_program = 0;
  GLuint f_buffer = 0, albedo_buffer = 0, h1_buffer = 0, ha_buffer = 0, hb_buffer = 0;
  uint64_t uploaded_f = 0;  // FormFactors::key of the F in f_buffer (0: none)
  GLuint cube_shadows = 0, flat_shadows = 0, shadow_depth = 0, fbo = 0;
  GLuint lights_buffer = 0, samples_buffer = 0, out_buffer = 0, x_buffer = 0, perm_buffer = 0, row_buffer = 0,
         col_buffer = 0, obegin_buffer = 0, ocol_buffer = 0, oval_buffer = 0, y_buffer = 0;
  // The transfer lookup (LookupTable: its arrays are uploaded and then dropped) and the
  // receivers' light of the frame.
  LookupTable table;
  GLuint table_u_buffer = 0, table_f_buffer = 0, rlight_buffer = 0;
  uint32_t receivers = 0;
  GLuint receiver_samples_buffer = 0;  // a final gather's receivers' sample points (point, normal pairs)
  uint32_t receiver_m = 0;
  GLuint blocks_texture = 0;
  int shadow_size = 512;
  int cube_layers = 0, flat_layers = 0;  // cube maps and flat maps allocated
  uint32_t n = 0, m = 0, padded = 0;  // padded: the BC1 texture's side, 0 when none was uploaded
  uint32_t texture_limit = 0;         // GL_MAX_TEXTURE_SIZE, or the constructor's smaller max_texture
  bool too_large = false;             // the matrix was wider than texture_limit
  float max[3] = {}, shift[3] = {};
  Bounds bounds;
  float offset = 0.0f;  // normal offset of shading points against shadow acne
  std::vector<Light> lights;  // as set_lights last saw them (the RSM pass renders from them)

  // Light propagation volume (gl/lpv.cpp); lpv_dims == 0 until lpv_configure.
  LpvOptions lpv;
  glm::ivec3 lpv_dims{0};
  glm::vec3 lpv_origin{0.0f};
  float lpv_cell = 0.0f;
  GLuint lpv_rsm_program = 0, lpv_inject_program = 0, lpv_copy_program = 0, lpv_propagate_program = 0, lpv_lookup_program = 0;
  GLuint lpv_atlas[3] = {}, lpv_atlas_fbo = 0;
  GLuint lpv_grid[3][3] = {};  // [a, b, accumulated][r, g, b]: SH coefficients per cell, RGBA32F
  GLuint lpv_gv = 0;           // geometry volume at the cells' corners
  GLuint lpv_rsm[3] = {}, lpv_rsm_depth = 0, lpv_rsm_fbo = 0;  // position, normal, flux per texel
  int lpv_rsm_layers = 0;
  int lpv_current = 0;  // which of a, b holds the latest step
  int lpv_steps = 0;    // steps since the injection (the first one runs without occlusion)
  GLuint lpv_points_vao = 0;  // attribute-less, for drawing injection points
  std::vector<glm::vec3> corners;  // the scene's triangles, 3 corners each (the geometry volume)
};

// The light loop's GLSL (LightData, the lights buffer at binding 10, shadow samplers at units 0 and 1,
// unshadowed() and light_irradiance()), and a compute or fragment body prefixed with it.
extern const char* kLightGlsl;
// The final image's vertex shader (gl/passes.cpp): world position, face normal, albedo, emission.
extern const char* kSceneVs;
// The LPV lookup's GLSL (gl/lpv.cpp): samplers at units 4-6, use_lpv, lpv_irradiance(p, n).
extern const char* kLpvGlsl;
// Binds the accumulated grid for the lookup (use_lpv = 0 when none is configured); frees it.
void bind_lpv(const Api& gl, GLuint program, const Runtime::State& s);
void delete_lpv(const Api& gl, Runtime::State& s);
std::string with_header(const char* body);
// The alpha-mask GLSL (masked_out(uv), texture unit 12) after #version, then `body`: for the passes
// that draw the mesh without the light loop (shadow maps, depth pre-pass).
extern const char* kMaskGlsl;
std::string with_mask(const char* body);
// Draws the mesh one material at a time with its albedo texture (unit 11), mask (unit 12) and their
// uniforms set for `program` (those it lacks are ignored).
void draw_mesh(const Api& gl, GLuint program, const Runtime::State& s);

// A shader storage buffer holding `bytes` (at least 16) of `data` (may be null).
GLuint make_buffer(const Api& gl, const void* data, size_t bytes);
// vec3 -> vec4 with w = 0 (std430 arrays of vec3 pad to 16 bytes).
std::vector<glm::vec4> widen(std::span<const glm::vec3> v);
std::vector<glm::vec3> read_vec4s(const Api& gl, GLuint buffer, uint32_t n);
// Binds the lights buffer, their count and the shadow maps for the light loop of kLightGlsl.
void bind_lights(const Api& gl, GLuint program, const Runtime::State& s);
// View matrix of cube face f (GL's order +x -x +y -y +z -z, spec table 8.19's up vectors) at `eye`,
// and the face's forward axis.
glm::mat4 cube_face_view(int f, glm::vec3 eye);
glm::vec3 cube_face_forward(int f);
// A directional light's orthographic view over the bounds, looking along `dir` from outside them.
glm::mat4 directional_view_proj(glm::vec3 dir, const Bounds& bounds);

}  // namespace radiosity::gl
