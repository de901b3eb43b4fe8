#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include "core/pup.h"
#include "fixtures.h"
#include "io/safetensors.h"
#include "rig/skeleton_decode.h"
#include "rig/skeleton_tokens.h"

using namespace pup;
using namespace pup::rig;

namespace {

const char* kFixture = "fixtures/skeleton_tiny";
constexpr int64_t kGenerateLength = 406;  // the tiny model's max_length - cond_length

std::string fixture_path(const std::string& f) { return test::shared_dir() + "/" + kFixture + "/" + f; }

std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  REQUIRE(in.good());
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

const io::SafetensorsFile& expected() {
  static io::SafetensorsFile f = io::read_safetensors(fixture_path("expected.safetensors"));
  return f;
}
const io::SafetensorsFile& inputs() {
  static io::SafetensorsFile f = io::read_safetensors(fixture_path("inputs.safetensors"));
  return f;
}
const Tensor& ex(const std::string& name) {
  auto it = expected().tensors.find(name);
  INFO(name);
  REQUIRE(it != expected().tensors.end());
  return it->second;
}

std::vector<int64_t> ints(const Tensor& t) { return t.to_vector<int64_t>(); }

std::vector<Vec3> rows3(const Tensor& t) {
  auto v = t.to_vector<float>();
  std::vector<Vec3> r(v.size() / 3);
  for (size_t i = 0; i < r.size(); ++i) r[i] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
  return r;
}

std::vector<Bone> bone_pairs(const Tensor& t) {
  auto v = ints(t);
  std::vector<Bone> b(v.size() / 2);
  for (size_t i = 0; i < b.size(); ++i) b[i] = {int32_t(v[2 * i]), int32_t(v[2 * i + 1])};
  return b;
}

JointFrame frame_a() {
  auto p = inputs().tensors.at("transform_params").to_vector<float>();
  REQUIRE(p.size() == 8);
  std::array<float, 8> a{};
  std::copy(p.begin(), p.end(), a.begin());
  return JointFrame::from_params(a);
}

double max_abs(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  REQUIRE(a.size() == b.size());
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i)
    for (int c = 0; c < 3; ++c) m = std::max(m, std::abs(double(a[i][size_t(c)]) - double(b[i][size_t(c)])));
  return m;
}

std::vector<Vec3> flatten(const BoneCoords& b) {
  std::vector<Vec3> r;
  for (const auto& x : b) {
    r.push_back(x[0]);
    r.push_back(x[1]);
  }
  return r;
}

std::vector<int64_t> filtered(const std::vector<int64_t>& v) {
  std::vector<int64_t> r;
  for (int64_t x : v)
    if (x != -1) r.push_back(x);
  return r;
}

nlohmann::json fixture_config() { return nlohmann::json::parse(slurp(fixture_path("config.json"))); }

// A reference-valid generate() output built at random: joint groups with parents anywhere in
// [0, J] (forward references and self references included), specials sprinkled in, an arbitrary
// first token, and either an <eos> or a full buffer. Validity is decided by postprocess_tokens.
std::vector<int64_t> random_sequence(std::mt19937& rng, TokenLayout layout, int64_t N) {
  const int64_t G = tokens_per_group(layout);
  std::uniform_int_distribution<int64_t> coin(0, 99), bin(0, 127);
  std::vector<int64_t> ids;
  ids.push_back(coin(rng) < 80 ? kTokenBos : 3 + bin(rng));
  const int64_t max_groups = (N - 2) / G;
  const int64_t groups = 1 + coin(rng) % std::max<int64_t>(1, std::min<int64_t>(max_groups, 12));
  const bool narrow_bins = coin(rng) < 50;  // repeated coordinates: degenerate bones and merges
  for (int64_t g = 0; g < groups && int64_t(ids.size()) < N; ++g) {
    for (int64_t s = 0; s < G && int64_t(ids.size()) < N; ++s) {
      if (coin(rng) < 3 && int64_t(ids.size()) < N - 1) ids.push_back(coin(rng) < 50 ? kTokenBos : kTokenPad);
      int64_t v;
      if (layout == TokenLayout::Joint && s == 3) v = coin(rng) < 15 ? 0 : coin(rng) % (groups + 1);
      else v = narrow_bins ? 60 + bin(rng) % 3 : bin(rng);
      ids.push_back(3 + v);
    }
  }
  if (int64_t(ids.size()) < N && coin(rng) < 85) ids.push_back(kTokenEos);
  return ids;
}

}  // namespace

TEST_CASE("skeleton.tokens: vocabulary, coordinate bins and the output buffer") {
  CHECK(tokens_per_group(TokenLayout::Joint) == 4);
  CHECK(tokens_per_group(TokenLayout::Bone) == 6);
  CHECK(is_special_token(0));
  CHECK(is_special_token(2));
  CHECK_FALSE(is_special_token(3));
  CHECK(coord_from_value(0) == -0.5f);
  CHECK(coord_from_value(64) == 0.0f);
  CHECK(coord_from_value(127) == 0.4921875f);
  CHECK(coord_from_value(1) == -0.4921875f);
  for (int64_t v = 0; v < 128; ++v) {
    float c = coord_from_value(v);
    CHECK(value_from_coord(c) == v);
    CHECK(f16_to_f32(f32_to_f16(c)) == c);
  }
  CHECK(value_from_coord(-3.0f) == 0);
  CHECK(value_from_coord(0.7f) == 127);
  CHECK_THROWS_WITH(coord_from_value(128), Catch::Contains("[coord_from_value]") && Catch::Contains("128"));

  // Full buffer: the last generated slot is dropped; shorter: it is kept and eos fills the rest.
  std::vector<int64_t> full = {0, 3, 4, 5, 6, 7};
  CHECK(output_values(full, 6) == std::vector<int64_t>{0, 1, 2, 3});
  CHECK(output_values({0, 3, 4, 1}, 6) == std::vector<int64_t>{0, 1, -1, -1});
  CHECK(output_values({9, 2, 3, 0, 4}, 7) == std::vector<int64_t>{-1, 0, -1, 1, -1});
  CHECK_THROWS_WITH(output_values(full, 5), Catch::Contains("at most generate_length = 5"));
}

TEST_CASE("skeleton.tokens: CPython set order picks the joint-token root") {
  // list(set(a) - set(b))[0] as CPython 3.11 gives it (same table algorithm as the pinned 3.10);
  // both of its code paths (copy-and-discard for a small `b`, fresh set otherwise) appear.
  struct Case {
    std::vector<int64_t> a, b;
    int64_t first;
  };
  const std::vector<Case> cases = {
      {{119, 115, 130, 48, 47, 131, 121, 47, 24, 114, 77, 36, 23, 137, 10, 101, 115, 40, 3, 135, 16, 15, 9, 48, 61, 7,
        118, 83, 112, 50, 132, 59, 75, 127, 1, 21, 117},
       {104, 141, 21, 65},
       1},
      {{35, 12, 24, 30, 38, 5, 26, 3, 6, 6, 2, 32}, {15, 25, 16, 26, 38, 31, 18, 33}, 32},
      {{8, 14, 30, 35, 39, 39}, {}, 35},
      {{26, 2, 8, 34, 52, 57, 31, 7, 5, 22, 36, 47, 67, 73, 16}, {46, 17}, 2},
      {{133, 149, 35, 8, 4, 121, 91, 79, 8, 5, 19, 123, 17, 79, 81, 34, 18, 19, 115, 139, 94, 11, 33}, {90, 21}, 4},
      {{106, 7, 127, 146, 3, 97}, {149, 3, 18, 20, 23, 29, 65, 106, 84, 99, 148, 117}, 97},
      {{138, 21, 132, 131, 7, 79, 22, 123, 5, 58, 28, 127, 124, 65, 2, 94, 77, 36, 51, 132, 43, 87, 113, 127, 61, 83,
        103, 64, 50, 110, 51},
       {98, 56, 149},
       64},
      {{6, 7, 12, 2, 9, 10, 8, 0, 11}, {2, 1, 14, 10, 13, 8, 15, 0, 6, 2, 13, 1, 5, 10, 4, 15}, 9},
      {{132, 102, 139, 205},
       {31, 125, 23, 176, 42, 16, 137, 117, 105, 204, 103, 68, 63, 121, 126, 32, 86, 111},
       139},
      {{184, 171, 186, 106, 43, 157, 199, 148, 132, 170, 107, 77, 159, 141, 198, 163, 69, 184, 7, 50, 40},
       {112, 159, 166, 46, 56, 194, 175, 46, 161, 183, 10, 120, 57, 42, 13, 34, 28, 81},
       132},
      {{9, 1}, {}, 9},
      {{3}, {3}, -1},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    INFO("case " << i);
    CHECK(python_set_difference_first(cases[i].a, cases[i].b) == cases[i].first);
  }
}

TEST_CASE("skeleton.tokens: the seven hand-crafted token cases follow the reference") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  const auto cfg = fixture_config();
  const JointFrame frame = frame_a();
  for (const auto& [name, info] : cfg["cases"].items()) {
    INFO("case " << name);
    const std::string p = "case_" + name + "_";
    std::vector<int64_t> ids = ints(ex(p + "results_ids"));
    std::vector<int64_t> vals = output_values(ids, kGenerateLength);
    CHECK(vals.size() == size_t(kGenerateLength - 2));
    CHECK(filtered(vals) == ints(ex(p + "values")));
    const bool valid = info["valid"].get<bool>();
    CHECK(ex(p + "valid").item() == (valid ? 1 : 0));
    Detokenized d = detokenize(vals, TokenLayout::Joint);
    SkeletonPostprocess pp = postprocess_tokens(ids, PostprocessOptions{.frame = frame});
    CHECK(pp.valid == valid);
    if (!valid) {
      CHECK_FALSE(d.valid);
      CHECK_FALSE(pp.reason.empty());
      continue;
    }
    REQUIRE(d.valid);
    // Coordinates sit on the 1/128 grid and in float16: every stage is exact.
    CHECK(max_abs(flatten(d.bones), rows3(ex(p + "bone_coords"))) == 0);
    CHECK(max_abs(flatten(pp.bone_coords), rows3(ex(p + "bone_coords"))) == 0);
    CHECK(max_abs(pp.unique.joints, rows3(ex(p + "unique_joints"))) == 0);
    CHECK(pp.unique.bones == bone_pairs(ex(p + "unique_bones")));
    CHECK(max_abs(pp.merged.joints, rows3(ex(p + "merged_joints"))) == 0);
    CHECK(pp.merged.bones == bone_pairs(ex(p + "merged_bones")));
    CHECK(max_abs(pp.denorm_joints, rows3(ex(p + "denorm_joints"))) == 0);
    CHECK(pp.hierarchy.root == info["root_index"].get<int32_t>());
    CHECK(pp.rig_txt == slurp(fixture_path(info["rig_txt"].get<std::string>())));
    validate(pp.skeleton, "case skeleton");
    CHECK(pp.skeleton.num_joints() == int32_t(pp.merged.joints.size()));
  }
}

TEST_CASE("skeleton.tokens: the greedy runs post-process to the reference rig") {
  REQUIRE_SHARED_OR_SKIP(kFixture);
  const auto cfg = fixture_config();
  // Run A fills the whole buffer (its last token is dropped) and stays valid.
  std::vector<int64_t> ids = ints(ex("greedy_tokens"));
  REQUIRE(ids.size() == size_t(kGenerateLength));
  CHECK(output_values(ids, kGenerateLength) == ints(ex("detok_values")));
  SkeletonPostprocess pp = postprocess_tokens(ids, PostprocessOptions{.frame = frame_a()});
  REQUIRE(pp.valid);
  CHECK(ex("generate_valid").item() == 1);
  CHECK(max_abs(flatten(pp.bone_coords), rows3(ex("gen_bone_coords"))) == 0);
  CHECK(max_abs(pp.unique.joints, rows3(ex("gen_unique_joints"))) == 0);
  CHECK(pp.unique.bones == bone_pairs(ex("gen_unique_bones")));
  CHECK(max_abs(pp.merged.joints, rows3(ex("gen_merged_joints"))) == 0);
  CHECK(pp.merged.bones == bone_pairs(ex("gen_merged_bones")));
  CHECK(pp.merged.joints.size() == 42);
  CHECK(pp.merged.bones.size() == 47);
  CHECK(max_abs(pp.denorm_joints, rows3(ex("gen_denorm_joints"))) == 0);
  CHECK(pp.hierarchy.root == cfg["greedy_runs"]["A_"]["root_index"].get<int32_t>());
  CHECK(pp.rig_txt == slurp(fixture_path("expected_rig_generated.txt")));
  validate(pp.skeleton, "generated skeleton");

  // Run B ends with <eos> after a value count that is not a multiple of 4: None.
  std::vector<int64_t> b = ints(ex("B_greedy_tokens"));
  CHECK(output_values(b, kGenerateLength) == ints(ex("B_detok_values")));
  SkeletonPostprocess pb = postprocess_tokens(b, {});
  CHECK_FALSE(pb.valid);
  CHECK_THAT(pb.reason, Catch::Contains("not a multiple of 4"));
  CHECK(ex("B_generate_valid").item() == 0);
}

TEST_CASE("skeleton.tokens: duplicate merge and connectivity repair") {
  auto c = [](int64_t x, int64_t y, int64_t z) { return Vec3{coord_from_value(x), coord_from_value(y), coord_from_value(z)}; };
  SECTION("joints closer than the tolerance merge into the first, bones follow") {
    JointGraph g;
    g.joints = {c(10, 10, 10), {c(10, 10, 10)[0] + 0.001f, c(10, 10, 10)[1], c(10, 10, 10)[2]}, c(40, 10, 10),
                c(90, 90, 90)};
    g.bones = {{1, 2}, {0, 2}, {2, 0}};
    JointGraph m = merge_duplicate_joints(g);
    // 1 -> 0 makes (1,2) a copy of (0,2); joint 3 is in no bone and disappears.
    REQUIRE(m.joints.size() == 2);
    CHECK(m.joints[0] == g.joints[0]);
    CHECK(m.bones == std::vector<Bone>{{0, 1}, {1, 0}});
    CHECK(m.root == -1);
    g.root = 1;  // root-aware: the root represents its group
    JointGraph r = merge_duplicate_joints(g);
    CHECK(r.joints[0] == g.joints[1]);
    CHECK(r.root == 0);
  }
  SECTION("components closer than 8 x tolerance merge, farther ones are bridged") {
    JointGraph g;
    g.joints = {c(0, 0, 0), c(10, 0, 0), c(12, 0, 0), c(20, 0, 0), c(100, 0, 0), c(110, 0, 0)};
    g.bones = {{0, 1}, {2, 3}, {4, 5}};
    // 1 and 2 are 2/128 = 0.0156 apart: joint 2 merges into 1; then {0,1,3} and {4,5} are bridged
    // at their closest pair (old 3 -> old 4).
    JointGraph m = ensure_connectivity(g, 0.02, 6);
    REQUIRE(m.joints.size() == 5);
    CHECK(m.bones == std::vector<Bone>{{0, 1}, {1, 2}, {3, 4}, {2, 3}});
  }
  SECTION("ties go to the first pair in component and BFS order") {
    JointGraph g;
    g.joints = {c(0, 0, 0), c(50, 0, 0), c(25, 0, 0)};
    // Three singletons; 0-2 and 2-1 are both 25 bins apart, 0-1 is farther: (0, 2) wins, then 1
    // joins the component {0, 2} at 2.
    JointGraph m = ensure_connectivity(g, 0.02, 3);
    CHECK(m.bones == std::vector<Bone>{{0, 2}, {2, 1}});
  }
}

TEST_CASE("skeleton.tokens: hierarchies, RigNet text and the Skeleton") {
  std::vector<Bone> bones = {{1, 0}, {1, 2}, {2, 3}, {4, 3}};
  RigHierarchy j = hierarchy_joint_token(bones, 5);
  CHECK(j.root == 1);  // set(1, 1, 2, 4) - set(0, 2, 3, 3) iterates 1 first
  CHECK(j.hier == std::vector<Bone>{{1, 0}, {1, 2}, {2, 3}});
  CHECK(j.parents == std::vector<int32_t>{1, -1, 1, 2, -1});
  RigHierarchy h = hierarchy_from_bones(bones, 5, 2);
  CHECK(h.root == 2);  // the root keeps its place in the map but loses its parent
  CHECK(h.hier == std::vector<Bone>{{1, 0}, {2, 3}});
  std::vector<Vec3> joints = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {3, 0, 0}, {4, 0, 0}};
  RigHierarchy s = hierarchy_spatial(joints, bones, {2.9, 0.2, 0});
  CHECK(s.root == 3);
  CHECK(s.hier == std::vector<Bone>{{3, 2}, {3, 4}, {2, 1}, {1, 0}});
  std::string txt = format_rignet_txt({{0.5f, -1.25f, 2}}, RigHierarchy{0, {-1}, {}});
  CHECK(txt == "joints joint0 0.50000000 -1.25000000 2.00000000\nroot joint0\n");
  // Joint 4 hangs off nothing in the joint-token map: the Skeleton attaches it along its bone.
  Skeleton sk = to_skeleton(joints, j, bones);
  validate(sk, "tree");
  CHECK(sk.num_joints() == 5);
  CHECK(sk.names[0] == "joint1");
  auto at = [&](const std::string& n) {
    return int32_t(std::find(sk.names.begin(), sk.names.end(), n) - sk.names.begin());
  };
  CHECK(sk.parents[size_t(at("joint4"))] == at("joint3"));
  CHECK(sk.parents[size_t(at("joint0"))] == at("joint1"));
}

TEST_CASE("skeleton.tokens: bone tokens with hierarchical and spatial roots") {
  // Bones (parent xyz, child xyz): a chain 64 -> 70 -> 80 on x, then a branch off 70.
  auto v = [](int64_t x) { return 3 + x; };
  std::vector<int64_t> ids = {0, v(70), v(64), v(64), v(80), v(64), v(64), v(64), v(64), v(64), v(70), v(64), v(64),
                              v(70), v(64), v(64), v(70), v(90), v(64), 1};
  PostprocessOptions o;
  o.layout = TokenLayout::Bone;
  o.root = RootRule::Hierarchical;
  o.generate_length = 602;
  SkeletonPostprocess h = postprocess_tokens(ids, o);
  REQUIRE(h.valid);
  // Sorted joints: x=64 (0), x=70 (1), x=70 y=90 (2), x=80 (3); the first bone 70 -> 80 gives the root.
  REQUIRE(h.unique.joints.size() == 4);
  CHECK(h.unique.bones == std::vector<Bone>{{1, 3}, {0, 1}, {1, 2}});
  CHECK(h.hierarchy.root == 1);
  CHECK(h.hierarchy.hier == std::vector<Bone>{{1, 3}, {1, 2}});
  o.root = RootRule::Spatial;
  o.mesh_centroid = {0.0, 0.0, 0.0};  // nearest joint: x = 64 -> 0.0
  SkeletonPostprocess s = postprocess_tokens(ids, o);
  REQUIRE(s.valid);
  CHECK(s.hierarchy.root == 0);
  CHECK(s.hierarchy.hier == std::vector<Bone>{{0, 1}, {1, 3}, {1, 2}});
  // 6-token groups: a count that is not a multiple of 6 fails.
  ids.insert(ids.end() - 1, v(3));
  CHECK_FALSE(postprocess_tokens(ids, o).valid);
}

TEST_CASE("skeleton.tokens: the constraint never masks a valid sequence and never gets stuck") {
  std::mt19937 rng(1234);
  SECTION("every token of a reference-valid sequence is allowed, invalid ones are caught") {
    int valid_seen = 0, invalid_seen = 0;
    for (int trial = 0; trial < 400; ++trial) {
      const TokenLayout layout = trial % 3 == 2 ? TokenLayout::Bone : TokenLayout::Joint;
      const int64_t N = trial % 2 ? 40 : 24;
      std::vector<int64_t> ids = random_sequence(rng, layout, N);
      PostprocessOptions o;
      o.layout = layout;
      o.root = layout == TokenLayout::Joint ? RootRule::JointToken : RootRule::Hierarchical;
      o.generate_length = N;
      const bool valid = postprocess_tokens(ids, o).valid;
      TokenConstraint tc(layout, N);
      bool all_allowed = true;
      for (int64_t id : ids) {
        if (!tc.allows(id)) {
          all_allowed = false;
          break;
        }
        tc.push(id);
      }
      // Without <eos> and a free buffer the reference keeps going; the constraint can only be
      // judged on finished sequences.
      const bool finished = ids.back() == kTokenEos || int64_t(ids.size()) == N;
      INFO("trial " << trial);
      if (valid) {
        ++valid_seen;
        CHECK(all_allowed);
      } else if (finished) {
        ++invalid_seen;
        CHECK_FALSE(all_allowed);
      }
    }
    CHECK(valid_seen > 50);
    CHECK(invalid_seen > 50);
  }
  SECTION("random choices among the allowed tokens always end in a valid skeleton") {
    for (int trial = 0; trial < 300; ++trial) {
      const TokenLayout layout = trial % 4 == 3 ? TokenLayout::Bone : TokenLayout::Joint;
      const int64_t N = trial == 0 ? kGenerateLength : 10 + trial % 50;
      TokenConstraint tc(layout, N);
      std::vector<uint8_t> mask;
      std::vector<int64_t> ids;
      // Preference for eos / specials / small parents now and then, to walk the edges.
      std::uniform_int_distribution<int> pick(0, 130), style(0, 9);
      while (tc.steps() < N) {
        tc.allowed(mask);
        std::vector<int64_t> ok;
        for (int64_t id = 0; id < 131; ++id)
          if (mask[size_t(id)]) ok.push_back(id);
        INFO("trial " << trial << " step " << tc.steps());
        REQUIRE(!ok.empty());
        int64_t id = ok[size_t(pick(rng)) % ok.size()];
        if (style(rng) == 0 && mask[kTokenEos]) id = kTokenEos;
        tc.push(id);
        ids.push_back(id);
        if (id == kTokenEos) break;
      }
      PostprocessOptions o;
      o.layout = layout;
      o.root = layout == TokenLayout::Joint ? RootRule::JointToken : RootRule::Hierarchical;
      o.generate_length = N;
      SkeletonPostprocess pp = postprocess_tokens(ids, o);
      INFO("trial " << trial << ": " << pp.reason);
      CHECK(pp.valid);
    }
  }
  SECTION("fixture sequences") {
    REQUIRE_SHARED_OR_SKIP(kFixture);
    auto allowed_all = [](const std::vector<int64_t>& ids) {
      TokenConstraint tc(TokenLayout::Joint, kGenerateLength);
      for (int64_t id : ids) {
        if (!tc.allows(id)) return false;
        tc.push(id);
      }
      return true;
    };
    CHECK(allowed_all(ints(ex("greedy_tokens"))));
    CHECK_FALSE(allowed_all(ints(ex("B_greedy_tokens"))));
    for (const char* c : {"A_valid_merge_connect", "E_first_not_bos", "F_specials_inside", "G_no_eos_last_dropped"})
      CHECK(allowed_all(ints(ex(std::string("case_") + c + "_results_ids"))));
    for (const char* c : {"B_invalid_parent", "C_bad_length", "D_no_bones"})
      CHECK_FALSE(allowed_all(ints(ex(std::string("case_") + c + "_results_ids"))));
  }
  SECTION("edges") {
    TokenConstraint tc(TokenLayout::Joint, 12);
    CHECK_FALSE(tc.allows(kTokenEos));  // nothing yet
    tc.push(kTokenBos);
    CHECK_FALSE(tc.allows(kTokenEos));
    CHECK_THROWS_WITH(tc.push(kTokenEos), Catch::Contains("not allowed"));
    // 12 slots leave 10 for values: two joints (8 values) still fit after two pads, not after three.
    tc.push(kTokenPad);
    tc.push(kTokenPad);
    CHECK_FALSE(tc.allows(kTokenPad));
    CHECK(tc.min_cost() == 8);
    CHECK_THROWS_WITH(TokenConstraint(TokenLayout::Joint, 9), Catch::Contains("cannot hold one bone"));
  }
}
