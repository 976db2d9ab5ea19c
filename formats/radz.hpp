// radz.hpp - the .radz container's parts that stand alone (formats/radz.cpp, formats/RADZ.md):
// the section table, the OUTL section, the fingerprint of a precompute's settings.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// One entry of the section table (radiosity inspect, tests that cut files at section boundaries).
// `unpacked`: a packed section's plain size (RECV, TMAP, GATH; RADZ.md, Packed sections) once
// read_radz has read it, else 0.
struct RadzSection { std::string tag; uint64_t offset, size; uint32_t crc; uint64_t unpacked = 0; };

// Section names and sizes without reading the sections (tests cut files at section boundaries).
std::vector<RadzSection> radz_sections(const std::string& path);
// The OUTL section alone (RADZ.md, OUTL): t's outliers as bytes, columns t.outlier_col_bytes() wide;
// and back into t's outlier arrays, validated against t.n and t.outliers_per_row, `count` outliers
// of `col_bytes`-byte columns, an Error naming `file` otherwise. write_radz and read_radz use these;
// they stand alone so that 4-byte columns (n > 65,536, files over 2 GB) are tested on their own.
std::vector<uint8_t> encode_outliers(const CompressedTransport& t);
void decode_outliers(const std::string& file, std::span<const uint8_t> bytes, uint32_t count, uint32_t col_bytes, CompressedTransport& t);

// The packed sections RECV, TMAP and GATH (RADZ.md, Packed sections): a plain section (its version 3
// layout) as stored, `receivers` being RECV's R (TMAP and GATH hold R + 1 begins); and back, an
// Error naming `file` and the section where the stored bytes are not a packed section (too short, a
// damaged or cut zlib stream, bytes after it, another plain size than stated). tag: "RECV", "TMAP"
// or "GATH". write_radz and read_radz use these; they stand alone for known-answer tests.
std::vector<uint8_t> pack_radz_section(const std::string& tag, const std::vector<uint8_t>& plain, uint64_t receivers);
std::vector<uint8_t> unpack_radz_section(const std::string& file, const std::string& tag, std::span<const uint8_t> stored, uint64_t receivers);

// The fingerprint of a precompute: the scene's files and every setting that changes S, the ray
// counts as the precompute casts them (fo from form_factor_options; gather_rays of tr), so that an
// automatic count and the same count asked for match.
Fingerprint make_fingerprint(const Scene& scene, const SimplifyOptions& so, const FormFactorOptions& fo,
                             const TransportOptions& to, const CompressOptions& co, const TransferOptions& tr,
                             uint32_t outliers_per_row);

}  // namespace radiosity
