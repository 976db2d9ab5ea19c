// radiosity.cpp - the precompute pipeline, in the order of the paper (GraphiCon 2017, sec. 3.1):
// voxel simplification into patches, the transfer back to the scene, form factors, and the
// multi-bounce transport matrix. Compression (steps 4-6) is in compression.cpp.
#include "radiosity.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <fstream>
#include <sstream>
#include <numeric>

#include "linalg.hpp"
#include "progress.hpp"
#include "sampling.hpp"
#include "visibility.hpp"

namespace radiosity {

// =============================================================================================
// Small shared tools
// =============================================================================================
namespace {

// A convex polygon with room for a triangle clipped by the six planes of a box (at most 9 corners).
struct Polygon {
  glm::vec3 v[12];
  int n = 0;
  void add(glm::vec3 p) { v[n++] = p; }
};

// Splits `in` by the plane p[axis] = value into the parts below and above (Sutherland-Hodgman).
void split(const Polygon& in, int axis, float value, Polygon& below, Polygon& above) {
  below.n = above.n = 0;
  for (int i = 0; i < in.n; ++i) {
    glm::vec3 a = in.v[i], b = in.v[(i + 1) % in.n];
    float da = a[axis] - value, db = b[axis] - value;
    if (da <= 0.0f) below.add(a);
    if (da >= 0.0f) above.add(a);
    if ((da < 0.0f && db > 0.0f) || (da > 0.0f && db < 0.0f)) {
      glm::vec3 x = a + (b - a) * (da / (da - db));
      x[axis] = value;  // exactly on the plane, so neighbouring pieces share the edge
      below.add(x);
      above.add(x);
    }
  }
}

// Area of a planar polygon with unit normal n, and its centroid (fan triangulation).
float polygon_area(const Polygon& p, glm::vec3 n, glm::vec3* centroid) {
  double area = 0.0;
  glm::dvec3 c(0.0);
  for (int k = 1; k + 1 < p.n; ++k) {
    double a = 0.5 * glm::dot(glm::cross(p.v[k] - p.v[0], p.v[k + 1] - p.v[0]), n);
    area += a;
    c += a * glm::dvec3(p.v[0] + p.v[k] + p.v[k + 1]) / 3.0;
  }
  if (centroid) *centroid = area > 0.0 ? glm::vec3(c / area) : p.v[0];
  return float(area);
}

}  // namespace

// =============================================================================================
// Stage 1: voxel simplification into patches (paper 3.1 step 1)
// =============================================================================================

glm::ivec3 VoxelGrid::cell_of(glm::vec3 p) const {
  glm::ivec3 c(glm::floor((p - origin) / cell));
  return glm::clamp(c, glm::ivec3(0), dims - 1);
}

namespace {

// One triangle's part inside one voxel.
struct Piece {
  uint32_t voxel;
  uint32_t triangle;
  float area;
  glm::vec3 centroid;
  uint32_t poly_begin;  // corners in the shared corner array
  uint32_t poly_count;
};

struct Voxelization {
  std::vector<Piece> pieces;        // sorted by (voxel, triangle)
  std::vector<glm::vec3> corners;   // polygon corners of all pieces
};

// A grid with cells of edge `cell` centred on the bounds, with at least half a cell of margin so that
// flat scenes (zero extent along an axis) still have one layer of voxels.
VoxelGrid make_grid(const Bounds& b, float cell) {
  VoxelGrid g;
  g.cell = cell;
  glm::vec3 e = b.extent();
  g.dims = glm::ivec3(glm::floor(e / cell)) + 1;
  g.origin = 0.5f * (b.lo + b.hi) - 0.5f * cell * glm::vec3(g.dims);
  return g;
}

// Clips every triangle to the voxels it crosses: first into slabs along x, then each slab along y,
// then along z. Pieces below a millionth of a cell face in area are rounding slivers and are dropped.
Voxelization voxelize(const Scene& scene, const VoxelGrid& grid) {
  const uint32_t nt = uint32_t(scene.triangles.size());
  tbb::enumerable_thread_specific<Voxelization> local;
  const float min_area = 1e-6f * grid.cell * grid.cell;
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nt, 256), [&](const tbb::blocked_range<uint32_t>& r) {
    Voxelization& out = local.local();
    for (uint32_t t = r.begin(); t != r.end(); ++t) {
      glm::vec3 n = glm::normalize(scene.cross(t));
      Polygon tri;
      for (int k = 0; k < 3; ++k) tri.add(scene.vertex(t, k));
      glm::vec3 lo = glm::min(tri.v[0], glm::min(tri.v[1], tri.v[2]));
      glm::vec3 hi = glm::max(tri.v[0], glm::max(tri.v[1], tri.v[2]));
      glm::ivec3 c0 = grid.cell_of(lo), c1 = grid.cell_of(hi);
      // Recursive slab split, one axis at a time; `rest` is what lies above the planes cut so far.
      auto slabs = [&](const Polygon& poly, int axis, auto&& next) {
        Polygon rest = poly, below, above;
        for (int i = c0[axis]; i <= c1[axis] && rest.n >= 3; ++i) {
          if (i < c1[axis]) {
            split(rest, axis, grid.origin[axis] + float(i + 1) * grid.cell, below, above);
            rest = above;
          } else {
            below = rest;
          }
          if (below.n >= 3) next(below, i);
        }
      };
      glm::ivec3 cell;
      slabs(tri, 0, [&](const Polygon& px, int ix) {
        cell.x = ix;
        slabs(px, 1, [&](const Polygon& py, int iy) {
          cell.y = iy;
          slabs(py, 2, [&](const Polygon& pz, int iz) {
            cell.z = iz;
            Piece piece;
            piece.area = polygon_area(pz, n, &piece.centroid);
            if (!(piece.area > min_area)) return;
            piece.voxel = grid.linear(cell);
            piece.triangle = t;
            piece.poly_begin = uint32_t(out.corners.size());
            piece.poly_count = uint32_t(pz.n);
            out.corners.insert(out.corners.end(), pz.v, pz.v + pz.n);
            out.pieces.push_back(piece);
          });
        });
      });
    }
  });
  Voxelization all;
  for (Voxelization& v : local) {
    uint32_t shift = uint32_t(all.corners.size());
    for (Piece p : v.pieces) {
      p.poly_begin += shift;
      all.pieces.push_back(p);
    }
    all.corners.insert(all.corners.end(), v.corners.begin(), v.corners.end());
  }
  // The thread schedule decides the order above; sorting makes the result deterministic.
  tbb::parallel_sort(all.pieces.begin(), all.pieces.end(), [](const Piece& a, const Piece& b) {
    return a.voxel != b.voxel ? a.voxel < b.voxel : a.triangle < b.triangle;
  });
  return all;
}

// Splits, inside each voxel, every piece that a crossing wall stands on: a piece Q of strongly
// different orientation whose plane cuts piece P and which reaches P's plane. A floor under a wall
// thinner than a voxel becomes one piece on each side (and one under the wall), so grouping can keep
// the two rooms apart. Run after voxelize; keeps the voxel order.
void split_at_walls(const Scene& scene, Voxelization& vox, float cell) {
  const float eps = 1e-4f * cell, min_area = 1e-6f * cell * cell;  // as voxelize: smaller is rounding
  std::vector<Piece> out;
  out.reserve(vox.pieces.size());
  auto normal_of = [&](const Piece& p) { return glm::normalize(scene.cross(p.triangle)); };
  auto polygon_of = [&](const Piece& p) {
    Polygon poly;
    for (uint32_t k = 0; k < p.poly_count && k < 12; ++k) poly.add(vox.corners[p.poly_begin + k]);
    return poly;
  };
  for (size_t i = 0; i < vox.pieces.size();) {
    size_t end = i;
    while (end < vox.pieces.size() && vox.pieces[end].voxel == vox.pieces[i].voxel) ++end;
    const size_t first_out = out.size();
    for (size_t k = i; k < end; ++k) out.push_back(vox.pieces[k]);
    // The walls: the voxel's original pieces (cutting by cut pieces adds nothing).
    for (size_t q = i; q < end; ++q) {
      const Piece& wall = vox.pieces[q];
      const glm::vec3 nq = normal_of(wall);
      const Polygon wq = polygon_of(wall);
      const float dq = glm::dot(nq, wq.v[0]);
      for (size_t k = first_out; k < out.size(); ++k) {
        const Piece p = out[k];
        if (p.triangle == wall.triangle) continue;
        const glm::vec3 np = normal_of(p);
        if (std::abs(glm::dot(np, nq)) > 0.5f) continue;
        const Polygon pp = polygon_of(p);
        float lo = INFINITY, hi = -INFINITY;
        for (int v = 0; v < pp.n; ++v) {
          const float d = glm::dot(nq, pp.v[v]) - dq;
          lo = std::min(lo, d), hi = std::max(hi, d);
        }
        if (!(lo < -eps && hi > eps)) continue;  // the wall's plane does not cut this piece
        // The wall must reach the piece's plane (stand on it or pass through it).
        const float dp = glm::dot(np, pp.v[0]);
        float wlo = INFINITY, whi = -INFINITY;
        for (int v = 0; v < wq.n; ++v) {
          const float d = glm::dot(np, wq.v[v]) - dp;
          wlo = std::min(wlo, d), whi = std::max(whi, d);
        }
        if (wlo > eps || whi < -eps) continue;
        // Split along the wall's plane: express the cut as an axis-free plane split.
        Polygon below, above;
        below.n = above.n = 0;
        for (int v = 0; v < pp.n; ++v) {
          const glm::vec3 a = pp.v[v], b = pp.v[(v + 1) % pp.n];
          const float da = glm::dot(nq, a) - dq, db = glm::dot(nq, b) - dq;
          if (da <= 0.0f) below.add(a);
          if (da >= 0.0f) above.add(a);
          if ((da < 0.0f && db > 0.0f) || (da > 0.0f && db < 0.0f)) {
            const glm::vec3 x = a + (b - a) * (da / (da - db));
            below.add(x);
            above.add(x);
          }
        }
        Piece parts[2] = {p, p};
        const Polygon* polys[2] = {&below, &above};
        int kept = 0;
        for (int h = 0; h < 2; ++h) {
          if (polys[h]->n < 3) continue;
          Piece part = p;
          part.area = polygon_area(*polys[h], np, &part.centroid);
          if (!(part.area > min_area)) continue;
          part.poly_begin = uint32_t(vox.corners.size());
          part.poly_count = uint32_t(polys[h]->n);
          vox.corners.insert(vox.corners.end(), polys[h]->v, polys[h]->v + polys[h]->n);
          parts[kept++] = part;
        }
        if (kept == 0) continue;
        out[k] = parts[0];
        if (kept == 2) out.push_back(parts[1]);
      }
    }
    i = end;
  }
  vox.pieces.swap(out);
}

// Whether a wall piece of the voxel [first, last) lies between the points a and b (the segment
// crosses the wall's polygon), so that surfaces on its two sides stay apart.
bool blocked(const Scene& scene, const Voxelization& vox, size_t first, size_t last, glm::vec3 a, glm::vec3 b, glm::vec3 n) {
  for (size_t q = first; q < last; ++q) {
    const Piece& w = vox.pieces[q];
    const glm::vec3 nq = glm::normalize(scene.cross(w.triangle));
    if (std::abs(glm::dot(nq, n)) > 0.9f) continue;  // parallel surfaces are not walls between them
    const glm::vec3* v = &vox.corners[w.poly_begin];
    const float dq = glm::dot(nq, v[0]);
    const float da = glm::dot(nq, a) - dq, db = glm::dot(nq, b) - dq;
    if ((da > 0.0f) == (db > 0.0f) || da == db) continue;
    const glm::vec3 x = a + (b - a) * (da / (da - db));
    bool inside = true;
    for (uint32_t k = 0; k < w.poly_count && inside; ++k)
      inside = glm::dot(glm::cross(v[(k + 1) % w.poly_count] - v[k], x - v[k]), nq) >= 0.0f;
    if (inside) return true;
  }
  return false;
}

// Groups the pieces of each voxel; returns the patch index of every piece. A piece joins the first
// patch of its voxel whose first piece (the seed) has (1) a normal within the angle, (2) its plane
// within a quarter cell (two parallel layers, such as the Cornell light 1 cm below the ceiling, stay
// apart: merged, the layer behind would hide part of the patch) and (3) the same emitted radiance
// (an emitter's light must not be spread over the surface around it), and (4) no wall piece of the
// voxel between the two (split_at_walls cut the pieces along such walls).
std::vector<uint32_t> group_pieces(const Scene& scene, const Voxelization& vox, float cos_max, float cell,
                                   uint32_t* patch_count) {
  std::vector<uint32_t> patch_of(vox.pieces.size());
  uint32_t next = 0;
  struct Seed {
    glm::vec3 normal, point, emission;
    uint32_t patch;
  };
  std::vector<Seed> clusters;
  for (size_t i = 0; i < vox.pieces.size();) {
    size_t end = i;
    while (end < vox.pieces.size() && vox.pieces[end].voxel == vox.pieces[i].voxel) ++end;
    clusters.clear();
    for (size_t k = i; k < end; ++k) {
      const Piece& piece = vox.pieces[k];
      const glm::vec3 n = glm::normalize(scene.cross(piece.triangle));
      const glm::vec3 e = scene.materials[scene.triangle_material[piece.triangle]].emission;
      uint32_t patch = UINT32_MAX;
      const float lift = 1e-3f * cell;  // just above the surfaces, so a wall standing on them is crossed
      for (const Seed& c : clusters)
        if (glm::dot(c.normal, n) >= cos_max && std::abs(glm::dot(piece.centroid - c.point, c.normal)) <= 0.25f * cell &&
            c.emission == e && !blocked(scene, vox, i, end, c.point + lift * c.normal, piece.centroid + lift * n, n)) {
          patch = c.patch;
          break;
        }
      if (patch == UINT32_MAX) {
        patch = next++;
        clusters.push_back({n, piece.centroid, e, patch});
      }
      patch_of[k] = patch;
    }
    i = end;
  }
  *patch_count = next;
  return patch_of;
}

}  // namespace

Patches simplify(const Scene& scene, const SimplifyOptions& options) {
  assert(!scene.triangles.empty());
  const float cos_max = std::cos(glm::radians(options.max_normal_angle_deg));
  const double total_area = scene.total_area();
  const float diag = std::max(scene.bounds.diagonal(), 1e-12f);
  // The linear voxel index is 32-bit: no grid may have more than 2^32 cells.
  const float min_cell = diag / 1500.0f;

  // Cell size from the budget. A surface crossing a grid fills about area / cell^2 voxels, so the
  // count scales as cell^-2; a few secant steps on that law land within kBudgetTolerance.
  float cell = diag / kAutoCellsPerDiagonal;
  Voxelization vox;
  std::vector<uint32_t> patch_of;
  uint32_t n = 0;
  VoxelGrid grid;
  auto attempt = [&](float c) {
    grid = make_grid(scene.bounds, c);
    vox = voxelize(scene, grid);
    split_at_walls(scene, vox, c);
    patch_of = group_pieces(scene, vox, cos_max, c, &n);
  };
  if (options.patch_budget == 0) {
    attempt(cell);
  } else {
    const double target = options.patch_budget;
    cell = std::max(min_cell, float(std::sqrt(total_area / target)));
    float best_cell = cell;
    double best_error = INFINITY;
    for (int iter = 0; iter < 8; ++iter) {
      attempt(cell);
      double error = std::abs(double(n) - target) / target;
      if (error < best_error) {
        best_error = error;
        best_cell = cell;
      }
      if (error <= kBudgetTolerance * 0.5 || n == 0) break;
      cell = std::max(min_cell, float(cell * std::sqrt(double(n) / target)));
    }
    if (best_cell != grid.cell) attempt(best_cell);
  }

  // Aggregate the pieces of each patch: area-weighted centroid, normal, albedo and emission.
  Patches out;
  out.grid = grid;
  out.center.assign(n, glm::vec3(0.0f));
  out.normal.assign(n, glm::vec3(0.0f));
  out.area.assign(n, 0.0f);
  out.albedo.assign(n, glm::vec3(0.0f));
  out.emission.assign(n, glm::vec3(0.0f));
  out.voxel.assign(n, 0);
  {
    std::vector<glm::dvec3> c(n, glm::dvec3(0.0)), nn(n, glm::dvec3(0.0)), al(n, glm::dvec3(0.0)), em(n, glm::dvec3(0.0));
    std::vector<double> a(n, 0.0);
    for (size_t k = 0; k < vox.pieces.size(); ++k) {
      const Piece& p = vox.pieces[k];
      const uint32_t i = patch_of[k];
      const Material& m = scene.materials[scene.triangle_material[p.triangle]];
      const double w = p.area;
      a[i] += w;
      c[i] += w * glm::dvec3(p.centroid);
      nn[i] += w * glm::dvec3(glm::normalize(scene.cross(p.triangle)));
      al[i] += w * glm::dvec3(m.albedo);
      em[i] += w * glm::dvec3(m.emission);
      out.voxel[i] = p.voxel;
    }
    for (uint32_t i = 0; i < n; ++i) {
      out.area[i] = float(a[i]);
      out.center[i] = glm::vec3(c[i] / a[i]);
      out.normal[i] = glm::vec3(glm::normalize(nn[i]));
      out.albedo[i] = glm::vec3(al[i] / a[i]);
      out.emission[i] = glm::vec3(em[i] / a[i]);
    }
  }

  // Which patch each (triangle, voxel) piece went to, per triangle and sorted by voxel.
  const uint32_t nt = uint32_t(scene.triangles.size());
  out.piece_begin.assign(nt + 1, 0);
  for (const Piece& p : vox.pieces) out.piece_begin[p.triangle + 1]++;
  std::partial_sum(out.piece_begin.begin(), out.piece_begin.end(), out.piece_begin.begin());
  out.piece_voxel.resize(vox.pieces.size());
  out.piece_patch.resize(vox.pieces.size());
  {
    std::vector<uint32_t> fill(out.piece_begin.begin(), out.piece_begin.end() - 1);
    for (size_t k = 0; k < vox.pieces.size(); ++k) {  // pieces are sorted by voxel already
      uint32_t at = fill[vox.pieces[k].triangle]++;
      out.piece_voxel[at] = vox.pieces[k].voxel;
      out.piece_patch[at] = patch_of[k];
    }
  }

  // The clipped geometry of each patch as triangles (fans of its pieces), with cumulative areas.
  std::vector<uint32_t> first_piece(n + 1, 0);  // pieces of patch i, via an index sorted by patch
  std::vector<uint32_t> by_patch(vox.pieces.size());
  for (uint32_t i : patch_of) first_piece[i + 1]++;
  std::partial_sum(first_piece.begin(), first_piece.end(), first_piece.begin());
  {
    std::vector<uint32_t> fill(first_piece.begin(), first_piece.end() - 1);
    for (uint32_t k = 0; k < patch_of.size(); ++k) by_patch[fill[patch_of[k]]++] = k;
  }
  out.fan_begin.assign(n + 1, 0);
  for (uint32_t i = 0; i < n; ++i) {
    const uint32_t first = uint32_t(out.fan_a.size());
    double cum = 0.0;
    for (uint32_t q = first_piece[i]; q < first_piece[i + 1]; ++q) {
      const Piece& p = vox.pieces[by_patch[q]];
      const glm::vec3 tn = glm::normalize(scene.cross(p.triangle));
      const glm::vec3* v = &vox.corners[p.poly_begin];
      for (uint32_t k = 1; k + 1 < p.poly_count; ++k) {
        const double a = 0.5 * glm::dot(glm::cross(v[k] - v[0], v[k + 1] - v[0]), tn);
        if (!(a > 0.0)) continue;
        cum += a;
        out.fan_a.push_back(v[0]);
        out.fan_b.push_back(v[k]);
        out.fan_c.push_back(v[k + 1]);
        out.fan_cdf.push_back(float(cum));
      }
    }
    assert(out.fan_a.size() > first);
    for (size_t f = first; f < out.fan_cdf.size(); ++f) out.fan_cdf[f] = float(out.fan_cdf[f] / cum);
    out.fan_cdf.back() = 1.0f;
    out.fan_begin[i + 1] = uint32_t(out.fan_a.size());
  }

  // Sample points: m strata of the patch's area, one jittered point in each.
  const uint32_t m = std::max(1u, options.samples_per_patch);
  out.sample_begin.resize(n + 1);
  for (uint32_t i = 0; i <= n; ++i) out.sample_begin[i] = i * m;
  out.sample_point.resize(size_t(n) * m);
  out.sample_normal.resize(size_t(n) * m);
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
    Rng rng(options.seed, i);
    for (uint32_t s = 0; s < m; ++s) {
      const float u = (float(s) + rng.uniform()) / float(m), v = rng.uniform();
      out.sample(i, u, v, out.sample_point[size_t(i) * m + s], out.sample_normal[size_t(i) * m + s]);
    }
  });
  return out;
}

void Patches::sample(uint32_t i, float u, float v, glm::vec3& point, glm::vec3& normal_out) const {
  const uint32_t b = fan_begin[i], e = fan_begin[i + 1];
  const uint32_t f = std::min(uint32_t(std::upper_bound(fan_cdf.begin() + b, fan_cdf.begin() + e, u) - fan_cdf.begin()), e - 1);
  const float lo = f > b ? fan_cdf[f - 1] : 0.0f;
  const float w = std::clamp((u - lo) / std::max(fan_cdf[f] - lo, 1e-30f), 0.0f, 1.0f);
  // Uniform point in a triangle (Turk 1990): sqrt warps the first coordinate.
  const float r1 = std::sqrt(w);
  point = (1.0f - r1) * fan_a[f] + r1 * (1.0f - v) * fan_b[f] + r1 * v * fan_c[f];
  normal_out = glm::normalize(glm::cross(fan_b[f] - fan_a[f], fan_c[f] - fan_a[f]));
}

uint32_t Patches::patch_at(uint32_t triangle, glm::vec3 p) const {
  const uint32_t b = piece_begin[triangle], e = piece_begin[triangle + 1];
  if (b == e) return UINT32_MAX;
  const uint32_t v = grid.linear(grid.cell_of(p));
  auto [lo, hi] = std::equal_range(piece_voxel.begin() + b, piece_voxel.begin() + e, v);
  if (hi - lo == 1) return piece_patch[lo - piece_voxel.begin()];
  if (hi - lo > 1) {
    // The triangle was split inside this voxel (split_at_walls): the patch whose clipped geometry
    // holds p.
    for (auto it = lo; it != hi; ++it) {
      const uint32_t j = piece_patch[it - piece_voxel.begin()];
      for (uint32_t f = fan_begin[j]; f < fan_begin[j + 1]; ++f) {
        const glm::vec3 a = fan_a[f], ab = fan_b[f] - a, ac = fan_c[f] - a, n = glm::cross(ab, ac);
        const float n2 = glm::dot(n, n);
        if (!(n2 > 0.0f)) continue;
        const glm::vec3 ap = p - a;
        const float u = glm::dot(glm::cross(ap, ac), n) / n2, w = glm::dot(glm::cross(ab, ap), n) / n2;
        const float tol = 1e-4f;
        if (u >= -tol && w >= -tol && u + w <= 1.0f + tol && std::abs(glm::dot(ap, n)) <= 1e-3f * grid.cell * std::sqrt(n2))
          return j;
      }
    }
    return piece_patch[lo - piece_voxel.begin()];
  }
  // A hit within rounding of a cell face can land in the neighbouring cell: take the nearest piece.
  const glm::ivec3 c = grid.coords(v);
  uint32_t best = b;
  int best_d = INT32_MAX;
  for (uint32_t k = b; k < e; ++k) {
    glm::ivec3 d = glm::abs(grid.coords(piece_voxel[k]) - c);
    int dist = d.x + d.y + d.z;
    if (dist < best_d) best_d = dist, best = k;
  }
  return piece_patch[best];
}

std::pair<uint32_t, uint32_t> Patches::voxel_patches(uint32_t v) const {
  auto range = std::equal_range(voxel.begin(), voxel.end(), v);
  return {uint32_t(range.first - voxel.begin()), uint32_t(range.second - voxel.begin())};
}

// =============================================================================================
// Transfer from patches to the full-resolution scene (paper 3.2 step 4)
// =============================================================================================

Transfer transfer_weights(const Patches& patches, glm::vec3 p, glm::vec3 n, float max_normal_angle_deg) {
  const VoxelGrid& g = patches.grid;
  const float cos_max = std::cos(glm::radians(max_normal_angle_deg));
  n = glm::normalize(n);
  // The patch of cell c that continues the surface through p: matching orientation, and its plane
  // within one cell of p (so a parallel surface one voxel away does not bleed in).
  auto matching = [&](glm::ivec3 c, float min_cos) {
    uint32_t best = UINT32_MAX;
    float best_dot = min_cos;
    if (glm::any(glm::lessThan(c, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(c, g.dims))) return best;
    auto [first, last] = patches.voxel_patches(g.linear(c));
    for (uint32_t j = first; j < last; ++j) {
      float d = glm::dot(patches.normal[j], n);
      if (d >= best_dot && std::abs(glm::dot(p - patches.center[j], patches.normal[j])) <= g.cell) {
        best_dot = d;
        best = j;
      }
    }
    return best;
  };
  Transfer out;
  glm::vec3 x = (p - g.origin) / g.cell - 0.5f;  // in units of cells, relative to cell centres
  glm::ivec3 base(glm::floor(x));
  glm::vec3 f = x - glm::vec3(base);
  float total = 0.0f;
  for (int k = 0; k < 8; ++k) {
    glm::ivec3 o(k & 1, (k >> 1) & 1, (k >> 2) & 1);
    float w = (o.x ? f.x : 1.0f - f.x) * (o.y ? f.y : 1.0f - f.y) * (o.z ? f.z : 1.0f - f.z);
    if (w <= 0.0f) continue;
    uint32_t j = matching(base + o, cos_max);
    if (j == UINT32_MAX) continue;
    out.patch[out.count] = j;
    out.weight[out.count] = w;
    out.count++;
    total += w;
  }
  if (total > 0.0f) {
    for (uint32_t k = 0; k < out.count; ++k) out.weight[k] /= total;
    return out;
  }
  // Fallback: the nearest patch facing the same way (dot > 0) in the 3x3x3 block around p.
  out.count = 0;
  const glm::ivec3 c = g.cell_of(p);
  float best_d2 = INFINITY;
  for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dx = -1; dx <= 1; ++dx) {
        glm::ivec3 q = c + glm::ivec3(dx, dy, dz);
        if (glm::any(glm::lessThan(q, glm::ivec3(0))) || glm::any(glm::greaterThanEqual(q, g.dims))) continue;
        auto [first, last] = patches.voxel_patches(g.linear(q));
        for (uint32_t j = first; j < last; ++j) {
          glm::vec3 d = patches.center[j] - p;
          if (glm::dot(patches.normal[j], n) > 0.0f && glm::dot(d, d) < best_d2) {
            best_d2 = glm::dot(d, d);
            out.patch[0] = j;
            out.weight[0] = 1.0f;
            out.count = 1;
          }
        }
      }
  return out;
}

void write_patches_obj(const Patches& patches, const std::string& path) {
  std::ostringstream out;
  out << "# radiosity patches: " << patches.size() << " squares of the patches' areas, albedo as vertex colour\n";
  for (size_t i = 0; i < patches.size(); ++i) {
    glm::vec3 t, b;
    basis(patches.normal[i], t, b);
    float h = 0.5f * std::sqrt(patches.area[i]);
    const glm::vec3 c = patches.center[i], a = patches.albedo[i];
    const glm::vec3 corner[4] = {c - h * t - h * b, c + h * t - h * b, c + h * t + h * b, c - h * t + h * b};
    for (const glm::vec3& v : corner)
      out << "v " << v.x << ' ' << v.y << ' ' << v.z << ' ' << a.r << ' ' << a.g << ' ' << a.b << '\n';
  }
  // basis() is right-handed (t x b = n), so this order faces along the patch normal.
  for (size_t i = 0; i < patches.size(); ++i) {
    size_t v = 4 * i + 1;
    out << "f " << v << ' ' << v + 1 << ' ' << v + 2 << ' ' << v + 3 << '\n';
  }
  const std::string text = out.str();
  write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()), text.size()));
}

// =============================================================================================
// Stage 2: form factors (paper 3.1 step 2)
// =============================================================================================

size_t available_memory_bytes() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  size_t kb = 0;
  while (in >> key >> kb) {
    if (key == "MemAvailable:") return kb * 1024;
    in.ignore(256, '\n');
  }
  return SIZE_MAX;  // unknown: do not refuse
}

void check_memory(uint64_t bytes_needed, const std::string& what) {
  const size_t avail = available_memory_bytes();
  if (bytes_needed > avail)
    throw Error(what + " needs " + std::to_string(bytes_needed >> 20) + " MiB but only " +
                std::to_string(avail >> 20) + " MiB are available; use a smaller --patches");
}

FormFactors form_factors(const Patches& patches, const RayScene& rays, const FormFactorOptions& options) {
  const uint32_t n = uint32_t(patches.size());
  FormFactors out;
  out.n = n;
  if (n == 0) return out;
  check_memory(uint64_t(n) * n * sizeof(float), "the form-factor matrix (" + std::to_string(n) + " patches)");
  out.f.assign(size_t(n) * n, 0.0f);

  // Strata (Latin-hypercube pairing): ray k of a patch starts in the k-th of R equal-area strata of
  // the patch's clipped geometry and leaves in direction stratum perm(k) of an s x s grid of the
  // unit square (jittered), warped to the cosine-weighted hemisphere; perm is random per patch.
  // Both the positions and the directions are then stratified, whatever the patch's shape.
  const uint32_t wanted = options.rays_per_patch ? options.rays_per_patch : std::max(1024u, 4 * n);
  const uint32_t s = std::max(1u, uint32_t(std::ceil(std::sqrt(double(wanted)))));
  const uint32_t per_patch = s * s;
  const float inv_rays = 1.0f / float(per_patch);
  const float eps = rays.epsilon();

  struct Scratch {
    std::vector<Ray> rays;
    std::vector<Hit> hits;
    std::vector<uint32_t> counts;
    std::vector<uint32_t> perm;
  };
  tbb::enumerable_thread_specific<Scratch> scratch;
  std::atomic<uint64_t> back{0};
  Progress progress("form factors", n, options.progress);
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 1), [&](const tbb::blocked_range<uint32_t>& r) {
    Scratch& sc = scratch.local();
    sc.rays.resize(per_patch);
    sc.hits.resize(per_patch);
    sc.counts.assign(n, 0);
    sc.perm.resize(per_patch);
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      Rng rng(options.seed ^ 0xF0F0F0F0ull, i);
      for (uint32_t k = 0; k < per_patch; ++k) sc.perm[k] = k;
      for (uint32_t k = per_patch - 1; k > 0; --k) std::swap(sc.perm[k], sc.perm[rng.next() % (k + 1)]);
      for (uint32_t k = 0; k < per_patch; ++k) {
        glm::vec3 o, nn, t, b;
        patches.sample(i, (float(k) + rng.uniform()) * inv_rays, rng.uniform(), o, nn);
        basis(nn, t, b);
        const uint32_t a = sc.perm[k] / s, c = sc.perm[k] % s;
        // Concentric map of the jittered stratum to the disk (Shirley & Chiu 1997), lifted to the
        // hemisphere: directions with density cos(theta) / pi (Malley's method).
        float u = 2.0f * (a + rng.uniform()) / s - 1.0f, v = 2.0f * (c + rng.uniform()) / s - 1.0f;
        float rad, phi;
        if (u == 0.0f && v == 0.0f) rad = 0.0f, phi = 0.0f;
        else if (std::abs(u) > std::abs(v)) rad = u, phi = 0.78539816f * (v / u);
        else rad = v, phi = 1.57079633f - 0.78539816f * (u / v);
        float x = rad * std::cos(phi), y = rad * std::sin(phi);
        float z = std::sqrt(std::max(0.0f, 1.0f - x * x - y * y));
        sc.rays[k] = Ray{o, x * t + y * b + z * nn, eps, 1e30f};
      }
      rays.intersect(sc.rays, sc.hits);
      uint64_t nback = 0;
      for (size_t h = 0; h < per_patch; ++h) {
        const Hit& hit = sc.hits[h];
        if (hit.triangle == UINT32_MAX) continue;
        if (!hit.front) {
          ++nback;
          continue;
        }
        uint32_t j = patches.patch_at(hit.triangle, sc.rays[h].origin + hit.t * sc.rays[h].dir);
        if (j != UINT32_MAX) sc.counts[j]++;
      }
      back += nback;
      float* row = &out.f[size_t(i) * n];
      for (uint32_t j = 0; j < n; ++j) {
        row[j] = float(sc.counts[j]) * inv_rays;
        sc.counts[j] = 0;
      }
      progress.advance();
    }
  });
  out.rays = uint64_t(per_patch) * n;
  out.rays_back = back;

  if (options.symmetrize) {
    std::vector<double> row_sum(n, 0.0);
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      for (uint32_t j = 0; j < n; ++j) row_sum[i] += out.f[size_t(i) * n + j];
    });
    // G_ij = (A_i F_ij + A_j F_ji) / 2, in tiles so that both triangles stay in cache.
    const uint32_t tile = 64;
    std::vector<std::pair<uint32_t, uint32_t>> tiles;
    for (uint32_t bi = 0; bi < n; bi += tile)
      for (uint32_t bj = bi; bj < n; bj += tile) tiles.push_back({bi, bj});
    tbb::parallel_for(size_t(0), tiles.size(), [&](size_t k) {
      auto [bi, bj] = tiles[k];
      for (uint32_t i = bi; i < std::min(n, bi + tile); ++i)
        for (uint32_t j = std::max(bj, i + 1); j < std::min(n, bj + tile); ++j) {
          float& fij = out.f[size_t(i) * n + j];
          float& fji = out.f[size_t(j) * n + i];
          double g = 0.5 * (double(patches.area[i]) * fij + double(patches.area[j]) * fji);
          fij = float(g / patches.area[i]);
          fji = float(g / patches.area[j]);
        }
    });
    // The averaged rows no longer sum to each patch's own estimate r_i of the fraction that does not
    // escape (exact: 1 in a closed room); the reverse estimates of a small patch are the noisy ones.
    // A symmetric diagonal scaling F'_ij = x_i x_j F_ij keeps reciprocity exactly and restores the
    // row sums: symmetric Sinkhorn-Knopp, x_i <- x_i sqrt(r_i / (x_i (F x)_i)) (Knight 2008).
    std::vector<double> x(n, 1.0), fx(n);
    for (int iter = 0; iter < 100; ++iter) {
      tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
        const float* row = &out.f[size_t(i) * n];
        double sum = 0.0;
        for (uint32_t j = 0; j < n; ++j) sum += double(row[j]) * x[j];
        fx[i] = sum;
      });
      double worst = 0.0;
      for (uint32_t i = 0; i < n; ++i) {
        double current = x[i] * fx[i];
        if (current <= 0.0 || row_sum[i] <= 0.0) continue;
        worst = std::max(worst, std::abs(current - row_sum[i]) / row_sum[i]);
        x[i] *= std::sqrt(row_sum[i] / current);
      }
      if (worst < 1e-5) break;
    }
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      float* row = &out.f[size_t(i) * n];
      double sum = 0.0;
      for (uint32_t j = 0; j < n; ++j) sum += (row[j] = float(x[i] * x[j] * row[j]));
      if (sum > 1.0)  // float rounding only: keep the bound exact
        for (uint32_t j = 0; j < n; ++j) row[j] = float(row[j] / sum);
    });
  }
  return out;
}

// =============================================================================================
// Direct light on patches (CPU reference)
// =============================================================================================

std::vector<glm::vec3> direct_from_emitters(const FormFactors& f, const Patches& patches) {
  const uint32_t n = f.n;
  std::vector<glm::vec3> h(n, glm::vec3(0.0f));
  std::vector<uint32_t> emitters;
  for (uint32_t j = 0; j < n; ++j)
    if (glm::any(glm::greaterThan(patches.emission[j], glm::vec3(0.0f)))) emitters.push_back(j);
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
    glm::dvec3 sum(0.0);
    for (uint32_t j : emitters) sum += double(f(i, j)) * glm::dvec3(patches.emission[j]);
    h[i] = glm::vec3(sum * M_PI);
  });
  return h;
}

glm::vec3 light_irradiance(const Light& l, glm::vec3 p, glm::vec3 n, float eps, Ray* shadow) {
  const glm::vec3 to = l.type == Light::Type::kDirectional ? -glm::normalize(l.direction) : l.position - p;
  const float d2 = glm::dot(to, to);
  if (!(d2 > 0.0f)) return glm::vec3(0.0f);
  const glm::vec3 w = to / std::sqrt(d2);
  const float cosine = glm::dot(n, w);
  if (cosine <= 0.0f) return glm::vec3(0.0f);
  if (l.type == Light::Type::kDirectional) {
    *shadow = Ray{p, w, eps, 1e30f};
    return l.intensity * cosine;
  }
  float falloff = 1.0f;
  if (l.type == Light::Type::kCosine) falloff = std::max(0.0f, -glm::dot(glm::normalize(l.direction), w));
  if (l.type == Light::Type::kSpot) {
    const float cd = glm::dot(-w, glm::normalize(l.direction));
    const float co = std::cos(l.outer_cone), ci = std::cos(l.inner_cone);
    falloff = ci > co ? std::clamp((cd - co) / (ci - co), 0.0f, 1.0f) : (cd >= co ? 1.0f : 0.0f);
    falloff = falloff * falloff * (3.0f - 2.0f * falloff);
  }
  if (l.range > 0.0f && d2 > l.range * l.range) falloff = 0.0f;
  *shadow = Ray{p, to, eps, 1.0f - 1e-4f};  // t in units of |to|: stop short of the light
  return l.intensity * (falloff * cosine / d2);
}

std::vector<Light> emitter_lights(const Scene& scene, uint32_t count, uint64_t seed) {
  std::vector<uint32_t> tri;
  std::vector<double> cdf;
  double total = 0.0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const glm::vec3 le = scene.materials[scene.triangle_material[t]].emission;
    const double w = double(scene.area(t)) * std::max({le.r, le.g, le.b});
    if (!(w > 0.0)) continue;
    tri.push_back(t);
    total += w;
    cdf.push_back(total);
  }
  std::vector<Light> lights;
  if (tri.empty() || count == 0) return lights;
  const float eps = 1e-4f * scene.bounds.diagonal();
  Rng rng(seed, 0x656d6974);  // one Cranley-Patterson rotation of the whole point set
  const float shift_u = rng.uniform(), shift_v = rng.uniform();
  for (uint32_t k = 0; k < count; ++k) {
    // Stratified in the power CDF (first dimension), radical inverse in the second (Hammersley).
    double u = (double(k) + shift_u) / double(count);
    uint32_t bits = k;
    bits = (bits << 16) | (bits >> 16);
    bits = ((bits & 0x55555555u) << 1) | ((bits & 0xAAAAAAAAu) >> 1);
    bits = ((bits & 0x33333333u) << 2) | ((bits & 0xCCCCCCCCu) >> 2);
    bits = ((bits & 0x0F0F0F0Fu) << 4) | ((bits & 0xF0F0F0F0u) >> 4);
    bits = ((bits & 0x00FF00FFu) << 8) | ((bits & 0xFF00FF00u) >> 8);
    float v = float(bits) * 2.3283064e-10f + shift_v;
    v -= std::floor(v);
    const size_t e = std::min(size_t(std::upper_bound(cdf.begin(), cdf.end(), u * total) - cdf.begin()), tri.size() - 1);
    const double lo = e == 0 ? 0.0 : cdf[e - 1];
    const float ut = float(std::clamp((u * total - lo) / (cdf[e] - lo), 0.0, 1.0 - 1e-7));  // reused inside the triangle
    const uint32_t t = tri[e];
    const float r1 = std::sqrt(ut);
    const glm::vec3 q = (1.0f - r1) * scene.vertex(t, 0) + r1 * (1.0f - v) * scene.vertex(t, 1) + r1 * v * scene.vertex(t, 2);
    const Material& m = scene.materials[scene.triangle_material[t]];
    const glm::vec3 n = glm::normalize(scene.cross(t));
    // p(x) = (w_t / total) / A_t, so I = L / (count p) = L A_t total / (count w_t).
    const double w_t = cdf[e] - lo;
    const glm::vec3 intensity = m.emission * float(double(scene.area(t)) * total / (double(count) * w_t));
    for (int side = 0; side < (m.double_sided ? 2 : 1); ++side) {
      Light l;
      l.type = Light::Type::kCosine;
      l.name = "emitter sample";
      l.direction = side == 0 ? n : -n;
      l.position = q + eps * l.direction;
      l.intensity = intensity;
      lights.push_back(l);
    }
  }
  return lights;
}

std::vector<glm::vec3> direct_from_lights(const Patches& patches, const RayScene& rays, std::span<const Light> lights) {
  const uint32_t n = uint32_t(patches.size());
  std::vector<glm::vec3> h(n, glm::vec3(0.0f));
  const float eps = rays.epsilon();
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    std::vector<Ray> shadow;
    std::vector<glm::vec3> value;
    std::vector<uint8_t> visible;
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      shadow.clear();
      value.clear();
      const uint32_t b = patches.sample_begin[i], e = patches.sample_begin[i + 1];
      for (uint32_t q = b; q < e; ++q) {
        const glm::vec3 p = patches.sample_point[q], nq = patches.sample_normal[q];
        for (const Light& l : lights) {
          Ray ray;
          const glm::vec3 e_irr = light_irradiance(l, p, nq, eps, &ray);
          if (e_irr == glm::vec3(0.0f)) continue;
          shadow.push_back(ray);
          value.push_back(e_irr);
        }
      }
      visible.resize(shadow.size());
      rays.occluded(shadow, visible);
      glm::vec3 sum(0.0f);
      for (size_t k = 0; k < shadow.size(); ++k)
        if (visible[k]) sum += value[k];
      h[i] = sum / float(e - b);
    }
  });
  return h;
}

// =============================================================================================
// Stage 3: multi-bounce transport (paper 2.1, 3.1 step 3)
// =============================================================================================

namespace {

// y = M x for a dense row-major n x n matrix, rows in parallel.
void matvec(uint32_t n, const float* m, const double* x, double* y) {
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i) {
      const float* row = m + size_t(i) * n;
      double sum = 0.0;
      for (uint32_t j = 0; j < n; ++j) sum += double(row[j]) * x[j];
      y[i] = sum;
    }
  });
}

// Perron root of a non-negative matrix by power iteration from the all-ones vector; the estimate
// |A x| / |x| approaches it from below for non-negative A.
double spectral_radius(uint32_t n, const float* a, int iterations) {
  std::vector<double> x(n, 1.0), y(n);
  double rho = 0.0;
  for (int it = 0; it < iterations; ++it) {
    matvec(n, a, x.data(), y.data());
    double nx = 0.0, ny = 0.0;
    for (uint32_t i = 0; i < n; ++i) nx += x[i] * x[i], ny += y[i] * y[i];
    rho = nx > 0.0 ? std::sqrt(ny / nx) : 0.0;
    if (ny == 0.0) break;
    const double scale = 1.0 / std::sqrt(ny);
    for (uint32_t i = 0; i < n; ++i) x[i] = y[i] * scale;
  }
  return rho;
}

}  // namespace

Transport transport(const FormFactors& f, const Patches& patches, const TransportOptions& options) {
  assert(f.n == patches.size());
  const uint32_t n = f.n;
  const size_t nn = size_t(n) * n;
  Transport out;
  out.n = n;
  out.bounces = options.bounces;
  // Three results plus two work matrices alive at once.
  check_memory(uint64_t(5) * nn * sizeof(float), "the transport matrices (" + std::to_string(n) + " patches)");
  std::vector<float> a(nn), work(nn), power(nn);
  const auto t0 = std::chrono::steady_clock::now();
  for (int c = 0; c < 3; ++c) {
    // A_c = F diag(rho_c).
    tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) {
      for (uint32_t j = 0; j < n; ++j) a[size_t(i) * n + j] = f.f[size_t(i) * n + j] * patches.albedo[j][c];
    });
    out.spectral_radius[c] = spectral_radius(n, a.data(), 40);
    std::vector<float>& s = out.s[c];
    if (options.bounces == 0) {
      // The series converges only if the spectral radius is below 1 (Neumann series).
      if (out.spectral_radius[c] >= 1.0 - 1e-4)
        throw Error("the transport does not converge: spectral radius of F diag(albedo) is " +
                    std::to_string(out.spectral_radius[c]) + " in channel " + "RGB"[c] +
                    " (albedo 1 in a closed scene); lower the albedo or use --bounces K");
      // S = (I - A)^-1 A: one LU solve with A as the right-hand side (2/3 n^3 + 2 n^3 flops).
      s = a;
      for (size_t k = 0; k < nn; ++k) work[k] = -a[k];
      for (uint32_t i = 0; i < n; ++i) work[size_t(i) * n + i] += 1.0f;
      if (!linalg::solve_commuting(n, work.data(), s.data())) throw Error("the transport matrix I - A is singular");
      out.gflop += (2.0 / 3.0 + 2.0) * double(n) * n * n * 1e-9;
    } else if (options.bounces == 1) {
      s.assign(nn, 0.0f);
    } else {
      // Q_m = A + ... + A^m with m = k - 1, by binary powering from the top bit of m:
      // doubling Q_2m = Q_m + A^m Q_m, A^2m = (A^m)^2; increment Q_m+1 = A (I + Q_m), A^m+1 = A A^m.
      const uint32_t m = options.bounces - 1;
      int top = 31;
      while (!(m >> top & 1u)) --top;
      s = a;      // Q_1
      power = a;  // A^1
      for (int bit = top - 1; bit >= 0; --bit) {
        const bool last = bit == 0;  // the increment step below needs only A, not A^2m
        linalg::multiply(n, power.data(), s.data(), work.data());
        for (size_t k = 0; k < nn; ++k) s[k] += work[k];
        out.gflop += 2.0 * double(n) * n * n * 1e-9;
        if (!last) {
          linalg::multiply(n, power.data(), power.data(), work.data());
          std::swap(power, work);
          out.gflop += 2.0 * double(n) * n * n * 1e-9;
        }
        if (m >> bit & 1u) {
          for (uint32_t i = 0; i < n; ++i) s[size_t(i) * n + i] += 1.0f;  // I + Q_m
          linalg::multiply(n, a.data(), s.data(), work.data());
          std::swap(s, work);
          out.gflop += 2.0 * double(n) * n * n * 1e-9;
          if (bit > 0) {
            linalg::multiply(n, a.data(), power.data(), work.data());
            std::swap(power, work);
            out.gflop += 2.0 * double(n) * n * n * 1e-9;
          }
        }
      }
    }
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

namespace {
// Three dot products of one float row with three vectors. target_clones picks AVX-512, AVX2 or
// baseline SSE2 code at load time, so the default x86-64 build still uses the wide units.
__attribute__((target_clones("avx512f", "avx2", "default"))) void dot3(const float* row, const float* x0,
                                                                        const float* x1, const float* x2, uint32_t n,
                                                                        float out[3]) {
  float a = 0.0f, b = 0.0f, c = 0.0f;
#pragma omp simd reduction(+ : a, b, c)
  for (uint32_t j = 0; j < n; ++j) {
    a += row[j] * x0[j];
    b += row[j] * x1[j];
    c += row[j] * x2[j];
  }
  out[0] = a, out[1] = b, out[2] = c;
}

__attribute__((target_clones("avx512f", "avx2", "default"))) float dot1(const float* row, const float* x, uint32_t n) {
  float a = 0.0f;
#pragma omp simd reduction(+ : a)
  for (uint32_t j = 0; j < n; ++j) a += row[j] * x[j];
  return a;
}
}  // namespace

void multiply_dense(const Transport& t, std::span<const glm::vec3> x, std::span<glm::vec3> y) {
  assert(x.size() == t.n && y.size() == t.n);
  const uint32_t n = t.n;
  std::vector<float> xs[3];
  for (int c = 0; c < 3; ++c) {
    xs[c].resize(n);
    for (uint32_t j = 0; j < n; ++j) xs[c][j] = x[j][c];
  }
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
    for (uint32_t i = r.begin(); i != r.end(); ++i)
      for (int c = 0; c < 3; ++c) y[i][c] = dot1(t.s[c].data() + size_t(i) * n, xs[c].data(), n);
  });
}

std::vector<glm::vec3> classic_bounces(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1,
                                       uint32_t bounces) {
  const uint32_t n = f.n;
  assert(h1.size() == n);
  std::vector<glm::vec3> h(h1.begin(), h1.end());
  std::vector<float> b[3];  // reflected radiosity rho H per channel (structure of arrays for SIMD)
  for (auto& v : b) v.resize(n);
  std::vector<glm::vec3> next(n);
  for (uint32_t k = 0; k < bounces; ++k) {
    for (uint32_t j = 0; j < n; ++j)
      for (int c = 0; c < 3; ++c) b[c][j] = patches.albedo[j][c] * h[j][c];
    tbb::parallel_for(tbb::blocked_range<uint32_t>(0, n, 16), [&](const tbb::blocked_range<uint32_t>& r) {
      for (uint32_t i = r.begin(); i != r.end(); ++i) {
        float acc[3];
        dot3(f.f.data() + size_t(i) * n, b[0].data(), b[1].data(), b[2].data(), n, acc);
        next[i] = h1[i] + glm::vec3(acc[0], acc[1], acc[2]);
      }
    });
    std::swap(h, next);
  }
  return h;
}

// =============================================================================================
// Image metrics
// =============================================================================================

double patch_error(const Patches& p, std::span<const glm::vec3> exact, std::span<const glm::vec3> approx) {
  assert(exact.size() == approx.size() && exact.size() == p.size());
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < exact.size(); ++i) {
    const glm::dvec3 d = glm::dvec3(approx[i]) - glm::dvec3(exact[i]);
    num += p.area[i] * glm::dot(d, d);
    den += p.area[i] * glm::dot(glm::dvec3(exact[i]), glm::dvec3(exact[i]));
  }
  return den > 0.0 ? std::sqrt(num / den) : 0.0;
}

ImageError image_error(const std::vector<float>& image, const std::vector<float>& reference, int width, int height, float cap) {
  assert(image.size() == reference.size() && image.size() == size_t(width) * height * 3);
  ImageError e;
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < image.size(); ++i) {
    const double d = double(image[i]) - reference[i];
    num += d * d;
    den += double(reference[i]) * reference[i];
  }
  e.full = den > 0.0 ? std::sqrt(num / den) : 0.0;
  // 8 x 8 block means of the capped images (partial blocks at the borders average what they hold).
  const int bw = (width + 7) / 8, bh = (height + 7) / 8;
  std::vector<glm::dvec3> a(size_t(bw) * bh, glm::dvec3(0.0)), b(a.size(), glm::dvec3(0.0));
  std::vector<int> count(a.size(), 0);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const size_t k = size_t(y / 8) * bw + x / 8, p = (size_t(y) * width + x) * 3;
      for (int c = 0; c < 3; ++c) {
        a[k][c] += std::min(image[p + c], cap);
        b[k][c] += std::min(reference[p + c], cap);
      }
      count[k]++;
    }
  num = den = 0.0;
  for (size_t k = 0; k < a.size(); ++k) {
    const glm::dvec3 d = (a[k] - b[k]) / double(count[k]), r = b[k] / double(count[k]);
    num += glm::dot(d, d);
    den += glm::dot(r, r);
  }
  e.blocks = den > 0.0 ? std::sqrt(num / den) : 0.0;
  return e;
}

}  // namespace radiosity
