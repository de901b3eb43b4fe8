// Packed precision without the f32 copy (PrecisionOptions::release_f32): a Linear's f32 weight
// keeps its values but stops occupying pages of the process. Heap weights are spilled to a file,
// clean views of a file mapping have their pages dropped in place, a mapped weight written in
// place is spilled rather than reverted, training weights stay, and the fixture models loaded
// through io::load_*_model (which release by default for bf16/int8) give bit for bit the outputs
// of the resident bf16 model.
#include <catch2/catch.hpp>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <unistd.h>

#include "../io/page_residency.h"
#include "core/ops/linalg.h"
#include "core/ops/view.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/neural_models.h"
#include "io/safetensors.h"
#include "nn/layers.h"
#include "nn/precision.h"

using namespace pup;

namespace {

struct TwoLinears {
  nn::ParamRegistry reg{"TwoLinears"};
  nn::Linear a, b;
  TwoLinears(int64_t in, int64_t mid, int64_t out) {
    a.declare(reg.scope("a"), in, mid);
    b.declare(reg.scope("b"), mid, out, false);
    Generator g(5);
    for (auto& [name, t] : reg.named_parameters()) copy_into(t, normal(t.shape(), 0.0, 0.5, g));
  }
};

nn::PrecisionOptions release() {
  nn::PrecisionOptions o;
  o.release_f32 = true;
  return o;
}

size_t bytes_of(const Tensor& t) { return size_t(t.numel()) * dtype_size(t.dtype()); }
int64_t resident(const Tensor& t) { return test::resident_pages(t.raw_data(), bytes_of(t)); }

std::string temp_path(const std::string& tag) {
  return (std::filesystem::temp_directory_path() / ("pup_h4_" + tag + "_" + std::to_string(::getpid()) + ".safetensors"))
      .string();
}

Tensor infer(const nn::Linear& l, const Tensor& x) {
  NoGrad ng;
  return l(x);
}

}  // namespace

TEST_CASE("skeleton.precision_memory: a released heap weight is spilled, keeps its values and outputs") {
  TwoLinears m(512, 64, 40);  // a: 128 KiB of f32 weight
  Generator g(3);
  Tensor x = normal({6, 512}, 0, 1, g);
  const std::vector<float> w0 = m.a.weight.to_vector<float>();
  const void* heap = m.a.weight.raw_data();
  REQUIRE(resident(m.a.weight) == test::page_count(heap, bytes_of(m.a.weight)));

  nn::set_precision(m.reg, nn::Precision::BF16);
  const std::vector<float> y_resident = infer(m.a, x).to_vector<float>();

  CHECK(nn::set_precision(m.reg, nn::Precision::BF16, release()) == 2);
  CHECK(m.a.f32_released());
  CHECK(m.b.f32_released());
  CHECK(m.a.precision() == nn::Precision::BF16);
  CHECK(m.a.weight.raw_data() != heap);  // now a view of the spill file
  CHECK(m.a.weight.is_contiguous());
  CHECK(resident(m.a.weight) == 0);
  CHECK(infer(m.a, x).to_vector<float>() == y_resident);  // the same packed copy
  // Direct readers still see the f32 values (faulted back in from the page cache).
  CHECK(m.a.weight.to_vector<float>() == w0);
  CHECK(resident(m.a.weight) > 0);
  // The differentiable path runs on them exactly as before.
  Tensor xr = x.detach();
  xr.requires_grad_(true);
  Tensor yg = m.a(xr);
  CHECK(yg.to_vector<float>() == linear(x, from_vector<float>(w0, {64, 512}), m.a.bias).to_vector<float>());

  // Switching back to f32 keeps working (the spilled weight is the weight), and int8 repacks.
  CHECK(nn::set_precision(m.reg, nn::Precision::F32) == 2);
  CHECK_FALSE(m.a.f32_released());
  CHECK(infer(m.a, x).to_vector<float>() == linear(x, from_vector<float>(w0, {64, 512}), m.a.bias).to_vector<float>());
  CHECK(nn::set_precision(m.reg, nn::Precision::INT8, release()) == 2);
  CHECK(m.a.precision() == nn::Precision::INT8);
  CHECK(m.a.f32_released());
}

TEST_CASE("skeleton.precision_memory: a clean view of a file mapping drops its pages in place") {
  const std::string path = temp_path("mapped");
  {
    TwoLinears src(1024, 256, 8);  // a: 1 MiB
    io::write_safetensors(path, src.reg.state_dict());
  }
  struct Remove {
    std::string p;
    ~Remove() { std::filesystem::remove(p); }
  } rm{path};

  TwoLinears m(1024, 256, 8);
  const std::vector<float> w0 = m.a.weight.to_vector<float>();  // same seed: the file's values
  {
    io::SafetensorsFile f = io::read_safetensors(path);
    m.reg.bind(f.tensors);
  }
  const void* view = m.a.weight.raw_data();
  REQUIRE(test::file_mappings(path).size() == 1);
  REQUIRE(test::file_mappings(path)[0].contains(view));
  CHECK(m.a.weight.to_vector<float>() == w0);
  const int64_t pages = test::page_count(view, bytes_of(m.a.weight));
  CHECK(resident(m.a.weight) == pages);

  nn::set_precision(m.reg, nn::Precision::BF16, release());
  CHECK(m.a.f32_released());
  CHECK(m.a.weight.raw_data() == view);      // no copy: still the mapping
  CHECK(resident(m.a.weight) <= 2);          // only the edge pages a neighbour may share
  CHECK(test::file_mappings(path)[0].rss_kb < 64);
  CHECK(m.a.weight.to_vector<float>() == w0);

  // A page written in place is a private copy: dropping it would revert it to the file, so the
  // weight is spilled with the written value instead.
  TwoLinears n(1024, 256, 8);
  {
    io::SafetensorsFile f = io::read_safetensors(path);
    n.reg.bind(f.tensors);
  }
  const void* view2 = n.a.weight.raw_data();
  n.a.weight.data<float>()[70000] = 123.0f;
  nn::set_precision(n.reg, nn::Precision::BF16, release());
  CHECK(n.a.f32_released());
  CHECK(n.a.weight.raw_data() != view2);
  CHECK(resident(n.a.weight) == 0);
  CHECK(n.a.weight.to_vector<float>()[70000] == 123.0f);
}

TEST_CASE("skeleton.precision_memory: weights that require grad stay resident") {
  TwoLinears m(256, 32, 4);
  m.a.weight.requires_grad_(true);
  const void* p = m.a.weight.raw_data();
  nn::set_precision(m.reg, nn::Precision::BF16, release());
  CHECK(m.a.packed() != nullptr);
  CHECK_FALSE(m.a.f32_released());
  CHECK(m.a.weight.raw_data() == p);
  CHECK(resident(m.a.weight) == test::page_count(p, bytes_of(m.a.weight)));
  CHECK(m.b.f32_released());
}

TEST_CASE("skeleton.precision_memory: load_skeleton_model bf16 releases and decodes bit for bit like resident bf16") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skeleton_tiny");
  const std::string dir = test::shared_dir() + "/fixtures/skeleton_tiny/";
  nn::PrecisionOptions keep;
  keep.release_f32 = false;
  io::SkeletonModel kept = io::load_skeleton_model(dir + "weights.safetensors", "test", nn::Precision::BF16, keep);
  io::SkeletonModel rel = io::load_skeleton_model(dir + "weights.safetensors", "test", nn::Precision::BF16);
  const auto& l0 = rel.model->decoder.layers[0];
  CHECK(l0.fc1.f32_released());
  CHECK(l0.q_proj.f32_released());
  CHECK(rel.model->encoder.input_proj.f32_released());
  CHECK_FALSE(kept.model->decoder.layers[0].fc1.f32_released());
  CHECK(kept.model->decoder.layers[0].fc1.precision() == nn::Precision::BF16);

  Tensor pc = unsqueeze(io::read_safetensors(dir + "inputs.safetensors").tensors.at("pc_normal"), 0);
  Tensor pa, pb;
  {
    NoGrad ng;
    pa = kept.model->prefix_embeds(pc);
    pb = rel.model->prefix_embeds(pc);
  }
  REQUIRE(pa.to_vector<float>() == pb.to_vector<float>());
  nn::SkeletonDecoderSession sa(kept.model->decoder), sb(rel.model->decoder);
  std::span<const float> la = sa.prefill(pa), lb = sb.prefill(pb);
  for (int k = 0; k < 24; ++k) {
    INFO("step " << k);
    REQUIRE(std::vector<float>(la.begin(), la.end()) == std::vector<float>(lb.begin(), lb.end()));
    const int64_t next = 3 + int64_t(std::max_element(la.begin() + 3, la.end()) - (la.begin() + 3));
    // The reference step reads the released f32 weights through the tensor ops.
    la = k % 2 ? sa.step(next) : sa.step_reference(next);
    lb = k % 2 ? sb.step(next) : sb.step_reference(next);
  }
}

TEST_CASE("skeleton.precision_memory: load_skin_model bf16 releases and predicts bit for bit like resident bf16") {
  REQUIRE_SHARED_OR_SKIP("fixtures/skinning_tiny");
  const std::string dir = test::shared_dir() + "/fixtures/skinning_tiny/";
  nn::PrecisionOptions keep;
  keep.release_f32 = false;
  io::SkinModel kept = io::load_skin_model(dir + "weights.safetensors", "test", nn::Precision::BF16, keep);
  io::SkinModel rel = io::load_skin_model(dir + "weights.safetensors", "test", nn::Precision::BF16);
  CHECK(rel.model->net.blocks[0].self_attn_j.to_q.f32_released());
  CHECK(rel.model->point_embed.triplane_transformer.mlp2.f32_released());
  TensorMap in = io::read_safetensors(dir + "inputs.safetensors").tensors;
  auto run = [&](const nn::SkinningModel& m) {
    return m.predict(in.at("query_points_normal"), in.at("pc_w_norm"), in.at("bone_coor"), in.at("valid_joints_mask"),
                     in.at("graph_dist"));
  };
  nn::SkinningPrediction a = run(*kept.model), b = run(*rel.model);
  // PartField's channel-sliced pixel MLP reads mlp2.weight directly: it faults the released pages back.
  CHECK(a.part_features.to_vector<float>() == b.part_features.to_vector<float>());
  CHECK(a.weights.to_vector<float>() == b.weights.to_vector<float>());
}
