// The tests' view of the allocation counter of tools/cli/alloc_count.cpp (one set of hooks
// for the CLI and the tests).
#include "support/alloc_counter.h"

#include "tools/cli/alloc_count.h"

namespace tmo::test {

AllocCounter::AllocCounter() : start_(int64_t(alloc::count())) { alloc::enable(true); }
AllocCounter::~AllocCounter() { alloc::enable(false); }
int64_t AllocCounter::count() const { return int64_t(alloc::count()) - start_; }
bool AllocCounter::counts_malloc() { return alloc::hooks_active(); }

}  // namespace tmo::test
