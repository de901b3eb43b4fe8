#include <catch2/catch.hpp>
#include <fcntl.h>
#include <omp.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <string>
#include <vector>

#include "core/kernels/gemm.h"
#include "core/kernels/gemm_lowp.h"
#include "core/kernels/omp_wait.h"

using namespace pup::kernels;

extern char** environ;

namespace {

std::vector<float> randoms(size_t n, uint32_t seed) {
  std::vector<float> v(n);
  for (float& x : v) {
    seed = seed * 1664525u + 1013904223u;
    x = float(int32_t(seed)) * (1.0f / 2147483648.0f);
  }
  return v;
}

const LowpIsa kPaths[] = {LowpIsa::Scalar, LowpIsa::Avx2, LowpIsa::Avx512, LowpIsa::Avx512Bf16};

struct Case {
  int64_t m, n, k, ldx, ldy;
  float beta;
};

// Worst |got - want| / (rel * sum_p |x_ip w_jp| + |beta y0|). Both twins multiply the same values
// (a bf16 x bf16 product is exact in f32; the exact twin and the widening paths both round x * w
// once), so only the summation order differs: a reordered f32 sum of k terms is off by a few
// sqrt(k) ulps of the magnitude sum, and rel = 2e-6 (~33 ulps) covers k ~ 1000 with margin.
double worst_error(LowpIsa isa, LowpX xmode, WeightFormat fmt, const Case& c, bool* dp_out = nullptr,
                   bool use_exact_twin = false) {
  const std::vector<float> w = randoms(size_t(c.n * (c.k + 1)), 7), x = randoms(size_t(c.m * c.ldx), 11);
  const LowpWeight pw(fmt, w.data(), c.n, c.k, c.k + 1);
  std::vector<float> y0 = randoms(size_t(c.m * c.ldy), 13);
  if (c.beta == 0.f) y0.assign(y0.size(), std::numeric_limits<float>::quiet_NaN());  // must not leak
  std::vector<float> got = y0, want = y0;
  gemm_lowp_on(isa, xmode, c.m, x.data(), c.ldx, pw, c.beta, got.data(), c.ldy);
  const bool dp = lowp_uses_dpbf16(isa, c.m, pw);
  if (dp_out) *dp_out = dp;
  if (dp && !use_exact_twin) gemm_lowp_naive(xmode, c.m, x.data(), c.ldx, pw, c.beta, want.data(), c.ldy);
  else gemm_lowp_naive(c.m, x.data(), c.ldx, pw, c.beta, want.data(), c.ldy);
  std::vector<float> row(size_t(c.k));
  double worst = 0;
  for (int64_t j = 0; j < c.n; ++j) {
    pw.dequantize_row(j, row.data());
    for (int64_t i = 0; i < c.m; ++i) {
      double mag = 0;
      for (int64_t p = 0; p < c.k; ++p) mag += std::abs(double(x[size_t(i * c.ldx + p)]) * row[size_t(p)]);
      const size_t at = size_t(i * c.ldy + j);
      const double tol = 2e-6 * (mag + (c.beta == 0.f ? 0.0 : std::abs(double(y0[at]) * c.beta))) + 1e-30;
      const double e = std::abs(double(got[at]) - double(want[at])) / tol;
      worst = std::max(worst, std::isnan(e) ? 1e30 : e);
    }
    for (int64_t i = 0; i < c.m; ++i)  // padding columns of y are never touched
      for (int64_t jj = c.n; jj < c.ldy && i * c.ldy + jj < int64_t(got.size()); ++jj) {
        const size_t at = size_t(i * c.ldy + jj);
        if (!(std::isnan(y0[at]) ? std::isnan(got[at]) : got[at] == y0[at])) worst = 1e30;
      }
  }
  return worst;
}

// Runs this test binary on one (hidden) test case with extra environment variables and with the
// OpenMP / ISA variables of the parent removed; returns the exit status (-1: did not exit).
int run_child(const std::string& test, const std::vector<std::string>& env) {
  std::vector<std::string> keep;
  for (char** e = environ; *e; ++e) {
    const std::string s(*e);
    bool drop = false;
    for (const char* v : {"OMP_WAIT_POLICY=", "GOMP_SPINCOUNT=", "PUP_LOWP_ISA=", "PUP_LOWP_X=", "PUP_GEMM_ISA=",
                          "PUP_TEST_EXPECT"})
      drop = drop || s.rfind(v, 0) == 0;
    if (!drop) keep.push_back(s);
  }
  for (const std::string& s : env) keep.push_back(s);
  std::vector<char*> envp;
  for (std::string& s : keep) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::string exe = "/proc/self/exe", warn = "--warn", none = "NoTests", name = test;
  char* argv[] = {exe.data(), name.data(), warn.data(), none.data(), nullptr};
  const pid_t pid = fork();
  if (pid == 0) {
    const int devnull = ::open("/dev/null", O_WRONLY);
    if (devnull >= 0) dup2(devnull, 1);  // the child's report goes to stderr on failure anyway
    execve("/proc/self/exe", argv, envp.data());
    _exit(127);
  }
  int status = 0;
  if (pid < 0 || waitpid(pid, &status, 0) != pid) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

const char* kChildIsa = "kernels.lowp_isa: child - checks the ISA chosen from the environment";
const char* kChildOmp = "kernels.lowp_isa: child - prefer_passive_omp_wait";

}  // namespace

TEST_CASE("kernels.lowp_isa: every forced path matches its naive twin on odd shapes") {
  // m 1..9 covers the decode kernels (1-4) and the 6-row micro tile with every remainder; 257 is the
  // prefill. n past 256 and k past 256 cross the dpbf16ps GEMM's panel and k-block edges.
  std::vector<Case> cases;
  for (int64_t m = 1; m <= 9; ++m) {
    cases.push_back({m, 67, 33, 33 + 3, 67 + 5, m % 2 ? 0.f : 0.5f});
    cases.push_back({m, 300, 600, 600 + 1, 300, m % 2 ? 0.5f : 0.f});
  }
  cases.push_back({257, 130, 70, 75, 131, 0.f});
  cases.push_back({257, 300, 530, 530, 310, -1.f});
  cases.push_back({7, 1, 1, 1, 1, 0.f});
  for (LowpIsa isa : kPaths) {
    if (!lowp_isa_supported(isa)) {
      WARN("skipping " << lowp_isa_name(isa) << ": not supported by this CPU");
      continue;
    }
    for (WeightFormat fmt : {WeightFormat::BF16, WeightFormat::INT8})
      for (LowpX xm : {LowpX::Round, LowpX::Split})
        for (const Case& c : cases) {
          INFO(lowp_isa_name(isa) << " " << weight_format_name(fmt) << " x " << lowp_x_name(xm) << " m " << c.m
                                  << " n " << c.n << " k " << c.k << " ldx " << c.ldx << " ldy " << c.ldy << " beta "
                                  << c.beta);
          CHECK(worst_error(isa, xm, fmt, c) <= 1.0);
        }
  }
}

TEST_CASE("kernels.lowp_isa: dpbf16ps paths really see x as rounded or split") {
  if (!lowp_isa_supported(LowpIsa::Avx512Bf16)) {
    WARN("skipped: no AVX512_BF16");
    return;
  }
  for (int64_t m : {1, 257}) {
    const Case c{m, 64, 512, 512, 64, 0.f};
    bool dp = false;
    // Against the exact-x twin: rounding x to bf16 costs ~2^-9 relative per term, far past the
    // reordering tolerance; the split keeps ~2^-17, inside a 10x wider one.
    const double round_err = worst_error(LowpIsa::Avx512Bf16, LowpX::Round, WeightFormat::BF16, c, &dp, true);
    CHECK(dp);
    const double split_err = worst_error(LowpIsa::Avx512Bf16, LowpX::Split, WeightFormat::BF16, c, nullptr, true);
    INFO("m " << m << ": round " << round_err << ", split " << split_err << " (units of 2e-6 of sum |x w|)");
    CHECK(round_err > 20.0);
    CHECK(split_err <= 15.0);
  }
  // Int8 weights never take the dpbf16ps path, and the widening path ignores the x mode.
  const std::vector<float> w = randoms(64 * 64, 3);
  CHECK_FALSE(lowp_uses_dpbf16(LowpIsa::Avx512Bf16, 257, LowpWeight(WeightFormat::INT8, w.data(), 64, 64, 64)));
  CHECK_FALSE(lowp_uses_dpbf16(LowpIsa::Avx512, 257, LowpWeight(WeightFormat::BF16, w.data(), 64, 64, 64)));
  CHECK_THROWS_WITH(gemm_lowp_naive(LowpX::Round, 1, w.data(), 64, LowpWeight(WeightFormat::INT8, w.data(), 64, 64, 64),
                                    0.f, std::vector<float>(64).data(), 64),
                    Catch::Contains("expected bf16"));
}

TEST_CASE("kernels.lowp_isa: the bf16 GEMM is bitwise the same for 1 and 2 threads") {
  const int saved = omp_get_max_threads();
  for (LowpIsa isa : {LowpIsa::Auto, LowpIsa::Avx512Bf16}) {
    if (!lowp_isa_supported(isa)) continue;
    for (LowpX xm : {LowpX::Round, LowpX::Split}) {
      const int64_t m = 257, n = 700, k = 600;
      const std::vector<float> w = randoms(size_t(n * k), 17), x = randoms(size_t(m * k), 19);
      const LowpWeight pw(WeightFormat::BF16, w.data(), n, k, k);
      std::vector<float> y1(size_t(m * n)), y2(size_t(m * n));
      omp_set_num_threads(1);
      gemm_lowp_on(isa, xm, m, x.data(), k, pw, 0.f, y1.data(), n);
      omp_set_num_threads(2);
      gemm_lowp_on(isa, xm, m, x.data(), k, pw, 0.f, y2.data(), n);
      INFO(lowp_isa_name(isa) << " " << lowp_x_name(xm));
      CHECK(y1 == y2);
    }
  }
  omp_set_num_threads(saved);
}

// ---- environment overrides (read once per process, hence child processes) -------------------------

TEST_CASE("kernels.lowp_isa: child - checks the ISA chosen from the environment", "[.]") {
  // PUP_TEST_EXPECT_LOWP / _X / _GEMM: the name the override must resolve to, or "error".
  if (const char* e = std::getenv("PUP_TEST_EXPECT_LOWP")) {
    if (std::string(e) == "error") CHECK_THROWS_WITH(lowp_isa(), Catch::Contains("PUP_LOWP_ISA: got 'bogus'"));
    else CHECK(std::string(lowp_isa_name(lowp_isa())) == e);
  }
  if (const char* e = std::getenv("PUP_TEST_EXPECT_X")) {
    if (std::string(e) == "error") CHECK_THROWS_WITH(lowp_x(), Catch::Contains("PUP_LOWP_X: got 'bogus'"));
    else CHECK(std::string(lowp_x_name(lowp_x())) == e);
  }
  if (const char* e = std::getenv("PUP_TEST_EXPECT_GEMM")) {
    if (std::string(e) == "error") CHECK_THROWS_WITH(gemm_isa(), Catch::Contains("PUP_GEMM_ISA: got 'bogus'"));
    else CHECK(std::string(isa_name(gemm_isa())) == e);
  }
  if (const char* e = std::getenv("PUP_TEST_EXPECT_RUN")) {
    // A forced path must also compute: one small product through it.
    const std::vector<float> w = randoms(9 * 70, 1), x = randoms(5 * 70, 2);
    const LowpWeight pw(WeightFormat::BF16, w.data(), 9, 70, 70);
    std::vector<float> got(45), want(45), wide(9 * 70);
    gemm_lowp(5, x.data(), 70, pw, 0.f, got.data(), 9);
    for (int j = 0; j < 9; ++j) pw.dequantize_row(j, wide.data() + j * 70);
    gemm(false, true, 5, 9, 70, 1.f, x.data(), 70, wide.data(), 70, 0.f, want.data(), 9);
    for (size_t i = 0; i < got.size(); ++i) CHECK(got[i] == Approx(want[i]).margin(0.05));
    CHECK(std::string(e) == "yes");
  }
}

TEST_CASE("kernels.lowp_isa: PUP_LOWP_ISA, PUP_LOWP_X and PUP_GEMM_ISA overrides") {
  // The mechanism can fail: a wrong expectation must make the child fail.
  CHECK(run_child(kChildIsa, {"PUP_LOWP_ISA=scalar", "PUP_TEST_EXPECT_LOWP=avx2"}) != 0);
  CHECK(run_child(kChildIsa, {"PUP_LOWP_ISA=scalar", "PUP_TEST_EXPECT_LOWP=scalar", "PUP_TEST_EXPECT_RUN=yes"}) == 0);
  for (LowpIsa isa : kPaths) {
    if (!lowp_isa_supported(isa)) continue;
    const std::string nm = lowp_isa_name(isa);
    INFO(nm);
    CHECK(run_child(kChildIsa, {"PUP_LOWP_ISA=" + nm, "PUP_TEST_EXPECT_LOWP=" + nm, "PUP_TEST_EXPECT_RUN=yes"}) == 0);
  }
  // auto resolves to the widest supported path, the same as no variable at all.
  const std::string best = lowp_isa_name(lowp_isa());
  CHECK(run_child(kChildIsa, {"PUP_LOWP_ISA=auto", "PUP_TEST_EXPECT_LOWP=" + best}) == 0);
  CHECK(run_child(kChildIsa, {"PUP_TEST_EXPECT_LOWP=" + best}) == 0);
  // Unknown values are an error naming the variable and the accepted values, not a silent fallback.
  CHECK(run_child(kChildIsa, {"PUP_LOWP_ISA=bogus", "PUP_TEST_EXPECT_LOWP=error"}) == 0);
  CHECK(run_child(kChildIsa, {"PUP_LOWP_X=bogus", "PUP_TEST_EXPECT_X=error"}) == 0);
  CHECK(run_child(kChildIsa, {"PUP_GEMM_ISA=bogus", "PUP_TEST_EXPECT_GEMM=error"}) == 0);
  CHECK(run_child(kChildIsa, {"PUP_LOWP_X=split", "PUP_TEST_EXPECT_X=split"}) == 0);
  CHECK(run_child(kChildIsa, {"PUP_LOWP_X=round", "PUP_TEST_EXPECT_X=round"}) == 0);
  CHECK(run_child(kChildIsa, {std::string("PUP_TEST_EXPECT_X=") + lowp_x_name(lowp_x_default())}) == 0);
  for (Isa isa : {Isa::Scalar, Isa::Avx2, Isa::Avx512}) {
    if (!gemm_isa_supported(isa)) continue;
    const std::string nm = isa_name(isa);
    INFO(nm);
    CHECK(run_child(kChildIsa, {"PUP_GEMM_ISA=" + nm, "PUP_TEST_EXPECT_GEMM=" + nm}) == 0);
  }
  // An unsupported forced path is refused (only testable where some path is missing).
  for (LowpIsa isa : kPaths)
    if (!lowp_isa_supported(isa))
      CHECK_THROWS_WITH(gemm_lowp_on(isa, 0, nullptr, 0, LowpWeight(), 0.f, nullptr, 0), Catch::Contains("not supported"));
}

TEST_CASE("kernels.lowp_isa: child - prefer_passive_omp_wait", "[.]") {
  const char* mode = std::getenv("PUP_TEST_EXPECT_OMP");
  REQUIRE(mode != nullptr);
  const std::string m = mode;
  std::string exe = "/proc/self/exe", name = kChildOmp, warn = "--warn", none = "NoTests";
  char* argv[] = {exe.data(), name.data(), warn.data(), none.data(), nullptr};
  if (m == "reexec") {
    // First run: no policy set, so the call must re-execute us with PASSIVE and not return.
    if (std::getenv("OMP_WAIT_POLICY") == nullptr) {
      prefer_passive_omp_wait(argv);
      FAIL("prefer_passive_omp_wait returned without re-executing");
    }
    CHECK(std::string(std::getenv("OMP_WAIT_POLICY")) == "PASSIVE");
  } else {
    // The user's choice (or a missing argv) is left alone and the call returns.
    const char* before = std::getenv("OMP_WAIT_POLICY");
    const std::string b = before ? before : "<unset>";
    prefer_passive_omp_wait(m == "null_argv" ? nullptr : argv);
    const char* after = std::getenv("OMP_WAIT_POLICY");
    CHECK((after ? std::string(after) : std::string("<unset>")) == b);
  }
}

TEST_CASE("kernels.lowp_isa: prefer_passive_omp_wait re-executes only without a user policy") {
  CHECK(run_child(kChildOmp, {"PUP_TEST_EXPECT_OMP=reexec"}) == 0);
  CHECK(run_child(kChildOmp, {"PUP_TEST_EXPECT_OMP=keep", "OMP_WAIT_POLICY=ACTIVE"}) == 0);
  CHECK(run_child(kChildOmp, {"PUP_TEST_EXPECT_OMP=keep", "GOMP_SPINCOUNT=1000"}) == 0);
  CHECK(run_child(kChildOmp, {"PUP_TEST_EXPECT_OMP=null_argv"}) == 0);
  // And the check can fail: with a policy set there is no re-execution, so "reexec" fails.
  CHECK(run_child(kChildOmp, {"PUP_TEST_EXPECT_OMP=reexec", "OMP_WAIT_POLICY=ACTIVE"}) != 0);
}

TEST_CASE("kernels.lowp_isa: size of the x-view error at a prefill shape") {
  if (!lowp_isa_supported(LowpIsa::Avx512Bf16)) {
    WARN("skipped: no AVX512_BF16");
    return;
  }
  // 257 x 1024 -> 512 with weights scaled like trained ones (1 / sqrt(fan-in)).
  const int64_t m = 257, n = 512, k = 1024;
  std::vector<float> x = randoms(size_t(m * k), 21), w = randoms(size_t(n * k), 23);
  for (float& v : w) v *= 1.f / 32.f;
  const LowpWeight pw(WeightFormat::BF16, w.data(), n, k, k);
  std::vector<float> f32(size_t(m * n)), exact(size_t(m * n)), got(size_t(m * n));
  gemm_naive<float>(false, true, m, n, k, 1.f, x.data(), k, w.data(), k, 0.f, f32.data(), n);
  gemm_lowp_naive(m, x.data(), k, pw, 0.f, exact.data(), n);
  // Frobenius-relative error: the bf16 weights alone cost ~2^-9 / sqrt(3) per term.
  auto rel = [&](const std::vector<float>& a, const std::vector<float>& ref) {
    double e = 0, r = 0;
    for (size_t i = 0; i < a.size(); ++i) {
      e += (double(a[i]) - ref[i]) * (double(a[i]) - ref[i]);
      r += double(ref[i]) * ref[i];
    }
    return std::sqrt(e / r);
  };
  const double weights_only = rel(exact, f32);
  std::cout << "x-view error at 257x1024x512 (Frobenius-relative): bf16 weights, exact x: " << weights_only
            << " vs f32";
  for (LowpX xm : {LowpX::Round, LowpX::Split}) {
    gemm_lowp_on(LowpIsa::Avx512Bf16, xm, m, x.data(), k, pw, 0.f, got.data(), n);
    const double vs_exact = rel(got, exact), vs_f32 = rel(got, f32);
    std::cout << "; " << lowp_x_name(xm) << ": " << vs_exact << " vs exact-x, " << vs_f32 << " vs f32";
    INFO(lowp_x_name(xm) << " " << vs_exact << " " << vs_f32);
    if (xm == LowpX::Round) {
      CHECK(vs_exact > 1e-3);  // x rounded to 8 bits really is what the kernel computes with
      CHECK(vs_exact < 4e-3);  // ~2^-9 / sqrt(3), like the weights' own rounding
      CHECK(vs_f32 < 1.6 * weights_only);
    } else {
      CHECK(vs_exact < 2e-5);  // ~2^-17
      CHECK(vs_f32 < 1.01 * weights_only);
    }
  }
  std::cout << "\n";
}
