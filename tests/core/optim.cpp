#include <catch2/catch.hpp>

#include <cmath>

#include "core/optim.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"

using namespace pup;
using namespace pup::optim;

namespace {

// The toy objective of the hand-derived trajectories: L = p0^2 + 3 p1, so dL/dp = [2 p0, 3].
// One element sees a shrinking gradient, the other a constant one.
Tensor toy_param() { return from_vector<double>({1.0, -3.0}, {2}, DType::F64).requires_grad_(); }
void toy_backward(const Tensor& p) {
  Tensor w = from_vector<double>({0.0, 3.0}, {2}, DType::F64);
  sum(add(mul(p, mul(p, from_vector<double>({1.0, 0.0}, {2}, DType::F64))), mul(p, w))).backward();
}
std::vector<double> run(Optimizer& opt, const Tensor& p, int steps) {
  for (int i = 0; i < steps; ++i) {
    opt.zero_grad();
    toy_backward(p);
    opt.step();
  }
  return p.to_vector<double>();
}
void check_close(const std::vector<double>& got, const std::vector<double>& want, double tol = 1e-12) {
  REQUIRE(got.size() == want.size());
  for (size_t i = 0; i < got.size(); ++i) {
    INFO("element " << i);
    CHECK(got[i] == Approx(want[i]).margin(tol).epsilon(0));
  }
}

}  // namespace

TEST_CASE("core.optim: SGD trajectories (plain, momentum + weight decay, nesterov, dampening)") {
  {
    // p -= 0.1 g: p0 1 -> 0.8 -> 0.64; p1 -3 -> -3.3 -> -3.6.
    Tensor p = toy_param();
    SGD opt({p}, {.lr = 0.1});
    check_close(run(opt, p, 2), {0.64, -3.6});
  }
  {
    // momentum 0.9, wd 0.1. Step 1: d = g + 0.1 p = [2.1, 2.7], buf = d (torch copies the first
    // d, undamped), p = [1 - 0.21, -3 - 0.27] = [0.79, -3.27].
    // Step 2: d = [1.58 + 0.079, 3 - 0.327] = [1.659, 2.673]; buf = 0.9 [2.1, 2.7] + d =
    // [3.549, 5.103]; p = [0.79 - 0.3549, -3.27 - 0.5103] = [0.4351, -3.7803].
    Tensor p = toy_param();
    SGD opt({p}, {.lr = 0.1, .momentum = 0.9, .weight_decay = 0.1});
    check_close(run(opt, p, 2), {0.4351, -3.7803});
    CHECK(opt.state(0, 0).momentum_buffer.to_vector<double>()[1] == Approx(5.103));
  }
  {
    // nesterov: step 1 buf = g = [2, 3], d = g + 0.9 buf = [3.8, 5.7], p = [0.62, -3.57].
    // Step 2: g = [1.24, 3], buf = [1.8 + 1.24, 2.7 + 3] = [3.04, 5.7], d = [1.24 + 2.736, 3 + 5.13],
    // p = [0.62 - 0.3976, -3.57 - 0.813] = [0.2224, -4.383].
    Tensor p = toy_param();
    SGD opt({p}, {.lr = 0.1, .momentum = 0.9, .nesterov = true});
    check_close(run(opt, p, 2), {0.2224, -4.383});
  }
  {
    // dampening 0.5: step 1 undamped (p = [0.8, -3.3]); step 2 buf = 0.9 [2, 3] + 0.5 [1.6, 3] =
    // [2.6, 4.2], p = [0.54, -3.72].
    Tensor p = toy_param();
    SGD opt({p}, {.lr = 0.1, .momentum = 0.9, .dampening = 0.5});
    check_close(run(opt, p, 2), {0.54, -3.72});
  }
}

TEST_CASE("core.optim: Adam and AdamW trajectories with bias correction") {
  // Step 1 of Adam (lr 0.1, betas 0.9/0.999, eps 1e-8): m = 0.1 g, v = 0.001 g^2, the bias
  // corrections 0.1 and 0.001 undo those factors, so p -= 0.1 g / (|g| + 1e-8):
  // p0 = 1 - 0.1 * 2/(2 + 1e-8) = 0.9000000005, p1 = -3 - 0.1 * 3/(3 + 1e-8) = -3.0999999996667.
  // Step 2, p0: g = 1.800000001, m = 0.9*0.2 + 0.1 g = 0.3600000001, v = 0.999*0.004 + 0.001 g^2
  // = 0.007236000004; m/bc1 = m/0.19 = 1.894736843, sqrt(v/0.001999) = 1.902581...; p0 = 0.9 -
  // 0.1 * 0.99587772 = 0.80041222869. p1 keeps a constant gradient: -3.1 - 0.1 * (1 - 3.3e-9).
  {
    Tensor p = toy_param();
    Adam opt({p}, {.lr = 0.1});
    check_close(run(opt, p, 1), {0.9000000005, -3.0999999996666667});
    check_close(run(opt, p, 1), {0.8004122286917927, -3.1999999993333326});
    check_close(run(opt, p, 1), {0.7015862729460302, -3.2999999989999993});
    CHECK(opt.state(0, 0).step == 3);
    // After 3 steps of p1's constant gradient 3: m = 3 (1 - 0.9^3), v = 9 (1 - 0.999^3).
    CHECK(opt.state(0, 0).exp_avg.at({1}) == Approx(3 * (1 - 0.729)));
    CHECK(opt.state(0, 0).exp_avg_sq.at({1}) == Approx(9 * (1 - std::pow(0.999, 3))));
  }
  {
    // Adam's weight decay is L2 on the gradient: p1's gradient becomes 3 + 0.1 p1 = 2.7 at step 1
    // (the update is still -0.1: Adam is scale invariant), then 3 - 0.31 = 2.69 at step 2:
    // m = 0.9*0.27 + 0.269 = 0.512, v = 0.999*0.00729 + 0.001*7.2361 = 0.01451881,
    // m/0.19 = 2.6947368, sqrt(v/0.001999) = 2.6950020: p1 = -3.1 - 0.1*0.99990155 = -3.199990155.
    Tensor p = toy_param();
    Adam opt({p}, {.lr = 0.1, .weight_decay = 0.1});
    check_close(run(opt, p, 2), {0.8004122286431954, -3.1999901553012493});
  }
  {
    // AdamW decays first, p *= 1 - lr*wd = 0.99, then the plain Adam update:
    // step 1: p = [0.99 - 0.1, -2.97 - 0.1] = [0.89, -3.07] (less the eps terms);
    // step 2: p1 = -3.07*0.99 - 0.1 = -3.1393; p0 = 0.89*0.99 - 0.1 * (Adam ratio at g = 1.78).
    Tensor p = toy_param();
    AdamW opt({p}, AdamOptions{.lr = 0.1, .weight_decay = 0.1});
    check_close(run(opt, p, 2), {0.7815718559365048, -3.1392999993366657});
    check_close(run(opt, p, 1), {0.6751012216400698, -3.207906999009966});
  }
  {
    // torch's AdamW default weight decay is 1e-2.
    Tensor p = toy_param();
    AdamW opt(std::vector<Tensor>{p});
    CHECK(opt.param_groups()[0].weight_decay == 0.01);
    CHECK(opt.param_groups()[0].lr == 1e-3);
  }
}

TEST_CASE("core.optim: parameter groups, skipped parameters, zero_grad, f32 in place") {
  Tensor a = toy_param(), b = toy_param(), idle = from_vector<double>({5}, {1}, DType::F64).requires_grad_();
  SGD opt({ParamGroup{{a}, 0.1}, ParamGroup{{b, idle}, 0.01, 0.5}}, {.lr = 1.0});
  CHECK(opt.param_groups()[0].weight_decay == 0);
  toy_backward(a);
  toy_backward(b);
  opt.step();
  check_close(a.to_vector<double>(), {0.8, -3.3});
  // group 2: lr 0.01, wd 0.5: d = [2 + 0.5, 3 - 1.5] -> p = [1 - 0.025, -3 - 0.015]
  check_close(b.to_vector<double>(), {0.975, -3.015});
  CHECK(idle.to_vector<double>() == std::vector<double>{5});  // no gradient: untouched
  CHECK(opt.state(1, 1).step == 0);
  opt.zero_grad();
  CHECK_FALSE(a.grad().defined());

  // f32 parameters are updated in place: a view taken before the step sees the new values.
  Tensor w = from_vector<float>({1, 2, 3}, {3}).requires_grad_();
  Tensor alias = w.detach();
  Adam adam({w}, {.lr = 0.5});
  sum(w).backward();
  adam.step();
  // p -= 0.5 * 1/(1 + 1e-8): 0.5 below each start, up to f32 rounding.
  check_close(alias.to_vector<double>(), {0.5, 1.5, 2.5}, 1e-7);
  CHECK(w.impl()->grad_fn == nullptr);
}

TEST_CASE("core.optim: invalid configurations are refused") {
  Tensor p = toy_param();
  CHECK_THROWS_WITH(SGD({p}, {.lr = -1}), Catch::Contains("[SGD] lr: got -1"));
  CHECK_THROWS_WITH(SGD({p}, {.lr = 0.1, .nesterov = true}), Catch::Contains("nesterov needs momentum > 0"));
  CHECK_THROWS_WITH(Adam({ParamGroup{{p}}, ParamGroup{{p}}}), Catch::Contains("more than once"));
  CHECK_THROWS_WITH(Adam({p}, {.beta1 = 1.0}), Catch::Contains("beta1: got 1"));
  CHECK_THROWS_WITH(Adam({mul(p, 2.0)}), Catch::Contains("non-leaf"));
  CHECK_THROWS_WITH(SGD({from_vector<int64_t>({1}, {1})}), Catch::Contains("expected f32 or f64"));
}

TEST_CASE("core.optim: clip_grad_norm as torch.nn.utils.clip_grad_norm_") {
  Tensor a = from_vector<float>({0, 0}, {2}).requires_grad_(), b = from_vector<float>({0}, {1}).requires_grad_();
  Tensor c = from_vector<float>({0}, {1}).requires_grad_();  // no gradient: ignored
  auto set = [&] {
    a.zero_grad();
    b.zero_grad();
    sum(mul(a, from_vector<float>({3, 4}, {2}))).backward();  // grad [3, 4]
    sum(mul(b, from_vector<float>({-12}, {1}))).backward();   // grad [-12]
  };
  set();
  // total = sqrt(9 + 16 + 144) = 13; coef = 6.5 / (13 + 1e-6) < 1 scales every gradient.
  CHECK(clip_grad_norm({a, b, c}, 6.5) == Approx(13.0));
  double coef = 6.5 / (13 + 1e-6);
  CHECK(a.grad().to_vector<float>()[1] == Approx(4 * coef).epsilon(1e-7));
  CHECK(b.grad().to_vector<float>()[0] == Approx(-12 * coef).epsilon(1e-7));
  set();
  CHECK(clip_grad_norm({a, b}, 20) == Approx(13.0));  // coef > 1: unchanged
  CHECK(a.grad().to_vector<float>() == std::vector<float>{3, 4});
  // max_norm equal to the norm: coef = 13/(13 + 1e-6) is just below 1, so torch still scales.
  set();
  clip_grad_norm({a, b}, 13);
  CHECK(b.grad().to_vector<float>()[0] == float(-12.0f * (13.0f / (13.0f + 1e-6f))));
  set();
  CHECK(clip_grad_norm({a, b}, 6, INFINITY) == 12);  // inf-norm: max |g|
  CHECK(b.grad().to_vector<float>()[0] == Approx(-6).epsilon(1e-6));
  set();
  CHECK(clip_grad_norm({a, b}, 100, 1) == 19);
  CHECK(clip_grad_norm({c}, 1) == 0);
}

TEST_CASE("core.optim: LambdaLR, cosine and warm-up/decay schedules") {
  Tensor p = toy_param(), q = toy_param();
  SGD opt({ParamGroup{{p}, 0.1}, ParamGroup{{q}, 1.0}});
  // torch LambdaLR applies f(0) at construction, then f(k) after the k-th step().
  LambdaLR sched(opt, [](int64_t k) { return 1.0 / double(k + 1); });
  CHECK(opt.param_groups()[0].lr == 0.1);
  CHECK(opt.param_groups()[0].initial_lr == 0.1);
  sched.step();
  sched.step();
  CHECK(sched.last_epoch() == 2);
  CHECK(sched.last_lr() == std::vector<double>{0.1 / 3, 1.0 / 3});

  // Per-group functions; a second scheduler keeps the groups' initial_lr (torch setdefault).
  LambdaLR two(opt, std::vector<LambdaLR::Fn>{[](int64_t) { return 2.0; }, [](int64_t k) { return double(k); }});
  CHECK(two.last_lr() == std::vector<double>{0.2, 0.0});
  CHECK_THROWS_WITH(LambdaLR(opt, std::vector<LambdaLR::Fn>{[](int64_t) { return 1.0; }}),
                    Catch::Contains("expected one per parameter group (2)"));

  // Cosine, t_max 4, eta_min 0.01 on initial 0.1 / 1.0: at k = 2 the midpoint, at 4 eta_min.
  Tensor r = toy_param();
  SGD o2({r}, {.lr = 0.1});
  CosineAnnealingLR cos(o2, 4, 0.01);
  CHECK(cos.last_lr()[0] == Approx(0.1));
  cos.step();
  CHECK(cos.last_lr()[0] == Approx(0.01 + 0.09 * (1 + std::cos(M_PI / 4)) / 2));
  cos.step();
  CHECK(cos.last_lr()[0] == Approx(0.055));
  cos.step();
  cos.step();
  CHECK(cos.last_lr()[0] == Approx(0.01));

  // warmup_then_decay(start 1e-5, peak 2e-3, end 1e-5, warm-up 20, total 200):
  // k = 10: 1e-5 + 1.99e-3 * 10/20 = 1.005e-3; k = 110: 2e-3 - 1.99e-3 * 90/180 = 1.005e-3.
  CHECK(warmup_then_decay(0, 20, 200, 1e-5, 2e-3, 1e-5) == 1e-5);
  CHECK(warmup_then_decay(10, 20, 200, 1e-5, 2e-3, 1e-5) == Approx(1.005e-3));
  CHECK(warmup_then_decay(20, 20, 200, 1e-5, 2e-3, 1e-5) == 2e-3);
  CHECK(warmup_then_decay(110, 20, 200, 1e-5, 2e-3, 1e-5) == Approx(1.005e-3));
  CHECK(warmup_then_decay(200, 20, 200, 1e-5, 2e-3, 1e-5) == Approx(1e-5));
  CHECK(warmup_then_decay(500, 20, 200, 1e-5, 2e-3, 1e-5) == 1e-5);  // held after the end
  CHECK(warmup_then_decay_lambda(1e-5, 20, 200, 1e-5, 2e-3, 1e-5)(20) == Approx(200));
  CHECK_THROWS_WITH(warmup_then_decay(0, 30, 20, 1, 1, 1), Catch::Contains("expected 0 <= warmup <= total"));
}

TEST_CASE("core.optim: state round trip continues the same trajectory") {
  Tensor p = toy_param(), q = toy_param();
  AdamW a({p}, AdamOptions{.lr = 0.1, .weight_decay = 0.1});
  LambdaLR sa(a, [](int64_t k) { return 1.0 + double(k); });
  for (int i = 0; i < 2; ++i) {
    a.zero_grad();
    toy_backward(p);
    a.step();
    sa.step();
  }
  TensorMap saved;
  for (auto& [n, t] : a.state_tensors()) saved[n] = t.clone();
  CHECK(saved.count("state.0.exp_avg"));
  CHECK(saved.at("state.0.step").item() == 2);
  CHECK(saved.at("param_groups.0.lr").item() == Approx(0.3));

  copy_into(q, p.detach());
  AdamW b({q}, AdamOptions{.lr = 0.1, .weight_decay = 0.1});
  b.load_state_tensors(saved);
  CHECK(b.param_groups()[0].lr == Approx(0.3));
  CHECK(b.param_groups()[0].initial_lr == 0.1);
  check_close(run(a, p, 1), run(b, q, 1), 0);

  TensorMap bad = saved;
  bad["state.0.exp_avg"] = zeros({3}, DType::F64);
  CHECK_THROWS_WITH(b.load_state_tensors(bad), Catch::Contains("state.0.exp_avg: got f64[3], expected f64[2]"));
}

// ---- the animation_small fixture: LR sequence and 6 replayed clipped AdamW steps ----

namespace {

using pup::io::read_safetensors;

// atan2(y, x) as a differentiable op local to this test (core has no atan2 yet).
Tensor atan2_op(const Tensor& y, const Tensor& x) {
  Tensor yc = y.contiguous(), xc = x.contiguous();
  REQUIRE(yc.shape() == xc.shape());
  Tensor out = empty(yc.shape(), yc.dtype());
  const float* yp = yc.data<float>();
  const float* xp = xc.data<float>();
  float* o = out.data<float>();
  for (int64_t i = 0; i < out.numel(); ++i) o[i] = std::atan2(yp[i], xp[i]);
  if (needs_grad({y, x})) {
    attach(out, "atan2", {y, x}, [yc, xc](const Tensor& g) {
      Tensor r2 = add(mul(xc, xc), mul(yc, yc));
      return std::vector<Tensor>{mul(g, div(xc, r2)), neg(mul(g, div(yc, r2)))};
    });
  }
  return out;
}

Tensor qnormalize(const Tensor& q) { return div(q, clamp_min(norm(q, 2, {-1}, true), 1e-8)); }

// Hamilton product (w, x, y, z) as the outer product a_i b_j contracted with a constant table.
Tensor qmul(const Tensor& a, const Tensor& b) {
  static const int sgn[4][4][4] = {// [i][j] -> coefficient for each output component
                                   {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}},
                                   {{0, 1, 0, 0}, {-1, 0, 0, 0}, {0, 0, 0, 1}, {0, 0, -1, 0}},
                                   {{0, 0, 1, 0}, {0, 0, 0, -1}, {-1, 0, 0, 0}, {0, 1, 0, 0}},
                                   {{0, 0, 0, 1}, {0, 0, 1, 0}, {0, -1, 0, 0}, {-1, 0, 0, 0}}};
  std::vector<float> c(64);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k) c[(i * 4 + j) * 4 + k] = float(sgn[i][j][k]);
  Tensor outer = mul(unsqueeze(a, -1), unsqueeze(b, -2));
  Shape s = outer.shape();
  s.pop_back();
  s.back() = 16;
  return matmul(reshape(outer, s), from_vector<float>(c, {16, 4}));
}

Tensor qinverse(const Tensor& q) {
  Tensor conj = mul(q, from_vector<float>({1, -1, -1, -1}, {4}));
  return div(conj, clamp_min(sum(mul(q, q), {-1}, true), 1e-8));
}

// geodesic angle with the sign flip: 2 acos(clamp(|<a, b>|, -1 + 1e-6, 1 - 1e-6)).
Tensor geodesic(const Tensor& a, const Tensor& b) {
  Tensor d = abs(sum(mul(a, b), {-1}));
  return mul(acos(clamp(d, -1 + 1e-6, 1 - 1e-6)), 2.0);
}

// Half-angle log map of the w >= 0 representative.
Tensor qlog(const Tensor& q) {
  Tensor w = narrow(q, -1, 0, 1);
  Tensor qq = where(lt(w, 0.0), neg(q), q);
  Tensor v = narrow(qq, -1, 1, 3);
  Tensor vn = norm(v, 2, {-1}, true);
  Tensor ang = atan2_op(vn, narrow(qq, -1, 0, 1));
  return mul(v, div(ang, clamp_min(vn, 1e-12)));
}

// [T-1, ...] learnable frames behind a fixed frame 0, assembled with a shift matrix (no concat).
Tensor with_frame0(const Tensor& x, const std::vector<float>& frame0) {
  int64_t tm1 = x.size(0), rest = x.numel() / tm1, t = tm1 + 1;
  std::vector<float> s(size_t(t * tm1), 0.f), c(size_t(t * rest), 0.f);
  for (int64_t i = 0; i < tm1; ++i) s[size_t((i + 1) * tm1 + i)] = 1;
  for (int64_t i = 0; i < rest; ++i) c[size_t(i)] = frame0[size_t(i) % frame0.size()];
  Tensor full = add(matmul(from_vector<float>(s, {t, tm1}), reshape(x, {tm1, rest})), from_vector<float>(c, {t, rest}));
  Shape sh = x.shape();
  sh[0] = t;
  return reshape(full, sh);
}

Tensor pairs_diff_sq(const Tensor& x) {  // (x[1:] - x[:-1])^2
  int64_t n = x.size(0);
  return square(sub(slice(x, 0, 1, n), slice(x, 0, 0, n - 1)));
}

// The animation regulariser total with the CLI default weights (reference_spec 5.4).
Tensor regulariser(const Tensor& quats_p, const Tensor& root_q_p, const Tensor& root_t_p,
                   const std::vector<int64_t>& parents) {
  Tensor q = with_frame0(qnormalize(quats_p), {1, 0, 0, 0});
  Tensor rq = with_frame0(qnormalize(root_q_p), {1, 0, 0, 0});
  Tensor rt = with_frame0(root_t_p, {0, 0, 0});
  int64_t t = q.size(0), j = q.size(1);
  Tensor a = slice(q, 0, 0, t - 1), b = slice(q, 0, 1, t);
  Tensor rot_smooth = mean(square(geodesic(a, b)));
  Tensor omega = qlog(qmul(qinverse(a), b));
  Tensor rot_acc = mean(pairs_diff_sq(omega));
  std::vector<float> sel(size_t(j * j), 0.f), nonroot(size_t(j), 0.f);
  for (int64_t k = 0; k < j; ++k)
    if (parents[size_t(k)] >= 0) sel[size_t(k * j + parents[size_t(k)])] = 1, nonroot[size_t(k)] = 1;
  Tensor qpar = matmul(from_vector<float>(sel, {j, j}), q);
  Tensor rel = qmul(qinverse(qpar), q);
  Tensor coherence = sum(mul(mean(pairs_diff_sq(rel), {0, 2}), from_vector<float>(nonroot, {j})));
  Tensor root_pos = mean(pairs_diff_sq(rt));
  Tensor root_quat = mean(square(geodesic(slice(rq, 0, 0, t - 1), slice(rq, 0, 1, t))));
  return add(add(mul(add(rot_smooth, mul(rot_acc, 10.0)), 0.2), mul(coherence, 10.0)), add(root_pos, root_quat));
}

void check_near(const Tensor& got, const Tensor& want, double tol, const char* what) {
  INFO(what);
  REQUIRE(got.shape() == want.shape());
  auto g = got.to_vector<double>(), w = want.to_vector<double>();
  double worst = 0;
  for (size_t i = 0; i < g.size(); ++i) worst = std::max(worst, std::abs(g[i] - w[i]));
  INFO("worst abs error " << worst);
  CHECK(worst <= tol);
}

}  // namespace

TEST_CASE("core.optim: animation_small LR sequence (warmup_then_decay, iter 200)") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  auto e = read_safetensors(pup::test::shared_dir() + "/fixtures/animation_small/expected.safetensors");
  Tensor want = e.tensors.at("lr_schedule");
  REQUIRE(want.shape() == Shape{201});
  std::vector<Tensor> ps = {zeros({1}).requires_grad_(), zeros({1}).requires_grad_(), zeros({1}).requires_grad_()};
  AdamW opt({ParamGroup{{ps[0]}}, ParamGroup{{ps[1]}}, ParamGroup{{ps[2]}}}, AdamOptions{.lr = 1e-5, .weight_decay = 0.01});
  LambdaLR sched(opt, warmup_then_decay_lambda(1e-5, 20, 200, 1e-5, 2e-3, 1e-5));
  auto w = want.to_vector<double>();
  for (int64_t k = 0; k <= 200; ++k) {
    INFO("step " << k);
    for (const auto& g : opt.param_groups()) CHECK(g.lr == Approx(w[size_t(k)]).epsilon(1e-6));
    sched.step();
  }
}

TEST_CASE("core.optim: animation_small clipped AdamW steps") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  const std::string dir = pup::test::shared_dir() + "/fixtures/animation_small/";
  auto in = read_safetensors(dir + "inputs.safetensors");
  auto ex = read_safetensors(dir + "expected.safetensors");
  auto param = [&](const char* n) { return in.tensors.at(n).clone().requires_grad_(); };
  std::vector<Tensor> ps = {param("quats_param"), param("root_quats_param"), param("root_trans_param")};
  const char* traj[3] = {"adam_quats", "adam_root_quats", "adam_root_trans"};
  auto parents = in.tensors.at("parents").to_vector<int64_t>();
  auto make_opt = [&] {
    return std::make_unique<AdamW>(std::vector<ParamGroup>{ParamGroup{{ps[0]}}, ParamGroup{{ps[1]}}, ParamGroup{{ps[2]}}},
                                   AdamOptions{.lr = 1e-5, .weight_decay = 0.01});
  };

  SECTION("step 0 from the recorded gradients alone") {
    const char* grads[3] = {"grad_total_quats", "grad_total_root_quats", "grad_total_root_trans"};
    for (int i = 0; i < 3; ++i) ps[size_t(i)].impl()->grad = ex.tensors.at(grads[i]).clone().impl_ptr();
    auto opt = make_opt();
    LambdaLR sched(*opt, warmup_then_decay_lambda(1e-5, 20, 200, 1e-5, 2e-3, 1e-5));
    double total = clip_grad_norm(ps, 1.0);
    CHECK(total == Approx(ex.tensors.at("adam_grad_norm").at({0})).epsilon(1e-6));
    opt->step();
    for (int i = 0; i < 3; ++i) check_near(ps[size_t(i)], select(ex.tensors.at(traj[i]), 0, 0), 1e-7, traj[i]);
  }

  SECTION("six steps of the regulariser objective") {
    {
      // The test-local objective must first reproduce the recorded loss and gradients.
      Tensor loss = regulariser(ps[0], ps[1], ps[2], parents);
      CHECK(loss.item() == Approx(ex.tensors.at("loss_reg_total").item()).epsilon(1e-5));
      loss.backward();
      check_near(ps[0].grad(), ex.tensors.at("grad_total_quats"), 1e-4, "grad quats");
      check_near(ps[1].grad(), ex.tensors.at("grad_total_root_quats"), 1e-4, "grad root quats");
      check_near(ps[2].grad(), ex.tensors.at("grad_total_root_trans"), 1e-4, "grad root trans");
      for (auto& p : ps) p.zero_grad();
    }
    auto opt = make_opt();
    LambdaLR sched(*opt, warmup_then_decay_lambda(1e-5, 20, 200, 1e-5, 2e-3, 1e-5));
    for (int64_t k = 0; k < 6; ++k) {
      INFO("step " << k);
      opt->zero_grad();
      Tensor loss = regulariser(ps[0], ps[1], ps[2], parents);
      CHECK(loss.item() == Approx(ex.tensors.at("adam_loss").at({k})).epsilon(1e-5));
      loss.backward();
      double total = clip_grad_norm(ps, 1.0);
      CHECK(total == Approx(ex.tensors.at("adam_grad_norm").at({k})).epsilon(1e-4));
      opt->step();
      sched.step();
      for (int i = 0; i < 3; ++i) check_near(ps[size_t(i)], select(ex.tensors.at(traj[i]), 0, k), 1e-7, traj[i]);
    }
  }
}
