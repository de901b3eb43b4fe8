#include "rig/sdf.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstring>
#include <omp.h>
#include <thread>

#include "core/error.h"

// Bit-compatibility with the reference build (plain SSE, no fused multiply-add) matters here: the
// sweeps compare distances with `<`, so one ulp can hand a far cell to another triangle.
// (no-math-errno only drops errno bookkeeping around sqrt; no value changes.)
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off", "no-math-errno")
#endif

namespace pup::rig {

namespace {

struct F3 {
  float x, y, z;
};
inline F3 sub(F3 a, F3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline F3 add(F3 a, F3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline F3 mul(float s, F3 a) { return {a.x * s, a.y * s, a.z * s}; }
// Sums left to right, as SDFGen's Vec templates do.
inline float dot(F3 a, F3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline float mag2(F3 a) { return a.x * a.x + a.y * a.y + a.z * a.z; }
// The builtin, not std::sqrt: header functions compiled without this file's pragma are not inlined.
inline float dist(F3 a, F3 b) { return __builtin_sqrtf(mag2(sub(a, b))); }
// std::min / std::max argument order: a NaN in `a` survives, one in `b` is dropped. Degenerate
// triangles produce NaNs, so the order is part of the result.
inline float min_first(float a, float b) { return b < a ? b : a; }
inline float max_first(float a, float b) { return a < b ? b : a; }

inline float point_segment_distance(F3 p, F3 a, F3 b) {
  F3 ab = sub(b, a);
  double m2 = mag2(ab);
  float s = float(double(dot(sub(b, p), ab)) / m2);  // weight of a; 0/0 for a point segment
  s = s < 0 ? 0.0f : (s > 1 ? 1.0f : s);             // a NaN passes, as in SDFGen
  return dist(p, add(mul(s, a), mul(1 - s, b)));
}

// Evaluates every candidate and selects the one SDFGen's branches would return: no mispredicted
// branches, so independent distances (a row of cells, a cell's candidate triangles) overlap in the
// pipeline.
inline float point_triangle_distance(F3 p, const F3* t) {
  F3 x1 = t[0], x2 = t[1], x3 = t[2];
  F3 x13 = sub(x1, x3), x23 = sub(x2, x3), x03 = sub(p, x3);
  float m13 = mag2(x13), m23 = mag2(x23), d = dot(x13, x23);
  float invdet = 1.f / max_first(m13 * m23 - d * d, 1e-30f);
  float a = dot(x13, x03), b = dot(x23, x03);
  // Barycentric coordinates of the projection onto the triangle's plane.
  float w23 = invdet * (m23 * a - d * b);
  float w31 = invdet * (m13 * b - d * a);
  float w12 = 1 - w23 - w31;
  float inside = dist(p, add(add(mul(w23, x1), mul(w31, x2)), mul(w12, x3)));
  float s12 = point_segment_distance(p, x1, x2);
  float s13 = point_segment_distance(p, x1, x3);
  float s23 = point_segment_distance(p, x2, x3);
  float edge = w23 > 0 ? min_first(s12, s13) : (w31 > 0 ? min_first(s12, s23) : min_first(s13, s23));
  return (w23 >= 0) & (w31 >= 0) & (w12 >= 0) ? inside : edge;
}

// Twice the signed area of (0,0),(x1,y1),(x2,y2) with a simulation-of-simplicity tie break, so a
// ray through a shared edge or vertex is counted exactly once.
int orientation(double x1, double y1, double x2, double y2, double& twice_area) {
  twice_area = y1 * x2 - x1 * y2;
  if (twice_area > 0) return 1;
  if (twice_area < 0) return -1;
  if (y2 > y1) return 1;
  if (y2 < y1) return -1;
  if (x1 > x2) return 1;
  if (x1 < x2) return -1;
  return 0;
}

bool point_in_triangle_2d(double x0, double y0, double x1, double y1, double x2, double y2, double x3,
                          double y3, double& a, double& b, double& c) {
  x1 -= x0;
  x2 -= x0;
  x3 -= x0;
  y1 -= y0;
  y2 -= y0;
  y3 -= y0;
  int sa = orientation(x2, y2, x3, y3, a);
  if (sa == 0) return false;
  int sb = orientation(x3, y3, x1, y1, b);
  if (sb != sa) return false;
  int sc = orientation(x1, y1, x2, y2, c);
  if (sc != sa) return false;
  double sum = a + b + c;
  a /= sum;
  b /= sum;
  c /= sum;
  return true;
}

inline int clampi(int v, int lo, int hi) { return v < lo ? lo : (v > hi ? hi : v); }
// int() of a grid coordinate; the clamp only keeps absurd inputs away from undefined conversions.
inline int trunc_int(double v) { return int(std::max(-1e9, std::min(1e9, v))); }
inline int ceil_int(double v) { return trunc_int(std::ceil(v)); }
inline int floor_int(double v) { return trunc_int(std::floor(v)); }

// Everything per triangle that the grid passes need: corners, grid-unit coordinates, cell ranges.
struct Setup {
  int n = 0;
  float dx = 0, origin = -1.0f;
  std::vector<F3> corners;  // [3F]
  std::vector<double> g;    // [9F] grid coordinates fi,fj,fk of p, q, r
  std::vector<int> band;    // [6F] i0,i1,j0,j1,k0,k1 of the exact band (inclusive)
  std::vector<int> cross;   // [4F] j0,j1,k0,k1 of the parity rays (inclusive, may be empty)
};

Setup make_setup(const std::vector<Vec3>& x, const std::vector<Tri>& tri, int64_t n64, int exact_band,
                 const char* where) {
  PUP_CHECK(n64 >= 1 && n64 <= 2048, where, "grid size: got ", n64, ", expected in [1, 2048]");
  PUP_CHECK(exact_band >= 0, where, "exact band: got ", exact_band, ", expected >= 0");
  for (size_t v = 0; v < x.size(); ++v)
    for (int a = 0; a < 3; ++a)
      PUP_CHECK(std::isfinite(x[v][a]), where, "vertex ", v, " has a non-finite coordinate: got ", x[v][a]);
  Setup s;
  s.n = int(n64);
  s.dx = 2.0f / float(s.n);
  size_t F = tri.size();
  s.corners.resize(3 * F);
  s.g.resize(9 * F);
  s.band.resize(6 * F);
  s.cross.resize(4 * F);
  const int n = s.n;
  for (size_t t = 0; t < F; ++t) {
    for (int c = 0; c < 3; ++c) {
      int32_t v = tri[t][c];
      PUP_CHECK(v >= 0 && size_t(v) < x.size(), where, "triangle ", t, " vertex index: got ", v,
                ", expected in [0, ", x.size(), ")");
      const Vec3& p = x[size_t(v)];
      s.corners[3 * t + c] = {p[0], p[1], p[2]};
      for (int a = 0; a < 3; ++a) s.g[9 * t + 3 * c + a] = (double(p[a]) - double(s.origin)) / double(s.dx);
    }
    const double* g = &s.g[9 * t];
    for (int a = 0; a < 3; ++a) {
      double lo = std::min(g[a], std::min(g[3 + a], g[6 + a]));
      double hi = std::max(g[a], std::max(g[3 + a], g[6 + a]));
      s.band[6 * t + 2 * a] = clampi(trunc_int(lo) - exact_band, 0, n - 1);
      s.band[6 * t + 2 * a + 1] = clampi(trunc_int(hi) + exact_band + 1, 0, n - 1);
      if (a > 0) {
        s.cross[4 * t + 2 * (a - 1)] = clampi(ceil_int(lo), 0, n - 1);
        s.cross[4 * t + 2 * (a - 1) + 1] = clampi(floor_int(hi), 0, n - 1);
      }
    }
  }
  return s;
}

inline size_t cell(int n, int i, int j, int k) { return size_t(i) + size_t(n) * (size_t(j) + size_t(n) * size_t(k)); }
inline F3 grid_point(const Setup& s, int i, int j, int k) {
  return {float(i) * s.dx + s.origin, float(j) * s.dx + s.origin, float(k) * s.dx + s.origin};
}

// Exact distances of triangle t to the cells of plane k inside its band. A row's distances are
// independent of each other (only the updates are ordered), so they are computed first, in bulk.
void band_plane(const Setup& s, size_t t, int k, float* phi, int32_t* closest) {
  const int* b = &s.band[6 * t];
  const F3* c = &s.corners[3 * t];
  float d[64];
  for (int j = b[2]; j <= b[3]; ++j)
    for (int i0 = b[0]; i0 <= b[1]; i0 += 64) {
      const int m = std::min(64, b[1] - i0 + 1);
      for (int q = 0; q < m; ++q) d[q] = point_triangle_distance(grid_point(s, i0 + q, j, k), c);
      for (int q = 0; q < m; ++q) {
        size_t id = cell(s.n, i0 + q, j, k);
        if (d[q] < phi[id]) {
          phi[id] = d[q];
          closest[id] = int32_t(t);
        }
      }
    }
}

// Crossings of the +x rays through (j, k) with triangle t; a crossing in (i-1, i] counts at i.
void count_plane(const Setup& s, size_t t, int k, int32_t* count) {
  const int* r = &s.cross[4 * t];
  const double* g = &s.g[9 * t];
  for (int j = r[0]; j <= r[1]; ++j) {
    double a, b, c;
    if (!point_in_triangle_2d(j, k, g[1], g[2], g[4], g[5], g[7], g[8], a, b, c)) continue;
    double fi = a * g[0] + b * g[3] + c * g[6];
    int ii = ceil_int(fi);
    if (ii < 0)
      ++count[cell(s.n, 0, j, k)];  // everything on the -x side of the grid joins the first interval
    else if (ii < s.n)
      ++count[cell(s.n, ii, j, k)];
  }
}

// The grid state of the sweeps. Two records (fast path only) let a cell skip neighbours whose
// verdict is already known; both are exact because phi only decreases, so a triangle that lost at a
// cell (or was replaced there) loses there forever:
//  - losers: per cell, the last two triangles known to lose;
//  - changed: per cell, the sweep (0..15, -1 = the band pass) in which its triangle last changed. In
//    the second pass a neighbour unchanged since the same-direction sweep of the first pass offers
//    a triangle this cell already judged then (it was upstream, so visited before this cell).
struct Field {
  float* phi;
  int32_t* closest;
  int32_t* losers = nullptr;  // [2 * cells]
  int8_t* changed = nullptr;  // [cells]
  int sweep = 0;              // index of the running sweep
  int judged_until = -2;      // neighbours with changed <= this were judged by the cell already
};

inline void remember_loser(const Field& f, size_t id, int32_t t) {
  f.losers[2 * id + 1] = f.losers[2 * id];
  f.losers[2 * id] = t;
}

// One neighbour of a sweep, as SDFGen: take its triangle if that is closer.
inline void relax(const Setup& s, F3 gx, size_t id, size_t nb, const Field& f) {
  int32_t t = f.closest[nb];
  if (t < 0) return;
  float d = point_triangle_distance(gx, &s.corners[3 * size_t(t)]);
  if (d < f.phi[id]) {
    f.phi[id] = d;
    f.closest[id] = t;
  }
}

// The cell update of a (di, dj, dk) sweep, neighbours in SDFGen's order (ties keep the first).
inline void sweep_cell(const Setup& s, int i, int j, int k, int di, int dj, int dk, const Field& f) {
  const int64_t n = s.n;
  size_t id = cell(s.n, i, j, k);
  const int64_t oi = di, oj = dj * n, ok = dk * n * n;  // upstream neighbour = id - offset
  const size_t nb[7] = {size_t(int64_t(id) - oi),      size_t(int64_t(id) - oj),      size_t(int64_t(id) - oi - oj),
                        size_t(int64_t(id) - ok),      size_t(int64_t(id) - oi - ok), size_t(int64_t(id) - oj - ok),
                        size_t(int64_t(id) - oi - oj - ok)};
  F3 gx = grid_point(s, i, j, k);
  if (!f.losers) {
    for (int q = 0; q < 7; ++q) relax(s, gx, id, nb[q], f);
    return;
  }
  // Fast path: gather the triangles whose verdict is unknown, measure them all (independent work),
  // then apply them in neighbour order. Dropping repeats is exact: a triangle's second offer meets a
  // phi no larger than its own distance.
  int32_t cand[7];
  int nc = 0;
  const int32_t own = f.closest[id], l0 = f.losers[2 * id], l1 = f.losers[2 * id + 1];
  for (int q = 0; q < 7; ++q) {
    int32_t t = f.closest[nb[q]];
    if (t < 0 || f.changed[nb[q]] <= f.judged_until || t == own || t == l0 || t == l1) continue;
    bool repeat = false;
    for (int r = 0; r < nc; ++r) repeat |= cand[r] == t;
    if (!repeat) cand[nc++] = t;
  }
  if (nc == 0) return;
  float d[7];
  for (int r = 0; r < nc; ++r) d[r] = point_triangle_distance(gx, &s.corners[3 * size_t(cand[r])]);
  for (int r = 0; r < nc; ++r) {
    if (d[r] < f.phi[id]) {
      if (f.closest[id] >= 0) remember_loser(f, id, f.closest[id]);
      f.changed[id] = int8_t(f.sweep);
      f.phi[id] = d[r];
      f.closest[id] = cand[r];
    } else {
      remember_loser(f, id, cand[r]);
    }
  }
}

constexpr int kSweeps[8][3] = {{+1, +1, +1}, {-1, -1, -1}, {+1, +1, -1}, {-1, -1, +1},
                               {+1, -1, +1}, {-1, +1, -1}, {+1, -1, -1}, {-1, +1, +1}};

// Position u (1..n-1) along a sweep axis -> grid index; u - 1 is always the upstream neighbour.
inline int sweep_index(int u, int d, int n) { return d > 0 ? u : n - 1 - u; }

void sweep_naive(const Setup& s, int di, int dj, int dk, const Field& f) {
  const int n = s.n;
  for (int uk = 1; uk < n; ++uk)
    for (int uj = 1; uj < n; ++uj)
      for (int ui = 1; ui < n; ++ui)
        sweep_cell(s, sweep_index(ui, di, n), sweep_index(uj, dj, n), sweep_index(uk, dk, n), di, dj, dk, f);
}

// A cell reads only neighbours that are upstream on every axis, and each cell is written once per
// sweep, so any order that visits upstream cells first gives SDFGen's result. Planes (along the
// sweep's k) are dealt round-robin to the threads and pipelined: row j of a plane starts once the
// plane before has finished row j. Rows stay in sequential order (cache friendly), and the only
// synchronisation is a per-plane row counter, so a descheduled thread costs little.
void sweep_pipelined(const Setup& s, int di, int dj, int dk, const Field& f, std::vector<std::atomic<int>>& rows) {
  const int n = s.n;
  if (n < 2) return;
  for (auto& r : rows) r.store(0, std::memory_order_relaxed);
  rows[0].store(n, std::memory_order_relaxed);  // plane u = 0 is never visited: always complete
#pragma omp parallel
  {
    const int team = omp_get_num_threads(), me = omp_get_thread_num();
    for (int uk = 1 + me; uk < n; uk += team) {
      const int k = sweep_index(uk, dk, n);
      for (int uj = 1; uj < n; ++uj) {
        // Rows uj - 1 and uj of the previous plane are upstream of this row.
        while (rows[size_t(uk - 1)].load(std::memory_order_acquire) < uj + 1) std::this_thread::yield();
        const int j = sweep_index(uj, dj, n);
        for (int ui = 1; ui < n; ++ui) sweep_cell(s, sweep_index(ui, di, n), j, k, di, dj, dk, f);
        rows[size_t(uk)].store(uj + 1, std::memory_order_release);  // rows < uj + 1 are final
      }
    }
  }
}

// Parity sign along +x, then the [x][y][z] layout of the NumPy result.
Tensor finish(const Setup& s, std::vector<float>& phi, const std::vector<int32_t>& count) {
  const int n = s.n;
#pragma omp parallel for schedule(static)
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j) {
      int total = 0;
      for (int i = 0; i < n; ++i) {
        total += count[cell(n, i, j, k)];
        if (total % 2 == 1) phi[cell(n, i, j, k)] = -phi[cell(n, i, j, k)];
      }
    }
  Tensor out = empty({n, n, n}, DType::F32);
  float* o = out.data<float>();
#pragma omp parallel for schedule(static)
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) o[(size_t(i) * size_t(n) + size_t(j)) * size_t(n) + size_t(k)] = phi[cell(n, i, j, k)];
  return out;
}

}  // namespace

Tensor mesh_sdf_naive(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t n64,
                      int exact_band) {
  Setup s = make_setup(positions, triangles, n64, exact_band, "mesh_sdf_naive");
  const int n = s.n;
  size_t cells = size_t(n) * size_t(n) * size_t(n);
  std::vector<float> phi(cells, float(n + n + n) * s.dx);  // upper bound on any distance
  std::vector<int32_t> closest(cells, -1), count(cells, 0);
  for (size_t t = 0; t < triangles.size(); ++t) {
    const int* b = &s.band[6 * t];
    for (int k = b[4]; k <= b[5]; ++k) band_plane(s, t, k, phi.data(), closest.data());
    const int* r = &s.cross[4 * t];
    for (int k = r[2]; k <= r[3]; ++k) count_plane(s, t, k, count.data());
  }
  for (int pass = 0; pass < 2; ++pass)
    for (const auto& d : kSweeps) sweep_naive(s, d[0], d[1], d[2], Field{phi.data(), closest.data(), nullptr});
  return finish(s, phi, count);
}

Tensor mesh_sdf(const std::vector<Vec3>& positions, const std::vector<Tri>& triangles, int64_t n64,
                const SdfOptions& options) {
  Setup s = make_setup(positions, triangles, n64, options.exact_band, "mesh_sdf");
  const int n = s.n;
  const size_t F = triangles.size();
  size_t cells = size_t(n) * size_t(n) * size_t(n);
  std::vector<float> phi(cells, float(n + n + n) * s.dx);
  std::vector<int32_t> closest(cells, -1), count(cells, 0);
  auto report = [&](float f) {
    if (options.progress) options.progress(f);
  };

  // Triangles binned by the k planes they touch, each bin in triangle order: per cell the updates
  // then arrive in SDFGen's order, and planes are disjoint outputs for the threads.
  auto plane_range = [&](size_t t, int& lo, int& hi) {
    lo = s.band[6 * t + 4];
    hi = s.band[6 * t + 5];
    if (s.cross[4 * t + 2] <= s.cross[4 * t + 3]) {
      lo = std::min(lo, s.cross[4 * t + 2]);
      hi = std::max(hi, s.cross[4 * t + 3]);
    }
  };
  std::vector<int64_t> start(size_t(n) + 1, 0);
  for (size_t t = 0; t < F; ++t) {
    int lo, hi;
    plane_range(t, lo, hi);
    for (int k = lo; k <= hi; ++k) ++start[size_t(k) + 1];
  }
  for (int k = 0; k < n; ++k) start[size_t(k) + 1] += start[size_t(k)];
  std::vector<int32_t> bins(size_t(start[size_t(n)]));
  {
    std::vector<int64_t> fill(start.begin(), start.end() - 1);
    for (size_t t = 0; t < F; ++t) {
      int lo, hi;
      plane_range(t, lo, hi);
      for (int k = lo; k <= hi; ++k) bins[size_t(fill[size_t(k)]++)] = int32_t(t);
    }
  }
#pragma omp parallel for schedule(dynamic, 1)
  for (int k = 0; k < n; ++k)
    for (int64_t e = start[size_t(k)]; e < start[size_t(k) + 1]; ++e) {
      size_t t = size_t(bins[size_t(e)]);
      if (k >= s.band[6 * t + 4] && k <= s.band[6 * t + 5]) band_plane(s, t, k, phi.data(), closest.data());
      if (k >= s.cross[4 * t + 2] && k <= s.cross[4 * t + 3]) count_plane(s, t, k, count.data());
    }
  report(0.2f);

  std::vector<int32_t> losers(2 * cells, -1);
  std::vector<int8_t> changed(cells, -1);
  Field field{phi.data(), closest.data(), losers.data(), changed.data()};
  std::vector<std::atomic<int>> rows(static_cast<size_t>(n));
  int done = 0;
  for (int pass = 0; pass < 2; ++pass)
    for (const auto& d : kSweeps) {
      field.sweep = done;
      field.judged_until = pass == 0 ? -2 : done - 8;
      sweep_pipelined(s, d[0], d[1], d[2], field, rows);
      report(0.2f + 0.75f * float(++done) / 16.0f);
    }
  Tensor out = finish(s, phi, count);
  report(1.0f);
  return out;
}

}  // namespace pup::rig
