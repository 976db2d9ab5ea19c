// formats/bc1_stb.cpp - the one translation unit that uses stb_dxt (Debian's libstb holds its code).
#include <stb/stb_dxt.h>

#include <cstring>

#include "radiosity.hpp"
#include "stages/bc1.hpp"

namespace radiosity {

uint64_t bc1_encode_stb(const uint8_t texels[16][3]) {
  unsigned char rgba[64];
  for (int k = 0; k < 16; ++k) {
    std::memcpy(rgba + 4 * k, texels[k], 3);
    rgba[4 * k + 3] = 255;
  }
  unsigned char out[8];
  stb_compress_dxt_block(out, rgba, 0, STB_DXT_HIGHQUAL);
  uint64_t block;
  std::memcpy(&block, out, 8);  // stb writes colour0, colour1, indices little-endian, as we store them
  return bc1_force_four_colour(block);  // stb leaves colour0 == colour1 for flat blocks
}

}  // namespace radiosity
