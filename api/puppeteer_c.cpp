// The C API: thin wrappers over puppeteer.h that keep the last error message per thread.
#include "puppeteer/puppeteer_c.h"

#include <memory>
#include <string>

#include "puppeteer/puppeteer.h"

struct pup_mesh {
  puppeteer::Mesh mesh;
};
struct pup_rig {
  puppeteer::Rig rig;
};

namespace {

thread_local std::string g_last_error;

int fail(puppeteer::StatusCode code, std::string message) noexcept {
  try {
    g_last_error = std::move(message);
  } catch (...) {
    g_last_error.clear();  // no memory for the message: the status still tells
  }
  return int(code);
}

// The wrappers build std::strings and std::functions, which can throw; nothing may reach C.
template <class F>
int c_guard(const char* where, F&& body) noexcept {
  try {
    return body();
  } catch (const std::exception& e) {
    return fail(puppeteer::StatusCode::Internal, std::string("[") + where + "] " + e.what());
  } catch (...) {
    return fail(puppeteer::StatusCode::Internal, "unknown exception");
  }
}

int finish(const puppeteer::Status& s) {
  if (s.ok()) return PUP_OK;
  return fail(s.code(), s.message());
}

puppeteer::RigOptions to_cpp(const pup_rig_options* o) {
  puppeteer::RigOptions r;
  if (!o) return r;
  r.joints = o->joints;
  r.detail = o->detail == PUP_DETAIL_LOW    ? puppeteer::Detail::Low
             : o->detail == PUP_DETAIL_HIGH ? puppeteer::Detail::High
                                            : puppeteer::Detail::Medium;
  r.symmetry = o->symmetry != 0;
  r.threads = o->threads;
  r.max_influences = o->max_influences;
  if (o->progress) {
    pup_progress_fn fn = o->progress;
    void* user = o->user;
    r.progress = [fn, user](const std::string& stage, float f) { return fn(user, stage.c_str(), f) != 0; };
  }
  if (o->log) {
    pup_log_fn fn = o->log;
    void* user = o->user;
    r.log = [fn, user](puppeteer::LogLevel l, const std::string& m) {
      fn(user, l == puppeteer::LogLevel::Warning ? 1 : 0, m.c_str());
    };
  }
  return r;
}

// new can throw; nothing may escape into C.
template <class T, class... A>
T* make(A&&... a) noexcept {
  try {
    return new T{std::forward<A>(a)...};
  } catch (...) {
    return nullptr;
  }
}

#define PUP_C_REQUIRE(cond, where, what) \
  if (!(cond)) return fail(puppeteer::StatusCode::InvalidInput, std::string("[") + where + "] " + what)

}  // namespace

extern "C" {

void pup_rig_options_init(pup_rig_options* o) {
  if (!o) return;
  puppeteer::RigOptions d;
  o->joints = d.joints;
  o->detail = PUP_DETAIL_MEDIUM;
  o->symmetry = d.symmetry ? 1 : 0;
  o->threads = d.threads;
  o->max_influences = d.max_influences;
  o->progress = nullptr;
  o->log = nullptr;
  o->user = nullptr;
}

const char* pup_version(void) { return puppeteer::version(); }
const char* pup_last_error(void) { return g_last_error.c_str(); }

int pup_mesh_load(const char* path, pup_mesh** out) {
  return c_guard("pup_mesh_load", [&]() -> int {
    PUP_C_REQUIRE(path && out, "pup_mesh_load", "path and out must not be NULL");
    *out = nullptr;
    auto r = puppeteer::load_mesh(path);
    if (!r.ok()) return finish(r.status());
    *out = make<pup_mesh>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_mesh_load] out of memory");
    return PUP_OK;
  });
}

void pup_mesh_free(pup_mesh* m) { delete m; }
int64_t pup_mesh_num_vertices(const pup_mesh* m) { return m ? m->mesh.num_vertices() : 0; }
int64_t pup_mesh_num_triangles(const pup_mesh* m) { return m ? m->mesh.num_triangles() : 0; }
const float* pup_mesh_positions(const pup_mesh* m) {
  return m && !m->mesh.positions.empty() ? m->mesh.positions[0].data() : nullptr;
}

int pup_rig_geometric(const pup_mesh* mesh, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_rig_geometric", [&]() -> int {
    PUP_C_REQUIRE(mesh && out, "pup_rig_geometric", "mesh and out must not be NULL");
    *out = nullptr;
    auto r = puppeteer::rig_geometric(mesh->mesh, to_cpp(options));
    if (!r.ok()) return finish(r.status());
    *out = make<pup_rig>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_rig_geometric] out of memory");
    return PUP_OK;
  });
}

int pup_rig_neural(const pup_mesh* mesh, const char* skeleton_weights, const char* skin_weights,
                   const char* precision, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_rig_neural", [&]() -> int {
    PUP_C_REQUIRE(mesh && out && skeleton_weights && skin_weights, "pup_rig_neural",
                  "mesh, both checkpoint paths and out must not be NULL");
    *out = nullptr;
    puppeteer::RigOptions ro = to_cpp(options);
    puppeteer::NeuralRigOptions no;
    no.skeleton_weights = skeleton_weights;
    no.skin_weights = skin_weights;
    if (precision) no.precision = precision;
    no.threads = ro.threads;
    no.progress = ro.progress;
    no.log = ro.log;
    auto r = puppeteer::rig_neural(mesh->mesh, no);
    if (!r.ok()) return finish(r.status());
    *out = make<pup_rig>(std::move(r).value());
    if (!*out) return fail(puppeteer::StatusCode::Internal, "[pup_rig_neural] out of memory");
    return PUP_OK;
  });
}

int pup_skin_geometric(const pup_mesh* mesh, int32_t num_joints, const float* joints, const int32_t* parents,
                       const char* const* names, const pup_rig_options* options, pup_rig** out) {
  return c_guard("pup_skin_geometric", [&]() -> int {
    PUP_C_REQUIRE(mesh && out && joints && parents, "pup_skin_geometric",
                  "mesh, joints, parents and out must not be NULL");
    PUP_C_REQUIRE(num_joints > 0, "pup_skin_geometric", "num_joints: got " + std::to_string(num_joints) + ", expected > 0");
    *out = nullptr;
    std::unique_ptr<pup_rig> rig(make<pup_rig>());
    if (!rig) return fail(puppeteer::StatusCode::Internal, "[pup_skin_geometric] out of memory");
    puppeteer::Skeleton& s = rig->rig.skeleton;
    for (int32_t j = 0; j < num_joints; ++j) {
      s.joints.push_back({joints[3 * j], joints[3 * j + 1], joints[3 * j + 2]});
      s.parents.push_back(parents[j]);
      s.names.push_back(names && names[j] ? std::string(names[j]) : "joint_" + std::to_string(j));
    }
    puppeteer::RigOptions ro = to_cpp(options);
    puppeteer::SkinOptions so;
    so.threads = ro.threads;
    so.max_influences = options ? options->max_influences : so.max_influences;
    so.progress = ro.progress;
    so.log = ro.log;
    auto r = puppeteer::skin_geometric(mesh->mesh, rig->rig.skeleton, so);
    if (!r.ok()) return finish(r.status());
    rig->rig.weights = std::move(r).value();
    *out = rig.release();
    return PUP_OK;
  });
}

void pup_rig_free(pup_rig* r) { delete r; }
int32_t pup_rig_num_joints(const pup_rig* r) { return r ? r->rig.skeleton.num_joints() : 0; }
const char* pup_rig_joint_name(const pup_rig* r, int32_t j) {
  if (!r || j < 0 || j >= r->rig.skeleton.num_joints()) return nullptr;
  return r->rig.skeleton.names[size_t(j)].c_str();
}
int32_t pup_rig_joint_parent(const pup_rig* r, int32_t j) {
  if (!r || j < 0 || j >= r->rig.skeleton.num_joints()) return -1;
  return r->rig.skeleton.parents[size_t(j)];
}
int pup_rig_joint_position(const pup_rig* r, int32_t j, float xyz[3]) {
  PUP_C_REQUIRE(r && xyz, "pup_rig_joint_position", "rig and xyz must not be NULL");
  PUP_C_REQUIRE(j >= 0 && j < r->rig.skeleton.num_joints(), "pup_rig_joint_position",
                "joint: got " + std::to_string(j) + ", expected 0.." + std::to_string(r->rig.skeleton.num_joints() - 1));
  for (int k = 0; k < 3; ++k) xyz[k] = r->rig.skeleton.joints[size_t(j)][size_t(k)];
  return PUP_OK;
}
int64_t pup_rig_num_vertices(const pup_rig* r) { return r ? r->rig.weights.num_vertices : 0; }
const float* pup_rig_weights(const pup_rig* r) { return r && !r->rig.weights.w.empty() ? r->rig.weights.w.data() : nullptr; }

int pup_write_rigged_glb(const char* path, const pup_mesh* mesh, const pup_rig* rig, int influences) {
  return c_guard("pup_write_rigged_glb", [&]() -> int {
    PUP_C_REQUIRE(path && mesh && rig, "pup_write_rigged_glb", "path, mesh and rig must not be NULL");
    puppeteer::WriteOptions o;
    if (influences > 0) o.influences = influences;
    return finish(puppeteer::write_rigged_glb(path, mesh->mesh, rig->rig, o));
  });
}

int pup_write_rig_txt(const char* path, const pup_mesh* mesh, const pup_rig* rig) {
  return c_guard("pup_write_rig_txt", [&]() -> int {
    PUP_C_REQUIRE(path && mesh && rig, "pup_write_rig_txt", "path, mesh and rig must not be NULL");
    return finish(puppeteer::write_rig_txt(path, mesh->mesh, rig->rig));
  });
}

}  // extern "C"
