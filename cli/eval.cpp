// `puppeteer eval`: a predicted rig against an artist's, and the geometric rigger's table over a
// folder of rigged assets (issue 12's evidence), with its rotation robustness check.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>
#include <unordered_map>

#include "cli/commands.h"
#include "cli/eval_animation.h"
#include "cli/json_writer.h"
#include "cli/options.h"
#include "core/error.h"
#include "io/gltf.h"
#include "io/rig_txt.h"
#include "rig/bone_heat.h"
#include "rig/geometric_skeleton.h"
#include "rig/metrics.h"

namespace pup::cli {

namespace {

namespace fs = std::filesystem;

const char* kUsage =
    "usage: puppeteer eval <pred.glb|pred.txt> --ref <artist.glb> [options]\n"
    "       puppeteer eval --geometric-table <assets-dir> [--rotations N] [options]\n"
    "       puppeteer eval <animated.glb> --ground-truth <case-dir> [--clip NAME] [options]\n"
    "\n"
    "The first form scores a predicted rig against an artist-rigged glTF: CD-J2J, CD-J2B and CD-B2B\n"
    "(x100, in the reference's normalised frame: bbox centre 0, longest side 1; the reference keeps\n"
    "only the joints that carry weight), and when the prediction has weights on the reference's joints\n"
    "(same names) skinning precision / recall / L1 and the deformation error (%% of the bbox diagonal).\n"
    "Predicted vertices are matched to the reference's by position.\n"
    "\n"
    "The second form runs the geometric rigger on every rigged glTF/GLB in the sub-folders of DIR:\n"
    "our skeleton against the artist's, and our bone heat given the artist's skeleton against the\n"
    "artist's weights; it prints one markdown table row per asset and the means.\n"
    "\n"
    "The third form scores an animated GLB against a reference clip (../shared/clips format): mean\n"
    "per-vertex error and MPJPE in the clip's normalised frame and the 2D joint error in its pixels,\n"
    "averaged over frames 1..T-1, next to the rest-pose baseline. The GLB must hold the clip's mesh in\n"
    "its vertex order (as `animate --ground-truth` writes it, or rigged from the same asset).\n"
    "\n"
    "options:\n"
    "  --ref FILE             artist-rigged glTF/GLB (first form)\n"
    "  --geometric-table DIR  the table (second form)\n"
    "  --ground-truth DIR     a reference clip folder (third form)\n"
    "  --clip NAME            third form: the GLB's clip to score (default the first)\n"
    "  --assets A,B           only these sub-folders of DIR\n"
    "  --rotations N          also rig each asset under N random rotations and report the CD-J2J spread\n"
    "  --detail low|medium|high  geometric skeleton density (default medium)\n"
    "  --poses N              deformation error poses (default 10)\n"
    "  --seed N               rotations and poses seed (default 0)\n"
    "  --threads N            worker threads (default: all cores)\n"
    "  --json                 JSON on stdout (one object; one line per asset for the table)\n"
    "\n"
    "examples:\n"
    "  puppeteer rig mesh.glb -o ours.glb && puppeteer eval ours.glb --ref mesh.glb\n"
    "  puppeteer eval --geometric-table ../shared/assets --rotations 5\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 internal error\n";

struct Reference {
  io::GltfModel model;
  std::vector<char> deform;
  rig::Affine frame;
};

Reference load_reference(const std::string& path) {
  io::GltfReadOptions ro;
  ro.animations = false;
  Reference r;
  r.model = io::read_gltf(path, ro);
  PUP_CHECK(r.model.has_skin(), "eval", "--ref '", path, "': the file has no skin (nothing to compare with)");
  r.deform = rig::joints_with_weight(r.model.weights);
  r.frame = rig::joint_metric_frame(r.model.mesh.positions);
  return r;
}

rig::SkeletonMetrics skeleton_scores(const Reference& ref, const rig::Skeleton& pred) {
  rig::JointGraph gt = rig::joint_graph(ref.model.skeleton, ref.deform);
  rig::JointGraph pr = rig::joint_graph(pred);
  rig::SkeletonEval e =
      rig::evaluate_skeleton(rig::map_joint_graph(pr, ref.frame, false), rig::map_joint_graph(gt, ref.frame, true));
  rig::SkeletonMetrics m = e.metrics;
  m.cd_j2j *= 100, m.cd_j2b *= 100, m.cd_b2b *= 100;
  return m;
}

// For every `query` point the index of the nearest `points` entry (uniform grid, rings grown
// until no closer cell can exist).
std::vector<int32_t> nearest_points(const std::vector<rig::Vec3>& points, const std::vector<rig::Vec3>& query) {
  std::vector<int32_t> out(query.size(), -1);
  if (points.empty()) return out;
  rig::Bounds b = rig::bounds(points);
  double ext = std::max(1e-12, double(b.max_extent()));
  int n = std::clamp(int(std::cbrt(double(points.size()))), 1, 128);
  double cell = ext / n * 1.0001;
  auto key = [&](int x, int y, int z) { return (int64_t(x) * 4099 + y) * 4099 + z; };
  auto coord = [&](float v, int k) { return int(std::floor((double(v) - b.min[size_t(k)]) / cell)); };
  std::unordered_map<int64_t, std::vector<int32_t>> grid;
  for (size_t i = 0; i < points.size(); ++i)
    grid[key(coord(points[i][0], 0), coord(points[i][1], 1), coord(points[i][2], 2))].push_back(int32_t(i));
  for (size_t q = 0; q < query.size(); ++q) {
    int c[3];
    for (int k = 0; k < 3; ++k) c[k] = std::clamp(coord(query[q][size_t(k)], k), -1, n + 1);
    double best = 1e300;
    for (int r = 0; r <= n + 2; ++r) {
      for (int x = c[0] - r; x <= c[0] + r; ++x)
        for (int y = c[1] - r; y <= c[1] + r; ++y)
          for (int z = c[2] - r; z <= c[2] + r; ++z) {
            if (std::max({std::abs(x - c[0]), std::abs(y - c[1]), std::abs(z - c[2])}) != r) continue;
            auto it = grid.find(key(x, y, z));
            if (it == grid.end()) continue;
            for (int32_t i : it->second) {
              double d = 0;
              for (int k = 0; k < 3; ++k) {
                double e = double(points[size_t(i)][size_t(k)]) - query[q][size_t(k)];
                d += e * e;
              }
              if (d < best || (d == best && i < out[q])) best = d, out[q] = i;
            }
          }
      if (out[q] >= 0 && std::sqrt(best) <= r * cell) break;
    }
  }
  return out;
}

struct SkinScores {
  bool valid = false;
  std::string why;  // when not valid
  rig::SkinMetrics m;
  double deform = 0;  // % of the bbox diagonal
};

SkinScores skin_scores(const Reference& ref, const rig::Skeleton& ps, const rig::SkinWeights& pw,
                       const std::vector<rig::Vec3>& pred_positions, const rig::DeformationOptions& dopt) {
  SkinScores s;
  const rig::Skeleton& gs = ref.model.skeleton;
  if (pw.num_vertices == 0) {
    s.why = "the prediction has no weights";
    return s;
  }
  std::vector<int32_t> col(size_t(gs.num_joints()), -1);
  int matched = 0;
  for (int32_t j = 0; j < gs.num_joints(); ++j)
    for (int32_t k = 0; k < ps.num_joints(); ++k)
      if (ps.names[size_t(k)] == gs.names[size_t(j)]) col[size_t(j)] = k, ++matched;
  if (matched != ps.num_joints() || matched == 0) {
    s.why = str("skin metrics need the reference's joints: ", matched, " of the prediction's ", ps.num_joints(),
                " joint names are the reference's");
    return s;
  }
  const int64_t V = ref.model.mesh.num_vertices();
  std::vector<int32_t> vmap(static_cast<size_t>(V));
  bool same = int64_t(pred_positions.size()) == V;
  for (int64_t v = 0; same && v < V; ++v)
    for (int k = 0; k < 3; ++k)
      if (std::abs(pred_positions[size_t(v)][size_t(k)] - ref.model.mesh.positions[size_t(v)][size_t(k)]) > 1e-6f *
                                                                                                            (1 + std::abs(ref.model.mesh.positions[size_t(v)][size_t(k)])))
        same = false;
  if (same) {
    for (int64_t v = 0; v < V; ++v) vmap[size_t(v)] = int32_t(v);
  } else {
    PUP_CHECK(!pred_positions.empty() && int64_t(pred_positions.size()) >= pw.num_vertices, "eval",
              "predicted weights for ", pw.num_vertices, " vertices but no matching mesh to place them");
    vmap = nearest_points(pred_positions, ref.model.mesh.positions);
  }
  rig::SkinWeights p;
  p.num_vertices = V;
  p.num_joints = gs.num_joints();
  p.w.assign(size_t(V) * size_t(p.num_joints), 0.0f);
  for (int64_t v = 0; v < V; ++v) {
    int32_t pv = vmap[size_t(v)];
    if (pv < 0 || pv >= pw.num_vertices) continue;
    for (int32_t j = 0; j < p.num_joints; ++j)
      if (col[size_t(j)] >= 0) p.at(v, j) = pw.at(pv, col[size_t(j)]);
  }
  s.m = rig::skin_metrics(p, ref.model.weights, ref.deform);
  s.deform = 100 * rig::deformation_error(ref.model.mesh.positions, gs, ref.model.weights, p, ref.deform, dopt);
  s.valid = true;
  return s;
}

bool ends_with(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

int eval_pair(const std::string& pred_path, const std::string& ref_path, bool json, const rig::DeformationOptions& dopt) {
  Reference ref = load_reference(ref_path);
  rig::Skeleton ps;
  rig::SkinWeights pw;
  std::vector<rig::Vec3> ppos;
  if (ends_with(pred_path, ".txt")) {
    io::RigTxt t = io::read_rig_txt(pred_path);
    ps = t.skeleton;
    pw = t.weights;
    ppos = ref.model.mesh.positions;  // skin lines index the reference's vertices
    if (pw.num_vertices > 0) {
      PUP_CHECK(pw.num_vertices <= ref.model.mesh.num_vertices(), "eval", "'", pred_path, "': skin lines up to vertex ",
                pw.num_vertices - 1, ", expected fewer than the reference's ", ref.model.mesh.num_vertices());
      rig::SkinWeights full;
      full.num_vertices = ref.model.mesh.num_vertices();
      full.num_joints = pw.num_joints;
      full.w.assign(size_t(full.num_vertices) * size_t(full.num_joints), 0.0f);
      std::copy(pw.w.begin(), pw.w.end(), full.w.begin());
      pw = std::move(full);
    }
  } else {
    io::GltfReadOptions ro;
    ro.animations = false;
    io::GltfModel g = io::read_gltf(pred_path, ro);
    PUP_CHECK(g.has_skin(), "eval", "'", pred_path, "': the file has no skin (no predicted rig)");
    ps = g.skeleton;
    pw = g.weights;
    ppos = g.mesh.positions;
  }
  rig::SkeletonMetrics sm = skeleton_scores(ref, ps);
  SkinScores ss = skin_scores(ref, ps, pw, ppos, dopt);
  int nd = 0;
  for (char c : ref.deform) nd += c;
  if (json) {
    JsonObject o;
    o.str("pred", pred_path).str("ref", ref_path).integer("joints_pred", ps.num_joints());
    o.integer("joints_ref", ref.model.skeleton.num_joints()).integer("joints_ref_weighted", nd);
    JsonObject sk;
    sk.boolean("valid", sm.valid).num("cd_j2j", sm.cd_j2j).num("cd_j2b", sm.cd_j2b).num("cd_b2b", sm.cd_b2b);
    o.raw("skeleton", sk.dump());
    JsonObject sko;
    sko.boolean("valid", ss.valid);
    if (ss.valid)
      sko.num("precision", 100 * ss.m.precision).num("recall", 100 * ss.m.recall).num("l1", ss.m.l1)
          .num("deformation_error", ss.deform).integer("vertices", ss.m.rows);
    else
      sko.str("reason", ss.why);
    o.raw("skin", sko.dump());
    std::printf("%s\n", o.dump().c_str());
    return 0;
  }
  std::printf("%s against %s (%d joints, %d carry weight)\n", pred_path.c_str(), ref_path.c_str(),
              ref.model.skeleton.num_joints(), nd);
  if (sm.valid)
    std::printf("  skeleton (%d joints)  CD-J2J %.3f  CD-J2B %.3f  CD-B2B %.3f  (x100, normalised)\n", ps.num_joints(),
                sm.cd_j2j, sm.cd_j2b, sm.cd_b2b);
  else
    std::printf("  skeleton: no bone on one side, no distances\n");
  if (ss.valid)
    std::printf("  skin  P %.2f %%  R %.2f %%  L1 %.4f  deformation error %.4f %% of the diagonal (%lld vertices)\n",
                100 * ss.m.precision, 100 * ss.m.recall, ss.m.l1, ss.deform, (long long)ss.m.rows);
  else
    std::printf("  skin: not scored (%s)\n", ss.why.c_str());
  return 0;
}

// ------------------------------------------------------------------ the geometric table

std::string model_file(const fs::path& dir) {
  std::vector<std::string> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".glb" || ext == ".gltf")) found.push_back(e.path().string());
  }
  std::sort(found.begin(), found.end());
  return found.empty() ? "" : found[0];
}

using Mat3 = std::array<double, 9>;

// Uniform on SO(3) through a uniform unit quaternion (Shoemake's subgroup algorithm).
Mat3 random_rotation(std::mt19937_64& rng) {
  auto u01 = [&] { return double(rng() >> 11) * (1.0 / 9007199254740992.0); };
  double u1 = u01(), u2 = 2 * M_PI * u01(), u3 = 2 * M_PI * u01();
  double a = std::sqrt(1 - u1), b = std::sqrt(u1);
  double x = a * std::sin(u2), y = a * std::cos(u2), z = b * std::sin(u3), w = b * std::cos(u3);
  return {1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
          2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
          2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y)};
}

rig::Vec3 apply(const Mat3& R, const rig::Vec3& p, bool transpose) {
  rig::Vec3 o;
  for (int r = 0; r < 3; ++r) {
    double s = 0;
    for (int c = 0; c < 3; ++c) s += (transpose ? R[size_t(3 * c + r)] : R[size_t(3 * r + c)]) * double(p[size_t(c)]);
    o[size_t(r)] = float(s);
  }
  return o;
}

struct Row {
  std::string name;
  int64_t vertices = 0;
  int joints_ref = 0, joints_weighted = 0, joints_ours = 0;
  rig::SkeletonMetrics sk;
  SkinScores skin;
  double t_skel = 0, t_skin = 0;
  std::vector<double> rot_cd;  // CD-J2J under each rotation (rotated back), -1 when invalid
  std::vector<double> rot_self;  // CD-J2J of the rotated-back skeleton to the unrotated one
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void stats(const std::vector<double>& v, double* mean, double* lo, double* hi, double* sd) {
  *mean = *lo = *hi = *sd = 0;
  if (v.empty()) return;
  *lo = *std::min_element(v.begin(), v.end());
  *hi = *std::max_element(v.begin(), v.end());
  for (double x : v) *mean += x;
  *mean /= double(v.size());
  for (double x : v) *sd += (x - *mean) * (x - *mean);
  *sd = std::sqrt(*sd / double(v.size()));
}

int geometric_table(const std::string& dir, const std::vector<std::string>& only, int rotations, uint64_t seed,
                    const rig::GeometricSkeletonOptions& gopt, const rig::DeformationOptions& dopt, bool json) {
  PUP_CHECK(fs::is_directory(dir), "eval", "--geometric-table '", dir, "': not a directory");
  std::vector<fs::path> dirs;
  if (!only.empty()) {
    for (const std::string& a : only) {
      PUP_CHECK(fs::is_directory(fs::path(dir) / a), "eval", "--assets: got '", a, "', expected a sub-folder of ", dir);
      dirs.push_back(fs::path(dir) / a);
    }
  } else {
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_directory()) dirs.push_back(e.path());
    std::sort(dirs.begin(), dirs.end());
  }
  std::vector<Row> rows;
  for (const fs::path& d : dirs) {
    std::string file = model_file(d);
    if (file.empty()) continue;
    Reference ref = load_reference(file);  // a folder whose model has no skin is an error: it was asked for
    Row r;
    r.name = d.filename().string();
    r.vertices = ref.model.mesh.num_vertices();
    r.joints_ref = ref.model.skeleton.num_joints();
    for (char c : ref.deform) r.joints_weighted += c;
    auto t0 = std::chrono::steady_clock::now();
    rig::Skeleton ours = rig::geometric_skeleton(ref.model.mesh, gopt);
    r.t_skel = seconds_since(t0);
    r.joints_ours = ours.num_joints();
    r.sk = skeleton_scores(ref, ours);
    rig::BoneHeatOptions ho;
    ho.deform = ref.deform;
    t0 = std::chrono::steady_clock::now();
    rig::SkinWeights w = rig::bone_heat(ref.model.mesh, ref.model.skeleton, ho);
    r.t_skin = seconds_since(t0);
    r.skin = skin_scores(ref, ref.model.skeleton, w, ref.model.mesh.positions, dopt);
    std::mt19937_64 rng(seed);
    for (int k = 0; k < rotations; ++k) {
      Mat3 R = random_rotation(rng);
      rig::Mesh m = ref.model.mesh;
      for (rig::Vec3& p : m.positions) p = apply(R, p, false);
      rig::Skeleton s = rig::geometric_skeleton(m, gopt);
      for (rig::Vec3& j : s.joints) j = apply(R, j, true);
      rig::SkeletonMetrics rm = skeleton_scores(ref, s);
      r.rot_cd.push_back(rm.valid ? rm.cd_j2j : -1);
      rig::SkeletonEval self = rig::evaluate_skeleton(
          rig::map_joint_graph(rig::joint_graph(s), ref.frame, false),
          rig::map_joint_graph(rig::joint_graph(ours), ref.frame, true));
      r.rot_self.push_back(self.metrics.valid ? 100 * self.metrics.cd_j2j : -1);
    }
    if (json) {
      JsonObject o;
      o.str("asset", r.name).str("file", file).integer("vertices", r.vertices);
      o.integer("joints_ref", r.joints_ref).integer("joints_ref_weighted", r.joints_weighted).integer("joints_ours", r.joints_ours);
      o.boolean("skeleton_valid", r.sk.valid).num("cd_j2j", r.sk.cd_j2j).num("cd_j2b", r.sk.cd_j2b).num("cd_b2b", r.sk.cd_b2b);
      if (r.skin.valid)
        o.num("precision", 100 * r.skin.m.precision).num("recall", 100 * r.skin.m.recall).num("l1", r.skin.m.l1)
            .num("deformation_error", r.skin.deform);
      o.num("seconds_skeleton", r.t_skel, 4).num("seconds_skin", r.t_skin, 4);
      if (rotations > 0) {
        std::vector<std::string> a, b;  // -1: no skeleton score for that rotation
        for (double x : r.rot_cd) a.push_back(json_number(x));
        for (double x : r.rot_self) b.push_back(json_number(x));
        o.raw("rotations_cd_j2j", json_array(a)).raw("rotations_self_cd_j2j", json_array(b));
      }
      std::printf("%s\n", o.dump().c_str());
      std::fflush(stdout);
    }
    rows.push_back(std::move(r));
  }
  PUP_CHECK(!rows.empty(), "eval", "--geometric-table '", dir, "': no sub-folder holds a .glb or .gltf");
  if (json) return 0;

  std::printf("| asset | verts | J ref (weighted) | J ours | CD-J2J | CD-J2B | CD-B2B | skin P %% | skin R %% | skin L1 | deform %% diag | skeleton s | skin s |\n");
  std::printf("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  double sum[9] = {0};
  int nsk = 0, nskin = 0;
  for (const Row& r : rows) {
    std::printf("| %s | %lld | %d (%d) | %d | ", r.name.c_str(), (long long)r.vertices, r.joints_ref, r.joints_weighted,
                r.joints_ours);
    if (r.sk.valid) {
      std::printf("%.2f | %.2f | %.2f | ", r.sk.cd_j2j, r.sk.cd_j2b, r.sk.cd_b2b);
      sum[0] += r.sk.cd_j2j, sum[1] += r.sk.cd_j2b, sum[2] += r.sk.cd_b2b, ++nsk;
    } else {
      std::printf("- | - | - | ");
    }
    if (r.skin.valid) {
      std::printf("%.1f | %.1f | %.3f | %.3f | ", 100 * r.skin.m.precision, 100 * r.skin.m.recall, r.skin.m.l1, r.skin.deform);
      sum[3] += 100 * r.skin.m.precision, sum[4] += 100 * r.skin.m.recall, sum[5] += r.skin.m.l1, sum[6] += r.skin.deform;
      ++nskin;
    } else {
      std::printf("- | - | - | - | ");
    }
    std::printf("%.2f | %.2f |\n", r.t_skel, r.t_skin);
    sum[7] += r.t_skel, sum[8] += r.t_skin;
  }
  auto mean = [](double s, int n) { return n ? s / n : 0.0; };
  std::printf("| **mean** (%zu assets) | | | | %.2f | %.2f | %.2f | %.1f | %.1f | %.3f | %.3f | %.2f | %.2f |\n", rows.size(),
              mean(sum[0], nsk), mean(sum[1], nsk), mean(sum[2], nsk), mean(sum[3], nskin), mean(sum[4], nskin),
              mean(sum[5], nskin), mean(sum[6], nskin), mean(sum[7], int(rows.size())), mean(sum[8], int(rows.size())));
  if (rotations > 0) {
    std::printf("\nCD-J2J (x100) of the geometric skeleton under %d random rotations (seed %llu), rotated back:\n\n",
                rotations, (unsigned long long)seed);
    std::printf("| asset | CD-J2J unrotated | mean | min | max | std | to the unrotated skeleton (mean) |\n");
    std::printf("|---|---:|---:|---:|---:|---:|---:|\n");
    double msd = 0, mspread = 0, mself = 0;
    int n = 0;
    for (const Row& r : rows) {
      std::vector<double> ok, self;
      for (double x : r.rot_cd)
        if (x >= 0) ok.push_back(x);
      for (double x : r.rot_self)
        if (x >= 0) self.push_back(x);
      double m, lo, hi, sd, ms, a, b, c;
      stats(ok, &m, &lo, &hi, &sd);
      stats(self, &ms, &a, &b, &c);
      if (!r.sk.valid || ok.empty()) {
        std::printf("| %s | - | - | - | - | - | %.2f |\n", r.name.c_str(), ms);
        continue;
      }
      std::printf("| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |\n", r.name.c_str(), r.sk.cd_j2j, m, lo, hi, sd, ms);
      msd += sd, mspread += hi - lo, mself += ms, ++n;
    }
    if (n)
      std::printf("| **mean** (%d with a skeleton score) | | | | max - min %.2f | %.2f | %.2f |\n", n, mspread / n, msd / n,
                  mself / n);
  }
  return 0;
}

}  // namespace

int run_eval(int argc, char** argv) {
  std::string pred, ref, table, truth, clip;
  std::vector<std::string> only;
  int rotations = 0;
  uint64_t seed = 0;
  bool json = false;
  rig::GeometricSkeletonOptions gopt;
  rig::DeformationOptions dopt;
  int rc = parse_or_usage(kUsage, [&] {
    OptionParser p("eval", argc, argv);
    while (p.next()) {
      if (p.is("--ref")) {
        ref = p.value();
      } else if (p.is("--ground-truth")) {
        truth = p.value();
      } else if (p.is("--clip")) {
        clip = p.value();
      } else if (p.is("--geometric-table")) {
        table = p.value();
      } else if (p.is("--assets")) {
        only = p.list_value();
      } else if (p.is("--rotations")) {
        rotations = int(p.int_value(0, 1000));
      } else if (p.is("--poses")) {
        dopt.poses = int(p.int_value(1, 100000));
      } else if (!geometric_option(p, gopt)) {
        p.unknown();
      }
    }
    if (p.help) return false;
    json = p.json;
    if (p.seed) seed = dopt.seed = *p.seed;
    if (!table.empty()) {
      p.expect_positional(0, 0, "no positional argument with --geometric-table");
      if (!ref.empty()) p.fail("--ref and --geometric-table are two different forms");
    } else if (!truth.empty()) {
      p.expect_positional(1, 1, "one animated GLB");
      if (!ref.empty()) p.fail("--ref and --ground-truth are two different forms");
      pred = p.positional[0];
    } else {
      p.expect_positional(1, 1, "one predicted rig (.glb/.gltf or rig .txt)");
      if (ref.empty()) p.fail("needs --ref <artist.glb> (or --ground-truth <case> for an animation)");
      if (rotations > 0) p.fail("--rotations goes with --geometric-table");
      pred = p.positional[0];
    }
    return true;
  });
  if (rc >= 0) return rc;
  if (!table.empty()) return geometric_table(table, only, rotations, seed, gopt, dopt, json);
  if (!truth.empty()) return eval_animation(pred, truth, clip, json);
  return eval_pair(pred, ref, json, dopt);
}

}  // namespace pup::cli
