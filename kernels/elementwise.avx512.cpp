#include "kernels/dense_isa.h"
#include "kernels/elementwise_impl.h"
TMO_ELEMENTWISE_INSTANTIATE(avx512, xsimd::avx512f)
