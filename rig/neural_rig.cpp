#include "rig/neural_rig.h"

#include <numeric>

#include "core/error.h"
#include "core/pup.h"
#include "rig/preprocess.h"
#include "rig/skin_input.h"
#include "rig/skin_postprocess.h"

namespace pup::rig {

namespace {

void report(const StageProgress& p, const char* stage, float f) {
  if (p) p(stage, f);
}

// The demo's transform_params from our Normalization: Mesh -> Cloud is (x - center) * scale and
// Cloud -> Joint is (x - pc_center) / pc_scale.
JointFrame joint_frame(const Normalization& n) {
  JointFrame f;
  for (int k = 0; k < 3; ++k) {
    f.center[k] = float(n.to_cloud.center[k]);
    f.pc_center[k] = float(n.cloud_to_joint.center[k]);
  }
  f.scale = float(n.to_cloud.scale);
  f.pc_scale = float(1.0 / n.cloud_to_joint.scale);
  return f;
}

std::array<double, 3> vertex_mean(const Mesh& m) {
  std::array<double, 3> c{0, 0, 0};
  for (const Vec3& p : m.positions)
    for (int k = 0; k < 3; ++k) c[k] += p[k];
  for (int k = 0; k < 3; ++k) c[k] /= double(std::max<int64_t>(1, m.num_vertices()));
  return c;
}

}  // namespace

RootRule root_rule_for(const nn::SkeletonDecoderConfig& cfg) {
  if (cfg.joint_token_layout()) return RootRule::JointToken;
  return cfg.indicators ? RootRule::Hierarchical : RootRule::Spatial;
}

SkeletonResult generate_skeleton_full(const Mesh& mesh, const nn::SkeletonGPT& model, const SkeletonOptions& o) {
  const nn::SkeletonDecoderConfig& dc = model.config().decoder;
  PreprocessOptions pre;
  pre.num_points = o.num_points;
  pre.seed = o.seed;
  pre.watertight = o.watertight;
  pre.resolution = o.resolution;
  pre.progress = [&](float f) { report(o.progress, "sampling", f); };
  PointCloud pc = prepare_skeleton_input(mesh, pre);

  report(o.progress, "encoding", 0);
  Tensor prefix = model.prefix_embeds(pc.points);
  report(o.progress, "encoding", 1);

  DecodeOptions dec;
  dec.mode = o.mode;
  dec.seed = o.seed;
  dec.temperature = o.temperature;
  dec.top_k = o.top_k;
  dec.top_p = o.top_p;
  dec.max_new_tokens = o.max_new_tokens;
  const int64_t budget = o.max_new_tokens > 0 ? o.max_new_tokens : dc.generate_length();
  dec.on_token = [&](const DecodeProgress& p) {
    // Decoding usually stops at <eos> long before the budget; the fraction is an upper bound.
    report(o.progress, "decoding", float(p.step) / float(std::max<int64_t>(1, p.max_steps ? p.max_steps : budget)));
    if (o.decode_progress) o.decode_progress(p);
  };
  SkeletonResult r;
  r.decode = decode_skeleton_tokens(model.decoder, prefix, dec);
  report(o.progress, "decoding", 1);

  PostprocessOptions post;
  post.layout = dc.joint_token_layout() ? TokenLayout::Joint : TokenLayout::Bone;
  post.root = root_rule_for(dc);
  post.generate_length = dc.generate_length();
  post.bins = dc.n_discrete;
  post.frame = joint_frame(pc.normalization);
  post.mesh_centroid = vertex_mean(mesh);
  SkeletonPostprocess sp = postprocess_tokens(r.decode.tokens, post);
  PUP_CHECK(sp.valid, "generate_skeleton", "the generated tokens give no skeleton: ", sp.reason, " (",
            r.decode.tokens.size(), " tokens", r.decode.ended_with_eos ? ", ended with <eos>" : ", no <eos>",
            "); try another --seed or the constrained decode mode");
  r.skeleton = std::move(sp.skeleton);
  r.rig_txt = std::move(sp.rig_txt);
  validate(r.skeleton, "generate_skeleton");
  return r;
}

Skeleton generate_skeleton(const Mesh& mesh, const nn::SkeletonGPT& model, const SkeletonOptions& options) {
  return generate_skeleton_full(mesh, model, options).skeleton;
}

std::string joint_limit_message(int64_t joints, int64_t slots) {
  return str("skeleton joints: got ", joints, ", expected at most ", slots, " (the skinning model's joint slots)");
}

SkinWeights predict_skin(const Mesh& mesh, const Skeleton& skeleton, const nn::SkinningModel& model,
                         const SkinOptions& o) {
  const char* kW = "predict_skin";
  validate(skeleton, kW);
  const int64_t slots = model.config().net.max_joints;
  PUP_CHECK(skeleton.num_joints() <= slots, kW, joint_limit_message(skeleton.num_joints(), slots),
            "; simplify the skeleton, or use bone heat (--joint-limit fallback)");
  PUP_CHECK(skeleton.num_joints() >= 1, kW, "skeleton joints: got 0, expected at least 1");

  PreprocessOptions pre;
  pre.num_points = o.num_points;
  pre.seed = o.seed;
  pre.watertight = o.watertight;
  pre.resolution = o.resolution;
  pre.progress = [&](float f) { report(o.progress, "sampling", f); };
  PointCloud pc = prepare_skinning_input(mesh, pre);

  ReferenceObj obj;
  obj.vertices.reserve(mesh.positions.size());
  for (const Vec3& p : mesh.positions) obj.vertices.push_back({double(p[0]), double(p[1]), double(p[2])});
  obj.faces.reserve(mesh.triangles.size());
  for (const Tri& t : mesh.triangles) obj.faces.push_back({t[0], t[1], t[2]});
  SkinRig srig = skin_rig_from_skeleton(skeleton);

  // Every sample is a query, in sample order: the network is permutation-equivariant over
  // points, so the reference's unseeded permutation changes nothing but rounding.
  const int64_t n = pc.points.size(0);
  std::vector<int64_t> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), int64_t(0));
  Tensor query_index = from_vector<int64_t>(order, {n});
  SkinInputs in = prepare_skin_inputs(obj, srig, pc.points, query_index, slots);

  report(o.progress, "network", 0);
  nn::SkinningPrediction p = model.predict(in.query_points_normal, in.pc_w_norm, in.bone_coor, in.valid_mask,
                                           in.graph_dist);
  report(o.progress, "network", 1);

  SkinPostOptions post = SkinPostOptions::generate(o.post_filter);
  post.threshold = o.threshold;
  SkinPostResult r = postprocess_skin(p.weights, in.query_points_normal, in.vertices, in.valid_mask,
                                      polygon_edges(obj.faces), post);
  PUP_CHECK(r.weights.num_vertices == mesh.num_vertices() && r.weights.num_joints == skeleton.num_joints(), kW,
            "weights: got ", r.weights.num_vertices, " x ", r.weights.num_joints, ", expected ",
            mesh.num_vertices(), " x ", skeleton.num_joints());
  return r.weights;
}

SkinPrediction predict_skin_full(const Mesh& mesh, const Skeleton& skeleton, const nn::SkinningModel& model,
                                 const SkinOptions& o) {
  const char* kW = "predict_skin";
  validate(skeleton, kW);
  SkinPrediction r;
  r.joints = skeleton.num_joints();
  r.slots = model.config().net.max_joints;
  if (r.joints <= r.slots) {
    r.weights = predict_skin(mesh, skeleton, model, o);
    r.method = "network";
    r.reason = str(r.joints, " joints fit the skinning model's ", r.slots, " joint slots");
    return r;
  }
  PUP_CHECK(o.joint_limit != JointLimitPolicy::Error, kW, joint_limit_message(r.joints, r.slots),
            " (joint limit policy: error)");
  // Splitting the skeleton into overlapping sub-skeletons of <= slots joints would keep the
  // network, but no asset at hand has more than 70 joints to show it beats bone heat, which
  // handles any joint count on its own.
  r.method = "bone_heat";
  r.reason = str(r.joints, " joints exceed the skinning model's ", r.slots, " joint slots: bone heat instead");
  r.warnings.push_back(joint_limit_message(r.joints, r.slots) + "; skinned by bone heat instead of the network");
  report(o.progress, "bone heat", 0);
  BoneHeatReport rep;
  r.weights = bone_heat(mesh, skeleton, o.bone_heat, &rep);
  report(o.progress, "bone heat", 1);
  r.warnings.insert(r.warnings.end(), rep.warnings.begin(), rep.warnings.end());
  return r;
}

}  // namespace pup::rig
