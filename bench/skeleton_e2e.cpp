// The whole skeleton job at the official size (SkeletonGPT joint-token: shapevae-256 encoder +
// OPT-350M-configured decoder, the parameter set of ../shared/fixtures/key_manifest, which
// tests/skeleton/decoder.cpp checks) with seeded random weights, on a real asset, timed per part:
//   preprocess   watertight shell (128^3) + 8192 area-weighted samples
//   encoder      Michelangelo prefix_embeds
//   prefill      the 257 prefix tokens through the 24 decoder layers
//   decode       300 tokens forced: random weights emit <eos> early, so this bench decodes with the
//                constraint's mask (as the default constrained mode) minus <eos> while any other
//                token is allowed, for exactly kTokens steps (max_new_tokens = kTokens)
//   postprocess  detokenization, merge/repair, back to the mesh frame
// Argument: 0 f32, 1 bf16, 2 int8 (nn::set_precision after binding). The asset comes from
// PUP_BENCH_ASSET (default ../shared/assets/CesiumMan/CesiumMan.glb from the working directory); a missing one is a skip.
// Counters: wall and CPU ms per part, ms/token, ru_maxrss (the process high-water mark: run one
// precision per process, --benchmark_filter=.../1, for a clean number). Threads follow
// OMP_NUM_THREADS.
#include <benchmark/benchmark.h>
#include <omp.h>
#include <sys/resource.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <memory>
#include <string>

#include "bench/e2e_util.h"
#include "core/pup.h"
#include "io/mesh_io.h"
#include "nn/precision.h"
#include "nn/skeleton_gpt.h"
#include "rig/neural_rig.h"
#include "rig/preprocess.h"
#include "rig/skeleton_decode.h"
#include "rig/skeleton_tokens.h"

namespace {

using namespace pup;
using pup::bench::asset_path;
using pup::bench::maxrss_mb;
using pup::bench::Timer;

constexpr int64_t kTokens = 300;


// Magnitudes like a trained checkpoint's (uniform: drawing ~450M normals takes too long): matrices
// +-sqrt(3)/sqrt(fan_in) * 0.5, norm scales near 1, biases and vectors small, tables O(1).
Tensor random_like(const std::string& name, const Shape& shape, Generator& g) {
  auto ends_with = [&](const char* s) {
    const std::string t(s);
    return name.size() >= t.size() && name.compare(name.size() - t.size(), t.size(), t) == 0;
  };
  auto u = [&](double mean, double sd) { return uniform(shape, mean - sd * std::sqrt(3.0), mean + sd * std::sqrt(3.0), g); };
  const bool norm = name.find("layer_norm") != std::string::npos || name.find(".ln_") != std::string::npos ||
                    name.find("norm") != std::string::npos;
  if (norm && ends_with("weight")) return u(1.0, 0.1);
  if (name.find("embed") != std::string::npos && shape.size() == 2) return u(0.0, 1.0);
  if (shape.size() == 2) return u(0.0, 0.5 / std::sqrt(double(shape[1])));
  if (shape.size() == 1) return u(0.0, 0.1);
  return u(0.0, 0.5);
}

struct Full {
  std::unique_ptr<nn::SkeletonGPT> model;
  Full() {
    model = std::make_unique<nn::SkeletonGPT>(nn::SkeletonGPTConfig::joint_token(), /*shape_only=*/true);
    Generator g(20261212);
    TensorMap w;
    for (const auto& [name, t] : model->registry.state_dict()) w[name] = random_like(name, t.shape(), g);
    model->registry.bind(w);
  }
};

Full& full() {
  static std::unique_ptr<Full> f = std::make_unique<Full>();
  return *f;
}


rig::JointFrame joint_frame(const rig::Normalization& n) {
  rig::JointFrame f;
  for (int k = 0; k < 3; ++k) {
    f.center[k] = float(n.to_cloud.center[k]);
    f.pc_center[k] = float(n.cloud_to_joint.center[k]);
  }
  f.scale = float(n.to_cloud.scale);
  f.pc_scale = float(1.0 / n.cloud_to_joint.scale);
  return f;
}

void BM_skeleton_e2e(benchmark::State& st) {
  const std::string path = asset_path();
  if (!std::filesystem::exists(path)) {
    st.SkipWithError(("no asset at " + path + " (set PUP_BENCH_ASSET)").c_str());
    return;
  }
  const nn::Precision prec = st.range(0) == 0 ? nn::Precision::F32 : st.range(0) == 1 ? nn::Precision::BF16 : nn::Precision::INT8;
  auto t_build = std::chrono::steady_clock::now();
  Full& f = full();
  nn::set_precision(f.model->registry, prec);
  const double build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_build).count();
  const nn::SkeletonDecoderConfig& dc = f.model->config().decoder;
  rig::Mesh mesh = io::read_mesh(path);
  NoGrad ng;
  for (auto _ : st) {
    Timer time{st};
    auto total0 = std::chrono::steady_clock::now();
    rig::PreprocessOptions pre;  // the demo's: 8192 points, 128^3 shell, seed 0
    rig::PointCloud pc = time("preprocess", [&] { return rig::prepare_skeleton_input(mesh, pre); });
    Tensor prefix = time("encoder", [&] { return f.model->prefix_embeds(pc.points); });
    nn::SkeletonDecoderSession session(f.model->decoder);
    std::span<const float> logits = time("prefill", [&] { return session.prefill(prefix); });

    const rig::TokenLayout layout = dc.joint_token_layout() ? rig::TokenLayout::Joint : rig::TokenLayout::Bone;
    std::vector<int64_t> tokens = time("decode", [&] {
      rig::TokenConstraint cons(layout, dc.generate_length(), kTokens, dc.n_discrete);
      std::vector<uint8_t> mask;
      std::vector<int64_t> out;
      const int64_t V = dc.vocab_size();
      for (int64_t i = 0; i < kTokens; ++i) {
        cons.allowed(mask);
        int64_t others = 0;
        for (int64_t k = 0; k < V; ++k) others += mask[size_t(k)] && k != rig::kTokenEos;
        if (others > 0) mask[size_t(rig::kTokenEos)] = 0;
        int64_t tok = -1;
        for (int64_t k = 0; k < V; ++k)
          if (mask[size_t(k)] && (tok < 0 || logits[size_t(k)] > logits[size_t(tok)])) tok = k;
        cons.push(tok);
        out.push_back(tok);
        if (tok == rig::kTokenEos || i + 1 == kTokens) break;
        logits = session.step(tok);
      }
      return out;
    });
    st.counters["tokens"] = double(tokens.size());
    st.counters["decode_ms_per_token"] = st.counters["decode_ms"] / double(std::max<size_t>(1, tokens.size() - 1));

    rig::PostprocessOptions post;
    post.layout = layout;
    post.root = rig::root_rule_for(dc);
    post.generate_length = dc.generate_length();
    post.bins = dc.n_discrete;
    post.frame = joint_frame(pc.normalization);
    std::array<double, 3> c{0, 0, 0};
    for (const rig::Vec3& p : mesh.positions)
      for (int k = 0; k < 3; ++k) c[k] += p[k] / double(mesh.num_vertices());
    post.mesh_centroid = c;
    rig::SkeletonPostprocess sp = time("postprocess", [&] { return rig::postprocess_tokens(tokens, post); });
    st.counters["joints"] = sp.valid ? sp.skeleton.num_joints() : -1;
    st.counters["total_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - total0).count();
  }
  st.counters["build_and_pack_s"] = build_s;
  st.counters["maxrss_MB"] = maxrss_mb();
  st.counters["threads"] = omp_get_max_threads();
  st.SetLabel(std::string(nn::precision_name(prec)) + " " + std::filesystem::path(path).filename().string() + " " +
              std::to_string(mesh.num_vertices()) + " vertices");
}

}  // namespace

BENCHMARK(BM_skeleton_e2e)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kSecond)->Iterations(1);
