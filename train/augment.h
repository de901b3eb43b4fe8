#pragma once
// Training-time augmentation of a prepared sample, in the mesh's frame, before the trainers
// normalise it the way inference normalises an input:
//
//   pose       with probability pose_prob the skeleton is posed: every joint with probability
//              joint_prob turns about a uniform random axis by a uniform angle in
//              [-max_angle, max_angle] (local frames, composed down the tree), and the mesh follows
//              by linear blend skinning with its own weights. The sample points move with the
//              weights of their nearest vertex (the same LBS), normals with the blended rotation.
//   geometry   a rotation about the up axis (y) within +-rotate_deg, an isotropic scale in
//              [scale_min, scale_max] and a shift within +-shift times the longest bbox side.
//
// Every draw comes from the Generator handed in, so a sample's augmentation is a pure function of
// its seed.
#include <vector>

#include "core/rng.h"
#include "rig/normalization.h"
#include "train/config.h"
#include "train/dataset.h"

namespace pup::train {

struct AugmentOptions {
  double pose_prob = 0.5;
  double joint_prob = 0.3;
  double max_angle_deg = 60;
  double rotate_deg = 0;
  double scale_min = 1, scale_max = 1;
  double shift = 0;
  bool enabled() const { return pose_prob > 0 || rotate_deg > 0 || scale_min != 1 || scale_max != 1 || shift > 0; }
};
// Keys pose_prob, joint_prob, max_angle_deg, rotate_deg, scale_min, scale_max, shift.
AugmentOptions augment_options_from(const FlatConfig& c, const AugmentOptions& base = {});
AugmentOptions no_augmentation();

struct AugmentedSample {
  std::vector<rig::Vec3d> points, normals;  // [K]
  std::vector<rig::Vec3d> vertices;         // [V]
  std::vector<rig::Vec3d> joints;           // [J]
  bool posed = false;
};

AugmentedSample augment(const PreparedSample& s, const AugmentOptions& o, Generator& gen);

// Generator seed for sample slot `slot` of micro-batch `micro` at optimizer step `step`: the
// augmentation of a run is reproducible from (seed, step) alone, which is what exact resume needs.
uint64_t sample_seed(uint64_t seed, int64_t step, int64_t micro, int64_t slot);

}  // namespace pup::train
