// metrics.hpp - how far a result is from a reference (methods/metrics.cpp): images and patch values.
#pragma once

#include <glm/glm.hpp>

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "radiosity.hpp"

namespace radiosity {

// Image error against a reference (same size, linear RGB): relative RMSE over all pixels and
// channels, and the same over 8 x 8 block means after clamping both images at `cap` (radiosity does
// not resolve single pixels, and a visible emitter would dominate the norm).
struct ImageError {
  double full = 0.0, blocks = 0.0;
};
ImageError image_error(const std::vector<float>& image, const std::vector<float>& reference, int width, int height,
                       float cap = 1.0f);

// Relative L2 error of patch values against exact ones, area-weighted over patches, all channels.
double patch_error(const Patches& patches, std::span<const glm::vec3> exact, std::span<const glm::vec3> approx);

}  // namespace radiosity
