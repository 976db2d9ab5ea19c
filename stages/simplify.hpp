// simplify.hpp - the simplification's parts beside simplify() (stages/simplify.cpp, burial.cpp):
// its grid and automatic count, the polygon clipping it runs on, the burial test, and the
// comparison of two patch sets.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// A grid with cells of edge `cell` centred on the bounds, with at least half a cell of margin so that
// flat scenes (zero extent along an axis) still have one layer of voxels. Pre: extent / cell fits an int.
VoxelGrid make_grid(const Bounds& b, float cell);

constexpr float kAutoCellsPerDiagonal = 30.0f;
// The automatic count stops here (the budget search then targets it): measured on Sponza against
// the path tracer (RESULTS.md, "Sponza"), the image error falls from 15.5% at 1k patches to 8.4% at
// 3.7k and only to 7.9% at 8k, for 5x the precompute; the Cornell boxes' diagonal / 30 (about
// 2,000-2,300 patches) stays below it.
constexpr uint32_t kAutoMaxPatches = 4096;
constexpr float kBudgetTolerance = 0.10f;

// Splits the planar polygon `in` by the plane dot(n, x) = d (Sutherland-Hodgman): the part with
// dot(n, x) <= d goes to `below`, the rest to `above` (either may come out empty). A convex polygon
// gives convex parts with at most one corner more each; no limit on the number of corners.
void split_polygon(std::span<const glm::vec3> in, glm::vec3 n, float d, std::vector<glm::vec3>& below,
                   std::vector<glm::vec3>& above);
// Area of a planar polygon whose corners run counter-clockwise about the unit normal n.
double polygon_area(std::span<const glm::vec3> polygon, glm::vec3 n);

// Whether each point (with its surface's unit normal) is buried: inside or under other geometry,
// where no camera sees it (overlapping and interpenetrating meshes: a column standing in the floor,
// an arch running on into the wall). At least kBuriedHits of 16 cosine-distributed rays from the
// point hit the back of a surface; a point on a surface in the open sees front faces and the sky.
// Cost 4 rays for a point that 4 of them settle as open (two that do not meet a back face), else 16.
constexpr int kBuriedHits = 15;
// `clear`, when given, gets per point whether none of the rays cast met the back of a surface.
std::vector<uint8_t> buried_points(const RayScene& rays, std::span<const glm::vec3> points, std::span<const glm::vec3> normals,
                                   std::vector<uint8_t>* clear = nullptr);

// Leaves the buried parts of each element out of its sampling: its fan triangles are probed
// (buried_points: the centroid of a triangle under 1/256 of a cell face, else the centroid and 3
// points towards the corners), split in 4 where the probes disagree (at most 4 times), and each part
// weighs in fan_cdf its area times its unburied probes' share; the sample points are drawn again
// over what is left (the same strata and seed as simplify). An element buried whole keeps its
// sampling. Areas, pieces and the lookup stay as they are. Why: an element's light is the mean over
// its sampling, and the pixels show only what is not buried: a receiver that runs on into a wall
// would average in its dark buried part (RESULTS.md, "The transfer to the pixels", measures it).
// Returns the share of the elements' area left out. Cost 4 to 16 rays per probe. `visible`, when given,
// gets each element's share of its area still sampled (1 for an element untouched or buried whole).
// `first_look` > 0: an element of many small fan triangles is first probed at that many points over
// its area, and only probed fan by fan (a fan below the element's area / first_look at its centroid
// alone) when a ray of those meets the back of a surface. The
// patches take kPatchFirstLook (about an eighth of their cell apart), the receivers
// kReceiverFirstLook (a quarter of theirs, a sixteenth of the patches' at the default subdivision).
constexpr uint32_t kPatchFirstLook = 64, kReceiverFirstLook = 16;
double sample_unburied(Patches& patches, const RayScene& rays, uint64_t seed, std::vector<double>* visible = nullptr,
                       uint32_t first_look = 0);

// How far two patch sets are from being the same (the same scene at two tessellations: tests and
// `bench simplify`). Patches are matched in the order (voxel, normal, centre); `same` when the
// counts and cells agree and every matched pair has the same voxel and normal (within 1e-5 in the
// dot product). Then the largest differences: area relative to max(the patch's area, a cell face),
// centre in cells, albedo (length of the RGB difference).
struct PatchSetDifference {
  bool same = false;
  double area = 0.0, center = 0.0, albedo = 0.0;
};
PatchSetDifference compare_patch_sets(const Patches& a, const Patches& b);

// Element i's sample points: m strata of its sampling's area coordinate, one jittered point in
// each (Patches::sample), m = its share of sample_point; simplify and sample_unburied draw them.
void draw_samples(Patches& patches, uint32_t i, uint64_t seed);

}  // namespace radiosity
