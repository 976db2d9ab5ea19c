// simplify.cpp - paper 3.1 step 1: the scene voxelized into patches. Triangles are clipped to the
// voxels (Sutherland-Hodgman), each voxel's pieces grouped by plane and cut along the walls that
// stand in it, so that the two sides of a thin wall never share a patch.
#include "radiosity.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <sys/resource.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <fstream>
#include <sstream>
#include <numeric>
#include <tuple>

#include "gl/shading.hpp"
#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "formats/scene.hpp"
#include "formats/texel.hpp"
#include "stages/simplify.hpp"

namespace radiosity {

// =============================================================================================
// Small shared tools
// =============================================================================================
namespace {

// A planar polygon, corners in order. Any number of corners: cutting a convex polygon by k planes
// adds up to k corners, and a real scene cuts a piece by as many walls as stand on it.
using Polygon = std::vector<glm::vec3>;

// Splits `in` by a plane given as the signed distance of each corner (Sutherland-Hodgman): corners
// at distance <= 0 go below, >= 0 above, and every edge that crosses gets its crossing point on
// both sides (passed through `snap`, which may put it exactly on an axis plane).
template <class Distance, class Snap>
void split(std::span<const glm::vec3> in, Distance distance, Snap snap, Polygon& below, Polygon& above) {
  below.clear();
  above.clear();
  const size_t n = in.size();
  if (n == 0) return;
  float db = distance(in[0]);
  for (size_t i = 0; i < n; ++i) {
    const glm::vec3 a = in[i], b = in[(i + 1) % n];
    const float da = db;
    db = distance(b);
    if (da <= 0.0f) below.push_back(a);
    if (da >= 0.0f) above.push_back(a);
    if ((da < 0.0f && db > 0.0f) || (da > 0.0f && db < 0.0f)) {
      glm::vec3 x = a + (b - a) * (da / (da - db));
      snap(x);
      below.push_back(x);
      above.push_back(x);
    }
  }
}

// Area of a planar polygon with unit normal n, and its centroid (fan triangulation).
float polygon_area(const glm::vec3* v, size_t count, glm::vec3 n, glm::vec3* centroid) {
  double area = 0.0;
  glm::dvec3 c(0.0);
  for (size_t k = 1; k + 1 < count; ++k) {
    double a = 0.5 * glm::dot(glm::cross(v[k] - v[0], v[k + 1] - v[0]), n);
    area += a;
    c += a * glm::dvec3(v[0] + v[k] + v[k + 1]) / 3.0;
  }
  if (centroid) *centroid = area > 0.0 ? glm::vec3(c / area) : v[0];
  return float(area);
}

}  // namespace

void split_polygon(std::span<const glm::vec3> in, glm::vec3 n, float d, std::vector<glm::vec3>& below,
                   std::vector<glm::vec3>& above) {
  split(in, [&](glm::vec3 x) { return glm::dot(n, x) - d; }, [](glm::vec3&) {}, below, above);
}

double polygon_area(std::span<const glm::vec3> polygon, glm::vec3 n) {
  return polygon.size() < 3 ? 0.0 : polygon_area(polygon.data(), polygon.size(), n, nullptr);
}

// =============================================================================================
// Stage 1: voxel simplification into patches (paper 3.1 step 1)
// =============================================================================================

glm::ivec3 VoxelGrid::cell_of(glm::vec3 p) const {
  glm::ivec3 c(glm::floor((p - origin) / cell));
  return glm::clamp(c, glm::ivec3(0), dims - 1);
}

namespace {

// One triangle's part inside one voxel (or, after the cut along walls, a part of that part).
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

// Appends pieces whose corners index `corners` to `all`, moving the corners along.
void append_pieces(Voxelization& all, std::span<const Piece> pieces, std::span<const glm::vec3> corners) {
  const uint32_t shift = uint32_t(all.corners.size());
  for (Piece p : pieces) {
    p.poly_begin += shift;
    all.pieces.push_back(p);
  }
  all.corners.insert(all.corners.end(), corners.begin(), corners.end());
}

}  // namespace

VoxelGrid make_grid(const Bounds& b, float cell) {
  VoxelGrid g;
  g.cell = cell;
  glm::vec3 e = b.extent();
  g.dims = glm::ivec3(glm::floor(e / cell)) + 1;
  g.origin = 0.5f * (b.lo + b.hi) - 0.5f * cell * glm::vec3(g.dims);
  return g;
}

namespace {

// Clips every triangle to the voxels it crosses: first into slabs along x, then each slab along y,
// then along z. Every piece of positive area is kept (a surface's slivers along cell faces depend on
// its tessellation; cut_and_group drops only whole surfaces below rounding size). O(T + pieces), in
// parallel over triangles; the sort by (voxel, triangle) makes it deterministic.
Voxelization voxelize(const Scene& scene, const VoxelGrid& grid) {
  const uint32_t nt = uint32_t(scene.triangles.size());
  struct Local {
    Voxelization out;
    Polygon rest[3], below[3], above[3];  // one set of buffers per axis of the recursion
  };
  tbb::enumerable_thread_specific<Local> local;
  tbb::parallel_for(tbb::blocked_range<uint32_t>(0, nt, 256), [&](const tbb::blocked_range<uint32_t>& r) {
    Local& lc = local.local();
    Voxelization& out = lc.out;
    Polygon tri(3);
    for (uint32_t t = r.begin(); t != r.end(); ++t) {
      glm::vec3 n = glm::normalize(scene.cross(t));
      for (int k = 0; k < 3; ++k) tri[k] = scene.vertex(t, k);
      const glm::ivec3 c0 = grid.cell_of(glm::min(tri[0], glm::min(tri[1], tri[2])));
      const glm::ivec3 c1 = grid.cell_of(glm::max(tri[0], glm::max(tri[1], tri[2])));
      // A piece of positive area in voxel `cell`, its corners appended.
      auto add_piece = [&](const Polygon& poly, glm::ivec3 cell) {
        Piece piece;
        piece.area = polygon_area(poly.data(), poly.size(), n, &piece.centroid);
        if (!(piece.area > 0.0f)) return;
        piece.voxel = grid.linear(cell);
        piece.triangle = t;
        piece.poly_begin = uint32_t(out.corners.size());
        piece.poly_count = uint32_t(poly.size());
        out.corners.insert(out.corners.end(), poly.begin(), poly.end());
        out.pieces.push_back(piece);
      };
      if (c0 == c1) {  // inside one voxel (a finely meshed scene's common case): the triangle is its piece
        add_piece(tri, c0);
        continue;
      }
      glm::ivec3 cell;
      // Slab split along `axis`; `rest` is what lies above the planes cut so far.
      auto slabs = [&](auto&& self, const Polygon& poly, int axis) -> void {
        Polygon& rest = lc.rest[axis];
        rest = poly;
        for (int i = c0[axis]; i <= c1[axis] && rest.size() >= 3; ++i) {
          const Polygon* part = &rest;
          if (i < c1[axis]) {
            const float plane = grid.origin[axis] + float(i + 1) * grid.cell;
            split(rest, [&](glm::vec3 x) { return x[axis] - plane; },
                  [&](glm::vec3& x) { x[axis] = plane; },  // exactly on the plane: neighbours share the edge
                  lc.below[axis], lc.above[axis]);
            std::swap(rest, lc.above[axis]);
            part = &lc.below[axis];
          }
          if (part->size() < 3) continue;
          cell[axis] = i;
          if (axis < 2) self(self, *part, axis + 1);
          else add_piece(*part, cell);
        }
      };
      slabs(slabs, tri, 0);
    }
  });
  Voxelization all;
  size_t pieces = 0, corners = 0;
  for (const Local& lc : local) pieces += lc.out.pieces.size(), corners += lc.out.corners.size();
  all.pieces.reserve(pieces);
  all.corners.reserve(corners);
  for (Local& lc : local) append_pieces(all, lc.out.pieces, lc.out.corners);
  tbb::parallel_sort(all.pieces.begin(), all.pieces.end(), [](const Piece& a, const Piece& b) {
    return a.voxel != b.voxel ? a.voxel < b.voxel : a.triangle < b.triangle;
  });
  return all;
}

// One surface of a voxel: the pieces that lie in one plane (within a quarter cell), face one way
// (within the angle) and emit the same radiance. Tessellation disappears here: a wall in 2 triangles
// and the same wall in 20,000 are one surface with the same plane and outline.
struct Surface {
  glm::vec3 normal;          // area-weighted mean, unit
  float offset;              // plane dot(normal, x) = offset through the area-weighted centroid
  std::vector<glm::vec3> hull;  // convex outline in that plane, counter-clockwise about the normal
  std::vector<uint32_t> cutters;  // surfaces that stand on this one (see cut_and_group)
  double area = 0.0;
};

// Convex hull of points projected onto the plane (n, offset), counter-clockwise about n (Andrew's
// monotone chain, O(m log m)). Fewer than three corners when the points are collinear.
std::vector<glm::vec3> plane_hull(std::span<const glm::vec3> points, glm::vec3 n, float offset) {
  glm::vec3 t, b;
  basis(n, t, b);  // t x b = n: counter-clockwise in (t, b) is counter-clockwise about n
  std::vector<glm::dvec2> p(points.size());
  for (size_t k = 0; k < points.size(); ++k) p[k] = {glm::dot(points[k], t), glm::dot(points[k], b)};
  auto turn = [](glm::dvec2 o, glm::dvec2 a, glm::dvec2 c) { return (a.x - o.x) * (c.y - o.y) - (a.y - o.y) * (c.x - o.x); };
  // Points well inside the octagon of the extremes along x, y and the diagonals cannot be corners
  // of the hull (Akl and Toussaint 1978): dropped before the sort. A finely meshed surface puts
  // thousands of corners in a voxel, nearly all inside. The margin (1e-9 of the extent squared,
  // far above the rounding of `turn`) keeps every point near the outline, so the hull is the same.
  if (p.size() > 16) {
    size_t e[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    // Directions in counter-clockwise order; the extreme point along each is a corner of the hull.
    const glm::dvec2 dir[8] = {{-1, 0}, {-1, -1}, {0, -1}, {1, -1}, {1, 0}, {1, 1}, {0, 1}, {-1, 1}};
    for (size_t k = 1; k < p.size(); ++k)
      for (int d = 0; d < 8; ++d)
        if (glm::dot(dir[d], p[k]) > glm::dot(dir[d], p[e[d]])) e[d] = k;
    std::vector<glm::dvec2> octagon;
    for (size_t i : e)
      if (octagon.empty() || (p[i] != octagon.back() && p[i] != octagon.front())) octagon.push_back(p[i]);
    const double extent = std::max(p[e[4]].x - p[e[0]].x, p[e[6]].y - p[e[2]].y), margin = 1e-9 * extent * extent;
    if (octagon.size() >= 3 && margin > 0.0) {
      std::erase_if(p, [&](glm::dvec2 q) {
        for (size_t i = 0; i < octagon.size(); ++i)
          if (!(turn(octagon[i], octagon[(i + 1) % octagon.size()], q) > margin)) return false;
        return true;
      });
    }
  }
  std::sort(p.begin(), p.end(), [](glm::dvec2 a, glm::dvec2 c) { return a.x != c.x ? a.x < c.x : a.y < c.y; });
  p.erase(std::unique(p.begin(), p.end()), p.end());
  std::vector<glm::dvec2> h(2 * p.size() + 1);
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {  // lower chain
    while (k >= 2 && turn(h[k - 2], h[k - 1], p[i]) <= 0.0) --k;
    h[k++] = p[i];
  }
  for (size_t i = p.size() - 1, lower = k + 1; i-- > 0;) {  // upper chain
    while (k >= lower && turn(h[k - 2], h[k - 1], p[i]) <= 0.0) --k;
    h[k++] = p[i];
  }
  if (k > 1) --k;  // the last point repeats the first
  std::vector<glm::vec3> out;
  if (p.size() < 3 || k < 3) return out;
  for (size_t i = 0; i < k; ++i) out.push_back(offset * n + float(h[i].x) * t + float(h[i].y) * b);
  return out;
}

// Signed distances of `points` to the plane (n, offset): their range.
std::pair<float, float> distance_range(std::span<const glm::vec3> points, glm::vec3 n, float offset) {
  float lo = INFINITY, hi = -INFINITY;
  for (const glm::vec3& x : points) {
    const float d = glm::dot(n, x) - offset;
    lo = std::min(lo, d), hi = std::max(hi, d);
  }
  return {lo, hi};
}

// Whether the segment a-b crosses the convex polygon `hull` of the plane (n, offset).
bool segment_crosses(glm::vec3 a, glm::vec3 b, const std::vector<glm::vec3>& hull, glm::vec3 n, float offset) {
  const float da = glm::dot(n, a) - offset, db = glm::dot(n, b) - offset;
  if ((da > 0.0f) == (db > 0.0f) || da == db) return false;
  const glm::vec3 x = a + (b - a) * (da / (da - db));
  for (size_t k = 0; k < hull.size(); ++k)
    if (glm::dot(glm::cross(hull[(k + 1) % hull.size()] - hull[k], x - hull[k]), n) < 0.0f) return false;
  return true;
}

// The pieces of one voxel after the cut along walls, each with its patch (numbered from 0 within the
// voxel). Corners are local to the voxel.
struct VoxelPatches {
  std::vector<Piece> pieces;
  std::vector<glm::vec3> corners;
  std::vector<uint32_t> patch;
  uint32_t patch_count = 0;
  // Per piece, PieceTable::kNoCut or its cut record (PieceTable's cut_*; plane indices local to
  // the voxel): set for the parts of a triangle that the walls sent to different patches.
  std::vector<uint32_t> cut;
  std::vector<uint32_t> cut_first, cut_count, cut_sides;
  std::vector<glm::vec4> cut_plane;
};

// Cuts and groups the pieces [first, last) of one voxel into patches:
// 1. Surfaces: a piece joins the first surface whose first piece has a normal within the angle, a
//    plane within a quarter cell (two parallel layers, such as the Cornell light 1 cm below the
//    ceiling, stay apart: merged, the layer behind would hide part of the patch) and the same emitted
//    radiance (an emitter's light must not spread over the surface around it).
// 2. Walls: surface W stands on surface P when it is steep to it (|n_P . n_W| <= 1/2), its plane
//    cuts P's outline and its outline reaches P's plane. Every piece of P is cut along the planes of
//    the walls that stand on P, so each part lies on one side of each wall (a floor under a wall
//    thinner than a voxel becomes one part on each side, and one under the wall).
// 3. Cells: the parts of P on the same sides of all its walls. A cell joins the first patch of P
//    whose first cell it can see: the segment between their centroids, lifted just off P, crosses no
//    wall's outline. Two sides of a thin wall never join (opposite normals), nor the rooms on its two
//    sides; a floor that only runs past the end of a wall stays one patch.
// 4. Small patches (below 1/32 of a cell face) join the voxel's largest patch facing the same way
//    that no wall separates from them (see below).
// Cost: O(p s + s^2 h + c^2 w + q^2 s h) for p pieces, s surfaces, hulls of h corners, c cells, w
// walls and q patches: linear in the pieces, since s, c, w and q follow the scene's shape within the
// voxel, not its tessellation.
void cut_and_group(const Scene& scene, const Voxelization& vox, size_t first, size_t last, float cos_max, float cell,
                   VoxelPatches& out) {
  const float eps = 1e-4f * cell, min_area = 1e-6f * cell * cell;  // smaller is rounding
  // A cell of the cut below a thousandth of a cell face (the end of a surface that runs a hair past
  // a wall) joins its surface's first patch instead of becoming a patch of its own: it could leak at
  // most that much area's light, and a patch that small only adds a noisy row to F.
  const float min_cell_area = 1e-3f * cell * cell;
  const size_t count = last - first;
  auto normal_of = [&](const Piece& p) { return glm::normalize(scene.cross(p.triangle)); };
  auto corners_of = [&](const Piece& p) { return std::span<const glm::vec3>(&vox.corners[p.poly_begin], p.poly_count); };

  // 1. Surfaces.
  struct Seed {
    glm::vec3 normal, point, emission;
  };
  std::vector<Seed> seeds;
  std::vector<uint32_t> surface_of(count);
  for (size_t k = 0; k < count; ++k) {
    const Piece& piece = vox.pieces[first + k];
    const glm::vec3 n = normal_of(piece);
    const glm::vec3 e = scene.materials[scene.triangle_material[piece.triangle]].emission;
    uint32_t s = 0;
    while (s < seeds.size() && !(glm::dot(seeds[s].normal, n) >= cos_max &&
                                 std::abs(glm::dot(piece.centroid - seeds[s].point, seeds[s].normal)) <= 0.25f * cell &&
                                 seeds[s].emission == e))
      ++s;
    if (s == seeds.size()) seeds.push_back({n, piece.centroid, e});
    surface_of[k] = s;
  }
  const uint32_t ns = uint32_t(seeds.size());
  std::vector<Surface> surfaces(ns);
  {
    std::vector<glm::dvec3> normal_sum(ns, glm::dvec3(0.0)), centroid_sum(ns, glm::dvec3(0.0));
    std::vector<double> area(ns, 0.0);
    std::vector<std::vector<glm::vec3>> points(ns);
    for (size_t k = 0; k < count; ++k) {
      const Piece& piece = vox.pieces[first + k];
      const uint32_t s = surface_of[k];
      normal_sum[s] += double(piece.area) * glm::dvec3(normal_of(piece));
      centroid_sum[s] += double(piece.area) * glm::dvec3(piece.centroid);
      area[s] += piece.area;
      const auto c = corners_of(piece);
      points[s].insert(points[s].end(), c.begin(), c.end());
    }
    for (uint32_t s = 0; s < ns; ++s) {
      const glm::dvec3 nsum = normal_sum[s];
      surfaces[s].normal = glm::length(nsum) > 0.0 ? glm::vec3(glm::normalize(nsum)) : seeds[s].normal;
      surfaces[s].offset = glm::dot(surfaces[s].normal, glm::vec3(centroid_sum[s] / area[s]));
      surfaces[s].hull = plane_hull(points[s], surfaces[s].normal, surfaces[s].offset);
      surfaces[s].area = area[s];
    }
  }

  // 2. Walls.
  for (uint32_t p = 0; p < ns; ++p) {
    Surface& sp = surfaces[p];
    if (sp.hull.empty()) continue;
    for (uint32_t w = 0; w < ns; ++w) {
      const Surface& sw = surfaces[w];
      if (w == p || sw.hull.empty() || std::abs(glm::dot(sp.normal, sw.normal)) > 0.5f) continue;
      const auto [lo, hi] = distance_range(sp.hull, sw.normal, sw.offset);
      if (!(lo < -eps && hi > eps)) continue;  // the wall's plane does not cut P
      const auto [wlo, whi] = distance_range(sw.hull, sp.normal, sp.offset);
      if (wlo > eps || whi < -eps) continue;  // the wall does not reach P's plane
      sp.cutters.push_back(w);
    }
  }

  // Cut every piece along its surface's walls; each part remembers its side of each wall (bit k for
  // wall k of the surface, kept as a byte string so that any number of walls works).
  struct Part {
    Piece piece;
    uint32_t surface;
    std::string sides;
  };
  std::vector<Part> parts, next;
  std::vector<glm::vec3> corners;  // of the parts made here
  Polygon below, above;
  auto add_part = [&](const Part& from, const Polygon& shape, float area, glm::vec3 centroid, char side) {
    Part part = from;
    part.piece.area = area;
    part.piece.centroid = centroid;
    part.piece.poly_begin = uint32_t(corners.size());
    part.piece.poly_count = uint32_t(shape.size());
    corners.insert(corners.end(), shape.begin(), shape.end());
    part.sides.push_back(side);
    next.push_back(std::move(part));
  };
  for (size_t k = 0; k < count; ++k) {
    // A surface below a millionth of a cell face is rounding (a triangle grazing the voxel): dropped.
    if (!(surfaces[surface_of[k]].area > min_area)) continue;
    Piece piece = vox.pieces[first + k];
    const auto c = corners_of(piece);
    piece.poly_begin = uint32_t(corners.size());
    corners.insert(corners.end(), c.begin(), c.end());
    parts.push_back({piece, surface_of[k], {}});
  }
  // Walls are applied one at a time to all parts of their surface (the k-th wall of each surface in
  // round k), so a part's side string grows by one byte per wall of its surface.
  size_t rounds = 0;
  for (const Surface& sf : surfaces) rounds = std::max(rounds, sf.cutters.size());
  for (size_t round = 0; round < rounds; ++round) {
    next.clear();
    for (const Part& part : parts) {
      const Surface& sf = surfaces[part.surface];
      if (round >= sf.cutters.size()) {
        next.push_back(part);
        continue;
      }
      const Surface& wall = surfaces[sf.cutters[round]];
      const glm::vec3 np = normal_of(part.piece);
      // Read before add_part appends to `corners` (which may move them).
      const std::span<const glm::vec3> poly(corners.data() + part.piece.poly_begin, part.piece.poly_count);
      const auto [lo, hi] = distance_range(poly, wall.normal, wall.offset);
      char side = 0;
      if (hi <= eps && lo >= -eps) side = glm::dot(wall.normal, part.piece.centroid) - wall.offset >= 0.0f ? 1 : 0;
      else if (lo >= -eps) side = 1;
      else if (hi <= eps) side = 0;
      else {
        split(poly, [&](glm::vec3 x) { return glm::dot(wall.normal, x) - wall.offset; }, [](glm::vec3&) {}, below, above);
        glm::vec3 cb, ca;
        const float ab = below.size() >= 3 ? polygon_area(below.data(), below.size(), np, &cb) : 0.0f;
        const float aa = above.size() >= 3 ? polygon_area(above.data(), above.size(), np, &ca) : 0.0f;
        if (ab > min_area && aa > min_area) {
          add_part(part, below, ab, cb, 0);
          add_part(part, above, aa, ca, 1);
          continue;
        }
        side = aa > ab ? 1 : 0;  // a rounding sliver on one side: the piece stays whole, area kept
      }
      Part whole = part;
      whole.sides.push_back(side);
      next.push_back(std::move(whole));
    }
    std::swap(parts, next);
  }

  // 3. Cells, in a canonical order (surface, then sides), and the patches that join them.
  std::vector<uint32_t> order(parts.size());
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(), [&](uint32_t a, uint32_t b) {
    if (parts[a].surface != parts[b].surface) return parts[a].surface < parts[b].surface;
    if (parts[a].sides != parts[b].sides) return parts[a].sides < parts[b].sides;
    return a < b;
  });
  struct Cell {
    uint32_t surface;
    const std::string* sides;
    glm::dvec3 centroid_sum{0.0};
    double area = 0.0;
    uint32_t patch = 0;
  };
  std::vector<Cell> cells;
  std::vector<uint32_t> cell_of(parts.size());
  for (uint32_t i : order) {
    const Part& part = parts[i];
    if (cells.empty() || cells.back().surface != part.surface || *cells.back().sides != part.sides)
      cells.push_back({part.surface, &part.sides});
    cells.back().centroid_sum += double(part.piece.area) * glm::dvec3(part.piece.centroid);
    cells.back().area += part.piece.area;
    cell_of[i] = uint32_t(cells.size() - 1);
  }
  std::vector<uint32_t> seed_cells;  // first cell of each patch
  for (size_t c = 0; c < cells.size(); ++c) {
    Cell& cl = cells[c];
    const Surface& sf = surfaces[cl.surface];
    const glm::vec3 lift = 1e-3f * cell * sf.normal;  // just above P, so a wall standing on it is crossed
    const glm::vec3 a = glm::vec3(cl.centroid_sum / cl.area) + lift;
    uint32_t patch = UINT32_MAX;
    for (uint32_t q = 0; q < seed_cells.size() && patch == UINT32_MAX; ++q) {
      const Cell& seed = cells[seed_cells[q]];
      if (seed.surface != cl.surface) continue;
      if (!(cl.area > min_cell_area)) {  // a sliver of the cut: not a room of its own
        patch = seed.patch;
        break;
      }
      const glm::vec3 b = glm::vec3(seed.centroid_sum / seed.area) + lift;
      bool blocked = false;
      for (size_t w = 0; w < sf.cutters.size() && !blocked; ++w) {
        if ((*seed.sides)[w] == (*cl.sides)[w]) continue;
        const Surface& wall = surfaces[sf.cutters[w]];
        blocked = segment_crosses(a, b, wall.hull, wall.normal, wall.offset);
      }
      if (!blocked) patch = seed.patch;
    }
    if (patch == UINT32_MAX) {
      patch = uint32_t(seed_cells.size());
      seed_cells.push_back(uint32_t(c));
    }
    cl.patch = patch;
  }

  // 4. Small patches join a large one. Real models hold many small surfaces in a voxel (trim,
  // mouldings, the ends of beams: on Sponza half the patches held 3% of the area); as patches of
  // their own they cost as much as any other and change nothing a cell away. A patch below
  // kSmallPatch of a cell face joins the largest patch of the voxel that faces the same way (within
  // the angle), emits the same and sees it past every wall standing across the way.
  uint32_t patch_count = uint32_t(seed_cells.size());
  std::vector<uint32_t> final_patch(patch_count);
  std::iota(final_patch.begin(), final_patch.end(), 0u);
  if (patch_count > 1) {
    constexpr float kSmallPatch = 1.0f / 32.0f;
    std::vector<double> area(patch_count, 0.0);
    std::vector<glm::dvec3> centroid(patch_count, glm::dvec3(0.0)), normal(patch_count, glm::dvec3(0.0));
    for (const Cell& cl : cells) {
      area[cl.patch] += cl.area;
      centroid[cl.patch] += cl.centroid_sum;
      normal[cl.patch] += cl.area * glm::dvec3(surfaces[cl.surface].normal);
    }
    // Per patch: unit normal, emission, and centroid lifted just off the surface (as in step 3).
    std::vector<glm::vec3> unit(patch_count), emission(patch_count), lifted(patch_count);
    for (uint32_t q = 0; q < patch_count; ++q) {
      unit[q] = glm::vec3(glm::normalize(normal[q]));
      emission[q] = seeds[cells[seed_cells[q]].surface].emission;
      lifted[q] = glm::vec3(centroid[q] / area[q]) + 1e-3f * cell * unit[q];
    }
    auto small = [&](uint32_t q) { return area[q] < kSmallPatch * cell * cell; };
    uint32_t merged = 0;
    for (uint32_t q = 0; q < patch_count; ++q) {
      if (!small(q)) continue;
      const glm::vec3 nq = unit[q], a = lifted[q];
      uint32_t best = UINT32_MAX;
      for (uint32_t p = 0; p < patch_count; ++p) {
        if (small(p) || (best != UINT32_MAX && area[p] <= area[best])) continue;
        if (glm::dot(unit[p], nq) < cos_max || emission[p] != emission[q]) continue;
        const glm::vec3 b = lifted[p];
        bool blocked = false;
        for (uint32_t w = 0; w < ns && !blocked; ++w)
          blocked = !surfaces[w].hull.empty() && std::abs(glm::dot(surfaces[w].normal, nq)) <= 0.5f &&
                    segment_crosses(a, b, surfaces[w].hull, surfaces[w].normal, surfaces[w].offset);
        if (!blocked) best = p;
      }
      if (best != UINT32_MAX) final_patch[q] = best, ++merged;
    }
    if (merged) {  // number the patches that remain in their order
      std::vector<uint32_t> renumber(patch_count, UINT32_MAX);
      uint32_t next_patch = 0;
      for (uint32_t q = 0; q < patch_count; ++q)
        if (final_patch[q] == q) renumber[q] = next_patch++;
      for (uint32_t q = 0; q < patch_count; ++q) final_patch[q] = renumber[final_patch[q]];
      patch_count = next_patch;
    }
  }

  out.pieces.clear();
  out.corners = std::move(corners);
  out.patch.clear();
  for (uint32_t i = 0; i < parts.size(); ++i) {
    out.pieces.push_back(parts[i].piece);
    out.patch.push_back(final_patch[cells[cell_of[i]].patch]);
  }
  out.patch_count = patch_count;

  // 5. Cut records: where the walls sent the parts of one triangle to different patches, a point of
  // that triangle belongs to the part whose side of each wall it is on (PieceTable::at). All parts
  // of a triangle in a voxel come from its one piece, so they share its surface's walls.
  out.cut.assign(parts.size(), PieceTable::kNoCut);
  std::vector<uint32_t> by_triangle(parts.size());
  std::iota(by_triangle.begin(), by_triangle.end(), 0u);
  std::sort(by_triangle.begin(), by_triangle.end(), [&](uint32_t a, uint32_t b) {
    return parts[a].piece.triangle != parts[b].piece.triangle ? parts[a].piece.triangle < parts[b].piece.triangle : a < b;
  });
  for (size_t r = 0; r < by_triangle.size();) {
    size_t end = r + 1;
    bool several = false;
    while (end < by_triangle.size() && parts[by_triangle[end]].piece.triangle == parts[by_triangle[r]].piece.triangle) {
      several |= out.patch[by_triangle[end]] != out.patch[by_triangle[r]];
      ++end;
    }
    if (several) {
      const Surface& sf = surfaces[parts[by_triangle[r]].surface];
      const uint32_t count = uint32_t(std::min<size_t>(sf.cutters.size(), 32));
      const uint32_t first = uint32_t(out.cut_plane.size());
      for (uint32_t w = 0; w < count; ++w) {
        const Surface& wall = surfaces[sf.cutters[w]];
        out.cut_plane.push_back(glm::vec4(wall.normal, wall.offset));
      }
      for (size_t q = r; q < end; ++q) {
        const std::string& sides = parts[by_triangle[q]].sides;
        uint32_t mask = 0;
        for (uint32_t w = 0; w < count && w < sides.size(); ++w) mask |= uint32_t(sides[w] != 0) << w;
        out.cut[by_triangle[q]] = uint32_t(out.cut_first.size());
        out.cut_first.push_back(first);
        out.cut_count.push_back(count);
        out.cut_sides.push_back(mask);
      }
    }
    r = end;
  }
}

// Cuts and groups every voxel (cut_and_group), in parallel over voxels; returns the patch of every
// piece of the new voxelization, patches numbered in voxel order. O(pieces) plus the sort of voxelize.
// The cut records of the pieces after group_voxels (PieceTable's cut_*, plane indices global).
struct PieceCuts {
  std::vector<uint32_t> cut;  // per piece of the voxelization, kNoCut or a record
  std::vector<uint32_t> first, count, sides;
  std::vector<glm::vec4> plane;
};

std::vector<uint32_t> group_voxels(const Scene& scene, Voxelization& vox, float cos_max, float cell, uint32_t* patch_count,
                                   PieceCuts* cuts) {
  std::vector<size_t> run_begin;  // first piece of each occupied voxel
  for (size_t i = 0; i < vox.pieces.size(); ++i)
    if (i == 0 || vox.pieces[i].voxel != vox.pieces[i - 1].voxel) run_begin.push_back(i);
  run_begin.push_back(vox.pieces.size());
  const size_t runs = run_begin.size() - 1;
  std::vector<VoxelPatches> result(runs);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, runs, 16), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t v = r.begin(); v != r.end(); ++v) cut_and_group(scene, vox, run_begin[v], run_begin[v + 1], cos_max, cell, result[v]);
  });
  // The voxels' results joined in voxel order: each voxel's place in every joined array from a prefix
  // sum, then the copies in parallel (a serial join of 400,000 pieces cost as much as the grouping).
  struct Offsets {
    size_t piece = 0, corner = 0, record = 0, plane = 0;
    uint32_t patch = 0;
  };
  std::vector<Offsets> at(runs + 1);
  for (size_t v = 0; v < runs; ++v) {
    const VoxelPatches& vp = result[v];
    at[v + 1] = {at[v].piece + vp.pieces.size(), at[v].corner + vp.corners.size(), at[v].record + vp.cut_first.size(),
                 at[v].plane + vp.cut_plane.size(), at[v].patch + vp.patch_count};
  }
  const Offsets& total = at[runs];
  Voxelization all;
  all.pieces.resize(total.piece);
  all.corners.resize(total.corner);
  std::vector<uint32_t> patch_of(total.piece);
  *cuts = PieceCuts{};
  cuts->cut.resize(total.piece);
  cuts->first.resize(total.record);
  cuts->count.resize(total.record);
  cuts->sides.resize(total.record);
  cuts->plane.resize(total.plane);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, runs, 64), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t v = r.begin(); v != r.end(); ++v) {
      VoxelPatches& vp = result[v];
      const Offsets& o = at[v];
      for (size_t k = 0; k < vp.pieces.size(); ++k) {
        Piece p = vp.pieces[k];
        p.poly_begin += uint32_t(o.corner);
        all.pieces[o.piece + k] = p;
        patch_of[o.piece + k] = o.patch + vp.patch[k];
        cuts->cut[o.piece + k] = vp.cut[k] == PieceTable::kNoCut ? vp.cut[k] : uint32_t(o.record) + vp.cut[k];
      }
      std::copy(vp.corners.begin(), vp.corners.end(), all.corners.begin() + std::ptrdiff_t(o.corner));
      for (size_t k = 0; k < vp.cut_first.size(); ++k) {
        cuts->first[o.record + k] = uint32_t(o.plane) + vp.cut_first[k];
        cuts->count[o.record + k] = vp.cut_count[k];
        cuts->sides[o.record + k] = vp.cut_sides[k];
      }
      std::copy(vp.cut_plane.begin(), vp.cut_plane.end(), cuts->plane.begin() + std::ptrdiff_t(o.plane));
      vp = VoxelPatches{};
    }
  });
  const uint32_t next = total.patch;
  vox = std::move(all);
  *patch_count = next;
  return patch_of;
}

}  // namespace

// What one clipped piece of a triangle reflects and how much of it is there (alpha masks): its mean
// albedo over the covered part (a patch on the red stripe of a banner reflects red) and the covered
// fraction of its area under an alpha mask (a leaf card at 40% coverage carries 40% of its area).
// Each fan triangle of the piece is cut into an L x L lattice of equal sub-triangles whose centroids
// sample the material (Scene::albedo_at / covered_at, bilinear as the GL pass), L its longest edge in
// texels (a step of at most a texel, a quarter texel under a mask; at most 16, 256 points). Plain
// materials: theirs, fully covered.
struct PieceSurface {
  glm::dvec3 albedo;
  double coverage;
};
namespace {
PieceSurface piece_surface(const Scene& scene, const Piece& p, const std::vector<glm::vec3>& corners) {
  const Material& m = scene.materials[scene.triangle_material[p.triangle]];
  const int texture = m.albedo_texture >= 0 ? m.albedo_texture : m.masked ? m.alpha_texture : -1;
  const PieceSurface plain{glm::dvec3(m.albedo), m.masked ? double(scene.covered_at(p.triangle, 0.25f, 0.25f)) : 1.0};
  if (texture < 0 || scene.texcoords.empty()) return plain;
  const Texture& tex = scene.textures[size_t(texture)];
  // Barycentrics (u, v) of a point of the triangle's plane: x = a + u (b - a) + v (c - a).
  const glm::vec3 a = scene.vertex(p.triangle, 0), e1 = scene.vertex(p.triangle, 1) - a, e2 = scene.vertex(p.triangle, 2) - a;
  const float d11 = glm::dot(e1, e1), d12 = glm::dot(e1, e2), d22 = glm::dot(e2, e2), det = d11 * d22 - d12 * d12;
  if (!(det > 0.0f)) return plain;
  auto bary = [&](glm::vec3 x) {
    const glm::vec3 d = x - a;
    const float b1 = glm::dot(d, e1), b2 = glm::dot(d, e2);
    return glm::vec2((d22 * b1 - d12 * b2) / det, (d11 * b2 - d12 * b1) / det);
  };
  // Texel coordinates of barycentric (u, v).
  const glm::vec2 texels(float(tex.width), float(tex.height));
  const glm::vec2 t0 = scene.texcoord(p.triangle, 0) * texels, t1 = scene.texcoord(p.triangle, 1) * texels - t0,
                  t2 = scene.texcoord(p.triangle, 2) * texels - t0;
  auto texel_of = [&](glm::vec2 b) { return t0 + b.x * t1 + b.y * t2; };
  glm::dvec3 sum(0.0);
  double covered = 0.0, weight = 0.0, piece_area = 0.0;
  const glm::vec3* poly = &corners[p.poly_begin];
  const glm::vec2 q0 = bary(poly[0]);
  for (uint32_t k = 1; k + 1 < p.poly_count; ++k) {
    const glm::vec2 q1 = bary(poly[k]) - q0, q2 = bary(poly[k + 1]) - q0;
    const double area = 0.5 * std::abs(double(q1.x) * q2.y - double(q1.y) * q2.x);  // in barycentric units
    if (!(area > 0.0)) continue;
    const glm::vec2 x0 = texel_of(q0), x1 = texel_of(q0 + q1), x2 = texel_of(q0 + q2);
    const float longest = std::max({glm::length(x1 - x0), glm::length(x2 - x0), glm::length(x2 - x1)});
    // A mask's edge is sharp (alpha crosses the cutoff inside a texel): 4 steps a texel there.
    const float per_texel = m.masked ? 4.0f : 1.0f;
    const int level = std::isfinite(longest) ? std::clamp(int(std::ceil(per_texel * longest)), 1, 16) : 1;
    // The L^2 sub-triangles of the lattice: upright (i, j) with centroid at ((i + 1/3), (j + 1/3)) / L
    // and inverted ones at ((i + 2/3), (j + 2/3)) / L, in the fan triangle's own coordinates.
    glm::dvec3 tri(0.0);
    int count = 0, inside = 0;
    for (int i = 0; i < level; ++i)
      for (int j = 0; i + j < level; ++j)
        for (int up = 0; up < 2; ++up) {
          if (up == 1 && i + j + 1 >= level) continue;
          const float s1 = (float(i) + (up ? 2.0f : 1.0f) / 3.0f) / float(level), s2 = (float(j) + (up ? 2.0f : 1.0f) / 3.0f) / float(level);
          const glm::vec2 b = q0 + s1 * q1 + s2 * q2;
          ++count;
          if (m.masked && !scene.covered_at(p.triangle, b.x, b.y)) continue;
          ++inside;
          // Unmasked and textured (the common case): the texture at the point's uv directly.
          tri += m.masked || m.albedo_texture < 0 ? glm::dvec3(scene.albedo_at(p.triangle, b.x, b.y))
                                                 : glm::dvec3(m.albedo_factor) * glm::dvec3(sample_albedo(tex, (x0 + s1 * (x1 - x0) + s2 * (x2 - x0)) / texels));
        }
    if (inside) sum += area * tri / double(inside);
    covered += area * double(inside) / double(count);
    weight += area * (inside ? 1.0 : 0.0);
    piece_area += area;
  }
  return {weight > 0.0 ? glm::min(sum / weight, glm::dvec3(1.0)) : glm::dvec3(m.albedo), piece_area > 0.0 ? covered / piece_area : plain.coverage};
}
}  // namespace

void draw_samples(Patches& p, uint32_t i, uint64_t seed) {
  const uint32_t b = p.sample_begin[i], m = p.sample_begin[i + 1] - b;
  Rng rng(seed, i);
  for (uint32_t s = 0; s < m; ++s) {
    const float u = (float(s) + rng.uniform()) / float(m), v = rng.uniform();
    p.sample(i, u, v, p.sample_point[b + s], p.sample_normal[b + s]);
  }
}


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
  // Attempts: the automatic cell, then (for a budget or the automatic cap) up to 8 secant steps.
  Progress progress("simplify", options.cell > 0.0f ? 1 : options.patch_budget ? 8 : 9, options.progress);
  PieceCuts cuts;
  auto attempt = [&](float c) {
    progress.advance();
    grid = make_grid(scene.bounds, c);
    vox = voxelize(scene, grid);
    patch_of = group_voxels(scene, vox, cos_max, c, &n, &cuts);
  };
  // Automatic: cells of diagonal / 30, unless that makes more than kAutoMaxPatches patches (a scene
  // with much surface per voxel, like Sponza: over 15k); then the budget search below targets that many.
  double target = options.patch_budget;
  if (options.cell > 0.0f) {  // an explicit cell (the final gather's receivers): one attempt
    attempt(std::max(min_cell, options.cell));
    target = 0;
  } else if (target == 0) {
    attempt(cell);
    if (n > kAutoMaxPatches) target = kAutoMaxPatches;
  }
  if (target > 0) {
    // Start from the area law (n = area / cell^2), for an automatic cap as for an explicit budget,
    // so both take the same path to the same count. On Sponza the count falls slowly with the cell
    // (many surfaces per voxel): 4,000 patches need cells of about 4 m.
    cell = std::max(min_cell, float(std::sqrt(total_area / target)));
    // The best attempt so far is swapped aside as it is made (the next attempt overwrites what it
    // leaves), not made again at the end: one attempt fewer (Sponza's search ends on a jump of the
    // count, 4,491 at 4.13 m and 3,662 at 4.32 m, and takes the best of its steps).
    struct Kept {
      VoxelGrid grid;
      Voxelization vox;
      std::vector<uint32_t> patch_of;
      PieceCuts cuts;
      uint32_t n = 0;
    } best;
    auto swap_best = [&] {
      std::swap(best.grid, grid), std::swap(best.vox, vox), std::swap(best.patch_of, patch_of);
      std::swap(best.cuts, cuts), std::swap(best.n, n);
    };
    double best_error = INFINITY;
    std::vector<float> tried;
    for (int iter = 0; iter < 8; ++iter) {
      attempt(cell);
      tried.push_back(cell);
      double error = std::abs(double(n) - target) / target;
      const uint32_t count = n;
      if (error < best_error) {
        best_error = error;
        swap_best();
      }
      if (error <= kBudgetTolerance * 0.5 || count == 0) break;
      cell = std::max(min_cell, float(cell * std::sqrt(double(count) / target)));
      // A step back to within 1% of a cell tried already (about 2% in the count, under the
      // tolerance) finds nothing new but the jump the steps straddle: the count is a step function
      // of the cell (the grid moves with it). Sponza's search went 4.13 m (4,491), 4.32 (3,662),
      // 4.08 (4,622), 4.34 (3,637), 4.09 (4,588) and kept the first: it now stops before 4.08.
      if (std::any_of(tried.begin(), tried.end(), [&](float c) { return std::abs(cell - c) <= 0.01f * c; })) break;
    }
    swap_best();  // the best attempt back in place (the first always is one)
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
    // Each piece's own albedo and coverage (its texture and mask where it lies), in parallel: the
    // costly part. A piece keeps at least 1/1000 of its area, so that a patch wholly in a mask's
    // holes stays a valid (nearly absent) patch.
    std::vector<PieceSurface> surface(vox.pieces.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, vox.pieces.size(), 256), [&](const tbb::blocked_range<size_t>& r) {
      for (size_t k = r.begin(); k < r.end(); ++k) surface[k] = piece_surface(scene, vox.pieces[k], vox.corners);
    });
    for (size_t k = 0; k < vox.pieces.size(); ++k) {
      const Piece& p = vox.pieces[k];
      const uint32_t i = patch_of[k];
      const Material& m = scene.materials[scene.triangle_material[p.triangle]];
      const double w = p.area * std::max(surface[k].coverage, 1e-3);
      a[i] += w;
      c[i] += w * glm::dvec3(p.centroid);
      nn[i] += w * glm::dvec3(glm::normalize(scene.cross(p.triangle)));
      al[i] += w * surface[k].albedo;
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
        out.fan_triangle.push_back(p.triangle);
        out.fan_cdf.push_back(float(cum));
      }
    }
    assert(out.fan_a.size() > first);
    for (size_t f = first; f < out.fan_cdf.size(); ++f) out.fan_cdf[f] = float(out.fan_cdf[f] / cum);
    out.fan_cdf.back() = 1.0f;
    out.fan_begin[i + 1] = uint32_t(out.fan_a.size());
  }

  // Which patch each (triangle, voxel) piece went to, per triangle and sorted by voxel (pieces are
  // sorted by voxel already), with the cut records of triangles cut along walls (PieceTable).
  const uint32_t nt = uint32_t(scene.triangles.size());
  PieceTable& table = out.pieces;
  table.begin.assign(nt + 1, 0);
  for (const Piece& p : vox.pieces) table.begin[p.triangle + 1]++;
  std::partial_sum(table.begin.begin(), table.begin.end(), table.begin.begin());
  table.voxel.resize(vox.pieces.size());
  table.element.resize(vox.pieces.size());
  table.cut.resize(vox.pieces.size());
  {
    std::vector<uint32_t> fill(table.begin.begin(), table.begin.end() - 1);
    for (size_t k = 0; k < vox.pieces.size(); ++k) {
      const uint32_t at = fill[vox.pieces[k].triangle]++;
      table.voxel[at] = vox.pieces[k].voxel;
      table.element[at] = patch_of[k];
      table.cut[at] = cuts.cut[k];
    }
  }
  table.cut_first = std::move(cuts.first);
  table.cut_count = std::move(cuts.count);
  table.cut_sides = std::move(cuts.sides);
  table.cut_plane = std::move(cuts.plane);

  const uint32_t m = std::max(1u, options.samples_per_patch);
  out.sample_begin.resize(n + 1);
  for (uint32_t i = 0; i <= n; ++i) out.sample_begin[i] = i * m;
  out.sample_point.resize(size_t(n) * m);
  out.sample_normal.resize(size_t(n) * m);
  tbb::parallel_for(uint32_t(0), n, [&](uint32_t i) { draw_samples(out, i, options.seed); });
  return out;
}


uint32_t PieceTable::at(const VoxelGrid& grid, uint32_t triangle, glm::vec3 p) const {
  shading::Shading s = shading::over(*this, grid);  // gl/shading.glsl's receiver_at: the GL pass's rule
  return s.receiver_at(triangle, p);
}

uint32_t Patches::patch_at(uint32_t triangle, glm::vec3 p) const { return pieces.at(grid, triangle, p); }

}  // namespace radiosity
