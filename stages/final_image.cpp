// final_image.cpp - the final image on the CPU (paper 3.2, the last runtime step): Embree primary
// rays, the lights' direct light with shadow rays, the transfer lookup of gl/shading.glsl and
// mipmapped textures, all cores. The GL final pass (gl/passes.cpp, Runtime::render) draws the same
// image; on a software rasteriser (llvmpipe) this one is several times faster.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "gl/shading.hpp"
#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "stages/receivers.hpp"
#include "stages/final_image.hpp"

namespace radiosity {

namespace {

// A pixel's samples on one triangle, for the per-pixel gather (FinalImage::render): the pixel, the
// samples' mean point and the triangle's normal, and what its irradiance adds to the pixel's
// colour per unit (the sum over the samples of their share of the pixel x albedo / pi).
struct GatherSite {
  uint32_t pixel;
  glm::vec3 point, normal, factor;
};

// A batch of the image's samples (a tile's, or the refined pixels') with all that does not depend
// on the lights: per sample its colour without light (emission; the sky; 0 on a back face), albedo,
// point and shading normal, its pixel and share of it, and its group; per group (a pixel's samples
// on one triangle, or one sample alone without options.adaptive) the triangle, the samples' mean
// point, the transfer lookup's weights there and which light they take, and the gather sites.
struct Samples {
  struct Group {
    uint32_t first, end;  // its samples lie in [first, end): those whose group is this one
    uint32_t triangle;
    glm::vec3 mean;
    uint32_t weights;     // its lookup weights: [weights, the next group's)
    bool own_gather;      // the lookup carries gather_base (the pixel gathers its own first bounce)
  };
  std::vector<uint32_t> pixel_begin;  // per pixel of the batch: its first sample
  std::vector<uint32_t> pixel;        // per sample: its image pixel
  std::vector<float> share;           // per sample: its share of its pixel
  std::vector<glm::vec3> base, albedo, point, shading_normal;
  std::vector<uint32_t> group;  // per sample; UINT32_MAX where no light reaches it (the sky, a back face)
  std::vector<Group> groups;
  std::vector<uint32_t> receiver;  // the groups' lookup weights
  std::vector<float> weight;
  std::vector<GatherSite> sites;
  size_t bytes() const {
    return (pixel_begin.capacity() + pixel.capacity() + group.capacity() + receiver.capacity()) * sizeof(uint32_t) +
           (share.capacity() + weight.capacity()) * sizeof(float) +
           (base.capacity() + albedo.capacity() + point.capacity() + shading_normal.capacity()) * sizeof(glm::vec3) +
           groups.capacity() * sizeof(Group) + sites.capacity() * sizeof(GatherSite);
  }
};

}  // namespace

// The first pass's samples of one view, tile by tile, and per pixel the samples per axis it took.
struct ViewSurface {
  std::vector<Samples> tiles;
  std::vector<uint8_t> taken;
};

size_t ViewCache::surface_bytes() const {
  if (!surface) return 0;
  size_t n = sizeof(ViewSurface) + surface->taken.capacity();
  for (const Samples& t : surface->tiles) n += sizeof(Samples) + t.bytes();
  return n;
}

FinalImage::FinalImage(const Scene& scene, const RayScene& rays) : scene_(scene), rays_(rays), emitters_(find_emitters(scene)) {
  for (const Texture& t : scene.textures) textures_.push_back(make_mip_texture(t));
  normal_.resize(scene.triangle_count());
  corner_normal_.resize(scene.triangle_count() * 3);
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    normal_[t] = glm::normalize(scene.cross(t));
    for (int k = 0; k < 3; ++k) corner_normal_[3 * t + k] = scene.corner_normal(t, k);
  }
  // Triangles whose shading normals are their face normal (no normals in the file, or flat ones).
  flat_.assign(scene.triangle_count(), 1);
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    for (int k = 0; k < 3; ++k) flat_[t] &= glm::dot(corner_normal_[3 * t + k], normal_[t]) >= 0.99999f;
  // Per textured triangle, the gradients of u and v across its plane (uv units per unit of length):
  // du = dot(gu, d) for a step d in the plane. From the edges e1, e2 and their uv steps t1, t2: a
  // step d = alpha e1 + beta e2 has (alpha, beta) = G^-1 (d . e1, d . e2), G the edges' Gram matrix,
  // and uv step alpha t1 + beta t2. They turn a sample's footprint on the surface into one in the
  // texture (sample_footprint).
  uv_gradient_.assign(scene.triangle_count(), {glm::vec3(0.0f), glm::vec3(0.0f)});
  if (scene.texcoords.empty()) return;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const Material& m = scene.materials[scene.triangle_material[t]];
    if (m.albedo_texture < 0) continue;
    // In double: for a sliver the Gram determinant is a small difference of large products.
    const glm::dvec3 e1 = glm::dvec3(scene.vertex(t, 1)) - glm::dvec3(scene.vertex(t, 0));
    const glm::dvec3 e2 = glm::dvec3(scene.vertex(t, 2)) - glm::dvec3(scene.vertex(t, 0));
    const glm::dvec2 t1 = glm::dvec2(scene.texcoord(t, 1)) - glm::dvec2(scene.texcoord(t, 0));
    const glm::dvec2 t2 = glm::dvec2(scene.texcoord(t, 2)) - glm::dvec2(scene.texcoord(t, 0));
    const double g11 = glm::dot(e1, e1), g12 = glm::dot(e1, e2), g22 = glm::dot(e2, e2), det = g11 * g22 - g12 * g12;
    if (!(det > 1e-12 * g11 * g22)) continue;  // degenerate: no gradient, the sharpest level
    const double i11 = g22 / det, i12 = -g12 / det, i22 = g11 / det;  // G^-1, symmetric
    const glm::vec3 gu((t1.x * i11 + t2.x * i12) * e1 + (t1.x * i12 + t2.x * i22) * e2);
    const glm::vec3 gv((t1.y * i11 + t2.y * i12) * e1 + (t1.y * i12 + t2.y * i22) * e2);
    if (std::isfinite(glm::dot(gu, gu) + glm::dot(gv, gv))) uv_gradient_[t] = {gu, gv};
  }
}

std::vector<float> FinalImage::render(const Receivers* receivers, std::span<const glm::vec3> receiver_light, std::span<const Light> lights,
                                      const Camera& camera, int width, int height, const ImageOptions& options) const {
  assert(width > 0 && height > 0);
  assert(!receivers || receiver_light.size() == receivers->size());
  const Scene& scene = scene_;
  const int ss = std::clamp(options.supersample, 1, 8);
  const float aspect = camera.aspect > 0.0f ? camera.aspect : float(width) / float(height);
  const PixelRays cam(camera.eye, camera.target, camera.up, camera.yfov, aspect, width, height);
  // One sample's angular size: the footprint that picks the texture level, as GL's derivatives of
  // the image rendered at ss times the size do.
  const float sample_angle = 2.0f * std::tan(0.5f * camera.yfov) / float(height * ss);
  const float eps = rays_.epsilon();
  std::vector<float> image(size_t(width) * height * 3, 0.0f);
  std::vector<PreparedLight> prepared;
  for (const Light& l : lights) prepared.push_back(prepare_light(l));
  // The transfer lookup of gl/shading.glsl, with the receivers' voxel coordinates at hand.
  shading::Shading lookup;
  assert(options.gather == 0 || (receivers && options.gather_radiosity.size() == receivers->size() &&
                                 options.gather_base.size() == receivers->size()));
  std::vector<glm::ivec3> cells;
  if (receivers) {
    lookup = shading::over(*receivers);
    cells.resize(receivers->size());
    for (size_t i = 0; i < cells.size(); ++i) cells[i] = receivers->grid.coords(receivers->voxel[i]);
    lookup.cells = cells.data();
  }
  // Per sample (samples [pixel_begin[k], pixel_begin[k+1]) make the k-th pixel of the batch, each
  // covering footprint[] samples of the ss x ss grid along an axis): its colour, emission + albedo /
  // pi x irradiance. Per pixel and triangle one transfer lookup at the mean of its samples there (the
  // receivers' light varies over a receiver's cell, not within a pixel); with shared_shadow also one
  // shadow ray per light there (each sample keeping its own cosine and light: what it would get to
  // second order in the pixel's size; a shadow edge inside the pixel is what it cannot split, and
  // the refinement below shades such pixels with a shadow ray per sample). Without options.adaptive
  // every sample is a group of its own: the GL pass's lookups exactly.
  // With the per-pixel gather (options.gather) the lookup carries gather_base alone, and each group
  // (a pixel's samples on one triangle) becomes a GatherSite: its image pixel, its point and
  // normal, and what its gathered irradiance adds to the pixel, the sum over its samples of their
  // share of the pixel x albedo / pi. The sites are resolved after the pass (resolve below).
  const bool gather = receivers && options.gather > 0 && !options.gather_radiosity.empty();
  // What does not depend on the lights (kept between relit frames, ViewCache::surface).
  auto surface = [&](const std::vector<Ray>& primary, const std::vector<Hit>& hit, const std::vector<uint32_t>& pixel_begin,
                     const std::vector<float>& footprint, const std::vector<uint32_t>& sample_pixel, const std::vector<float>& sample_share) {
    Samples out;
    out.pixel_begin = pixel_begin, out.pixel = sample_pixel, out.share = sample_share;
    out.base.assign(primary.size(), glm::vec3(0.0f)), out.albedo.assign(primary.size(), glm::vec3(0.0f));
    out.point.resize(primary.size()), out.shading_normal.resize(primary.size());
    out.group.assign(primary.size(), UINT32_MAX);
    for (size_t k = 0; k < primary.size(); ++k) {
      const Hit& h = hit[k];
      if (h.triangle == UINT32_MAX) {
        out.base[k] = options.sky;
        continue;
      }
      if (!h.front) continue;  // one-sided surfaces: a back face is black (a double-sided one's twin is hit instead)
      const uint32_t t = h.triangle;
      const Material& m = scene.materials[scene.triangle_material[t]];
      const glm::vec3 a = scene.vertex(t, 0);
      const glm::vec3 p = a + h.u * (scene.vertex(t, 1) - a) + h.v * (scene.vertex(t, 2) - a);
      const glm::vec3 ng = normal_[t];
      glm::vec3 ns = ng;
      if (!scene.normals.empty()) {
        const glm::vec3 n = (1.0f - h.u - h.v) * corner_normal_[3 * t] + h.u * corner_normal_[3 * t + 1] + h.v * corner_normal_[3 * t + 2];
        const float len = glm::length(n);
        if (len > 0.0f) ns = n / len;  // Scene::shading_normal, with the corners at hand
      }
      if (m.albedo_texture >= 0 && !scene.texcoords.empty()) {
        // The sample's footprint on the surface: its width d across the ray, and d / cos along the
        // ray's projection on the plane; in the texture through the triangle's uv gradients, an
        // area filter over it (sample_footprint), as the converged image averages the texture over
        // the pixel. A lone level from the longer axis (GL's isotropic mipmaps) blurs a floor seen
        // at a grazing angle across the view.
        const glm::vec3 dir = primary[k].dir;
        const float cosine = std::max(std::abs(glm::dot(dir, ng)), 1e-3f);
        const float d = footprint[k] * sample_angle * h.t;
        glm::vec3 along = dir - glm::dot(dir, ng) * ng;
        const float len = glm::length(along);
        along = len > 1e-6f ? along / len : glm::normalize(scene.vertex(t, 1) - a);  // head-on: any direction in the plane
        const glm::vec3 across = glm::cross(ng, along);
        const auto& [gu, gv] = uv_gradient_[t];
        const glm::vec2 axis_along = glm::vec2(glm::dot(gu, along), glm::dot(gv, along)) * (d / cosine);
        const glm::vec2 axis_across = glm::vec2(glm::dot(gu, across), glm::dot(gv, across)) * d;
        out.albedo[k] = glm::min(m.albedo_factor * glm::vec3(sample_footprint(textures_[size_t(m.albedo_texture)], scene.uv_at(t, h.u, h.v),
                                                                              axis_along, axis_across)),
                                 glm::vec3(1.0f));
      } else {
        out.albedo[k] = m.albedo;
      }
      out.base[k] = m.emission;
      out.point[k] = p;
      out.shading_normal[k] = ns;
    }
    for (size_t px = 0; px + 1 < pixel_begin.size(); ++px) {
      const uint32_t first = pixel_begin[px], end = pixel_begin[px + 1];
      assert(end - first <= 64);  // at most an 8 x 8 grid
      for (uint32_t a = first; a < end; ++a) {
        const Hit& h = hit[a];
        if (out.group[a] != UINT32_MAX || h.triangle == UINT32_MAX || !h.front) continue;
        const uint32_t t = h.triangle, g = uint32_t(out.groups.size());
        glm::vec3 mean(0.0f);
        int count = 0;
        for (uint32_t b = a; b < end; ++b)
          if ((options.adaptive || b == a) && hit[b].triangle == t && hit[b].front) mean += out.point[b], ++count, out.group[b] = g;
        mean /= float(count);
        Samples::Group group{a, end, t, mean, uint32_t(out.receiver.size()), false};
        if (receivers) {
          shading::Shading sh = lookup;
          const shading::Shading::LookupWeights w = sh.transfer_weights_at(t, mean, normal_[t]);
          group.own_gather = gather && w.count > 0;
          if (!(group.own_gather && options.gather_emitter_rays > 0))  // (the site's own next-event light instead)
            for (uint32_t q = 0; q < w.count; ++q) out.receiver.push_back(w.receiver[q]), out.weight.push_back(w.weight[q]);
          GatherSite site{sample_pixel[a], mean, normal_[t], glm::vec3(0.0f)};
          for (uint32_t b = a; b < end; ++b)
            if (out.group[b] == g) site.factor += sample_share[b] * float(M_1_PI) * out.albedo[b];
          if (group.own_gather) out.sites.push_back(site);
        }
        out.groups.push_back(group);
      }
    }
    return out;
  };
  // Per sample its colour under this frame's lights: the lookup's light per group, and per light a
  // shadow ray per group (shared_shadow) or per sample.
  auto light = [&](const Samples& s, bool shared_shadow) {
    std::vector<glm::vec3> irradiance(s.base.size(), glm::vec3(0.0f));
    std::vector<Ray> shadow;
    struct Pending {
      uint32_t ray, sample;
      glm::vec3 value;
    };
    std::vector<Pending> pending;
    for (size_t g = 0; g < s.groups.size(); ++g) {
      const Samples::Group& group = s.groups[g];
      const uint32_t weights_end = g + 1 < s.groups.size() ? s.groups[g + 1].weights : uint32_t(s.receiver.size());
      if (group.weights < weights_end) {
        const std::span<const glm::vec3> from = group.own_gather ? options.gather_base : receiver_light;
        glm::vec3 e(0.0f);
        for (uint32_t q = group.weights; q < weights_end; ++q) e += s.weight[q] * from[s.receiver[q]];
        for (uint32_t b = group.first; b < group.end; ++b)
          if (s.group[b] == g) irradiance[b] += e;
      }
      const uint32_t t = group.triangle;
      for (const PreparedLight& l : prepared) {
        uint32_t index = 0;
        if (shared_shadow) {
          Ray ray;
          if (light_irradiance(l, group.mean, normal_[t], eps, &ray) == glm::vec3(0.0f)) continue;  // behind the geometric surface
          index = uint32_t(shadow.size());
          shadow.push_back(ray);
        }
        for (uint32_t b = group.first; b < group.end; ++b) {
          if (s.group[b] != g) continue;
          Ray own;
          const glm::vec3 e = surface_light(l, s.point[b], s.shading_normal[b], normal_[t], eps, &own);
          if (e == glm::vec3(0.0f)) continue;
          if (!shared_shadow) index = uint32_t(shadow.size()), shadow.push_back(own);
          pending.push_back({index, b, e});
        }
      }
    }
    std::vector<uint8_t> visible(shadow.size());
    rays_.occluded(shadow, visible, /*coherent=*/true);  // a tile's rays towards each light
    for (const Pending& q : pending)
      if (visible[q.ray]) irradiance[q.sample] += q.value;
    std::vector<glm::vec3> color(s.base.size());
    for (size_t k = 0; k < color.size(); ++k) color[k] = s.base[k] + s.albedo[k] * float(M_1_PI) * irradiance[k];
    return color;
  };
  auto make_ray = [&](float u, float v, Ray& r) {  // field by field: a whole Ray through a temporary stalls on its store
    r.origin = camera.eye;
    r.dir = cam.dir(u, v);
    r.tnear = 0.0f;
    r.tfar = 1e30f;
  };
  auto luminance = [](const glm::vec3& c) { return (c.r + c.g + c.b) / 3.0f; };
  // What this view keeps between relit frames (ViewCache): another view's is dropped, and paths
  // kept without the points this frame's lights are tested at are traced anew.
  const int k = std::max(1, int(options.gather_spacing));
  const int window = std::max(1, int(options.gather_window));
  const bool at_hits = options.gather_lights && !prepared.empty();
  ViewCache* const view_cache = options.view_cache;
  if (view_cache) {
    std::vector<float> v;
    for (const glm::vec3& x : {camera.eye, camera.target, camera.up, options.sky}) v.insert(v.end(), {x.x, x.y, x.z});
    v.insert(v.end(), {camera.yfov, aspect, float(width), float(height), float(ss), float(options.adaptive), float(gather), float(options.gather), float(k),
                       options.gather_radius, float(window), float(options.gather_emitter_rays), options.gather_lights_near,
                       receivers ? float(receivers->size()) : -1.0f});
    std::vector<uint32_t> view;
    for (float x : v) view.push_back(glm::floatBitsToUint(x));
    const uint64_t at = uint64_t(reinterpret_cast<uintptr_t>(receivers));
    view.insert(view.end(), {uint32_t(at), uint32_t(at >> 32)});
    if (view_cache->view != view) view_cache->clear(), view_cache->view = std::move(view);
    else if (view_cache->valid && at_hits && !view_cache->anchors.points) view_cache->clear_paths(false);
  }
  const ViewSurface* kept_surface = view_cache ? view_cache->surface.get() : nullptr;
  if (kept_surface) ++view_cache->surface_reused;
  constexpr int kTile = 16;
  const int tiles_x = (width + kTile - 1) / kTile, tiles_y = (height + kTile - 1) / kTile;
  // The surface made by this frame, to be kept (when the cache has none).
  std::vector<Samples> made(view_cache && !kept_surface && !view_cache->surface_over ? size_t(tiles_x) * tiles_y : 0);
  // Per pixel after the first pass: the samples per axis it took and its samples' luminance range.
  std::vector<uint8_t> taken = kept_surface ? kept_surface->taken : std::vector<uint8_t>(size_t(width) * height, 1);
  std::vector<float> lowest(size_t(width) * height, 0.0f), highest(size_t(width) * height, 0.0f);
  std::vector<std::vector<GatherSite>> tile_sites(size_t(tiles_x) * tiles_y);
  // The tile's samples: its pixels' centres and the edge pixels' grids, traced and shaded.
  auto tile_samples = [&](int tile) {
    const int x0 = (tile % tiles_x) * kTile, y0 = (tile / tiles_x) * kTile;
    const int x1 = std::min(width, x0 + kTile), y1 = std::min(height, y0 + kTile);
    // Pass 1: one ray through the centre of each pixel of the tile and of a one-pixel border.
    const int bx0 = std::max(0, x0 - 1), by0 = std::max(0, y0 - 1), bx1 = std::min(width, x1 + 1), by1 = std::min(height, y1 + 1);
    const int bw = bx1 - bx0;
    std::vector<Ray> centre(size_t(bw) * size_t(by1 - by0));
    for (int y = by0; y < by1; ++y)
      for (int x = bx0; x < bx1; ++x) make_ray(float(x) + 0.5f, float(y) + 0.5f, centre[size_t(y - by0) * bw + (x - bx0)]);
    std::vector<Hit> centre_hit(centre.size());
    rays_.intersect(centre, centre_hit, /*coherent=*/true);
    // A pixel whose four neighbours' centres lie on the same plane of the same material (or all see
    // the sky) is inside a surface: its one centre sample stands for the ss x ss grid (their mean,
    // to second order in the pixel's size, with the texture level of the whole pixel). Elsewhere (an
    // edge, a silhouette, a crease) it takes the whole grid.
    auto same_surface = [&](const Hit& a, const Hit& b, const Ray& ra, const Ray& rb) {
      const bool sa = a.triangle != UINT32_MAX, sb = b.triangle != UINT32_MAX;
      if (!sa || !sb) return sa == sb;
      if (!a.front || !b.front) return false;
      if (a.triangle == b.triangle) return true;
      if (scene.triangle_material[a.triangle] != scene.triangle_material[b.triangle] || !flat_[a.triangle] || !flat_[b.triangle]) return false;
      const glm::vec3 na = normal_[a.triangle];
      if (glm::dot(na, normal_[b.triangle]) < 0.99999f) return false;
      const glm::vec3 pa = ra.origin + a.t * ra.dir, pb = rb.origin + b.t * rb.dir;
      return std::abs(glm::dot(na, pb - pa)) <= 1e-4f * std::max(a.t, b.t);
    };
    std::vector<Ray> primary;
    std::vector<Hit> hit;
    std::vector<uint32_t> pixel_begin, pixel_of;  // per tile pixel: its first sample; per sample: its image pixel
    std::vector<float> footprint;                 // per sample: its size in samples of the ss x ss grid (ss, 1 or 1/2)
    std::vector<Ray> edge_rays;
    std::vector<size_t> edge_at;  // where each edge ray goes in `primary`
    for (int y = y0; y < y1; ++y)
      for (int x = x0; x < x1; ++x) {
        pixel_begin.push_back(uint32_t(primary.size()));
        const size_t c = size_t(y - by0) * bw + (x - bx0);
        bool inside = ss > 1 && options.adaptive;
        const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
        for (int k = 0; k < 4 && inside; ++k) {
          if (nx[k] < bx0 || nx[k] >= bx1 || ny[k] < by0 || ny[k] >= by1) continue;
          const size_t o = size_t(ny[k] - by0) * bw + (nx[k] - bx0);
          inside = same_surface(centre_hit[c], centre_hit[o], centre[c], centre[o]);
        }
        if (inside || ss == 1) {
          primary.push_back(centre[c]);
          hit.push_back(centre_hit[c]);
          pixel_of.push_back(uint32_t(y * width + x));
          footprint.push_back(float(ss));
          continue;
        }
        // The centres of an es x es grid over the pixel. Without options.adaptive es = ss: the GL
        // pass's samples. Adaptive, at an emitter's edge (the pixel's or a neighbour's centre on an
        // emissive surface): twice as fine. An emitter's rim seen at a grazing angle covering under
        // a quarter of a pixel is otherwise missed by all four samples of a 2 x 2 grid while the
        // path tracer's jittered samples find it, and its radiance is many times any other pixel's
        // (on CornellBox-Sphere that was 15 points of block error). Other edges keep ss here, and
        // the refinement below takes the finer grid where the samples disagree.
        bool emitter_edge = false;
        if (options.adaptive)
          for (int k = -1; k < 4 && !emitter_edge; ++k) {
            const int qx = k < 0 ? x : nx[k], qy = k < 0 ? y : ny[k];
            if (qx < bx0 || qx >= bx1 || qy < by0 || qy >= by1) continue;
            const Hit& q = centre_hit[size_t(qy - by0) * bw + (qx - bx0)];
            emitter_edge = q.triangle != UINT32_MAX && scene.materials[scene.triangle_material[q.triangle]].emission != glm::vec3(0.0f);
          }
        const int es = emitter_edge ? std::min(2 * ss, 8) : ss;
        taken[size_t(y) * width + x] = uint8_t(es);
        for (int j = 0; j < es; ++j)
          for (int i = 0; i < es; ++i) {
            edge_at.push_back(primary.size());
            primary.emplace_back();
            make_ray(float(x) + (float(i) + 0.5f) / float(es), float(y) + (float(j) + 0.5f) / float(es), primary.back());
            edge_rays.push_back(primary.back());
            hit.emplace_back();
            pixel_of.push_back(uint32_t(y * width + x));
            footprint.push_back(float(ss) / float(es));
          }
      }
    pixel_begin.push_back(uint32_t(primary.size()));
    // Pass 2: the edge pixels' grids.
    std::vector<Hit> edge_hit(edge_rays.size());
    rays_.intersect(edge_rays, edge_hit, /*coherent=*/true);
    for (size_t k = 0; k < edge_at.size(); ++k) hit[edge_at[k]] = edge_hit[k];
    std::vector<float> share(primary.size());
    for (size_t k = 0; k < share.size(); ++k) share[k] = footprint[k] * footprint[k] / float(ss * ss);  // the sample's share of its pixel
    return surface(primary, hit, pixel_begin, footprint, pixel_of, share);
  };
  tbb::parallel_for(0, tiles_x * tiles_y, [&](int tile) {
    Samples fresh;
    if (!kept_surface) fresh = tile_samples(tile);
    const Samples& s = kept_surface ? kept_surface->tiles[size_t(tile)] : fresh;
    const std::vector<glm::vec3> color = light(s, /*shared_shadow=*/true);
    tile_sites[size_t(tile)] = s.sites;
    for (size_t px = 0; px + 1 < s.pixel_begin.size(); ++px) {
      const uint32_t pixel = s.pixel[s.pixel_begin[px]];
      float lo = INFINITY, hi = -INFINITY;
      for (uint32_t k = s.pixel_begin[px]; k < s.pixel_begin[px + 1]; ++k) {
        for (int ch = 0; ch < 3; ++ch) image[size_t(pixel) * 3 + ch] += s.share[k] * color[k][ch];
        lo = std::min(lo, luminance(color[k])), hi = std::max(hi, luminance(color[k]));
      }
      lowest[pixel] = lo, highest[pixel] = hi;
    }
    if (!made.empty()) made[size_t(tile)] = std::move(fresh);
  });
  // Kept for the next frame of this view, where it fits (before the gather's paths, whose bound
  // counts it).
  if (!made.empty()) {
    auto kept = std::make_shared<ViewSurface>(ViewSurface{std::move(made), taken});
    view_cache->surface = std::move(kept);
    if (view_cache->surface_bytes() > view_cache->limit) view_cache->surface = nullptr, view_cache->surface_over = true;
  }
  // The per-pixel gather (options.gather): rays from every k-th pixel's sites along each axis (the
  // anchors, k = options.gather_spacing), and every site (the anchors too) takes the anchors'
  // irradiance around it on its own plane, weighted by (1 - d / R) over those within R of it in the
  // scene, or its own rays where none is (an edge, a surface a few pixels wide). Irradiance caching
  // (Ward, Rubinstein and Clear 1988) in screen space: an anchor's light holds within a fraction
  // (options.gather_radius) of the harmonic mean distance to the surfaces its rays meet (the split
  // sphere: irradiance changes over the distance to what casts it), that radius kept between 1.5 k
  // and gather_window k pixels at the anchor's depth, as Tabellion and Lamorlette (2004) bound it in
  // screen space. So an open floor averages many anchors (their noise with it) and a crevice or a
  // wall's foot keeps its own, never across a crease or a silhouette.
  const float pixel_angle = 2.0f * std::tan(0.5f * camera.yfov) / float(height);  // a pixel's size at unit depth
  std::vector<uint32_t> anchor_begin;  // per grid pixel (gx, gy) = ((x - k / 2) / k, ...): its anchors
  std::vector<GatherSite> anchors;
  std::vector<glm::vec3> anchor_light;
  std::vector<float> anchor_radius;
  const int gw = (width + k - 1) / k, gh = (height + k - 1) / k;
  auto on_grid = [&](uint32_t pixel) { return int(pixel % uint32_t(width)) % k == k / 2 && int(pixel / uint32_t(width)) % k == k / 2; };
  // The gather's paths from the cache when it holds this view's (a relit frame), else traced
  // (and kept in the cache when it has room): the same light either way (gather_light).
  ViewCache* const cache = gather && view_cache && !view_cache->over ? view_cache : nullptr;
  const bool cached = cache && cache->valid;
  if (cached) ++cache->reused;
  // What the cache would hold with `more` points' paths kept beside those it has, every ray a hit:
  // paths that could pass the limit are not traced to be kept.
  auto kept_bound = [&](size_t more) {
    return cache->held() + GatherPaths::bound(more, options.gather, at_hits);
  };
  auto gather_sites = [&](const std::vector<GatherSite>& sites, std::vector<float>* inverse_distance, GatherPaths* kept) {
    std::vector<glm::vec3> points(sites.size()), normals(sites.size());
    for (size_t q = 0; q < sites.size(); ++q) points[q] = sites[q].point, normals[q] = sites[q].normal;
    GatherOptions go;
    go.count = options.gather, go.sky = options.sky, go.scene = &scene_, go.triangle_normals = normal_;
    if (at_hits) go.lights = prepared, go.light_state = options.gather_light_state;
    go.keep_points = at_hits;
    go.lights_near = options.gather_lights_near;
    if (options.gather_emitter_rays > 0) go.emitters = &emitters_, go.emitter_rays = options.gather_emitter_rays;
    Gathered g;
    if (cached && kept && kept->size() == sites.size()) {  // (always the same sites: the view is the same)
      g = gather_light(*kept, *receivers, options.gather_radiosity, rays_, go);
    } else if (kept && !cache->over && kept_bound(points.size()) <= cache->limit) {
      *kept = gather_paths(*receivers, rays_, points, normals, go);
      g = gather_light(*kept, *receivers, options.gather_radiosity, rays_, go);
    } else {
      if (kept) cache->over = true;  // (then this view's frames trace anew, as without a cache)
      g = gather_at(*receivers, options.gather_radiosity, rays_, points, normals, go);
    }
    if (inverse_distance) *inverse_distance = std::move(g.inverse_distance);
    return std::move(g.irradiance);
  };
  // Adds each site's gathered light to its pixel: interpolated from the anchors or its own.
  // `kept`: where the paths of the sites that take their own rays are kept (ViewCache::own), for
  // the first pass's sites; the refined pixels' (chosen by the frame's light) trace theirs anew.
  auto resolve = [&](const std::vector<GatherSite>& sites, GatherPaths* kept) {
    std::vector<glm::vec3> light(sites.size(), glm::vec3(0.0f));
    std::vector<uint8_t> alone(sites.size(), 0);
    tbb::parallel_for(size_t(0), sites.size(), [&](size_t q) {
      const GatherSite& site = sites[q];
      const int x = int(site.pixel % uint32_t(width)), y = int(site.pixel / uint32_t(width));
      const float depth = glm::length(site.point - camera.eye);
      const int gx0 = int(std::ceil(float(x - k / 2 - window * k) / float(k))), gx1 = int(std::floor(float(x - k / 2 + window * k) / float(k)));
      const int gy0 = int(std::ceil(float(y - k / 2 - window * k) / float(k))), gy1 = int(std::floor(float(y - k / 2 + window * k) / float(k)));
      glm::vec3 sum(0.0f);
      float total = 0.0f;
      for (int gy = std::max(gy0, 0); gy <= std::min(gy1, gh - 1); ++gy)
        for (int gx = std::max(gx0, 0); gx <= std::min(gx1, gw - 1); ++gx) {
          const size_t cell = size_t(gy) * gw + gx;
          for (uint32_t a = anchor_begin[cell]; a < anchor_begin[cell + 1]; ++a) {
            const GatherSite& an = anchors[a];
            // The same plane: normals within 25 degrees, the anchor within 1% of the depth of the
            // site's plane; and within the anchor's radius.
            const glm::vec3 d = an.point - site.point;
            if (glm::dot(an.normal, site.normal) < 0.9f || std::abs(glm::dot(d, site.normal)) > 0.01f * depth) continue;
            const float w = 1.0f - glm::length(d) / anchor_radius[a];
            if (w > 0.0f) sum += w * anchor_light[a], total += w;
          }
        }
      if (total > 0.0f) light[q] = sum / total;
      else alone[q] = 1;
    });
    std::vector<GatherSite> own;
    std::vector<size_t> own_at;
    for (size_t q = 0; q < sites.size(); ++q)
      if (alone[q]) own.push_back(sites[q]), own_at.push_back(q);
    const std::vector<glm::vec3> own_light = gather_sites(own, nullptr, kept);
    for (size_t q = 0; q < own.size(); ++q) light[own_at[q]] = own_light[q];
    for (size_t q = 0; q < sites.size(); ++q)
      for (int ch = 0; ch < 3; ++ch) image[size_t(sites[q].pixel) * 3 + ch] += sites[q].factor[ch] * light[q][ch];
  };
  // (Before the refinement, whose contrast test then sees the pixels' whole light; a pixel's
  // samples' range, lowest / highest, leaves out the gather, which adds about the same to each.)
  if (gather) {
    std::vector<GatherSite> sites;
    for (const std::vector<GatherSite>& t : tile_sites) sites.insert(sites.end(), t.begin(), t.end());
    tile_sites = {};
    // The anchors: the sites of the grid's pixels, by grid pixel (a stable sort keeps each pixel's
    // sites in their order).
    std::vector<uint32_t> count(size_t(gw) * gh + 1, 0);
    auto cell_of = [&](const GatherSite& q) { return size_t(int(q.pixel / uint32_t(width)) / k) * gw + int(q.pixel % uint32_t(width)) / k; };
    for (const GatherSite& q : sites)
      if (on_grid(q.pixel)) anchors.push_back(q);
    std::stable_sort(anchors.begin(), anchors.end(), [&](const GatherSite& a, const GatherSite& b) { return cell_of(a) < cell_of(b); });
    for (const GatherSite& q : anchors) count[cell_of(q) + 1]++;
    anchor_begin.assign(count.size(), 0);
    for (size_t c = 1; c < count.size(); ++c) anchor_begin[c] = anchor_begin[c - 1] + count[c];
    std::vector<float> inverse_distance;
    anchor_light = gather_sites(anchors, &inverse_distance, cache ? &cache->anchors : nullptr);
    anchor_radius.resize(anchors.size());
    for (size_t a = 0; a < anchors.size(); ++a) {
      const float footprint = pixel_angle * glm::length(anchors[a].point - camera.eye) * float(k);  // k pixels at its depth
      const float harmonic = inverse_distance[a] > 0.0f ? 1.0f / inverse_distance[a] : INFINITY;
      anchor_radius[a] = std::clamp(options.gather_radius * harmonic, 1.5f * footprint, std::max(1.5f, float(window)) * footprint);
    }
    resolve(sites, cache ? &cache->own : nullptr);
    // Kept for the next frame of this view, where they fit.
    if (cache && !cached) {
      if (!cache->over && cache->held() <= cache->limit) cache->valid = true;
      else cache->clear_paths(true);
    }
  }
  if (!options.adaptive || ss == 1) return image;
  // Refinement: a pixel whose samples, or whose value and a neighbour's, differ by more than twice
  // the image's RMS luminance (its brightest 1% clipped, so that a visible emitter does not set the
  // scale) is shaded again from (ss + 1)^2 points of the Hammersley set, with a shadow ray each.
  // These are the sub-pixel features a regular 2 x 2 grid aliases: a sunlit sliver between columns
  // that two of its four samples hit while it covers a tenth of the pixel, a shadow edge across a
  // pixel of one triangle. Contrast-driven adaptive sampling, as Mitchell (1987); the threshold and
  // the share of pixels it refines are measured in RESULTS.md ("The final image's refinement").
  const size_t pixels = size_t(width) * height;
  std::vector<float> value(pixels);
  for (size_t k = 0; k < pixels; ++k) value[k] = luminance(glm::vec3(image[3 * k], image[3 * k + 1], image[3 * k + 2]));
  std::vector<float> sorted = value;
  const size_t top = std::min(pixels - 1, size_t(0.99 * double(pixels)));
  std::nth_element(sorted.begin(), sorted.begin() + top, sorted.end());
  const float clip = sorted[top];
  double squares = 0.0;
  for (float v : value) squares += double(std::min(v, clip)) * std::min(v, clip);
  const float threshold = 2.0f * float(std::sqrt(squares / double(pixels)));
  const int fine = std::min(ss + 1, 8);  // (ss + 1)^2 points: 9 for the default 2 x 2
  std::vector<uint32_t> refine;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const size_t k = size_t(y) * width + x;
      if (taken[k] >= fine || !(threshold > 0.0f)) continue;  // (an emitter's edge has its 2 ss x 2 ss grid)
      bool differs = highest[k] - lowest[k] > threshold;
      const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
      for (int q = 0; q < 4 && !differs; ++q)
        if (nx[q] >= 0 && nx[q] < width && ny[q] >= 0 && ny[q] < height) differs = std::abs(value[size_t(ny[q]) * width + nx[q]] - value[k]) > threshold;
      if (differs) refine.push_back(uint32_t(k));
    }
  // The refined pixels' gather sites, by chunk of 64 refined pixels.
  std::vector<std::vector<GatherSite>> refined_sites((refine.size() + 63) / 64);
  tbb::parallel_for(size_t(0), refined_sites.size(), [&](size_t chunk) {
    const tbb::blocked_range<size_t> r(64 * chunk, std::min(refine.size(), 64 * chunk + 64));  // 64 refined pixels
    std::vector<Ray> primary;
    std::vector<uint32_t> pixel_begin, sample_pixel;
    std::vector<float> footprint, sample_share;
    for (size_t q = r.begin(); q != r.end(); ++q) {
      const int x = int(refine[q] % uint32_t(width)), y = int(refine[q] / uint32_t(width));
      pixel_begin.push_back(uint32_t(primary.size()));
      // The Hammersley set rather than a grid: its n points take n distinct columns and n distinct
      // rows, so a sliver along a column (Sponza's are vertical) is covered in steps of 1 / n of the
      // pixel, not 1 / sqrt(n).
      const uint32_t n = uint32_t(fine * fine);
      for (uint32_t j = 0; j < n; ++j) {
        primary.emplace_back();
        make_ray(float(x) + (float(j) + 0.5f) / float(n), float(y) + radical_inverse2(j) + 0.5f / float(n), primary.back());
        footprint.push_back(float(ss) / float(fine));
        sample_pixel.push_back(refine[q]), sample_share.push_back(1.0f / float(n));
      }
    }
    pixel_begin.push_back(uint32_t(primary.size()));
    std::vector<Hit> hit(primary.size());
    rays_.intersect(primary, hit, /*coherent=*/true);
    Samples samples = surface(primary, hit, pixel_begin, footprint, sample_pixel, sample_share);
    const std::vector<glm::vec3> color = light(samples, /*shared_shadow=*/false);
    refined_sites[chunk] = std::move(samples.sites);
    for (size_t q = r.begin(); q != r.end(); ++q) {
      glm::vec3 sum(0.0f);
      for (uint32_t k = pixel_begin[q - r.begin()]; k < pixel_begin[q - r.begin() + 1]; ++k) sum += color[k];
      const glm::vec3 mean = sum / float(fine * fine);
      for (int ch = 0; ch < 3; ++ch) image[size_t(refine[q]) * 3 + ch] = mean[ch];
    }
  });
  if (gather) {
    std::vector<GatherSite> sites;
    for (const std::vector<GatherSite>& t : refined_sites) sites.insert(sites.end(), t.begin(), t.end());
    resolve(sites, nullptr);
  }
  return image;
}

std::vector<glm::vec3> bake_corners(const Scene& scene, const Receivers& receivers, std::span<const glm::vec3> receiver_light,
                                    const RayScene& rays, std::span<const Light> lights) {
  std::vector<glm::vec3> corners(scene.triangle_count() * 3, glm::vec3(0.0f));
  const float eps = rays.epsilon();
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, uint32_t(scene.triangle_count()), 256), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint32_t> corner;
    std::vector<uint8_t> visible;
    std::vector<glm::vec3> e(3 * r.size());
    for (uint32_t t = r.begin(); t != r.end(); ++t) {
      const glm::vec3 ng = glm::normalize(scene.cross(t));
      const glm::vec3 centroid = (scene.vertex(t, 0) + scene.vertex(t, 1) + scene.vertex(t, 2)) / 3.0f;
      for (int k = 0; k < 3; ++k) {
        const glm::vec3 p = scene.vertex(t, k) + 1e-6f * (centroid - scene.vertex(t, k));
        const uint32_t at = 3 * (t - r.begin()) + uint32_t(k);
        e[at] = glm::vec3(0.0f);
        if (!receivers.center.empty()) {
          const LookupWeights w = transfer_at(receivers, t, p, ng);
          for (uint32_t q = 0; q < w.count; ++q) e[at] += w.weight[q] * receiver_light[w.receiver[q]];
        }
        for (const Light& l : lights) {
          Ray ray;
          const glm::vec3 irr = surface_light(l, p, scene.corner_normal(t, k), ng, eps, &ray);
          if (irr == glm::vec3(0.0f)) continue;
          shadow.push_back(ray), value.push_back(irr), corner.push_back(at);
        }
      }
    }
    visible.resize(shadow.size());
    rays.occluded(shadow, visible);
    for (size_t q = 0; q < shadow.size(); ++q)
      if (visible[q]) e[corner[q]] += value[q];
    for (uint32_t t = r.begin(); t != r.end(); ++t) {
      const Material& m = scene.materials[scene.triangle_material[t]];
      for (int k = 0; k < 3; ++k) corners[3 * t + k] = m.emission + m.albedo * float(M_1_PI) * e[3 * (t - r.begin()) + k];
    }
  });
  return corners;
}

}  // namespace radiosity
