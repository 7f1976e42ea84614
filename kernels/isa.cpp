// Run-time ISA selection (CPUID via GCC's builtins) and bf16/f16 scalar conversions.
#include <cpuid.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <cstring>

#include "kernels/kernels.h"

namespace tmo::k {

namespace {
Isa detect() {
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
      __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512dq"))
    return Isa::avx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return Isa::avx2;
  return Isa::scalar;
}
std::atomic<int>& current() {
  static std::atomic<int> v{static_cast<int>(detect())};
  return v;
}
}  // namespace

Isa best_isa() {
  static const Isa b = detect();
  return b;
}
Isa isa() { return static_cast<Isa>(current().load(std::memory_order_relaxed)); }
void set_isa(Isa want) {
  if (static_cast<int>(want) > static_cast<int>(best_isa())) want = best_isa();
  current().store(static_cast<int>(want));
}
bool cpu_has_bf16() {
  // GCC 12's __builtin_cpu_supports knows "avx512bf16".
  static const bool b = best_isa() == Isa::avx512 && __builtin_cpu_supports("avx512bf16");
  return b;
}
// AMX: CPUID.(7,0).EDX bits 24 (AMX-TILE) and 22 (AMX-BF16), the OS saving tile state (XCR0
// bits 17-18), and Linux's per-process permission for the 8 KiB of tile data
// (arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA), kernel 5.16+), asked for once.
bool cpu_has_amx() {
  static const bool b = [] {
    if (!cpu_has_bf16()) return false;
    unsigned a = 0, bx = 0, c = 0, d = 0;
    if (!__get_cpuid_count(7, 0, &a, &bx, &c, &d)) return false;
    if (!((d >> 24) & 1u) || !((d >> 22) & 1u)) return false;
    unsigned lo = 0, hi = 0;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    if ((lo & (3u << 17)) != (3u << 17)) return false;
    constexpr long kReqXcompPerm = 0x1023, kXtiledata = 18;
    return syscall(SYS_arch_prctl, kReqXcompPerm, kXtiledata) == 0;
  }();
  return b;
}
namespace {
// TIMOTION_AMX=0 in the environment forbids AMX from the start (profiling the AVX512-BF16
// path, tools that do not know AMX such as valgrind).
std::atomic<bool>& amx_allowed() {
  static std::atomic<bool> v{[] {
    const char* e = std::getenv("TIMOTION_AMX");
    return !(e && std::strcmp(e, "0") == 0);
  }()};
  return v;
}
}  // namespace
void set_amx(bool on) { amx_allowed().store(on); }

bool gemm_k_chunks_default() {
  static const bool b = [] {
    if (const char* e = std::getenv("TIMOTION_GEMM_KC")) {
      if (std::strcmp(e, "0") == 0) return false;
      if (std::strcmp(e, "128") == 0) return true;
    }
    unsigned a = 0, vb = 0, vc = 0, vd = 0;  // vendor: EBX EDX ECX of leaf 0
    if (!__get_cpuid(0, &a, &vb, &vc, &vd)) return false;
    char v[13] = {};
    std::memcpy(v, &vb, 4);
    std::memcpy(v + 4, &vd, 4);
    std::memcpy(v + 8, &vc, 4);
    return std::strcmp(v, "GenuineIntel") == 0 && best_isa() == Isa::avx512;
  }();
  return b;
}
namespace {
std::atomic<bool>& k_chunks() {
  static std::atomic<bool> v{gemm_k_chunks_default()};
  return v;
}
}  // namespace
void set_gemm_k_chunks(bool on) { k_chunks().store(on); }
bool gemm_k_chunks() { return k_chunks().load(); }
bool amx_enabled() { return amx_allowed().load() && cpu_has_amx(); }

const char* isa_name(Isa i) {
  switch (i) {
    case Isa::avx512:
      return "avx512";
    case Isa::avx2:
      return "avx2";
    default:
      return "scalar";
  }
}

uint16_t f32_to_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40);  // NaN
  u += 0x7fffu + ((u >> 16) & 1u);
  return static_cast<uint16_t>(u >> 16);
}
float bf16_to_f32(uint16_t x) {
  uint32_t u = uint32_t(x) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}
float f16_to_f32(uint16_t h) {
  uint32_t sign = uint32_t(h & 0x8000) << 16, exp = (h >> 10) & 0x1f, man = h & 0x3ff, u;
  if (exp == 0) {
    if (man == 0) {
      u = sign;
    } else {  // subnormal
      exp = 127 - 15 + 1;
      while (!(man & 0x400)) {
        man <<= 1;
        --exp;
      }
      man &= 0x3ff;
      u = sign | (exp << 23) | (man << 13);
    }
  } else if (exp == 31) {
    u = sign | 0x7f800000u | (man << 13);
  } else {
    u = sign | ((exp - 15 + 127) << 23) | (man << 13);
  }
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

}  // namespace tmo::k
