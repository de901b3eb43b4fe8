#pragma once
// OpenMP's wait policy for the CLI. libgomp spins idle threads for a long while by default, and on
// a machine whose cores are shared with other processes the spinning threads steal the very core
// the working thread needs: 2-thread calls were measured 5-13x slower than with the passive policy
// (bench_gemm_lowp, decode GEMV and prefill GEMM, load average ~15 on 2 cores).
//
// libgomp reads OMP_WAIT_POLICY once, while it is being loaded (before main), so setting it later
// does nothing; the only way to change it for the running program is to execute it again with the
// variable set.
namespace pup::kernels {

// When neither OMP_WAIT_POLICY nor GOMP_SPINCOUNT is set: sets OMP_WAIT_POLICY=PASSIVE and
// re-executes /proc/self/exe with `argv` (does not return). Returns when the user chose a policy,
// or when the re-execution fails (the program then simply runs with the default policy). Call it
// first thing in main, before any thread or file is opened.
void prefer_passive_omp_wait(char** argv);

}  // namespace pup::kernels
