// gl/shading.hpp - gl/shading.glsl compiled as C++ (GLM stands in for GLSL's types and built-ins):
// the formulas the CPU final image, the direct light on the CPU and the compressed product share
// with the GL passes, from one text. Struct Shading holds what the shaders read from uniforms and
// storage buffers: pointers into a Receivers' arrays (or a Patches' piece table alone, for
// receiver_at) and the grid. Internal to the library.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>

#include "radiosity.hpp"

namespace radiosity::shading {

using namespace glm;
using uint = uint32_t;

// The stateless formulas (the lights, the log decode) as free functions.
#define SHADING_INLINE inline
#include "gl/shading.glsl"

struct Shading {
  // The receivers' voxel grid and orientation limit (uniforms on the GL side).
  vec3 grid_origin{0.0f};
  float grid_cell = 1.0f;
  ivec3 grid_dims{1};
  float cos_max = 0.5f;
  // The piece table and the receivers (storage buffers on the GL side); the receivers' arrays may be
  // null when only receiver_at is called.
  const PieceTable* table = nullptr;
  const Receivers* receivers = nullptr;
  const ivec3* cells = nullptr;  // optional: each receiver's voxel coordinates, precomputed

  // What gl/shading.glsl reads.
  uint tri_begin(uint t) const { return table->begin[t]; }
  uint entry_voxel(uint e) const { return table->voxel[e]; }
  uint entry_receiver(uint e) const { return table->element[e]; }
  uint entry_cut(uint e) const { return table->cut[e]; }
  uint cut_first(uint c) const { return table->cut_first[c]; }
  uint cut_count(uint c) const { return table->cut_count[c]; }
  uint cut_sides(uint c) const { return table->cut_sides[c]; }
  vec4 cut_plane(uint k) const { return table->cut_plane[k]; }
  uint receiver_voxel(uint r) const { return receivers->voxel[r]; }
  ivec3 receiver_cell(uint r) const {
    if (cells) return cells[r];
    const uint v = receivers->voxel[r], dx = uint(grid_dims.x), dy = uint(grid_dims.y);
    return ivec3(int(v % dx), int((v / dx) % dy), int(v / (dx * dy)));
  }
  vec3 receiver_center(uint r) const { return receivers->center[r]; }
  vec3 receiver_normal(uint r) const { return receivers->normal[r]; }
  uint nb_begin(uint r) const { return receivers->neighbour_begin[r]; }
  uint nb(uint q) const { return receivers->neighbour[q]; }

#define SHADING_TRANSFER 1
#define SHADING_TRANSFER_ONLY 1
#include "gl/shading.glsl"
#undef SHADING_TRANSFER_ONLY
#undef SHADING_TRANSFER
};
#undef SHADING_INLINE

// A Shading over a piece table and its grid (receiver_at only).
inline Shading over(const PieceTable& table, const VoxelGrid& grid) {
  Shading s;
  s.grid_origin = grid.origin;
  s.grid_cell = grid.cell;
  s.grid_dims = grid.dims;
  s.table = &table;
  return s;
}
// A Shading over a set of receivers (the whole transfer lookup).
inline Shading over(const Receivers& r) {
  Shading s = over(r.pieces, r.grid);
  s.cos_max = r.cos_max;
  s.receivers = &r;
  return s;
}

}  // namespace radiosity::shading
