// Replaces the global operator new/delete and (without ASan) wraps glibc's malloc family
// via its __libc_* entry points, counting calls while any AllocCounter is alive.
#include "support/alloc_counter.h"

#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

#if defined(__SANITIZE_ADDRESS__)
#define TMO_COUNT_MALLOC 0
#else
#define TMO_COUNT_MALLOC 1
#endif

namespace {
std::atomic<int> g_active{0};
std::atomic<int64_t> g_count{0};
inline void note() {
  if (g_active.load(std::memory_order_relaxed) > 0) g_count.fetch_add(1, std::memory_order_relaxed);
}
}  // namespace

#if TMO_COUNT_MALLOC
extern "C" {
void* __libc_malloc(size_t);
void* __libc_calloc(size_t, size_t);
void* __libc_realloc(void*, size_t);
void* __libc_memalign(size_t, size_t);
void __libc_free(void*);

void* malloc(size_t n) {
  note();
  return __libc_malloc(n);
}
void* calloc(size_t n, size_t s) {
  note();
  return __libc_calloc(n, s);
}
void* realloc(void* p, size_t n) {
  note();
  return __libc_realloc(p, n);
}
void* aligned_alloc(size_t a, size_t n) {
  note();
  return __libc_memalign(a, n);
}
int posix_memalign(void** p, size_t a, size_t n) {
  note();
  *p = __libc_memalign(a, n);
  return *p ? 0 : 12;  // ENOMEM
}
void free(void* p) { __libc_free(p); }
}
#define TMO_RAW_MALLOC __libc_malloc
#define TMO_RAW_FREE __libc_free
#define TMO_RAW_MEMALIGN __libc_memalign
#else
#define TMO_RAW_MALLOC std::malloc
#define TMO_RAW_FREE std::free
#define TMO_RAW_MEMALIGN(a, n) std::aligned_alloc(a, ((n) + (a)-1) / (a) * (a))
#endif

namespace {
void* counted_new(size_t n) {
  note();
  if (void* p = TMO_RAW_MALLOC(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* counted_new_aligned(size_t n, std::align_val_t a) {
  note();
  if (void* p = TMO_RAW_MEMALIGN(static_cast<size_t>(a), n ? n : 1)) return p;
  throw std::bad_alloc();
}
}  // namespace

void* operator new(size_t n) { return counted_new(n); }
void* operator new[](size_t n) { return counted_new(n); }
void* operator new(size_t n, const std::nothrow_t&) noexcept {
  note();
  return TMO_RAW_MALLOC(n ? n : 1);
}
void* operator new[](size_t n, const std::nothrow_t&) noexcept {
  note();
  return TMO_RAW_MALLOC(n ? n : 1);
}
void* operator new(size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void* operator new[](size_t n, std::align_val_t a) { return counted_new_aligned(n, a); }
void operator delete(void* p) noexcept { TMO_RAW_FREE(p); }
void operator delete[](void* p) noexcept { TMO_RAW_FREE(p); }
void operator delete(void* p, size_t) noexcept { TMO_RAW_FREE(p); }
void operator delete[](void* p, size_t) noexcept { TMO_RAW_FREE(p); }
void operator delete(void* p, std::align_val_t) noexcept { TMO_RAW_FREE(p); }
void operator delete[](void* p, std::align_val_t) noexcept { TMO_RAW_FREE(p); }
void operator delete(void* p, size_t, std::align_val_t) noexcept { TMO_RAW_FREE(p); }
void operator delete[](void* p, size_t, std::align_val_t) noexcept { TMO_RAW_FREE(p); }

namespace tmo::test {
AllocCounter::AllocCounter() : start_(g_count.load()) { g_active.fetch_add(1); }
AllocCounter::~AllocCounter() { g_active.fetch_sub(1); }
int64_t AllocCounter::count() const { return g_count.load() - start_; }
bool AllocCounter::counts_malloc() { return TMO_COUNT_MALLOC != 0; }
}  // namespace tmo::test
