// bc1.hpp - the BC1 (DXT1) codec (stages/bc1.cpp; formats/bc1_stb.cpp and bc1_squish.cpp wrap the
// other encoders).
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// A block is 8 bytes little-endian: colour0 (RGB565) in bits 0-15, colour1 in 16-31, then 2-bit
// indices, texel (x, y) of the 4x4 block at bits 32 + 2 (4y + x).
// Palette as llvmpipe decodes it (Mesa 22.3): endpoints expanded to 8 bits by bit replication, then
// c2 = c0 + (85 (c1 - c0) >> 8), c3 = c0 + (170 (c1 - c0) >> 8) per channel, when colour0 > colour1
// (4-colour mode); otherwise (3-colour mode) c2 = (c0 + c1) / 2 and c3 = black.
void bc1_palette(uint64_t block, uint8_t palette[4][3]);
void bc1_decode(uint64_t block, uint8_t texels[16][3]);
// Encodes 16 RGB texels (row by row) with the chosen encoder. `weights` (16, or null for all ones)
// scale each texel's squared error in our encoder's fit; stb and squish ignore them.
uint64_t bc1_encode(const uint8_t texels[16][3], Encoder encoder, const float* weights = nullptr);
// Rewrites a block into 4-colour mode (colour0 > colour1): swaps endpoints and indices when
// colour0 < colour1 (texels at the endpoints keep their colour; the two others change meaning with
// the mode); when they are equal, moves colour1 one step away and points every texel at the exact
// endpoint (same texels).
uint64_t bc1_force_four_colour(uint64_t block);
uint64_t bc1_encode_stb(const uint8_t texels[16][3]);     // formats/bc1_stb.cpp
uint64_t bc1_encode_squish(const uint8_t texels[16][3]);  // formats/bc1_squish.cpp

}  // namespace radiosity
