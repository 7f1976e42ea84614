#include "tools/cli/alloc_count.h"

#include <atomic>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define TMO_NO_MALLOC_HOOKS 1
#endif

namespace tmo::alloc {
namespace {
std::atomic<bool> g_on{false};
std::atomic<uint64_t> g_count{0};
}  // namespace
void enable(bool on) { g_on.store(on); }
uint64_t count() { return g_count.load(); }
void reset() { g_count.store(0); }
inline void note() {
  if (g_on.load(std::memory_order_relaxed)) g_count.fetch_add(1, std::memory_order_relaxed);
}
#ifdef TMO_NO_MALLOC_HOOKS
bool hooks_active() { return false; }  // only operator new is counted
#else
bool hooks_active() { return true; }
#endif
}  // namespace tmo::alloc

#ifndef TMO_NO_MALLOC_HOOKS
// glibc's allocator under its internal names; the public ones below count and forward.
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
void __libc_free(void*);

void* malloc(size_t n) {
  tmo::alloc::note();
  return __libc_malloc(n);
}
void* calloc(size_t a, size_t b) {
  tmo::alloc::note();
  return __libc_calloc(a, b);
}
void* realloc(void* p, size_t n) {
  tmo::alloc::note();
  return __libc_realloc(p, n);
}
void free(void* p) { __libc_free(p); }
void* aligned_alloc(size_t al, size_t n) {
  tmo::alloc::note();
  return __libc_memalign(al, n);
}
void* memalign(size_t al, size_t n) {
  tmo::alloc::note();
  return __libc_memalign(al, n);
}
int posix_memalign(void** out, size_t al, size_t n) {
  tmo::alloc::note();
  void* p = __libc_memalign(al, n);
  if (!p) return 12;  // ENOMEM
  *out = p;
  return 0;
}
}

// operator new goes through malloc above, so it is counted once there.
#else
// Under ASan malloc belongs to the sanitizer; count operator new at least.
void* operator new(size_t n) {
  tmo::alloc::note();
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](size_t n) {
  tmo::alloc::note();
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
// the nothrow forms too (std::stable_sort's buffer): ASan's would be freed by the deletes below
void* operator new(size_t n, const std::nothrow_t&) noexcept {
  tmo::alloc::note();
  return std::malloc(n ? n : 1);
}
void* operator new[](size_t n, const std::nothrow_t&) noexcept {
  tmo::alloc::note();
  return std::malloc(n ? n : 1);
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p, size_t) noexcept { std::free(p); }
void operator delete[](void* p, size_t) noexcept { std::free(p); }
#endif
