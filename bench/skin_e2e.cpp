// The whole skinning job at the official size (SkinningNetStacked: PartField + Michelangelo +
// the skinning network, depth 1 and 2, the parameter sets of ../shared/fixtures/key_manifest)
// with seeded random weights, on a real asset and its own skeleton, timed per part:
//   preprocess   watertight shell (128^3) + 8192 samples (the skinning stage's 0.9 scale)
//   inputs       the reference's normalisation, bone coordinates, graph distances, 70-slot padding
//   partfield    PartField part features of the 8192 query points
//   michelangelo the shape context
//   network      the SkinningBlocks and the cosine-similarity softmax
//   postprocess  nearest-neighbour transfer to the vertices, 1-ring filter, threshold
// Arguments: depth (1 or 2), precision (0 f32, 1 bf16). The asset comes from PUP_BENCH_ASSET
// (default ../shared/assets/CesiumMan/CesiumMan.glb); its skeleton is used when it has one with at
// most 70 joints, else a 70-joint chain along the longest axis. Counters: wall and CPU ms per
// part and ru_maxrss (the process high-water mark: one configuration per process for a clean
// number). Threads follow OMP_NUM_THREADS.
#include <benchmark/benchmark.h>
#include <omp.h>
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <memory>
#include <numeric>
#include <string>

#include "bench/e2e_util.h"
#include "core/pup.h"
#include "io/gltf.h"
#include "nn/precision.h"
#include "nn/skinning_model.h"
#include "rig/preprocess.h"
#include "rig/skin_input.h"
#include "rig/skin_postprocess.h"

namespace {

using namespace pup;
using pup::bench::asset_path;
using pup::bench::maxrss_mb;
using pup::bench::Timer;


// Plausible magnitudes (uniform +-1/sqrt(fan_in)), norm scales 1, small biases; buffers (the
// PointEmbed bases) keep their constructor values.
void bind_random(nn::ParamRegistry& reg) {
  Generator gen(20261212);
  TensorMap w;
  for (const auto& info : reg.list()) {
    if (info.kind == nn::SlotKind::Buffer) continue;
    const Shape& s = info.shape;
    const std::string& n = info.name;
    const bool is_weight = n.size() > 7 && n.compare(n.size() - 7, 7, ".weight") == 0;
    if (is_weight && s.size() == 1) w[n] = ones(s);
    else if (s.size() >= 2) {
      const double a = 1.0 / std::sqrt(double(shape_numel(s) / s[0]));
      w[n] = uniform(s, -a, a, gen);
    } else w[n] = uniform(s, -0.1, 0.1, gen);
  }
  for (const auto& [n, t] : reg.state_dict())
    if (!w.count(n)) w[n] = t.contiguous();
  reg.bind(w);
}

std::unique_ptr<nn::SkinningModel>& model(int depth) {
  static std::unique_ptr<nn::SkinningModel> m1, m2;
  auto& m = depth == 1 ? m1 : m2;
  if (!m) {
    nn::SkinningModelConfig c;
    c.net.depth = depth;
    m = std::make_unique<nn::SkinningModel>(c);
    bind_random(m->registry);
  }
  return m;
}


rig::Skeleton skeleton_for(const io::GltfModel& g, int64_t slots) {
  if (g.has_skin() && g.skeleton.num_joints() <= slots) return g.skeleton;
  rig::Bounds b = rig::bounds(g.mesh.positions);
  int axis = 0;
  for (int k = 1; k < 3; ++k)
    if (b.max[k] - b.min[k] > b.max[axis] - b.min[axis]) axis = k;
  rig::Skeleton s;
  for (int64_t j = 0; j < slots; ++j) {
    rig::Vec3 p = b.center();
    p[axis] = b.min[axis] + (b.max[axis] - b.min[axis]) * (float(j) + 0.5f) / float(slots);
    s.joints.push_back(p);
    s.names.push_back("j" + std::to_string(j));
    s.parents.push_back(int32_t(j) - 1);
  }
  return s;
}

void BM_skin_e2e(benchmark::State& st) {
  const std::string path = asset_path();
  if (!std::filesystem::exists(path)) {
    st.SkipWithError(("no asset at " + path + " (set PUP_BENCH_ASSET)").c_str());
    return;
  }
  const int depth = int(st.range(0));
  const nn::Precision prec = st.range(1) == 0 ? nn::Precision::F32 : nn::Precision::BF16;
  auto t_build = std::chrono::steady_clock::now();
  nn::SkinningModel& m = *model(depth);
  nn::set_precision(m.registry, prec);
  const double build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_build).count();
  const int64_t slots = m.config().net.max_joints;
  io::GltfReadOptions ro;
  ro.animations = false;
  io::GltfModel g = io::read_gltf(path, ro);
  const rig::Mesh& mesh = g.mesh;
  const rig::Skeleton skel = skeleton_for(g, slots);
  NoGrad ng;
  for (auto _ : st) {
    Timer time{st};
    auto total0 = std::chrono::steady_clock::now();
    rig::PreprocessOptions pre;  // 8192 points, 128^3 shell, seed 0
    rig::PointCloud pc = time("preprocess", [&] { return rig::prepare_skinning_input(mesh, pre); });
    rig::ReferenceObj obj;
    for (const rig::Vec3& p : mesh.positions) obj.vertices.push_back({double(p[0]), double(p[1]), double(p[2])});
    for (const rig::Tri& t : mesh.triangles) obj.faces.push_back({t[0], t[1], t[2]});
    rig::SkinInputs in = time("inputs", [&] {
      std::vector<int64_t> order(size_t(pc.points.size(0)));
      std::iota(order.begin(), order.end(), int64_t(0));
      return rig::prepare_skin_inputs(obj, rig::skin_rig_from_skeleton(skel), pc.points,
                                      from_vector<int64_t>(order, {int64_t(order.size())}), slots);
    });
    auto b = [](const Tensor& t) { return unsqueeze(t, 0); };
    Tensor part = time("partfield", [&] { return m.point_embed.point_features(b(in.query_points_normal)); });
    Tensor shape = time("michelangelo", [&] { return m.point_encoder.encode(b(in.pc_w_norm)).context(); });
    Tensor w = time("network", [&] {
      return m.net.forward(part, b(in.query_points_normal), b(in.bone_coor), shape, b(in.valid_mask),
                           b(in.graph_dist));
    });
    rig::SkinPostResult r = time("postprocess", [&] {
      return rig::postprocess_skin(squeeze(w, 0), in.query_points_normal, in.vertices, in.valid_mask,
                                   rig::polygon_edges(obj.faces), rig::SkinPostOptions::generate(true));
    });
    benchmark::DoNotOptimize(r.weights.w.data());
    st.counters["total_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - total0).count();
  }
  st.counters["points"] = double(rig::PreprocessOptions{}.num_points);
  st.counters["joints"] = skel.num_joints();
  st.counters["build_and_pack_s"] = build_s;
  st.counters["maxrss_MB"] = maxrss_mb();
  st.counters["threads"] = omp_get_max_threads();
  st.SetLabel(std::string("depth ") + std::to_string(depth) + " " + nn::precision_name(prec) + " " +
              std::filesystem::path(path).filename().string() + " " + std::to_string(mesh.num_vertices()) +
              " vertices");
}

}  // namespace

BENCHMARK(BM_skin_e2e)->Args({1, 0})->Args({1, 1})->Args({2, 0})->Args({2, 1})->Unit(benchmark::kSecond)->Iterations(1);
