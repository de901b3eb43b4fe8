#include "io/mesh_io.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/gltf.h"

namespace pup::io {

const char* format_name(MeshFormat f) {
  switch (f) {
    case MeshFormat::Gltf: return "glTF";
    case MeshFormat::Glb: return "GLB";
    case MeshFormat::Obj: return "OBJ";
    case MeshFormat::Ply: return "PLY";
    case MeshFormat::Stl: return "STL";
    case MeshFormat::Unknown: break;
  }
  return "unknown";
}

MeshFormat detect_mesh_format(const std::string& path) {
  uint8_t head[84] = {0};
  size_t n = 0;
  uint64_t size = 0;
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    n = std::fread(head, 1, sizeof head, f);
    if (std::fseek(f, 0, SEEK_END) == 0) size = uint64_t(std::ftell(f));
    std::fclose(f);
  }
  if (n >= 4 && std::memcmp(head, "glTF", 4) == 0) return MeshFormat::Glb;
  if (n >= 4 && std::memcmp(head, "ply", 3) == 0 && (head[3] == '\n' || head[3] == '\r')) return MeshFormat::Ply;
  if (n >= 84) {
    uint32_t tris;
    std::memcpy(&tris, head + 80, 4);
    if (size == 84 + 50 * uint64_t(tris)) return MeshFormat::Stl;
  }
  std::string e = lower_extension(path);
  if (e == ".glb") return MeshFormat::Glb;
  if (e == ".gltf") return MeshFormat::Gltf;
  if (e == ".obj") return MeshFormat::Obj;
  if (e == ".ply") return MeshFormat::Ply;
  if (e == ".stl") return MeshFormat::Stl;
  // No telling extension: a JSON object with an "asset" is glTF, "solid" ascii STL.
  std::string_view s(reinterpret_cast<const char*>(head), n);
  size_t b = s.find_first_not_of(" \t\r\n");
  if (b != std::string_view::npos && s[b] == '{') return MeshFormat::Gltf;
  if (b != std::string_view::npos && s.substr(b, 5) == "solid") return MeshFormat::Stl;
  return MeshFormat::Unknown;
}

rig::Mesh read_mesh(const std::string& path) {
  std::error_code ec;
  PUP_CHECK(std::filesystem::exists(path, ec), "read_mesh", "'", path, "': no such file");
  switch (detect_mesh_format(path)) {
    case MeshFormat::Gltf:
    case MeshFormat::Glb: {
      GltfReadOptions o;
      o.animations = false;
      return read_gltf(path, o).mesh;
    }
    case MeshFormat::Obj: return read_obj(path);
    case MeshFormat::Ply: return read_ply(path);
    case MeshFormat::Stl: return read_stl(path);
    case MeshFormat::Unknown: break;
  }
  fail("read_mesh", str("'", path, "': unsupported format: got extension '", lower_extension(path),
                        "', expected .obj, .ply, .stl, .gltf or .glb"));
}

void add_default_material(rig::Mesh& m) {
  if (m.parts.empty()) m.parts.push_back({0, int32_t(m.triangles.size()), -1, ""});
  int32_t def = -1;
  for (rig::Part& p : m.parts) {
    if (p.material >= 0 && size_t(p.material) < m.materials.size()) continue;
    if (def < 0) {
      rig::Material d;
      d.name = "default";
      d.metallic = 0.0f;
      m.materials.push_back(d);
      def = int32_t(m.materials.size() - 1);
    }
    p.material = def;
  }
}

void check_finite_positions(const rig::Mesh& m, const std::string& where) {
  for (size_t v = 0; v < m.positions.size(); ++v)
    for (int a = 0; a < 3; ++a)
      PUP_CHECK(std::isfinite(m.positions[v][size_t(a)]), where, "'", m.source, "': vertex ", v,
                " has a non-finite coordinate: got ", m.positions[v][size_t(a)]);
}

}  // namespace pup::io
