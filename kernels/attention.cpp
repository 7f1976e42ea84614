// Multi-head attention: argument defaults and checks, ISA dispatch (attention_impl.h holds
// the blocked online-softmax kernel), and a scalar path:
//   o[n] = sum_m softmax_m(scale q[n].k[m]) v[m] over the unmasked keys (+ the zero key).
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "kernels/scratch.h"
#include "kernels/dispatch.h"
#include "kernels/error.h"
#include "kernels/parallel.h"

namespace tmo::k {
using namespace detail;

namespace detail {
void f32_attention_scalar(const AttnDesc& d, const float* q, const float* k, const float* v,
                          float* o, const int32_t* kv_valid) {
  static thread_local std::vector<float> p;  // logits of one row; grows only
  parallel_team(worth_threads(d.B * d.H * d.Nq * d.Nk), [&](int, int) {
    ::tmo::k::detail::grow_scratch(p, size_t(d.Nk));
    team_for(d.B * d.H, [&](int64_t bh) {
      const int64_t b = bh / d.H, h = bh % d.H;
      const int64_t nk = kv_valid ? std::clamp<int64_t>(kv_valid[b], 0, d.Nk) : d.Nk;
      for (int64_t n = 0; n < d.Nq; ++n) {
        const int64_t lim = d.causal ? std::min(nk, n + 1) : nk;
        const float* qr = q + (b * d.Nq + n) * d.ldq + h * d.dh;
        float mx = d.zero_attn ? 0.f : -INFINITY;
        for (int64_t m = 0; m < lim; ++m) {
          const float* kr = k + (b * d.Nk + m) * d.ldk + h * d.dh;
          float s = 0.f;
          for (int64_t c = 0; c < d.dh; ++c) s += qr[c] * kr[c];
          p[m] = s * d.scale;
          mx = std::max(mx, p[m]);
        }
        float l = d.zero_attn ? std::exp(-mx) : 0.f;
        for (int64_t m = 0; m < lim; ++m) l += (p[m] = std::exp(p[m] - mx));
        const float inv = l > 0.f ? 1.f / l : 0.f;
        float* orow = o + (b * d.Nq + n) * d.ldo + h * d.dh;
        for (int64_t c = 0; c < d.dh; ++c) {
          float acc = 0.f;
          for (int64_t m = 0; m < lim; ++m) acc += p[m] * v[(b * d.Nk + m) * d.ldv + h * d.dh + c];
          orow[c] = acc * inv;
        }
      }
    });
  });
}
}  // namespace detail

namespace {
// Defaults and checks, then the kernel: AMX's or AVX512-BF16's for d.bf16 where the CPU has
// them, else the f32 one. d.ob set: o in bf16 there (the AVX512-BF16 kernel only).
void run_attention(AttnDesc d, const float* q, const float* k, const float* v, float* o,
                   const int32_t* kv_valid) {
  if (d.B < 1 || d.Nq < 1 || d.Nk < 1 || d.H < 1 || d.dh < 1)
    throw Error("attention: bad shape B=" + std::to_string(d.B) + " Nq=" + std::to_string(d.Nq) +
                " Nk=" + std::to_string(d.Nk) + " H=" + std::to_string(d.H) +
                " dh=" + std::to_string(d.dh));
  const int64_t hd = d.H * d.dh;
  for (int64_t* ld : {&d.ldq, &d.ldk, &d.ldv, &d.ldo}) {
    if (*ld == 0) *ld = hd;
    if (*ld < hd) throw Error("attention: leading dimension smaller than heads x head size");
  }
  if (d.scale == 0) d.scale = 1.f / std::sqrt(float(d.dh));
  const KernelTable& t = kernels();
  if (d.ob) return t.bf16_attention.run(d, q, k, v, o, kv_valid);
  if (d.bf16 && t.bf16_attention_amx.run && amx_enabled())
    return t.bf16_attention_amx.run(d, q, k, v, o, kv_valid);
  if (d.bf16 && t.bf16_attention.run) return t.bf16_attention.run(d, q, k, v, o, kv_valid);
  t.f32_attention.run(d, q, k, v, o, kv_valid);
}
}  // namespace

void attention(const AttnDesc& desc, const float* q, const float* k, const float* v, float* o,
               const int32_t* kv_valid) {
  AttnDesc d = desc;
  d.ob = nullptr;
  run_attention(d, q, k, v, o, kv_valid);
}

bool attention_bf16_output(const AttnDesc& d) {
  const KernelTable& t = kernels();
  return d.bf16 && t.bf16_attention.run && !(t.bf16_attention_amx.run && amx_enabled()) &&
         d.dh > 0 && d.dh % 16 == 0;
}

void attention_to_bf16(const AttnDesc& desc, const float* q, const float* k, const float* v,
                       uint16_t* ob, int64_t ldob, const int32_t* kv_valid) {
  if (!attention_bf16_output(desc))
    throw Error("attention: no bf16 output for dh=" + std::to_string(desc.dh) + " on this CPU");
  const int64_t hd = desc.H * desc.dh;
  if (!ob || ldob < hd) throw Error("attention: bf16 output missing or too narrow");
  AttnDesc d = desc;
  d.ob = ob;
  d.ldob = ldob;
  run_attention(d, q, k, v, nullptr, kv_valid);
  if (ldob > hd)  // the consumer's K padding
    for (int64_t r = 0; r < d.B * d.Nq; ++r)
      std::fill(ob + r * ldob + hd, ob + (r + 1) * ldob, uint16_t(0));
}

}  // namespace tmo::k
