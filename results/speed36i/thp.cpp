// A fresh 37 MiB buffer touched page by page (mode 1), then with madvise(MADV_HUGEPAGE) (mode 2),
// four times each: what a first touch costs on this machine. g++ -O2 thp.cpp -o thp
#include <sys/mman.h>
#include <chrono>
#include <cstdio>
int main() {
  const size_t bytes = size_t(37) << 20, sz = (bytes + (2 << 20) - 1) & ~size_t((2 << 20) - 1);
  for (int mode = 1; mode < 3; ++mode)
    for (int rep = 0; rep < 4; ++rep) {
      auto t0 = std::chrono::steady_clock::now();
      char* p = (char*)mmap(nullptr, sz, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
      if (mode == 2) madvise(p, sz, MADV_HUGEPAGE);
      for (size_t i = 0; i < sz; i += 4096) p[i] = 1;
      long s = 0;
      for (size_t i = 0; i < sz; i += 4096) s += p[i];
      const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::printf("%s: %.2f ms (%ld pages)\n", mode == 1 ? "4 KiB pages" : "MADV_HUGEPAGE", t * 1e3, s);
      munmap(p, sz);
    }
}
