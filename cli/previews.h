#pragma once
// `--preview DIR` of rig/skeleton/skin: front.png and side.png (the mesh with the skeleton drawn
// over it) and heat_<joint>.png per selected joint, front and side side by side with the joint's
// name (skipped when there are no weights).
#include <string>
#include <vector>

#include "anim/preview.h"
#include "cli/options.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::cli {

struct PreviewRequest {
  std::string dir;                  // created when missing; empty = no previews
  std::vector<std::string> joints;  // names; empty = the 4 joints with the most weight
  int size = 512;
  std::vector<std::string> inputs;  // files the previews must not replace
};

// An RGB preview image written as PNG (atomically, never over `inputs`).
void save_png(const anim::RgbImage& img, const std::string& path, const std::vector<std::string>& inputs);

// Consumes --preview DIR and --preview-joints a,b when they are the parser's current option.
bool preview_option(OptionParser& p, PreviewRequest& req);

// The paths written, in order. Throws pup::Error (exit 2) for a joint name the skeleton lacks.
std::vector<std::string> write_previews(const PreviewRequest& req, const rig::Mesh& mesh, const rig::Skeleton& s,
                                        const rig::SkinWeights* weights, const std::string& where);

}  // namespace pup::cli
