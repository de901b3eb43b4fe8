// STL: a soup of triangles, each with its facet normal. Every facet gets its own three vertices,
// as in the file (weld() merges them for geometry processing).
#include <cmath>
#include <cstring>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/mesh_io.h"

namespace pup::io {

namespace {

constexpr const char* kStl = "read_stl";

// Binary STL is exactly 84 + 50 n bytes; ascii files must start with "solid" but so do many
// binary ones (their 80-byte header is free text), so the size rule decides first.
bool is_binary_stl(const std::vector<uint8_t>& b) {
  if (b.size() < 84) return false;
  uint32_t n;
  std::memcpy(&n, b.data() + 80, 4);
  return uint64_t(b.size()) == 84 + 50 * uint64_t(n);
}

bool starts_with_solid(const std::vector<uint8_t>& b) {
  size_t i = 0;
  while (i < b.size() && std::isspace(b[i])) ++i;
  return b.size() - i >= 5 && std::memcmp(b.data() + i, "solid", 5) == 0;
}

rig::Vec3 face_normal(const rig::Vec3& a, const rig::Vec3& b, const rig::Vec3& c) {
  double u[3], v[3];
  for (int k = 0; k < 3; ++k) u[k] = double(b[size_t(k)]) - a[size_t(k)], v[k] = double(c[size_t(k)]) - a[size_t(k)];
  double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  double l = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  if (!(l > 0)) return {0, 0, 0};
  return {float(n[0] / l), float(n[1] / l), float(n[2] / l)};
}

// Facet normals in files are often zero or stale; the vertices are the truth.
rig::Vec3 usable_normal(const rig::Vec3& given, const rig::Vec3& a, const rig::Vec3& b, const rig::Vec3& c) {
  double l = std::sqrt(double(given[0]) * given[0] + double(given[1]) * given[1] + double(given[2]) * given[2]);
  if (std::isfinite(l) && l > 0.5) return {float(given[0] / l), float(given[1] / l), float(given[2] / l)};
  return face_normal(a, b, c);
}

void add_facet(rig::Mesh& m, const rig::Vec3& n, const rig::Vec3* v, size_t count) {
  // Polygons with more corners (tolerated in ascii) are fans.
  for (size_t i = 1; i + 1 < count; ++i) {
    int32_t base = int32_t(m.positions.size());
    rig::Vec3 fn = usable_normal(n, v[0], v[i], v[i + 1]);
    for (const rig::Vec3* p : {&v[0], &v[i], &v[i + 1]}) {
      m.positions.push_back(*p);
      m.normals.push_back(fn);
    }
    m.triangles.push_back({base, base + 1, base + 2});
  }
}

void read_binary(const std::vector<uint8_t>& b, rig::Mesh& m, const std::string& path) {
  uint32_t n;
  std::memcpy(&n, b.data() + 80, 4);
  m.positions.reserve(size_t(n) * 3);
  m.normals.reserve(size_t(n) * 3);
  m.triangles.reserve(n);
  for (uint32_t f = 0; f < n; ++f) {
    const uint8_t* p = b.data() + 84 + size_t(f) * 50;
    float x[12];
    std::memcpy(x, p, 48);  // little-endian floats; the only hosts we build for are little-endian
    rig::Vec3 v[3] = {{x[3], x[4], x[5]}, {x[6], x[7], x[8]}, {x[9], x[10], x[11]}};
    for (int c = 0; c < 3; ++c)
      for (int a = 0; a < 3; ++a)
        PUP_CHECK(std::isfinite(v[c][size_t(a)]), kStl, "'", path, "': vertex ", size_t(f) * 3 + size_t(c),
                  " (facet ", f, ") has a non-finite coordinate: got ", v[c][size_t(a)]);
    add_facet(m, {x[0], x[1], x[2]}, v, 3);
  }
}

void read_ascii(const std::vector<uint8_t>& b, rig::Mesh& m, const std::string& path) {
  std::string_view all(reinterpret_cast<const char*>(b.data()), b.size());
  size_t pos = 0;
  int64_t line = 0;
  enum { Outside, InSolid, InFacet, InLoop } state = Outside;
  rig::Vec3 normal{0, 0, 0};
  std::vector<rig::Vec3> loop;
  int32_t part_first = 0;
  std::string solid_name;
  auto num = [&](std::string_view t) {
    float v;
    PUP_CHECK(parse_float(t, &v), kStl, "'", path, "' line ", line, ": got '", t, "', expected a number");
    return v;
  };
  while (pos < all.size()) {
    size_t e = all.find('\n', pos);
    if (e == std::string_view::npos) e = all.size();
    std::string_view l = all.substr(pos, e - pos);
    pos = e + 1;
    ++line;
    auto tok = split_tokens(l);
    if (tok.empty()) continue;
    std::string_view k = tok[0];
    auto expect = [&](bool ok, const char* what) {
      PUP_CHECK(ok, kStl, "'", path, "' line ", line, ": got '", k, "', expected ", what);
    };
    if (k == "solid") {
      expect(state == Outside, "'endsolid' before a new solid");
      state = InSolid;
      solid_name = tok.size() > 1 ? std::string(l.substr(l.find("solid") + 5)) : "";
      while (!solid_name.empty() && std::isspace(static_cast<unsigned char>(solid_name.front()))) solid_name.erase(0, 1);
      while (!solid_name.empty() && std::isspace(static_cast<unsigned char>(solid_name.back()))) solid_name.pop_back();
      part_first = int32_t(m.triangles.size());
    } else if (k == "facet") {
      expect(state == InSolid && tok.size() == 5 && tok[1] == "normal", "'facet normal nx ny nz' inside a solid");
      normal = {num(tok[2]), num(tok[3]), num(tok[4])};
      state = InFacet;
    } else if (k == "outer") {
      expect(state == InFacet, "'outer loop' inside a facet");
      loop.clear();
      state = InLoop;
    } else if (k == "vertex") {
      expect(state == InLoop && tok.size() == 4, "'vertex x y z' inside a loop");
      rig::Vec3 v{num(tok[1]), num(tok[2]), num(tok[3])};
      for (int a = 0; a < 3; ++a)
        PUP_CHECK(std::isfinite(v[size_t(a)]), kStl, "'", path, "' line ", line, ": vertex ",
                  m.positions.size() + loop.size(), " has a non-finite coordinate: got ", v[size_t(a)]);
      loop.push_back(v);
    } else if (k == "endloop") {
      expect(state == InLoop, "'endloop' after 'outer loop'");
      PUP_CHECK(loop.size() >= 3, kStl, "'", path, "' line ", line, ": loop has ", loop.size(),
                " vertices, expected at least 3");
      add_facet(m, normal, loop.data(), loop.size());
      state = InFacet;
    } else if (k == "endfacet") {
      expect(state == InFacet, "'endfacet' after 'endloop'");
      state = InSolid;
    } else if (k == "endsolid") {
      expect(state == InSolid, "'endsolid' after the last 'endfacet'");
      m.parts.push_back({part_first, int32_t(m.triangles.size()) - part_first, -1, solid_name});
      state = Outside;
    } else {
      fail(kStl, str("'", path, "' line ", line, ": unknown keyword '", k, "'"));
    }
  }
  PUP_CHECK(state == Outside, kStl, "'", path, "': file ends inside a solid at line ", line,
            " (truncated: expected 'endsolid')");
}

}  // namespace

rig::Mesh read_stl(const std::string& path) {
  std::vector<uint8_t> b = read_file_bytes(path, kStl);
  rig::Mesh m;
  m.source = path;
  if (is_binary_stl(b)) {
    read_binary(b, m, path);
  } else if (starts_with_solid(b)) {
    read_ascii(b, m, path);
  } else {
    PUP_CHECK(b.size() >= 84, kStl, "'", path, "': size: got ", b.size(),
              " bytes, expected at least 84 for binary STL or an ascii file starting with 'solid'");
    uint32_t n;
    std::memcpy(&n, b.data() + 80, 4);
    fail(kStl, str("'", path, "': binary STL size: got ", b.size(), " bytes, expected 84 + 50 * ", n,
                   " = ", 84 + 50 * uint64_t(n), " (truncated, or not an STL file)"));
  }
  PUP_CHECK(!m.triangles.empty(), kStl, "'", path, "': no facets");
  add_default_material(m);
  rig::validate(m);
  return m;
}

}  // namespace pup::io
