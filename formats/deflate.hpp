// deflate.hpp - zlib streams (RFC 1950, deflate RFC 1951) for the packed sections of the .radz
// container (formats/RADZ.md, "Packed sections"); formats/deflate.cpp is the one unit using zlib.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace radiosity {

// One zlib stream of `bytes` at zlib's default level (6): the same bytes give the same stream with
// the same zlib, so a .radz stays byte for byte reproducible.
std::vector<uint8_t> zlib_compress(std::span<const uint8_t> bytes);

// Inflates one zlib stream that must fill `stream` exactly (no byte after its end) and give exactly
// `size` bytes. The output grows as the stream gives bytes, so a forged size allocates nothing
// beyond what the stream really holds. On failure: nullopt, and `why` says what was wrong.
std::optional<std::vector<uint8_t>> zlib_inflate_exact(std::span<const uint8_t> stream, uint64_t size, std::string& why);

}  // namespace radiosity
