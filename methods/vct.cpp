// vct.cpp - voxel cone tracing (Crassin, Neyret, Sainz, Green and Eisemann, "Interactive Indirect
// Illumination Using Voxel Cone Tracing", Pacific Graphics 2011), on the CPU: the scene voxelised
// once (surface samples with albedo and normal, each voxel's opacity from the area it holds), per
// frame the lights' direct light injected into the voxels and filtered into a mip pyramid whose
// coarser levels are anisotropic (six directions, the paper's sec. 4.2), then per pixel six diffuse
// cones marched through the levels, front to back; one indirect bounce.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cassert>
#include <cmath>

#include "radiosity.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "methods/table.hpp"
#include "formats/scene.hpp"
#include "stages/lights.hpp"
#include "methods/vct.hpp"

#include <chrono>

namespace radiosity {

namespace {

// The six cones (Crassin et al. sec. 5.2 use "a few" wide cones for the diffuse lobe): one along
// the normal and five around it at 60 degrees, each of 60 degrees aperture, so together they cover
// the hemisphere. Each cone's weight is its axis cosine times its solid angle, normalised to sum 1
// (so a uniform radiance L gives E = pi L): 1 / 3.5 along the normal, 0.5 / 3.5 for the others.
constexpr int kCones = 6;
constexpr float kConeHalfAngle = 0.5235988f;  // 30 degrees
constexpr float kConeWeight[kCones] = {1.0f / 3.5f, 0.5f / 3.5f, 0.5f / 3.5f, 0.5f / 3.5f, 0.5f / 3.5f, 0.5f / 3.5f};

// Where the cones start and how coarse they sample. A level-l lookup is trilinear over voxels of
// that level, so it reaches one of them (the cone's diameter at bias 0) around the point: the
// level of detail is biased by -1 so that the reach is the cone's radius, and the march starts 2
// level-0 cells off the surface (its own voxel's centre may lie half a cell off its plane, and the
// lookup reaches one more): a surface's own voxels neither light nor block its cones.
constexpr float kStartCells = 2.0f;
constexpr float kLodBias = -1.0f;

int level_size(const VctVolume& v, int level) { return std::max(1, v.size >> level); }

// How the levels hold light and matter (vct_inject): level 0 one isotropic voxel each, a level l >= 1
// six blocks of n^3 voxels, one per direction of travel (+x, -x, +y, -y, +z, -z), each voxel the
// light and opacity its 2 x 2 x 2 children show a cone crossing it that way (Crassin et al. sec. 4.2).
// Stored as (radiance x tau, tau), tau = -ln(1 - alpha) the voxel's optical depth across its own
// cell: a lookup adds optical depths, which stay whole where opacities would not (below), and the
// tau-weighted mean radiance comes out of the same sums.
constexpr float kMaxOpacity = 0.999f;  // a voxel's opacity at most this: tau <= 6.9, finite
float depth_of(float alpha) { return -std::log1p(-std::min(alpha, kMaxOpacity)); }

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

// Trilinear lookup of level `level` at world point p (voxel centres at (i + 0.5) cells of that
// level) for a cone along unit d, scaled by `scale`, into `out`; outside the grid: empty. Level
// l >= 1 combines the three directional blocks d faces: the optical depths by |d_axis| (a cone
// crossing a voxel's walls perpendicular to an axis meets them |d_axis| times per cell it travels,
// so a plane is opaque to every cone that crosses it, however slanted), the colours by d_axis^2 as
// Crassin et al. weight them (the weights sum to 1).
//
// Why optical depth and not opacity: a wall one voxel thick, looked up at two points of a cone
// half a cell before and after it, gives opacities of about 1/2 at each by trilinear weights, and
// front-to-back compositing lets 1/4 through; its optical depth splits the same way but adds back
// to the wall's whole (a closed box under the sky let 1-6% of the sky in with opacities; RESULTS.md).
void sample_level(const VctVolume& v, int level, glm::vec3 p, glm::vec3 d, float scale, const Receiver& at_surface, Lookup& out) {
  const int n = level_size(v, level);
  const size_t n3 = size_t(n) * n * n;
  const float cell = v.cell * float(v.size) / float(n);
  const glm::vec3 g = (p - v.origin) / cell - 0.5f;
  const glm::ivec3 i0 = glm::ivec3(glm::floor(g));
  const glm::vec3 f = g - glm::vec3(i0);
  const std::vector<glm::vec4>& L = v.levels[size_t(level)];
  size_t block[3] = {0, 0, 0};
  float w_colour[3] = {1.0f, 0.0f, 0.0f}, w_depth[3] = {1.0f, 0.0f, 0.0f};
  const int axes = level == 0 ? 1 : 3;
  if (level > 0)
    for (int a = 0; a < 3; ++a) block[a] = size_t(2 * a + (d[a] < 0.0f)) * n3, w_colour[a] = d[a] * d[a], w_depth[a] = std::abs(d[a]);
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        const glm::ivec3 c = i0 + glm::ivec3(dx, dy, dz);
        if (c.x < 0 || c.y < 0 || c.z < 0 || c.x >= n || c.y >= n || c.z >= n) continue;
        const float w = scale * (dx ? f.x : 1.0f - f.x) * (dy ? f.y : 1.0f - f.y) * (dz ? f.z : 1.0f - f.z);
        const size_t at = size_t(c.x) + size_t(n) * (size_t(c.y) + size_t(n) * size_t(c.z));
        // A voxel that reaches the receiver's own plane (its centre less than half its cell above
        // it, or below) sends it no light: that is the receiver's own surface, which the 60-degree
        // cones' footprints reach at coarse levels (their lower edge grazes the plane), or what
        // lies behind it. It still blocks.
        const glm::vec3 centre = v.origin + (glm::vec3(c) + 0.5f) * cell;
        const bool own = glm::dot(centre - at_surface.point, at_surface.normal) < 0.5f * cell;
        for (int a = 0; a < axes; ++a) {
          const glm::vec4 q = L[block[a] + at];
          if (!own) {
            out.colour += (w * w_colour[a]) * glm::vec3(q);
            out.weight += (w * w_colour[a]) * q.a;
          }
          out.depth += (w * w_depth[a] / cell) * q.a;  // per unit length: levels of other cells add up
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

}  // namespace

size_t VctVolume::bytes() const {
  size_t b = (sample_point.size() * 3 * 3 + sample_area.size() + sample_voxel.size()) * 4 + opacity.size() * 4;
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
  v.opacity.assign(n0, 0.0f);
  // Surface samples: about 2 x 2 per cell face of area on each triangle (at least one), uniform
  // in area, stratified over the triangle's barycentric square; each carries its share of area.
  // Enough for every voxel a surface crosses to hold some (a voxel's light is their mean).
  Rng rng(options.seed, 0x766374ull);
  std::vector<double> area_in(n0, 0.0);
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
        albedo = m.albedo_factor * glm::vec3(sample_texture(scene.textures[size_t(m.albedo_texture)], uv));
      }
      const glm::ivec3 c = glm::clamp(glm::ivec3(glm::floor((p - v.origin) / v.cell)), glm::ivec3(0), glm::ivec3(size - 1));
      const uint32_t voxel = uint32_t(c.x + size * (c.y + size * c.z));
      v.sample_point.push_back(p);
      v.sample_normal.push_back(n);
      v.sample_albedo.push_back(albedo);
      v.sample_area.push_back(area / float(s * s));
      v.sample_voxel.push_back(voxel);
      area_in[voxel] += area / float(s * s);
    }
  }
  // Opacity: twice the share of a cell's face the surfaces in it cover, at most 1: a wall through a
  // voxel blocks it (its samples give 0.93-0.99 of a face, not 1: at face share, a closed box let 2-3%
  // of the sky in through such walls), and a voxel grazed by a corner lets most light through.
  for (size_t i = 0; i < n0; ++i) v.opacity[i] = float(std::min(1.0, 2.0 * area_in[i] / double(face)));
  v.levels.clear();
  for (int l = 0; level_size(v, l) >= 1; ++l) {
    const size_t nl = size_t(level_size(v, l));
    v.levels.emplace_back((l == 0 ? 1 : 6) * nl * nl * nl, glm::vec4(0.0f));  // level l >= 1: six directions
    if (nl == 1) break;
  }
  return v;
}

void vct_inject(VctVolume& v, const RayScene& rays, std::span<const Light> lights) {
  const size_t n0 = size_t(v.size) * v.size * v.size;
  // Each voxel's radiance: the area-weighted mean over its samples of the light they reflect,
  // albedo E / pi (Lambertian), isotropic at level 0 (a voxel sends its light both ways, which is
  // how light leaks through a wall thinner than it; only the mips above are directional).
  std::vector<glm::vec3> e = lights.empty() ? std::vector<glm::vec3>(v.sample_point.size(), glm::vec3(0.0f))
                                            : direct_at_samples(v.sample_point, v.sample_normal, 1, rays, lights);
  std::vector<glm::dvec3> sum(n0, glm::dvec3(0.0));
  std::vector<double> area(n0, 0.0);
  for (size_t k = 0; k < e.size(); ++k) {
    sum[v.sample_voxel[k]] += double(v.sample_area[k]) * glm::dvec3(v.sample_albedo[k] * e[k] / float(M_PI));
    area[v.sample_voxel[k]] += v.sample_area[k];
  }
  // Level 0: premultiplied (radiance alpha, alpha) while the mips are made, stored as (radiance
  // tau, tau) after (sample_level says why).
  std::vector<glm::vec4> child(n0);
  for (size_t i = 0; i < n0; ++i) {
    const glm::vec3 radiance = area[i] > 0.0 ? glm::vec3(sum[i] / area[i]) : glm::vec3(0.0f);
    child[i] = glm::vec4(radiance * v.opacity[i], v.opacity[i]);
    const float tau = depth_of(v.opacity[i]);
    v.levels[0][i] = glm::vec4(radiance * tau, tau);
  }
  // The mips, anisotropic (Crassin et al. sec. 4.2): for each direction of travel, each voxel is
  // what a cone sees crossing its 2 x 2 x 2 children that way: the two children of each of the four
  // columns along the axis composited front to back (C = C_f + (1 - a_f) C_b, a = a_f + (1 - a_f)
  // a_b), the four columns averaged. A wall across the axis stays opaque at every level; a wall
  // along it covers 1/2 of the columns at level 1, 1/4 at level 2, and so on, so wide cones pass
  // beside it. (The isotropic pyramids tried before failed one way or the other: the 2 x 2 x 2 mean
  // let the cones through walls, 2-4% of the facing wall's one bounce; the largest child's opacity
  // made every coarse voxel touching a wall opaque, a room open to the sky a fifth as bright as
  // ray traced; RESULTS.md.)
  std::vector<glm::vec4> parent;
  for (size_t l = 1; l < v.levels.size(); ++l) {
    const int n = level_size(v, int(l)), nc = level_size(v, int(l) - 1);
    const size_t n3 = size_t(n) * n * n, nc3 = size_t(nc) * nc * nc;
    parent.assign(6 * n3, glm::vec4(0.0f));
    std::vector<glm::vec4>& stored = v.levels[l];
    tbb::parallel_for(0, 6 * n, [&](int zd) {
      const int dir = zd / n, z = zd % n, axis = dir / 2;
      const bool negative = dir & 1;
      // Level 1's children are level 0's isotropic voxels, the same for every direction.
      const size_t from = l == 1 ? 0 : size_t(dir) * nc3;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          glm::vec4 acc(0.0f);
          for (int u = 0; u < 2; ++u)
            for (int w = 0; w < 2; ++w) {
              glm::vec4 pair[2];
              for (int k = 0; k < 2; ++k) {
                const glm::ivec3 o = axis == 0 ? glm::ivec3(k, u, w) : axis == 1 ? glm::ivec3(u, k, w) : glm::ivec3(u, w, k);
                const glm::ivec3 c = 2 * glm::ivec3(x, y, z) + o;
                pair[k] = child[from + size_t(c.x) + size_t(nc) * (size_t(c.y) + size_t(nc) * size_t(c.z))];
              }
              const glm::vec4& front = pair[negative ? 1 : 0];
              const glm::vec4& back = pair[negative ? 0 : 1];
              acc += front + (1.0f - front.a) * back;
            }
          const glm::vec4 m = 0.25f * acc;
          const size_t at = size_t(dir) * n3 + size_t(x) + size_t(n) * (size_t(y) + size_t(n) * size_t(z));
          parent[at] = m;
          const float tau = depth_of(m.a);
          stored[at] = m.a > 0.0f ? glm::vec4(glm::vec3(m) / m.a * tau, tau) : glm::vec4(0.0f);
        }
    });
    std::swap(child, parent);
  }
}

glm::vec3 vct_irradiance(const VctVolume& v, glm::vec3 p, glm::vec3 n, glm::vec3 sky) {
  glm::vec3 t, b;
  basis(n, t, b);
  const float tan_half = std::tan(kConeHalfAngle);
  const float extent = v.cell * float(v.size);
  glm::vec3 e(0.0f);
  for (int k = 0; k < kCones; ++k) {
    glm::vec3 d = n;
    if (k > 0) {
      const float phi = 2.0f * float(M_PI) * float(k - 1) / 5.0f;
      d = 0.5f * n + 0.8660254f * (std::cos(phi) * t + std::sin(phi) * b);  // 60 degrees from n
    }
    // Front to back (Crassin et al. eq. 2): C += (1 - a) c, a += (1 - a) alpha, the sample's
    // level of detail from the cone's diameter; steps of half the diameter, each step's opacity
    // from the optical depth it crosses. The march starts kStartCells off the surface.
    glm::vec3 c(0.0f);
    const glm::vec3 origin = p + kStartCells * v.cell * n;
    float a = 0.0f, dist = v.cell;
    while (a < 0.99f && dist < 2.0f * extent) {
      const float diameter = std::max(v.cell, 2.0f * dist * tan_half);
      const float lod = std::max(0.0f, std::log2(diameter / v.cell) + kLodBias);
      const glm::vec3 q = origin + dist * d;
      // Left the grid by more than the footprint: nothing more to meet. (A coarse step may land
      // past the bounds while its footprint still covers the surface at the border, a floor.)
      const glm::vec3 g = (q - v.origin) / extent;
      const float margin = diameter / extent;
      if (glm::any(glm::lessThan(g, glm::vec3(-margin))) || glm::any(glm::greaterThan(g, glm::vec3(1.0f + margin)))) break;
      const Lookup s = sample_lod(v, lod, q, d, Receiver{p, n});
      const float step = 0.5f * diameter;
      // The step's opacity from the optical depth it crosses (the correction to the step length
      // that Crassin et al. apply to opacities), its light the lookup's tau-weighted mean radiance.
      const float alpha = 1.0f - std::exp(-s.depth * step);
      if (s.weight > 0.0f) c += (1.0f - a) * alpha / s.weight * s.colour;
      a += (1.0f - a) * alpha;
      dist += step;
    }
    // The sky for what the cone did not meet once it has left the grid (Crassin et al.: the
    // environment for the remaining transmittance): zero from a closed room, whose walls' optical
    // depth the cone has crossed (the [vct] test's closed box).
    c += (1.0f - a) * sky;
    e += kConeWeight[k] * c;
  }
  return float(M_PI) * e;  // E = integral of L cos: pi times the cones' weighted mean radiance
}

std::vector<float> vct_render(const Scene& scene, const RayScene& rays, const VctVolume& v, std::span<const Light> lights, const Camera& camera,
                              int width, int height, glm::vec3 sky, int supersample) {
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
        albedo[k] = m.albedo_factor * glm::vec3(sample_texture(scene.textures[size_t(m.albedo_texture)], uv));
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
        sum += m.emission + albedo[at] / float(M_PI) * (e[at] + vct_irradiance(v, point[at], normal[at], sky));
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
  VctRun(const MethodInputs& in, const MethodSettings& s, VctOptions o, uint32_t emitter_samples) : scene_(in.scene), rays_(in.rays), s_(s) {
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
    vct_inject(volume_, rays_, lit);
    const double t_inject = since(t0);
    auto t1 = Clock::now();
    f.image.width = width, f.image.height = height;
    f.image.rgb = vct_render(scene_, rays_, volume_, lit, camera, width, height, s_.frame.sky, s_.frame.supersample);
    const double t_image = since(t1);
    f.times = {{"vct_inject", t_inject}, {"vct_cones_image", t_image}, {"frame", t_inject + t_image}};
    return f;
  }
  // The direct light by shadow rays at the points, the cones' one bounce from the voxels.
  std::vector<glm::vec3> irradiance_at(std::span<const Light> lights, std::span<const glm::vec3> points,
                                       std::span<const glm::vec3> normals) override {
    std::vector<Light> lit(lights.begin(), lights.end());
    lit.insert(lit.end(), emitters_.begin(), emitters_.end());
    lights_ = lit.size();
    vct_inject(volume_, rays_, lit);
    std::vector<glm::vec3> e = direct_at_samples(points, normals, 1, rays_, lit);
    for (size_t i = 0; i < points.size(); ++i) e[i] += vct_irradiance(volume_, points[i], normals[i], s_.frame.sky);
    return e;
  }
  std::string summary() const override {
    return "VCT " + std::to_string(volume_.size) + "^3 voxels (cell " + std::to_string(volume_.cell) + "), 6 cones, " + std::to_string(lights_) +
           " lights, on the CPU";
  }

 private:
  const Scene& scene_;
  const RayScene& rays_;
  MethodSettings s_;
  std::vector<Light> emitters_;
  VctVolume volume_;
  size_t lights_ = 0;
};

}  // namespace

Method vct_method() {
  Method m;
  m.name = "vct";
  m.precomputes = "the voxelised scene: surface samples and each voxel's opacity (Crassin et al. 2011; light injected per frame)";
  m.options = {{"vct-grid", "2..256"}, {"emitter-samples", "K"}};
  m.help = {"(voxel cone tracing, one bounce, CPU)"};
  // render SCENE FILE.radz: VCT takes nothing from the file (it voxelises the scene), as the path tracer.
  m.render_command = m.baseline = m.setup_is_precompute = true;
  m.configure = [](const Parameters& p, const MethodSettings& s) -> CreateRun {
    VctOptions o;
    // The grid's voxels along the bounds' longest side (a power of two at or above it is
    // allocated); 2 is the smallest grid with an inside, kMaxVctGrid the largest that fits in memory.
    o.grid = int(p.integer("vct-grid", uint64_t(o.grid), 2, kMaxVctGrid));
    const uint32_t samples = uint32_t(p.integer("emitter-samples", 16, 1, gl::Runtime::kMaxLights));
    return [s, o, samples](const MethodInputs& in) { return std::make_unique<VctRun>(in, s, o, samples); };
  };
  // One indirect bounce cone-traced through the voxel mips at four grid sizes (its cost against
  // resolution); the emitters as 16 cosine lights, as LPV takes them.
  m.sweep = [](const SweepContext&) {
    std::vector<SweepRun> runs;
    for (int grid : {16, 32, 64, 128})
      runs.push_back({"", "VCT (6 cones, one bounce)", "grid " + std::to_string(grid), "vct-" + std::to_string(grid), {{"vct-grid", std::to_string(grid)}}});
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
