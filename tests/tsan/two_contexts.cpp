// Two threads, each with its own context on the same model file, generating at the same time
// (run under ThreadSanitizer by tools/test.sh: build-tsan/). Each thread's result must equal
// what a context alone gives. Usage: two_contexts MODEL [THREADS_PER_CONTEXT=1]
//
// OpenMP: libgomp is not built with TSan, so its team hand-off looks like races to TSan. Each
// context therefore runs with 1 OpenMP thread (tm_options.threads = 1) and the test also sets
// OMP_NUM_THREADS=1; the concurrency under test is two application threads in the library.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "timotion.h"

namespace {

constexpr int kFrames = 20, kSteps = 10;

struct Job {
  const char* model;
  const char* text;
  uint64_t seed;
  int threads;
  std::vector<float> out;
  tm_status status = TM_ERR_INTERNAL;
  std::string msg;
};

void run(Job& j) {
  tm_options o = tm_options_default();
  o.threads = j.threads;
  o.steps = kSteps;
  tm_context* c = nullptr;
  char err[256];
  j.status = tm_open_file(j.model, &o, &c, err, sizeof err);
  if (j.status != TM_OK) {
    j.msg = err;
    return;
  }
  j.out.assign(tm_motion_floats(c, 1, kFrames), 0.0f);
  for (int rep = 0; rep < 2 && j.status == TM_OK; ++rep)  // the second call reuses the cache
    j.status =
        tm_generate(c, &j.text, 1, kFrames, j.seed, j.out.data(), j.out.size(), nullptr, nullptr);
  if (j.status != TM_OK) j.msg = tm_last_error(c);
  tm_close(c);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: two_contexts MODEL [THREADS]\n");
    return 2;
  }
  int threads = argc > 2 ? std::atoi(argv[2]) : 1;
  Job a{argv[1], "two people shake hands", 1, threads, {}, TM_ERR_INTERNAL, {}};
  Job b{argv[1], "one person pushes the other", 2, threads, {}, TM_ERR_INTERNAL, {}};
  std::thread ta(run, std::ref(a)), tb(run, std::ref(b));
  ta.join();
  tb.join();
  // The same jobs one at a time: concurrency must not change a single bit.
  Job a1 = a, b1 = b;
  run(a1);
  run(b1);
  for (const Job* j : {&a, &b, &a1, &b1})
    if (j->status != TM_OK) {
      std::fprintf(stderr, "two_contexts: %s\n", j->msg.c_str());
      return 1;
    }
  if (a.out != a1.out || b.out != b1.out) {
    std::fprintf(stderr, "two_contexts: concurrent results differ from sequential ones\n");
    return 1;
  }
  std::printf("two_contexts: 2 contexts x 2 calls concurrently, results equal sequential ones\n");
  return 0;
}
