// A 64-byte aligned, zero-initialised buffer of T, allocated once.
// Buffers of 2 MiB and more start on a 2 MiB boundary and ask Linux for transparent huge
// pages (madvise, before the first touch): the packed weights of a model (over 100 MiB) and
// the activation arena are streamed through once per network call, and on 4 KiB pages every
// 64-column weight panel crosses dozens of TLB entries. Where the kernel grants no huge pages
// (THP "never"), the buffer is the same memory on small pages.
#pragma once
#include <cstdlib>
#include <cstring>
#include <new>
#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace tmo::k::detail {

inline constexpr size_t kHugePage = size_t(2) << 20;

// `bytes` (a multiple of 64) of zeroed memory, 64-byte aligned (2 MiB aligned and on huge
// pages where granted, for 2 MiB and more); free with std::free.
inline void* alloc_zeroed(size_t bytes) {
  const bool huge = bytes >= kHugePage;
  const size_t align = huge ? kHugePage : 64;
  if (huge) bytes = (bytes + kHugePage - 1) / kHugePage * kHugePage;
  void* p = std::aligned_alloc(align, bytes);
  if (!p) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (huge) (void)madvise(p, bytes, MADV_HUGEPAGE);  // advice only: failure changes nothing
#endif
  std::memset(p, 0, bytes);
  return p;
}

template <class T>
class Aligned {
 public:
  Aligned() = default;
  explicit Aligned(size_t n) { resize(n); }
  ~Aligned() { std::free(p_); }
  Aligned(const Aligned&) = delete;
  Aligned& operator=(const Aligned&) = delete;
  void resize(size_t n) {
    std::free(p_);
    p_ = nullptr;
    n_ = n;
    if (!n) return;
    p_ = static_cast<T*>(alloc_zeroed((n * sizeof(T) + 63) / 64 * 64));
  }
  T* data() { return p_; }
  const T* data() const { return p_; }
  size_t size() const { return n_; }
  T& operator[](size_t i) { return p_[i]; }

 private:
  T* p_ = nullptr;
  size_t n_ = 0;
};

}  // namespace tmo::k::detail
