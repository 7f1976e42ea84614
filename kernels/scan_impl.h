// selective_scan on one xsimd arch (see kernels/scan.cpp for the public function).
//
// One task = one item b and a block of L channels (one vector: 16 channels on AVX-512); the
// block's states h[s] (one vector per state s) stay in registers for the whole sequence.
// States are taken in chunks of at most kScanChunk (16, Mamba's d_state: one chunk); the
// output is linear in the chunks' partial sums, so later chunks accumulate into y.
#pragma once
#include "kernels/parallel.h"
#include "kernels/seq_impl.h"
#include "kernels/seq_math.h"

namespace tmo::k::seq {
namespace {

constexpr int64_t kScanChunk = 16;

// States [s0, s0 + ns) of channels [c0, c0 + nc) of item b, ns <= kScanChunk (NS > 0: its
// compile-time value). In order n = 0..N-1 (N-1..0 when reverse):
//   dt = softplus(delta[n] + dt_bias);  h[s] = exp(dt A[:, s]) h[s] + dt u[n] Bm[n, s]
//   out = (sum_s h[s] Cm[n, s] + [first chunk] Dskip u[n]) * silu(z[n])
//   y[n] = out, or y[n] += out when accumulating (or for every chunk after the first)
template <class A, int NS>
void scan_block(const ScanArgs& a, int64_t b, int64_t c0, int64_t nc, int64_t s0, int64_t ns_rt) {
  constexpr int64_t L = vf<A>::size;
  const ScanDesc& d = a.d;
  const int64_t ns = NS > 0 ? NS : ns_rt, N = d.N, S = d.d_state;
  const bool first = s0 == 0, acc_y = d.accumulate || !first;
  // A[:, s] for these channels (A is (d_inner, d_state)); padded lanes get 0.
  vf<A> At[kScanChunk], h[kScanChunk];
  alignas(64) float t[L];
  for (int64_t s = 0; s < ns; ++s) {
    for (int64_t l = 0; l < L; ++l) t[l] = l < nc ? a.A[(c0 + l) * S + s0 + s] : 0.f;
    At[s] = vf<A>::load_aligned(t);
    h[s] = vf<A>(0.f);
  }
  const vf<A> dtb = a.dt_bias ? load_part<A>(a.dt_bias + c0, nc) : vf<A>(0.f);
  const vf<A> Dk = (a.Dskip && first) ? load_part<A>(a.Dskip + c0, nc) : vf<A>(0.f);
  const int64_t row0 = b * N;
  for (int64_t step = 0; step < N; ++step) {
    const int64_t row = row0 + (d.reverse ? N - 1 - step : step);
    const vf<A> un = load_part<A>(a.u + row * d.ldu + c0, nc);
    const vf<A> dt = softplus_v<A>(load_part<A>(a.delta + row * d.lddelta + c0, nc) + dtb);
    const vf<A> dtu = dt * un;
    const float *Bn = a.Bm + row * d.ldB + s0, *Cn = a.Cm + row * d.ldC + s0;
    vf<A> out = Dk * un;
    for (int64_t s = 0; s < ns; ++s) {
      h[s] = vfma<A>(exp_v<A>(dt * At[s]), h[s], dtu * vf<A>(Bn[s]));
      out = vfma<A>(h[s], vf<A>(Cn[s]), out);
    }
    if (a.z) out = out * silu_v<A>(load_part<A>(a.z + row * d.ldz + c0, nc));
    float* yn = a.y + row * d.ldy + c0;
    if (acc_y) out = out + load_part<A>(yn, nc);
    store_part<A>(yn, out, nc);
  }
}

template <class A>
void scan_impl(const ScanArgs& a) {
  constexpr int64_t L = vf<A>::size;
  const ScanDesc& d = a.d;
  const int64_t nblk = (d.d_inner + L - 1) / L, tasks = d.B * nblk;
  // dynamic: a block is ~0.1 ms of work, and a busy machine may stall one thread
  detail::parallel_for_dynamic(tasks, true, [&](int64_t t) {
    const int64_t b = t / nblk, c0 = (t % nblk) * L, nc = std::min(L, d.d_inner - c0);
    for (int64_t s0 = 0; s0 < d.d_state; s0 += kScanChunk) {
      const int64_t ns = std::min(kScanChunk, d.d_state - s0);
      if (ns == kScanChunk)
        scan_block<A, kScanChunk>(a, b, c0, nc, s0, ns);
      else
        scan_block<A, 0>(a, b, c0, nc, s0, ns);
    }
  });
}

}  // namespace
}  // namespace tmo::k::seq
