// gl/shading.glsl - the formulas the CPU and the GL final images share, written once in the common
// subset of GLSL 4.50 and C++ with GLM: the light of a punctual light, the log decode of the
// compressed matrix, and the transfer lookup (which receiver holds a point, and the trilinear
// weights over the receivers of its surface). gl/passes.cpp pastes this text into its shaders
// (CMake turns it into a string); gl/shading.hpp includes it as C++ inside struct Shading. Both
// sides define SHADING_TRANSFER and, before this text, what the transfer lookup reads of the
// receivers (radiosity.hpp, Receivers and PieceTable; the GL side from the packed LookupTable in
// storage buffers); shaders without the lookup leave them out:
//   uint tri_begin(uint t)            first entry of triangle t (t + 1: one past its last)
//   uint entry_voxel(uint e), entry_receiver(uint e), entry_cut(uint e)
//   uint cut_first(uint c), cut_count(uint c), cut_sides(uint c); vec4 cut_plane(uint k)
//   uint receiver_voxel(uint r); ivec3 receiver_cell(uint r) (the voxel's coordinates)
//   vec3 receiver_center(uint r), receiver_normal(uint r)
//   uint nb_begin(uint r), nb(uint q)  receiver r's neighbours are nb(nb_begin(r) .. nb_begin(r + 1) - 1)
//   grid_origin, grid_cell, grid_dims, cos_max   the receivers' voxel grid and orientation limit
// Keep to what both languages read the same way: explicit float literals (1.0f), no out
// parameters (nor variables named out, a GLSL keyword), no implicit int <-> uint conversions,
// structs returned by value.

// C++ (gl/shading.hpp) includes this text twice: once at namespace scope for the stateless formulas
// (lights, the log decode; SHADING_INLINE is `inline` there), once inside struct Shading for the
// transfer lookup alone (SHADING_TRANSFER_ONLY). GLSL reads it once, whole.
#ifndef SHADING_INLINE
#define SHADING_INLINE
#endif
#ifndef SHADING_TRANSFER_ONLY

// ---- Punctual lights (stages/lights.hpp, light_irradiance) ----
// The light types as both sides number them (C++: light_type_code, stages/lights.cpp).
const int kLightPoint = 0;
const int kLightSpot = 1;
const int kLightDirectional = 2;
const int kLightCosine = 3;

// The unshadowed irradiance at p with normal n from a light of `type` (kLight*): I cos(theta) / d^2 for point lights, times the spot cone's smoothstep
// from the outer to the inner angle (glTF's reference) or the cosine light's max(0, dir . -w);
// E cos(theta) for a directional light; 0 beyond `range` (> 0) or facing away. Returns the
// irradiance and d^2 (0 for a directional light, or when there is none).
SHADING_INLINE vec4 light_unshadowed(int type, vec3 position, vec3 direction, float range, vec3 intensity, float cos_outer, float cos_inner,
                      vec3 p, vec3 n) {
  vec3 to = type == kLightDirectional ? -normalize(direction) : position - p;
  float d2 = dot(to, to);
  if (!(d2 > 0.0f)) return vec4(0.0f);
  vec3 w = to / sqrt(d2);
  float c = dot(n, w);
  if (c <= 0.0f) return vec4(0.0f);
  if (type == kLightDirectional) return vec4(intensity * c, 0.0f);
  float falloff = 1.0f;
  if (type == kLightCosine) falloff = max(0.0f, -dot(normalize(direction), w));
  if (type == kLightSpot) {
    float cd = dot(-w, normalize(direction));
    falloff = cos_inner > cos_outer ? clamp((cd - cos_outer) / (cos_inner - cos_outer), 0.0f, 1.0f) : (cd >= cos_outer ? 1.0f : 0.0f);
    falloff = falloff * falloff * (3.0f - 2.0f * falloff);
  }
  if (range > 0.0f && d2 > range * range) falloff = 0.0f;
  return vec4(intensity * (falloff * c / d2), d2);
}

// The unit direction from p towards the light (for a directional light, against its direction): a
// shading normal's cosine comes from light_unshadowed, the geometric normal's test from this.
SHADING_INLINE vec3 light_direction(int type, vec3 position, vec3 direction, vec3 p) {
  return type == kLightDirectional ? -normalize(direction) : normalize(position - p);
}

// ---- The compressed matrix (paper eq. 5 inverted; formats/RADZ.md, "Decoding S") ----
// Code 0 stands for zero, any other code for max exp(code shift / 255 - shift).
SHADING_INLINE float log_decode(float code, float maxv, float shift) { return code > 0.5f ? maxv * exp(code * shift / 255.0f - shift) : 0.0f; }

#endif  // SHADING_TRANSFER_ONLY

// ---- The transfer lookup (formats/RADZ.md, "The transfer") ----
// Only where the host defines the receivers' accessors (SHADING_TRANSFER).
#ifdef SHADING_TRANSFER
ivec3 grid_coords(uint v) {
  uint dx = uint(grid_dims.x), dy = uint(grid_dims.y);
  return ivec3(int(v % dx), int((v / dx) % dy), int(v / (dx * dy)));
}
uint grid_linear(ivec3 c) { return uint(c.x + grid_dims.x * (c.y + grid_dims.y * c.z)); }
// Clamped before the conversion to integers, so that no point, however far, overflows it.
ivec3 grid_cell_of(vec3 p) { return ivec3(clamp(floor((p - grid_origin) / grid_cell), vec3(0.0f), vec3(grid_dims - ivec3(1)))); }

// The receiver that holds point p of scene triangle t, or 0xFFFFFFFFu when t has no entry. The
// entries of t are sorted by voxel; the one in p's voxel holds p. Where walls cut t inside that
// voxel into parts of different receivers, each entry has a cut record (first plane, plane count,
// side bits) and p belongs to the entry whose side of the most planes it is on (the first on a
// tie): plane k = (normal, offset) is on side 1 where dot(normal, p) >= offset. When no entry lies
// in p's voxel (p within rounding of a cell face), the entry whose voxel is nearest in
// |dx| + |dy| + |dz| (the first on a tie).
uint receiver_at(uint t, vec3 p) {
  uint b = tri_begin(t), e = tri_begin(t + 1u);
  if (b == e) return 0xFFFFFFFFu;
  uint v = grid_linear(grid_cell_of(p));
  uint lo = b, hi = e;
  while (lo < hi) {
    uint mid = (lo + hi) / 2u;
    if (entry_voxel(mid) < v) lo = mid + 1u;
    else hi = mid;
  }
  if (lo < e && entry_voxel(lo) == v) {
    if (entry_cut(lo) == 0xFFFFFFFFu) return entry_receiver(lo);
    uint best = lo;
    int best_score = -1;
    for (uint k = lo; k < e && entry_voxel(k) == v; ++k) {
      uint cut = entry_cut(k);
      int score = 0;  // an entry without a cut among cut ones matches no plane (the writer makes none)
      if (cut != 0xFFFFFFFFu) {
        uint first = cut_first(cut), count = cut_count(cut), sides = cut_sides(cut);
        for (uint q = 0u; q < count; ++q) {
          vec4 plane = cut_plane(first + q);
          uint side = dot(vec3(plane), p) >= plane.w ? 1u : 0u;
          if (side == ((sides >> q) & 1u)) score += 1;
        }
      }
      if (score > best_score) {
        best_score = score;
        best = k;
      }
    }
    return entry_receiver(best);
  }
  ivec3 c = grid_coords(v);
  uint best = b;
  int best_d = 0x7FFFFFFF;
  for (uint k = b; k < e; ++k) {
    ivec3 d = abs(grid_coords(entry_voxel(k)) - c);
    int dist = d.x + d.y + d.z;
    if (dist < best_d) {
      best_d = dist;
      best = k;
    }
  }
  return entry_receiver(best);
}

// Up to 8 receivers with weights summing to 1 (count 0: the point's triangle has no receiver).
struct LookupWeights {
  uint count;
  uint receiver[8];
  float weight[8];
};

// The receivers whose light reaches point p of triangle t with (geometric) normal n: trilinear
// over the 8 voxels around p, in units of cells relative to the voxel centres. The voxel of p's
// own receiver (receiver_at) takes that receiver; each other voxel takes, among the own receiver's
// neighbours in it (receivers of the same surface that no wall separates from it, found at
// precompute time), the one with the largest dot(normal, n) >= cos_max whose plane passes within
// one cell of p (the first in the neighbour list on a tie); voxels without one drop out and the
// weights of the rest are renormalised. So light never crosses a wall, however thin, yet blends
// smoothly across receiver borders; a one-quad wall still shows the gradient.
LookupWeights transfer_weights_at(uint t, vec3 p, vec3 n) {
  LookupWeights tw;
  tw.count = 0u;
  for (int k = 0; k < 8; ++k) {
    tw.receiver[k] = 0xFFFFFFFFu;
    tw.weight[k] = 0.0f;
  }
  uint own = receiver_at(t, p);
  if (own == 0xFFFFFFFFu) return tw;
  vec3 x = (p - grid_origin) / grid_cell - vec3(0.5f);
  ivec3 base = ivec3(clamp(floor(x), vec3(-1.0f), vec3(grid_dims)));  // (a point inside the grid is inside this range)
  vec3 f = clamp(x - vec3(base), vec3(0.0f), vec3(1.0f));
  // Candidates per corner k = ox + 2 oy + 4 oz of the 2 x 2 x 2 block at base.
  uint pick[8];
  float pick_dot[8];
  for (int k = 0; k < 8; ++k) {
    pick[k] = 0xFFFFFFFFu;
    pick_dot[k] = 0.0f;
  }
  ivec3 oc = receiver_cell(own) - base;
  if (all(greaterThanEqual(oc, ivec3(0))) && all(lessThanEqual(oc, ivec3(1)))) pick[oc.x + 2 * oc.y + 4 * oc.z] = own;
  uint nb0 = nb_begin(own), nb1 = nb_begin(own + 1u);
  for (uint q = nb0; q < nb1; ++q) {
    uint j = nb(q);
    ivec3 o = receiver_cell(j) - base;
    if (!(all(greaterThanEqual(o, ivec3(0))) && all(lessThanEqual(o, ivec3(1))))) continue;
    int k = o.x + 2 * o.y + 4 * o.z;
    if (pick[k] == own) continue;
    vec3 cj = receiver_center(j), nj = receiver_normal(j);
    float d = dot(nj, n);
    if (d < cos_max || abs(dot(p - cj, nj)) > grid_cell) continue;
    if (pick[k] == 0xFFFFFFFFu || d > pick_dot[k]) {
      pick[k] = j;
      pick_dot[k] = d;
    }
  }
  float total = 0.0f;
  for (int k = 0; k < 8; ++k) {
    if (pick[k] == 0xFFFFFFFFu) continue;
    float w = ((k & 1) == 1 ? f.x : 1.0f - f.x) * (((k >> 1) & 1) == 1 ? f.y : 1.0f - f.y) * (((k >> 2) & 1) == 1 ? f.z : 1.0f - f.z);
    if (w <= 0.0f) continue;
    tw.receiver[tw.count] = pick[k];
    tw.weight[tw.count] = w;
    tw.count += 1u;
    total += w;
  }
  if (total > 0.0f) {
    for (uint k = 0u; k < tw.count; ++k) tw.weight[k] /= total;
  } else {
    tw.count = 1u;
    tw.receiver[0] = own;
    tw.weight[0] = 1.0f;
  }
  return tw;
}
#endif  // SHADING_TRANSFER
