#pragma once
// Reading meshes from the common interchange formats into rig::Mesh. Every reader keeps the file's
// vertices in the file's order (a format that indexes UVs or normals apart from positions gets
// extra vertices at the end, mapped back by Mesh::file_vertex), triangulates polygons as fans,
// rejects non-finite coordinates naming the vertex, and names the file and the problem (the line
// for text formats) in every error.
#include <string>

#include "rig/mesh.h"

namespace pup::io {

enum class MeshFormat { Unknown, Gltf, Glb, Obj, Ply, Stl };

// From the leading bytes (glTF binary magic, "ply", STL's size rule) and then the extension.
MeshFormat detect_mesh_format(const std::string& path);
const char* format_name(MeshFormat f);

// OBJ with n-gons, negative (relative) indices, v/vt/vn combinations, objects/groups, usemtl and
// mtllib (Kd, d/Tr, Ke, map_Kd; the texture's bytes are loaded when the file exists).
rig::Mesh read_obj(const std::string& path);
// PLY: ascii, binary little and big endian; vertex x/y/z, normals, UVs, colours; face lists.
rig::Mesh read_ply(const std::string& path);
// STL: ascii and binary (told apart by the size rule, since binary files may begin with "solid").
rig::Mesh read_stl(const std::string& path);

// Any supported format, glTF/GLB included (the mesh only; read_gltf in io/gltf.h gives the rig).
rig::Mesh read_mesh(const std::string& path);

// Gives the triangles no part assigns a material to a plain one ("default": white, metallic 0),
// as the OBJ/PLY/STL readers do, so a GLB written from them renders matte instead of with
// glTF's default (fully metallic) material. Parts are created when the mesh has none.
void add_default_material(rig::Mesh& m);

// Checks every coordinate is finite; throws "[where] 'source': vertex i ...".
void check_finite_positions(const rig::Mesh& m, const std::string& where);

}  // namespace pup::io
