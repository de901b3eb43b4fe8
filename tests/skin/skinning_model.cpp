#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/pup.h"
#include "fixtures.h"
#include "json_util.h"
#include "io/safetensors.h"
#include "nn/skinning_model.h"
#include "rig/skin_input.h"
#include "rig/skin_postprocess.h"
#include "test_util.h"

using namespace pup;
using pup::test::read_json;
using pup::test::json_scalars;
using pup::test::flatten_json;
using pup::test::max_abs_diff;

namespace {

const char* kFixture = "fixtures/skinning_tiny";

std::string fixture_path(const std::string& file) { return test::shared_dir() + "/" + kFixture + "/" + file; }

std::string read_text(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  REQUIRE(f.good());
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// The three configs of the tiny fixture, from its config.json files.
nn::SkinningModelConfig fixture_config() {
  auto j = read_json(fixture_path("config.json"));
  nn::SkinningModelConfig c;
  auto kv = json_scalars(j);
  kv["proj_in_features"] = std::to_string(j.at("partfield").at("proj_in_features").get<int64_t>());
  c.net = nn::skinning_config_from_strings(kv);
  std::map<std::string, std::string> pf;
  flatten_json(j.at("partfield"), "", pf);
  c.partfield = nn::partfield_config_from_strings(pf);
  c.michelangelo = nn::michelangelo_config_from_strings(
      json_scalars(read_json(test::shared_dir() + "/fixtures/michelangelo_tiny/config.json")));
  return c;
}

}  // namespace

TEST_CASE("skin.model: the tiny checkpoint binds completely and reproduces every stage (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  TensorMap w = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
  TensorMap in = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
  TensorMap ex = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
  nn::SkinningModelConfig cfg = fixture_config();
  // shape_projection's CLIP width is only in the weights.
  cfg = nn::skinning_model_config_from_weights(w, cfg);
  CHECK(cfg.net.depth == 2);
  CHECK(cfg.partfield.part_channels() == 32);
  CHECK(cfg.michelangelo.width == 64);
  nn::SkinningModel m(cfg);
  CHECK(m.registry.size() == w.size());  // 372: nothing missing, nothing unused
  m.load(w);
  nn::SkinningTrace tr;
  nn::SkinningPrediction p = m.predict(in.at("query_points_normal"), in.at("pc_w_norm"), in.at("bone_coor"),
                                       in.at("valid_joints_mask"), in.at("graph_dist"), &tr);
  CHECK_CLOSE("part_features", p.part_features, ex.at("part_features"), 1e-4);
  CHECK_CLOSE("shape_context", p.shape_context, ex.at("shape_context"), 1e-4);
  CHECK_CLOSE("block0_point_out", squeeze(tr.blocks[0].point_final, 0), ex.at("block0_point_out"), 5e-4);
  CHECK_CLOSE("block1_joint_out", squeeze(tr.blocks[1].joint_refine, 0), ex.at("block1_joint_out"), 5e-4);
  CHECK_CLOSE("skin_weights", p.weights, ex.at("skin_weights"), 1e-5);
}

TEST_CASE("skin.model: OBJ + rig + cloud to the reference's skin txt, end to end (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  REQUIRE_SHARED_OR_SKIP("fixtures/michelangelo_tiny");
  TensorMap w = io::read_safetensors(fixture_path("weights.safetensors")).tensors;
  TensorMap in = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
  TensorMap ex = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
  nn::SkinningModel m(nn::skinning_model_config_from_weights(w, fixture_config()));
  m.load(w);
  std::string rig_text = read_text(fixture_path("input_rig.txt"));
  rig::SkinInputs s = rig::prepare_skin_inputs(rig::parse_reference_obj(read_text(fixture_path("input_mesh.obj"))),
                                               rig::parse_skin_rig(rig_text), in.at("raw_pc_w_norm_fp16"),
                                               in.at("query_index"));
  // The fixture moved query rows 0..3 onto half-voxel points after _process_data; do the same.
  Tensor q = s.query_points_normal.clone();
  copy_into(narrow(q, 0, 0, 4), narrow(in.at("query_points_normal"), 0, 0, 4));
  nn::SkinningPrediction p = m.predict(q, s.pc_w_norm, s.bone_coor, s.valid_mask, s.graph_dist);
  CHECK_CLOSE("skin_weights", p.weights, ex.at("skin_weights"), 1e-5);
  rig::SkinPostResult r = rig::postprocess_skin(p.weights, q, s.vertices, s.valid_mask,
                                                rig::polygon_edges(rig::parse_reference_obj(
                                                    read_text(fixture_path("input_mesh.obj"))).faces));
  CHECK(r.nn_index == ex.at("post_nn_index").to_vector<int64_t>());
  CHECK_CLOSE("post_post_filter_npy", from_vector<float>(r.weights.w, {56, 9}), ex.at("post_post_filter_npy"), 1e-5);
  // The txt: same header lines, same influences per vertex, weights to the printed precision.
  std::istringstream got(rig::format_skin_txt(rig_text, r.weights)), want(read_text(fixture_path("expected_skin_post_filter.txt")));
  std::string gl, wl;
  int lines = 0;
  double worst = 0;
  while (std::getline(want, wl)) {
    REQUIRE(std::getline(got, gl));
    ++lines;
    std::istringstream a(gl), b(wl);
    std::string ta, tb;
    while (b >> tb) {
      REQUIRE(a >> ta);
      double x, y;
      if (tb.find('.') != std::string::npos && std::istringstream(tb) >> y && std::istringstream(ta) >> x)
        worst = std::max(worst, std::abs(x - y));
      else
        CHECK(ta == tb);
    }
    CHECK_FALSE(a >> ta);
  }
  CHECK_FALSE(std::getline(got, gl));
  CHECK(lines == 73);
  INFO("worst printed weight difference " << worst);
  CHECK(worst <= 2e-5);  // weights 1e-5 apart, printed to 1e-6
}

TEST_CASE("skin.model: full-size depth 1 and 2 register exactly the checkpoint key manifests") {
  REQUIRE_SHARED_OR_SKIP("fixtures/key_manifest");
  for (int depth : {1, 2}) {
    std::string file = "skinning_depth" + std::to_string(depth) + ".json";
    INFO(file);
    nn::SkinningModelConfig cfg;
    cfg.net.depth = depth;
    nn::SkinningModel m(cfg, true);
    std::map<std::string, std::string> ours;
    int64_t elements = 0;
    for (const auto& s : m.registry.list()) {
      ours[s.name] = shape_str(s.shape) + (s.kind == nn::SlotKind::Buffer ? " buffer" : " parameter");
      elements += shape_numel(s.shape);
    }
    auto j = read_json(test::shared_dir() + "/fixtures/key_manifest/" + file);
    std::map<std::string, std::string> want;
    for (auto it = j.at("keys").begin(); it != j.at("keys").end(); ++it)
      want[it.key()] = shape_str(it.value().at("shape").get<Shape>()) + " " + it.value().at("kind").get<std::string>();
    std::vector<std::string> missing, unexpected, wrong;
    for (const auto& [n, s] : want) {
      auto o = ours.find(n);
      if (o == ours.end()) missing.push_back(n);
      else if (o->second != s) wrong.push_back(n + " " + o->second + " vs " + s);
    }
    for (const auto& [n, s] : ours)
      if (!want.count(n)) unexpected.push_back(n);
    INFO("missing " << missing.size() << (missing.empty() ? "" : ", first " + missing[0]));
    INFO("unexpected " << unexpected.size() << (unexpected.empty() ? "" : ", first " + unexpected[0]));
    INFO("wrong " << wrong.size() << (wrong.empty() ? "" : ", first " + wrong[0]));
    CHECK(want.size() == j.at("n_keys").get<size_t>());
    CHECK(missing.empty());
    CHECK(unexpected.empty());
    CHECK(wrong.empty());
    CHECK(elements == j.at("n_elements_unique").get<int64_t>());
  }
}

TEST_CASE("skin.model: encoders that do not fit the network are refused by name") {
  nn::SkinningModelConfig c;
  c.michelangelo.width = 512;
  CHECK_THROWS_WITH(nn::SkinningModel(c, true), Catch::Contains("Michelangelo width: got 512"));
  nn::SkinningModelConfig d;
  d.net.part_feature_dim = 400;
  CHECK_THROWS_WITH(nn::SkinningModel(d, true), Catch::Contains("PartField part channels: got 448"));
}
