// Counts heap allocations (global operator new / new[] and malloc / calloc / realloc /
// aligned_alloc / posix_memalign) made by any thread while a counter is alive.
// Under AddressSanitizer only operator new is counted (ASan owns malloc).
#pragma once
#include <cstdint>

namespace tmo::test {

class AllocCounter {
 public:
  AllocCounter();   // starts counting from zero
  ~AllocCounter();  // stops
  AllocCounter(const AllocCounter&) = delete;
  AllocCounter& operator=(const AllocCounter&) = delete;
  int64_t count() const;        // allocations since construction
  static bool counts_malloc();  // false under ASan

 private:
  int64_t start_;
};

}  // namespace tmo::test
