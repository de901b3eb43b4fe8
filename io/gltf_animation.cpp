// Animation sampling for the glTF reader: the channels' keys are evaluated (LINEAR, STEP,
// CUBICSPLINE) at common times, the node tree is posed, and each joint's skinning transform is
// re-expressed on the skeleton's axis-aligned rest frames (rig/animation.h).
#include "io/gltf_internal.h"

namespace pup::io::gltf {

namespace {

struct Channel {
  int node;
  int path;  // 0 translation, 1 rotation, 2 scale
  int interp;  // 0 LINEAR, 1 STEP, 2 CUBICSPLINE
  std::vector<double> t;
  Accessor out;
};

std::array<double, 4> sample(const Channel& c, double time) {
  int n = c.path == 1 ? 4 : 3;
  size_t k = c.t.size();
  auto value = [&](size_t key) {
    std::array<double, 4> r{0, 0, 0, 0};
    size_t row = c.interp == 2 ? key * 3 + 1 : key;
    for (int i = 0; i < n; ++i) r[size_t(i)] = c.out.at(int64_t(row), i);
    return r;
  };
  if (time <= c.t[0] || k == 1) return value(0);
  if (time >= c.t[k - 1]) return value(k - 1);
  size_t hi = size_t(std::upper_bound(c.t.begin(), c.t.end(), time) - c.t.begin());
  size_t lo = hi - 1;
  double dt = c.t[hi] - c.t[lo];
  double u = dt > 0 ? (time - c.t[lo]) / dt : 0;
  std::array<double, 4> a = value(lo), b = value(hi), r{0, 0, 0, 0};
  if (c.interp == 1) return a;
  if (c.interp == 2) {
    // Hermite spline: value(lo), out-tangent(lo), in-tangent(hi), value(hi), tangents scaled by dt.
    double u2 = u * u, u3 = u2 * u;
    double h00 = 2 * u3 - 3 * u2 + 1, h10 = u3 - 2 * u2 + u, h01 = -2 * u3 + 3 * u2, h11 = u3 - u2;
    for (int i = 0; i < n; ++i) {
      double m0 = c.out.at(int64_t(lo * 3 + 2), i) * dt, m1 = c.out.at(int64_t(hi * 3), i) * dt;
      r[size_t(i)] = h00 * a[size_t(i)] + h10 * m0 + h01 * b[size_t(i)] + h11 * m1;
    }
    return r;
  }
  if (c.path == 1) {
    rig::Quat q = rig::quat_slerp({float(a[0]), float(a[1]), float(a[2]), float(a[3])},
                                  {float(b[0]), float(b[1]), float(b[2]), float(b[3])}, float(u));
    return {q[0], q[1], q[2], q[3]};
  }
  for (int i = 0; i < n; ++i) r[size_t(i)] = a[size_t(i)] + u * (b[size_t(i)] - a[size_t(i)]);
  return r;
}

}  // namespace

bool sample_animation(const Access& acc, const NodeTree& nodes, const rig::Skeleton& sk,
                      const std::vector<int32_t>& joint_node, const std::vector<rig::Mat4>& inverse_bind,
                      int index, float fps, rig::AnimationClip* out, std::vector<std::string>* warnings) {
  const tinygltf::Model& g_ = acc.model();
  const tinygltf::Animation& an = g_.animations[size_t(index)];
  auto bad = [&](const auto&... parts) { acc.bad(parts...); };
  auto warn = [&](const std::string& w) { warnings->push_back(w); };
  std::string w = str("animation ", index, " ('", an.name, "')");
  std::vector<Channel> chans;
  int kinds[3] = {0, 0, 0};
  for (size_t ci = 0; ci < an.channels.size(); ++ci) {
    const auto& ch = an.channels[ci];
    std::string cw = str(w, " channel ", ci);
    int path = ch.target_path == "translation" ? 0 : ch.target_path == "rotation" ? 1 : ch.target_path == "scale" ? 2 : -1;
    if (path < 0) continue;  // morph weights: not kept
    if (ch.target_node < 0) continue;  // targets defined by extensions
    if (size_t(ch.target_node) >= g_.nodes.size()) bad(cw, " target node: got ", ch.target_node, ", expected < ", g_.nodes.size());
    if (ch.sampler < 0 || size_t(ch.sampler) >= an.samplers.size())
      bad(cw, " sampler index: got ", ch.sampler, ", expected < ", an.samplers.size());
    const auto& s = an.samplers[size_t(ch.sampler)];
    Channel c;
    c.node = ch.target_node;
    c.path = path;
    c.interp = s.interpolation == "STEP" ? 1 : s.interpolation == "CUBICSPLINE" ? 2 : 0;
    ++kinds[c.interp];
    Accessor in = acc.accessor(s.input, cw + " input", {TINYGLTF_TYPE_SCALAR});
    if (in.count < 1) bad(cw, " input has no keyframes");
    c.t = in.v;
    for (size_t i = 0; i < c.t.size(); ++i) {
      if (!std::isfinite(c.t[i])) bad(cw, " key time ", i, " is not finite");
      if (i > 0 && c.t[i] < c.t[i - 1]) bad(cw, " key time ", i, ": got ", c.t[i], ", expected >= ", c.t[i - 1]);
    }
    c.out = acc.accessor(s.output, cw + " output", {path == 1 ? TINYGLTF_TYPE_VEC4 : TINYGLTF_TYPE_VEC3});
    int64_t need = in.count * (c.interp == 2 ? 3 : 1);
    if (c.out.count < need) bad(cw, " output count: got ", c.out.count, ", expected ", need);
    for (double x : c.out.v)
      if (!std::isfinite(x)) bad(cw, " output has a non-finite value");
    chans.push_back(std::move(c));
  }
  if (chans.empty()) return false;
  if (kinds[1] > 0 && kinds[0] + kinds[2] > 0)
    warn(w + ": mixes STEP with smooth channels; sampled at the keys and played as LINEAR");
  std::vector<double> times;
  double t0 = 1e300, t1 = -1e300;
  for (const Channel& c : chans) {
    t0 = std::min(t0, c.t.front());
    t1 = std::max(t1, c.t.back());
  }
  if (fps > 0) {
    double step = 1.0 / double(fps);
    int64_t n = int64_t(std::floor((t1 - t0) / step + 1e-6)) + 1;
    if (n > 1000000) bad(w, ": ", n, " frames at ", fps, " fps");
    for (int64_t i = 0; i < n; ++i) times.push_back(t0 + double(i) * step);
    if (t1 - times.back() > 1e-6) times.push_back(t1);
  } else {
    for (const Channel& c : chans) times.insert(times.end(), c.t.begin(), c.t.end());
    std::sort(times.begin(), times.end());
    std::vector<double> u;
    for (double t : times)
      if (u.empty() || t - u.back() > 1e-5) u.push_back(t);  // float keys of the same instant
    times = std::move(u);
  }
  // Per-frame local TRS of every node (rest TRS, overridden by the channels).
  size_t nn = g_.nodes.size();
  struct Trs {
    std::array<double, 3> t{0, 0, 0}, s{1, 1, 1};
    std::array<double, 4> q{0, 0, 0, 1};
    bool matrix = false;
  };
  std::vector<Trs> rest(nn);
  for (size_t i = 0; i < nn; ++i) {
    const auto& nd = g_.nodes[i];
    if (nd.matrix.size() == 16) {
      rest[i].matrix = true;
      continue;
    }
    if (nd.translation.size() == 3) rest[i].t = {nd.translation[0], nd.translation[1], nd.translation[2]};
    if (nd.rotation.size() == 4) rest[i].q = {nd.rotation[0], nd.rotation[1], nd.rotation[2], nd.rotation[3]};
    if (nd.scale.size() == 3) rest[i].s = {nd.scale[0], nd.scale[1], nd.scale[2]};
  }
  int32_t nj = sk.num_joints();
  rig::AnimationClip clip;
  clip.name = an.name.empty() ? "animation_" + std::to_string(index) : an.name;
  clip.num_joints = nj;
  clip.interpolation = kinds[1] > 0 && kinds[0] + kinds[2] == 0 ? "STEP" : "LINEAR";
  double shift = times.front() < 0 ? -times.front() : 0.0;
  if (shift > 0) warn(w + str(": keys start at ", times.front(), " s; shifted to 0"));
  std::vector<Md> world(nn);
  std::vector<Md> wj(static_cast<size_t>(nj));
  bool degenerate_warned = false;
  for (double time : times) {
    std::vector<Trs> cur = rest;
    for (const Channel& c : chans) {
      auto v = sample(c, time);
      Trs& x = cur[size_t(c.node)];
      if (x.matrix) continue;  // glTF forbids animating matrix nodes
      if (c.path == 0) x.t = {v[0], v[1], v[2]};
      else if (c.path == 1) x.q = {v[0], v[1], v[2], v[3]};
      else x.s = {v[0], v[1], v[2]};
    }
    for (int i : nodes.order) {
      const auto& nd = g_.nodes[size_t(i)];
      Md local;
      if (cur[size_t(i)].matrix) {
        for (int k = 0; k < 16; ++k) local[size_t(k)] = nd.matrix[size_t(k)];
      } else {
        local = md_trs(cur[size_t(i)].t, cur[size_t(i)].q, cur[size_t(i)].s);
      }
      world[size_t(i)] = nodes.parent[size_t(i)] < 0 ? local : md_mul(world[size_t(nodes.parent[size_t(i)])], local);
    }
    clip.times.push_back(float(time + shift));
    for (int32_t j = 0; j < nj; ++j) {
      // The skinning matrix world * IBM is what the file means; re-express it on a joint frame
      // that is axis-aligned at the joint in the rest pose: world' = world * IBM * T(joint).
      Md skin = md_mul(world[size_t(joint_node[size_t(j)])], md_from(inverse_bind[size_t(j)]));
      const rig::Vec3& p = sk.joints[size_t(j)];
      Md tp = md_identity();
      tp[12] = p[0], tp[13] = p[1], tp[14] = p[2];
      wj[size_t(j)] = md_mul(skin, tp);
      int32_t par = sk.parents[size_t(j)];
      Md local = wj[size_t(j)];
      if (par >= 0) {
        Md inv_par;
        if (md_try_inverse(wj[size_t(par)], &inv_par)) {
          local = md_mul(inv_par, wj[size_t(j)]);
        } else {
          // A parent scaled to nothing (a "hide" animation): keep the child's offset and its
          // own world rotation and scale; the collapsed parent hides it anyway.
          for (int k = 12; k < 15; ++k) local[size_t(k)] -= wj[size_t(par)][size_t(k)];
          if (!degenerate_warned) warn(w + ": a joint is scaled to zero; its children are approximated");
          degenerate_warned = true;
        }
      }
      rig::Vec3 t, s;
      rig::Quat q;
      rig::decompose_trs(mf_from(local), &t, &q, &s);
      clip.translations.push_back(t);
      clip.rotations.push_back(q);
      clip.scales.push_back(s);
    }
  }
  // Keep consecutive quaternions in one hemisphere so LINEAR playback takes the short way.
  for (int32_t j = 0; j < nj; ++j)
    for (int32_t t = 1; t < clip.num_frames(); ++t) {
      rig::Quat& q = clip.rotation(t, j);
      const rig::Quat& p = clip.rotation(t - 1, j);
      if (q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3] * p[3] < 0)
        for (float& x : q) x = -x;
    }
  *out = std::move(clip);
  return true;
}

}  // namespace pup::io::gltf
