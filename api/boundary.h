#pragma once
// What every embedding-API entry point does at its edge: run the job with the caller's thread
// count, and turn whatever it throws into a Status, so no exception crosses into user code.
#include <omp.h>

#include <exception>
#include <new>
#include <string>

#include "core/allocator.h"
#include "core/error.h"
#include "puppeteer/puppeteer.h"

namespace puppeteer::detail {

// Thrown from inside a job when the progress callback asks to stop; only the boundary sees it.
struct Cancelled {};

// omp_set_num_threads changes the calling thread's setting only; restoring it keeps the call
// free of side effects for the embedding program.
class ThreadScope {
 public:
  explicit ThreadScope(int threads) : saved_(omp_get_max_threads()), set_(threads > 0) {
    if (set_) omp_set_num_threads(threads);
  }
  ~ThreadScope() {
    if (set_) omp_set_num_threads(saved_);
  }
  ThreadScope(const ThreadScope&) = delete;
  ThreadScope& operator=(const ThreadScope&) = delete;

 private:
  int saved_;
  bool set_;
};

inline void report(const ProgressFn& progress, const char* stage, float fraction) {
  if (progress && !progress(stage, fraction)) throw Cancelled{};
}

// The rig's skeleton is valid and its weights are [V, J] for `mesh`.
inline void check_rig(const Mesh& mesh, const Rig& rig, const char* where) {
  pup::rig::validate(rig.skeleton, where);
  PUP_CHECK(rig.weights.num_vertices == mesh.num_vertices() && rig.weights.num_joints == rig.skeleton.num_joints(),
            where, "weights: got [", rig.weights.num_vertices, ", ", rig.weights.num_joints, "], expected [",
            mesh.num_vertices(), ", ", rig.skeleton.num_joints(), "]");
  PUP_CHECK(rig.weights.w.size() == size_t(rig.weights.num_vertices) * size_t(rig.weights.num_joints), where,
            "weights: got ", rig.weights.w.size(), " values, expected ",
            rig.weights.num_vertices * rig.weights.num_joints);
}

// Runs `job` (returning Status) and maps exceptions; a throwing user callback is caught too.
template <class F>
Status guarded(const char* where, F&& job) {
  try {
    return job();
  } catch (const Cancelled&) {
    return Status(StatusCode::Cancelled, std::string("[") + where + "] cancelled by the progress callback");
  } catch (const pup::MemoryLimitError& e) {
    return Status(StatusCode::ResourceExhausted, e.what());
  } catch (const pup::Error& e) {
    return Status(StatusCode::InvalidInput, e.what());
  } catch (const std::bad_alloc&) {
    return Status(StatusCode::Internal, std::string("[") + where + "] out of memory");
  } catch (const std::exception& e) {
    return Status(StatusCode::Internal, std::string("[") + where + "] " + e.what());
  } catch (...) {
    return Status(StatusCode::Internal, std::string("[") + where + "] unknown exception");
  }
}

}  // namespace puppeteer::detail
