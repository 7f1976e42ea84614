// Every kernel of kernels/kernels.h makes no heap allocation once warmed up: with 1 and 2
// OpenMP threads, on each ISA path the CPU has, for shapes below every "worth a thread team"
// threshold (run inline) and above them (run by the team). libgomp mallocs a team for every
// one-thread region, which is what kernels/parallel.h avoids; this test catches a kernel
// that opens one anyway (or that grows scratch after its warm-up).
// Also here: the large aligned buffers those kernels are given (kernels/aligned.h) sit on
// 2 MiB boundaries and, where Linux offers it, on transparent huge pages.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "kernels/aligned.h"
#include "kernels/kernels.h"
#include "support/alloc_counter.h"
#include "support/ref_dense.h"

using namespace tmo;
using namespace tmo::test;
using k::Act;

namespace {

constexpr size_t kBuf = size_t(1) << 19;  // floats per operand buffer: fits the large shapes

struct Bufs {
  std::vector<float> a = random_floats(kBuf, 1), b = random_floats(kBuf, 2),
                     c = random_floats(kBuf, 3), d = random_floats(kBuf, 4),
                     e = random_floats(kBuf, 5), y = random_floats(kBuf, 6),
                     s = random_floats(kBuf, 7);  // scratch
};

struct Case {
  std::string name;
  std::function<void()> run;
};

// The kernel calls, on shape `big` (above the thresholds) or not (below them).
std::vector<Case> cases(Bufs& m, bool big, std::vector<std::unique_ptr<k::Matmul>>& mms,
                        std::vector<std::unique_ptr<k::Conv1d>>& convs) {
  float *A = m.a.data(), *Bf = m.b.data(), *C = m.c.data(), *D = m.d.data(), *E = m.e.data();
  float *Y = m.y.data(), *S = m.s.data();
  std::vector<Case> v;
  // matmul: M N K = 200 160 64 (2M MACs, 5 x 3 tasks) or 4 24 16
  for (k::WType wt : {k::WType::f32, k::WType::bf16}) {
    k::MatmulDesc md = k::matmul_desc(big ? 200 : 4, big ? 64 : 16, big ? 160 : 24, wt);
    md.bias = true;
    md.act = Act::gelu;
    mms.push_back(std::make_unique<k::Matmul>(md, A, Bf));
    const k::Matmul* mm = mms.back().get();
    const int64_t M = md.max_M;
    v.push_back({wt == k::WType::f32 ? "matmul f32" : "matmul bf16", [=] {
                   mm->run(C, Y, M);
                   mm->run(C, Y, 1);
                 }});
  }
  // conv1d k1 / k3: B 2, T 60, Cin 128 (im2col 46080 floats) or T 3, Cin 8
  for (int64_t kw : {1, 3}) {
    k::Conv1dDesc cd;
    cd.B = 2;
    cd.max_T = big ? 60 : 3;
    cd.Cin = big ? 128 : 8;
    cd.Cout = big ? 48 : 8;
    cd.Kw = kw;
    cd.act = Act::silu;
    convs.push_back(std::make_unique<k::Conv1d>(cd, A, Bf));
    const k::Conv1d* cv = convs.back().get();
    const int64_t T = cd.max_T;
    v.push_back({"conv1d k" + std::to_string(kw), [=] { cv->run(C, Y, T, S); }});
  }
  // row kernels: 256 x 256 or 3 x 64
  const int64_t R = big ? 256 : 3, W = big ? 256 : 64;
  v.push_back({"layernorm", [=] { k::layernorm(A, W, Y, W, R, W, Bf, C, 1e-5f); }});
  v.push_back({"adaln", [=] { k::adaln(A, W, Y, W, R, W, R / 2 + 1, Bf, 2 * W, 1e-6f, true); }});
  v.push_back({"groupnorm", [=] { k::groupnorm(A, W, Y, W, R, W, 4, Bf, C, 1e-5f); }});
  v.push_back({"activation", [=] {
                 std::copy(A, A + R * W, Y);
                 k::activation(Y, W, R, W, Act::silu);
               }});
  v.push_back({"mul_act", [=] { k::mul_act(A, W, Bf, W, Y, W, R, W, Act::sigmoid); }});
  v.push_back({"axpby", [=] { k::axpby(0.5f, A, W, -2.f, Bf, W, Y, W, R, W); }});
  v.push_back({"add_row", [=] { k::add_row(A, W, Bf, Y, W, R, W); }});
  v.push_back({"softmax_rows", [=] {
                 std::copy(A, A + R * W, Y);
                 k::softmax_rows(Y, W, R, W);
               }});
  v.push_back({"modulate", [=] { k::modulate(A, W, Y, W, R, W, R / 2 + 1, Bf, 2 * W); }});
  v.push_back({"mul_col", [=] { k::mul_col(A, W, Bf, W, C, Y, W, R, W); }});
  // attention: B 2, H 4, 64 x 64, dh 32 (B H Nq Nk = 32768) or B 1, H 1, 3 x 3, dh 16
  for (int mode = 0; mode < 3; ++mode) {
    k::AttnDesc ad;
    ad.B = big ? 2 : 1;
    ad.H = big ? 4 : 1;
    ad.Nq = ad.Nk = big ? 64 : 3;
    ad.dh = big ? 32 : 16;
    ad.zero_attn = mode == 1;
    ad.causal = mode == 2;
    static const int32_t kv_lens[2] = {2, 50};
    const int32_t* kv = mode == 1 ? kv_lens : nullptr;
    v.push_back({"attention " + std::to_string(mode), [=] { k::attention(ad, A, Bf, C, Y, kv); }});
  }
  // sequence layout: B 2, T 128, C 256 (X: 262144 floats) or T 3, C 16
  const int64_t T = big ? 128 : 3, Cs = big ? 256 : 16;
  v.push_back({"interleave", [=] { k::interleave(A, Cs, Bf, Cs, Y, 2, T, Cs); }});
  v.push_back({"split_sum", [=] { k::split_sum(A, Y, Cs, D, Cs, 2, T, Cs); }});
  static const int32_t pad_lens[2] = {1, 2};
  v.push_back({"zero_padded", [=] { k::zero_padded(A, Cs, Y, Cs, 2, T, Cs, pad_lens); }});
  // dwconv: B 2, N 128, C 128 (> 16384) or B 1, N 3, C 16
  const int64_t Bd = big ? 2 : 1, Nd = big ? 128 : 3, Cd = big ? 128 : 16;
  for (int rev = 0; rev < 2; ++rev)
    v.push_back({rev ? "dwconv_causal reverse" : "dwconv_causal",
                 [=] { k::dwconv_causal(A, Cd, Y, Cd, Bd, Nd, Cd, Bf, 4, C, true, rev == 1); }});
  // RWKV-6: token shift B 2, N 128, D 256; wkv6 B 2, N 32, 2 heads (4 tasks) or B 1, 1 head
  v.push_back({"token_shift", [=] { k::token_shift(A, Cs, Y, Cs, 2, T, Cs, 16, 1); }});
  const int64_t Bw = big ? 2 : 1, Nw = big ? 32 : 3, Dw = big ? 128 : 64;
  for (int bi = 0; bi < 2; ++bi)
    v.push_back({bi ? "wkv6 bi" : "wkv6 causal",
                 [=] { k::wkv6(A, Dw, Bf, Dw, C, Dw, D, Dw, E, Y, Dw, Bw, Nw, Dw, 64, bi == 1); }});
  // selective scan: B 2, N 64, d_inner 128 (16 tasks) or B 1, N 3, d_inner 16 (one task)
  for (int rev = 0; rev < 2; ++rev) {
    k::ScanDesc sd;
    sd.B = big ? 2 : 1;
    sd.N = big ? 64 : 3;
    sd.d_inner = big ? 128 : 16;
    sd.reverse = sd.accumulate = rev == 1;
    v.push_back({rev ? "selective_scan reverse" : "selective_scan",
                 [=] { k::selective_scan(sd, A, Bf, C, D, E, S, Bf, C, Y); }});
  }
  return v;
}

TEST(Kernels, NoHeapAllocationAfterWarmUp) {
  if (!AllocCounter::counts_malloc())
    GTEST_LOG_(INFO) << "sanitizer build: only operator new is counted (libgomp uses malloc)";
  const k::Isa saved = k::isa();
  const int saved_threads = omp_get_max_threads();
  Bufs m;
  for (k::Isa isa : {k::Isa::scalar, k::Isa::avx2, k::Isa::avx512}) {
    if (int(isa) > int(k::best_isa())) continue;
    k::set_isa(isa);
    for (int threads : {1, 2}) {
      omp_set_num_threads(threads);
      for (bool big : {false, true}) {
        std::vector<std::unique_ptr<k::Matmul>> mms;
        std::vector<std::unique_ptr<k::Conv1d>> convs;
        for (const Case& c : cases(m, big, mms, convs)) {
          c.run();  // warm-up: the thread team, thread-local scratch
          int64_t n;
          {
            AllocCounter counter;
            for (int i = 0; i < 3; ++i) c.run();
            n = counter.count();
          }
          EXPECT_EQ(n, 0) << c.name << ": isa " << k::isa_name(isa) << ", threads " << threads
                          << (big ? ", large" : ", small") << " shape";
        }
      }
    }
  }
  k::set_isa(saved);
  omp_set_num_threads(saved_threads);
}

}  // namespace

// Large buffers (packed weights, the arena) start on a 2 MiB boundary, zeroed, and are advised
// onto transparent huge pages before their first touch (kernels/aligned.h). Where Linux offers
// THP ("always" or "madvise"), the mapping must hold huge pages
// (without the advice, Linux in "madvise" mode leaves it on 4 KiB pages, which this catches).
namespace {
std::string thp_mode() {
  std::FILE* f = std::fopen("/sys/kernel/mm/transparent_hugepage/enabled", "r");
  if (!f) return "";
  char buf[128] = {};
  const size_t n = std::fread(buf, 1, sizeof buf - 1, f);
  std::fclose(f);
  const std::string s(buf, n);
  const size_t a = s.find('['), b = s.find(']');
  return a == std::string::npos || b == std::string::npos ? "" : s.substr(a + 1, b - a - 1);
}

// AnonHugePages (kB) of the /proc/self/smaps mapping that holds p (-1 if not found).
long huge_kb_at(const void* p) {
  std::FILE* f = std::fopen("/proc/self/smaps", "r");
  if (!f) return -1;
  char line[512];
  bool in = false;
  long kb = -1;
  const auto a = reinterpret_cast<uintptr_t>(p);
  while (std::fgets(line, sizeof line, f)) {
    unsigned long lo = 0, hi = 0;
    if (std::sscanf(line, "%lx-%lx ", &lo, &hi) == 2 &&
        std::strchr(line, '-') < std::strchr(line, ' ')) {
      in = a >= lo && a < hi;
      continue;
    }
    if (in && std::sscanf(line, "AnonHugePages: %ld kB", &kb) == 1) break;
  }
  std::fclose(f);
  return in ? kb : -1;
}
}  // namespace

TEST(AlignedBuffer, LargeOnesOnHugePageBoundariesZeroed) {
  k::detail::Aligned<float> small(1000), big(size_t(3) << 20);  // 4 KB; 12 MiB
  EXPECT_EQ(reinterpret_cast<uintptr_t>(small.data()) % 64, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(big.data()) % (size_t(2) << 20), 0u);
  EXPECT_TRUE(std::all_of(big.data(), big.data() + big.size(), [](float v) { return v == 0.f; }));
  EXPECT_TRUE(
      std::all_of(small.data(), small.data() + small.size(), [](float v) { return v == 0.f; }));
  const std::string mode = thp_mode();
  if (mode != "always" && mode != "madvise")
    GTEST_SKIP() << "transparent huge pages are '" << mode << "' here: alignment checked only";
  EXPECT_GT(huge_kb_at(big.data()), 0) << "no huge page in the 12 MiB buffer's mapping";
}
