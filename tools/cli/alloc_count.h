// Counts heap allocations (operator new/new[], malloc, calloc, realloc, aligned_alloc,
// posix_memalign) while enabled — how `timotion bench` proves the sampling loop allocates
// nothing. Linked into executables only (it replaces the global allocation functions), never
// into the libraries an engine embeds.
#pragma once
#include <cstdint>

namespace tmo::alloc {

void enable(bool on);
uint64_t count();  // allocations made while enabled since the last reset
void reset();
bool hooks_active();  // false under AddressSanitizer or ThreadSanitizer (they own malloc)

}  // namespace tmo::alloc
