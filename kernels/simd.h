// xsimd, included through here so that the diagnostic pragma below precedes the intrinsic
// headers: GCC 12 reports the deliberately undefined registers inside its AVX-512 intrinsics
// (_mm512_undefined_ps, used by reductions and casts) as uninitialized once xsimd inlines
// them — a false positive, which -Werror would turn into a build failure.
#pragma once
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>
#include <xsimd/xsimd.hpp>
