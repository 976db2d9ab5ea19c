// radiosity.hpp - the library's face: the data each stage of the method passes on, and one function
// per stage with its contract, in the order of the paper ("Acceleration of the radiosity algorithm on
// GPUs", GraphiCon 2017, sec. 3). radiosity.cpp runs them in that order (precompute, and one frame);
// each stage's internals and test hooks sit in a header of its own beside its file (stages/*.hpp).
//
// The precompute (depends on geometry and materials only):
//   load_scene      file (OBJ/MTL or glTF)          -> Scene        (formats/)
//   simplify        Scene                           -> Patches      (3.1 step 1, voxelization)
//   form_factors    Patches, Scene                  -> FormFactors  (3.1 step 2, Embree)
//   transport       FormFactors, Patches            -> Transport    (3.1 step 3, multi-bounce S)
//   compress        Transport, Patches              -> CompressedTransport (3.1 steps 4-6)
//   make_receivers  Patches, Scene                  -> Receivers    (3.2 step 4: where pixels take light from)
//   write_radz      all of it                       -> .radz file   (formats/RADZ.md)
// One frame (depends on the lights):
//   direct_from_lights  Patches, lights             -> incident1    (3.2 steps 1-2)
//   multiply            CompressedTransport, incident1 -> indirect  (3.2 step 3, CPU path)
//   receiver_light      Receivers, indirect         -> light per receiver (3.2 step 4)
//   FinalImage / GL     receivers' light, lights    -> image        (3.2 step 5; stages/final_image.hpp, gl/)
//
// Terms:
//   patch      an element of the simplified scene (a voxel's surface of one orientation); S is n x n
//              over the patches.
//   transport  S, the multi-bounce matrix: indirect irradiance = S x for the patches' direct
//              irradiance x. CompressedTransport is S as the paper stores it.
//   receiver   an element of the full-resolution scene that carries light to the pixels: the patches
//              themselves (the paper's transfer) or the finer elements of a final gather.
//   transfer   the step from patches to pixels: each point of the scene takes its receiver's light.
//   piece      one triangle's part inside one voxel; PieceTable says which element holds it.
//   lookup     the transfer's weights at a point: up to 8 receivers (LookupWeights from transfer_at,
//              stages/receivers.hpp; LookupTable packs the lookup for the GL pass).
//
// Conventions (../shared/REFERENCE.md): scene-linear RGB; MTL Kd / glTF baseColor are diffuse albedo;
// MTL Ke / glTF emissive are emitted radiance L, so an emitter's radiosity is B = pi L. A triangle's
// front is the side its counter-clockwise winding faces; a patch has one orientation.
//
// Errors: functions that read or write files throw radiosity::Error carrying the file and, where known,
// the line. Stages assert their invariants; their preconditions are the caller's job.
#pragma once

#include <glm/glm.hpp>

#include <algorithm>
#include <cstdint>
#include <functional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace radiosity {

// ---- Errors ----
// One error type for every I/O and CLI boundary. what() reads "file:line: message" (line omitted
// when 0), so the CLI prints it as the one error line.
class Error : public std::runtime_error {
 public:
  Error(const std::string& file, int line, const std::string& message);
  explicit Error(const std::string& message) : Error("", 0, message) {}
  std::string file;
  int line = 0;
};

// ---- The scene (structure of arrays; formats/scene.hpp builds and reads scenes) ----
// An image a material samples: 8-bit RGBA, rows top to bottom (glTF's orientation: uv (0, 0) is the
// first texel of the first row; the OBJ loader flips v to match), colour sRGB-encoded, alpha linear.
struct Texture {
  enum class Wrap { kRepeat, kClamp, kMirror };  // glTF sampler wrapS / wrapT (OBJ: repeat)
  std::string name;
  int width = 0, height = 0;
  std::vector<uint8_t> rgba;  // width x height x 4
  Wrap wrap_s = Wrap::kRepeat, wrap_t = Wrap::kRepeat;
  size_t bytes() const { return rgba.size(); }
};

struct Material {
  std::string name;
  glm::vec3 albedo{0.8f};     // diffuse albedo in [0,1] per channel: the material's mean, factor x mean(texture)
  glm::vec3 emission{0.0f};   // emitted radiance (Ke), front face only unless double_sided
  bool double_sided = false;  // glTF doubleSided: both faces reflect and emit (finish_scene adds each triangle's twin)
  // Per point: albedo_factor x the albedo texture's linear RGB at the point's uv (no texture: albedo).
  glm::vec3 albedo_factor{0.8f};
  int albedo_texture = -1;  // index into Scene::textures, or -1
  // Alpha masks (glTF MASK, OBJ map_d): a point is there where alpha_factor x the mask texture's
  // channel `alpha_channel` at its uv is >= alpha_cutoff; elsewhere light and rays pass.
  bool masked = false;
  float alpha_cutoff = 0.5f, alpha_factor = 1.0f;
  int alpha_texture = -1;  // index into Scene::textures, or -1 (then alpha_factor alone)
  int alpha_channel = 3;   // 0..3 of the texture's RGBA (OBJ map_d of a grey image: 0)
};

// Punctual lights (KHR_lights_punctual). `intensity`: radiant intensity for point and spot lights
// (E = I cos(theta) / d^2), irradiance facing a directional light; linear RGB, colour multiplied in.
struct Light {
  // kCosine: a small Lambertian element (an emitter's sample point, for the per-frame methods): radiant
  // intensity `intensity` x max(0, direction . w) toward w, flux pi x intensity. No loader makes one.
  enum class Type { kPoint, kSpot, kDirectional, kCosine };
  Type type = Type::kPoint;
  std::string name;
  glm::vec3 position{0.0f};
  glm::vec3 direction{0.0f, 0.0f, -1.0f};  // where the light points (spot, directional, cosine)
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
  uint64_t source_hash = 0;              // SourceHash of the files read (0 for scenes built in code)
  std::vector<glm::vec3> positions;      // per vertex
  std::vector<glm::vec3> normals;        // per vertex shading normals; empty if the file had none
  std::vector<glm::vec2> texcoords;      // per vertex uv (glTF orientation); empty if the file had none
  std::vector<Texture> textures;         // what materials sample (Material::albedo_texture)
  std::vector<glm::uvec3> triangles;     // vertex indices, counter-clockwise = front
  std::vector<uint32_t> triangle_material;  // per triangle, index into materials
  std::vector<uint32_t> triangle_group;     // per triangle, index into groups (OBJ g/o, glTF node)
  // Double-sided materials: finish_scene appends to each of their triangles a twin of opposite
  // winding, so every method stays one-sided and each side gets patches of its own. triangle_twin[t]
  // is t's twin (or UINT32_MAX); the twins are triangles [twins_begin, triangle_count()).
  std::vector<uint32_t> triangle_twin;
  uint32_t twins_begin = UINT32_MAX;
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
  glm::vec2 texcoord(uint32_t t, int k) const { return texcoords.empty() ? glm::vec2(0.0f) : texcoords[triangles[t][k]]; }
  size_t texture_bytes() const;
  // The texture coordinate at barycentric (u, v) of triangle t (corner 0 + u (corner 1 - 0) + v (corner 2 - 0)).
  glm::vec2 uv_at(uint32_t t, float u, float v) const {
    const glm::vec2 a = texcoord(t, 0);
    return a + u * (texcoord(t, 1) - a) + v * (texcoord(t, 2) - a);
  }
  // Shading normals: corner k of triangle t takes the file's vertex normal turned to t's front (a
  // twin shares the other side's vertices), or the geometric one; inside t interpolated and
  // normalised. They shade only: visibility, ray offsets and patches keep the geometric normal.
  glm::vec3 corner_normal(uint32_t t, int k) const;
  glm::vec3 shading_normal(uint32_t t, float u, float v) const;
  // The albedo at barycentric (u, v) of triangle t.
  glm::vec3 albedo_at(uint32_t t, float u, float v) const;
  // Whether the surface is there at (u, v) of triangle t: false in the holes of an alpha mask.
  bool covered_at(uint32_t t, float u, float v) const;
};

// Reads an OBJ (+MTL) or glTF 2.0 (.gltf/.glb) file, chosen by extension.
// Post: every triangle has positive area, finite coordinates and a valid material; exact duplicate
// faces (same three positions, same winding, as in CornellBox-Original.obj) are dropped; every repair
// is counted in scene.warnings. Throws Error (file, line for OBJ) on a missing file, an unknown
// extension, malformed syntax, an index out of range, a NaN/inf coordinate, or a scene with no
// triangle left.
Scene load_scene(const std::string& path);

// ---------------------------------------------------------------------------------------------
// Stage 1: voxel simplification into patches (paper 3.1 step 1)
// ---------------------------------------------------------------------------------------------

// A regular grid over the (padded) scene bounds; voxel (x, y, z) has linear index x + nx (y + ny z).
// The most voxels a grid may have (patches' and receivers' alike): RADZ.md's limit for GRID and
// RECV, which 32-bit linear indices and a renderer's per-voxel tables meet.
constexpr uint64_t kMaxGridVoxels = uint64_t(1) << 24;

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
  // Target patch count; 0 = automatic: cells of edge diagonal / kAutoCellsPerDiagonal (about 2,000 on
  // the Cornell box whatever its tessellation), at most kAutoMaxPatches (stages/simplify.hpp). The
  // count reached is within kBudgetTolerance of the target where the scene has surface enough.
  uint32_t patch_budget = 0;
  // Pieces of surface inside one voxel join a patch when their normals are within this angle of the
  // patch's first piece, their planes within a quarter cell, and their emission equal; opposite
  // sides of a thin wall (180 degrees) never join, nor an emitter and the ceiling behind it.
  float max_normal_angle_deg = 60.0f;
  uint32_t samples_per_patch = 16;  // points on the clipped geometry, for form factors / direct light
  uint64_t seed = 1;
  bool progress = false;  // progress bar on stderr, one step per attempt of the budget search
  // An explicit cell edge (> 0): one attempt at that cell, no budget (the final gather's receivers).
  float cell = 0.0f;
};

// Which element (a patch, or a receiver of the final gather) holds each point of the
// full-resolution scene. Triangle t owns entries [begin[t], begin[t+1]), one per (voxel, element)
// piece of it, sorted by voxel. Where walls cut t inside one voxel into parts of different elements
// (cut_and_group), each of those entries has a cut record: the planes of the walls (cut_plane
// [cut_first, cut_first + cut_count), (normal, offset): side 1 where dot(normal, p) >= offset) and
// the part's side of each (bit k of cut_sides); a point belongs to the part whose sides it is on
// (receiver_at in gl/shading.glsl has the rule in full). Independent of how finely t is meshed.
struct PieceTable {
  static constexpr uint32_t kNoCut = UINT32_MAX;
  std::vector<uint32_t> begin;           // triangle count + 1
  std::vector<uint32_t> voxel, element;  // per entry
  std::vector<uint32_t> cut;             // per entry: kNoCut or its cut record
  std::vector<uint32_t> cut_first, cut_count, cut_sides;  // per cut record (at most 32 planes)
  std::vector<glm::vec4> cut_plane;
  size_t entries() const { return voxel.size(); }
  // The element holding point p (on or very near triangle t); UINT32_MAX if t has no entry.
  uint32_t at(const VoxelGrid& grid, uint32_t triangle, glm::vec3 p) const;
};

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
  std::vector<uint32_t> fan_triangle;  // the scene triangle each fan triangle was cut from
  std::vector<float> fan_cdf;
  // Sample points on the actual clipped geometry, patch i owns [sample_begin[i], sample_begin[i+1]).
  std::vector<uint32_t> sample_begin;
  std::vector<glm::vec3> sample_point;
  std::vector<glm::vec3> sample_normal;  // geometric normal of the triangle the point lies on
  // Which patch each piece of each triangle went to: maps a ray hit back to its patch.
  PieceTable pieces;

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

// Voxelizes the scene into patches. Triangles are clipped to the voxels (Sutherland-Hodgman); inside
// each voxel the pieces form surfaces (plane, orientation, emission), cut along the walls standing on
// them and grouped unless a wall lies between (stages/simplify.cpp, cut_and_group); each patch's
// albedo integrates its pieces' textures and alpha masks. Cost O(T log T) per budget attempt,
// independent of tessellation; at most 8 attempts when a budget is given (9 for the automatic cap),
// fewer when a step would come back to within 1% of a cell already tried.
// Pre: scene passed finish_scene (non-empty, finite). Post: sum of patch areas == scene area (up to
// rounding), every patch has area > 0 and unit normal, at least one sample point.
Patches simplify(const Scene& scene, const SimplifyOptions& options);

class RayScene;  // Embree, see stages/visibility.hpp

// Step 1's patches leave out what is buried inside or under other geometry (stages/burial.cpp,
// sample_unburied: the parts where 15 of 16 rays meet back faces): their sample points and the
// origins of their form-factor rays are drawn again over the rest, and their area becomes the
// rest's, so that reciprocity (A_i F_ij = A_j F_ji) holds for the surface that radiates. Why: a
// patch that runs on into masonry averaged in the light of its buried part, and a light inside the
// masonry lit that part, then the room through the patch (issue 32: Sponza's vault). A patch buried
// whole keeps its sampling and area (nothing outside sees it or is seen by it). Deterministic per
// seed. Cost 4 to 16 rays per probe (buried_points), 4 probes per fan triangle and its parts; a
// patch of many small fans is first probed at 64 points over its area, its fans only when a ray of
// those meets a back face (sample_unburied's first look).
void leave_out_buried(Patches& patches, const RayScene& rays, uint64_t seed);

// ---------------------------------------------------------------------------------------------
// Stage 2: form factors (paper 3.1 step 2)
// ---------------------------------------------------------------------------------------------
struct FormFactorOptions {
  // 0 = automatic: max(1024, 4 n), or kGatherFormFactorRays where the precompute's transfer is a
  // final gather (form_factor_options); rounded up to a square number
  uint32_t rays_per_patch = 0;
  // The automatic count for the patch transfer whatever the precompute's own: for a caller that
  // builds the patch transfer too from the same S (compare's patch-transfer rows, bench transfer).
  bool patch_transfer_too = false;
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
  // Per patch, the fraction of its (cosine-weighted) rays that left the scene: the share of its
  // hemisphere open to the sky, so a uniform sky of radiance L gives it irradiance pi L sky[i].
  std::vector<float> sky;
  bool reciprocal = false;  // a_i F_ij = a_j F_ji to float rounding (symmetrised): the Cholesky solve applies
  float operator()(uint32_t i, uint32_t j) const { return f[size_t(i) * n + j]; }
  // A hash of n, the ray counts and 64 entries spread over F: what the GL classic pass records of
  // the F it uploaded, to upload again when given another.
  uint64_t key() const;
};

// Cosine-weighted hemisphere shooting from each patch (Malley's method), visibility by Embree on the
// full-resolution triangles; symmetrised for reciprocity and scaled back to the row sums
// (stages/form_factors.hpp has the estimator in full). Deterministic for a seed, whatever the
// thread count. Throws Error when n x n floats would not fit in available memory.
FormFactors form_factors(const Patches& patches, const RayScene& rays,
                         const FormFactorOptions& options);

// ---------------------------------------------------------------------------------------------
// Stage 3: multi-bounce transport (paper 2.1, 3.1 step 3)
// ---------------------------------------------------------------------------------------------
//
// Per colour channel c, with F the form factors and rho_c the albedos, the paper's coloured transport
// is A_c = F diag(rho_c): (A_c x)_i = sum_j F_ij rho_c,j x_j is the irradiance that patch i receives
// after the irradiance x is reflected once, since B_j = rho_j x_j and H_i = sum_j F_ij B_j
// (reciprocity form of the gathering equation). The total irradiance after direct light H1 is
// H = sum_{i<k} A^i H1, and radiosity B = E + rho H. Here S holds only the indirect terms,
//   S = A + A^2 + ... + A^(k-1)        (--bounces k; k = 1 is direct light only, S = 0)
//   S = (I - A)^-1 - I = (I - A)^-1 A  (--bounces inf, the exact solution)
// so that indirect = S H1 and H = H1 + S H1: the identity (direct) term never goes through the
// compressed texture.
enum class TransportSolver { kLu, kCholesky, kSweep };  // kCholesky and kSweep need reciprocal form factors
struct TransportOptions {
  uint32_t bounces = 0;  // k as above; 0 = infinite (exact solve)
  TransportSolver solver = TransportSolver::kSweep;  // bounces = inf only
  bool progress = false;  // progress bar on stderr, one step per channel
};

struct Transport {
  uint32_t n = 0;
  uint32_t bounces = 0;                 // as in TransportOptions
  std::vector<float> s[3];              // per channel, n x n row-major
  double spectral_radius[3] = {0, 0, 0};  // of A_c, estimated by power iteration
  double seconds = 0.0, gflop = 0.0;    // dense algebra time and work
  bool cholesky = false;                // the exact solve took the symmetric form (kCholesky or kSweep)
};

// Pre: f.n == patches.size(). Throws Error when bounces = inf and some A_c has spectral radius >= 1
// (albedo 1 in a closed scene: the series diverges), or when the matrices do not fit in memory.
// Uses O(log k) matrix products for finite k (binary powering of the geometric series) and, for
// k = inf, one inversion per channel as options.solver says (above).
Transport transport(const FormFactors& f, const Patches& patches, const TransportOptions& options);

// One frame's indirect light without S: S h1 summed term by term for this h1 alone, for a run that
// lights one frame and keeps no precompute (the one-shot without --radz), where forming S (n^3 flops
// a channel) and compressing it would be paid for a single product. Term m is A^m h1 = F (rho
// A^(m-1) h1), all three channels in one pass over F (classic_bounces' pass, 3 n^2 multiply-adds).
// - bounces = k: the k - 1 terms of S = A + ... + A^(k-1), exactly as transport's S h1.
// - bounces = inf: terms until every patch's tail, estimated as term_i r / (1 - r) from the ratio r
//   of the last two terms' area-weighted 1-norms (at most the largest albedo with reciprocal F; it
//   tends to the spectral radius), is below 2^-20 (1e-6) of its own sum in every channel, two terms
//   in a row: the sweep's S is a few float roundings from exact, the compressed S about 1% off.
//   Throws Error as transport does when, after 40 terms, a channel's ratio is >= 1 - 1e-4. Only
//   what h1 lights counts: a closed room of albedo 1 that no light reaches does not stop the frame
//   (it stops transport, which forms S for every light).
// Throws Error when h1 is not finite. done = false when the sum needs more than max_terms products
// (known at once for bounces = k > max_terms + 1): the caller forms S instead, the cheaper way then;
// indirect holds the partial sum.
struct SeriesSum {
  std::vector<glm::vec3> indirect;  // S h1
  uint32_t terms = 0;               // products with F taken
  bool done = true;
};
SeriesSum indirect_by_series(const FormFactors& f, const Patches& patches, std::span<const glm::vec3> h1, uint32_t bounces,
                             uint32_t max_terms);
// The products past which the series costs about what the sweep does (its n^3 flops a channel run
// near the machine's peak, the series' passes at its memory bandwidth): n / 4, at least 256
// (Sponza, 4,491 patches: about 2.2 ms a term, the sweep 2.3 s; RESULTS.md, "One frame without S").
inline uint32_t series_term_limit(uint32_t n) { return std::max<uint32_t>(256, n / 4); }

// ---------------------------------------------------------------------------------------------
// Stage 4: compression of S (paper 2.2, 3.1 steps 4-6)
// ---------------------------------------------------------------------------------------------
//
// - Outliers: the largest values of each row (by the sum of the three channels) are kept exactly in a
//   sparse list and zeroed in the matrix. Rule: `outliers_per_row` values per row, else round(n x
//   outlier_fraction) (n / 64 by default), or n / 15 with the paper preset.
// - Log scale (paper eq. 5): code = round(max(ln(v / max_c) + shift_c, 0) * 255 / shift_c) per
//   channel, max_c the largest value the outliers leave; code 0 decodes to 0.
// - Reordering: one permutation of the patches for rows and columns together, so that neighbouring
//   texels are similar (see Order).
// - BC1 (DXT1) in 4-colour mode over the padded (multiple of 4) matrix, the three channels as RGB.

enum class Order : uint32_t {
  kNone = 0,        // patch order (voxel scan order)
  kMorton = 1,      // Morton (Z-order) code of patch centres
  kSimilarity = 2,  // greedy nearest-neighbour chain over row+column features, then 2-opt
};
enum class Encoder : uint32_t {
  kOwn = 0,     // stages/bc1.cpp: principal axis + least-squares refinement, llvmpipe palette
  kStb = 1,     // stb_dxt (high quality mode)
  kSquish = 2,  // libsquish iterative cluster fit (may emit 3-colour blocks: never the default)
};
struct CompressOptions {
  float shift = 8.0f;                   // nats of dynamic range below max_c kept by the log code
  float outlier_fraction = 1.0f / 64;   // outliers per row = round(n x fraction)...
  uint32_t outliers_per_row = 0;        // ...unless this is set (> 0)
  Order order = Order::kSimilarity;
  Encoder encoder = Encoder::kOwn;
  uint64_t seed = 1;                    // random projections of the similarity order
  bool progress = false;                // progress bar on stderr (log scale, order, block rows)
  bool normalize = true;                // divide columns by albedo and rows by their maximum
  bool row_correction = true;           // make every row's decoded sum exact
  float weight_floor = 1.0f;            // encoder weights: (v / v_block_max)^2 + floor; >= 1e3: unweighted
  // The authors' parameters: shift 25 nats, top n/15 values of each row as outliers, no reordering.
  static CompressOptions paper();
  uint32_t outliers_for(uint32_t n) const;
};

struct CompressedTransport {
  uint32_t n = 0, padded = 0;  // padded = n rounded up to a multiple of 4
  uint32_t bounces = 0;
  float max[3] = {0, 0, 0}, shift[3] = {0, 0, 0};
  uint32_t outliers_per_row = 0;
  Order order = Order::kNone;
  Encoder encoder = Encoder::kOwn;
  std::vector<uint32_t> perm;  // perm[a] = patch at texture row and column a (a < n)
  // Outliers in patch indices, CSR by row: row i owns [outlier_begin[i], outlier_begin[i+1]).
  std::vector<uint32_t> outlier_begin;
  std::vector<uint32_t> outlier_col;
  std::vector<glm::vec3> outlier_value;
  // BC1 blocks of the padded texture, block rows top to bottom, blocks left to right; block (bx, by)
  // covers texture rows 4by..4by+3 (matrix rows, permuted) and columns 4bx..4bx+3.
  std::vector<uint64_t> blocks;
  // Factors (ours, not the paper's; see compress): element (a, b) of the texture stands for
  // row_scale[a] * column_scale[perm[b]] * decode(code), per channel. column_scale is the albedo of
  // the column's patch, row_scale the row's largest entry times its sum correction.
  std::vector<glm::vec3> row_scale;     // by texture row a
  std::vector<glm::vec3> column_scale;  // by patch

  size_t block_bytes() const { return blocks.size() * 8; }
  size_t row_scale_bytes() const { return (row_scale.size() + column_scale.size()) * 12; }
  // Column indices take 2 bytes each when n <= 65536, else 4 (as in the .radz file).
  uint32_t outlier_col_bytes() const { return n <= 65536 ? 2 : 4; }
  size_t outlier_bytes() const {
    return outlier_begin.size() * 4 + outlier_col.size() * outlier_col_bytes() + outlier_value.size() * 12;
  }
  size_t permutation_bytes() const { return perm.size() * 4; }
  double bits_per_element() const {
    return 8.0 * double(block_bytes() + outlier_bytes() + permutation_bytes() + row_scale_bytes()) / (double(n) * n);
  }
  // Decoded value of a log code in channel c (the inverse of step 2).
  float decode(int c, uint8_t code) const;
  // A hash of the sizes, the scale factors and a sample of the blocks and outliers: what the
  // product tables record of their matrix.
  uint64_t key() const;
  // Filled by compress: root-mean-square error of the BC1 texels against the log codes they encode
  // (code units), and the time of each step.
  double bc1_rmse = 0.0;
  double seconds_log = 0.0, seconds_order = 0.0, seconds_encode = 0.0;
};

// Pre: t.n == patches.size(), t.n > 0.
CompressedTransport compress(const Transport& t, const Patches& patches, const CompressOptions& options);

// ---------------------------------------------------------------------------------------------
// The transfer to the full-resolution scene: receivers (paper 3.2 step 4; stages/receivers.hpp)
// ---------------------------------------------------------------------------------------------
enum class TransferKind : uint32_t { kPatches = 0, kGather = 1 };
struct TransferOptions {
  TransferKind kind = TransferKind::kGather;
  // kGather: the receivers' cell edge is the patch cell / subdivision, or the scene's diagonal /
  // cells_per_diagonal where that is finer: their resolution follows the scene, not the patch count
  // (60: measured on Sponza against the path tracer, RESULTS.md "Sponza, this version").
  uint32_t subdivision = 2;
  float cells_per_diagonal = 60.0f;
  uint32_t samples = 8;          // kGather: sample points per receiver (its direct light each frame)
  // kGather: gather rays per receiver, rounded up to a square; 0 = automatic (gather_rays).
  uint32_t rays = 0;
  uint32_t emitter_rays = 64;    // kGather: next-event rays per receiver towards the emitters
  // kGather: bounces resolved at the receivers (receiver_light), >= 1. One by default: the pixels
  // gather their own first bounce (FinalImage's per-pixel gather), the receivers' rows give the
  // next, and S the rest, a row's noise entering each light path once (RESULTS.md, "A faster
  // precompute": 3 bounces at 1,024 rays gave the same images, the receivers' stage 2.2x as long).
  uint32_t bounces = 1;
  uint64_t seed = 1;
  float max_normal_angle_deg = 60.0f;  // as SimplifyOptions: a receiver's orientation limit
  bool progress = false;
};

// The gather rays per receiver that make_receivers casts for `options` (rays, or where 0 the
// automatic count): kGatherRays where the rows serve one bounce; kGatherRaysReused where they
// serve several (bounces > 1, PRT's interreflection): the rows' Monte Carlo counts then serve every
// bounce, a path back through one row takes its noise squared, and too few rays bias the bounces up
// (RESULTS.md, "The receivers' gather rays": 1.042 of the light in red at 256 rays and 3 bounces,
// 1.013 at 1,024).
constexpr uint32_t kGatherRays = 256, kGatherRaysReused = 1024;
uint32_t gather_rays(const TransferOptions& options);

struct Receivers {
  TransferKind kind = TransferKind::kPatches;
  VoxelGrid grid;                         // kPatches: the patches' grid; kGather: its own, finer
  std::vector<glm::vec3> center, normal;  // per receiver: area-weighted centroid, unit normal
  std::vector<uint32_t> voxel;            // linear voxel index, non-decreasing
  std::vector<glm::vec3> albedo;          // its own, integrated over its pieces (textures included)
  std::vector<uint32_t> patch;            // kGather: the patch holding most of its area (kPatches: itself)
  PieceTable pieces;                      // which receiver holds a point of the scene
  // Receiver r's neighbours [neighbour_begin[r], neighbour_begin[r+1]): the receivers j in the 26
  // voxels around r's with dot(n_r, n_j) >= cos_max, each within a cell of the other's plane, that
  // see each other past every surface (a segment between them hits nothing). Symmetric; ascending.
  std::vector<uint32_t> neighbour_begin, neighbour;
  float cos_max = 0.5f;  // cos(max_normal_angle_deg)
  // What reaches the receiver from what does not move: the emitters' direct irradiance, and the
  // share of its cosine-weighted hemisphere open to the sky (irradiance pi L_sky sky[r]).
  std::vector<glm::vec3> emitter_irradiance;
  std::vector<float> sky;
  // kGather: receiver r's row of gather form factors G_rs = row_count / rays over the receivers s
  // its rays reach (entries [row_begin[r], row_begin[r+1]), receivers ascending). A receiver index
  // takes 2 bytes where R <= 65,536 (row_receiver16, as GATH stores it), else 4 (row_receiver32);
  // the other vector is empty. with_rows passes the one in use to a generic callable.
  uint32_t rays = 0;
  uint32_t bounces = 1;  // kGather: gather bounces per frame (receiver_light)
  std::vector<uint32_t> row_begin;
  std::vector<uint16_t> row_receiver16;
  std::vector<uint32_t> row_receiver32;
  std::vector<uint16_t> row_count;
  static bool narrow_rows(size_t receivers) { return receivers <= 65536; }
  size_t row_entries() const { return row_count.size(); }
  uint32_t row_receiver(size_t k) const { return row_receiver32.empty() ? row_receiver16[k] : row_receiver32[k]; }
  template <class F> decltype(auto) with_rows(F&& f) const {
    return row_receiver32.empty() ? f(row_receiver16) : f(row_receiver32);
  }
  // Sets entry k's receiver in whichever vector narrow_rows(size()) picks (sized by resize_rows).
  void resize_rows(size_t entries) {
    row_count.resize(entries);
    (narrow_rows(center.size()) ? row_receiver16.resize(entries) : row_receiver32.resize(entries));
  }
  void set_row_receiver(size_t k, uint32_t j) {
    if (narrow_rows(center.size())) row_receiver16[k] = uint16_t(j);
    else row_receiver32[k] = j;
  }
  // Sample points on each receiver's own geometry, `samples` per receiver, with their geometric
  // normals: a receiver's direct light is their mean (kGather; kPatches: the patches' own).
  uint32_t samples = 0;
  std::vector<glm::vec3> sample_point, sample_normal;
  double buried = 0.0;  // kGather: the share of the receivers' area their sampling leaves out (sample_unburied)
  size_t size() const { return center.size(); }
  // What the runtime holds, part by part (bytes() their sum): the receivers' records (centre,
  // normal, albedo, voxel, patch, emitter irradiance, sky: RECV's 60 bytes each), a final gather's
  // sample points (RECV's, 24 bytes each), the lookup (TMAP's triangle table, pieces, cuts and
  // planes), the neighbours (TMAP's links) and the gather's rows (GATH).
  struct Bytes {
    size_t records = 0, samples = 0, lookup = 0, neighbours = 0, rows = 0;
    size_t total() const { return records + samples + lookup + neighbours + rows; }
  };
  Bytes part_bytes() const;
  size_t bytes() const { return part_bytes().total(); }
};

// The receivers of a precompute. kPatches: the patches, with their emitters' irradiance and sky
// visibility as given (direct_from_emitters, FormFactors::sky). kGather: simplify at the receiver
// cell (TransferOptions), then per receiver gather_rays(options) rays from its sample points (stratified
// as form_factors casts them; a hit goes to the receiver holding it, PieceTable::at, a back face
// absorbs, an escape counts towards the sky) and emitter_rays shadow rays to points of the emissive
// triangles chosen by power. Both: the neighbours by segment tests (Embree). Deterministic per seed,
// whatever the thread count. Cost O(R (rays + emitter_rays)) rays for R receivers.
Receivers make_receivers(const Scene& scene, const Patches& patches, const RayScene& rays,
                         std::span<const glm::vec3> patch_emitter_irradiance, std::span<const float> patch_sky,
                         const TransferOptions& options);

// ---------------------------------------------------------------------------------------------
// What the precompute makes, and the precompute itself (radiosity.cpp)
// ---------------------------------------------------------------------------------------------

// What identifies a precompute (the .radz FPRT section, formats/RADZ.md): the files the scene was
// read from (Scene::source_hash) and every setting that changes S, each stored so that another tool
// can compare them or recompute `settings` from the section's bytes.
struct Fingerprint {
  uint64_t scene = 0;     // Scene::source_hash
  uint64_t settings = 0;  // FNV-1a 64 of the fields below as FPRT stores them (settings_bytes)
  uint32_t patch_budget = 0, samples_per_patch = 0, rays_per_patch = 0, bounces = 0;
  uint64_t seed = 0;
  float shift = 0.0f;
  uint32_t outliers_per_row = 0, order = 0, encoder = 0;
  uint32_t flags = 0;  // bit 0 column/row normalisation, bit 1 row correction, bit 2 symmetrised form factors
  float max_normal_angle_deg = 0.0f;
  uint64_t form_factor_seed = 0, compress_seed = 0;
  float weight_floor = 0.0f;
  // The transfer (TransferOptions): kind, subdivision, cells per diagonal, samples, rays, emitter rays, bounces.
  uint32_t transfer_kind = 0, transfer_subdivision = 0;
  float transfer_cells_per_diagonal = 0.0f;
  uint32_t transfer_samples = 0, transfer_rays = 0, transfer_emitter_rays = 0, transfer_bounces = 0;
  bool operator==(const Fingerprint& o) const { return scene == o.scene && settings == o.settings; }
  // FPRT bytes 16 .. 111: the fields after the two hashes, little-endian, in declaration order.
  std::vector<uint8_t> settings_bytes() const;
};

// Everything the runtime needs. Patches read back hold the per-patch arrays, the sample points and
// the grid (the transfer lookup), not the clipped geometry (fan_*, piece_*).
struct Precomputed {
  Fingerprint fingerprint;
  Patches patches;
  CompressedTransport transport;
  std::vector<glm::vec3> emitter_irradiance;  // direct_from_emitters: fixed, as it depends on geometry only
  std::vector<float> sky_visibility;          // FormFactors::sky: the open share of each patch's hemisphere
  Receivers receivers;                        // where the pixels take their light from (make_receivers)
};

// The precompute's settings, one per stage.
struct PrecomputeSettings {
  SimplifyOptions so;
  FormFactorOptions fo;
  TransportOptions to;
  CompressOptions co;
  TransferOptions tr;
};

// What a caller asks of the precompute beyond its result: the stages to leave out (the baselines
// that light frames from F or S need no compression; compress needs transport), F and S kept
// (moved into *keep_*) instead of freed, a call as each stage starts and ends (timings, peak
// memory), and the dense stages' memory estimate printed once n is known.
struct PrecomputeHooks {
  bool transport = true, compress = true, receivers = true;
  FormFactors* keep_form_factors = nullptr;
  Transport* keep_transport = nullptr;
  std::function<void(const char* stage)> before;
  std::function<void(const char* stage, double seconds)> after;
  bool memory_line = false;
};

// The whole precompute, paper 3.1 (radiosity.cpp): simplify, form factors, the emitters' and the
// sky's fixed light, transport, compress, receivers, fingerprint. The dense stages' memory is
// checked before the form factors (check_memory), and an allocation that fails in a stage ends with
// an Error naming the stage and what it needs, not std::bad_alloc. Deterministic per the settings'
// seeds. The one writing of the chain: the command line, compare and bench call it; the
// distributed precompute (distributed/) runs the same stages over MPI ranks.
Precomputed precompute(const Scene& scene, const RayScene& rays, const PrecomputeSettings& settings, const PrecomputeHooks& hooks = {});

// The form factors' options as the precompute (and the distributed one) runs them. Behind a final
// gather S carries only the bounces the receivers leave to it (receiver_light: bounce K + 1 on,
// then the pixels' own first bounce on top), and their image is the same from 256 rays per patch
// to max(1024, 4 n) (RESULTS.md, "A faster precompute"): the automatic count is then
// kGatherFormFactorRays, whatever n. The patch transfer's S carries all of the indirect light,
// and keeps max(1024, 4 n). An explicit rays_per_patch is kept either way.
constexpr uint32_t kGatherFormFactorRays = 1024;
FormFactorOptions form_factor_options(const PrecomputeSettings& settings);

// ---------------------------------------------------------------------------------------------
// Stage 5: the .radz container (formats/radz.cpp, specified in formats/RADZ.md)
// ---------------------------------------------------------------------------------------------
// Writes atomically: a temporary file beside `path`, renamed over it once complete and flushed.
void write_radz(const std::string& path, const Precomputed& data);
// Validates every size, index, permutation, float and checksum; throws Error with one clear line.
// `sections`, when given, receives the section table of the file read (for `radiosity inspect`).
struct RadzSection;
Precomputed read_radz(const std::string& path, std::vector<RadzSection>* sections = nullptr);

// ---------------------------------------------------------------------------------------------
// Runtime: one frame (paper 3.2; stages/frame.hpp draws it)
// ---------------------------------------------------------------------------------------------

// Irradiance at each patch from punctual lights, the mean over its sample points of
// I cos(theta) / d^2 (point), times the spot cone falloff (smoothstep from outer to inner angle, as
// glTF's reference), or E cos(theta) (directional), with visibility by shadow rays (Embree).
std::vector<glm::vec3> direct_from_lights(const Patches& patches, const RayScene& rays, std::span<const Light> lights);

// Whether a punctual light sits inside solid geometry: at least 3/4 of kEnclosureDirections
// directions around it (a Fibonacci sphere) meet the back of a surface first. A surface faces the
// space it bounds, so from a point in the open no direction meets a back face; inside a solid
// nearly all do (92-99.6% at enclosed points of Sponza's masonry, RESULTS.md; the rest are surfaces
// that run on into the solid, which the light does reach). Such a light lights nothing: the frame
// leaves it out (FrameRenderer::render), as the path tracer finds it, where the surfaces it does
// reach inside the solid would otherwise take its light out through the elements they share with
// the room (issue 32: a light in Sponza's masonry lit the vault). Directional lights: never.
constexpr uint32_t kEnclosureDirections = 256;
uint32_t back_facing_directions(glm::vec3 position, const RayScene& rays);  // of kEnclosureDirections
bool inside_solid(const Light& light, const RayScene& rays);
// The lights that are not inside_solid, in order: what a frame and the bake light the scene with.
std::vector<Light> lights_in_the_open(std::span<const Light> lights, const RayScene& rays);

// The runtime product on the CPU: y = S x with S decoded from the blocks (llvmpipe's BC1 rounding, so
// it matches the GL pass here; another GPU's BC1 decode stays within the bound formats/RADZ.md states,
// "Which BC1 decoder") plus the outliers, over block rows in parallel. kAuto: best_kernel()
// (stages/product.hpp; AVX-512, AVX2 or plain C++); naming one the CPU lacks is a precondition violation.
enum class Kernel { kAuto, kPortable, kAvx2, kAvx512 };
void multiply(const CompressedTransport& c, std::span<const glm::vec3> x, std::span<glm::vec3> y, Kernel kernel = Kernel::kAuto);

// Per frame: the irradiance each receiver carries to the pixels (all but the lights' direct light
// on the pixel itself), from the patches' indirect irradiance `indirect` (S x), the lights' direct
// irradiance on the receivers `direct` (kGather: the mean over each receiver's sample points, as
// direct_from_lights; kPatches: unused) and the sky's radiance L.
//   kPatches: E_i = emitter_irradiance_i + pi L sky_i + indirect_i.
//   kGather: receiver s receives x_s = direct_s + emitter_irradiance_s + pi L sky_s directly and
//     reflects B_s = albedo_s H_s. H starts as x + indirect_patch(s) and takes `bounces` Jacobi
//     steps H <- x + G B through the receivers' rows, so the first bounces of the light are
//     resolved at the receivers and the rest comes from S; E = H - direct.
//   O(R + bounces x non-zeros of G).
std::vector<glm::vec3> receiver_light(const Receivers& receivers, std::span<const glm::vec3> direct, std::span<const glm::vec3> indirect,
                                      glm::vec3 sky);

}  // namespace radiosity
