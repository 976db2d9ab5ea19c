// receivers.hpp - the transfer from patches to the full-resolution scene (paper 3.2 step 4;
// stages/receivers.cpp): the lookup a point takes its light through, packed for the GL pass.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

struct PreparedLight;  // stages/lights.hpp
struct Emitters;       // stages/sampling.hpp

// ---------------------------------------------------------------------------------------------
//
// The pixels take their light (all of it but the punctual lights' direct light, which the final
// image computes per pixel) from receivers: elements of the scene's surfaces, each carrying the
// irradiance it receives. Two kinds:
//  - kPatches, the paper's transfer: the receivers are the patches themselves, each carrying the
//    emitters' and the sky's direct light and its indirect light S x.
//  - kGather, a final gather (beyond the paper, as production systems decouple the resolution of
//    indirect light from their input clusters): receivers from a finer simplification of the scene
//    (the patch cell split `subdivision` times along each axis), each with its own visibility: a
//    sparse row of form factors to the patches from cosine-weighted rays cast at precompute time.
//    A receiver's light is the patches' reflected radiosity through that row (sum_j G_rj rho_j H_j,
//    H the patches' total irradiance), the sky through the same rays' escapes, and the emitters'
//    direct light by next-event estimation at the receiver itself.
// Either way a point takes its light from its own receiver (PieceTable: the one its triangle's piece
// went to) and from the receivers around it that belong to the same surface with no wall between
// (the neighbours below), trilinear over the voxels: light never crosses a wall, however thin, yet
// blends across receiver borders, whatever the tessellation (gl/shading.glsl, transfer_weights_at).

const char* transfer_kind_name(TransferKind k);

// The receivers' lookup packed into two arrays, as the GL final pass uploads them (storage buffers
// that gl/shading.glsl's accessors read in gl/passes.cpp): u holds, from the given offsets, the
// triangles' entry ranges (at 0, triangle count + 1), the entries (voxel, receiver, cut: 3 each),
// the cut records (first, count, sides: 3 each), each receiver's voxel, the neighbour ranges
// (receivers + 1) and the neighbours; f the cut planes and per receiver (centre, 0), (normal, 0).
struct LookupTable {
  std::vector<uint32_t> u;
  std::vector<glm::vec4> f;
  uint32_t off_entry = 0, off_cut = 0, off_voxel = 0, off_nb_begin = 0, off_nb = 0, off_plane = 0, off_element = 0;
  VoxelGrid grid;
  float cos_max = 0.5f;
  uint32_t triangles = 0, receivers = 0;
};
LookupTable lookup_table(const Receivers& receivers);

// Up to 8 receivers with weights summing to 1 (count 0: the triangle has no receiver).
struct LookupWeights {
  uint32_t count = 0;
  uint32_t receiver[8] = {};
  float weight[8] = {};
};
// The transfer at point p of scene triangle t with geometric normal n (gl/shading.glsl,
// transfer_weights_at; the GL final pass runs the same text). Pre: triangle < the scene's
// triangle count the receivers were made for.
LookupWeights transfer_at(const Receivers& receivers, uint32_t triangle, glm::vec3 p, glm::vec3 n);

// What gather_at takes besides the receivers' radiosity. With `lights` (and the scene, for the
// hits' geometric normals), each hit adds its receiver's albedo x the lights' direct irradiance at
// the hit point itself (a shadow ray per light): the radiosity then holds the rest (albedo x the
// receivers' light), and the sunlit and shaded parts of a receiver the point sees are told apart.
// With `emitters` (and the scene), the emitters' direct light at the point itself by next-event
// estimation, emitter_rays shadow rays to points chosen by power (stratified), weighted against
// the gather rays that find an emitter's front and bring its emitted radiance (multiple importance
// sampling, the power heuristic, as the receivers' own next-event light): near an emitter the rays
// find it better than points sampled on it.
//
// A hit farther from the point than `lights_near` cells of the receivers' grid casts no shadow
// ray where its receiver's sample points agree (`light_state`, per receiver and light, from
// direct_at_samples: every one that faces the light sees it, or none does): it takes the light
// unshadowed, or none. A far receiver is seen whole, so its hits spread over it as its sample
// points do; a near one may be seen in part (a crevice, the foot of a wall), where only the hit's
// own ray tells its sunlit and shaded parts apart, as it does on a receiver a shadow's edge
// crosses. RESULTS.md measures the distance. INFINITY, or no light_state: every hit its own ray,
// and the sums of before bit for bit.
struct GatherOptions {
  uint32_t count = 256;  // rays per point, rounded down to a square
  glm::vec3 sky{0.0f};
  const Scene* scene = nullptr;
  std::span<const PreparedLight> lights;
  std::span<const glm::vec3> triangle_normals;  // the scene's unit geometric normals, where at hand (else from the scene)
  float lights_near = INFINITY;          // in cells of the receivers' grid
  std::span<const uint8_t> light_state;  // receiver r, light l at r x lights + l (direct_at_samples's `seen`)
  const Emitters* emitters = nullptr;
  uint32_t emitter_rays = 64;
  bool keep_points = true;  // gather_paths: the hits' triangles and points too (for gather_light's lights)
};

// Per point, what gather_at finds: its irradiance, and the mean over its rays of 1 / the hit
// distance (0 for a ray that leaves the scene): 1 / the harmonic mean distance to the surfaces
// around it, the scale over which its irradiance changes (Ward, Rubinstein and Clear 1988's split
// sphere), for FinalImage's interpolation between gathered points.
struct Gathered {
  std::vector<glm::vec3> irradiance;
  std::vector<float> inverse_distance;
};

// The first bounce gathered at points (FinalImage's per-pixel gather, ImageOptions::gather): per
// point, s x s cosine-weighted rays for s = floor(sqrt(count)) (jittered strata of the concentric
// map, Shirley & Chiu 1997, lifted to the hemisphere of its unit normal), each bringing the
// radiosity of the receiver whose front it meets (receiver_at of the hit; `radiosity` per
// receiver, B = albedo x irradiance = pi L of a diffuse surface), pi x sky where it leaves the
// scene and nothing from the back of a surface, as the receivers' own rows count them: E = mean
// over the rays; with the options' lights and emitters as above. The jitter comes from a stream of
// the point's own bits: the same point gets the same rays in every frame, on any thread schedule.
// O(points x (count (1 + lights) + emitter_rays)) rays.
uint32_t gather_strata(uint32_t count);  // s = floor(sqrt(count)), at least 1: s x s rays a point
Gathered gather_at(const Receivers& receivers, std::span<const glm::vec3> radiosity, const RayScene& rays, std::span<const glm::vec3> points,
                   std::span<const glm::vec3> normals, const GatherOptions& options);

// gather_at in two parts, for frames that change only their lights (FinalImage's ViewCache):
// gather_paths traces what does not depend on the lights or the receivers' radiosity, and
// gather_light takes a frame's light along those paths. gather_light(gather_paths(...)) equals
// gather_at's result exactly (the same per-point sums in the same order).
// Per point, in blocks of kBlock consecutive points: `fixed`, the sum over its rays of pi x sky where
// they leave the scene and the emitters' light (their hits and next-event samples:
// options.emitters), not yet divided by per_point; the mean inverse hit distance
// (Gathered::inverse_distance); and each ray that met a receiver's front, hits begin[i] ..
// begin[i+1]-1 of its block: the receiver and, with options.keep_points (`points`), the scene
// triangle and the hit point, where a frame's lights are tested (4 bytes a hit without them, 20
// with); with the points, a hit beyond lights_near has kFar set in its receiver. gather_paths uses
// options.count, sky, scene, emitters, emitter_rays, keep_points, lights_near and the receivers'
// grid; gather_light options.lights (which need the points), light_state, triangle_normals and
// scene.
struct GatherPaths {
  static constexpr size_t kBlock = 32;
  static constexpr uint32_t kFar = 0x80000000u;  // in `receiver`: a hit beyond lights_near
  // The most bytes the paths of `points` points can take (every ray a hit), for `count` rays a point.
  static size_t bound(size_t points, uint32_t count, bool with_points);
  struct Block {
    std::vector<glm::vec3> fixed;
    std::vector<float> inverse_distance;
    std::vector<uint32_t> begin;
    std::vector<uint32_t> receiver, triangle;
    std::vector<glm::vec3> point;
  };
  uint32_t per_point = 0;
  bool points = true;
  std::vector<Block> blocks;  // points [b kBlock, (b + 1) kBlock)
  size_t size() const;        // points
  size_t bytes() const;
};
GatherPaths gather_paths(const Receivers& receivers, const RayScene& rays, std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                         const GatherOptions& options);
Gathered gather_light(const GatherPaths& paths, const Receivers& receivers, std::span<const glm::vec3> radiosity, const RayScene& rays,
                      const GatherOptions& options);

}  // namespace radiosity
