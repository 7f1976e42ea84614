// The C API's model/context split and its rules (include/timotion.h): one model shared by
// contexts, tm_prepare (cancellable; a generation after it compiles nothing), versioned
// structs, TM_ERR_BUSY for re-entrant calls and for freeing a model in use, tm_run's inputs and
// outputs, the log, and threads = 1 starting no OpenMP team.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "graph/npy.h"
#include "support/support.h"
#include "timotion.h"

namespace {

using tmo::test::temp_dir;

constexpr int kSteps = 6, kFrames = 12;

const std::string& model_path() {
  static const std::string path = [] {
    std::string p = temp_dir() + "/tiny.safetensors";
    auto r = tmo::test::run(tmo::test::timotion_exe() +
                            " make-model --preset tiny-transformer --seed 3 --out " + p);
    EXPECT_EQ(r.code, 0) << r.err;
    return p;
  }();
  return path;
}

tm_options opts(int threads = 1) {
  tm_options o;
  tm_options_init(&o);
  o.steps = kSteps;
  o.threads = threads;
  return o;
}

struct Model {
  tm_model* m = nullptr;
  Model() {
    char err[256];
    EXPECT_EQ(tm_model_load_file(model_path().c_str(), nullptr, nullptr, &m, err, sizeof err),
              TM_OK)
        << err;
  }
  ~Model() { EXPECT_EQ(tm_model_free(m), TM_OK); }
};

struct Ctx {
  tm_context* c = nullptr;
  explicit Ctx(tm_model* m, const tm_options& o = opts()) {
    char err[256];
    EXPECT_EQ(tm_context_new(m, &o, &c, err, sizeof err), TM_OK) << err;
  }
  ~Ctx() { tm_context_free(c); }
};

std::vector<float> gen(tm_context* c, const char* text, uint64_t seed, tm_progress_fn cb = nullptr,
                       void* user = nullptr) {
  std::vector<float> out(tm_motion_floats(c, 1, kFrames));
  EXPECT_EQ(tm_generate(c, &text, 1, kFrames, seed, out.data(), out.size(), cb, user), TM_OK)
      << tm_last_error(c);
  return out;
}

std::vector<float> gen_open_file(const char* text, uint64_t seed) {
  tm_context* c = nullptr;
  tm_options o = opts();
  EXPECT_EQ(tm_open_file(model_path().c_str(), &o, &c, nullptr, 0), TM_OK);
  std::vector<float> r = gen(c, text, seed);
  tm_close(c);
  return r;
}

TEST(CApiModel, ContextsShareOneModelAndGiveTheSameBytes) {
  Model m;
  EXPECT_EQ(tm_model_motion_dim(m.m), 262);
  EXPECT_EQ(tm_model_cond_dim(m.m), 768);
  Ctx a(m.m), b(m.m);
  std::vector<float> x = gen(a.c, "two people shake hands", 4);
  EXPECT_EQ(x, gen(b.c, "two people shake hands", 4));
  EXPECT_EQ(x, gen_open_file("two people shake hands", 4));  // tm_open_file: the same
  // Two threads, a context each, at once.
  std::vector<float> ya, yb;
  std::thread t1([&] { ya = gen(a.c, "a person waves", 9); });
  std::thread t2([&] { yb = gen(b.c, "two people dance", 10); });
  t1.join();
  t2.join();
  EXPECT_EQ(ya, gen_open_file("a person waves", 9));
  EXPECT_EQ(yb, gen_open_file("two people dance", 10));
  // The same from the threads of the host's own OpenMP team (README, "Threads in a host": a
  // context per pool thread, threads = 1): each call's loops stay on its own thread.
  std::vector<float> yo[2];
  int team = 0;
#pragma omp parallel num_threads(2)
  {
    const int t = omp_get_thread_num();
    if (t == 0) team = omp_get_num_threads();
    if (t == 0) yo[0] = gen(a.c, "a person waves", 9);
    if (t == 1) yo[1] = gen(b.c, "two people dance", 10);
  }
  ASSERT_EQ(team, 2) << "the host's region did not get two threads";
  EXPECT_EQ(yo[0], ya);
  EXPECT_EQ(yo[1], yb);
}

TEST(CApiModel, FreeingAModelInUseIsRefused) {
  tm_model* m = nullptr;
  ASSERT_EQ(tm_model_load_file(model_path().c_str(), nullptr, nullptr, &m, nullptr, 0), TM_OK);
  tm_context* c = nullptr;
  ASSERT_EQ(tm_context_new(m, nullptr, &c, nullptr, 0), TM_OK);
  EXPECT_EQ(tm_model_free(m), TM_ERR_BUSY);  // nothing freed: the context still works
  EXPECT_EQ(tm_motion_dim(c), 262);
  tm_context_free(c);
  EXPECT_EQ(tm_model_free(m), TM_OK);
  EXPECT_EQ(tm_model_free(nullptr), TM_OK);
  EXPECT_STREQ(tm_status_string(TM_ERR_BUSY), "busy");
}

TEST(CApiModel, LoadErrorsAndPhase) {
  tm_model* m = reinterpret_cast<tm_model*>(0x1);
  char err[256];
  EXPECT_EQ(tm_model_load_file("/nonexistent/m", nullptr, nullptr, &m, err, sizeof err), TM_ERR_IO);
  EXPECT_EQ(m, nullptr);
  EXPECT_NE(std::string(err).find("/nonexistent/m"), std::string::npos);
  EXPECT_EQ(tm_model_load_memory("junk", 4, nullptr, nullptr, &m, err, sizeof err), TM_ERR_FORMAT);
  EXPECT_EQ(tm_model_load_file(model_path().c_str(), nullptr, nullptr, nullptr, err, sizeof err),
            TM_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(tm_context_new(nullptr, nullptr, nullptr, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  tm_context* c = reinterpret_cast<tm_context*>(0x1);
  EXPECT_EQ(tm_context_new(nullptr, nullptr, &c, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(c, nullptr);
  EXPECT_STREQ(err, "model is NULL");
  // The load callback reports its phase, and may cancel.
  struct Seen {
    std::vector<int> phase, done;
    bool cancel = false;
  } seen;
  auto cb = [](int phase, int done, int, void* u) -> int {
    auto* s = static_cast<Seen*>(u);
    s->phase.push_back(phase), s->done.push_back(done);
    return s->cancel;
  };
  ASSERT_EQ(tm_model_load_file(model_path().c_str(), cb, &seen, &m, nullptr, 0), TM_OK);
  EXPECT_EQ(seen.phase, (std::vector<int>{TM_PHASE_LOAD, TM_PHASE_LOAD}));
  EXPECT_EQ(seen.done, (std::vector<int>{0, 1}));
  EXPECT_EQ(tm_model_free(m), TM_OK);
  seen.cancel = true;
  EXPECT_EQ(tm_model_load_file(model_path().c_str(), cb, &seen, &m, nullptr, 0), TM_ERR_CANCELLED);
  EXPECT_EQ(m, nullptr);
}

struct Phases {
  int compile = 0, sample = 0, cancel_compile_at = 0;
};
int count_phases(int phase, int done, int, void* u) {
  auto* p = static_cast<Phases*>(u);
  if (phase == TM_PHASE_COMPILE) {
    ++p->compile;
    if (p->cancel_compile_at && done >= p->cancel_compile_at) return 1;
  }
  if (phase == TM_PHASE_SAMPLE) ++p->sample;
  return 0;
}

TEST(CApiModel, PrepareAheadThenSampleAtOnce) {
  Model m;
  Ctx c(m.m);
  Phases prep;
  ASSERT_EQ(tm_prepare(c.c, 1, kFrames, count_phases, &prep), TM_OK) << tm_last_error(c.c);
  EXPECT_GT(prep.compile, 0);
  EXPECT_EQ(prep.sample, 0);
  Phases run;
  std::vector<float> x = gen(c.c, "two people hug", 5, count_phases, &run);
  EXPECT_EQ(run.compile, 0);  // prepared: nothing compiled inside the generation
  EXPECT_EQ(run.sample, kSteps);
  // A shorter request runs on the prepared program too.
  Phases shorter;
  std::vector<float> out(tm_motion_floats(c.c, 1, kFrames - 3));
  const char* t = "two people hug";
  ASSERT_EQ(tm_generate(c.c, &t, 1, kFrames - 3, 5, out.data(), out.size(), count_phases, &shorter),
            TM_OK);
  EXPECT_EQ(shorter.compile, 0);
  EXPECT_EQ(x, gen_open_file("two people hug", 5));
  // Errors.
  EXPECT_EQ(tm_prepare(c.c, 0, kFrames, nullptr, nullptr), TM_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(tm_prepare(c.c, 1, 1001, nullptr, nullptr), TM_ERR_INVALID_ARGUMENT);
  EXPECT_EQ(tm_prepare(nullptr, 1, 10, nullptr, nullptr), TM_ERR_INVALID_ARGUMENT);
}

TEST(CApiModel, PrepareCancelledThenGenerationStillCorrect) {
  Model m;
  Ctx c(m.m);
  Phases p;
  p.cancel_compile_at = 3;
  EXPECT_EQ(tm_prepare(c.c, 2, kFrames, count_phases, &p), TM_ERR_CANCELLED);
  EXPECT_STREQ(tm_last_error(c.c), "cancelled by the progress callback");
  EXPECT_EQ(p.compile, 3);  // stopped at once
  Phases run;
  std::vector<float> x = gen(c.c, "a person kicks", 8, count_phases, &run);
  EXPECT_GT(run.compile, 0);  // the cancelled prepare kept nothing: this one compiles
  EXPECT_EQ(x, gen_open_file("a person kicks", 8));
}

struct Reenter {
  tm_context* c = nullptr;
  tm_model* m = nullptr;
  tm_status inner = TM_OK, set = TM_OK, prep = TM_OK, free_model = TM_OK;
  int calls = 0;
};
int reenter_cb(int phase, int, int, void* u) {
  auto* r = static_cast<Reenter*>(u);
  if (phase != TM_PHASE_SAMPLE || r->calls++) return 0;
  std::vector<float> out(tm_motion_floats(r->c, 1, kFrames));
  const char* t = "again";
  r->inner = tm_generate(r->c, &t, 1, kFrames, 1, out.data(), out.size(), nullptr, nullptr);
  tm_options o = opts();
  r->set = tm_set_options(r->c, &o);
  r->prep = tm_prepare(r->c, 1, kFrames, nullptr, nullptr);
  r->free_model = tm_model_free(r->m);
  tm_context_free(r->c);  // ignored while the call runs
  return 0;
}

TEST(CApiModel, ReentrantCallsAreRefusedWithBusy) {
  Model m;
  Ctx c(m.m);
  Reenter r;
  r.c = c.c, r.m = m.m;
  std::vector<float> x = gen(c.c, "two people box", 2, reenter_cb, &r);
  EXPECT_EQ(r.inner, TM_ERR_BUSY);
  EXPECT_EQ(r.set, TM_ERR_BUSY);
  EXPECT_EQ(r.prep, TM_ERR_BUSY);
  EXPECT_EQ(r.free_model, TM_ERR_BUSY);
  EXPECT_EQ(x, gen_open_file("two people box", 2));  // the outer call was not disturbed
  EXPECT_EQ(gen(c.c, "two people box", 2), x);       // and the context still works
}

TEST(CApiModel, StructSizes) {
  Model m;
  char err[256];
  tm_context* c = nullptr;
  tm_options o = opts();
  o.struct_size = 8;  // smaller than any layout
  EXPECT_EQ(tm_context_new(m.m, &o, &c, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(err).find("struct_size is 8, smaller"), std::string::npos) << err;
  o.struct_size = sizeof(tm_options) + 8;  // a newer header's
  EXPECT_EQ(tm_context_new(m.m, &o, &c, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(err).find("larger than this library's"), std::string::npos) << err;
  EXPECT_EQ(c, nullptr);
  // An options struct one field shorter (0.1's layout, without `sampler`): init writes nothing
  // past it, and a context made with it works, the missing field at its default.
  struct Short {
    size_t struct_size;
    int threads, precision, max_frames, steps;
    float cfg, eta;
  };
  struct {
    Short s;
    unsigned char canary[32];
  } old;
  std::memset(&old, 0xab, sizeof old);
  tm_options_init_sized(reinterpret_cast<tm_options*>(&old.s), sizeof old.s);
  for (unsigned char b : old.canary) ASSERT_EQ(b, 0xab);
  EXPECT_EQ(old.s.struct_size, sizeof(Short));
  EXPECT_EQ(old.s.steps, 50);
  old.s.steps = kSteps;
  old.s.threads = 1;
  ASSERT_EQ(tm_context_new(m.m, reinterpret_cast<tm_options*>(&old.s), &c, err, sizeof err), TM_OK)
      << err;
  tm_options back;
  tm_options_init(&back);
  ASSERT_EQ(tm_get_options(c, &back), TM_OK);
  EXPECT_EQ(back.sampler, TM_SAMPLER_DDIM);
  EXPECT_EQ(back.steps, kSteps);
  std::vector<float> x = gen(c, "a person sits", 6);
  EXPECT_EQ(x, gen_open_file("a person sits", 6));
  // tm_get_options into the short struct fills only its fields.
  std::memset(&old, 0xcd, sizeof old);
  old.s.struct_size = sizeof old.s;
  ASSERT_EQ(tm_get_options(c, reinterpret_cast<tm_options*>(&old.s)), TM_OK);
  EXPECT_EQ(old.s.steps, kSteps);
  for (unsigned char b : old.canary) ASSERT_EQ(b, 0xcd);
  tm_context_free(c);
}

TEST(CApiModel, RunTakesConditionNoiseLengthsAndGivesJoints) {
  Model m;
  Ctx c(m.m);
  const char* texts[2] = {"a person waves", "two people dance"};
  std::vector<float> cond(2 * 768);
  ASSERT_EQ(tm_encode(c.c, texts, 2, cond.data(), cond.size()), TM_OK);
  const size_t n = tm_motion_floats(c.c, 2, kFrames);
  std::vector<float> from_text(n), from_cond(n), raw(n), joints(size_t(2 * 2 * kFrames * 22 * 3));
  tm_request r;
  tm_request_init(&r);
  EXPECT_FLOAT_EQ(r.inbetween_ratio, 0.1f);
  r.texts = texts, r.n = 2, r.frames = kFrames, r.seed = 17;
  tm_outputs o;
  tm_outputs_init(&o);
  o.motion = from_text.data(), o.motion_floats = n;
  o.raw = raw.data(), o.raw_floats = n;
  o.joints = joints.data(), o.joints_floats = joints.size();
  ASSERT_EQ(tm_run(c.c, &r, &o), TM_OK) << tm_last_error(c.c);
  // joints are the first 66 features of each person's denormalized motion
  for (int b = 0; b < 2; ++b)
    for (int p = 0; p < 2; ++p)
      for (int t = 0; t < kFrames; ++t)
        for (int k = 0; k < 66; ++k)
          ASSERT_EQ(joints[size_t(((b * 2 + p) * kFrames + t) * 66 + k)],
                    from_text[size_t(((b * kFrames + t) * 2 + p) * 262 + k)]);
  // The same from the conditions.
  tm_request rc = r;
  rc.texts = nullptr, rc.cond = cond.data();
  tm_outputs oc;
  tm_outputs_init(&oc);
  oc.motion = from_cond.data(), oc.motion_floats = n;
  ASSERT_EQ(tm_run(c.c, &rc, &oc), TM_OK) << tm_last_error(c.c);
  EXPECT_LE(tmo::test::rel_err(from_cond, from_text), 1e-5);
  // Given noise: the seed no longer matters, the noise does.
  std::vector<float> noise(n, 0.25f), a(n), b(n);
  rc.noise = noise.data();
  oc.motion = a.data();
  ASSERT_EQ(tm_run(c.c, &rc, &oc), TM_OK);
  rc.seed = 99;
  oc.motion = b.data();
  ASSERT_EQ(tm_run(c.c, &rc, &oc), TM_OK);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, from_cond);
  // Per-item lengths: item 0 gets 7 frames, the rest of its rows are zero.
  const int lengths[2] = {7, kFrames};
  tm_request rl = r;
  rl.lengths = lengths;
  std::vector<float> mixed(n);
  tm_outputs ol;
  tm_outputs_init(&ol);
  ol.motion = mixed.data(), ol.motion_floats = n;
  ASSERT_EQ(tm_run(c.c, &rl, &ol), TM_OK) << tm_last_error(c.c);
  for (size_t i = size_t(7 * 524); i < size_t(kFrames * 524); ++i) ASSERT_EQ(mixed[i], 0.0f);
  // Bad requests: each named.
  struct Bad {
    tm_request r;
    const char* says;
  };
  std::vector<Bad> bad;
  tm_request x = r;
  x.cond = cond.data();
  bad.push_back({x, "not both"});
  x = r, x.texts = nullptr;
  bad.push_back({x, "give texts or cond"});
  x = r, x.n = 0;
  bad.push_back({x, "request.n must be 1 to 256, not 0"});
  x = r, x.frames = 0;
  bad.push_back({x, "frames must be 1 to 1000"});
  const int too_long[2] = {kFrames + 1, 3};
  x = r, x.lengths = too_long;
  bad.push_back({x, "length of item 0 is 13"});
  x = r, x.inbetween = noise.data();
  bad.push_back({x, "in-betweening takes one prompt"});
  x = r, x.struct_size = 4;
  bad.push_back({x, "request.struct_size is 4"});
  for (const Bad& k : bad) {
    EXPECT_EQ(tm_run(c.c, &k.r, &o), TM_ERR_INVALID_ARGUMENT) << k.says;
    EXPECT_NE(std::string(tm_last_error(c.c)).find(k.says), std::string::npos)
        << tm_last_error(c.c);
  }
  tm_outputs none;
  tm_outputs_init(&none);
  EXPECT_EQ(tm_run(c.c, &r, &none), TM_ERR_INVALID_ARGUMENT);
  o.joints_floats = 5;
  EXPECT_EQ(tm_run(c.c, &r, &o), TM_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(tm_last_error(c.c)).find("outputs.joints holds 5 floats"),
            std::string::npos);
  EXPECT_EQ(tm_run(c.c, nullptr, &o), TM_ERR_INVALID_ARGUMENT);
}

TEST(CApiModel, DpmSolverMatchesTheCli) {
  Model m;
  tm_options o = opts();
  o.sampler = TM_SAMPLER_DPMPP_2M;
  o.steps = 4;
  Phases p;
  Ctx c(m.m, o);
  std::vector<float> x = gen(c.c, "two people dance", 13, count_phases, &p);
  EXPECT_EQ(p.sample, 5);  // K + 1 network calls
  std::string dir = temp_dir();
  auto r = tmo::test::run(tmo::test::timotion_exe() + " generate --model " + model_path() +
                          " --text 'two people dance' --frames 12 --sampler dpmpp-2m --steps 4" +
                          " --seed 13 --threads 1 --out " + dir + "/m.npy");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(tmo::read_npy(dir + "/m.npy").f32, x);
  EXPECT_NE(x, gen_open_file("two people dance", 13));  // not DDIM's
  o.eta = 0.5f;
  tm_context* bad = nullptr;
  char err[256];
  EXPECT_EQ(tm_context_new(m.m, &o, &bad, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(err).find("no eta"), std::string::npos) << err;
  o.eta = 0, o.steps = 1000;
  EXPECT_EQ(tm_context_new(m.m, &o, &bad, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  o.steps = 4, o.sampler = 7;
  EXPECT_EQ(tm_context_new(m.m, &o, &bad, err, sizeof err), TM_ERR_INVALID_ARGUMENT);
  EXPECT_NE(std::string(err).find("sampler must be"), std::string::npos) << err;
}

TEST(CApiModel, InbetweeningKeepsTheEnds) {
  Model m;
  Ctx c(m.m);
  std::vector<float> gt(size_t(kFrames) * 524);
  for (size_t i = 0; i < gt.size(); ++i) gt[i] = std::sin(0.37f * float(i));
  tm_request r;
  tm_request_init(&r);
  const char* t = "two people hug";
  r.texts = &t, r.n = 1, r.frames = kFrames, r.inbetween = gt.data(), r.inbetween_ratio = 0.25f;
  std::vector<float> out(gt.size());
  tm_outputs o;
  tm_outputs_init(&o);
  o.motion = out.data(), o.motion_floats = out.size();
  ASSERT_EQ(tm_run(c.c, &r, &o), TM_OK) << tm_last_error(c.c);
  const int fix = kFrames / 4;  // floor(0.25 * 12) frames kept at each end
  for (int f = 0; f < kFrames; ++f) {
    const bool kept = f < fix || f >= kFrames - fix;
    double d = 0;
    for (int k = 0; k < 524; ++k)
      d = std::max(d, double(std::fabs(out[size_t(f * 524 + k)] - gt[size_t(f * 524 + k)])));
    if (kept)
      EXPECT_LT(d, 1e-4) << "frame " << f;
    else
      EXPECT_GT(d, 1e-3) << "frame " << f;
  }
}

TEST(CApiModel, LogReceivesMessagesAndIsOffByDefault) {
  struct Log {
    std::vector<std::string> lines;
  } log;
  tm_set_log([](int, const char* msg, void* u) { static_cast<Log*>(u)->lines.push_back(msg); },
             &log);
  {
    Model m;
    Ctx c(m.m);
    ASSERT_EQ(tm_prepare(c.c, 1, kFrames, nullptr, nullptr), TM_OK);
  }
  tm_set_log(nullptr, nullptr);
  ASSERT_GE(log.lines.size(), 2u);
  bool synthetic = false, prepared = false;
  for (const std::string& l : log.lines) {
    synthetic |= l.find("random weights") != std::string::npos;
    prepared |= l.find("prepared 1 x 12 frames") != std::string::npos;
    EXPECT_EQ(l.find('\n'), std::string::npos);
  }
  EXPECT_TRUE(synthetic);
  EXPECT_TRUE(prepared);
  const size_t n = log.lines.size();
  {
    Model m;  // off again: nothing more arrives
  }
  EXPECT_EQ(log.lines.size(), n);
}

// Threads of this process (Linux: /proc/self/status).
int process_threads() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("Threads:", 0) == 0) return std::stoi(line.substr(8));
  return -1;
}

TEST(CApiModel, OneThreadStartsNoOpenMPTeamAndTwoDo) {
  // Each gtest case runs in its own process (gtest_discover_tests): no team exists yet.
  const int before = process_threads();
  Model m;
  {
    Ctx one(m.m, opts(1));
    gen(one.c, "a person runs", 1);
  }
  EXPECT_EQ(process_threads(), before) << "threads = 1 started threads";
  Ctx two(m.m, opts(2));
  gen(two.c, "a person runs", 1);
  EXPECT_EQ(process_threads(), before + 1) << "threads = 2 did not take effect";
}

}  // namespace
