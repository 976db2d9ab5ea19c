// formats/bc1_squish.cpp - the one translation unit that uses libsquish.
#include <squish.h>

#include <cstring>

#include "radiosity.hpp"
#include "stages/bc1.hpp"

namespace radiosity {

// Iterative cluster fit, libsquish's best mode. It tries 3-colour blocks too and keeps them where
// they fit better, so this encoder is only compared, never the default (we promise 4-colour mode).
uint64_t bc1_encode_squish(const uint8_t texels[16][3]) {
  squish::u8 rgba[64];
  for (int k = 0; k < 16; ++k) {
    std::memcpy(rgba + 4 * k, texels[k], 3);
    rgba[4 * k + 3] = 255;
  }
  uint64_t block = 0;
  squish::Compress(rgba, &block, squish::kDxt1 | squish::kColourIterativeClusterFit);
  return block;
}

}  // namespace radiosity
