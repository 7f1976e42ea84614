#include "kernels/dense_isa.h"
#include "kernels/elementwise_impl.h"
TMO_ELEMENTWISE_INSTANTIATE(avx2, xsimd::fma3<xsimd::avx2>)
