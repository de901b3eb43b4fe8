#include "cli/eval_animation.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <unordered_map>
#include <vector>

#include "anim/anim_eval.h"
#include "cli/json_writer.h"
#include "core/error.h"
#include "core/ops/view.h"
#include "io/clip_case.h"
#include "io/gltf.h"
#include "rig/animation.h"

namespace pup::cli {

namespace {

// The GLB's rest vertices in the case's normalised frame: either they already are (a GLB written
// by `animate --ground-truth`) or they are the asset's units (a GLB rigged from the asset itself).
// Anything else means another vertex order or another frame, and the errors would be meaningless.
struct FrameMap {
  std::array<double, 3> center{0, 0, 0};
  double scale = 1;
};

double max_rest_gap(const std::vector<rig::Vec3>& ours, const std::vector<float>& gt0, const FrameMap& m) {
  double worst = 0;
  for (size_t i = 0; i < ours.size(); ++i)
    for (size_t c = 0; c < 3; ++c)
      worst = std::max(worst, std::abs((ours[i][c] - m.center[c]) * m.scale - gt0[i * 3 + c]));
  return worst;
}

std::string errors_json(const anim::AnimErrors& e, bool joints) {
  JsonObject o;
  o.num("vertex", e.mean_vertex, 6);
  if (joints) o.num("mpjpe", e.mean_mpjpe, 6).num("joint_2d_px", e.mean_joint_2d, 4).num("joint_2d_visible_px", e.mean_joint_2d_visible, 4);
  return o.dump();
}

}  // namespace

int eval_animation(const std::string& pred, const std::string& case_dir, const std::string& clip_name, bool json) {
  io::GltfModel g = io::read_gltf(pred);
  PUP_CHECK(g.has_skin(), "eval", "'", pred, "': no skin, so no animation to score");
  PUP_CHECK(!g.animations.empty(), "eval", "'", pred, "': no animation clip");
  const rig::AnimationClip* clip = &g.animations[0];
  if (!clip_name.empty()) {
    clip = nullptr;
    for (const auto& c : g.animations)
      if (c.name == clip_name) clip = &c;
    PUP_CHECK(clip, "eval", "'", pred, "': no clip named '", clip_name, "'");
  }
  io::ClipCase cc = io::read_clip_case(case_dir);
  const int64_t V = cc.num_vertices, J = cc.num_joints;
  PUP_CHECK(g.mesh.num_vertices() == V, "eval", "'", pred, "': vertices: got ", g.mesh.num_vertices(), ", expected ",
            V, " as in the ground truth '", case_dir, "' (the same mesh in the same vertex order)");
  const int64_t T = std::min<int64_t>(clip->num_frames(), cc.num_frames);
  PUP_CHECK(T >= 2, "eval", "'", pred, "': frames to compare: got ", T, ", expected at least 2");

  const std::vector<float> gt0 = narrow(cc.vertices, 0, 0, 1).contiguous().to_vector<float>();
  double extent = 0;
  for (float v : gt0) extent = std::max(extent, double(std::abs(v)));
  FrameMap identity, asset{cc.norm_center, cc.norm_scale};
  const double tol = 1e-3 * std::max(extent, 1e-6);
  FrameMap m;
  if (max_rest_gap(g.mesh.positions, gt0, identity) <= tol) m = identity;
  else if (max_rest_gap(g.mesh.positions, gt0, asset) <= tol) m = asset;
  else
    throw Error(str("[eval] '", pred, "': its rest mesh is not the ground truth's frame-0 mesh (off by ",
                    max_rest_gap(g.mesh.positions, gt0, identity), " normalised, ", max_rest_gap(g.mesh.positions, gt0, asset),
                    " from asset units): another vertex order, frame or pose"));

  // Our joints in the case's order, by name; without every name there is no joint error to give.
  std::unordered_map<std::string, int32_t> ours;
  for (int32_t j = 0; j < g.skeleton.num_joints(); ++j) ours[g.skeleton.names[size_t(j)]] = j;
  std::vector<int32_t> to_ours(static_cast<size_t>(J), -1);
  bool joints = true;
  for (int64_t j = 0; j < J; ++j) {
    auto it = ours.find(cc.joint_names[size_t(j)]);
    if (it == ours.end()) joints = false;
    else to_ours[size_t(j)] = it->second;
  }

  std::vector<float> pv(size_t(T * V * 3)), pj(size_t(T * J * 3), 0.f);
  for (int64_t t = 0; t < T; ++t) {
    std::vector<rig::Vec3> v =
        rig::skin_vertices(g.mesh.positions, g.weights, rig::skinning_matrices(g.skeleton, *clip, int32_t(t)));
    for (int64_t i = 0; i < V; ++i)
      for (size_t c = 0; c < 3; ++c) pv[size_t((t * V + i) * 3) + c] = float((v[size_t(i)][c] - m.center[c]) * m.scale);
    if (!joints) continue;
    std::vector<rig::Mat4> w = rig::joint_world_transforms(g.skeleton, *clip, int32_t(t));
    for (int64_t j = 0; j < J; ++j)
      for (size_t c = 0; c < 3; ++c)  // column-major: the translation is column 3
        pj[size_t((t * J + j) * 3) + c] = float((w[size_t(to_ours[size_t(j)])][12 + c] - m.center[c]) * m.scale);
  }
  anim::AnimGroundTruth gt;
  gt.vertices = narrow(cc.vertices, 0, 0, T).contiguous();
  gt.joints = narrow(cc.joint_positions, 0, 0, T).contiguous();
  gt.joints_2d = narrow(cc.joints_2d, 0, 0, T).contiguous();
  gt.joint_visible = from_vector<uint8_t>(cc.joint_visible0, {J}).to(DType::F32);
  anim::Camera cam = anim::make_camera(cc.camera);
  cam.width = cam.height = cc.image_size;
  Tensor pred_joints = joints ? from_vector<float>(pj, {T, J, 3}) : gt.joints;
  anim::AnimErrors e = anim::evaluate_animation(from_vector<float>(pv, {T, V, 3}), pred_joints, gt, cam);
  anim::AnimErrors rest = anim::evaluate_rest_pose(select(gt.vertices, 0, 0), select(gt.joints, 0, 0), gt, cam);

  if (json) {
    JsonObject o;
    o.str("prediction", pred).str("case", cc.name).str("clip", clip->name).integer("frames", T);
    o.boolean("joints_compared", joints).raw("ours", errors_json(e, joints)).raw("rest", errors_json(rest, joints));
    std::printf("%s\n", o.dump().c_str());
  } else {
    std::printf("%s vs %s (%lld frames, t >= 1):\n", pred.c_str(), cc.name.c_str(), (long long)T);
    std::printf("  mean vertex error %.4f   (rest pose %.4f)   [normalised: longest side 1]\n", e.mean_vertex,
                rest.mean_vertex);
    if (joints) {
      std::printf("  MPJPE             %.4f   (rest pose %.4f)\n", e.mean_mpjpe, rest.mean_mpjpe);
      std::printf("  2D joints         %.2f px (rest pose %.2f px), visible %.2f px (rest pose %.2f px)\n",
                  e.mean_joint_2d, rest.mean_joint_2d, e.mean_joint_2d_visible, rest.mean_joint_2d_visible);
    } else {
      std::printf("  joints: not compared (the skeleton's names differ from the case's)\n");
    }
  }
  return 0;
}

}  // namespace pup::cli
