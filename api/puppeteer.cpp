// The C++ embedding API over the readers, the geometric rigger and the GLB writer (the same path
// as `puppeteer rig`, without printing).
#include "puppeteer/puppeteer.h"

#include "api/boundary.h"
#include "api/budget.h"
#include "io/gltf.h"
#include "io/mesh_io.h"
#include "io/neural_models.h"
#include "io/rig_txt.h"
#include "rig/bone_heat.h"
#include "rig/geometric_skeleton.h"
#include "rig/neural_rig.h"

namespace puppeteer {

using detail::guarded;
using detail::report;

namespace {

pup::rig::JointLimitPolicy joint_limit_policy(JointLimit l) {
  return l == JointLimit::Error ? pup::rig::JointLimitPolicy::Error : pup::rig::JointLimitPolicy::Fallback;
}

void log_all(const LogFn& log, const std::vector<std::string>& messages) {
  if (!log) return;
  for (const std::string& m : messages) log(LogLevel::Warning, m);
}

// The skinning network's stage of rig_neural and skin_neural: load, predict under the joint-limit
// policy, log what the loader and the fallback warn about (also into `warnings` when given).
// Callbacks run from serial code between the model's stages, where cancelling is safe.
template <class Options>
SkinWeights neural_skin(const Mesh& mesh, const Skeleton& skeleton, pup::nn::Precision precision,
                        const Options& options, const char* where, std::vector<std::string>* warnings) {
  pup::io::SkinModel k = pup::io::load_skin_model(options.skin_weights, where, precision);
  log_all(options.log, k.warnings);
  if (warnings) warnings->insert(warnings->end(), k.warnings.begin(), k.warnings.end());
  pup::rig::SkinOptions ko;
  ko.seed = options.seed;
  ko.num_points = options.points;
  ko.resolution = options.resolution;
  ko.progress = [&](const std::string&, float f) { report(options.progress, "skinning", f); };
  ko.joint_limit = joint_limit_policy(options.joint_limit);
  report(options.progress, "skinning", 0);
  pup::rig::SkinPrediction sp = pup::rig::predict_skin_full(mesh, skeleton, *k.model, ko);
  report(options.progress, "skinning", 1);
  log_all(options.log, sp.warnings);
  if (warnings) warnings->insert(warnings->end(), sp.warnings.begin(), sp.warnings.end());
  return std::move(sp.weights);
}

SkinWeights skin(const Mesh& mesh, const Skeleton& skeleton, int max_influences, const ProgressFn& progress,
                 const LogFn& log, std::vector<std::string>* warnings) {
  PUP_CHECK(max_influences >= 0, "puppeteer::skin", "max_influences: got ", max_influences, ", expected >= 0");
  report(progress, "skinning", 0);
  pup::rig::BoneHeatOptions heat;
  heat.max_influences = max_influences;
  pup::rig::BoneHeatReport rep;
  // Warnings are taken from the report afterwards: bone_heat may raise them inside parallel
  // regions, where a user callback must not run.
  SkinWeights w = pup::rig::bone_heat(mesh, skeleton, heat, &rep);
  log_all(log, rep.warnings);
  if (warnings) warnings->insert(warnings->end(), rep.warnings.begin(), rep.warnings.end());
  report(progress, "skinning", 1);
  return w;
}

}  // namespace

const char* version() { return "0.1.0"; }

Result<Mesh> load_mesh(const std::string& path, const LoadOptions& options) {
  Mesh mesh;
  Status s = guarded("puppeteer::load_mesh", [&] {
    mesh = pup::io::read_mesh(path);
    pup::rig::validate(mesh);
    log_all(options.log, mesh.warnings);
    return Status();
  });
  if (!s.ok()) return s;
  return mesh;
}

Result<Rig> rig_geometric(const Mesh& mesh, const RigOptions& options) {
  Rig rig;
  Status s = guarded("puppeteer::rig_geometric", [&] {
    detail::ThreadScope threads(options.threads);
    pup::rig::validate(mesh);
    detail::check_budget("puppeteer::rig_geometric", detail::estimate_rig_geometric(mesh, options),
                         options.memory_budget);
    detail::BudgetScope budget(options.memory_budget);
    pup::rig::GeometricSkeletonOptions sk;
    sk.joints = options.joints;
    sk.detail = options.detail == Detail::Low    ? pup::rig::GeometricSkeletonOptions::Detail::Low
                : options.detail == Detail::High ? pup::rig::GeometricSkeletonOptions::Detail::High
                                                 : pup::rig::GeometricSkeletonOptions::Detail::Medium;
    sk.symmetry = options.symmetry;
    // The rigger calls this from serial code only, so the cancellation exception unwinds safely.
    sk.progress = [&](float f) { report(options.progress, "skeleton", f); };
    report(options.progress, "skeleton", 0);
    rig.skeleton = pup::rig::geometric_skeleton(mesh, sk);
    if (options.log)
      options.log(LogLevel::Info, pup::str("skeleton: ", rig.skeleton.num_joints(), " joints"));
    rig.weights = skin(mesh, rig.skeleton, options.max_influences, options.progress, options.log, &rig.warnings);
    return Status();
  });
  if (!s.ok()) return s;
  return rig;
}

Result<Rig> rig_neural(const Mesh& mesh, const NeuralRigOptions& options) {
  Rig rig;
  Status s = guarded("puppeteer::rig_neural", [&] {
    detail::ThreadScope threads(options.threads);
    pup::rig::validate(mesh);
    PUP_CHECK(!options.skeleton_weights.empty() && !options.skin_weights.empty(), "puppeteer::rig_neural",
              "checkpoints: got skeleton '", options.skeleton_weights, "' and skin '", options.skin_weights,
              "', expected both files");
    const pup::nn::Precision precision = pup::nn::parse_precision(options.precision);
    detail::check_budget("puppeteer::rig_neural", detail::estimate_rig_neural(mesh, options), options.memory_budget);
    detail::BudgetScope budget(options.memory_budget);
    // The models call back from serial code between their stages, where cancelling is safe.
    {
      pup::io::SkeletonModel m = pup::io::load_skeleton_model(options.skeleton_weights, "puppeteer::rig_neural", precision);
      log_all(options.log, m.warnings);
      rig.warnings.insert(rig.warnings.end(), m.warnings.begin(), m.warnings.end());
      pup::rig::SkeletonOptions so;
      so.seed = options.seed;
      so.num_points = options.points;
      so.resolution = options.resolution;
      so.progress = [&](const std::string&, float f) { report(options.progress, "skeleton", f); };
      report(options.progress, "skeleton", 0);
      rig.skeleton = pup::rig::generate_skeleton(mesh, *m.model, so);
    }
    if (options.log) options.log(LogLevel::Info, pup::str("skeleton: ", rig.skeleton.num_joints(), " joints"));
    rig.weights = neural_skin(mesh, rig.skeleton, precision, options, "puppeteer::rig_neural", &rig.warnings);
    return Status();
  });
  if (!s.ok()) return s;
  return rig;
}

Result<SkinWeights> skin_geometric(const Mesh& mesh, const Skeleton& skeleton, const SkinOptions& options) {
  SkinWeights w;
  Status s = guarded("puppeteer::skin_geometric", [&] {
    detail::ThreadScope threads(options.threads);
    pup::rig::validate(mesh);
    pup::rig::validate(skeleton, "puppeteer::skin_geometric");
    detail::check_budget("puppeteer::skin_geometric", detail::estimate_skin_geometric(mesh, skeleton.num_joints()),
                         options.memory_budget);
    detail::BudgetScope budget(options.memory_budget);
    w = skin(mesh, skeleton, options.max_influences, options.progress, options.log, nullptr);
    return Status();
  });
  if (!s.ok()) return s;
  return w;
}

Result<SkinWeights> skin_neural(const Mesh& mesh, const Skeleton& skeleton, const NeuralSkinOptions& options) {
  SkinWeights w;
  Status s = guarded("puppeteer::skin_neural", [&] {
    detail::ThreadScope threads(options.threads);
    pup::rig::validate(mesh);
    pup::rig::validate(skeleton, "puppeteer::skin_neural");
    PUP_CHECK(!options.skin_weights.empty(), "puppeteer::skin_neural", "skin_weights: got '', expected a checkpoint file");
    const pup::nn::Precision precision = pup::nn::parse_precision(options.precision);
    detail::check_budget("puppeteer::skin_neural", detail::estimate_skin_neural(mesh, skeleton.num_joints(), options),
                         options.memory_budget);
    detail::BudgetScope budget(options.memory_budget);
    w = neural_skin(mesh, skeleton, precision, options, "puppeteer::skin_neural", nullptr);
    return Status();
  });
  if (!s.ok()) return s;
  return w;
}


Status write_rigged_glb(const std::string& path, const Mesh& mesh, const Rig& rig, const WriteOptions& options) {
  return guarded("puppeteer::write_rigged_glb", [&] {
    detail::check_rig(mesh, rig, "puppeteer::write_rigged_glb");
    report(options.progress, "write", 0);
    pup::io::GlbWriteOptions glb;
    glb.influences = options.influences;
    glb.inputs = options.inputs;
    pup::io::write_glb(path, mesh, rig.skeleton, rig.weights, glb);
    report(options.progress, "write", 1);
    return Status();
  });
}

Status write_rig_txt(const std::string& path, const Mesh& mesh, const Rig& rig) {
  return guarded("puppeteer::write_rig_txt", [&] {
    detail::check_rig(mesh, rig, "puppeteer::write_rig_txt");
    SkinWeights by_file = pup::io::weights_by_file_vertex(mesh, rig.weights);
    pup::io::RigTxtWriteOptions o;
    if (!mesh.source.empty()) o.inputs = {mesh.source};
    pup::io::write_rig_txt(path, rig.skeleton, &by_file, o);
    return Status();
  });
}

}  // namespace puppeteer
