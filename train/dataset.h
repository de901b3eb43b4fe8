#pragma once
// Training data: rigged assets read from a folder (glTF/GLB with a skin, or RigNet txt + OBJ pairs),
// reduced to the joints that carry weight, sampled once into the point clouds both models see
// (the inference preprocessing: watertight shell, area-weighted samples with face normals), with
// every sample point given the weights of its nearest mesh vertex. Prepared samples are cached on
// disk as safetensors keyed by the file and the options, so a second run skips the shell.
//
// A PreparedSample stays in the mesh's own frame: the trainers pose it, transform it and then
// normalise it exactly as inference normalises an input mesh (see skeleton_trainer.h, skin_trainer.h).
#include <cstdint>
#include <string>
#include <vector>

#include "core/tensor.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::train {

struct RiggedAsset {
  std::string name;    // file stem
  std::string source;  // path
  rig::Mesh mesh;
  rig::Skeleton skeleton;    // joints with weight only, parents first
  rig::SkinWeights weights;  // [V, J] rows renormalised (unweighted rows stay zero)
};

// .glb / .gltf (ground-truth joints from the inverse bind matrices, see io/gltf.h) or a RigNet
// .txt whose OBJ has the same stem. Throws when the file has no skin or no weighted joint.
RiggedAsset load_rigged_asset(const std::string& path);

// Joints without any weight are removed; each kept joint hangs from its nearest kept ancestor, and
// kept roots after the first hang from the first (the skeleton stays one tree). Weights renormalised.
void keep_weighted_joints(rig::Skeleton& s, rig::SkinWeights& w);

// Every .glb/.gltf below `dir`, and every .txt with an .obj of the same stem, sorted by path.
std::vector<std::string> list_assets(const std::string& dir);

struct DataOptions {
  int64_t num_points = 8192;
  bool watertight = true;   // sample the marching-cubes shell like inference; false: the mesh itself
  int64_t resolution = 128; // shell grid
  uint64_t seed = 0;        // sampling; each asset mixes in its name
  std::string cache_dir;    // empty: no cache
  int64_t max_joints = 0;   // > 0: assets with more weighted joints are skipped (reported)
};

struct PreparedSample {
  std::string name;
  Tensor points;         // f32 [K, 3] surface samples, mesh frame
  Tensor normals;        // f32 [K, 3] unit face normals of the sampled surface
  Tensor point_weights;  // f32 [K, J] weights of the nearest mesh vertex
  Tensor vertices;       // f32 [V, 3]
  Tensor triangles;      // i64 [F, 3]
  Tensor vertex_weights; // f32 [V, J]
  Tensor joints;         // f32 [J, 3] mesh frame
  Tensor parents;        // i64 [J], -1 for the root, parents first
  int64_t num_joints() const { return joints.size(0); }
  rig::Skeleton skeleton() const;  // joint<i> names
};

PreparedSample prepare_sample(const RiggedAsset& a, const DataOptions& o);
// The cache entry's tensors (and back); the name travels in the metadata.
void write_prepared(const std::string& path, const PreparedSample& s);
PreparedSample read_prepared(const std::string& path);

// Nearest point of `to` for every point of `from` (brute force, ties to the lower index).
std::vector<int32_t> nearest_indices(const std::vector<rig::Vec3>& from, const std::vector<rig::Vec3>& to);

class Dataset {
 public:
  Dataset() = default;
  // Reads and prepares every asset of list_assets(dir) (or the given files), in order.
  Dataset(const std::string& dir, const DataOptions& o);
  Dataset(const std::vector<std::string>& files, const DataOptions& o);

  int64_t size() const { return int64_t(samples_.size()); }
  const PreparedSample& operator[](int64_t i) const { return samples_.at(size_t(i)); }
  const std::vector<std::string>& skipped() const { return skipped_; }  // "path: reason"
  int64_t cache_hits() const { return cache_hits_; }
  void add(PreparedSample s) { samples_.push_back(std::move(s)); }  // samples made elsewhere (tests, tools)

 private:
  void load(const std::vector<std::string>& files, const DataOptions& o);
  std::vector<PreparedSample> samples_;
  std::vector<std::string> skipped_;
  int64_t cache_hits_ = 0;
};

}  // namespace pup::train
