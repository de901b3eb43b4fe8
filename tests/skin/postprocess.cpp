#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/skin_postprocess.h"
#include "test_util.h"

using namespace pup;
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

Tensor as_tensor(const rig::SkinWeights& w) { return from_vector<float>(w.w, {w.num_vertices, w.num_joints}); }

rig::SkinWeights as_weights(const Tensor& t) {
  rig::SkinWeights w;
  w.num_vertices = t.size(0);
  w.num_joints = int32_t(t.size(1));
  w.w = t.to_vector<float>();
  return w;
}



// A RigNet skin txt split into its non-skin lines and per-vertex (joint, weight) lists.
struct SkinTxt {
  std::vector<std::string> header;
  std::vector<std::pair<int64_t, std::vector<std::pair<std::string, double>>>> skin;
};
SkinTxt parse_skin_txt(const std::string& text) {
  SkinTxt s;
  std::istringstream is(text);
  std::string line;
  while (std::getline(is, line)) {
    std::istringstream ls(line);
    std::string k;
    ls >> k;
    if (k != "skin") {
      s.header.push_back(line);
      continue;
    }
    int64_t v;
    ls >> v;
    std::vector<std::pair<std::string, double>> e;
    std::string name;
    double w;
    while (ls >> name >> w) e.push_back({name, w});
    s.skin.push_back({v, e});
  }
  return s;
}

void check_same_skin_txt(const std::string& got, const std::string& want) {
  SkinTxt g = parse_skin_txt(got), w = parse_skin_txt(want);
  CHECK(g.header == w.header);
  REQUIRE(g.skin.size() == w.skin.size());
  double worst = 0;
  for (size_t i = 0; i < g.skin.size(); ++i) {
    INFO("skin line " << i);
    CHECK(g.skin[i].first == w.skin[i].first);
    REQUIRE(g.skin[i].second.size() == w.skin[i].second.size());
    for (size_t k = 0; k < g.skin[i].second.size(); ++k) {
      CHECK(g.skin[i].second[k].first == w.skin[i].second[k].first);
      worst = std::max(worst, std::abs(g.skin[i].second[k].second - w.skin[i].second[k].second));
    }
  }
  INFO("worst weight difference " << worst);
  CHECK(worst <= 1.5e-6);  // %.6f on both sides: one unit of the last digit plus rounding
}

struct Fixture {
  TensorMap in, ex;
  Fixture() {
    in = io::read_safetensors(fixture_path("inputs.safetensors")).tensors;
    ex = io::read_safetensors(fixture_path("expected.safetensors")).tensors;
  }
};

}  // namespace

// -------------------------------------------------------------- nearest neighbours

TEST_CASE("skin.post: the k-d tree agrees with brute force, ties going to the lowest index") {
  Generator g(3);
  auto pts_t = uniform({5000, 3}, -0.5, 0.5, g), q_t = uniform({3000, 3}, -0.6, 0.6, g);
  std::vector<rig::Vec3> pts = rig::tensor_points(pts_t), qs = rig::tensor_points(q_t);
  // Exact duplicates and queries sitting on points, so ties and zero distances are exercised.
  for (int i = 0; i < 50; ++i) pts[size_t(4000 + i)] = pts[size_t(10 * i)];
  for (int i = 0; i < 100; ++i) qs[size_t(i)] = pts[size_t(37 * i)];
  rig::PointKdTree tree(pts);
  auto a = tree.nearest(qs);
  auto b = rig::nearest_points_naive(pts, qs);
  CHECK(a == b);
  CHECK(a[0] == 0);  // pts[0] == pts[4000]: the lower index
  // A grid: every query halfway between two points along x ties exactly.
  std::vector<rig::Vec3> grid;
  for (int x = 0; x < 10; ++x)
    for (int y = 0; y < 10; ++y)
      for (int z = 0; z < 10; ++z) grid.push_back({float(x), float(y), float(z)});
  std::vector<rig::Vec3> mid;
  for (int x = 0; x < 9; ++x) mid.push_back({x + 0.5f, 3.0f, 4.0f});
  auto t = rig::PointKdTree(grid).nearest(mid);
  CHECK(t == rig::nearest_points_naive(grid, mid));
  for (int x = 0; x < 9; ++x) CHECK(t[size_t(x)] == x * 100 + 34);
  CHECK_THROWS_WITH(rig::PointKdTree(std::vector<rig::Vec3>{}), Catch::Contains("points: got 0"));
}

// -------------------------------------------------------------- filters against hand-computed values

TEST_CASE("skin.post: post_filter averages the higher-index ring only and keeps rows without one") {
  // Path 0-1-2-3 plus 0-2; edges stored sorted (small, large).
  rig::SkinWeights w;
  w.num_vertices = 4;
  w.num_joints = 2;
  w.w = {1, 0, 0, 1, 0.5f, 0.5f, 0.2f, 0.8f};
  std::vector<std::array<int64_t, 2>> e{{0, 1}, {1, 2}, {2, 3}, {0, 2}};
  auto f = rig::post_filter(w, e, 1);
  // v0 sees {1, 2}, v1 sees {2}, v2 sees {3}, v3 sees nothing (keeps its row).
  std::vector<float> want{0.25f, 0.75f, 0.5f, 0.5f, 0.2f, 0.8f, 0.2f, 0.8f};
  for (size_t i = 0; i < want.size(); ++i) CHECK(f.w[i] == Approx(want[i]).margin(1e-7));
  // Two rings: v0 sees {1, 2} then {3}; v1 sees {2} then {3}.
  auto f2 = rig::post_filter(w, e, 2);
  CHECK(f2.w[0] == Approx((0 + 0.5 + 0.2) / 3).margin(1e-7));
  CHECK(f2.w[2] == Approx((0.5 + 0.2) / 2).margin(1e-7));
  CHECK(f2.w[6] == Approx(0.2).margin(1e-7));
  CHECK_THROWS_WITH(rig::post_filter(w, {{0, 4}}, 1), Catch::Contains("edge (0, 4)"));
}

TEST_CASE("skin.post: threshold at a fraction of the row max, then renormalise") {
  rig::SkinWeights w;
  w.num_vertices = 2;
  w.num_joints = 4;
  w.w = {0.5f, 0.2f, 0.175f, 0.125f, 0.1f, 0.1f, 0.1f, 0.7f};
  auto g = w;
  rig::threshold_and_renormalize(g, 0.35f);
  // Row 0: the cut is 0.5 * float32(0.35); whether 0.175 survives is float32's call, as in numpy.
  const float s0 = 0.5f + 0.2f + (0.175f < 0.5f * 0.35f ? 0.0f : 0.175f);
  CHECK(g.w[0] == Approx(0.5f / s0).margin(1e-7));
  CHECK(g.w[3] == 0.0f);
  CHECK(g.w[4] == 0.0f);
  CHECK(g.w[7] == 1.0f);
  auto e = w;
  rig::threshold_and_renormalize(e, 0.15f, 1e-10f);
  CHECK(e.w[3] == Approx(0.125f).margin(1e-7));
  CHECK(e.w[4] == 0.0f);  // 0.1 < 0.15 * 0.7
  CHECK(e.w[7] == Approx(1.0).margin(1e-7));
  // The eval options also drop weights below 1e-3 before filtering.
  auto o = rig::SkinPostOptions::evaluate();
  CHECK(o.threshold == 0.15f);
  CHECK(o.small_cut == 1e-3f);
  CHECK_FALSE(o.post_filter);
  CHECK(rig::SkinPostOptions::generate().post_filter);
}

TEST_CASE("skin.post: skin txt keeps the rig lines, skips tiny weights and renormalises again") {
  std::string rig = "joints a 0 0 0\njoints b 1 0 0\n\nroot a\nhier a b\nskin 0 a 1.0\n";
  rig::SkinWeights w;
  w.num_vertices = 2;
  w.num_joints = 2;
  w.w = {0.25f, 0.75f, 2.0f, 1e-6f};
  std::string txt = rig::format_skin_txt(rig, w);
  CHECK(txt == "joints a 0 0 0\njoints b 1 0 0\nroot a\nhier a b\nskin 0 a 0.250000 b 0.750000 \nskin 1 a 1.000000 \n");
}

// -------------------------------------------------------------- golden: skinning_tiny

TEST_CASE("skin.post: nearest-neighbour transfer and filters equal the reference (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Fixture f;
  Tensor weights = f.ex.at("skin_weights"), query = f.in.at("query_points_normal"), verts = f.in.at("vertices");
  Tensor valid = f.in.at("valid_joints_mask");
  auto edges = rig::edges_from_tensor(f.in.at("edges"));

  rig::SkinPostResult r = rig::postprocess_skin(weights, query, verts, valid, edges, rig::SkinPostOptions::generate(true));
  CHECK(r.nn_index == f.ex.at("post_nn_index").to_vector<int64_t>());
  CHECK_CLOSE("post_vertex_weights_raw", as_tensor(r.raw), f.ex.at("post_vertex_weights_raw"), 0.0);
  CHECK_CLOSE("post_vertex_weights_post_filter", as_tensor(r.filtered), f.ex.at("post_vertex_weights_post_filter"), 1e-6);
  CHECK_CLOSE("post_post_filter_npy", as_tensor(r.weights), f.ex.at("post_post_filter_npy"), 1e-6);

  rig::SkinPostResult n = rig::postprocess_skin(weights, query, verts, valid, edges, rig::SkinPostOptions::generate(false));
  CHECK_CLOSE("post_no_filter_npy", as_tensor(n.weights), f.ex.at("post_no_filter_npy"), 1e-6);
  // The filter matters on this mesh, so the two expectations really tell the paths apart.
  CHECK(max_abs_diff(f.ex.at("post_post_filter_npy"), f.ex.at("post_no_filter_npy")) > 1e-2);

  // Our sorted edge order gives the same filter up to float32 summation order.
  auto sorted = edges;
  std::sort(sorted.begin(), sorted.end());
  CHECK_CLOSE("post_filter, sorted edges", as_tensor(rig::post_filter(r.raw, sorted, 1)),
              f.ex.at("post_vertex_weights_post_filter"), 1e-6);
}

TEST_CASE("skin.post: skin txt files equal the reference's (skinning_tiny)") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  Fixture f;
  std::string rig = read_text(fixture_path("input_rig.txt"));
  check_same_skin_txt(rig::format_skin_txt(rig, as_weights(f.ex.at("post_post_filter_npy"))),
                      read_text(fixture_path("expected_skin_post_filter.txt")));
  check_same_skin_txt(rig::format_skin_txt(rig, as_weights(f.ex.at("post_no_filter_npy"))),
                      read_text(fixture_path("expected_skin_no_filter.txt")));
  // And from our own post-processing, end to end from the network's weights.
  auto r = rig::postprocess_skin(f.ex.at("skin_weights"), f.in.at("query_points_normal"), f.in.at("vertices"),
                                 f.in.at("valid_joints_mask"), rig::edges_from_tensor(f.in.at("edges")));
  check_same_skin_txt(rig::format_skin_txt(rig, r.weights), read_text(fixture_path("expected_skin_post_filter.txt")));
}

TEST_CASE("skin.post: evaluate()'s filtering equals the reference's saved predictions (metrics)") {
  REQUIRE_SHARED_OR_SKIP("fixtures/metrics");
  TensorMap in = io::read_safetensors(test::shared_dir() + "/fixtures/metrics/inputs.safetensors").tensors;
  TensorMap ex = io::read_safetensors(test::shared_dir() + "/fixtures/metrics/expected.safetensors").tensors;
  for (auto [mode, thre] : {std::pair<std::string, float>{"xl", 0.15f}, {"modelres", 0.35f}})
    for (int k = 0; k < 2; ++k) {
      std::string s = "skin_sample" + std::to_string(k) + "_";
      INFO(mode << " sample " << k);
      // Sample points are the vertices, so the transfer is the identity.
      Tensor verts = in.at(s + "vertices");
      rig::SkinPostResult r = rig::postprocess_skin(in.at(s + "pred_70"), verts, verts, in.at(s + "valid_mask"), {},
                                                    rig::SkinPostOptions::evaluate(thre));
      std::vector<int64_t> identity(size_t(verts.size(0)));
      for (size_t i = 0; i < identity.size(); ++i) identity[i] = int64_t(i);
      CHECK(r.nn_index == identity);
      // Keep the rows whose ground truth sums to 1 (the reference drops the others).
      rig::SkinWeights gt = rig::gather_vertex_weights(in.at(s + "gt_70"), identity, in.at(s + "valid_mask"));
      std::vector<float> kept;
      int64_t rows = 0;
      for (int64_t v = 0; v < gt.num_vertices; ++v) {
        double sum = 0;
        for (int32_t j = 0; j < gt.num_joints; ++j) sum += gt.at(v, j);
        if (std::abs(sum - 1) >= 1e-2) continue;
        ++rows;
        for (int32_t j = 0; j < gt.num_joints; ++j) kept.push_back(r.weights.at(v, j));
      }
      CHECK_CLOSE("pred_filtered", from_vector<float>(kept, {rows, r.weights.num_joints}),
                  ex.at("skin_" + mode + "_sample" + std::to_string(k) + "_pred_filtered"), 1e-6);
    }
}
