// fuzz_radz.cpp - libFuzzer target: the .radz reader (read_radz, formats/radz.cpp). A file the reader
// accepts must be safe to use: the compressed product S x then runs on it with both kernels, since
// validation is all that stands between a hostile file and the runtime's indexing (perm, outlier
// columns, block counts).
#include <vector>

#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace radiosity;
  const std::string path = fuzz::write_scratch("in.radz", {reinterpret_cast<const char*>(data), size});
  return fuzz::expect_clean([&] {
    const Precomputed d = read_radz(path);
    const size_t n = d.patches.size();
    std::vector<glm::vec3> x(n, glm::vec3(1.0f)), y(n);
    multiply(d.transport, x, y, Kernel::kPortable);
    multiply(d.transport, x, y, Kernel::kAuto);
  });
}
