// main.cpp - the radiosity command line: parses arguments, runs stages from radiosity.hpp, prints
// figures. Every failure ends here as one "radiosity: error: ..." line and exit status 1.
#include <glm/gtc/matrix_transform.hpp>
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/task_arena.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "cli/cli.hpp"
#include "formats/radz_prt.hpp"
#include "stages/frame.hpp"
#include "gl/passes.hpp"
#include "radiosity.hpp"
#include "stages/progress.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#ifdef RADIOSITY_MPI
#include "distributed/distributed.hpp"
#include "formats/scene.hpp"
#include "formats/files.hpp"
#include "formats/radz.hpp"
#include "stages/receivers.hpp"
#include "methods/prt.hpp"
#include "stages/final_image.hpp"
#include "methods/metrics.hpp"
#include "stages/compression.hpp"
#endif

namespace radiosity::cli {

void print_warnings(const Scene& scene) {
  for (const std::string& w : scene.warnings) std::fprintf(stderr, "radiosity: warning: %s\n", w.c_str());
}


// What would make the image black or nearly, said before any work (issue 34: each of these gave a
// silent black image): nothing emits light; the camera inside closed geometry (most rays around
// the eye meet the backs of surfaces); much of the view on back faces, which one-sided surfaces
// show black (normals facing away: a room exported inside out).
// Whether any triangle's material emits light (Ke, glTF emissive).
static bool has_emitters(const Scene& scene) {
  return std::any_of(scene.triangle_material.begin(), scene.triangle_material.end(),
                     [&](uint32_t m) { return glm::any(glm::greaterThan(scene.materials[m].emission, glm::vec3(0.0f))); });
}

static std::vector<std::string> view_warnings(const Scene& scene, const RayScene& rays, const Camera& cam, glm::ivec2 size,
                                              std::span<const Light> lights, glm::vec3 sky, bool default_sky) {
  std::vector<std::string> out;
  const bool emitters = has_emitters(scene);
  const bool lit = std::any_of(lights.begin(), lights.end(), [](const Light& l) { return glm::any(glm::greaterThan(l.intensity, glm::vec3(0.0f))); });
  if (default_sky)
    out.push_back("nothing emits light (no light, no emitting material, no --sky): lit by a uniform sky of radiance 1 instead (--sky 1,1,1); add --light or --sky to choose");
  else if (!emitters && !lit && !glm::any(glm::greaterThan(sky, glm::vec3(0.0f))))
    out.push_back("nothing emits light (no light, no emitting material, no --sky): the image is black; add --light or --sky");
  for (size_t k = 0; k < lights.size(); ++k)
    if (inside_solid(lights[k], rays))
      out.push_back("light " + std::to_string(k) + " is inside solid geometry (" + std::to_string(back_facing_directions(lights[k].position, rays)) +
                    " of " + std::to_string(kEnclosureDirections) + " directions around it meet the backs of surfaces): it lights nothing");
  std::vector<Ray> around;
  for (const glm::vec3& d : cube_directions()) around.push_back(Ray{cam.eye, d, 0.0f, 1e30f});
  std::vector<Hit> hit(around.size());
  rays.intersect(around, hit);
  const size_t back_around = size_t(std::count_if(hit.begin(), hit.end(), [](const Hit& h) { return h.triangle != UINT32_MAX && !h.front; }));
  if (2 * back_around > around.size()) {
    out.push_back("the camera is inside closed geometry, or inside a room whose normals face out: " + std::to_string(back_around) + " of " +
                  std::to_string(around.size()) + " rays around the eye meet the backs of surfaces (one-sided: black)");
    return out;
  }
  // The view on a 64 x 48 grid of its rays (the image's shape).
  const int gw = 64, gh = std::max(1, int(std::lround(64.0 * size.y / size.x)));
  const PixelRays view(cam.eye, cam.target, cam.up, cam.yfov, cam.aspect > 0.0f ? cam.aspect : float(size.x) / float(size.y), gw, gh);
  std::vector<Ray> grid;
  for (int j = 0; j < gh; ++j)
    for (int i = 0; i < gw; ++i) grid.push_back(Ray{cam.eye, view.dir(float(i) + 0.5f, float(j) + 0.5f), 0.0f, 1e30f});
  hit.assign(grid.size(), Hit{});
  rays.intersect(grid, hit, /*coherent=*/true);
  const size_t back = size_t(std::count_if(hit.begin(), hit.end(), [](const Hit& h) { return h.triangle != UINT32_MAX && !h.front; }));
  if (5 * back > grid.size())
    out.push_back(std::to_string((100 * back + grid.size() / 2) / grid.size()) +
                  "% of the view sees the backs of surfaces, which are black (one-sided): are the normals facing away?");
  return out;
}

// A scene with no light, no emitter and no --sky is lit as viewers light one (a uniform sky of
// radiance 1, said in the warnings) rather than drawn black: its run is configured again with it.
static void light_unlit_scene(const Args& args, const Scene& scene, const Method& method, const PrecomputeSettings& ps, RenderSettings& r,
                              CreateRun& create) {
  if (r.sky != glm::vec3(0.0f) || !r.extra_lights.empty() || !scene.lights.empty() || has_emitters(scene)) return;
  r.sky = r.frame.sky = glm::vec3(1.0f);
  r.default_sky = true;
  create = configure_method(args, method, method_settings(r, ps));
}

// Which of a .radz file's settings (its FPRT fields) differ from the command line's, named by the
// option that sets each: "--patches 1000 in the file, 0 here".
static std::string settings_difference(const Fingerprint& file, const Fingerprint& here) {
  std::vector<std::string> out;
  auto field = [&](const char* option, auto a, auto b) {
    if (a != b) {
      std::ostringstream s;
      s << option << " " << a << " in the file, " << b << " here";
      out.push_back(s.str());
    }
  };
  field("--patches", file.patch_budget, here.patch_budget);
  field("--rays", file.rays_per_patch, here.rays_per_patch);
  field("--bounces", file.bounces, here.bounces);
  field("--seed", file.seed, here.seed);
  field("--shift", file.shift, here.shift);
  field("outliers per row (--outliers)", file.outliers_per_row, here.outliers_per_row);
  auto name = [](uint32_t id, std::initializer_list<const char*> names) {
    return id < names.size() ? std::string(names.begin()[id]) : std::to_string(id);
  };
  field("--order", name(file.order, {"none", "morton", "similarity"}), name(here.order, {"none", "morton", "similarity"}));
  field("--encoder", name(file.encoder, {"own", "stb", "squish"}), name(here.encoder, {"own", "stb", "squish"}));
  field("normalisation flags (--preset)", file.flags, here.flags);
  field("samples per patch", file.samples_per_patch, here.samples_per_patch);
  field("the largest normal angle", file.max_normal_angle_deg, here.max_normal_angle_deg);
  field("the form factors' seed (--seed)", file.form_factor_seed, here.form_factor_seed);
  field("the compression's seed (--seed)", file.compress_seed, here.compress_seed);
  field("the compression's weight floor", file.weight_floor, here.weight_floor);
  field("--transfer", name(file.transfer_kind, {"patches", "gather"}), name(here.transfer_kind, {"patches", "gather"}));
  field("--gather-subdivision", file.transfer_subdivision, here.transfer_subdivision);
  field("--gather-cells", file.transfer_cells_per_diagonal, here.transfer_cells_per_diagonal);
  field("the receivers' samples", file.transfer_samples, here.transfer_samples);
  field("--gather-rays", file.transfer_rays, here.transfer_rays);
  field("the emitters' rays", file.transfer_emitter_rays, here.transfer_emitter_rays);
  field("--gather-bounces", file.transfer_bounces, here.transfer_bounces);
  if (out.empty()) return "fingerprint mismatch";
  std::string text;
  for (size_t k = 0; k < out.size(); ++k) text += (k ? "; " : "") + out[k];
  return text;
}

// Every output's folder exists and can be written (the empty names: outputs not asked for).
static void check_outputs(std::initializer_list<std::string> paths) {
  for (const std::string& p : paths)
    if (!p.empty()) check_output_folder(p);
}

int cmd_info(const Args& args) {
  if (args.positional.size() != 1) throw Error("info needs SCENE");
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  size_t emitters = 0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t)
    emitters += glm::any(glm::greaterThan(scene.materials[scene.triangle_material[t]].emission, glm::vec3(0.0f)));
  const Bounds& b = scene.bounds;
  std::printf("scene      %s\n", scene.source.c_str());
  const size_t twins = scene.triangle_count() - std::min<size_t>(scene.triangle_count(), scene.twins_begin);
  std::printf("vertices   %zu\ntriangles  %zu (%zu emissive; %zu of them twins of double-sided ones)\nmaterials  %zu\ngroups     %zu\n",
              scene.positions.size(), scene.triangle_count(), emitters, twins, scene.materials.size(), scene.groups.size());
  std::printf("textures   %zu (%.1f MB as 8-bit RGBA)\n", scene.textures.size(), double(scene.texture_bytes()) * 1e-6);
  std::printf("lights     %zu\ncameras    %zu\narea       %.6g\n", scene.lights.size(), scene.cameras.size(),
              scene.total_area());
  std::printf("bounds     (%g, %g, %g) - (%g, %g, %g)\n", b.lo.x, b.lo.y, b.lo.z, b.hi.x, b.hi.y, b.hi.z);
  return 0;
}

int cmd_patches(const Args& args) {
  if (args.positional.size() != 2) throw Error("patches needs SCENE OUT.obj");
  auto t0 = Clock::now();
  Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  double t_load = seconds_since(t0);
  auto t1 = Clock::now();
  Patches patches = simplify(scene, simplify_options(args));
  double t_simplify = seconds_since(t1);
  write_patches_obj(patches, args.positional[1]);
  std::printf("patches %zu (cell %.4g, grid %dx%dx%d) from %zu triangles\n", patches.size(), patches.grid.cell,
              patches.grid.dims.x, patches.grid.dims.y, patches.grid.dims.z, scene.triangle_count());
  std::printf("load %.3f s, simplify %.3f s\nwrote %s\n", t_load, t_simplify, args.positional[1].c_str());
  return 0;
}


int cmd_inspect(const Args& args) {
  if (args.positional.size() != 1) throw Error("inspect needs FILE.radz");
  const std::string& path = args.positional[0];
  std::vector<RadzSection> sections;
  const Precomputed d = read_radz(path, &sections);  // validates everything first
  const CompressedTransport& t = d.transport;
  const Fingerprint& f = d.fingerprint;
  std::printf("file          %s (.radz version 4)\n", path.c_str());
  std::printf("patches       %u (texture %u x %u), bounces %s, samples per patch %u\n", t.n, t.padded, t.padded,
              t.bounces ? std::to_string(t.bounces).c_str() : "inf", d.patches.sample_begin[1]);
  std::printf("log scale     max %.6g %.6g %.6g, shift %g %g %g nats\n", t.max[0], t.max[1], t.max[2], t.shift[0], t.shift[1], t.shift[2]);
  std::printf("outliers      %zu (rule: largest %u of each row), order %s, encoder %s\n", t.outlier_col.size(), t.outliers_per_row,
              order_name(t.order), encoder_name(t.encoder));
  std::printf("fingerprint   scene %016llx settings %016llx\n", (unsigned long long)f.scene, (unsigned long long)f.settings);
  std::printf("settings      patches %u, samples %u, rays %u, bounces %u, seed %llu, shift %g, outliers %u, flags %u,\n"
              "              normal angle %g, form-factor seed %llu, compress seed %llu, weight floor %g\n",
              f.patch_budget, f.samples_per_patch, f.rays_per_patch, f.bounces, (unsigned long long)f.seed, f.shift,
              f.outliers_per_row, f.flags, f.max_normal_angle_deg, (unsigned long long)f.form_factor_seed,
              (unsigned long long)f.compress_seed, f.weight_floor);
  const Receivers& r = d.receivers;
  std::printf("transfer      %s: %zu receivers (cell %g), %zu lookup entries, %zu neighbours", transfer_kind_name(r.kind), r.size(),
              r.grid.cell, r.pieces.entries(), r.neighbour.size());
  if (r.kind == TransferKind::kGather)
    std::printf(", %u samples and %u rays each; %u gather bounces per frame over %zu row entries", r.samples, r.rays, r.bounces, r.row_entries());
  std::printf("\n              (settings: subdivision %u, cells per diagonal %g, samples %u, rays %u, emitter rays %u, bounces %u)\n",
              f.transfer_subdivision, f.transfer_cells_per_diagonal, f.transfer_samples, f.transfer_rays, f.transfer_emitter_rays,
              f.transfer_bounces);
  const Receivers::Bytes rb = r.part_bytes();
  std::printf("size          %.3f bits per matrix element; receivers %.1f MB\n", t.bits_per_element(), double(rb.total()) * 1e-6);
  std::printf("runtime       compressed S %.1f MB; receivers: records %.1f, sample points %.1f, lookup %.1f, neighbours %.1f, gather rows %.1f MB\n",
              double(t.block_bytes() + t.outlier_bytes() + t.permutation_bytes() + t.row_scale_bytes()) * 1e-6, double(rb.records) * 1e-6, double(rb.samples) * 1e-6,
              double(rb.lookup) * 1e-6, double(rb.neighbours) * 1e-6, double(rb.rows) * 1e-6);
  std::printf("sections\n");
  for (const RadzSection& s : sections) {
    std::printf("  %s  offset %10llu  size %10llu  crc32 %08x", s.tag.c_str(), (unsigned long long)s.offset,
                (unsigned long long)s.size, s.crc);
    if (s.unpacked) std::printf("  packed from %llu bytes", (unsigned long long)s.unpacked);  // RADZ.md, Packed sections
    std::printf("\n");
  }
  if (std::any_of(sections.begin(), sections.end(), [](const RadzSection& s) { return s.tag == "PRTT"; })) {
    // PRT's transfer vectors (validated as render --method prt reads them), and one figure a second
    // reader can check them by (formats/radz.py prt): the receivers' mean irradiance under a sky of 1.
    PrtOptions made;
    const PrtVectors t = read_radz_prt(path, d, &made);
    const std::vector<glm::vec3> e = prt_irradiance(t, sh_light(t.order, glm::vec3(1.0f), {}));
    double sum = 0.0;
    for (const glm::vec3& v : e) sum += v.g;
    std::printf("prt           order %u (%u coefficients), %u bounces, %zu receivers, %u rays each (seed %llu); under a sky of radiance 1 "
                "the receivers' mean irradiance %.6f\n", t.order, t.order * t.order, t.bounces, t.size(), made.rays,
                (unsigned long long)made.seed, e.empty() ? 0.0 : sum / double(e.size()));
  }
  return 0;
}

// y = S x for a vector of one's own (formats/RADZ.md): X and Y are n x 3 little-endian f32 in patch
// order, the interface other tools (and formats/radz.py's test) use to check a decoder against ours.
int cmd_multiply(const Args& args) {
  if (args.positional.size() != 3) throw Error("multiply needs FILE.radz X.f32 Y.f32");
  const Precomputed d = read_radz(args.positional[0]);
  const size_t n = d.patches.size();
  std::ifstream in(args.positional[1], std::ios::binary);
  if (!in) throw Error(args.positional[1], 0, "cannot open file");
  std::vector<glm::vec3> x(n), y(n);
  in.read(reinterpret_cast<char*>(x.data()), std::streamsize(n * sizeof(glm::vec3)));
  if (size_t(in.gcount()) != n * sizeof(glm::vec3) || in.peek() != std::char_traits<char>::eof())
    throw Error(args.positional[1], 0, "must hold exactly " + std::to_string(n) + " x 3 floats (" + std::to_string(n * 12) + " bytes) for this file's " +
                                           std::to_string(n) + " patches");
  for (const glm::vec3& v : x)
    if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z)) throw Error(args.positional[1], 0, "holds a non-finite number");
  multiply(d.transport, x, y);
  write_file_atomic(args.positional[2], std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(y.data()), n * sizeof(glm::vec3)));
  return 0;
}

// The transfer lookup at points of one's own (formats/RADZ.md, "The lookup at a point"): Q holds
// records of (triangle u32, point vec3, normal vec3), W gets (count u32, 8 x (receiver u32, weight
// f32)) per query: what other tools (and formats/radz.py's test) check their lookup against.
int cmd_lookup(const Args& args) {
  if (args.positional.size() != 3) throw Error("lookup needs FILE.radz Q.bin W.bin");
  const Precomputed d = read_radz(args.positional[0]);
  std::ifstream in(args.positional[1], std::ios::binary);
  if (!in) throw Error(args.positional[1], 0, "cannot open file");
  const std::vector<uint8_t> q((std::istreambuf_iterator<char>(in)), {});
  if (q.size() % 28 != 0) throw Error(args.positional[1], 0, "must hold whole 28-byte queries (triangle u32, point, normal)");
  const uint32_t triangles = uint32_t(d.receivers.pieces.begin.size() - 1);
  std::vector<uint8_t> out;
  for (size_t at = 0; at < q.size(); at += 28) {
    uint32_t t = 0;
    float f[6];
    std::memcpy(&t, &q[at], 4);
    std::memcpy(f, &q[at + 4], 24);
    for (float v : f)
      if (!std::isfinite(v)) throw Error(args.positional[1], 0, "query " + std::to_string(at / 28) + " holds a non-finite number");
    if (t >= triangles)
      throw Error(args.positional[1], 0, "query " + std::to_string(at / 28) + " names triangle " + std::to_string(t) + " of " + std::to_string(triangles));
    const glm::vec3 n(f[3], f[4], f[5]);
    if (!(glm::length(n) > 0.0f)) throw Error(args.positional[1], 0, "query " + std::to_string(at / 28) + " has a zero normal");
    const LookupWeights w = transfer_at(d.receivers, t, glm::vec3(f[0], f[1], f[2]), n);
    uint8_t rec[68] = {};
    std::memcpy(rec, &w.count, 4);
    for (uint32_t k = 0; k < w.count; ++k) std::memcpy(rec + 4 + 8 * k, &w.receiver[k], 4), std::memcpy(rec + 8 + 8 * k, &w.weight[k], 4);
    out.insert(out.end(), rec, rec + 68);
  }
  write_file_atomic(args.positional[2], out);
  return 0;
}

// Points on a scene's triangles as `lookup` queries (uniform in area, fixed seed): what a test of
// another tool's lookup feeds both implementations.
int cmd_points(const Args& args) {
  if (args.positional.size() != 3) throw Error("points needs SCENE COUNT OUT.bin");
  const Scene scene = load_scene(args.positional[0]);
  const std::string& cs = args.positional[1];
  char* end = nullptr;
  const unsigned long long count = std::strtoull(cs.c_str(), &end, 10);
  if (cs.empty() || *end != '\0' || count == 0 || count > 10000000) throw Error("COUNT must be a whole number in [1, 10000000], got '" + cs + "'");
  std::vector<double> cdf(scene.triangle_count());
  double total = 0.0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) cdf[t] = total += scene.area(t);
  Rng rng(args.integer("seed", 1, 0, UINT64_MAX), 0x706f696e7473ull);
  std::vector<uint8_t> out;
  for (unsigned long long k = 0; k < count; ++k) {
    const double u = (double(rng.next() >> 11) * 0x1.0p-53) * total;
    const uint32_t t = uint32_t(std::min<size_t>(size_t(std::upper_bound(cdf.begin(), cdf.end(), u) - cdf.begin()), cdf.size() - 1));
    const float ut = rng.uniform(), vt = rng.uniform();
    const glm::vec3 p = sample_triangle(scene.vertex(t, 0), scene.vertex(t, 1), scene.vertex(t, 2), ut, vt);
    const glm::vec3 n = glm::normalize(scene.cross(t));
    uint8_t rec[28];
    std::memcpy(rec, &t, 4), std::memcpy(rec + 4, &p, 12), std::memcpy(rec + 16, &n, 12);
    out.insert(out.end(), rec, rec + 28);
  }
  write_file_atomic(args.positional[2], out);
  return 0;
}

int cmd_export_dds(const Args& args) {
  if (args.positional.size() != 2) throw Error("export-dds needs FILE.radz OUT.dds");
  const Precomputed d = read_radz(args.positional[0]);
  write_dds(args.positional[1], d.transport);
  std::printf("wrote %s (%u x %u DXT1)\n", args.positional[1].c_str(), d.transport.padded, d.transport.padded);
  return 0;
}

// ---- rendering ----


Precomputed run_precompute(const Scene& scene, const PrecomputeSettings& ps, Stats& stats, bool quiet, bool memory_line) {
  auto t0 = Clock::now();
  const RayScene rays(scene);
  PrecomputeHooks hooks;
  hooks.after = [&](const char* stage, double seconds) { stats.time(stage, seconds); };
  hooks.memory_line = memory_line;
  Precomputed d = precompute(scene, rays, ps, hooks);
  const double nn = double(d.patches.size()) * double(d.patches.size());
  stats.size("form_factors_float", nn * 4);
  stats.size("transport_float_3ch", nn * 12);
  stats.size("transport_compressed", double(d.transport.block_bytes() + d.transport.outlier_bytes() +
                                            d.transport.permutation_bytes() + d.transport.row_scale_bytes()));
  if (!quiet)
    std::printf("precompute: %zu patches, %.3f bits per matrix element, %.2f s\n", d.patches.size(), d.transport.bits_per_element(),
                seconds_since(t0));
  return d;
}

int cmd_precompute(const Args& args) {
  if (args.positional.size() != 2) throw Error("precompute needs SCENE OUT.radz");
  const std::string out = args.positional[1];
  if (out.size() < 5 || out.compare(out.size() - 5, 5, ".radz") != 0) throw Error("the output must end in .radz: '" + out + "'");
  check_outputs({out});
  // --method prt: the same file with PRT's transfer vectors for its receivers (section PRTT), so
  // that `render --method prt` needs no precompute; the other sections are the radiosity method's,
  // which a .radz always holds.
  const std::string method = args.has("method") ? args.options.at("method") : "radiosity";
  if (method != "radiosity" && method != "prt") throw Error("precompute --method must be radiosity or prt (what a .radz holds), got '" + method + "'");
  const bool with_prt = method == "prt";
  if (!with_prt && (args.has("sh-order") || args.has("prt-bounces"))) throw Error("--sh-order and --prt-bounces are for precompute --method prt");
  PrecomputeSettings ps = precompute_settings(args);
  // PRT's rows serve every interreflection pass: the reused rows' ray count unless asked, as the
  // prt row makes them (methods/prt.cpp).
  if (with_prt && ps.tr.rays == 0) ps.tr.rays = kGatherRaysReused;
  PrtOptions po = prt_options(args);
  po.rays = ps.tr.rays, po.seed = ps.tr.seed;
  if (with_prt && ps.tr.kind != TransferKind::kGather)
    throw Error("precompute --method prt needs the final gather's receivers (--transfer gather, the default): their rows carry the interreflection");
  Stats stats;
  const Scene scene = load_scene(args.positional[0]);
  print_warnings(scene);
  if (with_prt) check_prt_scene(scene);
  const Precomputed d = run_precompute(scene, ps, stats, /*quiet=*/true, /*memory_line=*/true);
  if (with_prt) {
    auto t0 = Clock::now();
    const RayScene rays(scene);
    const PrtVectors t = prt_transfer(d.receivers, rays, po);
    stats.time("prt_transfer", seconds_since(t0));
    write_radz_prt(out, d, t, po);
    std::printf("PRT order %u (%u coefficients), %u bounces, %zu receivers\n", t.order, t.order * t.order, t.bounces, t.size());
  } else {
    write_radz(out, d);
  }
  std::printf("patches %zu, bounces %s, %.3f bits per matrix element, BC1 RMSE %.3f codes\n", d.patches.size(),
              d.transport.bounces ? std::to_string(d.transport.bounces).c_str() : "inf", d.transport.bits_per_element(),
              d.transport.bc1_rmse);
  std::printf("seconds:");
  for (const auto& [k, v] : stats.seconds) std::printf(" %s %.3f", k.c_str(), v);
  std::printf("\nwrote %s\n", out.c_str());
  return 0;
}

// Every command's frames: the method's row (methods/table.hpp) makes what does not depend on the lights
// (from `given` when a .radz was read), then lights the frames; the images, --bake and --stats
// are written here. `radz_out` (the one-shot --radz of a file not there yet) gets the precompute.
int render_method(const Scene& scene, const Method& method, const CreateRun& create, std::shared_ptr<const Precomputed> given,
                  const RenderSettings& r, const std::string& out, Stats& stats, const std::string& radz_out = "",
                  std::shared_ptr<const PrtVectors> prt = nullptr, const std::string& source = "") {
  std::vector<Light> lights = scene.lights;
  lights.insert(lights.end(), r.extra_lights.begin(), r.extra_lights.end());
  std::unique_ptr<gl::Context> ctx;
  if (method.gl) {
    auto t0 = Clock::now();
    ctx = gl::create_context(r.backend);
    stats.time("gl_setup", seconds_since(t0));
  }
  auto tr = Clock::now();
  const RayScene rays(scene);
  stats.time("ray_scene", seconds_since(tr));
  // Everything that does not depend on the lights is made once (the row's MethodRun): for the
  // patch methods on a software rasteriser (llvmpipe) the patches' direct light and the final image
  // run on the CPU with Embree (`radiosity bench frame`), on a real GPU in GL; --image / --direct choose.
  if (method.check_lights) method.check_lights(lights);
  const Camera cam = choose_camera(scene, r, &rays);
  const glm::ivec2 size = image_size(scene, r);
  const std::vector<std::string> warnings = view_warnings(scene, rays, cam, size, lights, r.sky, r.default_sky);
  // The bake's layout needs only the scene: made (and a too large atlas refused) before any precompute.
  Lightmap lightmap;
  if (!r.bake.empty()) {
    auto tl = Clock::now();
    lightmap = lightmap_layout(scene, r.lightmap);
    stats.time("bake_layout", seconds_since(tl));
    if (lightmap.over_budget && !r.quiet)
      std::fprintf(stderr, "radiosity: warning: --bake: the %u charts' padding alone takes more than --lightmap-texels %llu: the lightmap is %d x %d at %.3g texels per unit\n",
                   lightmap.charts, (unsigned long long)r.lightmap.budget, lightmap.width, lightmap.height, lightmap.texels_per_unit);
  }
  auto ts = Clock::now();
  const std::unique_ptr<MethodRun> run = create(MethodInputs{scene, rays, ctx.get(), given, nullptr, nullptr, prt, source});
  // Said once the run is made (an error making it is then the one line), before the frames.
  if (!r.quiet)
    for (const std::string& w : warnings) std::fprintf(stderr, "radiosity: warning: %s\n", w.c_str());
  for (const auto& [k, v] : run->setup_seconds) stats.time(k, v);
  if (!r.quiet && method.radz && !given && run->data()) {
    if (run->data()->transport.n == 0)  // one frame (MethodSettings::one_frame): S not formed
      std::printf("precompute: %zu patches, %.2f s; S not formed, this frame's light summed as its series (the dense S past %u terms); "
                  "--radz FILE forms, compresses and keeps S for other lights\n",
                  run->data()->patches.size(), seconds_since(ts), series_term_limit(uint32_t(run->data()->patches.size())));
    else
      std::printf("precompute: %zu patches, %.3f bits per matrix element, %.2f s%s\n", run->data()->patches.size(),
                  run->data()->transport.bits_per_element(), seconds_since(ts), radz_out.empty() ? " (--radz FILE keeps it for the next run)" : "");
  }
  if (!radz_out.empty()) write_radz(radz_out, *run->data());
  // --frames N: the punctual lights orbit the bounds' vertical axis, one turn over the N frames
  // (frame 0 is the scene as given); everything that does not depend on the lights is reused.
  const glm::vec3 pivot = 0.5f * (scene.bounds.lo + scene.bounds.hi);
  const std::vector<Light> base_lights = lights;
  Frame f;
  std::vector<double> frame_seconds;
  // 8-bit output's exposure: --exposure exact (linear unless --tone reinhard), else automatic from
  // the first frame (the same for every frame of --frames, so that they can be compared).
  const bool eight_bit = lower_extension(out) == ".png";
  Exposure exposure;
  AutoExposure automatic;
  for (uint32_t frame = 0; frame < r.frames; ++frame) {
    const float angle = 2.0f * float(M_PI) * float(frame) / float(r.frames);
    const glm::mat3 turn = glm::mat3(glm::rotate(glm::mat4(1.0f), angle, glm::vec3(0, 1, 0)));
    for (size_t k = 0; k < lights.size(); ++k) {
      lights[k].position = pivot + turn * (base_lights[k].position - pivot);
      lights[k].direction = turn * base_lights[k].direction;
    }
    f = run->render(lights, cam, size.x, size.y);
    for (const auto& [k, v] : f.times) stats.time(k, v);
    frame_seconds.push_back(f.times.back().second);
    if (frame == 0) {
      automatic = auto_exposure(f.image.rgb);
      exposure = chosen_exposure(r, automatic, f.image.rgb, eight_bit);
      if (!r.quiet && eight_bit && !r.has_exposure) {
        char tone[64] = "linear";
        if (exposure.white > 0.0f) std::snprintf(tone, sizeof tone, "Reinhard tone curve, white %.3g", exposure.white);
        if (automatic.lit_pixels == 0)
          std::printf("exposure: automatic, but no pixel sees light (EV 0)\n");
        else
          std::printf("exposure: automatic EV %+.2f, %s; --exposure %.2f sets it (linear unless --tone reinhard)\n", exposure.ev, tone, exposure.ev);
      }
    }
    if (const size_t at = out.find("%d"); at != std::string::npos) {  // every frame, %d -> its number
      write_image(out.substr(0, at) + std::to_string(frame) + out.substr(at + 2), f.image.width, f.image.height, f.image.rgb, exposure);
    } else if (frame + 1 == r.frames) {
      write_image(out, f.image.width, f.image.height, f.image.rgb, exposure);
    }
  }
  // A black image that nothing above explains (the lights reach nothing the camera sees, or too
  // little). At a given --exposure: its brightest pixel below half of an 8-bit sRGB step (linear
  // 0.5 / 255 / 12.92, sRGB's linear segment) shows as 0 everywhere in a PNG. Automatic: no pixel
  // sees light, or showing it would take more than kAutoExposureMax (what is left is a leak or noise).
  const float brightest = f.image.rgb.empty() ? 0.0f : *std::max_element(f.image.rgb.begin(), f.image.rgb.end());
  const float scale = std::exp2(exposure.ev);
  const bool black = r.has_exposure ? brightest * scale < 0.5f / 255.0f / 12.92f : !(brightest > 0.0f) || automatic.needed_ev > kAutoExposureMax;
  if (!r.quiet && warnings.empty() && black) {
    if (r.has_exposure || !(brightest > 0.0f))
      std::fprintf(stderr, "radiosity: warning: the image is black: its brightest pixel, %.3g, shows as 0 in 8 bits at --exposure %g; no light reaches what the camera sees, or raise --exposure\n",
                   brightest, exposure.ev);
    else
      std::fprintf(stderr, "radiosity: warning: the image is nearly black: its brightest pixel is %.3g, showing it would take EV %+.1f, beyond the automatic exposure's %+.0f; no light reaches what the camera sees, or give --exposure\n",
                   brightest, automatic.needed_ev, kAutoExposureMax);
  }
  // An 8-bit image at a given --exposure far from a usual one (EXR is linear: no hint): its mean
  // luminance more than two stops from middle grey (0.18), or a tenth of it clipped to white; the
  // exposure that would put the mean at middle grey is printed (--exposure stays exact).
  if (!r.quiet && !black && warnings.empty() && eight_bit && r.has_exposure && exposure.white == 0.0f) {
    double sum = 0.0;
    size_t clipped = 0;
    for (size_t k = 0; k + 2 < f.image.rgb.size(); k += 3) {
      const float* c = &f.image.rgb[k];
      sum += luminance(c);
      clipped += std::max({c[0], c[1], c[2]}) * scale >= 1.0f;
    }
    const size_t pixels = f.image.rgb.size() / 3;
    const double mean = sum / double(std::max<size_t>(pixels, 1)) * scale;
    const double suggest = r.exposure + std::log2(0.18 / std::max(mean, 1e-30));
    if (mean > 0.0 && (std::abs(std::log2(mean / 0.18)) > 2.0 || 10 * clipped > pixels))
      std::fprintf(stderr, "radiosity: warning: %s at --exposure %g: mean %.3g, %.0f%% of the pixels clipped to white; --exposure %.1f puts the mean at middle grey (0.18), or leave --exposure out for the automatic one\n",
                   out.c_str(), r.exposure, mean, 100.0 * double(clipped) / double(pixels), suggest);
  }
  if (r.frames > 1) {
    // One figure per part: the median over the frames (stats.time keeps the last frame's values).
    std::vector<double> sorted = frame_seconds;
    std::sort(sorted.begin(), sorted.end());
    stats.time("frame_median", sorted[sorted.size() / 2]);
    stats.time("frame_fastest", sorted.front());
    stats.time("frame_slowest", sorted.back());
  }
  const Precomputed* d = run->data();
  if (!r.bake.empty()) {
    // OUT.glb (the scene's materials, the lightmap, COLOR_0), OUT-lightmap.exr (its irradiance in
    // float) and OUT-unlit.glb (the radiance at the image's exposure), the last frame's light.
    auto tb = Clock::now();
    // The lights as the frame took them: one inside solid geometry lights nothing (inside_solid).
    const std::vector<Light> open = lights_in_the_open(lights, rays);
    bake_lightmap(lightmap, scene, d->receivers, f.receiver, rays, open, r.lightmap);
    stats.time("bake_lightmap", seconds_since(tb));
    auto tw = Clock::now();
    const std::vector<std::string> files = bake_outputs(r.bake);
    write_image(files[1], lightmap.width, lightmap.height, lightmap.irradiance, 0.0f);
    write_lightmapped_glb(files[0], scene, bake_corners(scene, d->receivers, f.receiver, rays, open), exposure.ev, lightmap,
                          std::filesystem::path(files[1]).filename().string());
    write_unlit_glb(files[2], scene, lightmap, exposure);
    stats.time("bake_write", seconds_since(tw));
  }
  for (const auto& [k, v] : run->precompute_bytes) stats.size(k, v);
  stats.size("image_rgb_float", double(f.image.rgb.size()) * 4);
  for (const auto& [k, v] : run->bytes) stats.size(k, v);
  stats.size("textures_rgba8", double(scene.texture_bytes()));  // in memory; on the GPU, plus a third for mipmaps
  if (!r.stats.empty()) stats.write(r.stats);
  if (!r.quiet) {
    std::printf("rendered %s (%dx%d%s) with %zu light(s), %s\n", out.c_str(), f.image.width, f.image.height,
                r.frames > 1 ? (", " + std::to_string(r.frames) + " frames").c_str() : "", lights.size(), run->summary().c_str());
    // The camera as --camera and --fov take it, so that a chosen view can be adjusted.
    std::printf("  camera: --camera %g,%g,%g,%g,%g,%g --fov %g%s\n", cam.eye.x, cam.eye.y, cam.eye.z, cam.target.x, cam.target.y, cam.target.z,
                glm::degrees(cam.yfov), r.has_camera ? "" : (" (" + cam.name + ")").c_str());
    if (const std::vector<std::string> files = bake_outputs(r.bake); !files.empty())
      std::printf("  baked %s, %s, %s (the last frame's light): %u charts, lightmap %d x %d at %.4g texels per unit\n", files[0].c_str(),
                  files[1].c_str(), files[2].c_str(), lightmap.charts, lightmap.width, lightmap.height, lightmap.texels_per_unit);
    for (const auto& [k, v] : stats.seconds) std::printf("  %-16s %.3f s\n", k.c_str(), v);
  }
  return 0;
}

int cmd_diff(const Args& args) {
  if (args.positional.size() != 2) throw Error("diff needs IMAGE REFERENCE");
  int w = 0, h = 0, rw = 0, rh = 0;
  const std::vector<float> a = read_image(args.positional[0], w, h), b = read_image(args.positional[1], rw, rh);
  if (w != rw || h != rh)
    throw Error("images differ in size: " + std::to_string(w) + "x" + std::to_string(h) + " vs " + std::to_string(rw) + "x" + std::to_string(rh));
  const float cap = args.has("cap") ? numbers(args.options.at("cap"), 1, "--cap")[0] : 1.0f;
  if (!(cap > 0.0f)) throw Error("--cap must be positive");
  const ImageError e = image_error(a, b, w, h, cap);
  std::printf("relative RMSE: full resolution %.4f, 8x8 blocks (capped at %g) %.4f\n", e.full, cap, e.blocks);
  // The means per channel: a bias (light lost or added) shows here, not in the RMSE.
  double ma[3] = {0, 0, 0}, mb[3] = {0, 0, 0};
  for (size_t i = 0; i < a.size(); ++i) ma[i % 3] += a[i], mb[i % 3] += b[i];
  std::printf("mean R G B: %.5g %.5g %.5g against %.5g %.5g %.5g (ratio %.4f %.4f %.4f)\n", ma[0] / (w * h), ma[1] / (w * h), ma[2] / (w * h),
              mb[0] / (w * h), mb[1] / (w * h), mb[2] / (w * h), mb[0] > 0 ? ma[0] / mb[0] : 0.0, mb[1] > 0 ? ma[1] / mb[1] : 0.0,
              mb[2] > 0 ? ma[2] / mb[2] : 0.0);
  return 0;
}

// --light may repeat: collect its values and hide them from Args.

int cmd_oneshot(int argc, char** argv) {
  std::vector<std::string> lights = take_lights(argc, argv);
  std::vector<std::string> allowed = render_options();
  allowed.insert(allowed.end(), kPrecomputeOptions.begin(), kPrecomputeOptions.end());
  allowed.push_back("radz");
  const Args args(argc, argv, allowed, {"quiet"});
  if (args.positional.size() != 2) throw Error("usage: radiosity SCENE OUT.(png|exr) [options] (see --help)");
  check_image_path(args.positional[1]);  // fail on a bad output name before any work
  RenderSettings r = render_settings(args, lights);
  check_method_options(args, r.method);
  const PrecomputeSettings ps = precompute_settings(args);
  const Method& method = method_named(r.method);
  const std::string radz = args.has("radz") ? args.text("radz") : "";
  check_outputs({args.positional[1], r.bake, r.stats, radz});
  check_bake_names(r.bake, {args.positional[1], r.stats, radz});
  // One frame, and no file to keep the precompute in: the paper's S would serve one product (a
  // --radz FILE that exists is read instead, and then its S serves). An option of the compression
  // asks for the compressed S, so it is formed then.
  const bool compression_asked = std::any_of(kCompressionOptions.begin(), kCompressionOptions.end(), [&](const char* o) { return args.has(o); });
  r.one_frame = r.frames == 1 && radz.empty() && !compression_asked;
  CreateRun create = configure_method(args, method, method_settings(r, ps));
  Stats stats;
  auto t0 = Clock::now();
  const Scene scene = load_scene(args.positional[0]);
  stats.time("load", seconds_since(t0));
  light_unlit_scene(args, scene, method, ps, r, create);
  if (!r.quiet) print_warnings(scene);
  std::shared_ptr<const Precomputed> given;
  if (method.radz && !radz.empty() && std::filesystem::exists(radz)) {
    auto d = std::make_shared<Precomputed>(read_radz(radz));
    // Reuse only what this scene and these settings would have produced; never a silent wrong image.
    // Every setting comes from the command line, the outliers per row too: their rule applied to
    // the file's patch count (the one count that follows from the scene, not from a setting).
    const Fingerprint want = make_fingerprint(scene, ps.so, form_factor_options(ps), ps.to, ps.co, ps.tr, ps.co.outliers_for(uint32_t(d->patches.size())));
    if (d->fingerprint.scene != want.scene)
      throw Error(radz, 0, "was precomputed for another scene (fingerprint mismatch); delete it or choose another --radz");
    if (d->fingerprint.settings != want.settings)
      throw Error(radz, 0, "was precomputed with other settings (" + settings_difference(d->fingerprint, want) +
                               "); delete it or pass the same options");
    if (!r.quiet) std::printf("reusing %s\n", radz.c_str());
    given = d;
  }
  return render_method(scene, method, create, given, r, args.positional[1], stats, given ? "" : radz);
}

int cmd_render(int argc, char** argv) {
  std::vector<std::string> lights = take_lights(argc, argv);
  std::vector<std::string> allowed = render_options();
  const Args args(argc, argv, allowed, {"quiet"});
  if (args.positional.size() != 3) throw Error("render needs SCENE FILE.radz OUT.(png|exr)");
  check_image_path(args.positional[2]);
  RenderSettings r = render_settings(args, lights);
  check_outputs({args.positional[2], r.bake, r.stats});
  check_bake_names(r.bake, {args.positional[2], r.stats});
  const Method& method = method_named(r.method);
  if (!method.render_command) throw Error("render lights the scene from FILE.radz; --method " + r.method + " needs the one-shot form");
  check_method_options(args, r.method);
  const PrecomputeSettings ps = precompute_settings(args);
  CreateRun create = configure_method(args, method, method_settings(r, ps));
  Stats stats;
  const Scene scene = load_scene(args.positional[0]);
  light_unlit_scene(args, scene, method, ps, r, create);
  if (!r.quiet) print_warnings(scene);
  std::shared_ptr<const Precomputed> given;
  std::shared_ptr<const PrtVectors> prt;
  const std::string& file = args.positional[1];
  if (method.radz || method.radz_prt) {
    given = std::make_shared<Precomputed>(read_radz(file));
    if (given->fingerprint.scene != scene.source_hash) throw Error(file, 0, "was precomputed for another scene (fingerprint mismatch)");
  }
  // The file's transfer vectors as they are (the row refuses an order or bounce count asked for
  // that is not theirs).
  if (method.radz_prt) prt = std::make_shared<PrtVectors>(read_radz_prt(file, *given));
  return render_method(scene, method, create, given, r, args.positional[2], stats, "", prt, file);
}

int run(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::fputs(usage().c_str(), argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  if (cmd == "--version") {
#ifdef RADIOSITY_MPI
    std::printf("radiosity %s (distributed precompute under mpirun: yes)\n", RADIOSITY_VERSION);
#else
    std::printf("radiosity %s (distributed precompute under mpirun: no)\n", RADIOSITY_VERSION);
#endif
    return 0;
  }
  // Hidden: the table's methods, one a line with the options each takes (its own, then those the
  // command line reads for it): tests/cli_oneshot.sh renders with each and checks --help names it.
  if (cmd == "methods") {
    for (const Method& m : methods()) {
      std::printf("%s", m.name.c_str());
      for (const OptionDoc& o : m.options) std::printf(" %s", o.name.c_str());
      for (const std::string& o : m.accepts) std::printf(" %s", o.c_str());
      std::printf("\n");
    }
    return 0;
  }
  if (cmd == "info") return cmd_info(Args(argc - 2, argv + 2, {}));
  if (cmd == "patches") return cmd_patches(Args(argc - 2, argv + 2, {"patches", "seed"}));
  if (cmd == "precompute") {
    std::vector<std::string> allowed = kPrecomputeOptions;
    allowed.insert(allowed.end(), {"method", "sh-order", "prt-bounces"});
    return cmd_precompute(Args(argc - 2, argv + 2, allowed));
  }
  if (cmd == "inspect") return cmd_inspect(Args(argc - 2, argv + 2, {}));
  if (cmd == "export-dds") return cmd_export_dds(Args(argc - 2, argv + 2, {}));
  if (cmd == "multiply") return cmd_multiply(Args(argc - 2, argv + 2, {}));
  if (cmd == "lookup") return cmd_lookup(Args(argc - 2, argv + 2, {}));
  if (cmd == "points") return cmd_points(Args(argc - 2, argv + 2, {"seed"}));
  if (cmd == "bench") {
    if (argc < 3) throw Error("bench needs a stage: simplify, precompute, formfactors, compression, matvec, frame, frames, stability, transfer, views or oneshot");
    const std::string stage = argv[2];
    if (stage == "transfer") return cmd_bench_transfer(argc - 3, argv + 3);
    if (stage == "views") return cmd_bench_views(argc - 3, argv + 3);
    if (stage == "oneshot") return cmd_bench_oneshot(argc - 3, argv + 3);
    Args args(argc - 3, argv + 3, {"patches", "rays", "seed", "threads", "bounces", "preset", "shift", "outliers", "order", "encoder", "gl", "spp",
                                   "subdivide", "counts", "solvers", "camera", "fov", "size", "transfer", "gather-rays", "gather-subdivision", "gather-bounces",
                                   "gather-cells", "frames", "pixel-gather", "gather-spacing", "gather-near"});
    tbb::global_control threads(tbb::global_control::max_allowed_parallelism,
                                size_t(args.integer("threads", tbb::info::default_concurrency(), 1, 1024)));
    if (stage == "simplify") return cmd_bench_simplify(args);
    if (stage == "precompute") return cmd_bench_precompute(args);
    if (stage == "formfactors") return cmd_bench_formfactors(args);
    if (stage == "compression") return cmd_bench_compression(args);
    if (stage == "matvec") return cmd_bench_matvec(args);
    if (stage == "frame") return cmd_bench_frame(args);
    if (stage == "frames") return cmd_bench_frames(args);
    if (stage == "stability") return cmd_bench_stability(args);
    throw Error("unknown bench stage '" + stage + "' (expected simplify, precompute, formfactors, compression, matvec, frame, frames, stability, transfer, views or oneshot)");
  }
  if (cmd == "render") return cmd_render(argc - 2, argv + 2);
  if (cmd == "diff") return cmd_diff(Args(argc - 2, argv + 2, {"cap"}));
  if (cmd == "compare") return cmd_compare(argc - 2, argv + 2);
  // Anything else that names a scene file is the one-shot form: radiosity SCENE OUT.
  if (cmd.find('.') != std::string::npos && cmd.rfind("--", 0) != 0) return cmd_oneshot(argc - 1, argv + 1);
  throw Error("unknown command '" + cmd + "' (see radiosity --help)");
}

}  // namespace radiosity::cli

int main(int argc, char** argv) {
#ifdef RADIOSITY_MPI
  if (radiosity::dist::under_mpirun()) return radiosity::cli::run_mpi(argc, argv);
#else
  // Started by mpirun without the MPI build: every rank would run the whole precompute alone.
  if (const char* size = std::getenv("OMPI_COMM_WORLD_SIZE"); size && std::atoi(size) > 1) {
    std::fprintf(stderr, "radiosity: error: this binary was built without MPI (RADIOSITY_MPI=OFF); run it without mpirun\n");
    return 1;
  }
#endif
  try {
    return radiosity::cli::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "radiosity: error: %s\n", e.what());
    return 1;
  }
}
