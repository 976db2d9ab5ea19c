// radiosity.hpp - the public API of radiosity, one function per pipeline stage.
//
// The pipeline (after "Acceleration of the radiosity algorithm on GPUs", GraphiCon 2017, sec. 3):
//   load_scene      file (OBJ/MTL or glTF)          -> Scene      (formats/)
//   simplify        Scene                           -> Patches    (paper 3.1 step 1, voxelization)
//   transfer_weights Patches, point, normal         -> Transfer   (paper 3.2 step 4, patch -> scene)
//   form_factors    Patches, Scene                  -> FormFactors (paper 3.1 step 2, Embree)
//
// Conventions (../shared/REFERENCE.md): scene-linear RGB; MTL Kd / glTF baseColor are diffuse albedo;
// MTL Ke / glTF emissive are emitted radiance L, so an emitter's radiosity is B = pi L. A triangle's
// front is the side its counter-clockwise winding faces; a patch has one orientation.
//
// Errors: functions that read or write files throw radiosity::Error carrying the file and, where known,
// the line. Stages assert their invariants; their documented preconditions are the caller's job.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace radiosity {

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

// One error type for every I/O and CLI boundary. what() reads "file:line: message" (line omitted
// when 0), so the CLI prints it as the one error line.
class Error : public std::runtime_error {
 public:
  Error(const std::string& file, int line, const std::string& message);
  explicit Error(const std::string& message) : Error("", 0, message) {}
  std::string file;
  int line = 0;
};

// ---------------------------------------------------------------------------------------------
// Scene (structure of arrays)
// ---------------------------------------------------------------------------------------------

struct Material {
  std::string name;
  glm::vec3 albedo{0.8f};     // diffuse albedo in [0,1] per channel (Kd x mean(map_Kd))
  glm::vec3 emission{0.0f};   // emitted radiance (Ke), front face only unless double_sided
  bool double_sided = false;  // glTF doubleSided: an emitter emits from both faces
};

// Punctual lights (KHR_lights_punctual). Units: `intensity` is radiant intensity for point and spot
// lights (irradiance E = I cos(theta) / d^2 at distance d) and irradiance on a surface facing a
// directional light; both in the scene's linear RGB units, colour already multiplied in.
struct Light {
  enum class Type { kPoint, kSpot, kDirectional };
  Type type = Type::kPoint;
  std::string name;
  glm::vec3 position{0.0f};
  glm::vec3 direction{0.0f, 0.0f, -1.0f};  // where the light points (spot, directional)
  glm::vec3 intensity{1.0f};               // colour x intensity
  float range = 0.0f;                      // 0 = infinite
  float inner_cone = 0.0f;                 // spot cone half-angles, radians
  float outer_cone = 0.78539816f;
};

struct Camera {
  std::string name;
  glm::vec3 eye{0.0f}, target{0.0f, 0.0f, -1.0f}, up{0.0f, 1.0f, 0.0f};
  float yfov = 0.8f;    // vertical field of view, radians
  float aspect = 0.0f;  // width / height; 0 = take it from the image size
};

struct Bounds {
  glm::vec3 lo{0.0f}, hi{0.0f};
  glm::vec3 extent() const { return hi - lo; }
  float diagonal() const { return glm::length(hi - lo); }
};

struct Scene {
  std::string source;                    // file it was read from
  std::vector<glm::vec3> positions;      // per vertex
  std::vector<glm::vec3> normals;        // per vertex shading normals; empty if the file had none
  std::vector<glm::uvec3> triangles;     // vertex indices, counter-clockwise = front
  std::vector<uint32_t> triangle_material;  // per triangle, index into materials
  std::vector<uint32_t> triangle_group;     // per triangle, index into groups (OBJ g/o, glTF node)
  std::vector<std::string> groups;
  std::vector<Material> materials;
  std::vector<Light> lights;
  std::vector<Camera> cameras;
  Bounds bounds;
  std::vector<std::string> warnings;     // what the loader repaired (dropped faces, ...)

  size_t triangle_count() const { return triangles.size(); }
  glm::vec3 vertex(uint32_t t, int k) const { return positions[triangles[t][k]]; }
  // Geometric (unnormalised) normal: (b - a) x (c - a), length = 2 x area.
  glm::vec3 cross(uint32_t t) const;
  float area(uint32_t t) const { return 0.5f * glm::length(cross(t)); }
  float total_area() const;
};

// Reads an OBJ (+MTL) or glTF 2.0 (.gltf/.glb) file, chosen by extension.
// Post: every triangle has positive area, finite coordinates and a valid material; exact duplicate
// faces (same three positions, same winding, as in CornellBox-Original.obj) are dropped; every repair
// is counted in scene.warnings. Throws Error (file, line for OBJ) on a missing file, an unknown
// extension, malformed syntax, an index out of range, a NaN/inf coordinate, or a scene with no
// triangle left.
Scene load_scene(const std::string& path);
Scene load_obj(const std::string& path);
Scene load_gltf(const std::string& path);

// Drops zero-area and duplicate triangles, validates indices and materials and fills bounds; both
// loaders end with it. `file` names the source in errors and warnings.
void finish_scene(Scene& scene, const std::string& file);

// Mean colour of an image file in linear RGB (8-bit files are taken as sRGB-encoded and decoded
// first). Uses OpenImageIO. Throws Error when the file cannot be read.
glm::vec3 image_mean_linear(const std::string& path);

// ---------------------------------------------------------------------------------------------
// Stage 1: voxel simplification into patches (paper 3.1 step 1)
// ---------------------------------------------------------------------------------------------

// A regular grid over the (padded) scene bounds; voxel (x, y, z) has linear index x + nx (y + ny z).
struct VoxelGrid {
  glm::vec3 origin{0.0f};
  float cell = 1.0f;
  glm::ivec3 dims{1};
  glm::ivec3 cell_of(glm::vec3 p) const;  // clamped into the grid
  uint32_t linear(glm::ivec3 c) const { return uint32_t(c.x + dims.x * (c.y + dims.y * c.z)); }
  glm::ivec3 coords(uint32_t v) const {
    return {int(v % uint32_t(dims.x)), int(v / uint32_t(dims.x) % uint32_t(dims.y)),
            int(v / (uint32_t(dims.x) * uint32_t(dims.y)))};
  }
};

struct SimplifyOptions {
  // Target patch count; 0 = automatic: cells of edge diagonal / kAutoCellsPerDiagonal, which gives
  // about 2,000 patches on the Cornell box whatever its tessellation. The achieved count is within
  // kBudgetTolerance of the target when the scene has enough surface for it.
  uint32_t patch_budget = 0;
  // Pieces of surface inside one voxel join a patch when their normals are within this angle of the
  // patch's first piece; opposite sides of a thin wall (180 degrees) never join.
  float max_normal_angle_deg = 60.0f;
  uint32_t samples_per_patch = 16;  // points on the clipped geometry, for form factors / direct light
  uint64_t seed = 1;
};
constexpr float kAutoCellsPerDiagonal = 30.0f;
constexpr float kBudgetTolerance = 0.10f;

// Patches, structure of arrays; patch i's data sits at index i of each per-patch array.
struct Patches {
  VoxelGrid grid;
  std::vector<glm::vec3> center;    // area-weighted centroid of the clipped pieces
  std::vector<glm::vec3> normal;    // area-weighted mean geometric normal, unit length
  std::vector<float> area;          // clipped area
  std::vector<glm::vec3> albedo;    // area-weighted
  std::vector<glm::vec3> emission;  // area-weighted emitted radiance
  std::vector<uint32_t> voxel;      // linear voxel index; patches are sorted by it
  // The clipped geometry itself, as triangles: patch i owns [fan_begin[i], fan_begin[i+1]);
  // fan_cdf is the cumulative area within the patch, ending at 1.
  std::vector<uint32_t> fan_begin;
  std::vector<glm::vec3> fan_a, fan_b, fan_c;
  std::vector<float> fan_cdf;
  // Sample points on the actual clipped geometry, patch i owns [sample_begin[i], sample_begin[i+1]).
  std::vector<uint32_t> sample_begin;
  std::vector<glm::vec3> sample_point;
  std::vector<glm::vec3> sample_normal;  // geometric normal of the triangle the point lies on
  // Which patch each (triangle, voxel) piece went to: triangle t owns [piece_begin[t], piece_begin[t+1])
  // of piece_voxel / piece_patch, sorted by voxel. Maps a ray hit back to its patch.
  std::vector<uint32_t> piece_begin;
  std::vector<uint32_t> piece_voxel;
  std::vector<uint32_t> piece_patch;

  size_t size() const { return area.size(); }
  // Point of patch i at area coordinate u in [0, 1) (which triangle: cumulative area; inside it, u's
  // remainder and v as a uniform warp), with the geometric normal there. Uniform in area for
  // uniform (u, v); stratifying u stratifies the points over the patch.
  void sample(uint32_t i, float u, float v, glm::vec3& point, glm::vec3& normal) const;
  // Patch holding point p of triangle t (p on or very near t); UINT32_MAX if t has no piece.
  uint32_t patch_at(uint32_t triangle, glm::vec3 p) const;
  // Patches of one voxel: a contiguous range [first, last), empty when the voxel is unoccupied.
  std::pair<uint32_t, uint32_t> voxel_patches(uint32_t voxel) const;
};

// Voxelizes the scene into patches. Triangles are clipped to the voxels (Sutherland-Hodgman against
// the grid planes); inside each voxel the pieces are grouped by orientation (options above).
// Pre: scene passed finish_scene (non-empty, finite). Post: sum of patch areas == scene area (up to
// rounding), every patch has area > 0 and unit normal, at least one sample point.
Patches simplify(const Scene& scene, const SimplifyOptions& options);

// ---------------------------------------------------------------------------------------------
// Transfer from patches back to the full-resolution scene (paper 3.2 step 4)
// ---------------------------------------------------------------------------------------------

// Up to 8 patches with weights summing to 1 (or none when no patch of matching orientation is near).
struct Transfer {
  uint32_t count = 0;
  uint32_t patch[8] = {};
  float weight[8] = {};
};

// Weights to interpolate patch values at point p with normal n: trilinear over the 8 voxels around p,
// taking in each the patch whose normal is within SimplifyOptions::max_normal_angle_deg of n (so
// opposite orientations never mix) and whose plane passes within one cell of p; voxels without one
// drop out and the rest are renormalised. When none of the 8 qualifies, the nearest patch of matching
// orientation in the 3x3x3 block around p's voxel gets weight 1. Independent of the mesh's tessellation:
// a one-quad wall still shows the gradient. Reproduces a linear function of patch centres exactly
// where all eight voxels are fully covered by one plane.
Transfer transfer_weights(const Patches& patches, glm::vec3 p, glm::vec3 n,
                          float max_normal_angle_deg = 60.0f);

// Writes the patches as a coloured mesh (one square of the patch's area per patch, albedo as vertex
// colour, "v x y z r g b"), readable by MeshLab and Blender. Throws Error if the file cannot be written.
void write_patches_obj(const Patches& patches, const std::string& path);

// ---------------------------------------------------------------------------------------------
// Stage 2: form factors (paper 3.1 step 2)
// ---------------------------------------------------------------------------------------------

class RayScene;  // Embree, see visibility.hpp

struct FormFactorOptions {
  uint32_t rays_per_patch = 0;  // 0 = automatic: max(1024, 4 n); rounded up to a square number
  bool symmetrize = true;       // enforce reciprocity A_i F_ij = A_j F_ji (see form_factors)
  uint64_t seed = 1;
  bool progress = false;        // progress bar on stderr (the CLI sets it when stderr is a terminal)
};

// Dense n x n form factors, row-major: F(i, j) = fraction of the energy leaving patch i (diffusely,
// front side) that arrives at the front of patch j.
struct FormFactors {
  uint32_t n = 0;
  std::vector<float> f;  // n * n
  uint64_t rays = 0;     // rays cast
  uint64_t rays_back = 0;  // rays that hit the back of a surface (absorbed: patches are one-sided)
  float operator()(uint32_t i, uint32_t j) const { return f[size_t(i) * n + j]; }
};

// Estimator: cosine-weighted hemisphere shooting (Malley's method; Cohen & Wallace, "Radiosity and
// Realistic Image Synthesis", sec. 4.9.4): R rays leave patch i from points stratified over its
// clipped geometry, in a stratified cosine-weighted distribution around the local surface normal
// (positions and directions paired as a Latin hypercube); a ray that hits the front of patch j adds
// 1/R to F_ij. F_ij is then an unbiased estimate of the area-to-area form factor, with visibility
// exact (Embree on the full-resolution triangles), no singularity for touching patches, never
// negative, and row sums <= 1 by construction (a ray is counted once). Rays that hit a back face are
// absorbed: patches are one-sided.
// With symmetrize, each pair is replaced by the mean of its two estimates, G = (A_i F_ij + A_j F_ji)/2,
// F_ij = G / A_i, F_ji = G / A_j (exact reciprocity, lower variance); then a symmetric diagonal
// scaling F_ij <- x_i x_j F_ij (Sinkhorn-Knopp) brings every row sum back to the patch's own
// estimate of the energy that does not escape (1 in a closed room), keeping reciprocity exact.
// Deterministic for a seed, whatever the thread count (one RNG stream per patch).
// Throws Error when n x n floats would not fit in available memory (message suggests --patches).
FormFactors form_factors(const Patches& patches, const RayScene& rays,
                         const FormFactorOptions& options);

// Bytes the dense stages need for n patches, and the memory available now (/proc/meminfo).
size_t available_memory_bytes();
void check_memory(uint64_t bytes_needed, const std::string& what);

}  // namespace radiosity
