// memory.cpp - what the dense stages may allocate: /proc/meminfo and ulimit -v, checked before the
// form factors' minutes rather than after them.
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
#include "stages/form_factors.hpp"

namespace radiosity {

size_t available_memory_bytes(uint32_t sharers) {
  std::ifstream in("/proc/meminfo");
  std::string key;
  size_t kb = 0;
  size_t avail = SIZE_MAX;  // unknown: do not refuse
  while (in >> key >> kb) {
    if (key == "MemAvailable:") {
      avail = kb * 1024 / std::max(1u, sharers);
      break;
    }
    in.ignore(256, '\n');
  }
  // An address-space limit (ulimit -v) binds before the machine's memory: what is left of it.
  rlimit limit{};
  if (getrlimit(RLIMIT_AS, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY) {
    std::ifstream status("/proc/self/status");
    size_t mapped = 0;
    while (status >> key) {
      if (key == "VmSize:") {
        status >> mapped;
        mapped *= 1024;
        break;
      }
      status.ignore(256, '\n');
    }
    avail = std::min<size_t>(avail, limit.rlim_cur > mapped ? size_t(limit.rlim_cur - mapped) : 0);
  }
  return avail;
}

void check_memory(uint64_t bytes_needed, const std::string& what) {
  const size_t avail = available_memory_bytes();
  if (bytes_needed > avail)
    throw Error(what + " needs " + std::to_string(bytes_needed >> 20) + " MiB but only " +
                std::to_string(avail >> 20) + " MiB are available (memory or ulimit -v); use a smaller --patches, or more ranks under mpirun");
}

}  // namespace radiosity
