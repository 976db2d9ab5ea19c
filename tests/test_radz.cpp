// tests/test_radz.cpp - the .radz container: lossless round trip and rejection of damaged files;
// the DDS export read back through OpenImageIO.
#include <catch2/catch.hpp>
#include <OpenImageIO/imageio.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>

#include "fixtures.hpp"
#include "formats/radz_prt.hpp"
#include "radiosity.hpp"
#include "scenes.hpp"
#include "stages/visibility.hpp"
#include "formats/files.hpp"
#include "formats/radz.hpp"
#include "formats/deflate.hpp"
#include "methods/prt.hpp"
#include "stages/bc1.hpp"

using namespace radiosity;
using radiosity::test::temp_path;
using namespace radiosity::test;
using Catch::Matchers::Contains;

namespace {

const Precomputed& sample() {
  static const Precomputed d = [] {
    const Precompute& p = cornell_precompute(300);
    Precomputed out;
    out.patches = p.patches;
    out.transport = compress(p.t, p.patches, {});
    out.emitter_irradiance = p.emitters;
    out.sky_visibility = p.f.sky;
    const RayScene rays(p.scene);
    out.receivers = make_receivers(p.scene, p.patches, rays, out.emitter_irradiance, out.sky_visibility, {});
    out.fingerprint = make_fingerprint(p.scene, {}, {}, {}, {}, {}, out.transport.outliers_per_row);
    return out;
  }();
  return d;
}

std::vector<uint8_t> bytes_of(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), {});
}

void put(const std::string& path, const std::vector<uint8_t>& b) {
  std::ofstream(path, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

}  // namespace

TEST_CASE("a .radz round trip is lossless for what it stores", "[radz]") {
  const Precomputed& d = sample();
  const std::string path = temp_path("roundtrip.radz");
  write_radz(path, d);
  CHECK(!std::filesystem::exists(path + ".tmp"));
  const Precomputed r = read_radz(path);
  const CompressedTransport &a = d.transport, &b = r.transport;
  CHECK(r.fingerprint == d.fingerprint);
  CHECK(r.fingerprint.shift == d.fingerprint.shift);
  CHECK(b.n == a.n);
  CHECK(b.padded == a.padded);
  CHECK(b.bounces == a.bounces);
  CHECK(std::memcmp(b.max, a.max, sizeof a.max) == 0);
  CHECK(std::memcmp(b.shift, a.shift, sizeof a.shift) == 0);
  CHECK(b.perm == a.perm);
  CHECK(b.outlier_begin == a.outlier_begin);
  CHECK(b.outlier_col == a.outlier_col);
  CHECK(b.outlier_value == a.outlier_value);
  CHECK(b.row_scale == a.row_scale);
  CHECK(b.column_scale == a.column_scale);
  CHECK(b.blocks == a.blocks);
  CHECK(r.emitter_irradiance == d.emitter_irradiance);
  CHECK(r.sky_visibility == d.sky_visibility);
  CHECK(b.order == a.order);
  CHECK(b.encoder == a.encoder);
  const Patches &p = d.patches, &q = r.patches;
  CHECK(q.center == p.center);
  CHECK(q.normal == p.normal);
  CHECK(q.area == p.area);
  CHECK(q.albedo == p.albedo);
  CHECK(q.emission == p.emission);
  CHECK(q.voxel == p.voxel);
  CHECK(q.sample_begin == p.sample_begin);
  CHECK(q.sample_point == p.sample_point);
  CHECK(q.sample_normal == p.sample_normal);
  CHECK(q.grid.origin == p.grid.origin);
  CHECK(q.grid.cell == p.grid.cell);
  CHECK(q.grid.dims == p.grid.dims);
  // The receivers: everything the runtime reads of them.
  const Receivers &u = d.receivers, &v = r.receivers;
  REQUIRE(u.kind == TransferKind::kGather);
  CHECK(v.kind == u.kind);
  CHECK(v.grid.origin == u.grid.origin);
  CHECK(v.grid.cell == u.grid.cell);
  CHECK(v.grid.dims == u.grid.dims);
  CHECK(v.cos_max == u.cos_max);
  CHECK((v.center == u.center && v.normal == u.normal && v.voxel == u.voxel && v.albedo == u.albedo && v.patch == u.patch));
  CHECK((v.emitter_irradiance == u.emitter_irradiance && v.sky == u.sky));
  CHECK((v.samples == u.samples && v.sample_point == u.sample_point && v.sample_normal == u.sample_normal));
  CHECK((v.rays == u.rays && v.bounces == u.bounces && v.row_begin == u.row_begin && v.row_receiver16 == u.row_receiver16 && v.row_receiver32 == u.row_receiver32 &&
         v.row_count == u.row_count));
  CHECK((v.neighbour_begin == u.neighbour_begin && v.neighbour == u.neighbour));
  const PieceTable &pa = u.pieces, &pb = v.pieces;
  CHECK((pb.begin == pa.begin && pb.voxel == pa.voxel && pb.element == pa.element && pb.cut == pa.cut));
  CHECK((pb.cut_first == pa.cut_first && pb.cut_count == pa.cut_count && pb.cut_sides == pa.cut_sides && pb.cut_plane == pa.cut_plane));
  // The product from the file equals the product from memory, bit for bit.
  std::vector<glm::vec3> y1(a.n), y2(a.n);
  multiply(a, cornell_precompute(300).emitters, y1);
  multiply(b, cornell_precompute(300).emitters, y2);
  CHECK(y1 == y2);
}

TEST_CASE("a .radz with a wrong magic, a truncation or a flipped byte is rejected with a clear error", "[radz]") {
  const std::string good = temp_path("good.radz"), bad = temp_path("bad.radz");
  write_radz(good, sample());
  const std::vector<uint8_t> bytes = bytes_of(good);

  std::vector<uint8_t> b = bytes;
  b[0] = 'X';
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("bad.radz") && Contains("wrong magic"));

  // Truncation at every section boundary (and inside the header and table).
  std::vector<size_t> cuts = {0, 4, 16, 31, 40};
  for (const RadzSection& s : radz_sections(good)) cuts.push_back(size_t(s.offset)), cuts.push_back(size_t(s.offset + s.size / 2));
  for (size_t cut : cuts) {
    put(bad, std::vector<uint8_t>(bytes.begin(), bytes.begin() + std::min(cut, bytes.size() - 1)));
    CAPTURE(cut);
    CHECK_THROWS_AS(read_radz(bad), Error);
  }

  // One flipped bit in each section, and in the table, is caught by a checksum.
  for (const RadzSection& s : radz_sections(good)) {
    b = bytes;
    b[size_t(s.offset + s.size / 2)] ^= 0x10;
    put(bad, b);
    CAPTURE(s.tag);
    CHECK_THROWS_WITH(read_radz(bad), Contains("section " + s.tag + " checksum mismatch"));
  }
  b = bytes;
  b[32 + 9] ^= 1;  // an offset in the table
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("table checksum"));
  CHECK_THROWS_WITH(read_radz(temp_path("missing.radz")), Contains("cannot open"));
}

TEST_CASE("a .radz whose permutation repeats a patch is rejected even with valid checksums", "[radz]") {
  Precomputed d = sample();
  d.transport.perm[1] = d.transport.perm[0];
  const std::string path = temp_path("badperm.radz");
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("section PERM is not a permutation"));
  d = sample();
  d.transport.outlier_col[0] = d.transport.n + 5;
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("section OUTL") && Contains("out of range"));
}

namespace {
// CRC-32 (IEEE 802.3), as RADZ.md specifies, to forge a file whose checksums are all valid.
uint32_t crc32(const uint8_t* p, size_t n) {
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  return c ^ 0xFFFFFFFFu;
}
}  // namespace

TEST_CASE("a .radz header claiming 2^20 patches or more, with valid checksums, is refused without allocating", "[radz]") {
  // The reader must check every size against the sections before it allocates: a forged patch
  // count with re-computed checksums (section and table) gets one clear error, never n^2 memory.
  const std::string good = temp_path("good-n.radz"), bad = temp_path("forged-n.radz");
  write_radz(good, sample());
  const std::vector<uint8_t> bytes = bytes_of(good);
  const std::vector<RadzSection> sections = radz_sections(good);
  size_t head = 0;
  while (sections[head].tag != "HEAD") ++head;
  for (uint32_t n : {1u << 20, (1u << 20) + 1, 0xFFFFFFFFu}) {
    std::vector<uint8_t> b = bytes;
    const size_t at = size_t(sections[head].offset);
    std::memcpy(&b[at], &n, 4);
    const uint32_t padded = (n + 3) & ~3u;
    std::memcpy(&b[at + 4], &padded, 4);
    const uint32_t width = n > 65536 ? 4 : 2;  // the outlier column width HEAD must then name
    std::memcpy(&b[at + 56], &width, 4);
    const uint32_t section_crc = crc32(&b[at], size_t(sections[head].size));
    std::memcpy(&b[32 + 24 * head + 4], &section_crc, 4);  // table entry: tag, crc, offset, size
    uint32_t count = 0;
    std::memcpy(&count, &b[12], 4);
    const uint32_t table_crc = crc32(&b[32], 24 * size_t(count));
    std::memcpy(&b[24], &table_crc, 4);  // header: magic, version, count, file size, table crc
    put(bad, b);
    CAPTURE(n);
    CHECK_THROWS_WITH(read_radz(bad), Contains("forged-n.radz") && !Contains("checksum") &&
                                          (Contains("impossible patch count") || Contains("HEAD's counts")));
  }
}

// OpenImageIO 2.4's DDS decoder expands 565 endpoints and interpolates its own way: its texels differ
// from llvmpipe's palette by 1 LSB often and by 2 LSB in a few interpolated entries (measured here:
// 25 of 241,968 channel values on the Cornell matrix), never more.
TEST_CASE("the DDS export decodes through OpenImageIO to our texels within 1 LSB, 2 at rare interpolants", "[radz][dds]") {
  const CompressedTransport& t = sample().transport;
  const std::string path = temp_path("blocks.dds");
  write_dds(path, t);
  auto in = OIIO::ImageInput::open(path);
  REQUIRE(in);
  REQUIRE(in->spec().width == int(t.padded));
  REQUIRE(in->spec().height == int(t.padded));
  const int nc = in->spec().nchannels;
  std::vector<uint8_t> pixels(size_t(t.padded) * t.padded * nc);
  REQUIRE(in->read_image(0, 0, 0, nc, OIIO::TypeDesc::UINT8, pixels.data()));
  const uint32_t nb = t.padded / 4;
  int worst[3] = {0, 0, 0};
  size_t beyond_one = 0, total = 0;
  for (uint32_t by = 0; by < nb; ++by)
    for (uint32_t bx = 0; bx < nb; ++bx) {
      uint8_t dec[16][3];
      bc1_decode(t.blocks[size_t(by) * nb + bx], dec);
      for (int k = 0; k < 16; ++k)
        for (int c = 0; c < 3; ++c) {
          const size_t at = ((size_t(4 * by + k / 4)) * t.padded + 4 * bx + k % 4) * nc + c;
          const int d = std::abs(int(pixels[at]) - int(dec[k][c]));
          worst[c] = std::max(worst[c], d);
          beyond_one += d > 1;
          ++total;
        }
    }
  CAPTURE(worst[0], worst[1], worst[2], beyond_one, total);
  for (int c = 0; c < 3; ++c) CHECK(worst[c] <= 2);
  CHECK(double(beyond_one) < 0.001 * double(total));
}

TEST_CASE("random damage to a .radz never crashes the reader", "[radz]") {
  const std::string good = temp_path("fuzz-good.radz"), bad = temp_path("fuzz.radz");
  write_radz(good, sample());
  const std::vector<uint8_t> bytes = bytes_of(good);
  uint64_t state = 99;
  auto next = [&] { return (state = state * 6364136223846793005ull + 1442695040888963407ull) >> 33; };
  int rejected = 0;
  for (int k = 0; k < 200; ++k) {
    std::vector<uint8_t> b = bytes;
    const int flips = 1 + int(next() % 4);
    for (int f = 0; f < flips; ++f) b[next() % (k % 2 ? 256 : b.size())] = uint8_t(next());  // odd k: header and table
    if (k % 5 == 0) b.resize(next() % b.size());
    put(bad, b);
    try {
      read_radz(bad);
    } catch (const Error&) {
      ++rejected;
    }
  }
  CHECK(rejected >= 190);  // a few flips land in bytes nothing depends on (reserved, padding)
}

TEST_CASE("a version 1 .radz is refused with an error naming its version", "[radz]") {
  const std::string good = temp_path("v2.radz"), bad = temp_path("v1.radz");
  write_radz(good, sample());
  std::vector<uint8_t> b = bytes_of(good);
  const uint32_t one = 1;
  std::memcpy(&b[8], &one, 4);  // the header's version (not covered by a checksum)
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("v1.radz") && Contains("version 1") && Contains("precompute"));
}

TEST_CASE("a .radz with bytes after its end or a non-zero reserved field is refused, each with its own message", "[radz]") {
  const std::string good = temp_path("strict.radz"), bad = temp_path("strict-bad.radz");
  write_radz(good, sample());
  std::vector<uint8_t> b = bytes_of(good);
  b.push_back(0);
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("trailing bytes") && !Contains("truncated"));
  b.pop_back(), b.pop_back();
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("truncated"));
  b = bytes_of(good);
  b[28] = 1;  // reserved
  put(bad, b);
  CHECK_THROWS_WITH(read_radz(bad), Contains("reserved"));
}

TEST_CASE("the stored settings hash is FNV-1a 64 of the settings stored after it, and a stale one is refused", "[radz]") {
  const Precomputed& d = sample();
  // FNV-1a 64 written out here from its definition (offset basis, prime), over settings_bytes().
  uint64_t h = 0xcbf29ce484222325ull;
  for (uint8_t byte : d.fingerprint.settings_bytes()) h = (h ^ byte) * 0x100000001b3ull;
  CHECK(d.fingerprint.settings == h);
  CHECK(d.fingerprint.settings_bytes().size() == 96);
  Precomputed stale = d;
  stale.fingerprint.shift += 1.0f;  // a field changed without its hash
  const std::string path = temp_path("stale.radz");
  write_radz(path, stale);
  CHECK_THROWS_WITH(read_radz(path), Contains("section FPRT") && Contains("settings hash"));
}

// =============================================================================================
// Rules of RADZ.md that the reader enforces (issue 24): each copy breaks one, with valid checksums.
// =============================================================================================

namespace {

struct Sec {
  std::string tag;
  std::vector<uint8_t> bytes;
};

// The sections of a file, in table order.
std::vector<Sec> sections_of(const std::vector<uint8_t>& file) {
  uint32_t count = 0;
  std::memcpy(&count, &file[12], 4);
  std::vector<Sec> out;
  for (uint32_t k = 0; k < count; ++k) {
    const uint8_t* e = &file[32 + 24 * size_t(k)];
    uint64_t offset = 0, size = 0;
    std::memcpy(&offset, e + 8, 8), std::memcpy(&size, e + 16, 8);
    out.push_back({std::string(reinterpret_cast<const char*>(e), 4), std::vector<uint8_t>(&file[offset], &file[offset] + size)});
  }
  return out;
}

// A file laid out as RADZ.md's Layout says, every checksum and the size computed; section `late`
// (an index) starts 8 bytes later than it should, zeros before it.
std::vector<uint8_t> build(const std::vector<Sec>& secs, size_t late = size_t(-1)) {
  std::vector<uint8_t> f(32 + 24 * secs.size(), 0);
  for (size_t k = 0; k < secs.size(); ++k) {
    while (f.size() % 8) f.push_back(0);
    if (k == late) f.resize(f.size() + 8, 0);
    const uint64_t offset = f.size(), size = secs[k].bytes.size();
    const uint32_t crc = crc32(secs[k].bytes.data(), size);
    uint8_t* e = &f[32 + 24 * k];
    std::memcpy(e, secs[k].tag.data(), 4), std::memcpy(e + 4, &crc, 4), std::memcpy(e + 8, &offset, 8), std::memcpy(e + 16, &size, 8);
    f.insert(f.end(), secs[k].bytes.begin(), secs[k].bytes.end());
  }
  const char magic[8] = {'R', 'A', 'D', 'Z', '\r', '\n', '\x1a', '\n'};
  std::memcpy(f.data(), magic, 8);
  const uint32_t version = 4, count = uint32_t(secs.size()), table_crc = crc32(&f[32], 24 * secs.size());
  const uint64_t size = f.size();
  std::memcpy(&f[8], &version, 4), std::memcpy(&f[12], &count, 4), std::memcpy(&f[16], &size, 8), std::memcpy(&f[24], &table_crc, 4);
  return f;
}

// The sample file with section `tag`'s bytes edited by `edit`, rebuilt with valid checksums.
template <class Edit> std::vector<uint8_t> edited(const std::vector<uint8_t>& file, const std::string& tag, Edit&& edit) {
  std::vector<Sec> secs = sections_of(file);
  for (Sec& s : secs)
    if (s.tag == tag) edit(s.bytes);
  return build(secs);
}

template <class T> void poke(std::vector<uint8_t>& b, size_t at, T v) { std::memcpy(&b[at], &v, sizeof v); }

// read_radz on bytes.
Precomputed read_bytes(const std::vector<uint8_t>& b, const std::string& name = "rule.radz") {
  const std::string path = temp_path(name);
  put(path, b);
  return read_radz(path);
}

std::vector<uint8_t> sample_bytes() {
  static const std::vector<uint8_t> b = [] {
    const std::string path = temp_path("rules-good.radz");
    write_radz(path, sample());
    return bytes_of(path);
  }();
  return b;
}

// The settings hash recomputed after an edit of FPRT's settings (FNV-1a 64 of bytes 16..111).
void rehash_fprt(std::vector<uint8_t>& fprt) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (size_t k = 16; k < fprt.size(); ++k) h = (h ^ fprt[k]) * 0x100000001b3ull;
  poke(fprt, 8, h);
}

}  // namespace

TEST_CASE("the rebuilt sample file is valid, so each copy below is refused by its one broken rule", "[radz]") {
  const std::vector<uint8_t> good = sample_bytes();
  CHECK(build(sections_of(good)) == good);  // the writer lays the file out as RADZ.md says
  CHECK_NOTHROW(read_bytes(good));
}

TEST_CASE("a .radz section away from its Layout offset, a non-zero padding byte or bytes after the last section is refused", "[radz]") {
  const std::vector<uint8_t> good = sample_bytes();
  CHECK_THROWS_WITH(read_bytes(build(sections_of(good), 3)), Contains("not at"));
  // HEAD is 68 bytes: 4 padding bytes follow it, under no checksum.
  const std::vector<RadzSection> table = radz_sections(temp_path("rules-good.radz"));
  REQUIRE(table[0].tag == "HEAD");
  std::vector<uint8_t> b = good;
  b[size_t(table[0].offset + table[0].size)] = 1;
  CHECK_THROWS_WITH(read_bytes(b), Contains("non-zero padding byte"));
  b = good;
  b.resize(b.size() + 8, 0);
  poke(b, 16, uint64_t(b.size()));
  CHECK_THROWS_WITH(read_bytes(b), Contains("after its last section"));
  b = good;
  poke(b, 32 + 8, uint64_t(32));  // HEAD's offset inside the table, the table's checksum updated
  poke(b, 24, crc32(&b[32], 24 * table.size()));
  CHECK_THROWS_WITH(read_bytes(b), Contains("overlaps the header, the table"));
}

TEST_CASE("OUTL's padding before its values must be zero", "[radz]") {
  Precomputed d = sample();
  CompressedTransport& t = d.transport;
  // An odd K with 2-byte columns leaves 2 padding bytes: drop the last outlier if K is even.
  if (t.outlier_col.size() % 2 == 0) {
    REQUIRE(!t.outlier_col.empty());
    t.outlier_col.pop_back(), t.outlier_value.pop_back();
    for (uint32_t i = t.n; i > 0 && t.outlier_begin[i] > t.outlier_col.size(); --i) t.outlier_begin[i] = uint32_t(t.outlier_col.size());
  }
  const std::string path = temp_path("outl-odd.radz");
  write_radz(path, d);
  REQUIRE_NOTHROW(read_radz(path));
  const size_t at = (size_t(t.n) + 1) * 4 + t.outlier_col.size() * 2;
  CHECK_THROWS_WITH(read_bytes(edited(bytes_of(path), "OUTL", [&](std::vector<uint8_t>& b) { b[at] = 7; })),
                    Contains("section OUTL has a non-zero padding byte"));
}

TEST_CASE("a .radz whose patch sample point has a normal that is not unit is refused", "[radz]") {
  Precomputed d = sample();
  d.patches.sample_normal[1] = glm::vec3(0.0f);
  const std::string path = temp_path("sample-normal.radz");
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("section PTCH sample point 1 of patch 0 has a normal that is not unit"));
  d = sample();
  d.patches.sample_normal[0] = glm::vec3(0.0f, 2.0f, 0.0f);
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("normal that is not unit"));
}

TEST_CASE("a section of another tag is not read, but may not repeat and its checksum must hold", "[radz]") {
  std::vector<Sec> secs = sections_of(sample_bytes());
  secs.push_back({"XTRA", {'o', 'n', 'e'}});
  CHECK_NOTHROW(read_bytes(build(secs)));
  std::vector<uint8_t> b = build(secs);
  b.back() ^= 1;
  CHECK_THROWS_WITH(read_bytes(b), Contains("section XTRA checksum mismatch"));
  secs.push_back({"XTRA", {'t', 'w', 'o'}});
  CHECK_THROWS_WITH(read_bytes(build(secs)), Contains("section XTRA appears twice"));
}

TEST_CASE("a missing section is reported before HEAD's rules, as Validation's steps are ordered", "[radz]") {
  std::vector<Sec> secs;
  for (Sec& s : sections_of(sample_bytes()))
    if (s.tag != "GATH") secs.push_back(s);
  poke(secs[0].bytes, 0, uint32_t(0));  // HEAD's n = 0, refused in step 3
  CHECK_THROWS_WITH(read_bytes(build(secs)), Contains("section GATH is missing"));
}

TEST_CASE("FPRT's bounces, outliers per row, order and encoder must equal HEAD's", "[radz]") {
  const std::vector<uint8_t> good = sample_bytes();
  for (size_t at : {28, 44, 48, 52}) {  // FPRT: bounces, outliers per row, order id, encoder id
    CAPTURE(at);
    CHECK_THROWS_WITH(read_bytes(edited(good, "FPRT", [&](std::vector<uint8_t>& b) {
                        uint32_t v = 0;
                        std::memcpy(&v, &b[at], 4);
                        poke(b, at, uint32_t(v == 0 ? 1 : v - 1));
                        rehash_fprt(b);
                      })),
                      Contains("section FPRT disagrees with HEAD"));
  }
}

TEST_CASE("HEAD's bounces are 0 or 1 .. 65536, and bounces 1 (S = 0) has no outliers", "[radz]") {
  const std::vector<uint8_t> good = sample_bytes();
  auto with_bounces = [&](uint32_t k) {
    std::vector<Sec> secs = sections_of(good);
    for (Sec& s : secs) {
      if (s.tag == "HEAD") poke(s.bytes, 8, k);
      if (s.tag == "FPRT") poke(s.bytes, 28, k), rehash_fprt(s.bytes);
    }
    return build(secs);
  };
  CHECK_NOTHROW(read_bytes(with_bounces(65536)));
  CHECK_THROWS_WITH(read_bytes(with_bounces(65537)), Contains("65537 bounces, more than 65536"));
  REQUIRE(!sample().transport.outlier_col.empty());
  CHECK_THROWS_WITH(read_bytes(with_bounces(1)), Contains("bounces 1 (S = 0) but"));
}

TEST_CASE("a negative SCAL factor and a non-finite GRID origin are refused", "[radz]") {
  Precomputed d = sample();
  d.transport.row_scale[0].y = -1.0f;
  const std::string path = temp_path("negative-scale.radz");
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("section SCAL has a negative factor"));
  d = sample();
  d.transport.column_scale[d.transport.n - 1].z = -0.5f;
  write_radz(path, d);
  CHECK_THROWS_WITH(read_radz(path), Contains("section SCAL has a negative factor"));
  const std::vector<uint8_t> good = sample_bytes();
  CHECK_THROWS_WITH(read_bytes(edited(good, "GRID", [](std::vector<uint8_t>& b) { poke(b, 0, std::nanf("")); })),
                    Contains("section GRID non-finite"));
}

TEST_CASE("GRID and RECV hold at most 2^24 voxels: more is refused by the reader and never written", "[radz]") {
  const std::vector<uint8_t> good = sample_bytes();
  auto dims = [&](const char* tag, size_t at, uint32_t x, uint32_t y) {
    return edited(good, tag, [&](std::vector<uint8_t>& b) { poke(b, at, x), poke(b, at + 4, y), poke(b, at + 8, uint32_t(1)); });
  };
  // The sample is a final gather, so its patches' grid is GRID's alone and its voxel indices stay inside.
  CHECK_NOTHROW(read_bytes(dims("GRID", 16, 4096, 4096)));
  CHECK_THROWS_WITH(read_bytes(dims("GRID", 16, 4097, 4096)), Contains("section GRID has 16781312 voxels, more than 16777216"));
  CHECK_NOTHROW(read_bytes(dims("RECV", 40, 4096, 4096)));
  CHECK_THROWS_WITH(read_bytes(dims("RECV", 40, 4097, 4096)), Contains("section RECV has 16781312 voxels"));
  Precomputed d = sample();
  d.receivers.grid.dims = glm::ivec3(4097, 4096, 1);
  const std::string path = temp_path("too-many-voxels.radz");
  std::filesystem::remove(path);
  CHECK_THROWS_WITH(write_radz(path, d), Contains("receivers' grid has 16781312 voxels"));
  CHECK(!std::filesystem::exists(path));
}

TEST_CASE("a packed section is its plain header, its plain size and one zlib stream of its arrays as byte planes, sorted fields zigzag-coded", "[radz]") {
  // A hand-worked GATH of R = 2 receivers (RADZ.md, Packed sections): nnz 3, width 2; row begins
  // 0 2 3, receivers 0 1 | 0, counts 5 1 300. The plain body is begin (3 u32), receivers (3 u16),
  // counts (3 u16): 24 bytes, no padding.
  std::vector<uint8_t> plain;
  auto u32 = [&](uint32_t v) { for (int k = 0; k < 4; ++k) plain.push_back(uint8_t(v >> (8 * k))); };
  auto u16 = [&](uint16_t v) { plain.push_back(uint8_t(v)), plain.push_back(uint8_t(v >> 8)); };
  u32(3), u32(2);
  for (uint32_t v : {0u, 2u, 3u}) u32(v);
  for (uint16_t v : {0, 1, 0}) u16(v);
  for (uint16_t v : {5, 1, 300}) u16(v);
  REQUIRE(plain.size() == 32);
  const std::vector<uint8_t> stored = pack_radz_section("GATH", plain, 2);
  REQUIRE(stored.size() > 16);
  CHECK(std::vector<uint8_t>(stored.begin(), stored.begin() + 8) == std::vector<uint8_t>(plain.begin(), plain.begin() + 8));
  uint64_t size = 0;
  std::memcpy(&size, &stored[8], 8);
  CHECK(size == 32);
  // begin: differences 0 2 1, zigzag 0 4 2, then its four byte planes; receivers: differences
  // 0 1 -1, zigzag 0 2 1, two planes; counts as they are (300 = 0x012c), two planes.
  const std::vector<uint8_t> body = {0, 4, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2, 1, 0, 0, 0, 5, 1, 0x2c, 0, 0, 1};
  std::string why;
  const std::optional<std::vector<uint8_t>> inflated = zlib_inflate_exact(std::span<const uint8_t>(stored).subspan(16), 24, why);
  REQUIRE(inflated);
  CHECK(*inflated == body);
  CHECK(unpack_radz_section("synthetic", "GATH", stored, 2) == plain);
  // Width 4 (R > 65,536) with nnz odd: two zero bytes of padding follow the arrays, kept as they are.
  // R = 1: begins 0 1, receiver 70000 (0x11170, zigzag 0x222e0), count 7.
  plain.clear();
  u32(1), u32(4), u32(0), u32(1), u32(70000), u16(7), u16(0);
  REQUIRE(plain.size() == 24);
  const std::vector<uint8_t> wide = pack_radz_section("GATH", plain, 1);
  const std::vector<uint8_t> wide_body = {0, 2, 0, 0, 0, 0, 0, 0, 0xe0, 0x22, 0x02, 0, 7, 0, 0, 0};
  const std::optional<std::vector<uint8_t>> w = zlib_inflate_exact(std::span<const uint8_t>(wide).subspan(16), 16, why);
  REQUIRE(w);
  CHECK(*w == wide_body);
  CHECK(unpack_radz_section("synthetic", "GATH", wide, 1) == plain);
}

TEST_CASE("a packed section cut short, with a byte after its stream or stating another plain size is refused naming it", "[radz]") {
  std::vector<uint8_t> plain(52, 0);  // RECV of kind 0 with R = 0: a header only, whatever its rules
  for (int k = 0; k < 10; ++k) plain.push_back(uint8_t(k));
  const std::vector<uint8_t> stored = pack_radz_section("RECV", plain, 0);
  REQUIRE(unpack_radz_section("f", "RECV", stored, 0) == plain);
  auto refused = [&](std::vector<uint8_t> b, const char* what) {
    CHECK_THROWS_WITH(unpack_radz_section("f", "RECV", b, 0), Contains("f: section RECV") && Contains(what));
  };
  refused(std::vector<uint8_t>(stored.begin(), stored.end() - 1), "ends early");
  std::vector<uint8_t> more = stored;
  more.push_back(0);
  refused(more, "1 bytes after its zlib stream");
  std::vector<uint8_t> bigger = stored;
  bigger[52] += 1;
  refused(bigger, "inflates to 10 bytes, not the 11 it states");
  std::vector<uint8_t> smaller = stored;
  smaller[52] -= 1;
  refused(smaller, "inflates to more than the 9 bytes it states");
  std::vector<uint8_t> damaged = stored;
  damaged[60] ^= 0x01;  // the zlib header's compression method: 8 (deflate) becomes 9
  refused(damaged, "damaged zlib stream");
  refused(std::vector<uint8_t>(stored.begin(), stored.begin() + 59), "shorter than its 52-byte header and plain size");
  // A plain size no stream of this length can give (deflate: at most 1,032 bytes a byte), refused
  // before inflating: 2^40 bytes stated for a stream of a few bytes.
  std::vector<uint8_t> bomb = stored;
  const uint64_t huge = uint64_t(1) << 40;
  std::memcpy(&bomb[52], &huge, 8);
  refused(bomb, "zlib stream can hold");
}

TEST_CASE("OUTL with 4-byte columns (n > 65,536) encodes as RADZ.md lays it out and decodes back", "[radz]") {
  // A real file of that width is over 2 GB (BC1B alone): the section is tested on its own.
  CompressedTransport t;
  t.n = 70000;
  t.outliers_per_row = 4;
  REQUIRE(t.outlier_col_bytes() == 4);
  t.outlier_begin.assign(t.n + 1, 0);
  const std::map<uint32_t, std::vector<uint32_t>> rows = {{0, {5, 65535, 65536, 69999}}, {40000, {1}}, {69999, {0, 69998}}};
  for (uint32_t i = 0; i < t.n; ++i) {
    if (auto it = rows.find(i); it != rows.end())
      for (uint32_t j : it->second) t.outlier_col.push_back(j), t.outlier_value.push_back(glm::vec3(float(i), -float(j), 0.5f));
    t.outlier_begin[i + 1] = uint32_t(t.outlier_col.size());
  }
  const std::vector<uint8_t> b = encode_outliers(t);
  const size_t K = t.outlier_col.size();
  // Known layout: the row index, K u32 columns, no padding (4-byte columns keep 4-byte alignment), K x vec3.
  REQUIRE(b.size() == (size_t(t.n) + 1) * 4 + K * 4 + K * 12);
  uint32_t col = 0;
  std::memcpy(&col, &b[(size_t(t.n) + 1) * 4 + 2 * 4], 4);
  CHECK(col == 65536);  // row 0's third column, beyond a u16
  float v = 0;
  std::memcpy(&v, &b[(size_t(t.n) + 1) * 4 + K * 4 + 12 * (K - 1) + 4], 4);
  CHECK(v == -69998.0f);  // the last outlier's green: -j
  CompressedTransport r;
  r.n = t.n, r.outliers_per_row = t.outliers_per_row;
  decode_outliers("synthetic", b, uint32_t(K), 4, r);
  CHECK(r.outlier_begin == t.outlier_begin);
  CHECK(r.outlier_col == t.outlier_col);
  CHECK(r.outlier_value == t.outlier_value);
  std::vector<uint8_t> bad = b;
  poke(bad, (size_t(t.n) + 1) * 4 + 3 * 4, t.n);  // row 0's last column = n
  CHECK_THROWS_WITH(decode_outliers("synthetic", bad, uint32_t(K), 4, r), Contains("out of range"));
  // 2-byte columns with K odd: two zero bytes before the values.
  CompressedTransport s;
  s.n = 2, s.outliers_per_row = 1, s.outlier_begin = {0, 1, 1}, s.outlier_col = {1}, s.outlier_value = {glm::vec3(1.0f, 2.0f, 3.0f)};
  const std::vector<uint8_t> two = encode_outliers(s);
  REQUIRE(two.size() == 12 + 2 + 2 + 12);
  CHECK((two[14] == 0 && two[15] == 0));
}

// =============================================================================================
// PRTT: PRT's transfer vectors (formats/radz_prt.hpp)
// =============================================================================================

namespace {

// The sample's receivers' transfer vectors, small (64 rays, 2 bounces), and the file that holds them.
struct PrtSample {
  PrtOptions options;
  PrtVectors transfer;
  std::vector<uint8_t> file;
};
const PrtSample& prt_sample() {
  static const PrtSample s = [] {
    PrtSample out;
    out.options.order = 3, out.options.bounces = 2, out.options.rays = 64, out.options.seed = 5;
    const RayScene rays(cornell_precompute(300).scene);
    out.transfer = prt_transfer(sample().receivers, rays, out.options);
    const std::string path = temp_path("prt-good.radz");
    write_radz_prt(path, sample(), out.transfer, out.options);
    out.file = bytes_of(path);
    return out;
  }();
  return s;
}

// read_radz, then read_radz_prt, on bytes.
PrtVectors read_prt_bytes(const std::vector<uint8_t>& b, PrtOptions* options = nullptr) {
  const std::string path = temp_path("prt-rule.radz");
  put(path, b);
  const Precomputed d = read_radz(path);
  return read_radz_prt(path, d, options);
}

}  // namespace

TEST_CASE("PRT's transfer vectors round trip through the PRTT section bit for bit; a file without one says so", "[radz][prt]") {
  const PrtSample& s = prt_sample();
  REQUIRE(s.transfer.size() == sample().receivers.size());
  PrtOptions got;
  const PrtVectors r = read_prt_bytes(s.file, &got);
  CHECK(r.order == s.transfer.order);
  CHECK(r.bounces == s.transfer.bounces);
  CHECK(r.direct == s.transfer.direct);
  CHECK(r.total == s.transfer.total);
  CHECK(got.order == 3);
  CHECK(got.bounces == 2);
  CHECK(got.rays == 64);
  CHECK(got.seed == 5);
  // The other thirteen sections are the plain file's: PRTT comes last, beside them.
  const std::vector<Sec> with = sections_of(s.file), without = sections_of(sample_bytes());
  REQUIRE(with.size() == without.size() + 1);
  CHECK(with.back().tag == "PRTT");
  for (size_t k = 0; k < without.size(); ++k) CHECK(with[k].bytes == without[k].bytes);
  const std::string plain = temp_path("prt-none.radz");
  put(plain, sample_bytes());
  CHECK_THROWS_WITH(read_radz_prt(plain, read_radz(plain)), Contains("has no PRT transfer vectors (section PRTT)"));
}

TEST_CASE("a damaged PRTT is refused with its own one-line error", "[radz][prt]") {
  const std::vector<uint8_t>& good = prt_sample().file;
  CHECK_NOTHROW(read_prt_bytes(build(sections_of(good))));
  const uint32_t K = 9, nr = uint32_t(sample().receivers.size());
  auto refused = [&](auto&& edit, const std::string& message) {
    CAPTURE(message);
    CHECK_THROWS_WITH(read_prt_bytes(edited(good, "PRTT", edit)), Contains("section PRTT") && Contains(message));
  };
  refused([](std::vector<uint8_t>& b) { poke(b, 0, uint32_t(5)); }, "has SH order 5");
  refused([](std::vector<uint8_t>& b) { poke(b, 4, uint32_t(257)); }, "has 257 bounces");
  refused([](std::vector<uint8_t>& b) { poke(b, 12, uint32_t(0)); }, "has 0 rays");
  refused([&](std::vector<uint8_t>& b) { poke(b, 8, nr + 1); }, "receivers' transfer vectors, RECV has");
  refused([](std::vector<uint8_t>& b) { b.resize(b.size() - 4); }, "bytes, but order 3");
  refused([&](std::vector<uint8_t>& b) { poke(b, 24 + 4 * size_t(nr) * K + 4 * 7, std::nanf("")); }, "non-finite");
  refused([](std::vector<uint8_t>& b) { poke(b, 24, -0.5f); }, "band-0 shadowed transfer outside [0, pi y_0]");
  refused([&](std::vector<uint8_t>& b) { poke(b, 24 + 4 * size_t(nr) * K, -1.0f); }, "less interreflected than shadowed");
  // A flipped byte with the old checksum: the radiosity reader itself refuses the file.
  std::vector<uint8_t> flipped = good;
  flipped[flipped.size() - 3] ^= 0x10;
  CHECK_THROWS_WITH(read_prt_bytes(flipped), Contains("section PRTT checksum mismatch"));
}
