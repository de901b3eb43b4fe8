// Full-size Michelangelo shape encoder (width 768, 257 queries, 8 + 16 blocks) over 8192 points
// with random weights: the whole encode() and its three stages. The point-side part (input_proj,
// c_kv over 8192 points, 257 x 8192 cross-attention) and the 24 latent-side blocks dominate.
// Threads follow OMP_NUM_THREADS. One iteration per case is enough: each runs for ~a second.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cmath>
#include <memory>

#include "core/ops/index.h"
#include "core/pup.h"
#include "nn/michelangelo.h"

namespace {

using namespace pup;

// Uniform with the standard deviations of the fixtures' re-initialisation, so activations keep the
// reference's magnitudes (uniform: drawing 185M normals would take longer than the encoder).
Tensor normal_ish(const Shape& shape, double mean, double sd, Generator& g) {
  double a = sd * std::sqrt(3.0);
  return uniform(shape, mean - a, mean + a, g);
}

Tensor random_like_checkpoint(const std::string& name, const Shape& shape, Generator& g) {
  auto ends_with = [&](const char* s) {
    std::string t(s);
    return name.size() >= t.size() && name.compare(name.size() - t.size(), t.size(), t) == 0;
  };
  bool is_ln = name.find(".ln_") != std::string::npos;
  if (shape.size() == 2 && !ends_with("query") && !ends_with("shape_projection"))
    return normal_ish(shape, 0, 0.5 / std::sqrt(double(shape[1])), g);
  if (is_ln && ends_with("weight")) return normal_ish(shape, 1, 0.1, g);
  if (shape.size() == 1) return normal_ish(shape, 0, 0.1, g);
  return normal_ish(shape, 0, 0.5, g);
}

struct Setup {
  nn::MichelangeloModel model{{}, "point_encoder", true};  // official defaults, filled by bind()
  Tensor surface;               // [1, 8192, 6]
  Setup() {
    Generator g(42);
    TensorMap w;
    for (const auto& [name, t] : model.registry.state_dict()) w[name] = random_like_checkpoint(name, t.shape(), g);
    model.registry.bind(w);
    // Points on a unit sphere scaled into +-0.9995 with their normals, as the demo feeds them.
    Tensor n = normal({1, 8192, 3}, 0, 1, g);
    n = div(n, norm(n, 2, {2}, true));
    surface = concat({mul(n, 0.9995), n}, 2);
  }
};

Setup& setup() {
  static std::unique_ptr<Setup> s(new Setup());
  return *s;
}

void bm_encode(benchmark::State& st) {
  Setup& s = setup();
  for (auto _ : st) {
    nn::MichelangeloOutput out = s.model.encoder.encode(s.surface);
    benchmark::DoNotOptimize(out.latents.data<float>());
  }
  st.counters["threads"] = omp_get_max_threads();
}

void bm_points_and_cross(benchmark::State& st) {
  Setup& s = setup();
  NoGrad ng;
  const auto& e = s.model.encoder;
  Tensor q = unsqueeze(e.query, 0);
  for (auto _ : st) {
    Tensor x = e.cross_attn(q, e.embed_points(s.surface));
    benchmark::DoNotOptimize(x.data<float>());
  }
}

void bm_encoder_self_blocks(benchmark::State& st) {
  Setup& s = setup();
  NoGrad ng;
  const auto& e = s.model.encoder;
  Tensor x0 = e.cross_attn(unsqueeze(e.query, 0), e.embed_points(s.surface));
  for (auto _ : st) {
    Tensor x = e.self_attn(x0);
    benchmark::DoNotOptimize(x.data<float>());
  }
}

void bm_latent_decoder(benchmark::State& st) {
  Setup& s = setup();
  NoGrad ng;
  const auto& e = s.model.encoder;
  Tensor raw = narrow(e.encode_tokens(s.surface), 1, 1, e.config().num_latents);
  for (auto _ : st) {
    Tensor x = e.to_shape_latents(raw);
    benchmark::DoNotOptimize(x.data<float>());
  }
}

BENCHMARK(bm_encode)->Name("michelangelo/encode_full_8192pts")->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);
BENCHMARK(bm_points_and_cross)
    ->Name("michelangelo/input_proj+cross_block_8192pts")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);
BENCHMARK(bm_encoder_self_blocks)
    ->Name("michelangelo/encoder_8_self_blocks_257tok")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);
BENCHMARK(bm_latent_decoder)
    ->Name("michelangelo/to_shape_latents_16_blocks_256tok")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace
