// deflate.cpp - zlib streams for the .radz packed sections (formats/deflate.hpp).
#include "formats/deflate.hpp"

#include <zlib.h>

#include <algorithm>
#include <limits>
#include <stdexcept>

namespace radiosity {

std::vector<uint8_t> zlib_compress(std::span<const uint8_t> bytes) {
  // compress2 takes one uLong length (64 bits on Linux x86-64).
  if (bytes.size() > std::numeric_limits<uLong>::max()) throw std::length_error("zlib_compress: a section too large for zlib's uLong");
  uLongf size = compressBound(uLong(bytes.size()));
  std::vector<uint8_t> out(size);
  if (compress2(out.data(), &size, bytes.data(), uLong(bytes.size()), Z_DEFAULT_COMPRESSION) != Z_OK)
    throw std::runtime_error("zlib_compress: zlib failed");
  out.resize(size);
  return out;
}

namespace {
// The inflate state, ended however the caller leaves (a std::bad_alloc from the output included).
struct Inflater {
  z_stream z{};
  bool started = inflateInit(&z) == Z_OK;
  ~Inflater() {
    if (started) inflateEnd(&z);
  }
};
}  // namespace

std::optional<std::vector<uint8_t>> zlib_inflate_exact(std::span<const uint8_t> stream, uint64_t size, std::string& why) {
  Inflater inflater;
  z_stream& z = inflater.z;
  if (!inflater.started) {
    why = "zlib cannot start";
    return std::nullopt;
  }
  std::vector<uint8_t> out;
  const uint8_t* in = stream.data();
  uint64_t in_left = stream.size();
  int rc = Z_OK;
  // In steps of at most 16 MiB of output: the buffer follows what the stream gives.
  constexpr uint64_t kStep = 16u << 20;
  while (rc == Z_OK) {
    if (z.avail_in == 0 && in_left > 0) {
      const uint64_t take = std::min<uint64_t>(in_left, 1u << 30);
      z.next_in = const_cast<Bytef*>(in);
      z.avail_in = uInt(take);
      in += take, in_left -= take;
    }
    // One byte beyond `size` is room enough to see a stream that gives too much.
    const uint64_t room = std::min<uint64_t>(size + 1 - out.size(), kStep);
    const size_t at = out.size();
    out.resize(at + room);
    z.next_out = out.data() + at;
    z.avail_out = uInt(room);
    rc = inflate(&z, Z_NO_FLUSH);
    out.resize(at + (room - z.avail_out));
    if (out.size() > size) {
      why = "inflates to more than the " + std::to_string(size) + " bytes it states";
      return std::nullopt;
    }
    // Z_BUF_ERROR: no progress although there was room for output, so the input ended mid-stream.
  }
  const bool ended = rc == Z_STREAM_END;
  const uint64_t trailing = z.avail_in + in_left;
  if (!ended) {
    why = rc == Z_DATA_ERROR  ? "has a damaged zlib stream"
          : rc == Z_NEED_DICT ? "has a damaged zlib stream (it asks for a preset dictionary)"
          : rc == Z_MEM_ERROR ? "cannot be inflated (out of memory)"
                              : "has a zlib stream that ends early";
    return std::nullopt;
  }
  if (trailing != 0) {
    why = "has " + std::to_string(trailing) + " bytes after its zlib stream";
    return std::nullopt;
  }
  if (out.size() != size) {
    why = "inflates to " + std::to_string(out.size()) + " bytes, not the " + std::to_string(size) + " it states";
    return std::nullopt;
  }
  return out;
}

}  // namespace radiosity
