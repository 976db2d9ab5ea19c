// formats/image.cpp - the one translation unit that owns OpenImageIO: texture means for the loaders.
#include <OpenImageIO/imageio.h>

#include <cmath>

#include "radiosity.hpp"

namespace radiosity {

namespace {
// sRGB electro-optical transfer function (IEC 61966-2-1).
float srgb_to_linear(float v) {
  return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f);
}
}  // namespace

glm::vec3 image_mean_linear(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw Error(path, 0, "cannot read image: " + OIIO::geterror());
  const OIIO::ImageSpec& spec = in->spec();
  if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0) throw Error(path, 0, "empty image");
  const int nc = spec.nchannels;
  std::vector<float> pixels(size_t(spec.width) * spec.height * nc);
  if (!in->read_image(0, 0, 0, nc, OIIO::TypeDesc::FLOAT, pixels.data()))
    throw Error(path, 0, "cannot read image: " + in->geterror());
  // 8- and 16-bit integer textures are display-encoded (sRGB); float files are linear already.
  const bool encoded = spec.format.basetype == OIIO::TypeDesc::UINT8 || spec.format.basetype == OIIO::TypeDesc::UINT16;
  double sum[3] = {0, 0, 0};
  const size_t count = size_t(spec.width) * spec.height;
  for (size_t i = 0; i < count; ++i)
    for (int c = 0; c < 3; ++c) {
      float v = pixels[i * nc + (nc >= 3 ? c : 0)];  // grey (+alpha) images: channel 0
      sum[c] += encoded ? srgb_to_linear(v) : v;
    }
  return glm::vec3(float(sum[0] / count), float(sum[1] / count), float(sum[2] / count));
}

}  // namespace radiosity
