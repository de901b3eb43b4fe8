#include <catch2/catch.hpp>

#include <cmath>

#include "anim/kinematics.h"
#include "anim_test_util.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using namespace pup::anim;
using pup::test::rand64;
using V = std::vector<Tensor>;

namespace {

// The fixture's tree: root 2, and joint 1 below joint 0 although 0 < 1 < 2 in index order.
const std::vector<int32_t> kParents{2, 0, -1, 2, 3, 3};

Kinematics random_kinematics(uint64_t seed) {
  return make_kinematics(kParents, rand64({6, 3}, seed, -0.5, 0.5, false));
}

// Frame 0 fixed at the identity, the rest from raw parameters, all normalised (the reference's
// parameter assembly); params are w-first like the reference's tensors.
Tensor assemble_quats(const Tensor& params_wxyz) {
  Shape s = params_wxyz.shape();
  s[0] = 1;
  Tensor first = quat_identity(Shape(s.begin(), s.end() - 1), params_wxyz.dtype());
  return quat_normalize(concat({first, quat_from_wxyz(params_wxyz)}, 0), 1e-8);
}
Tensor assemble_trans(const Tensor& params) {
  Shape s = params.shape();
  s[0] = 1;
  return concat({zeros(s, params.dtype()), params}, 0);
}

}  // namespace

TEST_CASE("anim.kinematics: tree checks and rest pose") {
  Tensor j = from_vector<float>({0, 0, 0, 1, 0, 0, 1, 1, 0}, {3, 3});
  Kinematics k = make_kinematics({-1, 0, 1}, j);
  CHECK(k.order == std::vector<int32_t>{0, 1, 2});
  CHECK(rest_local_positions(k).to_vector<float>() == std::vector<float>{0, 0, 0, 1, 0, 0, 0, 1, 0});
  CHECK(bind_matrices_inv(k).at({2, 0, 3}) == -1);
  CHECK(bind_matrices_inv(k).at({2, 1, 3}) == -1);
  CHECK_THROWS_WITH(make_kinematics({-1, -1, 1}, j), Catch::Contains("root count"));
  CHECK_THROWS_WITH(make_kinematics({2, 0, 1}, j), Catch::Contains("no root"));
  CHECK_THROWS_WITH(make_kinematics({-1, 2, 1}, j), Catch::Contains("unreachable"));
  CHECK_THROWS_WITH(make_kinematics({-1, 0}, j), Catch::Contains("joints_rest shape"));
  Kinematics f = random_kinematics(1);
  CHECK(f.order == std::vector<int32_t>{2, 0, 3, 1, 4, 5});
  CHECK_THROWS_WITH(joint_transforms(f, zeros({2, 5, 4}), Tensor(), Tensor()),
                    Catch::Contains("local_quats shape: got [2, 5, 4], expected [T, 6, 4]"));
  // rig::Skeleton input (parents-first by construction).
  rig::Skeleton s;
  s.names = {"a", "b"};
  s.joints = {{0, 0, 0}, {0, 1, 0}};
  s.parents = {-1, 0};
  CHECK(rest_local_positions(make_kinematics(s)).to_vector<float>() == std::vector<float>{0, 0, 0, 0, 1, 0});
}

TEST_CASE("anim.kinematics: golden FK, transforms and LBS of animation_small") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  TensorMap in = test::load_fixture("animation_small", "inputs.safetensors");
  TensorMap ex = test::load_fixture("animation_small", "expected.safetensors");
  auto E = [&](const char* n) { return ex.at(n); };
  std::vector<int32_t> parents;
  for (int64_t p : in.at("parents").to_vector<int64_t>()) parents.push_back(int32_t(p));
  CHECK(parents == kParents);
  Kinematics k = make_kinematics(parents, in.at("joints_rest"));
  CHECK(k.root == in.at("root_index").item());
  CHECK_CLOSE("rest_local_positions", rest_local_positions(k), E("rest_local_positions"), 1e-6, 0);
  CHECK_CLOSE("bind_matrices_inv", bind_matrices_inv(k), E("bind_matrices_inv"), 1e-6, 0);

  Tensor q = assemble_quats(in.at("quats_param"));
  Tensor rq = reshape(assemble_quats(unsqueeze(in.at("root_quats_param"), 1)), {5, 4});
  Tensor rt = assemble_trans(in.at("root_trans_param"));
  CHECK_CLOSE("quats_normed", quat_to_wxyz(q), E("quats_normed"), 1e-6, 0);
  CHECK_CLOSE("root_quats_normed", quat_to_wxyz(rq), E("root_quats_normed"), 1e-6, 0);
  CHECK_CLOSE("root_trans_all", rt, E("root_trans_all"), 0, 0);

  auto [g, x] = forward_kinematics(k, q);
  CHECK_CLOSE("fk_global_quats", quat_to_wxyz(g), E("fk_global_quats"), 1e-5, 0);
  CHECK_CLOSE("fk_global_pos", x, E("fk_global_pos"), 1e-5, 0);
  CHECK_CLOSE("root_transforms", rigid_transforms(rq, rt), E("root_transforms"), 1e-5, 0);
  Tensor G = joint_transforms(k, q, rq, rt);
  CHECK_CLOSE("joint_transforms (fused)", G, E("joint_transforms"), 1e-5, 0);
  CHECK_CLOSE("joint_transforms (composite)", joint_transforms_composite(k, q, rq, rt),
              E("joint_transforms"), 1e-5, 0);
  CHECK_CLOSE("joint_positions", joint_positions(G), E("joint_positions"), 1e-5, 0);
  // Without the root transform the fused op is plain FK.
  Tensor G0 = joint_transforms(k, q, Tensor(), Tensor());
  CHECK_CLOSE("fk positions via fused", joint_positions(G0), E("fk_global_pos"), 1e-5, 0);

  Tensor binv = bind_matrices_inv(k);
  Tensor verts = in.at("vertices"), w = in.at("skin_weights");
  CHECK_CLOSE("lbs_vertices (fused)", linear_blend_skinning(G, binv, w, verts), E("lbs_vertices"), 1e-5, 0);
  CHECK_CLOSE("lbs_vertices (composite)", linear_blend_skinning_composite(G, binv, w, verts),
              E("lbs_vertices"), 1e-5, 0);
  // Frame 0 is the rest pose: LBS gives the rest mesh back.
  CHECK(test::max_abs_diff(select(linear_blend_skinning(G, binv, w, verts), 0, 0), verts) < 1e-6);
}

TEST_CASE("anim.kinematics: golden regularisers and their gradients") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  TensorMap in = test::load_fixture("animation_small", "inputs.safetensors");
  TensorMap ex = test::load_fixture("animation_small", "expected.safetensors");
  auto E = [&](const char* n) { return ex.at(n); };
  std::vector<int32_t> parents;
  for (int64_t p : in.at("parents").to_vector<int64_t>()) parents.push_back(int32_t(p));
  Kinematics k = make_kinematics(parents, in.at("joints_rest"));

  Tensor pq = in.at("quats_param").clone().requires_grad_();
  Tensor prq = in.at("root_quats_param").clone().requires_grad_();
  Tensor prt = in.at("root_trans_param").clone().requires_grad_();
  auto terms = [&] {
    Tensor q = assemble_quats(pq);
    Tensor rq = reshape(assemble_quats(unsqueeze(prq, 1)), {5, 4});
    return regularizers(k, q, rq, assemble_trans(prt));
  };
  Regularizers r = terms();
  const double rel = 1e-5;
  CHECK(r.rot_smooth.item() == Approx(E("loss_rot_smooth").item()).epsilon(rel));
  CHECK(r.rot_acc.item() == Approx(E("loss_rot_acc").item()).epsilon(rel));
  CHECK(r.coherence.item() == Approx(E("loss_coherence").item()).epsilon(rel));
  CHECK(r.root_pos.item() == Approx(E("loss_root_pos").item()).epsilon(rel));
  CHECK(r.root_quat.item() == Approx(E("loss_root_quat").item()).epsilon(rel));
  CHECK((r.root_pos.item() + r.root_quat.item()) == Approx(E("loss_root").item()).epsilon(rel));
  CHECK(regularizer_total(r).item() == Approx(E("loss_reg_total").item()).epsilon(rel));

  {
    NoGrad ng;
    Tensor q = assemble_quats(pq);
    Tensor prev = slice(q, 0, 0, 4), next = slice(q, 0, 1, 5);
    CHECK_CLOSE("geodesic_theta", geodesic_angle(next, prev), E("geodesic_theta"), 1e-5, 0);
    CHECK_CLOSE("omega", quat_log_reference(quat_mul(quat_inverse(prev, 1e-4), next)), E("omega"), 1e-5, 0);
  }

  auto grads_of = [&](const char* name, const std::function<Tensor(const Regularizers&)>& pick) {
    pq.zero_grad();
    prq.zero_grad();
    prt.zero_grad();
    pick(terms()).backward();
    const std::string base = std::string("grad_") + name;
    const char* suffix[] = {"_quats", "_root_quats", "_root_trans"};
    Tensor got[] = {pq.grad(), prq.grad(), prt.grad()};
    for (int i = 0; i < 3; ++i) {
      Tensor want = E((base + suffix[i]).c_str());
      Tensor have = got[i].defined() ? got[i] : zeros_like(want);
      CHECK_CLOSE(base + suffix[i], have, want, 1e-4, 1e-4);
    }
  };
  grads_of("total", [](const Regularizers& x) { return regularizer_total(x); });
  grads_of("rot_smooth", [](const Regularizers& x) { return x.rot_smooth; });
  grads_of("rot_acc", [](const Regularizers& x) { return x.rot_acc; });
  grads_of("coherence", [](const Regularizers& x) { return x.coherence; });
  grads_of("root", [](const Regularizers& x) { return add(x.root_pos, x.root_quat); });
  // The fixture has a non-zero total gradient everywhere it should: the check above can fail.
  CHECK(test::max_abs_diff(E("grad_total_quats"), zeros({4, 6, 4})) > 1e-3);
}

TEST_CASE("anim.kinematics: golden quaternion edge cases (qtest)") {
  REQUIRE_SHARED_OR_SKIP("fixtures/animation_small");
  TensorMap ex = test::load_fixture("animation_small", "expected.safetensors");
  auto E = [&](const char* n) { return ex.at(n); };
  Tensor qin = quat_from_wxyz(E("qtest_in"));
  CHECK_CLOSE("qtest_log", quat_log_reference(qin), E("qtest_log"), 2e-6, 0);
  CHECK_CLOSE("qtest_normalize", quat_to_wxyz(quat_normalize(qin)), E("qtest_normalize"), 2e-6, 0);
  CHECK_CLOSE("qtest_inverse", quat_to_wxyz(quat_inverse(qin, 1e-4)), E("qtest_inverse"), 2e-6, 0);
  CHECK_CLOSE("qtest_rotmat", quat_to_matrix(qin), E("qtest_rotmat"), 2e-6, 0);
  Tensor a = quat_from_wxyz(E("qtest_a")), b = quat_from_wxyz(E("qtest_b"));
  CHECK_CLOSE("qtest_mul", quat_to_wxyz(quat_mul(a, b)), E("qtest_mul"), 1e-5, 0);
  CHECK_CLOSE("qtest_rotate", quat_rotate(quat_normalize(a), E("qtest_v")), E("qtest_rotate"), 1e-5, 0);
  CHECK_CLOSE("qtest_geodesic", geodesic_angle(a, b), E("qtest_geodesic"), 1e-5, 0);
  // Rotation matrix of the normalised FK rotation equals the fused transform's block.
  Tensor rm = quat_to_matrix(a);
  CHECK(test::max_abs_diff(matmul(rm, transpose(rm, 1, 2)), expand(from_vector<float>({1, 0, 0, 0, 1, 0, 0, 0, 1}, {1, 3, 3}), {8, 3, 3})) < 1e-6);
}

TEST_CASE("anim.kinematics: reference quat_log saturates for small rotations") {
  // Half-angle 1e-4 about z: the true log is 1e-4 z, the reference's w clamp gives acos(1 - 1e-6).
  double h = 1e-4;
  Tensor q = from_vector<double>({0, 0, std::sin(h), std::cos(h)}, {1, 4});
  CHECK(quat_log_reference(q).at({0, 2}) == Approx(std::acos(1 - 1e-6)).epsilon(1e-9));
  CHECK(quat_log(q).at({0, 2}) == Approx(h).epsilon(1e-9));
  // Below |xyz| = 1e-6 the reference returns xyz itself; q and -q agree.
  Tensor tiny = from_vector<double>({3e-7, 0, 0, -1}, {1, 4});
  CHECK(quat_log_reference(tiny).at({0, 0}) == Approx(-3e-7).epsilon(1e-6));
  CHECK(test::max_abs_diff(quat_log_reference(neg(tiny)), quat_log_reference(tiny)) == 0);
  // A regular rotation agrees with the exact log.
  Tensor r = from_vector<double>({0.3, -0.2, 0.5, 0.7}, {1, 4});
  CHECK(test::max_abs_diff(quat_log_reference(r), quat_log(r)) < 1e-12);
}

TEST_CASE("anim.kinematics: fused ops equal their composite twins") {
  Kinematics k = random_kinematics(3);
  Tensor q = rand64({4, 6, 4}, 4, -1, 1, false), rq = rand64({4, 4}, 5, -1, 1, false);
  Tensor rt = rand64({4, 3}, 6, -1, 1, false);
  Tensor G = joint_transforms(k, q, rq, rt);
  CHECK(test::max_abs_diff(G, joint_transforms_composite(k, q, rq, rt)) < 1e-12);
  CHECK(test::max_abs_diff(joint_transforms(k, q, Tensor(), rt), joint_transforms_composite(k, q, Tensor(), rt)) < 1e-12);
  CHECK(test::max_abs_diff(joint_transforms(k, q, rq, Tensor()), joint_transforms_composite(k, q, rq, Tensor())) < 1e-12);
  // Sparse weights (about half zero) and a non-trivial bind.
  Tensor w = relu(rand64({30, 6}, 7, -1, 1, false));
  Tensor verts = rand64({30, 3}, 8, -1, 1, false);
  Tensor binv = bind_matrices_inv(k, DType::F64);
  CHECK(test::max_abs_diff(linear_blend_skinning(G, binv, w, verts),
                           linear_blend_skinning_composite(G, binv, w, verts)) < 1e-12);
  // f32 runs the same kernels.
  Tensor G32 = joint_transforms(k, q.to(DType::F32), rq.to(DType::F32), rt.to(DType::F32));
  CHECK(G32.dtype() == DType::F32);
  CHECK(test::max_abs_diff(G32.to(DType::F64), G) < 1e-6);
}

TEST_CASE("anim.kinematics: gradient checks of the fused FK") {
  Kinematics k = random_kinematics(11);
  // Quaternions arrive as [J, T, 4] and are transposed inside: a non-contiguous input.
  Tensor q = rand64({6, 3, 4}, 12), rq = rand64({3, 4}, 13), rt = rand64({3, 3}, 14);
  CHECK_GRAD([&](const V& x) { return joint_transforms(k, transpose(x[0], 0, 1), x[1], x[2]); }, {q, rq, rt});
  CHECK_GRAD([&](const V& x) { return joint_transforms(k, transpose(x[0], 0, 1), Tensor(), Tensor()); }, {q});
  CHECK_GRAD([&](const V& x) { return joint_transforms_composite(k, transpose(x[0], 0, 1), x[1], x[2]); },
             {q, rq, rt});
  // Root rotation broadcast from one quaternion over the frames.
  Tensor rq1 = rand64({1, 4}, 15);
  CHECK_GRAD([&](const V& x) { return joint_transforms(k, transpose(x[0], 0, 1), expand(x[1], {3, 4}), x[2]); },
             {q, rq1, rt});
}

TEST_CASE("anim.kinematics: gradient checks of the fused LBS") {
  Kinematics k = random_kinematics(21);
  Tensor q = rand64({2, 6, 4}, 22, -1, 1, false), rt = rand64({2, 3}, 23, -1, 1, false);
  Tensor G = joint_transforms(k, q, Tensor(), rt).detach().requires_grad_();
  Tensor w = relu(rand64({12, 6}, 24, -1, 1, false)).requires_grad_();
  Tensor verts = rand64({12, 3}, 25);
  Tensor binv = bind_matrices_inv(k, DType::F64);
  CHECK_GRAD([&](const V& x) { return linear_blend_skinning(x[0], binv, x[1], x[2]); }, {G, w, verts});
  // Weights given transposed (non-contiguous), vertices as a strided slice.
  Tensor wt = rand64({6, 12}, 26, 0, 1), v2 = rand64({12, 6}, 27);
  CHECK_GRAD([&](const V& x) { return linear_blend_skinning(x[0], binv, t(x[1]), slice(x[2], 1, 0, 6, 2)); },
             {G, wt, v2});
  // Through FK into LBS end to end.
  Tensor ql = rand64({2, 6, 4}, 28);
  Tensor wc = relu(rand64({12, 6}, 29, -1, 1, false));
  CHECK_GRAD([&](const V& x) {
    return linear_blend_skinning(joint_transforms(k, x[0], Tensor(), Tensor()), binv, wc, verts.detach());
  }, {ql});
}

TEST_CASE("anim.kinematics: gradient checks of the regularisers") {
  Kinematics k = random_kinematics(31);
  Tensor q = rand64({4, 6, 4}, 32), rq = rand64({4, 4}, 33), rt = rand64({4, 3}, 34);
  CHECK_GRAD([&](const V& x) { return quat_log_reference(x[0]); }, {q});
  CHECK_GRAD([&](const V& x) { return quat_log_reference(transpose(x[0], 0, 1)); }, {q});
  auto nq = [](const Tensor& x) { return quat_normalize(x, 1e-8); };
  CHECK_GRAD([&](const V& x) { return rotation_smoothness(nq(x[0])); }, {q});
  CHECK_GRAD([&](const V& x) { return rotation_acceleration(nq(x[0])); }, {q});
  CHECK_GRAD([&](const V& x) { return joint_coherence(k, nq(x[0])); }, {q});
  CHECK_GRAD([&](const V& x) {
    auto pr = root_motion(nq(x[0]), x[1]);
    return add(pr.first, pr.second);
  }, {rq, rt});
  CHECK_GRAD([&](const V& x) { return regularizer_total(regularizers(k, nq(x[0]), nq(x[1]), x[2])); }, {q, rq, rt});
  // Hand-computed: two root frames 0.5 apart along x, rotations 0.2 rad apart about y.
  Tensor r2 = from_vector<double>({0, 0, 0, 1, 0, std::sin(0.1), 0, std::cos(0.1)}, {2, 4});
  Tensor t2 = from_vector<double>({0, 0, 0, 0.5, 0, 0}, {2, 3});
  auto [pos, rot] = root_motion(r2, t2);
  CHECK(pos.item() == Approx(0.25 / 3));
  CHECK(rot.item() == Approx(0.04).epsilon(1e-6));
}
