// ATen's `at::parallel_for`, which the kernels here split their work with. It is a header template that
// uses libtorch's thread pool only when this file is compiled with OpenMP, as libtorch itself was;
// without `-fopenmp` it silently runs every range on the calling thread (models/build.rs).
#pragma once

#ifndef _OPENMP
#error "compile with -fopenmp: without it at::parallel_for runs on one thread"
#endif

#include <ATen/Parallel.h>
