// receivers.cpp - the transfer of patch light to the full-resolution scene (paper 3.2 step 4): the
// receivers (the patches themselves, or the finer receivers of a final gather with their own rows of
// form factors), which receivers of a surface see each other past its walls, the per-frame light of
// each receiver, and the lookup at a point (the formulas themselves are in gl/shading.glsl).
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <cmath>
#include <numeric>
#include <stdexcept>

#include "gl/shading.hpp"
#include "stages/progress.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "stages/simplify.hpp"
#include "stages/form_factors.hpp"
#include "stages/receivers.hpp"
#include "stages/lights.hpp"

namespace radiosity {

const char* transfer_kind_name(TransferKind k) { return k == TransferKind::kGather ? "gather" : "patches"; }

Receivers::Bytes Receivers::part_bytes() const {
  const PieceTable& t = pieces;
  Bytes b;
  b.records = center.size() * (12 + 12 + 12 + 4 + 4 + 12 + 4);
  b.samples = kind == TransferKind::kGather ? sample_point.size() * 24 : 0;
  b.lookup = t.begin.size() * 4 + t.entries() * 12 + t.cut_first.size() * 12 + t.cut_plane.size() * 16;
  b.neighbours = neighbour_begin.size() * 4 + neighbour.size() * 4;
  b.rows = row_begin.size() * 4 + row_receiver16.size() * 2 + row_receiver32.size() * 4 + row_count.size() * 2;
  return b;
}

namespace {

// Which elements of a simplification see each other past the scene's surfaces (Receivers'
// neighbours). For each pair (i, j) in neighbouring voxels that face the same way within the angle
// and lie within a cell of each other's plane, three segments must hit nothing: from a point of i
// (its sample point nearest its centre) up along i's normal by h, across to the point of j lifted
// the same way, and down to that point. h = d / 4 + a thousandth of a cell for points d apart: on a
// convex surface bent by up to the orientation limit (60 degrees) the chord between two points
// lifted by more than 0.155 d stays outside it, so a column's receivers still join; a wall standing
// between them blocks every such path however thin it is. Pairs are tested once (i < j) and
// mirrored, so the relation is symmetric.
void connect(const Patches& e, const RayScene& rays, float cos_max, std::vector<uint32_t>& begin, std::vector<uint32_t>& list,
             bool progress_bar) {
  const uint32_t n = uint32_t(e.size());
  const VoxelGrid& g = e.grid;
  const float eps = rays.epsilon();
  std::vector<glm::vec3> rep(n);
  for (uint32_t i = 0; i < n; ++i) {
    float best = INFINITY;
    for (uint32_t q = e.sample_begin[i]; q < e.sample_begin[i + 1]; ++q) {
      const float d = glm::length(e.sample_point[q] - e.center[i]);
      if (d < best) best = d, rep[i] = e.sample_point[q];
    }
  }
  std::vector<std::vector<uint32_t>> upper(n);  // j > i connected to i
  Progress progress("neighbours", n, progress_bar);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 64), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<Ray> segments;
    std::vector<uint8_t> visible;
    std::vector<uint32_t> candidate;
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      segments.clear();
      candidate.clear();
      const glm::ivec3 ci = g.coords(e.voxel[i]);
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const glm::ivec3 c = ci + glm::ivec3(dx, dy, dz);
            if ((dx == 0 && dy == 0 && dz == 0) || glm::any(glm::lessThan(c, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(c, g.dims)))
              continue;
            const auto [first, last] = e.voxel_patches(g.linear(c));
            for (uint32_t j = std::max(first, i + 1); j < last; ++j) {
              if (glm::dot(e.normal[i], e.normal[j]) < cos_max) continue;
              if (std::abs(glm::dot(e.center[j] - e.center[i], e.normal[i])) > g.cell ||
                  std::abs(glm::dot(e.center[i] - e.center[j], e.normal[j])) > g.cell)
                continue;
              const float h = 0.25f * glm::length(rep[j] - rep[i]) + 1e-3f * g.cell;
              const glm::vec3 a = rep[i] + h * e.normal[i], b = rep[j] + h * e.normal[j];
              auto segment = [&](glm::vec3 from, glm::vec3 to) {
                const float len = glm::length(to - from);
                segments.push_back(Ray{from, (to - from) / std::max(len, 1e-30f), eps, std::max(len - eps, 0.0f)});
              };
              segment(rep[i], a);
              segment(a, b);
              segment(b, rep[j]);
              candidate.push_back(j);
            }
          }
      visible.resize(segments.size());
      rays.occluded(segments, visible);
      for (size_t k = 0; k < candidate.size(); ++k)
        if (visible[3 * k] && visible[3 * k + 1] && visible[3 * k + 2]) upper[i].push_back(candidate[k]);
      progress.advance();
    }
  });
  std::vector<uint32_t> count(n, 0);
  for (uint32_t i = 0; i < n; ++i) {
    count[i] += uint32_t(upper[i].size());
    for (uint32_t j : upper[i]) count[j]++;
  }
  begin.assign(n + 1, 0);
  for (uint32_t i = 0; i < n; ++i) begin[i + 1] = begin[i] + count[i];
  list.assign(begin[n], 0);
  std::vector<uint32_t> fill(begin.begin(), begin.end() - 1);
  for (uint32_t i = 0; i < n; ++i)
    for (uint32_t j : upper[i]) list[fill[i]++] = j, list[fill[j]++] = i;
  for (uint32_t i = 0; i < n; ++i) std::sort(list.begin() + begin[i], list.begin() + begin[i + 1]);
}

// The power heuristic (stages/sampling.hpp) for na and nb samples per receiver of densities pa and
// pb (solid angle): the weight of the first strategy's sample.
inline float mis_weight(float na, float pa, float nb, float pb) { return power_heuristic(na * pa, nb * pb); }

// A cosine-weighted ray (its cosine at the origin `cosine`) that meets emitter triangle t at distance
// `distance` along unit `dir`: its weight against `n_light` next-event samples that could choose the
// same point (their density of this direction: pdf_area d^2 / cos at the emitter). gather_rows and
// gather_at multiply it into the emitted radiance the ray brings.
inline float emitter_ray_weight(const Scene& scene, const Emitters& emitters, uint32_t t, glm::vec3 dir, float distance, float cosine,
                                float n_bsdf, float n_light) {
  const float cos_l = std::abs(glm::dot(glm::normalize(scene.cross(t)), dir));
  const float p_light = emitters.triangle_pdf[t] * distance * distance / std::max(cos_l, 1e-8f);
  return mis_weight(n_bsdf, cosine * float(M_1_PI), n_light, p_light);
}

// The k-th of `count` next-event samples from point x (unit normal nx) towards the emitters: a point
// of a triangle chosen by power (stratified in the power's distribution), its shadow ray and its
// irradiance estimate L cos_x cos_e / (d^2 pdf_area), weighted against `gather_rays` cosine-weighted
// rays (the power heuristic); false where the point faces away or the emitter shows its back (a
// one-sided emitter lights its front only). emitter_direct and gather_at average it over the count.
inline bool emitter_sample(const Scene& scene, const Emitters& emitters, glm::vec3 x, glm::vec3 nx, uint32_t k, uint32_t count, float gather_rays,
                           float eps, Rng& rng, Ray& shadow, glm::vec3& value) {
  const size_t e = emitters.pick((double(k) + rng.uniform()) / double(count));
  const uint32_t t = emitters.triangle[e];
  const float u = rng.uniform(), v = rng.uniform();
  const glm::vec3 q = sample_triangle(scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2), u, v);
  const glm::vec3 to = q - x;
  const float d2 = glm::dot(to, to);
  if (!(d2 > 0.0f)) return false;
  const glm::vec3 w = to / std::sqrt(d2);
  const float cx = glm::dot(nx, w), cl = -glm::dot(glm::normalize(scene.cross(t)), w);
  if (cx <= 0.0f || cl <= 0.0f) return false;
  shadow = shadow_ray(x, q, eps);
  const float p_light = emitters.pdf[e] * d2 / cl, p_bsdf = cx * float(M_1_PI);
  value = scene.materials[scene.triangle_material[t]].emission * (cx * cl / (d2 * emitters.pdf[e])) *
          mis_weight(float(count), p_light, gather_rays, p_bsdf);
  return true;
}

// The final gather's rows (make_receivers, kGather): per receiver, the counts of its cosine-weighted
// rays that reach the front of each receiver, and the share that escapes to the sky. The rays that
// reach an emitter add its light to `emitted`, weighted against the next-event estimation of
// emitter_direct (multiple importance sampling): near an emitter the rays find it better than
// points sampled on it, whose 1/d^2 grows without bound.
void gather_rows(const Scene& scene, const Emitters& emitters, const Patches& rp, const RayScene& rays, const TransferOptions& o,
                 Receivers& out, std::vector<glm::vec3>& emitted) {
  const uint32_t nr = uint32_t(rp.size());
  const uint32_t s = std::max(1u, uint32_t(std::ceil(std::sqrt(double(gather_rays(o))))));
  out.rays = s * s;
  assert(out.rays <= 65535);  // the counts are 16-bit
  const float eps = rays.epsilon();
  std::vector<std::vector<std::pair<uint32_t, uint16_t>>> rows(nr);
  out.sky.assign(nr, 0.0f);
  emitted.assign(nr, glm::vec3(0.0f));
  const float n_light = float(o.emitter_rays), n_bsdf = float(out.rays);
  struct Scratch {
    std::vector<Ray> rays;
    std::vector<Hit> hits;
    std::vector<uint32_t> perm, count, touched;
    std::vector<float> cosines;
  };
  tbb::enumerable_thread_specific<Scratch> scratch;
  Progress progress("final gather", nr, o.progress);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nr, 16), [&](const tbb::blocked_range<uint32_t>& range) {
    Scratch& sc = scratch.local();
    sc.count.resize(nr, 0);
    for (uint32_t r = range.begin(); r != range.end(); ++r) {
      Rng rng(o.seed ^ 0x6761746865720000ull, r);
      cosine_rays(rp, r, s, eps, rng, sc.perm, sc.rays, &sc.cosines);
      sc.hits.resize(sc.rays.size());
      rays.intersect(sc.rays, sc.hits);
      uint32_t escaped = 0;
      sc.touched.clear();
      for (size_t k = 0; k < sc.rays.size(); ++k) {
        const Hit& h = sc.hits[k];
        if (h.triangle == UINT32_MAX) {
          ++escaped;
          continue;
        }
        if (!h.front) continue;  // the back of a surface absorbs, as in form_factors
        if (!emitters.empty() && emitters.triangle_pdf[h.triangle] > 0.0f)  // E = pi L per cosine-weighted ray
          emitted[r] += scene.materials[scene.triangle_material[h.triangle]].emission * (float(M_PI) / n_bsdf) *
                        emitter_ray_weight(scene, emitters, h.triangle, sc.rays[k].dir, h.t, sc.cosines[k], n_bsdf, n_light);
        const uint32_t j = rp.patch_at(h.triangle, sc.rays[k].origin + h.t * sc.rays[k].dir);
        if (j == UINT32_MAX) continue;
        if (sc.count[j]++ == 0) sc.touched.push_back(j);
      }
      std::sort(sc.touched.begin(), sc.touched.end());
      rows[r].reserve(sc.touched.size());
      for (uint32_t j : sc.touched) {
        rows[r].push_back({j, uint16_t(sc.count[j])});
        sc.count[j] = 0;
      }
      out.sky[r] = float(escaped) / float(out.rays);
      progress.advance();
    }
  });
  out.row_begin.assign(nr + 1, 0);
  for (uint32_t r = 0; r < nr; ++r) out.row_begin[r + 1] = out.row_begin[r] + uint32_t(rows[r].size());
  out.resize_rows(out.row_begin[nr]);
  for (uint32_t r = 0; r < nr; ++r) {
    for (size_t k = 0; k < rows[r].size(); ++k) {
      out.set_row_receiver(out.row_begin[r] + k, rows[r][k].first);
      out.row_count[out.row_begin[r] + k] = rows[r][k].second;
    }
    rows[r] = {};
  }
}

// The patch holding most of each receiver's area: its fan triangles' centroids looked up in the
// patches' piece table, weighted by area.
std::vector<uint32_t> receiver_patches(const Patches& rp, const Patches& patches) {
  std::vector<uint32_t> out(rp.size(), 0);
  tbb::parallel_for(uint32_t(0), uint32_t(rp.size()), [&](uint32_t r) {
    std::vector<std::pair<uint32_t, float>> area;
    for (uint32_t f = rp.fan_begin[r]; f < rp.fan_begin[r + 1]; ++f) {
      const glm::vec3 c = (rp.fan_a[f] + rp.fan_b[f] + rp.fan_c[f]) / 3.0f;
      const float a = 0.5f * glm::length(glm::cross(rp.fan_b[f] - rp.fan_a[f], rp.fan_c[f] - rp.fan_a[f]));
      const uint32_t j = patches.patch_at(rp.fan_triangle[f], c);
      if (j == UINT32_MAX) continue;
      auto it = std::find_if(area.begin(), area.end(), [j](const auto& e) { return e.first == j; });
      if (it == area.end()) area.push_back({j, a});
      else it->second += a;
    }
    uint32_t best = 0;
    float best_area = -1.0f;
    for (const auto& [j, a] : area)
      if (a > best_area) best_area = a, best = j;
    out[r] = best;
  });
  return out;
}

// The emitters' direct irradiance at each receiver by next-event estimation: `count` shadow rays per
// receiver, from its sample points in turn, each to a point of an emissive triangle chosen by power
// (stratified in the power's distribution), E = mean of L cos_r cos_e / (d^2 pdf_area) over the
// unoccluded ones (a one-sided emitter lights its front only; a double-sided one is two triangles),
// each weighted against the `gather_rays` cosine-weighted rays that find emitters too (the power
// heuristic; gather_rows adds their part).
std::vector<glm::vec3> emitter_direct(const Scene& scene, const Emitters& emitters, const Patches& rp, const RayScene& rays, uint32_t count,
                                      uint32_t gather_rays, uint64_t seed) {
  const uint32_t nr = uint32_t(rp.size());
  std::vector<glm::vec3> out(nr, glm::vec3(0.0f));
  if (emitters.empty() || count == 0) return out;
  const float eps = rays.epsilon();
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nr, 16), [&](const tbb::blocked_range<uint32_t>& range) {
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint8_t> visible;
    for (uint32_t r = range.begin(); r != range.end(); ++r) {
      Rng rng(seed ^ 0x6e65650000000000ull, r);
      shadow.clear();
      value.clear();
      const uint32_t b = rp.sample_begin[r], m = rp.sample_begin[r + 1] - b;
      for (uint32_t k = 0; k < count; ++k) {
        // Weighted against the gather rays that could find the same point (gather_rows).
        Ray ray;
        glm::vec3 v;
        if (!emitter_sample(scene, emitters, rp.sample_point[b + k % m], rp.sample_normal[b + k % m], k, count, float(gather_rays), eps, rng, ray, v))
          continue;
        shadow.push_back(ray), value.push_back(v);
      }
      visible.resize(shadow.size());
      rays.occluded(shadow, visible);
      glm::dvec3 sum(0.0);
      for (size_t k = 0; k < shadow.size(); ++k)
        if (visible[k]) sum += glm::dvec3(value[k]);
      out[r] = glm::vec3(sum / double(count));
    }
  });
  return out;
}

}  // namespace

uint32_t gather_rays(const TransferOptions& o) { return o.rays ? o.rays : o.bounces > 1 ? kGatherRaysReused : kGatherRays; }

Receivers make_receivers(const Scene& scene, const Patches& patches, const RayScene& rays,
                         std::span<const glm::vec3> patch_emitter_irradiance, std::span<const float> patch_sky,
                         const TransferOptions& options) {
  assert(patch_emitter_irradiance.size() == patches.size() && patch_sky.size() == patches.size());
  Receivers out;
  out.kind = options.kind;
  out.cos_max = std::cos(glm::radians(options.max_normal_angle_deg));
  // What the receivers take from the simplification they come from (the patches, or their own).
  auto take = [&out](const Patches& p) {
    out.grid = p.grid;
    out.center = p.center;
    out.normal = p.normal;
    out.voxel = p.voxel;
    out.albedo = p.albedo;
    out.pieces = p.pieces;
  };
  if (options.kind == TransferKind::kPatches) {
    take(patches);
    out.patch.resize(patches.size());
    std::iota(out.patch.begin(), out.patch.end(), 0u);
    out.emitter_irradiance.assign(patch_emitter_irradiance.begin(), patch_emitter_irradiance.end());
    out.sky.assign(patch_sky.begin(), patch_sky.end());
    out.samples = patches.size() ? patches.sample_begin[1] : 0;
    out.sample_point = patches.sample_point;
    out.sample_normal = patches.sample_normal;
    connect(patches, rays, out.cos_max, out.neighbour_begin, out.neighbour, options.progress);
    return out;
  }
  // kGather: the same simplification at the receivers' cell (walls, thin-wall sides and all).
  SimplifyOptions so;
  so.cell = std::min(patches.grid.cell / float(std::clamp(options.subdivision, 1u, 8u)),
                     scene.bounds.diagonal() / std::max(options.cells_per_diagonal, 1.0f));
  // The receivers' grid must fit the .radz limit (RADZ.md, GRID and RECV: 2^24 voxels, what a
  // renderer's 32-bit voxel indices and lookup tables can hold): refuse before the work, not at
  // write_radz after it.
  // (The cell is at least diagonal / 1000 / 8, so the dims fit an int.)
  {
    const glm::ivec3 d = make_grid(scene.bounds, so.cell).dims;
    const uint64_t voxels = uint64_t(d.x) * uint64_t(d.y) * uint64_t(d.z);
    if (voxels > kMaxGridVoxels)
      throw Error("the receivers' grid at a cell of " + std::to_string(so.cell) + " would have " + std::to_string(voxels) +
                  " voxels, more than the .radz limit of " + std::to_string(kMaxGridVoxels) + ": use a smaller --gather-cells or --gather-subdivision");
  }
  so.max_normal_angle_deg = options.max_normal_angle_deg;
  so.samples_per_patch = std::max(1u, options.samples);
  so.seed = options.seed;
  Patches rp = simplify(scene, so);
  // The receivers' light is the mean over their sampling (the gather rays' origins, the sample
  // points of their direct light): leave out what is buried inside other geometry, which no pixel shows.
  out.buried = sample_unburied(rp, rays, so.seed, nullptr, kReceiverFirstLook);
  take(rp);
  out.patch = receiver_patches(rp, patches);
  out.bounces = std::max(1u, options.bounces);
  const Emitters emitters = find_emitters(scene);
  std::vector<glm::vec3> emitted;
  gather_rows(scene, emitters, rp, rays, options, out, emitted);
  out.emitter_irradiance = emitter_direct(scene, emitters, rp, rays, options.emitter_rays, out.rays, options.seed);
  for (size_t r = 0; r < rp.size(); ++r) out.emitter_irradiance[r] += emitted[r];
  connect(rp, rays, out.cos_max, out.neighbour_begin, out.neighbour, options.progress);
  out.samples = so.samples_per_patch;
  out.sample_point = rp.sample_point;
  out.sample_normal = rp.sample_normal;
  return out;
}

std::vector<glm::vec3> receiver_light(const Receivers& r, std::span<const glm::vec3> direct, std::span<const glm::vec3> indirect,
                                      glm::vec3 sky) {
  const uint32_t nr = uint32_t(r.size());
  std::vector<glm::vec3> out(nr);
  const glm::vec3 sky_irradiance = float(M_PI) * sky;
  if (r.kind == TransferKind::kPatches) {
    assert(indirect.size() == nr);
    for (uint32_t i = 0; i < nr; ++i) out[i] = r.emitter_irradiance[i] + r.sky[i] * sky_irradiance + indirect[i];
    return out;
  }
  assert(direct.size() == nr);
  // H_s starts as the receiver's direct irradiance plus its patch's indirect (S x); each gather
  // bounce replaces the indirect part by what the receivers reflect, B_s = albedo_s H_s, through
  // the rows: H <- x + G B (Jacobi). After K of them the first K bounces come from the receivers
  // and the rest from S. (The receivers' emission reaches them by next-event estimation, in
  // emitter_irradiance, never through G.)
  std::vector<glm::vec3> x(nr), h(nr), next(nr);
  for (uint32_t s = 0; s < nr; ++s) {
    x[s] = direct[s] + r.emitter_irradiance[s] + r.sky[s] * sky_irradiance;
    h[s] = x[s] + indirect[r.patch[s]];
  }
  const float inv = 1.0f / float(std::max(1u, r.rays));
  for (uint32_t bounce = 0; bounce < std::max(1u, r.bounces); ++bounce) {
    for (uint32_t s = 0; s < nr; ++s) h[s] *= r.albedo[s];  // now B
    r.with_rows([&](const auto& receiver) {
      tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nr, 256), [&](const tbb::blocked_range<uint32_t>& range) {
        for (uint32_t i = range.begin(); i != range.end(); ++i) {
          glm::vec3 sum(0.0f);
          for (uint32_t k = r.row_begin[i]; k < r.row_begin[i + 1]; ++k) sum += float(r.row_count[k]) * h[receiver[k]];
          next[i] = x[i] + inv * sum;
        }
      });
    });
    std::swap(h, next);
  }
  // What the pixels take from the receivers: all but the lights' direct light (per pixel).
  for (uint32_t i = 0; i < nr; ++i) out[i] = h[i] - direct[i];
  return out;
}

LookupWeights transfer_at(const Receivers& receivers, uint32_t triangle, glm::vec3 p, glm::vec3 n) {
  shading::Shading s = shading::over(receivers);
  const shading::Shading::LookupWeights w = s.transfer_weights_at(triangle, p, glm::normalize(n));
  LookupWeights out;
  out.count = w.count;
  for (uint32_t k = 0; k < 8; ++k) out.receiver[k] = w.receiver[k], out.weight[k] = w.weight[k];
  return out;
}

uint32_t gather_strata(uint32_t count) { return std::max(1u, uint32_t(std::sqrt(double(count)))); }

size_t GatherPaths::bound(size_t points, uint32_t count, bool with_points) {
  // As bytes() counts them: per hit the receiver (4) and with points the triangle (4) and the point
  // (12); per point fixed (12), inverse distance (4) and begin (4); per block its record and
  // begin's last entry.
  const size_t s = gather_strata(count), blocks = (points + kBlock - 1) / kBlock;
  return points * (s * s * (with_points ? 20 : 4) + 20) + blocks * (sizeof(Block) + 4);
}

size_t GatherPaths::size() const {
  size_t n = 0;
  for (const Block& b : blocks) n += b.fixed.size();
  return n;
}

size_t GatherPaths::bytes() const {
  size_t n = blocks.capacity() * sizeof(Block);
  for (const Block& b : blocks)
    n += b.fixed.capacity() * sizeof(glm::vec3) + b.inverse_distance.capacity() * sizeof(float) + b.begin.capacity() * sizeof(uint32_t) +
         b.receiver.capacity() * sizeof(uint32_t) + b.triangle.capacity() * sizeof(uint32_t) + b.point.capacity() * sizeof(glm::vec3);
  return n;
}

namespace {
// gather_paths for points [i0, i1): their rays, traced, into one block (its per-point arrays from i0).
void trace_gather(const Receivers& receivers, const RayScene& rays, std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                  const GatherOptions& o, size_t i0, size_t i1, GatherPaths::Block& out) {
  const uint32_t s = gather_strata(o.count), per_point = s * s;
  const float eps = rays.epsilon();
  const glm::vec3 escaped = float(M_PI) * o.sky;
  const Emitters* emitters = o.emitters && !o.emitters->empty() && o.emitter_rays > 0 ? o.emitters : nullptr;
  const float n_bsdf = float(per_point), n_light = emitters ? float(o.emitter_rays) : 0.0f;
  out.fixed.assign(i1 - i0, glm::vec3(0.0f));
  out.inverse_distance.assign(i1 - i0, 0.0f);
  out.begin.assign(1, 0);
  std::vector<Ray> r((i1 - i0) * per_point);
  std::vector<float> cosine(r.size());
  for (size_t i = i0; i != i1; ++i) {
    const glm::uvec3 bits = glm::floatBitsToUint(points[i]);
    Rng rng(0x7069786761746865ull ^ bits.x, (uint64_t(bits.y) << 32) ^ bits.z);
    glm::vec3 tx, ty;
    basis(normals[i], tx, ty);
    for (uint32_t a = 0; a < s; ++a)
      for (uint32_t c = 0; c < s; ++c) {
        const float u = 2.0f * (float(a) + rng.uniform()) / float(s) - 1.0f, v = 2.0f * (float(c) + rng.uniform()) / float(s) - 1.0f;
        float rad = 0.0f, phi = 0.0f;
        if (std::abs(u) > std::abs(v)) rad = u, phi = 0.78539816f * (v / u);
        else if (v != 0.0f) rad = v, phi = 1.57079633f - 0.78539816f * (u / v);
        const float x = rad * std::cos(phi), y = rad * std::sin(phi), z = std::sqrt(std::max(0.0f, 1.0f - x * x - y * y));
        const size_t at = (i - i0) * per_point + a * s + c;
        r[at] = Ray{points[i], x * tx + y * ty + z * normals[i], eps, 1e30f};
        cosine[at] = z;
      }
  }
  std::vector<Hit> h(r.size());
  rays.intersect(r, h);
  shading::Shading lookup = shading::over(receivers);
  const float near = o.lights_near * receivers.grid.cell;  // (INFINITY: every hit)
  assert(receivers.size() < GatherPaths::kFar);
  for (size_t k = 0; k < r.size(); ++k) {
    const size_t i = k / per_point;
    if (k > 0 && k % per_point == 0) out.begin.push_back(uint32_t(out.receiver.size()));
    if (h[k].triangle == UINT32_MAX) {
      out.fixed[i] += escaped;
      continue;
    }
    out.inverse_distance[i] += 1.0f / std::max(h[k].t, eps);
    if (!h[k].front) continue;  // the back of a surface absorbs, as in the receivers' rows
    const uint32_t t = h[k].triangle;
    if (emitters && emitters->triangle_pdf[t] > 0.0f)  // pi L per cosine-weighted ray, against the next-event samples below
      out.fixed[i] += o.scene->materials[o.scene->triangle_material[t]].emission * float(M_PI) *
                      emitter_ray_weight(*o.scene, *emitters, t, r[k].dir, h[k].t, cosine[k], n_bsdf, n_light);
    const glm::vec3 q = r[k].origin + h[k].t * r[k].dir;
    const uint32_t j = lookup.receiver_at(t, q);
    if (j == UINT32_MAX) continue;
    // (Marked, not moved: the hits keep the rays' order, so their sums are the same with the
    // points or without, with the marks read or not.)
    out.receiver.push_back(o.keep_points && h[k].t > near ? j | GatherPaths::kFar : j);
    if (o.keep_points) out.triangle.push_back(t), out.point.push_back(q);
  }
  out.begin.push_back(uint32_t(out.receiver.size()));
  // The emitters' next-event samples, each already divided by the ray count (the gather rays' sum
  // is divided by per_point in gather_light, so these are scaled up by it first).
  if (emitters) {
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint32_t> owner;
    for (size_t i = i0; i != i1; ++i) {
      const glm::uvec3 bits = glm::floatBitsToUint(points[i]);
      Rng rng(0x6e65657069786c00ull ^ bits.x, (uint64_t(bits.y) << 32) ^ bits.z);
      for (uint32_t k = 0; k < o.emitter_rays; ++k) {
        Ray ray;
        glm::vec3 v;
        if (!emitter_sample(*o.scene, *emitters, points[i], normals[i], k, o.emitter_rays, n_bsdf, eps, rng, ray, v)) continue;
        shadow.push_back(ray), value.push_back(v * (n_bsdf / n_light)), owner.push_back(uint32_t(i - i0));
      }
    }
    std::vector<uint8_t> visible(shadow.size());
    rays.occluded(shadow, visible);
    for (size_t q = 0; q < shadow.size(); ++q)
      if (visible[q]) out.fixed[owner[q]] += value[q];
  }
  for (float& d : out.inverse_distance) d /= float(per_point);
}

// gather_light for one block's points: the receivers' radiosity at the hits and the lights' direct
// light there, into irradiance[0 .. the block's points).
void light_gather(const GatherPaths::Block& block, uint32_t per_point, const Receivers& receivers, std::span<const glm::vec3> radiosity,
                  const RayScene& rays, const GatherOptions& o, glm::vec3* irradiance) {
  const float eps = rays.epsilon();
  std::vector<Ray> shadow;
  std::vector<glm::vec3> value;
  std::vector<uint32_t> owner;
  const size_t lights = o.lights.size();
  const bool states = !o.light_state.empty();
  assert(!states || o.light_state.size() == receivers.size() * lights);
  for (size_t i = 0; i < block.fixed.size(); ++i) {
    glm::vec3 e = block.fixed[i];
    for (uint32_t k = block.begin[i]; k < block.begin[i + 1]; ++k) {
      const uint32_t j = block.receiver[k] & ~GatherPaths::kFar;
      e += radiosity[j];
      // The lights' direct light at the hit itself, reflected by its receiver: a shadow ray each,
      // or beyond lights_near, where the receiver's sample points agree, theirs.
      if (o.lights.empty()) continue;
      const bool near = !(block.receiver[k] & GatherPaths::kFar);
      const uint32_t t = block.triangle[k];
      const glm::vec3 ng = o.triangle_normals.empty() ? glm::normalize(o.scene->cross(t)) : o.triangle_normals[t];
      for (size_t l = 0; l < lights; ++l) {
        const uint8_t seen = near || !states ? kLightSeen | kLightHidden : o.light_state[j * lights + l];  // (both: a ray)
        if (seen == kLightHidden) continue;
        Ray ray;
        const glm::vec3 irr = light_irradiance(o.lights[l], block.point[k], ng, eps, &ray);
        if (irr == glm::vec3(0.0f)) continue;
        if (seen == kLightSeen) e += receivers.albedo[j] * irr;
        else shadow.push_back(ray), value.push_back(receivers.albedo[j] * irr), owner.push_back(uint32_t(i));
      }
    }
    irradiance[i] = e;
  }
  std::vector<uint8_t> visible(shadow.size());
  rays.occluded(shadow, visible);
  for (size_t q = 0; q < shadow.size(); ++q)
    if (visible[q]) irradiance[owner[q]] += value[q];
  for (size_t i = 0; i < block.fixed.size(); ++i) irradiance[i] /= float(per_point);
}
}  // namespace

GatherPaths gather_paths(const Receivers& receivers, const RayScene& rays, std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                         const GatherOptions& o) {
  assert(!o.emitters || o.scene);
  assert(points.size() == normals.size());
  GatherPaths out;
  out.per_point = gather_strata(o.count) * gather_strata(o.count);
  out.points = o.keep_points;
  const size_t blocks = (points.size() + GatherPaths::kBlock - 1) / GatherPaths::kBlock;
  out.blocks.resize(blocks);
  const bool none = receivers.size() == 0;  // nothing to gather: every point 0
  tbb::parallel_for(size_t(0), blocks, [&](size_t b) {
    const size_t i0 = b * GatherPaths::kBlock, i1 = std::min(points.size(), i0 + GatherPaths::kBlock);
    GatherPaths::Block& block = out.blocks[b];
    if (none) {
      block.fixed.assign(i1 - i0, glm::vec3(0.0f)), block.inverse_distance.assign(i1 - i0, 0.0f), block.begin.assign(i1 - i0 + 1, 0);
      return;
    }
    trace_gather(receivers, rays, points, normals, o, i0, i1, block);
    block.begin.shrink_to_fit(), block.receiver.shrink_to_fit(), block.triangle.shrink_to_fit(), block.point.shrink_to_fit();
  });
  return out;
}

Gathered gather_light(const GatherPaths& paths, const Receivers& receivers, std::span<const glm::vec3> radiosity, const RayScene& rays,
                      const GatherOptions& o) {
  assert(o.lights.empty() || o.scene);
  assert(radiosity.size() == receivers.size());
  if (!o.lights.empty() && !paths.points) throw std::logic_error("gather_light: lights along paths kept without their hit points");
  Gathered out;
  const size_t n = paths.size();
  out.irradiance.assign(n, glm::vec3(0.0f));
  out.inverse_distance.assign(n, 0.0f);
  tbb::parallel_for(size_t(0), paths.blocks.size(), [&](size_t b) {
    const GatherPaths::Block& block = paths.blocks[b];
    const size_t i0 = b * GatherPaths::kBlock;
    std::copy(block.inverse_distance.begin(), block.inverse_distance.end(), out.inverse_distance.begin() + std::ptrdiff_t(i0));
    if (receivers.size() > 0) light_gather(block, paths.per_point, receivers, radiosity, rays, o, &out.irradiance[i0]);
  });
  return out;
}

Gathered gather_at(const Receivers& receivers, std::span<const glm::vec3> radiosity, const RayScene& rays, std::span<const glm::vec3> points,
                   std::span<const glm::vec3> normals, const GatherOptions& o) {
  assert((o.lights.empty() && !o.emitters) || o.scene);
  assert(points.size() == normals.size() && radiosity.size() == receivers.size());
  Gathered out;
  out.irradiance.assign(points.size(), glm::vec3(0.0f));
  out.inverse_distance.assign(points.size(), 0.0f);
  if (points.empty() || receivers.size() == 0) return out;  // no receivers: nothing to gather
  // Range by range (TBB's, from 32 points up), the paths of each kept only while its light is taken:
  // gather_light's sums exactly (the same code per point), without holding every point's hits.
  GatherOptions traced = o;
  traced.keep_points = !o.lights.empty();  // what this frame's lights need, and no more
  const uint32_t per_point = gather_strata(o.count) * gather_strata(o.count);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 32), [&](const tbb::blocked_range<size_t>& range) {
    GatherPaths::Block part;
    trace_gather(receivers, rays, points, normals, traced, range.begin(), range.end(), part);
    light_gather(part, per_point, receivers, radiosity, rays, o, &out.irradiance[range.begin()]);
    std::copy(part.inverse_distance.begin(), part.inverse_distance.end(), out.inverse_distance.begin() + std::ptrdiff_t(range.begin()));
  });
  return out;
}

LookupTable lookup_table(const Receivers& r) {
  LookupTable t;
  const PieceTable& p = r.pieces;
  t.grid = r.grid;
  t.cos_max = r.cos_max;
  t.triangles = uint32_t(p.begin.size() - 1);
  t.receivers = uint32_t(r.size());
  std::vector<uint32_t>& u = t.u;
  u.insert(u.end(), p.begin.begin(), p.begin.end());
  t.off_entry = uint32_t(u.size());
  for (size_t e = 0; e < p.entries(); ++e) u.insert(u.end(), {p.voxel[e], p.element[e], p.cut[e]});
  t.off_cut = uint32_t(u.size());
  for (size_t c = 0; c < p.cut_first.size(); ++c) u.insert(u.end(), {p.cut_first[c], p.cut_count[c], p.cut_sides[c]});
  t.off_voxel = uint32_t(u.size());
  u.insert(u.end(), r.voxel.begin(), r.voxel.end());
  t.off_nb_begin = uint32_t(u.size());
  u.insert(u.end(), r.neighbour_begin.begin(), r.neighbour_begin.end());
  t.off_nb = uint32_t(u.size());
  u.insert(u.end(), r.neighbour.begin(), r.neighbour.end());
  t.off_plane = 0;
  t.f.assign(p.cut_plane.begin(), p.cut_plane.end());
  t.off_element = uint32_t(t.f.size());
  for (size_t i = 0; i < r.size(); ++i) {
    t.f.push_back(glm::vec4(r.center[i], 0.0f));
    t.f.push_back(glm::vec4(r.normal[i], 0.0f));
  }
  return t;
}

}  // namespace radiosity
