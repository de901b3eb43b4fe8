#include "rig/marching_cubes.h"

#include <array>
#include <cmath>

#include "core/error.h"

namespace pup::rig {

namespace {

inline int bit(int v, int b) { return (v >> b) & 1; }

// Cube edge id of the edge between corners p and q (which differ in exactly one bit).
int edge_between(int p, int q) {
  int a = (p ^ q) == 1 ? 0 : ((p ^ q) == 2 ? 1 : 2);
  int u = (a + 1) % 3, v = (a + 2) % 3;
  return 4 * a + bit(p, u) + 2 * bit(p, v);
}

struct Geometry {
  // Corners of face f = 2 * axis + side counter-clockwise seen from outside the cube.
  std::array<std::array<int, 4>, 6> face_corners;
  std::array<std::array<int, 2>, 12> edge_corners;  // low end (axis bit 0), high end
};

Geometry make_geometry() {
  Geometry g;
  for (int a = 0; a < 3; ++a) {
    int u = (a + 1) % 3, v = (a + 2) % 3;  // e_u x e_v = e_a
    auto corner = [&](int s, int bu, int bv) { return (s << a) | (bu << u) | (bv << v); };
    // Counter-clockwise about +e_a is (0,0),(1,0),(1,1),(0,1) in (u, v); the -e_a face reverses it.
    g.face_corners[size_t(2 * a + 1)] = {corner(1, 0, 0), corner(1, 1, 0), corner(1, 1, 1), corner(1, 0, 1)};
    g.face_corners[size_t(2 * a)] = {corner(0, 0, 0), corner(0, 0, 1), corner(0, 1, 1), corner(0, 1, 0)};
    for (int m = 0; m < 4; ++m) {
      int lo = (bit(m, 0) << u) | (bit(m, 1) << v);
      g.edge_corners[size_t(4 * a + m)] = {lo, lo | (1 << a)};
    }
  }
  return g;
}

const Geometry& geometry() {
  static const Geometry g = make_geometry();
  return g;
}

// Faces whose corners alternate above/below around the face, per corner configuration.
int ambiguous_faces(int above) {
  const Geometry& g = geometry();
  int mask = 0;
  for (int f = 0; f < 6; ++f) {
    const auto& c = g.face_corners[size_t(f)];
    int h0 = bit(above, c[0]), h1 = bit(above, c[1]), h2 = bit(above, c[2]), h3 = bit(above, c[3]);
    if (h0 == h2 && h1 == h3 && h0 != h1) mask |= 1 << f;
  }
  return mask;
}

struct Table {
  std::array<uint8_t, 256> ambiguous;
  // [case * 64 + joined bits of the ambiguous faces]: triangle count and edge ids.
  std::vector<uint8_t> count;
  std::vector<std::array<int8_t, 36>> tris;
};

const Table& table() {
  static const Table t = [] {
    Table t;
    t.count.assign(256 * 64, 0);
    t.tris.assign(256 * 64, {});
    for (int c = 0; c < 256; ++c) {
      t.ambiguous[size_t(c)] = uint8_t(ambiguous_faces(c));
      for (int j = 0; j < 64; ++j) {
        if ((j & ~t.ambiguous[size_t(c)]) != 0) continue;  // only ambiguous faces carry a choice
        std::vector<int8_t> e = marching_cubes_case(c, j);
        size_t id = size_t(c) * 64 + size_t(j);
        t.count[id] = uint8_t(e.size() / 3);
        for (size_t k = 0; k < e.size(); ++k) t.tris[id][k] = e[k];
      }
    }
    return t;
  }();
  return t;
}

}  // namespace

std::vector<int8_t> marching_cubes_case(int above, int joined) {
  PUP_CHECK(above >= 0 && above < 256, "marching_cubes_case", "corner mask: got ", above, ", expected in [0, 256)");
  const Geometry& g = geometry();
  // next[e]: the crossing that follows crossing e along the surface's boundary loop on the cube.
  std::array<int, 12> next;
  next.fill(-1);
  for (int f = 0; f < 6; ++f) {
    const auto& c = g.face_corners[size_t(f)];
    std::array<int, 4> cut{-1, -1, -1, -1};  // edge ids at positions i (corner i -> i+1)
    std::array<bool, 4> starts{};
    int ncut = 0;
    for (int i = 0; i < 4; ++i) {
      int h = bit(above, c[size_t(i)]), hn = bit(above, c[size_t((i + 1) % 4)]);
      if (h == hn) continue;
      cut[size_t(i)] = edge_between(c[size_t(i)], c[size_t((i + 1) % 4)]);
      starts[size_t(i)] = h == 1;  // walking counter-clockwise from above to below
      ++ncut;
    }
    if (ncut == 0) continue;
    // A segment runs from a start to an end with the above-level side on its left; on an ambiguous
    // face a start pairs with the following end when the above corners are joined (cutting off the
    // below corners), with the preceding one otherwise.
    bool join = bit(joined, f) != 0;
    for (int i = 0; i < 4; ++i) {
      if (cut[size_t(i)] < 0 || !starts[size_t(i)]) continue;
      int e;
      if (ncut == 2) {
        e = -1;
        for (int k = 1; k < 4; ++k)
          if (cut[size_t((i + k) % 4)] >= 0) e = cut[size_t((i + k) % 4)];
      } else {
        e = cut[size_t(join ? (i + 1) % 4 : (i + 3) % 4)];
      }
      next[size_t(cut[size_t(i)])] = e;
    }
  }
  std::vector<int8_t> out;
  std::array<bool, 12> seen{};
  for (int e0 = 0; e0 < 12; ++e0) {
    if (next[size_t(e0)] < 0 || seen[size_t(e0)]) continue;
    std::vector<int> loop;
    for (int e = e0; !seen[size_t(e)]; e = next[size_t(e)]) {
      seen[size_t(e)] = true;
      loop.push_back(e);
    }
    for (size_t k = 1; k + 1 < loop.size(); ++k) {
      out.push_back(int8_t(loop[0]));
      out.push_back(int8_t(loop[k]));
      out.push_back(int8_t(loop[k + 1]));
    }
  }
  return out;
}

IsoSurface marching_cubes(const Tensor& volume, float level) {
  PUP_CHECK(volume.defined() && volume.dim() == 3, "marching_cubes", "volume shape: got ",
            volume.defined() ? shape_str(volume.shape()) : std::string("undefined"), ", expected [X, Y, Z]");
  PUP_CHECK(volume.dtype() == DType::F32, "marching_cubes", "volume dtype: got ", dtype_name(volume.dtype()),
            ", expected f32");
  PUP_CHECK(std::isfinite(level), "marching_cubes", "level: got ", level, ", expected a finite value");
  Tensor vol = volume.contiguous();
  const float* v = vol.data<float>();
  const int64_t X = vol.size(0), Y = vol.size(1), Z = vol.size(2);
  const int64_t sx = Y * Z, sy = Z;
  IsoSurface out;
  if (X < 2 || Y < 2 || Z < 2) return out;
  const Geometry& geo = geometry();
  const Table& tab = table();
  auto above = [&](int64_t id) { return v[id] > level; };

  // Vertex ids: one per crossing grid edge, numbered slab by slab (x), so the order is fixed.
  std::vector<int32_t> vid(size_t(3 * X * Y * Z), -1);  // [axis][x][y][z]
  std::vector<int64_t> slab_start(size_t(X) + 1, 0);
  auto edge_crosses = [&](int64_t id, int a, int64_t x, int64_t y, int64_t z) {
    if ((a == 0 && x + 1 >= X) || (a == 1 && y + 1 >= Y) || (a == 2 && z + 1 >= Z)) return false;
    int64_t o = a == 0 ? sx : (a == 1 ? sy : 1);
    return above(id) != above(id + o);
  };
#pragma omp parallel for schedule(static)
  for (int64_t x = 0; x < X; ++x) {
    int64_t c = 0;
    for (int64_t y = 0; y < Y; ++y)
      for (int64_t z = 0; z < Z; ++z)
        for (int a = 0; a < 3; ++a) c += edge_crosses(x * sx + y * sy + z, a, x, y, z);
    slab_start[size_t(x) + 1] = c;
  }
  for (int64_t x = 0; x < X; ++x) slab_start[size_t(x) + 1] += slab_start[size_t(x)];
  PUP_CHECK(slab_start[size_t(X)] < (int64_t(1) << 31), "marching_cubes", "vertex count: got ",
            slab_start[size_t(X)], ", expected < 2^31");
  out.vertices.resize(size_t(slab_start[size_t(X)]));
  const int64_t cells = X * Y * Z;
#pragma omp parallel for schedule(static)
  for (int64_t x = 0; x < X; ++x) {
    int64_t next = slab_start[size_t(x)];
    for (int64_t y = 0; y < Y; ++y)
      for (int64_t z = 0; z < Z; ++z)
        for (int a = 0; a < 3; ++a) {
          int64_t id = x * sx + y * sy + z;
          if (!edge_crosses(id, a, x, y, z)) continue;
          int64_t o = a == 0 ? sx : (a == 1 ? sy : 1);
          // Interpolated in double: t in [0, 1) from the low end's value to the high end's.
          double va = v[id], vb = v[id + o];
          double t = (double(level) - va) / (vb - va);
          Vec3 p{float(x), float(y), float(z)};
          p[size_t(a)] = float(double(p[size_t(a)]) + t);
          vid[size_t(a * cells + id)] = int32_t(next);
          out.vertices[size_t(next++)] = p;
        }
  }

  // Faces, cube by cube; each slab collects its own and the slabs are joined in order.
  std::vector<std::vector<Tri>> slab_faces(size_t(X - 1));
  int64_t corner_off[8];
  for (int c = 0; c < 8; ++c) corner_off[c] = bit(c, 0) * sx + bit(c, 1) * sy + bit(c, 2);
  int64_t edge_off[12];
  for (int e = 0; e < 12; ++e) edge_off[e] = (e / 4) * cells + corner_off[geo.edge_corners[size_t(e)][0]];
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t x = 0; x < X - 1; ++x) {
    std::vector<Tri>& fs = slab_faces[size_t(x)];
    for (int64_t y = 0; y < Y - 1; ++y)
      for (int64_t z = 0; z < Z - 1; ++z) {
        int64_t base = x * sx + y * sy + z;
        int c = 0;
        for (int k = 0; k < 8; ++k) c |= int(above(base + corner_off[k])) << k;
        if (c == 0 || c == 255) continue;
        int joined = 0;
        for (int amb = tab.ambiguous[size_t(c)]; amb; amb &= amb - 1) {
          int f = __builtin_ctz(unsigned(amb));
          const auto& fc = geo.face_corners[size_t(f)];
          // Asymptotic decider: the bilinear saddle is above the level iff the product of the
          // above diagonal's offsets beats the below diagonal's (both >= 0).
          double w[4];
          for (int k = 0; k < 4; ++k) w[k] = double(v[base + corner_off[fc[size_t(k)]]]) - double(level);
          bool first_above = (c >> fc[0]) & 1;
          double hi = first_above ? w[0] * w[2] : w[1] * w[3];
          double lo = first_above ? w[1] * w[3] : w[0] * w[2];
          if (hi > lo) joined |= 1 << f;
        }
        size_t id = size_t(c) * 64 + size_t(joined);
        const auto& tr = tab.tris[id];
        for (int k = 0; k < tab.count[id]; ++k) {
          Tri t;
          for (int m = 0; m < 3; ++m) t[size_t(m)] = vid[size_t(base + edge_off[tr[size_t(3 * k + m)]])];
          fs.push_back(t);
        }
      }
  }
  size_t nf = 0;
  for (const auto& fs : slab_faces) nf += fs.size();
  out.faces.reserve(nf);
  for (const auto& fs : slab_faces) out.faces.insert(out.faces.end(), fs.begin(), fs.end());
  return out;
}

}  // namespace pup::rig
