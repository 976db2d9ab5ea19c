// vct.cpp - voxel cone tracing (Crassin, Neyret, Sainz, Green and Eisemann, "Interactive Indirect
// Illumination Using Voxel Cone Tracing", Pacific Graphics 2011), on the CPU: the scene voxelised
// once (surface samples with albedo and normal, each voxel's coverage from the area it holds), per
// frame the lights' direct light injected into the voxels and filtered into a mip pyramid whose
// coarser levels are anisotropic (six directions, the paper's sec. 4.2), then per pixel six diffuse
// cones marched through the levels, front to back. The paper's voxels hold one bounce; here, by
// default, passes that gather at the voxels' surfaces and inject again add the later bounces and
// the sky's (vct_inject; issue 35: a room open to the sky got a third of its light without them).
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <tuple>
#include <unordered_map>
#include <utility>

#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "methods/table.hpp"
#include "formats/scene.hpp"
#include "formats/texel.hpp"
#include "stages/lights.hpp"
#include "methods/vct.hpp"

#include <chrono>

namespace radiosity {

namespace {

// The six cones (Crassin et al. sec. 5.2 use "a few" wide cones for the diffuse lobe): one along
// the normal and five around it at 60 degrees, each of 60 degrees aperture, so together they cover
// the hemisphere. Each cone's weight is the cosine-weighted share of the hemisphere it stands for
// (so a uniform radiance L gives E = pi L): the central cone's 0-30 degrees exactly, sin^2(30) =
// 1/4, the five others the ring from 30 to 90 degrees, 3/4, equally. (Axis cosine times solid
// angle, 1 / 3.5 and 0.5 / 3.5, gave the central cone 0.29 where its cap holds 0.25: the open
// box's floor centre saw 0.29 of the sky, ray traced 0.24, when its central cone was clear.)
constexpr int kCones = 6;
constexpr float kConeHalfAngle = 0.5235988f;  // 30 degrees
constexpr float kConeWeight[kCones] = {0.25f, 0.15f, 0.15f, 0.15f, 0.15f, 0.15f};

// Where the cones start and how coarse they sample, chosen by measurement (issue 35, the [vct]
// tests' scenes and Sponza; RESULTS.md). A level-l lookup is trilinear over voxels of that level,
// so a wall is seen up to one of its voxels early and the receiver's own surface reaches a cone up
// to one voxel above it. With the six cones marched whole, at bias -1 (the cone's radius a voxel)
// the first moved a lit wall's light into 60-degree cones that pass beside it in fact (the facing
// walls' one bounce 50% high) and the second closed the central cone over the receiver's own
// voxels (the open box's floor centre saw 0.02-0.07 of the sky at grids 32-128, ray traced 0.24).
// At -2.5 the voxels are 0.18 of the cone's diameter (facing walls +0.4% at grid 64; -2: +10%; -3,
// with a 1-cell start: -8%; the floor centre +4%). The steps are one voxel of the lookup's level, so the trilinear weights of a
// wall's voxel along the cone add up to its whole depth whatever the sample positions. The march
// starts 2 level-0 cells off the surface (its own voxel's centre may lie half a cell off its
// plane, and the lookup reaches one more; 1 cell put grid 64 further from the ray-traced bounce
// than grid 32).
constexpr float kStartCells = 2.0f;
constexpr float kLodBias = -2.5f;  // the central cone's

// But a lookup that fine sees a third of a 60-degree cone's cross-section: on Sponza the side
// cones' light came in stripes (block error 8.6% at grid 64 where bias -1 gave 6.9%). So each side
// cone is marched as five cones of 15 degrees half-angle, one on its axis standing for its inner 12
// degrees and four 18 degrees off it for the rest of its cap, at bias -1.5 (voxels 0.19 of the
// distance, as the central cone's): Sponza 6.7%, the boxes within the targets (RESULTS.md). The
// central cone stays whole: split the same way, the open box's floor saw 0.19 of the sky, ray
// traced 0.24 (its outer parts met the walls' coarse top voxels). A first layout, not tuned further.
constexpr int kSubCones = 5;
constexpr float kSubHalfAngle = 0.2617994f;  // 15 degrees
constexpr float kSubTilt = 0.3141593f;       // 18 degrees
constexpr float kSubInner = 0.2094395f;      // 12 degrees
constexpr float kSubLodBias = -1.5f;

int level_size(const VctVolume& v, int level) { return std::max(1, v.size >> level); }

// How the levels hold light and matter (vct_inject): level 0 one isotropic voxel each, a level l >= 1
// six blocks of n^3 voxels, one per direction of travel (+x, -x, +y, -y, +z, -z), each voxel the
// light and coverage its 2 x 2 x 2 children show a cone crossing it that way (Crassin et al. sec.
// 4.2). Stored premultiplied, (radiance x alpha, alpha); a lookup turns alpha into optical depth,
// tau = -ln(1 - alpha), only along the axis (sample_level says why). (Level 0 per axis, each
// voxel's area projected onto the face across it, was tried: a cone along a wall then passes it
// however wide, and the closed box let 0.5-2.3% of the sky in on average at grids 32-128, up to 11%
// at a point, through its edges: issue 35.)
// A voxel's opacity at most this: tau <= 9.2, finite. (At 0.999, tau 6.9, room B of bench
// stability's part F got 1.6-2.1% of room A's light at grids 32-256, at 0.9999 1.1-1.5%.)
constexpr float kMaxOpacity = 0.9999f;
float depth_of(float alpha) { return -std::log1p(-std::min(alpha, kMaxOpacity)); }

// Level l's block for the direction of travel along `axis`, negative or not (level 0: the one).
size_t block_of(int level, int axis, bool negative) { return level == 0 ? 0 : size_t(2 * axis + negative); }

// The point a cone starts from and its surface's normal.
struct Receiver {
  glm::vec3 point, normal;
};

// Sums of one lookup: the radiance weights (colour, weight) and the optical depth per unit length
// along the cone.
struct Lookup {
  glm::vec3 colour{0.0f};
  float weight = 0.0f, depth = 0.0f;
};

// What level-0 voxel `at` shows a cone travelling along unit d, premultiplied (radiance x alpha,
// alpha): the light of the faces turned to the cone (normal . d < 0), weighted by their area
// projected across d, over that projected area (Lambertian faces: the same radiance at any angle).
// So a wall thinner than the voxel shows each side only its own side's light, where the mean of
// both (the isotropic voxel) leaked a lit room's wall into the dark room behind it once the
// voxels held the sky's bounces (bench stability's part F, issue 35). A voxel whose faces all
// turn away shows none (the back of a one-sided surface, black as everywhere here); one without
// samples its isotropic light (none); one whose faces all lie along d its darkest face's (below).
glm::vec4 level0_toward(const VctVolume& v, size_t at, glm::vec3 d) {
  const glm::vec4 iso = v.levels[0][at];
  const uint32_t slot = v.face_slot[at];
  if (slot == UINT32_MAX) return iso;
  const glm::vec4* f = &v.faces[size_t(slot) * 6];
  glm::vec4 facing(0.0f);
  float across = 0.0f;
  for (int a = 0; a < 3; ++a) {
    const float w = std::abs(d[a]);
    if (w == 0.0f) continue;
    facing += w * f[2 * a + (d[a] > 0.0f)];  // travelling +a, the cone sees the faces turned to -a
    across += w * (f[2 * a].w + f[2 * a + 1].w);
  }
  if (across == 0.0f) {
    // Every face edge-on to the cone: the darkest face's light. Which side of a thin wall the
    // cone passes the voxel does not tell, and the mean of both showed the lit side's light to
    // the dark room beyond (5.6% of the lit side's, 0.5 m off the wall, through level 1's blocks
    // along the wall: issue 35); one face alone (a floor seen along it) keeps its light.
    glm::vec3 least(0.0f);
    float lowest = INFINITY;
    for (int k = 0; k < 6; ++k)
      if (f[k].w > 0.0f) {
        const glm::vec3 c = glm::vec3(f[k]) / f[k].w;
        if (c.r + c.g + c.b < lowest) lowest = c.r + c.g + c.b, least = c;
      }
    return std::isfinite(lowest) ? glm::vec4(least * iso.a, iso.a) : iso;
  }
  return glm::vec4(facing.w > 0.0f ? glm::vec3(facing) / facing.w * iso.a : glm::vec3(0.0f), iso.a);
}
// The same along an axis, for level 1's directional blocks.
glm::vec4 level0_along(const VctVolume& v, size_t at, int axis, bool negative) {
  glm::vec3 d(0.0f);
  d[axis] = negative ? -1.0f : 1.0f;
  return level0_toward(v, at, d);
}

// Trilinear lookup of level `level` at world point p (voxel centres at (i + 0.5) cells of that
// level) for a cone along unit d, scaled by `scale`, into `out`; outside the grid: empty. The three
// blocks d faces are combined: their optical depths by |d_axis| (a cone crossing a voxel's walls
// perpendicular to an axis meets them |d_axis| times per cell it travels, so a plane is opaque to
// every cone that crosses it, however slanted), their colours by d_axis^2 as Crassin et al. weight
// them (the weights sum to 1).
//
// Each block is interpolated as light crosses it: across its axis (the two slabs of the 2 x 2 x 2
// stencil, in front and behind) in optical depth, within a slab (the four voxels side by side)
// in coverage. Why both: a wall one voxel thick, looked up at two points of a cone half a cell
// before and after it, gives opacities of about 1/2 at each, and front-to-back compositing lets 1/4
// through; its optical depth splits the same way but adds back to the wall's whole (a closed box
// under the sky let 1-6% of the sky in with opacities; RESULTS.md). But side by side, a footprint
// half on a wall's edge voxel and half on empty space is half covered: the mean of the optical
// depths made it 97% opaque and as bright as the wall (the lit wall's edge blocked and shone more
// than its coverage, issue 35), the mean of the coverages makes it 1/2.
//
// A voxel that reaches the receiver's own plane (its centre less than half its cell above it, or
// below) sends it no light: that is the receiver's own surface, which the 60-degree cones'
// footprints reach at coarse levels (their lower edge grazes the plane), or what lies behind it.
// It still blocks. (At bias -1 its blocking along the normal closed the open box's floor's central
// cone at coarse levels, 0.09 of the sky where ray tracing gives 0.24; a first version of this
// change dropped it, but at bias -2.5, whose lookups reach about a third as far, dropping it moved
// none of the [vct] tests' figures by more than 0.1 points (six whole cones), so it blocks as any
// voxel: issue 35.)
void sample_level(const VctVolume& v, int level, glm::vec3 p, glm::vec3 d, float scale, const Receiver& at_surface, Lookup& out) {
  const int n = level_size(v, level);
  const size_t n3 = size_t(n) * n * n;
  const float cell = v.cell * float(v.size) / float(n);
  const glm::vec3 g = (p - v.origin) / cell - 0.5f;
  const glm::ivec3 i0 = glm::ivec3(glm::floor(g));
  const glm::vec3 f = g - glm::vec3(i0);
  const std::vector<glm::vec4>& L = v.levels[size_t(level)];
  // Per axis, the stencil's two voxel indices and whether each is in the grid.
  int index[3][2];
  bool in[3][2];
  for (int a = 0; a < 3; ++a)
    for (int s = 0; s < 2; ++s) index[a][s] = i0[a] + s, in[a][s] = index[a][s] >= 0 && index[a][s] < n;
  for (int a = 0; a < 3; ++a) {
    const float w_colour = d[a] * d[a], w_depth = std::abs(d[a]);
    if (w_depth == 0.0f) continue;
    const size_t base = block_of(level, a, d[a] < 0.0f) * n3;
    const int u = (a + 1) % 3, w = (a + 2) % 3;  // the slab's two axes
    for (int s = 0; s < 2; ++s) {  // the slab in front and behind along the axis
      const float w_slab = scale * (s ? f[a] : 1.0f - f[a]);
      if (w_slab == 0.0f || !in[a][s]) continue;
      float alpha = 0.0f, lit_alpha = 0.0f;
      glm::vec3 colour(0.0f);
      for (int j = 0; j < 4; ++j) {
        const int ou = j & 1, ow = j >> 1;
        if (!in[u][ou] || !in[w][ow]) continue;  // outside the grid: empty
        glm::ivec3 c;
        c[a] = index[a][s], c[u] = index[u][ou], c[w] = index[w][ow];
        const float wb = (ou ? f[u] : 1.0f - f[u]) * (ow ? f[w] : 1.0f - f[w]);
        const size_t at = size_t(c.x) + size_t(n) * (size_t(c.y) + size_t(n) * size_t(c.z));
        const glm::vec4 q = level == 0 ? level0_toward(v, at, d) : L[base + at];
        const glm::vec3 centre = v.origin + (glm::vec3(c) + 0.5f) * cell;
        alpha += wb * q.a;
        if (glm::dot(centre - at_surface.point, at_surface.normal) >= 0.5f * cell) lit_alpha += wb * q.a, colour += wb * glm::vec3(q);
      }
      if (alpha <= 0.0f) continue;
      // The slab's optical depth across its cell (per unit length: levels of other cells add up),
      // its light the mean radiance of the voxels that may light the receiver.
      const float tau = depth_of(alpha);
      out.depth += w_slab * w_depth * tau / cell;
      if (lit_alpha > 0.0f) {
        out.colour += (w_slab * w_colour * tau / lit_alpha) * colour;
        out.weight += w_slab * w_colour * tau;
      }
    }
  }
}

// Quadrilinear: between the two levels around the fractional level of detail.
Lookup sample_lod(const VctVolume& v, float lod, glm::vec3 p, glm::vec3 d, const Receiver& at_surface) {
  const int top = int(v.levels.size()) - 1;
  lod = std::clamp(lod, 0.0f, float(top));
  const int l0 = std::min(int(lod), top), l1 = std::min(l0 + 1, top);
  const float t = lod - float(l0);
  Lookup out;
  sample_level(v, l0, p, d, 1.0f - t, at_surface, out);
  if (t > 0.0f) sample_level(v, l1, p, d, t, at_surface, out);
  return out;
}

// The polygon `poly` (convex, planar) cut along the cell planes of v's grid into its pieces per
// voxel, f(voxel, area) for each: one axis at a time, each slab's piece cut by the next axis's
// planes (Sutherland-Hodgman against one plane at a time). O(pieces), not O(bounding box).
using Polygon = std::vector<glm::vec3>;
double polygon_area(const Polygon& p) {
  glm::dvec3 c(0.0);
  for (size_t k = 1; k + 1 < p.size(); ++k) c += glm::cross(glm::dvec3(p[k] - p[0]), glm::dvec3(p[k + 1] - p[0]));
  return 0.5 * glm::length(c);
}
// The part of p with coordinate `axis` below `at` into below, the rest into above.
void cut(const Polygon& p, int axis, float at, Polygon& below, Polygon& above) {
  below.clear(), above.clear();
  for (size_t k = 0; k < p.size(); ++k) {
    const glm::vec3 &a = p[k], &b = p[(k + 1) % p.size()];
    const bool a_below = a[axis] < at, b_below = b[axis] < at;
    (a_below ? below : above).push_back(a);
    if (a_below != b_below) {
      const glm::vec3 x = a + (at - a[axis]) / (b[axis] - a[axis]) * (b - a);
      below.push_back(x), above.push_back(x);
    }
  }
}
template <class F>
void clip_axis(const VctVolume& v, Polygon p, int axis, glm::ivec3 cell, const F& f) {
  if (p.size() < 3) return;
  if (axis == 3) {
    f(size_t(cell.x) + size_t(v.size) * (size_t(cell.y) + size_t(v.size) * size_t(cell.z)), polygon_area(p));
    return;
  }
  float lo = p[0][axis], hi = lo;
  for (const glm::vec3& q : p) lo = std::min(lo, q[axis]), hi = std::max(hi, q[axis]);
  const auto slab = [&](float x) { return std::clamp(int(std::floor((x - v.origin[axis]) / v.cell)), 0, v.size - 1); };
  const int i0 = slab(lo), i1 = slab(hi);
  Polygon below, above;
  for (int i = i0; i <= i1; ++i) {
    if (i < i1) {
      cut(p, axis, v.origin[axis] + float(i + 1) * v.cell, below, above);
      std::swap(p, above);
    } else {
      below = p;
    }
    cell[axis] = i;
    clip_axis(v, below, axis + 1, cell, f);
  }
}
template <class F>
void clip_to_cells(const VctVolume& v, Polygon p, const F& f) { clip_axis(v, std::move(p), 0, glm::ivec3(0), f); }

}  // namespace

size_t VctVolume::bytes() const {
  size_t b = (sample_point.size() * 3 * 3 + sample_area.size() + sample_voxel.size() + sample_surface.size()) * 4 + coverage.size() * 4;
  b += (surface_point.size() + surface_normal.size()) * sizeof(glm::vec3) + face_slot.size() * 4 + faces.size() * sizeof(glm::vec4);
  for (const auto& l : levels) b += l.size() * sizeof(glm::vec4);
  return b;
}

VctVolume vct_voxelize(const Scene& scene, const VctOptions& options) {
  assert(options.grid >= 2 && options.grid <= kMaxVctGrid);
  VctVolume v;
  // Cubic voxels over the bounds' longest side, the grid a power of two's worth of levels (the
  // size rounds up to one), centred on the bounds with half a cell of margin.
  int size = 1;
  while (size < options.grid) size *= 2;
  v.size = size;
  const glm::vec3 e = scene.bounds.extent();
  v.cell = std::max({e.x, e.y, e.z, 1e-6f}) / float(options.grid - 1);
  v.origin = 0.5f * (scene.bounds.lo + scene.bounds.hi) - 0.5f * v.cell * float(size);
  const size_t n0 = size_t(size) * size * size;
  v.coverage.assign(n0, 0.0f);
  // Surface samples: about 2 x 2 per cell face of area on each triangle (at least one), uniform
  // in area, stratified over the triangle's barycentric square; each carries its share of area.
  // Enough for every voxel a surface crosses to hold some (a voxel's light is their mean).
  Rng rng(options.seed, 0x766374ull);
  const float face = v.cell * v.cell;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const Material& m = scene.materials[scene.triangle_material[t]];
    const float area = scene.area(t);
    const uint32_t s = std::max(1u, uint32_t(std::ceil(std::sqrt(4.0f * area / face))));
    const glm::vec3 n = glm::normalize(scene.cross(t));
    for (uint32_t k = 0; k < s * s; ++k) {
      const float u1 = (float(k / s) + rng.uniform()) / float(s), u2 = (float(k % s) + rng.uniform()) / float(s);
      const float r1 = std::sqrt(u1);
      const float b1 = r1 * (1.0f - u2), b2 = r1 * u2;
      const glm::vec3 p = (1.0f - b1 - b2) * scene.vertex(t, 0) + b1 * scene.vertex(t, 1) + b2 * scene.vertex(t, 2);
      glm::vec3 albedo = m.albedo;
      if (m.albedo_texture >= 0 && !scene.texcoords.empty()) {
        const glm::vec2 uv = (1.0f - b1 - b2) * scene.texcoord(t, 0) + b1 * scene.texcoord(t, 1) + b2 * scene.texcoord(t, 2);
        albedo = m.albedo_factor * sample_albedo(scene.textures[size_t(m.albedo_texture)], uv);
      }
      const glm::ivec3 c = glm::clamp(glm::ivec3(glm::floor((p - v.origin) / v.cell)), glm::ivec3(0), glm::ivec3(size - 1));
      const uint32_t voxel = uint32_t(c.x + size * (c.y + size * c.z));
      v.sample_point.push_back(p);
      v.sample_normal.push_back(n);
      v.sample_albedo.push_back(albedo);
      v.sample_area.push_back(area / float(s * s));
      v.sample_voxel.push_back(voxel);
    }
  }
  // The voxels' surfaces, where the bounces gather: a voxel's samples grouped by the signed axis
  // their normal is closest to (a corner's floor and wall apart; a thin wall's two sides apart),
  // each group's area-weighted mean point and normal.
  {
    std::unordered_map<uint64_t, uint32_t> index;
    std::vector<glm::dvec3> point_sum, normal_sum;
    std::vector<double> area_sum;
    v.sample_surface.resize(v.sample_point.size());
    for (size_t k = 0; k < v.sample_point.size(); ++k) {
      const glm::vec3 n = v.sample_normal[k], a = glm::abs(n);
      const int axis = a.x >= a.y && a.x >= a.z ? 0 : a.y >= a.z ? 1 : 2;
      const uint64_t key = uint64_t(v.sample_voxel[k]) * 6 + uint64_t(2 * axis + (n[axis] < 0.0f));
      const auto [it, added] = index.emplace(key, uint32_t(area_sum.size()));
      if (added) point_sum.emplace_back(0.0), normal_sum.emplace_back(0.0), area_sum.push_back(0.0);
      const double w = v.sample_area[k];
      point_sum[it->second] += w * glm::dvec3(v.sample_point[k]);
      normal_sum[it->second] += w * glm::dvec3(n);
      area_sum[it->second] += w;
      v.sample_surface[k] = it->second;
    }
    v.face_slot.assign(n0, UINT32_MAX);
    uint32_t slots = 0;
    for (uint32_t voxel : v.sample_voxel)
      if (v.face_slot[voxel] == UINT32_MAX) v.face_slot[voxel] = slots++;
    v.faces.assign(size_t(slots) * 6, glm::vec4(0.0f));
    for (size_t g = 0; g < area_sum.size(); ++g) {
      v.surface_point.push_back(glm::vec3(point_sum[g] / std::max(area_sum[g], 1e-30)));
      const double len = glm::length(normal_sum[g]);
      v.surface_normal.push_back(len > 0.0 ? glm::vec3(normal_sum[g] / len) : glm::vec3(0.0f, 1.0f, 0.0f));
    }
  }
  // Coverage: each triangle clipped to the cells it crosses (clip_to_cells), the area each voxel
  // holds over a cell face's, at most 1. Exact, so a wall through a voxel covers it whole and a
  // surface's edge only its share. (The samples' area before gave 0.93-0.99 of a face for a wall,
  // and was doubled to close it, which made every edge voxel opaque: issue 35.)
  std::vector<double> area_in(n0, 0.0);
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    clip_to_cells(v, {scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2)}, [&](size_t voxel, double area) { area_in[voxel] += area; });
  for (size_t i = 0; i < n0; ++i) v.coverage[i] = float(std::min(1.0, area_in[i] / double(face)));
  v.levels.clear();
  for (int l = 0; level_size(v, l) >= 1; ++l) {
    const size_t nl = size_t(level_size(v, l));
    v.levels.emplace_back((l == 0 ? 1 : 6) * nl * nl * nl, glm::vec4(0.0f));  // level l >= 1: six directions
    if (nl == 1) break;
  }
  return v;
}

namespace {

// Level 0 from the samples' outgoing radiance, then the mips above it. Each voxel's radiance is
// the area-weighted mean over its samples (what a cone sees of surfaces edge-on to it), and by
// side in `faces` (level0_toward: a voxel sent its mean both ways before, which is how a wall
// thinner than it leaked its lit side's light); its opacity is isotropic at level 0, only the mips
// above are directional. `sum` and `area`: work space of a voxel each.
void fill_levels(VctVolume& v, std::span<const glm::vec3> radiance, std::vector<glm::dvec3>& sum, std::vector<double>& area) {
  const size_t n0 = size_t(v.size) * v.size * v.size;
  sum.assign(n0, glm::dvec3(0.0));
  area.assign(n0, 0.0);
  for (size_t k = 0; k < radiance.size(); ++k) {
    sum[v.sample_voxel[k]] += double(v.sample_area[k]) * glm::dvec3(radiance[k]);
    area[v.sample_voxel[k]] += v.sample_area[k];
  }
  // Level 0: (radiance alpha, alpha), alpha the voxel's coverage; the radiance the mean of both
  // sides of what it holds (what a cone sees of surfaces edge-on to it), and by side in `faces`.
  for (size_t i = 0; i < n0; ++i) {
    const glm::vec3 radiance = area[i] > 0.0 ? glm::vec3(sum[i] / area[i]) : glm::vec3(0.0f);
    v.levels[0][i] = glm::vec4(radiance * v.coverage[i], v.coverage[i]);
  }
  std::fill(v.faces.begin(), v.faces.end(), glm::vec4(0.0f));
  for (size_t k = 0; k < radiance.size(); ++k) {
    const glm::vec3 n = v.sample_normal[k];
    glm::vec4* f = &v.faces[size_t(v.face_slot[v.sample_voxel[k]]) * 6];
    for (int a = 0; a < 3; ++a) {
      const float w = v.sample_area[k] * std::abs(n[a]);
      f[2 * a + (n[a] < 0.0f)] += glm::vec4(w * radiance[k], w);
    }
  }
  // The mips, anisotropic (Crassin et al. sec. 4.2): for each direction of travel, each voxel is
  // what a cone sees crossing its 2 x 2 x 2 children that way: the two children of each of the four
  // columns along the axis composited front to back (C = C_f + (1 - a_f) C_b, a = a_f + (1 - a_f)
  // a_b), the four columns averaged. A wall across the axis stays opaque at every level; a wall
  // along it covers 1/2 of the columns at level 1, 1/4 at level 2, and so on, so wide cones pass
  // beside it. (The isotropic pyramids tried before failed one way or the other: the 2 x 2 x 2
  // mean let the cones through walls, 2-4% of the facing wall's one bounce; the largest child's
  // opacity made every coarse voxel touching a wall opaque, a room open to the sky a fifth as
  // bright as ray traced; RESULTS.md.)
  for (size_t l = 1; l < v.levels.size(); ++l) {
    const int n = level_size(v, int(l)), nc = level_size(v, int(l) - 1);
    const size_t n3 = size_t(n) * n * n, nc3 = size_t(nc) * nc * nc;
    const std::vector<glm::vec4>& child = v.levels[l - 1];
    std::vector<glm::vec4>& parent = v.levels[l];
    tbb::parallel_for(0, 6 * n, [&](int zd) {
      const int dir = zd / n, z = zd % n, axis = dir / 2;
      const bool negative = dir & 1;
      // Level 1's children are level 0's voxels as a cone along the block's axis sees them
      // (level0_along); the levels above have six blocks.
      const size_t from = block_of(int(l) - 1, axis, negative) * nc3;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          glm::vec4 acc(0.0f);
          for (int u = 0; u < 2; ++u)
            for (int w = 0; w < 2; ++w) {
              glm::vec4 pair[2];
              for (int k = 0; k < 2; ++k) {
                const glm::ivec3 o = axis == 0 ? glm::ivec3(k, u, w) : axis == 1 ? glm::ivec3(u, k, w) : glm::ivec3(u, w, k);
                const glm::ivec3 c = 2 * glm::ivec3(x, y, z) + o;
                const size_t at = size_t(c.x) + size_t(nc) * (size_t(c.y) + size_t(nc) * size_t(c.z));
                pair[k] = l == 1 ? level0_along(v, at, axis, negative) : child[from + at];
              }
              const glm::vec4& front = pair[negative ? 1 : 0];
              const glm::vec4& back = pair[negative ? 0 : 1];
              acc += front + (1.0f - front.a) * back;
            }
          parent[size_t(dir) * n3 + size_t(x) + size_t(n) * (size_t(y) + size_t(n) * size_t(z))] = 0.25f * acc;
        }
    });
  }
}

}  // namespace

VctInjected vct_inject(VctVolume& v, const RayScene& rays, std::span<const Light> lights, glm::vec3 sky, int bounces) {
  assert(bounces >= 0 && bounces <= kMaxVctBounces);
  const size_t samples = v.sample_point.size();
  // The first reflection of the lights' direct light, albedo E / pi (Lambertian).
  const std::vector<glm::vec3> e = lights.empty() ? std::vector<glm::vec3>(samples, glm::vec3(0.0f))
                                                  : direct_at_samples(v.sample_point, v.sample_normal, 1, rays, lights);
  std::vector<glm::vec3> out(samples);
  for (size_t k = 0; k < samples; ++k) out[k] = v.sample_albedo[k] * e[k] / float(M_PI);
  std::vector<glm::dvec3> sum;
  std::vector<double> area;
  fill_levels(v, out, sum, area);
  // More bounces: x <- b + T x, each pass gathering the previous pass's voxels (and the sky) at
  // every voxel surface with six whole cones (the image's own gather keeps its cones; the bounces
  // after the first are smoother). Starting from x = b every pass adds light (T >= 0), so what the
  // last pass added bounds what is left to a geometric tail: at a pass gain g, added x g / (1 - g).
  if (bounces == 1) return {};
  const int passes = bounces == 0 ? kMaxVctBounces - 1 : bounces - 1;
  std::vector<glm::vec3> gathered(v.surface_point.size());
  for (int pass = 1; pass <= passes; ++pass) {
    tbb::parallel_for(size_t(0), gathered.size(), [&](size_t g) {
      gathered[g] = vct_irradiance(v, v.surface_point[g], v.surface_normal[g], sky, kVctConesWhole);
    });
    double power = 0.0, added = 0.0;
    for (size_t k = 0; k < samples; ++k) {
      const glm::vec3 now = v.sample_albedo[k] * (e[k] + gathered[v.sample_surface[k]]) / float(M_PI);
      added += double(v.sample_area[k]) * double(glm::dot(glm::abs(now - out[k]), glm::vec3(1.0f)));
      power += double(v.sample_area[k]) * double(glm::dot(now, glm::vec3(1.0f)));
      out[k] = now;
    }
    fill_levels(v, out, sum, area);
    if (bounces == 0 && added <= kVctConverged * power) return {pass, true};
  }
  return {passes, false};
}

namespace {

// One cone from p (normal n) along unit d of half-angle tan^-1(tan_half), front to back (Crassin et
// al. eq. 2): C += (1 - a) c, a += (1 - a) alpha, the sample's level of detail from the cone's
// diameter biased by `bias`; steps of one voxel of that level, each step's opacity from the optical
// depth it crosses. The march starts kStartCells off the surface, with a sample there: a first
// sample a cell further on (as before) lay past a floor 1.5 cm from a corner receiver, whose cone
// then missed most of the floor's depth and saw the sky below it (room B's corners in bench
// stability's part F, up to 0.44 of the sky). Returns the light met and the transmittance left for
// the sky: 1 - a where the cone left the grid, none where it stopped at a >= 0.99. (Giving the sky
// the last 1 - a of an opaque cone too let every cone in a closed room see up to 1% of it: part F's
// room B got 0.3% of the sky at every point at grid 256, 2.3% of room A's light, issue 35.)
std::pair<glm::vec3, float> march(const VctVolume& v, glm::vec3 p, glm::vec3 n, glm::vec3 d, float tan_half, float bias) {
  const float extent = v.cell * float(v.size);
  glm::vec3 c(0.0f);
  const glm::vec3 origin = p + kStartCells * v.cell * n;
  float a = 0.0f, dist = 0.0f;
  while (a < 0.99f && dist < 2.0f * extent) {
    const float diameter = std::max(v.cell, 2.0f * dist * tan_half);
    const float lod = std::max(0.0f, std::log2(diameter / v.cell) + bias);
    const glm::vec3 q = origin + dist * d;
    // Left the grid by more than the footprint: nothing more to meet. (A coarse step may land
    // past the bounds while its footprint still covers the surface at the border, a floor.)
    const glm::vec3 g = (q - v.origin) / extent;
    const float margin = diameter / extent;
    if (glm::any(glm::lessThan(g, glm::vec3(-margin))) || glm::any(glm::greaterThan(g, glm::vec3(1.0f + margin)))) break;
    const Lookup s = sample_lod(v, lod, q, d, Receiver{p, n});
    // One voxel of the lookup's level (before the clamp at level 0), at least half a level-0 cell.
    const float step = std::max(0.5f * v.cell, diameter * std::exp2(bias));
    // The step's opacity from the optical depth it crosses (the correction to the step length
    // that Crassin et al. apply to opacities), its light the lookup's tau-weighted mean radiance.
    const float alpha = 1.0f - std::exp(-s.depth * step);
    if (s.weight > 0.0f) c += (1.0f - a) * alpha / s.weight * s.colour;
    a += (1.0f - a) * alpha;
    dist += step;
  }
  return {c, a < 0.99f ? 1.0f - a : 0.0f};
}

}  // namespace

glm::vec3 vct_irradiance(const VctVolume& v, glm::vec3 p, glm::vec3 n, glm::vec3 sky, int cones) {
  assert(cones == kVctConesWhole || cones == kVctConesSplit);
  glm::vec3 t, b;
  basis(n, t, b);
  // The side cones' five parts (the four off the axis at the azimuths of basis(d)), each its share
  // of the cap's solid angle (the cap's weight kConeWeight is its share of the hemisphere). Weighted by their axis cosines too, the facing
  // walls' one bounce went from +4% to +18% at grid 64: the side cones' light there is high, and
  // the parts toward the normal hold more of it.
  const float inner = (1.0f - std::cos(kSubInner)) / (1.0f - std::cos(kConeHalfAngle));
  glm::vec3 e(0.0f);
  for (int k = 0; k < kCones; ++k) {
    glm::vec3 c(0.0f);
    float open = 0.0f;
    const float phi = 2.0f * float(M_PI) * float(k - 1) / 5.0f;
    const glm::vec3 d = k == 0 ? n : 0.5f * n + 0.8660254f * (std::cos(phi) * t + std::sin(phi) * b);  // 60 degrees from n
    if (k == 0 || cones == kVctConesWhole) {
      std::tie(c, open) = march(v, p, n, d, std::tan(kConeHalfAngle), kLodBias);
    } else {
      glm::vec3 dt, db;
      basis(d, dt, db);
      for (int j = 0; j < kSubCones; ++j) {
        const float psi = 2.0f * float(M_PI) * float(j - 1) / float(kSubCones - 1);
        const glm::vec3 dj = j == 0 ? d : std::cos(kSubTilt) * d + std::sin(kSubTilt) * (std::cos(psi) * dt + std::sin(psi) * db);
        const float w = j == 0 ? inner : (1.0f - inner) / float(kSubCones - 1);
        const auto [cj, oj] = march(v, p, n, dj, std::tan(kSubHalfAngle), kSubLodBias);
        c += w * cj, open += w * oj;
      }
    }
    // The sky for what the cone did not meet once it has left the grid (Crassin et al.: the
    // environment for the remaining transmittance): zero from a closed room, whose walls' optical
    // depth the cone has crossed (the [vct] test's closed box).
    c += open * sky;
    e += kConeWeight[k] * c;
  }
  return float(M_PI) * e;  // E = integral of L cos: pi times the cones' weighted mean radiance
}

std::vector<float> vct_render(const Scene& scene, const RayScene& rays, const VctVolume& v, std::span<const Light> lights, const Camera& camera,
                              int width, int height, glm::vec3 sky, int supersample, int cones) {
  assert(width > 0 && height > 0 && supersample >= 1);
  const float aspect = camera.aspect > 0.0f ? camera.aspect : float(width) / float(height);
  const PixelRays pix(camera.eye, camera.target, camera.up, camera.yfov, aspect, width, height);
  std::vector<PreparedLight> prepared;
  for (const Light& l : lights) prepared.push_back(prepare_light(l));
  std::vector<float> out(size_t(width) * height * 3, 0.0f);
  const int ss = supersample;
  const float eps = rays.epsilon();
  tbb::parallel_for(0, height, [&](int y) {
    std::vector<Ray> primary(size_t(width) * ss * ss);
    std::vector<Hit> hits(primary.size());
    for (int x = 0; x < width; ++x)
      for (int k = 0; k < ss * ss; ++k)
        primary[size_t(x) * ss * ss + k] = Ray{camera.eye, pix.dir(float(x) + (float(k % ss) + 0.5f) / float(ss), float(y) + (float(k / ss) + 0.5f) / float(ss)),
                                               0.0f, 1e30f};
    rays.intersect(primary, hits, /*coherent=*/true);
    // The lights' direct light at every sample of the row, its shadow rays in one batch.
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint32_t> owner;
    std::vector<glm::vec3> point(primary.size()), normal(primary.size()), albedo(primary.size());
    for (size_t k = 0; k < primary.size(); ++k) {
      const Hit& h = hits[k];
      if (h.triangle == UINT32_MAX || !h.front) continue;
      const Material& m = scene.materials[scene.triangle_material[h.triangle]];
      point[k] = primary[k].origin + h.t * primary[k].dir;
      normal[k] = glm::normalize(scene.cross(h.triangle));
      albedo[k] = m.albedo;
      if (m.albedo_texture >= 0 && !scene.texcoords.empty()) {
        const float w0 = 1.0f - h.u - h.v;
        const glm::vec2 uv = w0 * scene.texcoord(h.triangle, 0) + h.u * scene.texcoord(h.triangle, 1) + h.v * scene.texcoord(h.triangle, 2);
        albedo[k] = m.albedo_factor * sample_albedo(scene.textures[size_t(m.albedo_texture)], uv);
      }
      for (const PreparedLight& l : prepared) {
        Ray s;
        const glm::vec3 li = light_irradiance(l, point[k], normal[k], eps, &s);
        if (li == glm::vec3(0.0f)) continue;
        shadow.push_back(s), value.push_back(li), owner.push_back(uint32_t(k));
      }
    }
    std::vector<uint8_t> visible(shadow.size());
    rays.occluded(shadow, visible);
    std::vector<glm::vec3> e(primary.size(), glm::vec3(0.0f));
    for (size_t j = 0; j < shadow.size(); ++j)
      if (visible[j]) e[owner[j]] += value[j];
    for (int x = 0; x < width; ++x) {
      glm::vec3 sum(0.0f);
      for (int k = 0; k < ss * ss; ++k) {
        const size_t at = size_t(x) * ss * ss + k;
        const Hit& h = hits[at];
        if (h.triangle == UINT32_MAX) {
          sum += sky;
          continue;
        }
        if (!h.front) continue;  // one-sided surfaces: a back face is black (as the other methods)
        const Material& m = scene.materials[scene.triangle_material[h.triangle]];
        sum += m.emission + albedo[at] / float(M_PI) * (e[at] + vct_irradiance(v, point[at], normal[at], sky, cones));
      }
      const glm::vec3 c = sum / float(ss * ss);
      for (int ch = 0; ch < 3; ++ch) out[(size_t(y) * width + x) * 3 + ch] = c[ch];
    }
  });
  return out;
}


// ---- the row (methods/table.hpp): per frame, the direct light injected and cone-traced ----

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

class VctRun : public MethodRun {
 public:
  VctRun(const MethodInputs& in, const MethodSettings& s, VctOptions o, uint32_t emitter_samples)
      : scene_(in.scene), rays_(in.rays), s_(s), cones_(o.cones), bounces_(o.bounces) {
    // The emitters as cosine lights (as LPV takes them): their light on the voxels and, per pixel,
    // the direct light with shadow rays.
    emitters_ = emitter_lights(in.scene, emitter_samples, s.seed);
    auto t0 = Clock::now();
    o.seed = s.seed;
    volume_ = vct_voxelize(in.scene, o);
    setup_seconds.push_back({"voxelize", since(t0)});
    bytes = {{"vct_volume", double(volume_.bytes())}};
  }
  Frame render(std::span<const Light> lights, const Camera& camera, int width, int height) override {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    lights_ = lit.size();
    Frame f;
    auto t0 = Clock::now();
    injected_ = vct_inject(volume_, rays_, lit, s_.frame.sky, bounces_);
    const double t_inject = since(t0);
    auto t1 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = vct_render(scene_, rays_, volume_, lit, camera, width, height, s_.frame.sky, s_.frame.supersample, cones_);
    const double t_image = since(t1);
    f.times = {{"vct_inject", t_inject}, {"vct_cones_image", t_image}, {"frame", t_inject + t_image}};
    return f;
  }
  // The direct light by shadow rays at the points, the cones' indirect light from the voxels.
  std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                       std::span<const glm::vec3> normals) override {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    lights_ = lit.size();
    injected_ = vct_inject(volume_, rays_, lit, s_.frame.sky, bounces_);
    std::vector<glm::vec3> e = direct_at_samples(points, normals, 1, rays_, lit);
    for (size_t i = 0; i < points.size(); ++i) e[i] += vct_irradiance(volume_, points[i], normals[i], s_.frame.sky, cones_);
    return e;
  }
  std::string summary() const override {
    const std::string cones = cones_ == kVctConesSplit ? "26 cones (the 5 side ones as 5 each)" : "6 cones";
    const int n = injected_.passes + 1;
    const std::string bounces = std::to_string(n) + (n == 1 ? " bounce" : " bounces") +
                                (bounces_ != 0 ? "" : injected_.converged ? " (to convergence)" : " (the cap, not converged)");
    return "VCT " + std::to_string(volume_.size) + "^3 voxels (cell " + std::to_string(volume_.cell) + "), " + cones + ", " + bounces + ", " +
           std::to_string(lights_) + " lights, on the CPU";
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  MethodSettings s_;
  std::vector<Light> emitters_;
  VctVolume volume_;
  int cones_, bounces_;
  VctInjected injected_;
  size_t lights_ = 0;
};

}  // namespace

Method vct_method() {
  Method m;
  m.name = "vct";
  m.precomputes = "the voxelised scene: surface samples and each voxel's coverage (Crassin et al. 2011; light injected per frame)";
  m.options = {{"vct-grid", "2..256"}, {"vct-cones", "6|26"}, {"vct-bounces", "0..64"}, {"emitter-samples", "K"}};
  m.help = {"(voxel cone tracing, CPU; --vct-bounces 1 is Crassin et al.'s one bounce, 0 until converged)"};
  // render SCENE FILE.radz: VCT takes nothing from the file (it voxelises the scene), as the path tracer.
  m.render_command = m.baseline = m.setup_is_precompute = true;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    VctOptions o;
    // The grid's voxels along the bounds' longest side (a power of two at or above it is
    // allocated); 2 is the smallest grid with an inside, kMaxVctGrid the largest that fits in memory.
    o.grid = int(p.integer("vct-grid", uint64_t(o.grid), 2, kMaxVctGrid));
    // 26: the side cones split (the default, the closer to the path tracer); 6: all whole, faster.
    o.cones = p.choice("vct-cones", std::to_string(kVctConesSplit), {std::to_string(kVctConesWhole), std::to_string(kVctConesSplit)}) ==
                      std::to_string(kVctConesWhole)
                  ? kVctConesWhole
                  : kVctConesSplit;
    // Bounces in the voxels: 0 (the default) until a pass adds under 1% of the light, which the
    // sky's bounces in an open room need (issue 35); 1 the published method.
    o.bounces = int(p.integer("vct-bounces", uint64_t(o.bounces), 0, kMaxVctBounces));
    const uint32_t samples = uint32_t(p.integer("emitter-samples", 16, 1, gl::Runtime::kMaxLights));
    return [s, o, samples](const MethodInputs& in) { return std::make_unique<VctRun>(in, s, o, samples); };
  };
  // The indirect light cone-traced through the voxel mips at four grid sizes (its cost against
  // resolution); the emitters as 16 cosine lights, as LPV takes them.
  m.sweep = [](const SweepContext&) {
    std::vector<SweepRun> runs;
    for (int grid : {16, 32, 64, 128})
      // One frame each: a frame of seconds (the cones, the bounce passes) needs no median of
      // five, which made compare's VCT rows minutes at grid 128.
      runs.push_back({"", "VCT (26 cones, bounces to convergence)", "grid " + std::to_string(grid), "vct-" + std::to_string(grid),
                      {{"vct-grid", std::to_string(grid)}}, false});
    return runs;
  };
  // Cells from 8 to 60 times a 2 mm wall (bench stability's rooms): what the voxels let through.
  m.stress = [] {
    std::vector<SweepRun> runs;
    for (int grid : {32, 64, 128, 256}) runs.push_back({"", "VCT", "grid " + std::to_string(grid), "", {{"vct-grid", std::to_string(grid)}}});
    return runs;
  };
  m.fig7 = [](std::span<const Outcome> all, std::span<const Outcome>) {
    std::vector<size_t> best;
    for (size_t k = 0; k < all.size(); ++k)
      if (all[k].method == "vct" && (best.empty() || all[k].error < all[best[0]].error)) best = {k};
    return best;
  };
  return m;
}

}  // namespace radiosity
