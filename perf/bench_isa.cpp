// peak_fma: a register-resident FMA loop, the machine's float32 peak in this same run, so
// every other rate can be read as a fraction of it.
#include <benchmark/benchmark.h>

#include "kernels/kernels.h"
