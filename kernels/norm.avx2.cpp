#include "kernels/dense_isa.h"
#include "kernels/norm_impl.h"
TMO_NORM_INSTANTIATE(avx2, xsimd::fma3<xsimd::avx2>)
