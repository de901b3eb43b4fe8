#pragma once
// RigNet rig text files, the reference's exchange format between its stages:
//   joints <name> <x> <y> <z>       one per joint; their order is the file's joint numbering
//   root <name>
//   hier <parent> <child>           one per non-root joint
//   skin <vertex> <joint> <w> [<joint> <w> ...]   vertex = index in the OBJ's 'v' order
// Blank lines and '#' comments are tolerated (several reference parsers crash on blank lines).
#include <string>
#include <vector>

#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::io {

struct RigTxt {
  rig::Skeleton skeleton;           // parents first
  std::vector<int32_t> file_joint;  // [J] skeleton joint -> its 'joints' line's position (0-based)
  rig::SkinWeights weights;         // [V, J] skeleton order, as written (not renormalised); 0 x 0 without skin lines
  bool has_skin() const { return weights.num_vertices > 0; }
};

// `num_vertices` >= 0 checks skin vertex indices against the mesh and sizes the weights to it;
// -1 sizes them to the largest index + 1. Errors name the file and the line.
RigTxt read_rig_txt(const std::string& path, int64_t num_vertices = -1);

struct RigTxtWriteOptions {
  std::vector<std::string> inputs;  // files the output must not replace
};

// Joints with %.8f, weights with %.6f as the reference writes them; influences that print as
// zero are left out, and vertices without weight get no skin line. `weights` may be null (a
// skeleton-only file, like the skeleton stage's output). Names with whitespace get '_'.
void write_rig_txt(const std::string& path, const rig::Skeleton& skeleton, const rig::SkinWeights* weights,
                   const RigTxtWriteOptions& opts = {});
std::string format_rig_txt(const rig::Skeleton& skeleton, const rig::SkinWeights* weights);

// Weights per vertex of the file's own numbering (Mesh::file_vertex; the first mesh vertex of
// each file vertex wins), which is what RigNet skin lines index. Identity when file_vertex is empty.
rig::SkinWeights weights_by_file_vertex(const rig::Mesh& mesh, const rig::SkinWeights& weights);

}  // namespace pup::io
