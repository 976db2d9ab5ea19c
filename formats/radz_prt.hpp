// formats/radz_prt.hpp - PRT's transfer vectors in a .radz file: the optional section PRTT
// (formats/RADZ.md, "PRTT"), beside the final gather's receivers (RECV, TMAP, GATH) they were made
// from, so that `radiosity render SCENE FILE.radz OUT --method prt` lights a frame without the
// precompute. read_radz (radiosity.hpp) checks PRTT's checksum only, as it does every section it
// does not read; these two read and write its contents. (Apart from radiosity.hpp, which every
// translation unit includes, so that only the container and the command line see them.)
#pragma once

#include <string>

#include "radiosity.hpp"
#include "methods/prt.hpp"

namespace radiosity {

constexpr uint32_t kMaxPrtBounces = 256;  // --prt-bounces' range, and PRTT's

// Writes d as write_radz does, with a fourteenth section PRTT last: `prt` and the options that made
// it (rays, seed: informative). Pre: d's receivers are a final gather's (kGather) and `prt` was made
// from them (prt.size() == d.receivers.size()).
void write_radz_prt(const std::string& path, const Precomputed& d, const PrtVectors& prt, const PrtOptions& options);

// PRTT of `path`, whose other sections read_radz has read into `d` (call it first): throws Error
// when the file has none, or when PRTT breaks a rule (RADZ.md, Validation step 8: its checksum, an
// order 1 .. 4, at most kMaxPrtBounces bounces, rays > 0, d's receivers a final gather's and as many
// as it holds, its size from order and count, finite floats, band 0 of the shadowed transfer in
// [0, pi y_0] and the interreflected one at least that). `options`, when given, gets the order,
// bounces, rays and seed it was made with.
PrtVectors read_radz_prt(const std::string& path, const Precomputed& d, PrtOptions* options = nullptr);

}  // namespace radiosity
