#include "anim/preview.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "anim/raster.h"
#include "core/error.h"

namespace pup::anim {

RgbImage::RgbImage(int w, int h, Rgb fill) : width(w), height(h) {
  PUP_CHECK(w > 0 && h > 0, "anim.preview", "image size: got ", w, " x ", h, ", expected positive");
  pixels.resize(size_t(w) * size_t(h) * 3);
  for (size_t k = 0; k < pixels.size(); k += 3) {
    pixels[k] = fill[0];
    pixels[k + 1] = fill[1];
    pixels[k + 2] = fill[2];
  }
}

Rgb RgbImage::get(int y, int x) const {
  const uint8_t* p = &pixels[(size_t(y) * size_t(width) + size_t(x)) * 3];
  return {p[0], p[1], p[2]};
}

void RgbImage::set(int y, int x, Rgb c) {
  if (x < 0 || y < 0 || x >= width || y >= height) return;
  uint8_t* p = &pixels[(size_t(y) * size_t(width) + size_t(x)) * 3];
  p[0] = c[0];
  p[1] = c[1];
  p[2] = c[2];
}

void RgbImage::blend(int y, int x, Rgb c, double a) {
  if (x < 0 || y < 0 || x >= width || y >= height || a <= 0) return;
  a = std::min(a, 1.0);
  uint8_t* p = &pixels[(size_t(y) * size_t(width) + size_t(x)) * 3];
  for (int k = 0; k < 3; ++k) p[k] = uint8_t(std::lround(p[k] * (1 - a) + c[size_t(k)] * a));
}

std::array<double, 3> PreviewFrame::apply(const rig::Vec3& p) const {
  return {(p[0] - center[0]) * scale, (p[1] - center[1]) * scale, (p[2] - center[2]) * scale};
}

PreviewFrame preview_frame(const std::vector<rig::Vec3>& positions) {
  PreviewFrame f;
  if (positions.empty()) return f;
  rig::Bounds b = rig::bounds(positions);
  double diag = 0;
  for (int k = 0; k < 3; ++k) {
    f.center[size_t(k)] = 0.5 * (double(b.min[size_t(k)]) + double(b.max[size_t(k)]));
    double e = double(b.max[size_t(k)]) - double(b.min[size_t(k)]);
    diag += e * e;
  }
  diag = std::sqrt(diag);
  // The views' half field at the origin is 2 tan(19.8 deg) = 0.72: a diagonal of 1.3 leaves a
  // margin whichever way the box turns.
  f.scale = diag > 0 ? 1.3 / diag : 1.0;
  return f;
}

std::array<double, 3> project_point(const Camera& cam, const PreviewFrame& f, const rig::Vec3& p) {
  std::array<double, 3> w = f.apply(p), c{};
  for (int r = 0; r < 3; ++r)
    c[size_t(r)] = cam.R[size_t(3 * r)] * w[0] + cam.R[size_t(3 * r + 1)] * w[1] + cam.R[size_t(3 * r + 2)] * w[2] +
                   cam.T[size_t(r)];
  if (c[2] <= 1e-12) return {0, 0, c[2]};
  const double s = cam.focal(), half = 0.5 * double(std::min(cam.width, cam.height));
  double xn = s * c[0] / c[2] / cam.aspect, yn = s * c[1] / c[2];
  return {0.5 * double(cam.width) - half * xn, 0.5 * double(cam.height) - half * yn, c[2]};
}

MeshImage render_mesh(const rig::Mesh& mesh, const Camera& cam, const PreviewFrame& f,
                      const std::vector<rig::Vec3>& colors) {
  const int W = int(cam.width), H = int(cam.height);
  MeshImage out;
  out.image = RgbImage(W, H);
  out.depth.assign(size_t(W) * size_t(H), -1.0f);
  const int64_t V = mesh.num_vertices(), F = mesh.num_triangles();
  if (V == 0 || F == 0) return out;
  PUP_CHECK(colors.empty() || int64_t(colors.size()) == V, "anim.render_mesh", "colors: got ", colors.size(),
            ", expected one per vertex (", V, ")");
  std::vector<float> pv(size_t(V) * 3), pc(size_t(V) * 3);
  std::vector<int64_t> pf(size_t(F) * 3);
  for (int64_t v = 0; v < V; ++v) {
    auto w = f.apply(mesh.positions[size_t(v)]);
    for (int k = 0; k < 3; ++k) {
      pv[size_t(3 * v + k)] = float(w[size_t(k)]);
      float c = 0.78f;
      if (!colors.empty()) c = colors[size_t(v)][size_t(k)];
      else if (int64_t(mesh.colors.size()) == V) c = mesh.colors[size_t(v)][size_t(k)];
      pc[size_t(3 * v + k)] = std::clamp(c, 0.0f, 1.0f);
    }
  }
  for (int64_t t = 0; t < F; ++t)
    for (int k = 0; k < 3; ++k) pf[size_t(3 * t + k)] = mesh.triangles[size_t(t)][size_t(k)];
  RenderOptions o;
  o.rgb = true;
  o.silhouette = false;
  o.depth = true;
  o.shading.light_location = cam.center();
  // Brighter than the reference's 0.5 ambient so that colour maps read true where lit head-on.
  o.shading.ambient = {0.45, 0.45, 0.45};
  o.shading.diffuse = {0.55, 0.55, 0.55};
  o.shading.specular = {0.08, 0.08, 0.08};
  Render r = render(from_vector<float>(pv, {V, 3}), from_vector<int64_t>(pf, {F, 3}), from_vector<float>(pc, {V, 3}),
                    cam, o);
  std::vector<float> rgb = r.rgb.to_vector<float>(), z = r.zbuf.to_vector<float>();
  for (size_t k = 0; k < rgb.size(); ++k) out.image.pixels[k] = uint8_t(std::lround(std::clamp(rgb[k], 0.0f, 1.0f) * 255));
  out.depth = std::move(z);
  return out;
}

namespace {

// Distance from (x, y) to segment ab and the parameter of the closest point.
double segment_distance(double x, double y, double ax, double ay, double bx, double by, double* t_out) {
  double dx = bx - ax, dy = by - ay, l2 = dx * dx + dy * dy;
  double t = l2 > 0 ? std::clamp(((x - ax) * dx + (y - ay) * dy) / l2, 0.0, 1.0) : 0.0;
  *t_out = t;
  double px = ax + t * dx - x, py = ay + t * dy - y;
  return std::sqrt(px * px + py * py);
}

bool hidden(const std::vector<float>* depth, int W, int H, int x, int y, double z) {
  if (!depth || x < 0 || y < 0 || x >= W || y >= H) return false;
  float d = (*depth)[size_t(y) * size_t(W) + size_t(x)];
  return d >= 0 && z > double(d) * 1.001 + 1e-4;
}

void draw_disc(RgbImage& img, double cx, double cy, double r, Rgb c, double alpha) {
  for (int y = int(std::floor(cy - r - 1)); y <= int(std::ceil(cy + r + 1)); ++y)
    for (int x = int(std::floor(cx - r - 1)); x <= int(std::ceil(cx + r + 1)); ++x) {
      double d = std::hypot(x + 0.5 - cx, y + 0.5 - cy);
      img.blend(y, x, c, alpha * std::clamp(r + 0.5 - d, 0.0, 1.0));
    }
}

void draw_ring(RgbImage& img, double cx, double cy, double r, double width, Rgb c) {
  for (int y = int(std::floor(cy - r - width - 1)); y <= int(std::ceil(cy + r + width + 1)); ++y)
    for (int x = int(std::floor(cx - r - width - 1)); x <= int(std::ceil(cx + r + width + 1)); ++x) {
      double d = std::abs(std::hypot(x + 0.5 - cx, y + 0.5 - cy) - r);
      img.blend(y, x, c, std::clamp(width / 2 + 0.5 - d, 0.0, 1.0));
    }
}

}  // namespace

void draw_skeleton(RgbImage& img, const rig::Skeleton& s, const Camera& cam, const PreviewFrame& f,
                   const SkeletonStyle& st, const std::vector<float>* depth) {
  const int J = s.num_joints();
  const std::vector<float>* dz = st.depth_aware ? depth : nullptr;
  PUP_CHECK(!dz || dz->size() == size_t(img.width) * size_t(img.height), "anim.draw_skeleton", "depth: got ",
            dz ? dz->size() : 0, " values, expected ", size_t(img.width) * size_t(img.height));
  std::vector<std::array<double, 3>> p(static_cast<size_t>(J));
  for (int j = 0; j < J; ++j) p[size_t(j)] = project_point(cam, f, s.joints[size_t(j)]);
  for (int j = 0; j < J; ++j) {
    int pa = s.parents[size_t(j)];
    if (pa < 0) continue;
    auto a = p[size_t(pa)], b = p[size_t(j)];
    if (a[2] <= 0 || b[2] <= 0) continue;
    double hw = st.bone_width / 2;
    int xa = int(std::floor(std::min(a[0], b[0]) - hw - 1)), xb = int(std::ceil(std::max(a[0], b[0]) + hw + 1));
    int ya = int(std::floor(std::min(a[1], b[1]) - hw - 1)), yb = int(std::ceil(std::max(a[1], b[1]) + hw + 1));
    xa = std::max(xa, 0), ya = std::max(ya, 0), xb = std::min(xb, img.width - 1), yb = std::min(yb, img.height - 1);
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) {
        double t;
        double d = segment_distance(x + 0.5, y + 0.5, a[0], a[1], b[0], b[1], &t);
        double cov = std::clamp(hw + 0.5 - d, 0.0, 1.0);
        if (cov <= 0) continue;
        if (hidden(dz, img.width, img.height, x, y, a[2] + t * (b[2] - a[2]))) cov *= st.hidden_alpha;
        img.blend(y, x, st.bone, cov);
      }
  }
  for (int j = 0; j < J; ++j) {
    auto q = p[size_t(j)];
    if (q[2] <= 0) continue;
    double alpha = hidden(dz, img.width, img.height, int(std::floor(q[0])), int(std::floor(q[1])), q[2])
                       ? st.hidden_alpha
                       : 1.0;
    bool root = s.parents[size_t(j)] < 0;
    double r = root ? 1.5 * st.joint_radius : st.joint_radius;
    draw_disc(img, q[0], q[1], r, root ? st.root : st.joint, alpha);
    if (root) draw_ring(img, q[0], q[1], r + 1.5, 1.5, {30, 30, 30});
  }
}

rig::Vec3 colormap(double t, Colormap map) {
  t = std::isfinite(t) ? std::clamp(t, 0.0, 1.0) : 0.0;
  if (map == Colormap::Turbo) {
    // Mikhailov's polynomial fit of Google's Turbo map.
    double r = 0.13572138 + t * (4.61539260 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
    double g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
    double b = 0.10667330 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
    return {float(std::clamp(r, 0.0, 1.0)), float(std::clamp(g, 0.0, 1.0)), float(std::clamp(b, 0.0, 1.0))};
  }
  // matplotlib's viridis sampled every 0.1, interpolated linearly.
  static const float kViridis[11][3] = {
      {0.267f, 0.005f, 0.329f}, {0.283f, 0.141f, 0.458f}, {0.254f, 0.265f, 0.530f}, {0.207f, 0.372f, 0.553f},
      {0.164f, 0.471f, 0.558f}, {0.128f, 0.567f, 0.551f}, {0.135f, 0.659f, 0.518f}, {0.208f, 0.718f, 0.473f},
      {0.478f, 0.821f, 0.318f}, {0.741f, 0.873f, 0.149f}, {0.993f, 0.906f, 0.144f}};
  double x = t * 10;
  int i = std::min(int(x), 9);
  double a = x - i;
  rig::Vec3 c;
  for (int k = 0; k < 3; ++k) c[size_t(k)] = float(kViridis[i][k] * (1 - a) + kViridis[i + 1][k] * a);
  return c;
}

std::vector<rig::Vec3> weight_colors(const rig::SkinWeights& w, int32_t joint, Colormap map) {
  PUP_CHECK(joint >= 0 && joint < w.num_joints, "anim.weight_colors", "joint: got ", joint, ", expected 0..",
            w.num_joints - 1);
  std::vector<rig::Vec3> c(size_t(w.num_vertices));
  for (int64_t v = 0; v < w.num_vertices; ++v) c[size_t(v)] = colormap(w.at(v, joint), map);
  return c;
}

std::vector<int32_t> heat_joints(const rig::SkinWeights& w, int count) {
  std::vector<double> total(size_t(w.num_joints), 0.0);
  for (int64_t v = 0; v < w.num_vertices; ++v)
    for (int32_t j = 0; j < w.num_joints; ++j) total[size_t(j)] += w.at(v, j);
  std::vector<int32_t> idx(size_t(w.num_joints));
  std::iota(idx.begin(), idx.end(), 0);
  std::stable_sort(idx.begin(), idx.end(), [&](int32_t a, int32_t b) { return total[size_t(a)] > total[size_t(b)]; });
  while (!idx.empty() && total[size_t(idx.back())] <= 0) idx.pop_back();
  if (int(idx.size()) > count) idx.resize(size_t(std::max(count, 0)));
  return idx;
}

namespace {

// 3x5 glyphs, one row per entry, bit 2 the leftmost column.
struct Glyph {
  char c;
  uint8_t rows[5];
};
const Glyph kFont[] = {
    {'0', {7, 5, 5, 5, 7}}, {'1', {2, 6, 2, 2, 7}}, {'2', {7, 1, 7, 4, 7}}, {'3', {7, 1, 7, 1, 7}},
    {'4', {5, 5, 7, 1, 1}}, {'5', {7, 4, 7, 1, 7}}, {'6', {7, 4, 7, 5, 7}}, {'7', {7, 1, 1, 1, 1}},
    {'8', {7, 5, 7, 5, 7}}, {'9', {7, 5, 7, 1, 7}}, {'A', {2, 5, 7, 5, 5}}, {'B', {6, 5, 6, 5, 6}},
    {'C', {3, 4, 4, 4, 3}}, {'D', {6, 5, 5, 5, 6}}, {'E', {7, 4, 6, 4, 7}}, {'F', {7, 4, 6, 4, 4}},
    {'G', {3, 4, 5, 5, 3}}, {'H', {5, 5, 7, 5, 5}}, {'I', {7, 2, 2, 2, 7}}, {'J', {1, 1, 1, 5, 2}},
    {'K', {5, 5, 6, 5, 5}}, {'L', {4, 4, 4, 4, 7}}, {'M', {5, 7, 7, 5, 5}}, {'N', {6, 5, 5, 5, 5}},
    {'O', {2, 5, 5, 5, 2}}, {'P', {6, 5, 6, 4, 4}}, {'Q', {2, 5, 5, 6, 3}}, {'R', {6, 5, 6, 5, 5}},
    {'S', {3, 4, 2, 1, 6}}, {'T', {7, 2, 2, 2, 2}}, {'U', {5, 5, 5, 5, 7}}, {'V', {5, 5, 5, 5, 2}},
    {'W', {5, 5, 7, 7, 5}}, {'X', {5, 5, 2, 5, 5}}, {'Y', {5, 5, 2, 2, 2}}, {'Z', {7, 1, 2, 4, 7}},
    {' ', {0, 0, 0, 0, 0}}, {'-', {0, 0, 7, 0, 0}}, {'_', {0, 0, 0, 0, 7}}, {'.', {0, 0, 0, 0, 2}},
    {':', {0, 2, 0, 2, 0}}, {'/', {1, 1, 2, 4, 4}}, {'#', {5, 7, 5, 7, 5}}, {'%', {5, 1, 2, 4, 5}},
};

const uint8_t* glyph(char c) {
  if (c >= 'a' && c <= 'z') c = char(c - 'a' + 'A');
  for (const Glyph& g : kFont)
    if (g.c == c) return g.rows;
  static const uint8_t box[5] = {7, 5, 5, 5, 7};
  return box;
}

}  // namespace

void draw_text(RgbImage& img, int x, int y, const std::string& text, Rgb color, int scale) {
  for (size_t k = 0; k < text.size(); ++k) {
    const uint8_t* rows = glyph(text[k]);
    int gx = x + int(k) * 4 * scale;
    for (int r = 0; r < 5; ++r)
      for (int c = 0; c < 3; ++c)
        if (rows[r] & (4 >> c))
          for (int dy = 0; dy < scale; ++dy)
            for (int dx = 0; dx < scale; ++dx) img.set(y + r * scale + dy, gx + c * scale + dx, color);
  }
}

RgbImage contact_sheet(const std::vector<RgbImage>& frames, int columns, const std::vector<std::string>& labels) {
  PUP_CHECK(!frames.empty(), "anim.contact_sheet", "frames: got none, expected at least one");
  const int w = frames[0].width, h = frames[0].height, n = int(frames.size());
  for (const RgbImage& f : frames)
    PUP_CHECK(f.width == w && f.height == h, "anim.contact_sheet", "frame size: got ", f.width, " x ", f.height,
              ", expected ", w, " x ", h, " like the first");
  if (columns <= 0) columns = int(std::ceil(std::sqrt(double(n))));
  columns = std::min(columns, n);
  const int rows = (n + columns - 1) / columns, gutter = 2;
  RgbImage sheet(gutter + columns * (w + gutter), gutter + rows * (h + gutter));
  for (int i = 0; i < n; ++i) {
    int ox = gutter + (i % columns) * (w + gutter), oy = gutter + (i / columns) * (h + gutter);
    for (int y = 0; y < h; ++y)
      std::copy_n(&frames[size_t(i)].pixels[size_t(y) * size_t(w) * 3], size_t(w) * 3,
                  &sheet.pixels[(size_t(oy + y) * size_t(sheet.width) + size_t(ox)) * 3]);
    if (size_t(i) < labels.size() && !labels[size_t(i)].empty()) {
      int scale = std::max(1, std::min(w, h) / 128);
      const std::string& s = labels[size_t(i)];
      int tw = int(s.size()) * 4 * scale + scale, th = 7 * scale;
      for (int y = 0; y < std::min(th, h); ++y)
        for (int x = 0; x < std::min(tw, w); ++x) sheet.set(oy + y, ox + x, {255, 255, 255});
      draw_text(sheet, ox + scale, oy + scale, s, {0, 0, 0}, scale);
    }
  }
  return sheet;
}

}  // namespace pup::anim
