// Internal: the kernels' OpenMP helpers. Every parallel region in kernels/ goes through them.
//
// The rule: never enter an OpenMP region that would run with ONE thread. libgomp keeps a team
// of >1 threads in its pool and reuses it, but it mallocs (and frees) a team for every region
// of one thread — an `if` clause that is false, omp_get_max_threads() == 1, num_threads(1), or
// a region nested in another (the inner team is never cached). An orphaned
// `omp for schedule(dynamic)` met outside any region also mallocs a work share. So:
//   - a region is opened only when it is worth it (the caller's size test), there are >= 2
//     units of work, omp_get_max_threads() > 1 and we are not already inside a region;
//     otherwise the same loop runs inline on the calling thread;
//   - inside a team (parallel_team), team_for / team_for_dynamic share a loop among its
//     threads, and run it as a plain loop when the "team" is the calling thread alone. They
//     ask whether parallel_team opened the region they are in (in_own_team), not how many
//     threads it has: inside a caller's own region (an embedder running one context per
//     thread of its `omp parallel`), an orphaned `omp for` would bind to the caller's team
//     and split one thread's loop with whatever loop the other threads reach.
// The engine's sampling loop is promised to make no heap allocation; this is how.
#pragma once
#include <omp.h>

#include <cstdint>

namespace tmo::k::detail {

// True if a region of the full team should be opened for `units` pieces of work.
inline bool use_team(bool worth, int64_t units) {
  return worth && units > 1 && omp_get_level() == 0 && omp_get_max_threads() > 1;
}

// True on the threads of a region parallel_team opened, while they run its f (and not in
// work it runs inline on one thread, even inside such a region).
inline bool& in_own_team() {
  static thread_local bool in = false;
  return in;
}

// Sets in_own_team() for a scope, restoring it at exit.
class OwnTeam {
 public:
  explicit OwnTeam(bool in) : saved_(in_own_team()) { in_own_team() = in; }
  ~OwnTeam() { in_own_team() = saved_; }
  OwnTeam(const OwnTeam&) = delete;
  OwnTeam& operator=(const OwnTeam&) = delete;

 private:
  bool saved_;
};

// f(tid, nthreads) on every thread of a team, or f(0, 1) on the calling thread.
template <class F>
void parallel_team(bool worth, F&& f) {
  if (!use_team(worth, 2)) {
    OwnTeam solo(false);
    return f(0, 1);
  }
#pragma omp parallel
  {
    OwnTeam team(true);
    f(omp_get_thread_num(), omp_get_num_threads());
  }
}

// Inside parallel_team: f(i), i in [0, n), split in equal contiguous blocks (static); ends
// with the team's barrier. Outside a team of its own: a plain loop.
template <class F>
void team_for(int64_t n, F&& f) {
  if (!in_own_team() || omp_get_num_threads() == 1) {
    for (int64_t i = 0; i < n; ++i) f(i);
    return;
  }
#pragma omp for schedule(static)
  for (int64_t i = 0; i < n; ++i) f(i);
}

// Inside parallel_team: f(i), i in [0, n), handed out one at a time (dynamic, chunk 1: a
// descheduled thread's share is taken over); ends with the team's barrier. Outside a team of
// its own: a plain loop.
template <class F>
void team_for_dynamic(int64_t n, F&& f) {
  if (!in_own_team() || omp_get_num_threads() == 1) {
    for (int64_t i = 0; i < n; ++i) f(i);
    return;
  }
#pragma omp for schedule(dynamic, 1)
  for (int64_t i = 0; i < n; ++i) f(i);
}

// f(i) for i in [0, n): static blocks over a team when worth it, else inline.
template <class F>
void parallel_for(int64_t n, bool worth, F&& f) {
  if (!use_team(worth, n)) {
    for (int64_t i = 0; i < n; ++i) f(i);
    return;
  }
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) f(i);
}

// f(i) for i in [0, n): dynamic, chunk 1, over a team when worth it, else inline.
template <class F>
void parallel_for_dynamic(int64_t n, bool worth, F&& f) {
  parallel_team(use_team(worth, n), [&](int, int) { team_for_dynamic(n, f); });
}

// f(i0, i1) on one contiguous range [n t / nt, n (t+1) / nt) per thread t of nt (empty
// ranges skipped), or f(0, n) inline.
template <class F>
void parallel_ranges(int64_t n, bool worth, F&& f) {
  if (n <= 0) return;
  parallel_team(use_team(worth, n), [&](int t, int nt) {
    const int64_t i0 = n * t / nt, i1 = n * (t + 1) / nt;
    if (i0 < i1) f(i0, i1);
  });
}

}  // namespace tmo::k::detail
