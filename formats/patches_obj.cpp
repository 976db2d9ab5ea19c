// patches_obj.cpp - the patches as a coloured OBJ mesh (`radiosity patches`).
#include "radiosity.hpp"

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <sys/resource.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <chrono>
#include <cassert>
#include <cmath>
#include <fstream>
#include <sstream>
#include <numeric>
#include <tuple>

#include "gl/shading.hpp"
#include "stages/linalg.hpp"
#include "stages/progress.hpp"
#include "stages/sampling.hpp"
#include "stages/visibility.hpp"
#include "formats/files.hpp"

namespace radiosity {

void write_patches_obj(const Patches& patches, const std::string& path) {
  std::ostringstream out;
  out << "# radiosity patches: " << patches.size() << " squares of the patches' areas, albedo as vertex colour\n";
  for (size_t i = 0; i < patches.size(); ++i) {
    glm::vec3 t, b;
    basis(patches.normal[i], t, b);
    float h = 0.5f * std::sqrt(patches.area[i]);
    const glm::vec3 c = patches.center[i], a = patches.albedo[i];
    const glm::vec3 corner[4] = {c - h * t - h * b, c + h * t - h * b, c + h * t + h * b, c - h * t + h * b};
    for (const glm::vec3& v : corner)
      out << "v " << v.x << ' ' << v.y << ' ' << v.z << ' ' << a.r << ' ' << a.g << ' ' << a.b << '\n';
  }
  // basis() is right-handed (t x b = n), so this order faces along the patch normal.
  for (size_t i = 0; i < patches.size(); ++i) {
    size_t v = 4 * i + 1;
    out << "f " << v << ' ' << v + 1 << ' ' << v + 2 << ' ' << v + 3 << '\n';
  }
  const std::string text = out.str();
  write_file_atomic(path, std::span<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()), text.size()));
}

}  // namespace radiosity
