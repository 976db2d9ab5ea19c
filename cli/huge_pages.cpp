// huge_pages.cpp - the binaries' allocation policy: large C++ allocations ask the kernel for
// transparent huge pages (madvise MADV_HUGEPAGE), so that a buffer's first touch costs one fault per
// 2 MiB instead of one per 4 KiB.
//
// Why: every stage fills fresh buffers (F and S are 4 n^2 bytes per channel; a frame's surface
// samples tens of MB), and a fault per 4 KiB page is most of the cost of first touching them where
// faults are dear. On the shared 2-core machine (a paravirtualised guest) a fresh 37 MiB buffer took
// about 80 ms to touch page by page and 2 ms in huge pages; Sponza's precompute took 242k faults and
// 19.9 s before this file, 71k and 18.9 s with it (RESULTS.md, "Huge pages"; results/speed36i). In THP's
// "madvise" mode (Debian's, and this machine's) the kernel grants huge pages only to ranges that ask.
//
// What: ::operator new is replaced (C++'s replaceable allocation functions, [new.delete]); it
// allocates with malloc as the default does, and an allocation of at least kHugeAllocation bytes
// advises the 2 MiB-aligned range inside it. Every delete is replaced too, each a free (what the
// default's are). The aligned forms (std::align_val_t) keep their defaults, aligned_alloc and free.
// Only the binaries have it: the library does not impose an allocator on programs that link it.
// Sanitizer builds keep the runtime's own operator new (its checks of new/delete pairs).
#include <sys/mman.h>

#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__) || !defined(MADV_HUGEPAGE)
#define RADIOSITY_KEEP_OPERATOR_NEW 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(memory_sanitizer) || __has_feature(thread_sanitizer)
#define RADIOSITY_KEEP_OPERATOR_NEW 1
#endif
#endif

#ifndef RADIOSITY_KEEP_OPERATOR_NEW
namespace {
constexpr std::size_t kHugePage = std::size_t(2) << 20;
// Below this a huge page or two could hold little else of the block; glibc serves such sizes
// from its heap anyway.
constexpr std::size_t kHugeAllocation = std::size_t(4) << 20;

void* allocate(std::size_t size) {
  for (;;) {
    if (void* p = std::malloc(size ? size : 1)) {
      if (size >= kHugeAllocation) {
        // The 2 MiB pages wholly inside [p, p + size): advice only, so a refusal (an old kernel,
        // THP "never") changes nothing but the speed.
        const std::uintptr_t first = (std::uintptr_t(p) + kHugePage - 1) & ~std::uintptr_t(kHugePage - 1),
                             last = (std::uintptr_t(p) + size) & ~std::uintptr_t(kHugePage - 1);
        // (errno as it was: a refusal sets it, and the allocation succeeded.)
        const int saved = errno;
        if (last > first) madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
        errno = saved;
      }
      return p;
    }
    // As the default operator new: the new-handler, else bad_alloc (memory_guarded reports it).
    std::new_handler handler = std::get_new_handler();
    if (!handler) throw std::bad_alloc();
    handler();
  }
}

// The nothrow forms: null where the throwing one throws (bad_alloc, or a new-handler's exception).
void* allocate_or_null(std::size_t size) noexcept {
  try {
    return allocate(size);
  } catch (...) {
    return nullptr;
  }
}
}  // namespace

void* operator new(std::size_t size) { return allocate(size); }
void* operator new[](std::size_t size) { return allocate(size); }
void* operator new(std::size_t size, const std::nothrow_t&) noexcept { return allocate_or_null(size); }
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept { return allocate_or_null(size); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
#endif
