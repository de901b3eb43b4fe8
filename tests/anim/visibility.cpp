// Frame-0 ray-cast visibility against the clips' ground truth (three.js frame-0 meshes, counted
// there with a two-sided Moller-Trumbore of their own), plus small hand-built scenes.
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <fstream>
#include <iterator>
#include <string>

#include "anim/visibility.h"
#include "core/pup.h"
#include "fixtures.h"
#include "io/camera_json.h"

using namespace pup;
using namespace pup::anim;

namespace {

// Two parallel unit squares facing the front camera (+Z), at z = 0.2 and z = -0.2.
std::pair<Tensor, Tensor> two_sheets() {
  std::vector<float> v{-0.5f, -0.5f, 0.2f,  0.5f, -0.5f, 0.2f,  0.5f, 0.5f, 0.2f,  -0.5f, 0.5f, 0.2f,
                       -0.5f, -0.5f, -0.2f, 0.5f, -0.5f, -0.2f, 0.5f, 0.5f, -0.2f, -0.5f, 0.5f, -0.2f};
  std::vector<int64_t> f{0, 1, 2, 0, 2, 3, 4, 5, 6, 4, 6, 7};
  return {from_vector<float>(v, {8, 3}), from_vector<int64_t>(f, {4, 3})};
}

// "1101": visibilities as a string (also sidesteps a GCC -O3 -march=native miscompile of short
// vector literals in this file that made the comparisons fail with correct values).
std::string bits(const Tensor& t) {
  std::string s;
  for (double x : t.to_vector<double>()) s += x > 0.5 ? '1' : '0';
  return s;
}

}  // namespace

TEST_CASE("anim.visibility: hand-built sheets") {
  auto [v, f] = two_sheets();
  Camera cam = named_view("front", 64);
  // In front of both, between them, behind both; the middle one sits off the shared diagonal.
  Tensor pts = from_vector<float>({0.1f, 0.2f, 0.5f, 0.1f, 0.2f, 0.f, 0.1f, 0.2f, -0.5f, 0.9f, 0.f, -0.5f}, {4, 3});
  auto h = ray_hit_counts(v, f, cam, pts);
  CHECK(h == std::vector<int32_t>{0, 1, 2, 0});
  // A ray through the diagonal of the front sheet crosses both of its triangles.
  auto hd = ray_hit_counts(v, f, cam, from_vector<float>({0.f, 0.f, 0.f}, {1, 3}));
  CHECK(hd[0] == 2);
  CHECK(bits(joint_visibility(v, f, cam, pts, 1)) == "1101");
  // Back-sheet vertices are hidden by the front sheet; front-sheet ones are not hidden by their own.
  CHECK(bits(vertex_visibility(v, f, cam)) == "11110000");
  CHECK(bits(vertex_visibility(v, f, cam, from_vector<int64_t>({6, 1}, {2}))) == "01");
  // Seen from the back, the roles swap.
  CHECK(bits(vertex_visibility(v, f, named_view("back", 64))) == "00001111");
  CHECK_THROWS(vertex_visibility(v, f, cam, from_vector<int64_t>({8}, {1})));
}

TEST_CASE("anim.visibility: clip ground truth of frame 0") {
  REQUIRE_SHARED_OR_SKIP("clips/Fox_Walk");
  for (const char* name : {"Fox_Walk", "Fox_Run_right", "Whale_swim_right", "Penguin_amuse", "CesiumMan_walk",
                           "0AD_crow_flight", "RobotExpressive_Dance_clipstart"}) {
    INFO(name);
    const std::string dir = test::shared_dir() + "/clips/" + name;
    Camera cam = make_camera(io::read_camera_json(dir + "/camera.json"));
    auto gt = nlohmann::json::parse(std::ifstream(dir + "/gt.json"));
    std::ifstream fin(dir + "/gt.bin", std::ios::binary);
    std::vector<char> bin((std::istreambuf_iterator<char>(fin)), {});
    auto at = [&](const char* a) { return bin.data() + gt["arrays"][a]["offset"].get<size_t>(); };
    const int64_t J = gt["num_joints"], V = gt["num_vertices"], F = gt["num_faces"];
    const float* pv = reinterpret_cast<const float*>(at("vertices"));
    Tensor verts = from_vector<float>(std::vector<float>(pv, pv + V * 3), {V, 3});
    const float* pj = reinterpret_cast<const float*>(at("joint_positions"));
    Tensor joints = from_vector<float>(std::vector<float>(pj, pj + J * 3), {J, 3});
    const std::string fdt = gt["arrays"]["faces"]["dtype"];
    std::vector<int64_t> fv(size_t(F * 3));
    for (int64_t i = 0; i < F * 3; ++i)
      fv[size_t(i)] = fdt == "uint16" ? int64_t(reinterpret_cast<const uint16_t*>(at("faces"))[i])
                                      : int64_t(reinterpret_cast<const uint32_t*>(at("faces"))[i]);
    Tensor faces = from_vector<int64_t>(fv, {F, 3});

    auto hits = ray_hit_counts(verts, faces, cam, joints);
    auto vis = joint_visibility(verts, faces, cam, joints).to_vector<float>();
    int64_t hit_diff = 0, vis_diff = 0;
    for (int64_t j = 0; j < J; ++j) {
      if (hits[size_t(j)] != gt["joint_hits0"][size_t(j)].get<int32_t>()) {
        WARN(name << " joint " << j << ": " << hits[size_t(j)] << " hits, ground truth " << gt["joint_hits0"][size_t(j)]);
        ++hit_diff;
      }
      vis_diff += int(vis[size_t(j)]) != gt["joint_visible0"][size_t(j)].get<int32_t>();
    }
    // A ray through a shared edge counts both triangles here and sometimes one there (Fox_Walk's
    // joint 2: 2 against 1); one such joint per clip at most, and the visibility must agree.
    CHECK(hit_diff <= 1);
    CHECK(vis_diff == 0);

    auto vv = vertex_visibility(verts, faces, cam).to_vector<float>();
    const uint8_t* gv = reinterpret_cast<const uint8_t*>(at("vertex_visible0"));
    int64_t vdiff = 0, count = 0;
    for (int64_t i = 0; i < V; ++i) {
      vdiff += int(vv[size_t(i)]) != int(gv[i]);
      count += vv[size_t(i)] > 0.5f;
    }
    // Grazing rays through shared edges may go either way in float; a handful at most.
    CHECK(vdiff <= std::max<int64_t>(2, V / 500));
    CHECK(std::abs(count - gt["vertex_visible0_count"].get<int64_t>()) <= std::max<int64_t>(2, V / 500));
  }
}
