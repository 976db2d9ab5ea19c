// formats/radz.cpp - the .radz container (formats/RADZ.md): writer (atomic), reader (treats its input
// as hostile: every size, index and checksum is checked before use), fingerprints, and DDS export.
#include <algorithm>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>

#include "formats/radz_prt.hpp"
#include "radiosity.hpp"
#include "formats/scene.hpp"
#include "formats/files.hpp"
#include "formats/radz.hpp"
#include "formats/deflate.hpp"
#include "methods/prt.hpp"

#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>

namespace radiosity {

namespace {

constexpr char kMagic[8] = {'R', 'A', 'D', 'Z', '\r', '\n', '\x1a', '\n'};
constexpr uint32_t kVersion = 4;
constexpr size_t kHeaderBytes = 32, kEntryBytes = 24, kHeadBytes = 68, kFprtBytes = 112;
const char* const kTags[] = {"HEAD", "FPRT", "PTCH", "EMIT", "SKYV", "GRID", "PERM", "OUTL", "SCAL", "BC1B", "RECV", "TMAP", "GATH"};
constexpr size_t kRecvHeaderBytes = 52, kRecvRecordBytes = 60;
constexpr size_t kPrttHeaderBytes = 24;  // PRTT (optional): PRT's transfer vectors
// Voxels of GRID and of RECV's grid: a renderer's per-voxel arrays and the 32-bit voxel arithmetic
// (VoxelGrid::linear, coords) stay small and exact below it (RADZ.md, Validation).
constexpr uint64_t kMaxVoxels = kMaxGridVoxels;  // radiosity.hpp, RADZ.md
constexpr uint32_t kMaxBounces = 1u << 16;  // HEAD's and FPRT's bounces: 0 (infinity) or 1 .. 2^16, as `precompute --bounces`

// The fuzzing build (tests/fuzz, libFuzzer's convention) skips the checksum comparisons, so that the
// fuzzer's mutations reach the section parsers instead of stopping at a CRC; every other check runs.
#ifdef FUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION
constexpr bool kCompareChecksums = false;
#else
constexpr bool kCompareChecksums = true;
#endif

// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320), as zlib and PNG compute it.
uint32_t crc32(const uint8_t* data, size_t size) {
  static uint32_t table[256] = {};
  static const bool ready = [] {
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      table[i] = c;
    }
    return true;
  }();
  (void)ready;
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < size; ++i) c = table[(c ^ data[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

// FNV-1a 64 over raw bytes.
struct Fnv {
  uint64_t h = 0xcbf29ce484222325ull;
  void bytes(const void* p, size_t n) {
    const uint8_t* b = static_cast<const uint8_t*>(p);
    for (size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 0x100000001b3ull;
  }
  template <class T> void pod(const T& v) { bytes(&v, sizeof v); }
};

// Little-endian writer into a byte vector (this code assumes a little-endian host, checked below).
static_assert(std::endian::native == std::endian::little, "radz I/O assumes a little-endian host");
struct Out {
  std::vector<uint8_t> b;
  template <class T> void pod(const T& v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    b.insert(b.end(), p, p + sizeof v);
  }
  template <class T> void array(const std::vector<T>& v) {
    const auto* p = reinterpret_cast<const uint8_t*>(v.data());
    b.insert(b.end(), p, p + v.size() * sizeof(T));
  }
  void vec3(glm::vec3 v) { pod(v.x), pod(v.y), pod(v.z); }
  void align(size_t a) { while (b.size() % a) b.push_back(0); }
};

// Bounds-checked little-endian reader over one section; every read names the section on failure.
class In {
 public:
  In(const std::string& file, const std::string& tag, const uint8_t* p, size_t size)
      : file_(file), tag_(tag), p_(p), size_(size) {}
  template <class T> T pod() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, p_ + at_, sizeof v);
    at_ += sizeof v;
    return v;
  }
  float finite() {
    float v = pod<float>();
    if (!std::isfinite(v)) fail("non-finite number");
    return v;
  }
  glm::vec3 vec3() { float x = finite(), y = finite(), z = finite(); return {x, y, z}; }
  template <class T> void array(std::vector<T>& v, uint64_t count) {
    if (count > (size_ - at_) / sizeof(T)) fail("shorter than its header says");
    v.resize(count);
    if (count == 0) return;  // memcpy's pointers must be valid even for zero bytes (C11 7.24.1)
    std::memcpy(v.data(), p_ + at_, count * sizeof(T));
    at_ += count * sizeof(T);
  }
  // Skips the padding to a multiple of a (from the section start), which must be zero bytes.
  void skip_zero_padding(size_t a) {
    while (at_ % a) {
      need(1);
      if (p_[at_++] != 0) fail("has a non-zero padding byte");
    }
  }
  void end() {
    if (at_ != size_) fail("has " + std::to_string(size_ - at_) + " unexpected trailing bytes");
  }
  [[noreturn]] void fail(const std::string& what) const { throw Error(file_, 0, "section " + tag_ + " " + what); }

 private:
  void need(size_t n) {
    if (n > size_ - at_) fail("is truncated");
  }
  std::string file_, tag_;
  const uint8_t* p_;
  size_t size_, at_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Packed sections (RADZ.md, "Packed sections"): RECV, TMAP and GATH are stored as their plain
// header, the plain section's size (u64), then one zlib stream of the rest with each array's
// fields as byte planes, sorted fields delta-coded. The transform only reorders and re-codes bytes
// (the body keeps its size), so both readers validate the plain layout exactly as written.
// ---------------------------------------------------------------------------------------------

constexpr uint64_t kMaxDeflateRatio = 1032;  // RADZ.md, Packed sections

// One array of a plain section's body: `count` records of `fields` little-endian unsigned values of
// `width` bytes (2 or 4); bit f of `delta` set: field f is stored as zigzag-coded differences.
struct PackedArray {
  uint64_t count;
  uint32_t fields, width, delta;
};

size_t plain_header_bytes(const std::string& tag) { return tag == "RECV" ? kRecvHeaderBytes : tag == "TMAP" ? 20 : 8; }

uint32_t header_u32(std::span<const uint8_t> header, size_t at) {
  uint32_t v;
  std::memcpy(&v, header.data() + at, 4);
  return v;
}

// The arrays of a plain section's body, in order, from its header's counts; R is RECV's receiver
// count (TMAP's neighbour index and GATH's row index have R + 1 entries). Any header gives a list:
// a reader refuses a section whose counts do not match its size after unpacking it.
std::vector<PackedArray> packed_arrays(const std::string& tag, std::span<const uint8_t> header, uint64_t R) {
  if (tag == "RECV") {
    // Records: centre, normal, albedo (9 floats), voxel (non-decreasing: delta), patch, emitter
    // irradiance, sky; then a final gather's sample points (point, normal).
    const uint64_t nr = header_u32(header, 4), m = header_u32(header, 8);
    std::vector<PackedArray> a = {{nr, 15, 4, 1u << 9}};
    if (header_u32(header, 0) == 1) a.push_back({nr * m, 6, 4, 0});
    return a;
  }
  if (tag == "TMAP") {
    const uint64_t T = header_u32(header, 0), E = header_u32(header, 4), C = header_u32(header, 8), P = header_u32(header, 12),
                   N = header_u32(header, 16);
    return {{T + 1, 1, 4, 1}, {E, 3, 4, 7}, {C, 3, 4, 1}, {P, 4, 4, 0}, {R + 1, 1, 4, 1}, {N, 1, 4, 1}};
  }
  assert(tag == "GATH");
  const uint64_t nnz = header_u32(header, 0), width = header_u32(header, 4);
  if (width != 2 && width != 4) return {};  // kind 0 (width 0), or a width a reader refuses
  return {{R + 1, 1, 4, 1}, {nnz, 1, uint32_t(width), 1}, {nnz, 1, 2, 0}};
}

// Plain body -> packed body (pack) or back. An array that does not fit in what is left, and every
// one after it, stays as it is, as do the bytes after the last array (GATH's padding).
void transform_body(std::span<const uint8_t> in, std::span<uint8_t> out, const std::vector<PackedArray>& arrays, bool pack) {
  assert(out.size() == in.size());
  std::copy(in.begin(), in.end(), out.begin());
  uint64_t at = 0;
  for (const PackedArray& a : arrays) {
    // A forged count (R M can pass 2^64) must not wrap: an array has at most as many records as bytes.
    if (a.count > in.size() - at || a.count * a.fields * a.width > in.size() - at) break;
    const uint64_t bytes = a.count * a.fields * a.width;
    const uint32_t w = a.width;
    const uint64_t mask = w == 4 ? 0xFFFFFFFFull : 0xFFFFull, sign = 1ull << (8 * w - 1);
    for (uint32_t f = 0; f < a.fields; ++f) {
      const uint8_t* src = in.data() + at;
      uint8_t* dst = out.data() + at;
      const uint64_t planes = uint64_t(f) * a.count * w;  // field f's planes: byte k of value i at k count + i
      const bool delta = (a.delta >> f) & 1;
      uint64_t prev = 0;
      for (uint64_t i = 0; i < a.count; ++i) {
        const uint64_t rec = (i * a.fields + f) * w;  // value i of field f in the record layout
        uint64_t v = 0;
        if (pack) {
          for (uint32_t k = 0; k < w; ++k) v |= uint64_t(src[rec + k]) << (8 * k);
          if (delta) {
            const uint64_t d = (v - prev) & mask;  // the difference as a w-byte two's complement value
            prev = v;
            v = ((d << 1) ^ (d & sign ? mask : 0)) & mask;  // zigzag: 0, -1, 1, -2 .. -> 0, 1, 2, 3 ..
          }
          for (uint32_t k = 0; k < w; ++k) dst[planes + k * a.count + i] = uint8_t(v >> (8 * k));
        } else {
          for (uint32_t k = 0; k < w; ++k) v |= uint64_t(src[planes + k * a.count + i]) << (8 * k);
          if (delta) {
            const uint64_t d = (v >> 1) ^ (v & 1 ? mask : 0);
            v = prev = (prev + d) & mask;
          }
          for (uint32_t k = 0; k < w; ++k) dst[rec + k] = uint8_t(v >> (8 * k));
        }
      }
    }
    at += bytes;
  }
}

}  // namespace

std::vector<uint8_t> pack_radz_section(const std::string& tag, const std::vector<uint8_t>& plain, uint64_t R) {
  const size_t h = plain_header_bytes(tag);
  assert(plain.size() >= h);
  const std::span<const uint8_t> header(plain.data(), h), body(plain.data() + h, plain.size() - h);
  std::vector<uint8_t> packed(body.size());
  transform_body(body, packed, packed_arrays(tag, header, R), true);
  const std::vector<uint8_t> z = zlib_compress(packed);
  std::vector<uint8_t> out(plain.begin(), plain.begin() + ptrdiff_t(h));
  const uint64_t size = plain.size();
  const auto* sp = reinterpret_cast<const uint8_t*>(&size);
  out.insert(out.end(), sp, sp + 8);
  out.insert(out.end(), z.begin(), z.end());
  return out;
}

std::vector<uint8_t> unpack_radz_section(const std::string& file, const std::string& tag, std::span<const uint8_t> stored, uint64_t R) {
  const size_t h = plain_header_bytes(tag);
  auto fail = [&](const std::string& what) { return Error(file, 0, "section " + tag + " " + what); };
  if (stored.size() < h + 8)
    throw fail("is " + std::to_string(stored.size()) + " bytes, shorter than its " + std::to_string(h) + "-byte header and plain size");
  uint64_t size;
  std::memcpy(&size, stored.data() + h, 8);
  if (size < h) throw fail("states a plain size of " + std::to_string(size) + " bytes, less than its header");
  // Deflate gives at most 1,032 bytes a byte of stream (a 258-byte match costs at least two bits),
  // so a larger stated size is refused before a byte is inflated: the plain sections a file can
  // claim stay within about a thousand times its own size, as they stay within its size unpacked.
  const uint64_t stream = stored.size() - h - 8;
  if (size - h > kMaxDeflateRatio * stream + 1024)
    throw fail("states a plain size of " + std::to_string(size) + " bytes, more than its " + std::to_string(stream) +
               "-byte zlib stream can hold");
  std::string why;
  std::optional<std::vector<uint8_t>> body = zlib_inflate_exact(stored.subspan(h + 8), size - h, why);
  if (!body) throw fail("(packed) " + why);
  const std::span<const uint8_t> header(stored.data(), h);
  std::vector<uint8_t> plain(h + body->size());
  std::copy(header.begin(), header.end(), plain.begin());
  transform_body(*body, std::span<uint8_t>(plain).subspan(h), packed_arrays(tag, header, R), false);
  return plain;
}

// =============================================================================================
// Fingerprints
// =============================================================================================

void SourceHash::add_file(std::span<const uint8_t> bytes) {
  Fnv h{value};
  h.pod(uint64_t(bytes.size()));
  h.bytes(bytes.data(), bytes.size());
  value = h.h;
}

std::vector<uint8_t> Fingerprint::settings_bytes() const {
  Out o;
  o.pod(patch_budget), o.pod(samples_per_patch), o.pod(rays_per_patch), o.pod(bounces), o.pod(seed), o.pod(shift);
  o.pod(outliers_per_row), o.pod(order), o.pod(encoder), o.pod(flags), o.pod(max_normal_angle_deg);
  o.pod(form_factor_seed), o.pod(compress_seed), o.pod(weight_floor);
  o.pod(transfer_kind), o.pod(transfer_subdivision), o.pod(transfer_cells_per_diagonal), o.pod(transfer_samples), o.pod(transfer_rays);
  o.pod(transfer_emitter_rays), o.pod(transfer_bounces);
  assert(o.b.size() == kFprtBytes - 16);
  return o.b;
}

Fingerprint make_fingerprint(const Scene& scene, const SimplifyOptions& so, const FormFactorOptions& fo,
                             const TransportOptions& to, const CompressOptions& co, const TransferOptions& tr,
                             uint32_t outliers_per_row) {
  Fingerprint f;
  f.scene = scene.source_hash;
  f.patch_budget = so.patch_budget;
  f.samples_per_patch = so.samples_per_patch;
  f.rays_per_patch = fo.rays_per_patch;
  f.bounces = to.bounces;
  f.seed = so.seed;
  f.shift = co.shift;
  f.outliers_per_row = outliers_per_row;
  f.order = uint32_t(co.order);
  f.encoder = uint32_t(co.encoder);
  f.flags = (co.normalize ? 1u : 0u) | (co.row_correction ? 2u : 0u) | (fo.symmetrize ? 4u : 0u);
  f.max_normal_angle_deg = so.max_normal_angle_deg;
  f.form_factor_seed = fo.seed;
  f.compress_seed = co.seed;
  f.weight_floor = co.weight_floor;
  f.transfer_kind = uint32_t(tr.kind);
  // A transfer through the patches uses none of the gather's settings: they stay 0.
  if (tr.kind == TransferKind::kGather) {
    f.transfer_subdivision = tr.subdivision;
    f.transfer_cells_per_diagonal = tr.cells_per_diagonal;
    f.transfer_samples = tr.samples;
    f.transfer_rays = gather_rays(tr);  // as cast: an automatic count and the same count asked for match
    f.transfer_emitter_rays = tr.emitter_rays;
    f.transfer_bounces = tr.bounces;
  }
  const std::vector<uint8_t> b = f.settings_bytes();
  Fnv h;
  h.bytes(b.data(), b.size());
  f.settings = h.h;
  return f;
}

// =============================================================================================
// Writer
// =============================================================================================

namespace {

// The thirteen sections of d, then `extra` (tag, bytes) when given: the optional PRTT.
void write_sections(const std::string& path, const Precomputed& d, const std::pair<const char*, const Out*>& extra) {
  const Patches& p = d.patches;
  const CompressedTransport& t = d.transport;
  const uint32_t n = t.n;
  assert(p.size() == n && t.perm.size() == n);
  // A file no reader accepts is not written: the grids' voxel limit is the one rule of the format
  // that settings (a fine gather cell) can break.
  for (const auto& [what, g] : {std::pair<const char*, const VoxelGrid&>{"patches'", p.grid}, {"receivers'", d.receivers.grid}})
    if (const uint64_t v = uint64_t(g.dims.x) * uint64_t(g.dims.y) * uint64_t(g.dims.z); v > kMaxVoxels)
      throw Error(path, 0, std::string("the ") + what + " grid has " + std::to_string(v) + " voxels, more than a .radz holds (" +
                               std::to_string(kMaxVoxels) + "): use a coarser --gather-cells or --gather-subdivision");
  const uint32_t m = n ? p.sample_begin[1] - p.sample_begin[0] : 0;
  std::map<std::string, Out> sec;

  Out& head = sec["HEAD"];
  head.pod(n), head.pod(t.padded), head.pod(t.bounces), head.pod(uint32_t(3));
  for (int c = 0; c < 3; ++c) head.pod(t.max[c]);
  for (int c = 0; c < 3; ++c) head.pod(t.shift[c]);
  head.pod(uint32_t(2));  // outlier rule 2: the largest `outliers_per_row` entries of each row, as residuals
  head.pod(t.outliers_per_row), head.pod(uint32_t(t.encoder)), head.pod(uint32_t(t.order));
  head.pod(t.outlier_col_bytes()), head.pod(m), head.pod(uint32_t(t.outlier_col.size()));
  assert(head.b.size() == kHeadBytes);

  Out& fp = sec["FPRT"];
  const Fingerprint& f = d.fingerprint;
  fp.pod(f.scene), fp.pod(f.settings), fp.array(f.settings_bytes());
  assert(fp.b.size() == kFprtBytes);

  Out& pt = sec["PTCH"];
  for (uint32_t i = 0; i < n; ++i) {
    pt.vec3(p.center[i]), pt.vec3(p.normal[i]), pt.pod(p.area[i]), pt.vec3(p.albedo[i]), pt.vec3(p.emission[i]);
    pt.pod(p.voxel[i]);
  }
  for (size_t q = 0; q < size_t(n) * m; ++q) pt.vec3(p.sample_point[q]), pt.vec3(p.sample_normal[q]);

  Out& emit = sec["EMIT"];
  assert(d.emitter_irradiance.size() == n);
  for (const glm::vec3& v : d.emitter_irradiance) emit.vec3(v);

  Out& sky = sec["SKYV"];
  assert(d.sky_visibility.size() == n);
  for (float v : d.sky_visibility) sky.pod(v);

  Out& grid = sec["GRID"];
  grid.vec3(p.grid.origin), grid.pod(p.grid.cell);
  for (int k = 0; k < 3; ++k) grid.pod(uint32_t(p.grid.dims[k]));

  sec["PERM"].array(t.perm);

  sec["OUTL"].b = encode_outliers(t);

  Out& sc = sec["SCAL"];
  for (const glm::vec3& v : t.row_scale) sc.vec3(v);
  for (const glm::vec3& v : t.column_scale) sc.vec3(v);

  sec["BC1B"].array(t.blocks);

  // The transfer: the receivers, their lookup and (a final gather) their rows.
  const Receivers& r = d.receivers;
  const uint32_t nr = uint32_t(r.size());
  const bool gather = r.kind == TransferKind::kGather;
  assert(nr > 0 && r.pieces.begin.size() >= 1);
  Out& rv = sec["RECV"];
  rv.pod(uint32_t(r.kind)), rv.pod(nr), rv.pod(gather ? r.samples : 0u), rv.pod(gather ? r.rays : 0u), rv.pod(gather ? r.bounces : 0u);
  rv.pod(r.cos_max);
  rv.vec3(r.grid.origin), rv.pod(r.grid.cell);
  for (int k = 0; k < 3; ++k) rv.pod(uint32_t(r.grid.dims[k]));
  assert(rv.b.size() == kRecvHeaderBytes);
  for (uint32_t i = 0; i < nr; ++i) {
    rv.vec3(r.center[i]), rv.vec3(r.normal[i]), rv.vec3(r.albedo[i]), rv.pod(r.voxel[i]), rv.pod(r.patch[i]);
    rv.vec3(r.emitter_irradiance[i]), rv.pod(r.sky[i]);
  }
  if (gather)
    for (size_t q = 0; q < r.sample_point.size(); ++q) rv.vec3(r.sample_point[q]), rv.vec3(r.sample_normal[q]);

  const PieceTable& pt_ = r.pieces;
  Out& tm = sec["TMAP"];
  tm.pod(uint32_t(pt_.begin.size() - 1)), tm.pod(uint32_t(pt_.entries())), tm.pod(uint32_t(pt_.cut_first.size()));
  tm.pod(uint32_t(pt_.cut_plane.size())), tm.pod(uint32_t(r.neighbour.size()));
  tm.array(pt_.begin);
  for (size_t e = 0; e < pt_.entries(); ++e) tm.pod(pt_.voxel[e]), tm.pod(pt_.element[e]), tm.pod(pt_.cut[e]);
  for (size_t c = 0; c < pt_.cut_first.size(); ++c) tm.pod(pt_.cut_first[c]), tm.pod(pt_.cut_count[c]), tm.pod(pt_.cut_sides[c]);
  for (const glm::vec4& pl : pt_.cut_plane) tm.pod(pl.x), tm.pod(pl.y), tm.pod(pl.z), tm.pod(pl.w);
  tm.array(r.neighbour_begin);
  tm.array(r.neighbour);

  Out& ga = sec["GATH"];
  const uint32_t width = Receivers::narrow_rows(nr) ? 2 : 4;  // bytes per receiver index, as OUTL's columns
  ga.pod(uint32_t(gather ? r.row_entries() : 0)), ga.pod(gather ? width : 0u);
  if (gather) {
    assert((width == 2) == r.row_receiver32.empty());
    ga.array(r.row_begin);
    width == 2 ? ga.array(r.row_receiver16) : ga.array(r.row_receiver32);
    ga.array(r.row_count);
    ga.align(4);
  }

  // The transfer's three sections are stored packed, each on its own thread (zlib is serial).
  tbb::parallel_invoke([&] { rv.b = pack_radz_section("RECV", rv.b, nr); }, [&] { tm.b = pack_radz_section("TMAP", tm.b, nr); },
                       [&] { ga.b = pack_radz_section("GATH", ga.b, nr); });

  // Layout: header, table, then the sections in kTags order (and the extra one last), each 8-byte
  // aligned.
  std::vector<std::pair<const char*, const Out*>> order;
  for (const char* tag : kTags) order.push_back({tag, &sec[tag]});
  if (extra.second) order.push_back(extra);
  const uint32_t count = uint32_t(order.size());
  Out file;
  file.b.resize(kHeaderBytes + count * kEntryBytes, 0);
  Out table;
  for (const auto& [tag, sp] : order) {
    const Out& s = *sp;
    file.align(8);
    const uint64_t offset = file.b.size(), size = s.b.size();
    file.b.insert(file.b.end(), s.b.begin(), s.b.end());
    table.b.insert(table.b.end(), tag, tag + 4);
    table.pod(crc32(s.b.data(), s.b.size())), table.pod(offset), table.pod(size);
  }
  std::memcpy(file.b.data() + kHeaderBytes, table.b.data(), table.b.size());
  Out header;
  header.b.insert(header.b.end(), kMagic, kMagic + 8);
  header.pod(kVersion), header.pod(count), header.pod(uint64_t(file.b.size()));
  header.pod(crc32(table.b.data(), table.b.size())), header.pod(uint32_t(0));
  std::memcpy(file.b.data(), header.b.data(), kHeaderBytes);

  write_file_atomic(path, file.b);
}

}  // namespace

void write_radz(const std::string& path, const Precomputed& d) { write_sections(path, d, {nullptr, nullptr}); }

// PRTT (RADZ.md): order, bounces, R, rays u32, seed u64, then R x K floats of the shadowed transfer
// and R x 3 x K of the interreflected one, K = order^2.
void write_radz_prt(const std::string& path, const Precomputed& d, const PrtVectors& prt, const PrtOptions& options) {
  [[maybe_unused]] const uint32_t nr = uint32_t(d.receivers.size()), K = prt.order * prt.order;
  assert(d.receivers.kind == TransferKind::kGather && prt.size() == nr && prt.total.size() == size_t(nr) * 3 * K);
  Out o;
  o.pod(prt.order), o.pod(prt.bounces), o.pod(nr), o.pod(options.rays), o.pod(options.seed);
  assert(o.b.size() == kPrttHeaderBytes);
  o.array(prt.direct);
  o.array(prt.total);
  write_sections(path, d, {"PRTT", &o});
}

// OUTL (RADZ.md): (n + 1) x u32 row index, K columns of col_bytes bytes, zero padding to 4, K x vec3.
std::vector<uint8_t> encode_outliers(const CompressedTransport& t) {
  Out ol;
  ol.array(t.outlier_begin);
  for (uint32_t c : t.outlier_col) t.outlier_col_bytes() == 2 ? ol.pod(uint16_t(c)) : ol.pod(c);
  ol.align(4);
  for (const glm::vec3& v : t.outlier_value) ol.vec3(v);
  return ol.b;
}

void decode_outliers(const std::string& file, std::span<const uint8_t> bytes, uint32_t count, uint32_t col_bytes, CompressedTransport& t) {
  const uint32_t n = t.n;
  In ol(file, "OUTL", bytes.data(), bytes.size());
  ol.array(t.outlier_begin, uint64_t(n) + 1);
  if (t.outlier_begin[0] != 0 || t.outlier_begin[n] != count) ol.fail("row index does not match the outlier count");
  for (uint32_t i = 0; i < n; ++i)
    if (t.outlier_begin[i + 1] < t.outlier_begin[i] || t.outlier_begin[i + 1] - t.outlier_begin[i] > t.outliers_per_row)
      ol.fail("row " + std::to_string(i) + " has a bad outlier range");
  t.outlier_col.resize(count);
  for (uint32_t q = 0; q < count; ++q) t.outlier_col[q] = col_bytes == 2 ? ol.pod<uint16_t>() : ol.pod<uint32_t>();
  ol.skip_zero_padding(4);
  t.outlier_value.resize(count);
  for (uint32_t q = 0; q < count; ++q) t.outlier_value[q] = ol.vec3();
  ol.end();
  for (uint32_t i = 0; i < n; ++i)
    for (uint32_t q = t.outlier_begin[i]; q < t.outlier_begin[i + 1]; ++q)
      if (t.outlier_col[q] >= n || (q > t.outlier_begin[i] && t.outlier_col[q] <= t.outlier_col[q - 1]))
        ol.fail("row " + std::to_string(i) + " has an outlier column out of range or out of order");
}

// =============================================================================================
// Reader
// =============================================================================================

namespace {

std::vector<uint8_t> read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path, 0, "cannot open file");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw Error(path, 0, "cannot read file");
  in.seekg(0);
  std::vector<uint8_t> data(static_cast<size_t>(size));
  if (!in.read(reinterpret_cast<char*>(data.data()), size)) throw Error(path, 0, "cannot read file");
  return data;
}

struct Table {
  std::vector<RadzSection> sections;
  std::map<std::string, size_t> index;
};

Table parse_table(const std::string& path, const std::vector<uint8_t>& data) {
  if (data.size() < kHeaderBytes) throw Error(path, 0, "not a .radz file (too short for a header)");
  if (std::memcmp(data.data(), kMagic, 8) != 0) throw Error(path, 0, "not a .radz file (wrong magic)");
  In h(path, "header", data.data() + 8, kHeaderBytes - 8);
  const uint32_t version = h.pod<uint32_t>(), count = h.pod<uint32_t>();
  const uint64_t file_size = h.pod<uint64_t>();
  const uint32_t table_crc = h.pod<uint32_t>(), reserved = h.pod<uint32_t>();
  if (version >= 1 && version < kVersion)
    throw Error(path, 0, ".radz version " + std::to_string(version) + " (an older radiosity wrote it); this build reads version 4 only: run `radiosity precompute` again");
  if (version != kVersion) throw Error(path, 0, "unsupported .radz version " + std::to_string(version) + " (this build reads 4)");
  if (file_size > data.size())
    throw Error(path, 0, "file is " + std::to_string(data.size()) + " bytes but its header says " + std::to_string(file_size) + " (truncated)");
  if (file_size < data.size())
    throw Error(path, 0, "file is " + std::to_string(data.size()) + " bytes but its header says " + std::to_string(file_size) +
                             " (trailing bytes after the end)");
  if (reserved != 0) throw Error(path, 0, "header's reserved field is " + std::to_string(reserved) + ", must be 0");
  if (count == 0 || count > 64 || kHeaderBytes + uint64_t(count) * kEntryBytes > data.size())
    throw Error(path, 0, "section table is damaged");
  if (kCompareChecksums && crc32(data.data() + kHeaderBytes, count * kEntryBytes) != table_crc) throw Error(path, 0, "section table checksum mismatch");
  Table t;
  In e(path, "table", data.data() + kHeaderBytes, count * kEntryBytes);
  uint64_t end_of_previous = kHeaderBytes + uint64_t(count) * kEntryBytes;
  for (uint32_t k = 0; k < count; ++k) {
    RadzSection s;
    char tag[4];
    for (char& c : tag) c = char(e.pod<uint8_t>());
    s.tag.assign(tag, 4);
    s.crc = e.pod<uint32_t>();
    s.offset = e.pod<uint64_t>();
    s.size = e.pod<uint64_t>();
    if (s.offset < end_of_previous || s.offset > data.size() || s.size > data.size() - s.offset)
      throw Error(path, 0, "section " + s.tag + " lies outside the file or overlaps the header, the table or another section");
    // The layout is fixed by the sizes (RADZ.md, Layout): each section at the first multiple of 8
    // at or after the end of the one before (the table's end, itself a multiple of 8, for the first),
    // zero bytes between, so that no byte of the file is outside a checksum and not zero.
    const uint64_t aligned = (end_of_previous + 7) / 8 * 8;
    if (s.offset != aligned)
      throw Error(path, 0, "section " + s.tag + " starts at " + std::to_string(s.offset) + ", not at " + std::to_string(aligned) +
                               " (the first multiple of 8 after the one before it)");
    for (uint64_t q = end_of_previous; q < s.offset; ++q)
      if (data[q] != 0) throw Error(path, 0, "non-zero padding byte at " + std::to_string(q) + " before section " + s.tag);
    end_of_previous = s.offset + s.size;
    if (t.index.count(s.tag)) throw Error(path, 0, "section " + s.tag + " appears twice");
    t.index[s.tag] = t.sections.size();
    t.sections.push_back(s);
  }
  // The file ends with the last section (file_size is the real size, checked above).
  if (end_of_previous != data.size())
    throw Error(path, 0, "file has " + std::to_string(data.size() - end_of_previous) + " bytes after its last section");
  // Each of the thirteen sections, before any is read (RADZ.md, Validation step 2).
  for (const char* tag : kTags)
    if (!t.index.count(tag)) throw Error(path, 0, std::string("section ") + tag + " is missing");
  return t;
}

}  // namespace

std::vector<RadzSection> radz_sections(const std::string& path) {
  const std::vector<uint8_t> data = read_file(path);
  return parse_table(path, data).sections;
}

namespace {

// RECV, TMAP and GATH (RADZ.md, "The transfer"): every count checked against its section's size
// before an array is read, every index against what it points into.
template <class Unpacked>
void read_transfer(const std::string& path, uint32_t n, Unpacked&& unpacked, Receivers& r) {
  std::vector<uint8_t> plain;  // the plain section being read (RADZ.md, Packed sections)
  In rv = unpacked("RECV", plain);
  const uint32_t kind = rv.pod<uint32_t>(), nr = rv.pod<uint32_t>(), m = rv.pod<uint32_t>();
  r.rays = rv.pod<uint32_t>();
  r.bounces = rv.pod<uint32_t>();
  r.cos_max = rv.finite();
  r.grid.origin = rv.vec3();
  r.grid.cell = rv.finite();
  for (int k = 0; k < 3; ++k) {
    const uint32_t dim = rv.pod<uint32_t>();
    if (dim == 0 || dim > 65536) rv.fail("has an impossible grid dimension");
    r.grid.dims[k] = int(dim);
  }
  if (kind > 1) rv.fail("names an unknown transfer kind " + std::to_string(kind));
  r.kind = TransferKind(kind);
  const bool gather = r.kind == TransferKind::kGather;
  if (nr == 0 || nr > (1u << 24)) rv.fail("has an impossible receiver count " + std::to_string(nr));
  if (!gather && (nr != n || m != 0 || r.rays != 0 || r.bounces != 0))
    rv.fail("of kind patches must have one receiver per patch and no samples, rays or bounces");
  if (gather && (m == 0 || m > 4096 || r.rays == 0 || r.rays > 65535 || r.bounces == 0 || r.bounces > 16))
    rv.fail("has an impossible sample count, ray count or bounce count");
  if (!(r.grid.cell > 0.0f)) rv.fail("has a non-positive cell size");
  if (!(r.cos_max >= -1.0f && r.cos_max <= 1.0f)) rv.fail("has an orientation limit outside [-1, 1]");
  const uint64_t cells = uint64_t(r.grid.dims.x) * r.grid.dims.y * r.grid.dims.z;
  if (cells > kMaxVoxels) rv.fail("has " + std::to_string(cells) + " voxels, more than " + std::to_string(kMaxVoxels));
  const uint64_t recv_bytes = kRecvHeaderBytes + uint64_t(nr) * kRecvRecordBytes + (gather ? uint64_t(nr) * m * 24 : 0);
  if (plain.size() != recv_bytes)
    throw Error(path, 0, "section RECV is " + std::to_string(plain.size()) + " bytes unpacked, but its counts (" + std::to_string(nr) +
                             " receivers, " + std::to_string(m) + " samples) need " + std::to_string(recv_bytes));
  r.center.resize(nr), r.normal.resize(nr), r.albedo.resize(nr), r.voxel.resize(nr), r.patch.resize(nr);
  r.emitter_irradiance.resize(nr), r.sky.resize(nr);
  for (uint32_t i = 0; i < nr; ++i) {
    r.center[i] = rv.vec3(), r.normal[i] = rv.vec3(), r.albedo[i] = rv.vec3();
    r.voxel[i] = rv.pod<uint32_t>(), r.patch[i] = rv.pod<uint32_t>();
    r.emitter_irradiance[i] = rv.vec3(), r.sky[i] = rv.finite();
    const std::string who = "receiver " + std::to_string(i);
    if (std::abs(glm::length(r.normal[i]) - 1.0f) > 1e-3f) rv.fail(who + " has a normal that is not unit length");
    if (r.voxel[i] >= cells || (i > 0 && r.voxel[i] < r.voxel[i - 1])) rv.fail(who + " has a bad voxel index");
    if (r.patch[i] >= n || (!gather && r.patch[i] != i)) rv.fail(who + " names a bad patch");
    if (glm::any(glm::lessThan(r.albedo[i], glm::vec3(0.0f))) || glm::any(glm::greaterThan(r.albedo[i], glm::vec3(1.0f))))
      rv.fail(who + " has an albedo outside [0, 1]");
    if (glm::any(glm::lessThan(r.emitter_irradiance[i], glm::vec3(0.0f))) || !(r.sky[i] >= 0.0f && r.sky[i] <= 1.0f))
      rv.fail(who + " has negative irradiance or a sky visibility outside [0, 1]");
  }
  r.samples = m;
  if (gather) {
    r.sample_point.resize(size_t(nr) * m), r.sample_normal.resize(size_t(nr) * m);
    for (size_t q = 0; q < size_t(nr) * m; ++q) {
      r.sample_point[q] = rv.vec3(), r.sample_normal[q] = rv.vec3();
      if (std::abs(glm::length(r.sample_normal[q]) - 1.0f) > 1e-3f) rv.fail("has a sample normal that is not unit length");
    }
  }
  rv.end();

  In tm = unpacked("TMAP", plain);
  const uint32_t T = tm.pod<uint32_t>(), E = tm.pod<uint32_t>(), C = tm.pod<uint32_t>(), P = tm.pod<uint32_t>(), N = tm.pod<uint32_t>();
  const uint64_t tmap_bytes = 20 + (uint64_t(T) + 1) * 4 + uint64_t(E) * 12 + uint64_t(C) * 12 + uint64_t(P) * 16 + (uint64_t(nr) + 1) * 4 + uint64_t(N) * 4;
  if (plain.size() != tmap_bytes)
    throw Error(path, 0, "section TMAP is " + std::to_string(plain.size()) + " bytes unpacked, but its counts need " + std::to_string(tmap_bytes));
  PieceTable& pt = r.pieces;
  tm.array(pt.begin, uint64_t(T) + 1);
  if (pt.begin[0] != 0 || pt.begin[T] != E) tm.fail("triangle ranges do not cover the entries");
  for (uint32_t t = 0; t < T; ++t)
    if (pt.begin[t + 1] < pt.begin[t]) tm.fail("triangle " + std::to_string(t) + " has a bad entry range");
  pt.voxel.resize(E), pt.element.resize(E), pt.cut.resize(E);
  for (uint32_t e = 0; e < E; ++e) {
    pt.voxel[e] = tm.pod<uint32_t>(), pt.element[e] = tm.pod<uint32_t>(), pt.cut[e] = tm.pod<uint32_t>();
    if (pt.voxel[e] >= cells || pt.element[e] >= nr || (pt.cut[e] != PieceTable::kNoCut && pt.cut[e] >= C))
      tm.fail("entry " + std::to_string(e) + " names a voxel, receiver or cut out of range");
  }
  for (uint32_t t = 0; t < T; ++t)
    for (uint32_t e = pt.begin[t] + 1; e < pt.begin[t + 1]; ++e)
      if (pt.voxel[e] < pt.voxel[e - 1]) tm.fail("triangle " + std::to_string(t) + "'s entries are not sorted by voxel");
  pt.cut_first.resize(C), pt.cut_count.resize(C), pt.cut_sides.resize(C);
  for (uint32_t c = 0; c < C; ++c) {
    pt.cut_first[c] = tm.pod<uint32_t>(), pt.cut_count[c] = tm.pod<uint32_t>(), pt.cut_sides[c] = tm.pod<uint32_t>();
    if (pt.cut_count[c] > 32 || uint64_t(pt.cut_first[c]) + pt.cut_count[c] > P ||
        (pt.cut_count[c] < 32 && (pt.cut_sides[c] >> pt.cut_count[c]) != 0))
      tm.fail("cut record " + std::to_string(c) + " is out of range");
  }
  pt.cut_plane.resize(P);
  for (uint32_t k = 0; k < P; ++k) {
    const glm::vec3 nrm = tm.vec3();
    const float offset = tm.finite();
    if (std::abs(glm::length(nrm) - 1.0f) > 1e-3f) tm.fail("has a cut plane whose normal is not unit length");
    pt.cut_plane[k] = glm::vec4(nrm, offset);
  }
  tm.array(r.neighbour_begin, uint64_t(nr) + 1);
  if (r.neighbour_begin[0] != 0 || r.neighbour_begin[nr] != N) tm.fail("neighbour ranges do not cover the neighbours");
  for (uint32_t i = 0; i < nr; ++i)
    if (r.neighbour_begin[i + 1] < r.neighbour_begin[i]) tm.fail("receiver " + std::to_string(i) + " has a bad neighbour range");
  tm.array(r.neighbour, N);
  for (uint32_t i = 0; i < nr; ++i)
    for (uint32_t q = r.neighbour_begin[i]; q < r.neighbour_begin[i + 1]; ++q)
      if (r.neighbour[q] >= nr || r.neighbour[q] == i || (q > r.neighbour_begin[i] && r.neighbour[q] <= r.neighbour[q - 1]))
        tm.fail("receiver " + std::to_string(i) + " has a neighbour out of range or out of order");
  tm.end();

  In ga = unpacked("GATH", plain);
  const uint32_t nnz = ga.pod<uint32_t>(), width = ga.pod<uint32_t>();
  if (!gather && (nnz != 0 || width != 0)) ga.fail("of a transfer through the patches must be empty");
  if (gather && width != (Receivers::narrow_rows(nr) ? 2u : 4u)) ga.fail("receiver index width does not fit the receiver count");
  const uint64_t gath_bytes = gather ? (8 + (uint64_t(nr) + 1) * 4 + uint64_t(nnz) * (width + 2) + 3) / 4 * 4 : 8;
  if (plain.size() != gath_bytes)
    throw Error(path, 0, "section GATH is " + std::to_string(plain.size()) + " bytes unpacked, but its counts need " + std::to_string(gath_bytes));
  if (gather) {
    ga.array(r.row_begin, uint64_t(nr) + 1);
    if (r.row_begin[0] != 0 || r.row_begin[nr] != nnz) ga.fail("row ranges do not cover the rows");
    width == 2 ? ga.array(r.row_receiver16, nnz) : ga.array(r.row_receiver32, nnz);
    ga.array(r.row_count, nnz);
    ga.skip_zero_padding(4);
    for (uint32_t i = 0; i < nr; ++i) {
      if (r.row_begin[i + 1] < r.row_begin[i]) ga.fail("receiver " + std::to_string(i) + " has a bad row range");
      uint64_t sum = 0;
      for (uint32_t q = r.row_begin[i]; q < r.row_begin[i + 1]; ++q) {
        if (r.row_receiver(q) >= nr || (q > r.row_begin[i] && r.row_receiver(q) <= r.row_receiver(q - 1)) || r.row_count[q] == 0)
          ga.fail("row " + std::to_string(i) + " names a receiver out of range or out of order, or counts 0");
        sum += r.row_count[q];
      }
      if (double(sum) > double(r.rays) * (1.0 - double(r.sky[i])) + 0.5)
        ga.fail("row " + std::to_string(i) + " counts more rays than were cast (beside its sky share)");
    }
  }
  ga.end();
}

}  // namespace

Precomputed read_radz(const std::string& path, std::vector<RadzSection>* sections) {
  const std::vector<uint8_t> data = read_file(path);
  const Table table = parse_table(path, data);
  if (sections) *sections = table.sections;
  auto entry = [&](const char* tag) -> const RadzSection& {
    auto it = table.index.find(tag);
    if (it == table.index.end()) throw Error(path, 0, std::string("section ") + tag + " is missing");
    return table.sections[it->second];
  };
  auto section = [&](const char* tag) {
    const RadzSection& s = entry(tag);
    if (kCompareChecksums && crc32(data.data() + s.offset, s.size) != s.crc) throw Error(path, 0, std::string("section ") + tag + " checksum mismatch (file is corrupt)");
    return In(path, tag, data.data() + s.offset, s.size);
  };

  Precomputed d;
  CompressedTransport& t = d.transport;
  Patches& p = d.patches;

  In head = section("HEAD");
  const uint32_t n = head.pod<uint32_t>();
  t.n = n;
  t.padded = head.pod<uint32_t>();
  t.bounces = head.pod<uint32_t>();
  if (head.pod<uint32_t>() != 3) head.fail("must have 3 channels");
  for (float& v : t.max) v = head.finite();
  for (float& v : t.shift) v = head.finite();
  // Rule 2: the largest entries of each row, stored as residuals (texture + outlier = S_ij). Rule 1
  // (the entries themselves) was version 1's and is not read.
  if (const uint32_t rule = head.pod<uint32_t>(); rule != 2) head.fail("names outlier rule " + std::to_string(rule) + " (version 4 has rule 2 only)");
  t.outliers_per_row = head.pod<uint32_t>();
  const uint32_t encoder = head.pod<uint32_t>(), order = head.pod<uint32_t>();
  const uint32_t col_bytes = head.pod<uint32_t>(), m = head.pod<uint32_t>(), outliers = head.pod<uint32_t>();
  head.end();
  if (n == 0 || n > (1u << 20)) head.fail("has an impossible patch count " + std::to_string(n));
  if (t.padded != ((n + 3) & ~3u)) head.fail("padded size does not match the patch count");
  if (encoder > 2 || order > 2) head.fail("names an unknown encoder or order");
  t.encoder = Encoder(encoder);
  t.order = Order(order);
  for (int c = 0; c < 3; ++c)
    if (!(t.max[c] > 0.0f) || !(t.shift[c] > 0.0f) || t.shift[c] > 100.0f) head.fail("has a non-positive scale");
  if (col_bytes != t.outlier_col_bytes()) head.fail("outlier column width does not fit the patch count");
  if (m == 0 || m > 4096) head.fail("has an impossible sample count");
  if (t.outliers_per_row > n || uint64_t(outliers) > uint64_t(n) * t.outliers_per_row) head.fail("outlier count exceeds its rule");
  if (t.bounces > kMaxBounces) head.fail("has " + std::to_string(t.bounces) + " bounces, more than " + std::to_string(kMaxBounces));
  // k = 1: S = 0, so there is nothing for an outlier to correct.
  if (t.bounces == 1 && outliers != 0) head.fail("has bounces 1 (S = 0) but " + std::to_string(outliers) + " outliers");
  // Every section's size follows from HEAD's counts (in 64 bits): check them all before reading
  // any, so a forged count is refused before a single array is allocated.
  {
    const uint64_t n64 = n, nb = t.padded / 4, k = outliers;
    const uint64_t outl = ((n64 + 1) * 4 + k * col_bytes + 3) / 4 * 4 + k * 12;
    const std::pair<const char*, uint64_t> sizes[] = {{"PTCH", n64 * 56 + n64 * m * 24}, {"EMIT", n64 * 12}, {"SKYV", n64 * 4},
                                                      {"PERM", n64 * 4}, {"OUTL", outl}, {"SCAL", n64 * 24}, {"BC1B", nb * nb * 8}};
    for (const auto& [tag, bytes] : sizes)
      if (const uint64_t size = entry(tag).size; size != bytes)
        throw Error(path, 0, std::string("section ") + tag + " is " + std::to_string(size) +
                                 " bytes, but HEAD's counts (n " + std::to_string(n) + ", m " + std::to_string(m) + ", K " +
                                 std::to_string(outliers) + ") need " + std::to_string(bytes));
  }

  In fp = section("FPRT");
  Fingerprint& f = d.fingerprint;
  f.scene = fp.pod<uint64_t>(), f.settings = fp.pod<uint64_t>();
  f.patch_budget = fp.pod<uint32_t>(), f.samples_per_patch = fp.pod<uint32_t>(), f.rays_per_patch = fp.pod<uint32_t>();
  f.bounces = fp.pod<uint32_t>(), f.seed = fp.pod<uint64_t>(), f.shift = fp.finite();
  f.outliers_per_row = fp.pod<uint32_t>(), f.order = fp.pod<uint32_t>(), f.encoder = fp.pod<uint32_t>(), f.flags = fp.pod<uint32_t>();
  f.max_normal_angle_deg = fp.finite(), f.form_factor_seed = fp.pod<uint64_t>(), f.compress_seed = fp.pod<uint64_t>();
  f.weight_floor = fp.finite();
  f.transfer_kind = fp.pod<uint32_t>(), f.transfer_subdivision = fp.pod<uint32_t>(), f.transfer_cells_per_diagonal = fp.finite();
  f.transfer_samples = fp.pod<uint32_t>(), f.transfer_rays = fp.pod<uint32_t>(), f.transfer_emitter_rays = fp.pod<uint32_t>();
  f.transfer_bounces = fp.pod<uint32_t>();
  fp.end();
  {
    const std::vector<uint8_t> b = f.settings_bytes();
    Fnv h;
    h.bytes(b.data(), b.size());
    if (h.h != f.settings) fp.fail("settings hash does not match the settings stored after it");
  }
  // The settings that HEAD states too are the same there (RADZ.md, FPRT).
  if (f.bounces != t.bounces || f.outliers_per_row != t.outliers_per_row || f.order != order || f.encoder != encoder)
    fp.fail("disagrees with HEAD on bounces, outliers per row, order or encoder");

  In grid = section("GRID");
  p.grid.origin = grid.vec3();
  p.grid.cell = grid.finite();
  for (int k = 0; k < 3; ++k) {
    const uint32_t dim = grid.pod<uint32_t>();
    if (dim == 0 || dim > 65536) grid.fail("has an impossible dimension");
    p.grid.dims[k] = int(dim);
  }
  grid.end();
  if (!(p.grid.cell > 0.0f)) grid.fail("has a non-positive cell size");
  const uint64_t cells = uint64_t(p.grid.dims.x) * p.grid.dims.y * p.grid.dims.z;
  if (cells > kMaxVoxels) grid.fail("has " + std::to_string(cells) + " voxels, more than " + std::to_string(kMaxVoxels));

  In pt = section("PTCH");
  p.center.resize(n), p.normal.resize(n), p.area.resize(n), p.albedo.resize(n), p.emission.resize(n), p.voxel.resize(n);
  for (uint32_t i = 0; i < n; ++i) {
    p.center[i] = pt.vec3(), p.normal[i] = pt.vec3(), p.area[i] = pt.finite(), p.albedo[i] = pt.vec3(), p.emission[i] = pt.vec3();
    p.voxel[i] = pt.pod<uint32_t>();
    if (!(p.area[i] > 0.0f) || std::abs(glm::length(p.normal[i]) - 1.0f) > 1e-3f) pt.fail("patch " + std::to_string(i) + " has a bad area or normal");
    if (p.voxel[i] >= cells || (i > 0 && p.voxel[i] < p.voxel[i - 1])) pt.fail("patch " + std::to_string(i) + " has a bad voxel index");
    if (glm::any(glm::lessThan(p.albedo[i], glm::vec3(0.0f))) || glm::any(glm::greaterThan(p.albedo[i], glm::vec3(1.0f))) ||
        glm::any(glm::lessThan(p.emission[i], glm::vec3(0.0f))))
      pt.fail("patch " + std::to_string(i) + " has an albedo outside [0, 1] or negative emission");
  }
  p.sample_begin.resize(n + 1);
  for (uint32_t i = 0; i <= n; ++i) p.sample_begin[i] = i * m;
  p.sample_point.resize(size_t(n) * m), p.sample_normal.resize(size_t(n) * m);
  for (size_t q = 0; q < size_t(n) * m; ++q) {
    p.sample_point[q] = pt.vec3(), p.sample_normal[q] = pt.vec3();
    if (std::abs(glm::length(p.sample_normal[q]) - 1.0f) > 1e-3f)
      pt.fail("sample point " + std::to_string(q % m) + " of patch " + std::to_string(q / m) + " has a normal that is not unit length");
  }
  pt.end();

  In emit = section("EMIT");
  d.emitter_irradiance.resize(n);
  for (glm::vec3& v : d.emitter_irradiance) {
    v = emit.vec3();
    if (glm::any(glm::lessThan(v, glm::vec3(0.0f)))) emit.fail("has negative irradiance");
  }
  emit.end();

  In sky = section("SKYV");
  d.sky_visibility.resize(n);
  for (float& v : d.sky_visibility) {
    v = sky.pod<float>();
    if (!(v >= 0.0f && v <= 1.0f)) sky.fail("has a sky visibility outside [0, 1]");
  }
  sky.end();

  In perm = section("PERM");
  perm.array(t.perm, n);
  perm.end();
  {
    std::vector<uint8_t> seen(n, 0);
    for (uint32_t a = 0; a < n; ++a) {
      if (t.perm[a] >= n || seen[t.perm[a]]) perm.fail("is not a permutation (entry " + std::to_string(a) + ")");
      seen[t.perm[a]] = 1;
    }
  }

  {
    const RadzSection& s = entry("OUTL");
    section("OUTL");  // its checksum
    decode_outliers(path, {data.data() + s.offset, size_t(s.size)}, outliers, col_bytes, t);
  }

  In sc = section("SCAL");
  t.row_scale.resize(n), t.column_scale.resize(n);
  for (glm::vec3& v : t.row_scale) v = sc.vec3();
  for (glm::vec3& v : t.column_scale) v = sc.vec3();
  sc.end();
  // S >= 0 entrywise (F, albedo >= 0) and value_c(q) >= 0, so a negative factor cannot be S's.
  for (const std::vector<glm::vec3>* f : {&t.row_scale, &t.column_scale})
    for (const glm::vec3& v : *f)
      if (glm::any(glm::lessThan(v, glm::vec3(0.0f)))) sc.fail("has a negative factor");

  In bc = section("BC1B");
  const uint64_t nb = t.padded / 4;
  bc.array(t.blocks, nb * nb);
  bc.end();

  // The transfer's sections are packed: the three inflate at once, each on its own thread, and
  // each one's failure (checksum, packing) is raised when read_transfer comes to it, so the first
  // rule broken in Validation's order is still the error. R is RECV's, from its header as stored.
  const char* const packed_tags[3] = {"RECV", "TMAP", "GATH"};
  struct Plain {
    std::vector<uint8_t> bytes;
    std::exception_ptr error;
  } plain[3];
  const RadzSection& recv = entry("RECV");
  uint32_t stored_r = 0;
  if (recv.size >= 8) std::memcpy(&stored_r, data.data() + recv.offset + 4, 4);
  tbb::parallel_for(0, 3, [&](int k) {
    try {
      const RadzSection& s = entry(packed_tags[k]);
      if (kCompareChecksums && crc32(data.data() + s.offset, s.size) != s.crc)
        throw Error(path, 0, std::string("section ") + packed_tags[k] + " checksum mismatch (file is corrupt)");
      plain[k].bytes = unpack_radz_section(path, packed_tags[k], std::span<const uint8_t>(data.data() + s.offset, s.size), stored_r);
    } catch (...) {
      plain[k].error = std::current_exception();
    }
  });
  auto unpacked = [&](const char* tag, std::vector<uint8_t>& bytes) {
    const int k = int(std::find_if(packed_tags, packed_tags + 3, [&](const char* t) { return std::strcmp(t, tag) == 0; }) - packed_tags);
    assert(k < 3);
    if (plain[k].error) std::rethrow_exception(plain[k].error);
    bytes = std::move(plain[k].bytes);
    if (sections)
      for (RadzSection& e : *sections)
        if (e.tag == tag) e.unpacked = bytes.size();
    return In(path, tag, bytes.data(), bytes.size());
  };
  read_transfer(path, n, unpacked, d.receivers);
  // Across sections: the transfer FPRT names is the one stored, and the patches as receivers are
  // the patches.
  const Receivers& r = d.receivers;
  if (f.transfer_kind != uint32_t(r.kind))
    throw Error(path, 0, "section FPRT names transfer kind " + std::to_string(f.transfer_kind) + ", RECV holds kind " + std::to_string(uint32_t(r.kind)));
  if (r.kind == TransferKind::kPatches) {
    if (f.transfer_subdivision || f.transfer_cells_per_diagonal != 0.0f || f.transfer_samples || f.transfer_rays || f.transfer_emitter_rays ||
        f.transfer_bounces)
      throw Error(path, 0, "section FPRT has gather settings for a transfer through the patches");
    if (r.center != p.center || r.normal != p.normal || r.albedo != p.albedo || r.voxel != p.voxel || r.emitter_irradiance != d.emitter_irradiance ||
        r.sky != d.sky_visibility || r.grid.origin != p.grid.origin || r.grid.cell != p.grid.cell || r.grid.dims != p.grid.dims)
      throw Error(path, 0, "section RECV of kind 0 differs from the patches (PTCH, EMIT, SKYV, GRID)");
  }
  // Last, a section of another tag: not read, but its checksum holds as every other's (RADZ.md,
  // Validation step 7), so that no byte of a valid file is unchecked.
  for (const RadzSection& s : table.sections)
    if (std::find(std::begin(kTags), std::end(kTags), s.tag) == std::end(kTags)) section(s.tag.c_str());
  return d;
}

PrtVectors read_radz_prt(const std::string& path, const Precomputed& d, PrtOptions* options) {
  const std::vector<uint8_t> data = read_file(path);
  const Table table = parse_table(path, data);
  auto it = table.index.find("PRTT");
  if (it == table.index.end())
    throw Error(path, 0, "has no PRT transfer vectors (section PRTT): write it with `radiosity precompute SCENE FILE.radz --method prt`");
  const RadzSection& s = table.sections[it->second];
  if (kCompareChecksums && crc32(data.data() + s.offset, s.size) != s.crc) throw Error(path, 0, "section PRTT checksum mismatch (file is corrupt)");
  In in(path, "PRTT", data.data() + s.offset, s.size);
  PrtVectors t;
  t.order = in.pod<uint32_t>();
  t.bounces = in.pod<uint32_t>();
  const uint32_t nr = in.pod<uint32_t>(), rays = in.pod<uint32_t>();
  const uint64_t seed = in.pod<uint64_t>();
  if (t.order < 1 || t.order > kMaxShOrder) in.fail("has SH order " + std::to_string(t.order) + " (1 .. " + std::to_string(kMaxShOrder) + ")");
  if (t.bounces > kMaxPrtBounces) in.fail("has " + std::to_string(t.bounces) + " bounces (at most " + std::to_string(kMaxPrtBounces) + ")");
  if (rays == 0) in.fail("has 0 rays per receiver");
  // The transfer vectors belong to the final gather's receivers: their rows made the interreflection.
  if (d.receivers.kind != TransferKind::kGather) in.fail("needs a final gather's receivers (RECV kind 1), the file has kind 0");
  if (nr != d.receivers.size())
    in.fail("holds " + std::to_string(nr) + " receivers' transfer vectors, RECV has " + std::to_string(d.receivers.size()));
  const uint64_t K = uint64_t(t.order) * t.order, want = kPrttHeaderBytes + 16 * uint64_t(nr) * K;
  if (s.size != want) in.fail("is " + std::to_string(s.size) + " bytes, but order " + std::to_string(t.order) + " and " + std::to_string(nr) +
                              " receivers need " + std::to_string(want));
  in.array(t.direct, nr * K);
  in.array(t.total, 3 * nr * K);
  in.end();
  for (const std::vector<float>* v : {&t.direct, &t.total})
    for (float x : *v)
      if (!std::isfinite(x)) in.fail("holds a non-finite number");
  // Band 0 of the shadowed transfer is the visible share of the cosine lobe times pi y_0 (prt.cpp):
  // in [0, pi y_0]; the interreflected one adds light (albedo >= 0), so it is at least that.
  const float y0 = 0.28209479f, most = float(M_PI) * y0 * (1.0f + 1e-4f);
  for (uint32_t r = 0; r < nr; ++r) {
    const float t0 = t.direct[r * K];
    if (!(t0 >= 0.0f && t0 <= most)) in.fail("receiver " + std::to_string(r) + " has a band-0 shadowed transfer outside [0, pi y_0]");
    for (int c = 0; c < 3; ++c)
      if (!(t.total[(size_t(r) * 3 + c) * K] >= t0 - 1e-4f * most))
        in.fail("receiver " + std::to_string(r) + " has less interreflected than shadowed band-0 transfer");
  }
  if (options) options->order = t.order, options->bounces = t.bounces, options->rays = rays, options->seed = seed;
  return t;
}

// =============================================================================================
// DDS export (Microsoft "Programming Guide for DDS": DDS_HEADER with a DXT1 four-character code)
// =============================================================================================

void write_dds(const std::string& path, const CompressedTransport& t) {
  Out o;
  o.b.insert(o.b.end(), {'D', 'D', 'S', ' '});
  const uint32_t flags = 0x1 | 0x2 | 0x4 | 0x1000 | 0x80000;  // CAPS HEIGHT WIDTH PIXELFORMAT LINEARSIZE
  o.pod(uint32_t(124)), o.pod(flags), o.pod(t.padded), o.pod(t.padded), o.pod(uint32_t(t.block_bytes()));
  o.pod(uint32_t(0)), o.pod(uint32_t(1));  // depth, mip levels
  for (int k = 0; k < 11; ++k) o.pod(uint32_t(0));
  o.pod(uint32_t(32)), o.pod(uint32_t(0x4));  // DDS_PIXELFORMAT: size, DDPF_FOURCC
  o.b.insert(o.b.end(), {'D', 'X', 'T', '1'});
  for (int k = 0; k < 5; ++k) o.pod(uint32_t(0));  // bit count and masks
  o.pod(uint32_t(0x1000));                         // DDSCAPS_TEXTURE
  for (int k = 0; k < 4; ++k) o.pod(uint32_t(0));  // caps2..4, reserved
  o.array(t.blocks);  // block rows top to bottom, as DDS stores them
  write_file_atomic(path, o.b);
}

}  // namespace radiosity
