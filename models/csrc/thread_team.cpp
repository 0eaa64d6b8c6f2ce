// The size of the OpenMP team (and of MKL's) that kernels started from the calling thread use, for
// that thread alone. libtorch's own `at::set_num_threads` changes MKL's count for every thread, so a
// process that runs two halves of one computation on two threads of its own needs this instead.

#include <ATen/Parallel.h>
#include <omp.h>

// MKL's C entry point (libtorch links MKL in and exports it); the lower-case `mkl_set_num_threads_local`
// it also exports is the Fortran one, which takes a pointer.
extern "C" int MKL_Set_Num_Threads_Local(int nthreads);

// Sets the calling thread's team to `threads` (at least 1) and returns the previous OpenMP count and
// MKL's thread-local one (0: MKL's global count) through the out pointers, for a later restore.
extern "C" void wsc_set_thread_team(int threads, int* previous_omp, int* previous_mkl) {
  // A thread's first parallel kernel sets its team from libtorch's global count, which would undo what
  // follows; run that first-use set-up now, in libtorch's copy and in this library's.
  (void)at::get_num_threads();
  at::internal::lazy_init_num_threads();
  *previous_omp = omp_get_max_threads();
  omp_set_num_threads(threads < 1 ? 1 : threads);
  *previous_mkl = MKL_Set_Num_Threads_Local(threads < 1 ? 1 : threads);
}

// Puts back what `wsc_set_thread_team` returned.
extern "C" void wsc_restore_thread_team(int omp, int mkl) {
  omp_set_num_threads(omp);
  MKL_Set_Num_Threads_Local(mkl);
}
