#include "io/obj.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <tuple>
#include <unordered_map>

#include "core/error.h"
#include "io/file_bytes.h"
#include "io/mesh_io.h"

namespace pup::io {

namespace {

constexpr const char* kObj = "read_obj";
constexpr const char* kMtl = "read_mtl";

// Splits into logical lines: a trailing backslash continues the line (rare, but in the spec).
struct Line {
  int64_t number;  // 1-based, of the first physical line
  std::string text;
};
std::vector<Line> logical_lines(const std::vector<uint8_t>& bytes) {
  std::vector<Line> out;
  std::string cur;
  int64_t line = 1, start = 1;
  bool cont = false;
  size_t i = 0, n = bytes.size();
  while (i <= n) {
    size_t b = i;
    while (i < n && bytes[i] != '\n') ++i;
    std::string_view s(reinterpret_cast<const char*>(bytes.data()) + b, i - b);
    if (!s.empty() && s.back() == '\r') s.remove_suffix(1);
    if (!cont) start = line;
    if (!s.empty() && s.back() == '\\') {
      cur.append(s.substr(0, s.size() - 1));
      cur.push_back(' ');
      cont = true;
    } else {
      cur.append(s);
      out.push_back({start, std::move(cur)});
      cur.clear();
      cont = false;
    }
    ++line;
    ++i;
  }
  return out;
}

std::string rest_of(std::string_view text, std::string_view keyword) {
  size_t p = text.find(keyword);
  std::string_view r = p == std::string_view::npos ? std::string_view() : text.substr(p + keyword.size());
  size_t b = r.find_first_not_of(" \t");
  if (b == std::string_view::npos) return "";
  size_t e = r.find_last_not_of(" \t\r");
  return std::string(r.substr(b, e - b + 1));
}

float number(std::string_view tok, const std::string& file, int64_t line, const char* what) {
  float v;
  PUP_CHECK(parse_float(tok, &v), kObj, "'", file, "' line ", line, ": ", what, ": got '", tok,
            "', expected a number");
  return v;
}

}  // namespace

void read_mtl(const std::string& path, std::vector<rig::Material>* materials,
              std::vector<rig::Image>* images, std::vector<std::string>* warnings) {
  std::vector<uint8_t> bytes = read_file_bytes(path, kMtl);
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  rig::Material* cur = nullptr;
  auto num = [&](std::string_view t, int64_t line) {
    float v;
    PUP_CHECK(parse_float(t, &v) && std::isfinite(v), kMtl, "'", path, "' line ", line,
              ": got '", t, "', expected a finite number");
    return v;
  };
  for (const Line& l : logical_lines(bytes)) {
    auto tok = split_tokens(l.text);
    if (tok.empty() || tok[0][0] == '#') continue;
    std::string_view k = tok[0];
    if (k == "newmtl") {
      rig::Material m;
      m.name = rest_of(l.text, "newmtl");
      m.metallic = 0.0f;
      materials->push_back(m);
      cur = &materials->back();
      continue;
    }
    if (cur == nullptr) continue;  // statements before the first newmtl have nothing to apply to
    if (k == "Kd" && tok.size() >= 4) {
      for (int c = 0; c < 3; ++c) cur->base_color[size_t(c)] = std::clamp(num(tok[size_t(c + 1)], l.number), 0.f, 1.f);
    } else if (k == "Ke" && tok.size() >= 4) {
      for (int c = 0; c < 3; ++c) cur->emissive[size_t(c)] = std::clamp(num(tok[size_t(c + 1)], l.number), 0.f, 1.f);
    } else if ((k == "d" || k == "Tr") && tok.size() >= 2) {
      // "d -halo 0.5" exists in the spec; the factor is the last token either way.
      float a = std::clamp(num(tok.back(), l.number), 0.f, 1.f);
      if (k == "Tr") a = 1 - a;
      cur->base_color[3] = a;
      cur->alpha_mode = a < 1 ? "BLEND" : "OPAQUE";
    } else if (k == "Pm" && tok.size() >= 2) {
      cur->metallic = std::clamp(num(tok[1], l.number), 0.f, 1.f);
    } else if (k == "Pr" && tok.size() >= 2) {
      cur->roughness = std::clamp(num(tok[1], l.number), 0.f, 1.f);
    } else if (k == "map_Kd" && tok.size() >= 2) {
      // Options (-s 1 1 1, -clamp on, ...) come first; the file name is the last token.
      std::string name(tok.back());
      for (char& c : name)
        if (c == '\\') c = '/';
      std::filesystem::path tex = dir / name;
      int32_t found = -1;
      for (size_t i = 0; i < images->size(); ++i)
        if ((*images)[i].name == name) found = int32_t(i);
      if (found < 0) {
        std::error_code ec;
        if (!std::filesystem::is_regular_file(tex, ec)) {
          warnings->push_back(str("'", path, "' line ", l.number, ": texture '", name, "' not found"));
          continue;
        }
        rig::Image img;
        img.name = name;
        img.bytes = read_file_bytes(tex.string(), kMtl);
        img.mime_type = sniff_image_mime(img.bytes.data(), img.bytes.size());
        if (img.mime_type.empty())
          warnings->push_back(str("'", path, "' line ", l.number, ": texture '", name,
                                  "' is neither PNG nor JPEG (kept, but glTF cannot embed it)"));
        images->push_back(std::move(img));
        found = int32_t(images->size() - 1);
      }
      cur->base_color_texture = found;
    }
  }
}

rig::Mesh read_obj(const std::string& path) {
  std::vector<uint8_t> bytes = read_file_bytes(path, kObj);
  std::filesystem::path dir = std::filesystem::path(path).parent_path();
  rig::Mesh m;
  m.source = path;
  std::vector<rig::Vec2> vts;
  std::vector<rig::Vec3> vns;
  std::vector<std::array<float, 4>> vcols;
  bool all_coloured = true;
  // Each mesh vertex is one (v, vt, vn) combination; slot v is the first one seen for v.
  struct Corner {
    int64_t v, t, n;
  };
  std::vector<std::array<int64_t, 2>> slot_combo;  // [v] -> (vt, vn) of slot v, vt = -2 unassigned
  std::map<std::tuple<int64_t, int64_t, int64_t>, int32_t> extra;
  std::vector<int32_t> extra_file;                  // file vertex of each extra vertex
  std::vector<std::array<int64_t, 2>> extra_combo;  // (vt, vn) of each extra vertex
  std::map<std::string, int32_t> material_of;
  int32_t cur_mat = -1;
  std::string cur_group;
  bool any_uv = false, all_normals = true, any_face = false;
  std::vector<rig::Tri> tris;
  std::vector<Corner> face;

  auto resolve = [&](std::string_view s, int64_t count, int64_t line, const char* what, const char* kw) -> int64_t {
    int64_t i;
    PUP_CHECK(parse_int64(s, &i), kObj, "'", path, "' line ", line, ": ", what, " index: got '", s,
              "', expected an integer");
    PUP_CHECK(i != 0, kObj, "'", path, "' line ", line, ": ", what,
              " index: got 0, expected a non-zero index (OBJ counts from 1; negative counts back)");
    PUP_CHECK(count > 0, kObj, "'", path, "' line ", line, ": ", what, " index: got ", i, ", but no '", kw,
              "' line comes before it");
    int64_t r = i > 0 ? i - 1 : count + i;
    PUP_CHECK(r >= 0 && r < count, kObj, "'", path, "' line ", line, ": ", what, " index: got ", i,
              ", expected in [1, ", count, "] or [-", count, ", -1] (", count, " '", kw, "' lines so far)");
    return r;
  };

  auto start_part = [&]() {
    int32_t first = int32_t(tris.size());
    if (!m.parts.empty() && m.parts.back().material == cur_mat && m.parts.back().name == cur_group) return;
    if (!m.parts.empty() && m.parts.back().triangle_count == 0) m.parts.pop_back();
    m.parts.push_back({first, 0, cur_mat, cur_group});
  };

  for (const Line& l : logical_lines(bytes)) {
    auto tok = split_tokens(l.text);
    if (tok.empty() || tok[0][0] == '#') continue;
    std::string_view k = tok[0];
    if (k == "v") {
      PUP_CHECK(tok.size() >= 4, kObj, "'", path, "' line ", l.number, ": vertex has ", tok.size() - 1,
                " values, expected at least 3");
      rig::Vec3 p{number(tok[1], path, l.number, "vertex x"), number(tok[2], path, l.number, "vertex y"),
                  number(tok[3], path, l.number, "vertex z")};
      for (int a = 0; a < 3; ++a)
        PUP_CHECK(std::isfinite(p[size_t(a)]), kObj, "'", path, "' line ", l.number, ": vertex ",
                  m.positions.size(), " has a non-finite coordinate: got ", p[size_t(a)]);
      m.positions.push_back(p);
      slot_combo.push_back({-2, -2});
      if (tok.size() >= 7) {
        std::array<float, 4> c{1, 1, 1, 1};
        for (int a = 0; a < 3; ++a)
          c[size_t(a)] = std::clamp(number(tok[size_t(4 + a)], path, l.number, "vertex colour"), 0.f, 1.f);
        vcols.push_back(c);
      } else {
        all_coloured = false;
        vcols.push_back({1, 1, 1, 1});
      }
    } else if (k == "vt") {
      PUP_CHECK(tok.size() >= 2, kObj, "'", path, "' line ", l.number, ": vt has no values");
      float u = number(tok[1], path, l.number, "texture u");
      float v = tok.size() >= 3 ? number(tok[2], path, l.number, "texture v") : 0.0f;
      vts.push_back({u, 1.0f - v});  // OBJ's v axis points up, glTF's down
    } else if (k == "vn") {
      PUP_CHECK(tok.size() >= 4, kObj, "'", path, "' line ", l.number, ": normal has ", tok.size() - 1,
                " values, expected 3");
      vns.push_back({number(tok[1], path, l.number, "normal x"), number(tok[2], path, l.number, "normal y"),
                     number(tok[3], path, l.number, "normal z")});
    } else if (k == "f" || k == "fo") {
      PUP_CHECK(tok.size() >= 4, kObj, "'", path, "' line ", l.number, ": face has ", tok.size() - 1,
                " corners, expected at least 3");
      face.clear();
      for (size_t c = 1; c < tok.size(); ++c) {
        std::string_view s = tok[c];
        size_t s1 = s.find('/');
        std::string_view sv = s.substr(0, s1), st, sn;
        if (s1 != std::string_view::npos) {
          size_t s2 = s.find('/', s1 + 1);
          st = s.substr(s1 + 1, s2 == std::string_view::npos ? std::string_view::npos : s2 - s1 - 1);
          if (s2 != std::string_view::npos) sn = s.substr(s2 + 1);
        }
        Corner cr{resolve(sv, int64_t(m.positions.size()), l.number, "face vertex", "v"), -1, -1};
        if (!st.empty()) cr.t = resolve(st, int64_t(vts.size()), l.number, "face texture", "vt");
        if (!sn.empty()) cr.n = resolve(sn, int64_t(vns.size()), l.number, "face normal", "vn");
        face.push_back(cr);
      }
      if (!any_face || m.parts.empty() || m.parts.back().material != cur_mat || m.parts.back().name != cur_group)
        start_part();
      any_face = true;
      std::vector<int32_t> ids;
      for (const Corner& c : face) {
        if (c.t >= 0) any_uv = true;
        if (c.n < 0) all_normals = false;
        auto& sc = slot_combo[size_t(c.v)];
        int32_t id;
        if (sc[0] == -2) {
          sc = {c.t, c.n};
          id = int32_t(c.v);
        } else if (sc[0] == c.t && sc[1] == c.n) {
          id = int32_t(c.v);
        } else {
          auto key = std::make_tuple(c.v, c.t, c.n);
          auto it = extra.find(key);
          if (it == extra.end()) {
            it = extra.emplace(key, int32_t(extra_file.size())).first;
            extra_file.push_back(int32_t(c.v));
            extra_combo.push_back({c.t, c.n});
          }
          id = -1 - it->second;  // resolved after all 'v' lines are known
        }
        ids.push_back(id);
      }
      for (size_t i = 1; i + 1 < ids.size(); ++i) tris.push_back({ids[0], ids[i], ids[i + 1]});
      m.parts.back().triangle_count = int32_t(tris.size()) - m.parts.back().first_triangle;
    } else if (k == "o" || k == "g") {
      cur_group = rest_of(l.text, k);
    } else if (k == "usemtl") {
      std::string name = rest_of(l.text, "usemtl");
      auto it = material_of.find(name);
      if (it == material_of.end()) {
        int32_t found = -1;
        for (size_t i = 0; i < m.materials.size(); ++i)
          if (m.materials[i].name == name) found = int32_t(i);
        if (found < 0) {
          rig::Material mat;
          mat.name = name;
          mat.metallic = 0.0f;
          m.materials.push_back(mat);
          found = int32_t(m.materials.size() - 1);
          m.warnings.push_back(str("'", path, "' line ", l.number, ": material '", name,
                                   "' not defined in any mtllib (default colour used)"));
        }
        it = material_of.emplace(name, found).first;
      }
      cur_mat = it->second;
    } else if (k == "mtllib") {
      for (size_t i = 1; i < tok.size(); ++i) {
        std::filesystem::path lib = dir / std::string(tok[i]);
        std::error_code ec;
        if (!std::filesystem::is_regular_file(lib, ec)) {
          m.warnings.push_back(str("'", path, "' line ", l.number, ": material library '", tok[i], "' not found"));
          continue;
        }
        read_mtl(lib.string(), &m.materials, &m.images, &m.warnings);
      }
    }
    // l, p, s, vp, curves and surfaces carry nothing a triangle mesh keeps.
  }
  PUP_CHECK(!m.positions.empty(), kObj, "'", path, "': no vertices ('v' lines)");
  PUP_CHECK(!tris.empty(), kObj, "'", path, "': no faces ('f' lines)");

  int32_t nv = int32_t(m.positions.size());
  for (rig::Tri& t : tris)
    for (int32_t& i : t)
      if (i < 0) i = nv + (-1 - i);
  m.triangles = std::move(tris);
  for (int32_t fv : extra_file) m.positions.push_back(m.positions[size_t(fv)]);
  if (!extra_file.empty()) {
    m.file_vertex.resize(size_t(nv));
    for (int32_t v = 0; v < nv; ++v) m.file_vertex[size_t(v)] = v;
    m.file_vertex.insert(m.file_vertex.end(), extra_file.begin(), extra_file.end());
  }
  auto combo_of = [&](size_t v) {
    return v < size_t(nv) ? slot_combo[v] : extra_combo[v - size_t(nv)];
  };
  size_t total = m.positions.size();
  if (any_uv) {
    m.uvs.assign(total, {0, 0});
    for (size_t v = 0; v < total; ++v)
      if (int64_t t = combo_of(v)[0]; t >= 0) m.uvs[v] = vts[size_t(t)];
  }
  if (all_normals && !vns.empty()) {
    m.normals.assign(total, {0, 0, 0});
    for (size_t v = 0; v < total; ++v)
      if (int64_t n = combo_of(v)[1]; n >= 0) m.normals[v] = vns[size_t(n)];
  }
  if (all_coloured) {
    m.colors = vcols;
    for (int32_t fv : extra_file) m.colors.push_back(vcols[size_t(fv)]);
  }
  add_default_material(m);
  rig::validate(m);
  return m;
}

}  // namespace pup::io
