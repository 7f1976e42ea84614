#include "kernels/dense_isa.h"
#include "kernels/norm_impl.h"
TMO_NORM_INSTANTIATE(avx512, xsimd::avx512f)
