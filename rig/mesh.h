#pragma once
// The mesh every stage works on. It keeps the user's vertices in their original order (outputs bind
// weights to them), plus what a writer needs to give the model back untouched: normals, UVs,
// materials and the primitive split. Geometry processing works on a welded view (see weld()).
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace pup::rig {

using Vec2 = std::array<float, 2>;
using Vec3 = std::array<float, 3>;
using Tri = std::array<int32_t, 3>;

struct Material {
  std::string name;
  std::array<float, 4> base_color{1, 1, 1, 1};
  int32_t base_color_texture = -1;  // index into Mesh::images, -1 if none
  // glTF metallic-roughness factors (glTF defaults; OBJ/PLY/STL readers set metallic 0, since a
  // diffuse colour rendered as metal looks black).
  float metallic = 1.0f;
  float roughness = 1.0f;
  std::array<float, 3> emissive{0, 0, 0};
  bool double_sided = false;
  std::string alpha_mode = "OPAQUE";  // "OPAQUE", "MASK" or "BLEND" (glTF names)
  float alpha_cutoff = 0.5f;          // used with "MASK"
};

struct Image {
  std::string name;
  std::string mime_type;       // "image/png", "image/jpeg"
  std::vector<uint8_t> bytes;  // the encoded file, kept as it came
};

// A run of triangles sharing one material (a glTF primitive, an OBJ usemtl group).
struct Part {
  int32_t first_triangle = 0;
  int32_t triangle_count = 0;
  int32_t material = -1;
  std::string name;
};

struct Mesh {
  std::vector<Vec3> positions;  // [V] in the file's units and frame (node transforms baked in)
  std::vector<Tri> triangles;   // [F] indices into positions
  std::vector<Vec3> normals;    // [V] or empty
  std::vector<Vec2> uvs;        // [V] or empty; glTF convention (origin at the image's top left)
  std::vector<std::array<float, 4>> colors;  // [V] RGBA vertex colours in [0, 1], or empty
  // [V] -> vertex index in the file's own numbering when the format indexes positions apart from
  // UVs/normals (OBJ 'v' lines; RigNet skin lines count those). Empty = identity.
  std::vector<int32_t> file_vertex;
  std::vector<Part> parts;      // covers all triangles, or empty (= one part, no material)
  std::vector<Material> materials;
  std::vector<Image> images;
  std::string source;           // file it came from, for error messages
  std::vector<std::string> warnings;  // what the reader approximated or dropped

  int64_t num_vertices() const { return int64_t(positions.size()); }
  int64_t num_triangles() const { return int64_t(triangles.size()); }
};

// Axis-aligned bounds of the positions; empty meshes give min > max.
struct Bounds {
  Vec3 min{1e30f, 1e30f, 1e30f}, max{-1e30f, -1e30f, -1e30f};
  Vec3 center() const { return {(min[0] + max[0]) / 2, (min[1] + max[1]) / 2, (min[2] + max[2]) / 2}; }
  float max_extent() const;
};
Bounds bounds(const std::vector<Vec3>& points);

// Checks indices in range and coordinates finite; throws naming the source, the face or the vertex.
void validate(const Mesh& m);

// Vertices merged by position (within `tolerance` times the bounding-box diagonal; 0 = exact),
// as UV seams and hard edges split them in files. Triangles that collapse are dropped.
struct WeldedMesh {
  std::vector<Vec3> positions;
  std::vector<Tri> triangles;
  std::vector<int32_t> from_original;  // [V_original] -> welded vertex
  std::vector<int32_t> to_original;    // [V_welded] -> one original vertex
};
WeldedMesh weld(const Mesh& m, float tolerance = 0.0f);

}  // namespace pup::rig
