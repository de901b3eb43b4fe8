#pragma once
// Wavefront OBJ beyond read_obj (declared in io/mesh_io.h): the MTL material library on its own.
#include <string>
#include <vector>

#include "rig/mesh.h"

namespace pup::io {

// Parses an .mtl file: appends its materials to `materials` and the textures (map_Kd) it names to
// `images` (bytes loaded when the file exists next to the .mtl, else a warning). Images already in
// `images` with the same name are reused.
void read_mtl(const std::string& path, std::vector<rig::Material>* materials,
              std::vector<rig::Image>* images, std::vector<std::string>* warnings);

}  // namespace pup::io
