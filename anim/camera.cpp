#include "anim/camera.h"

#include <cmath>
#include <memory>

#include "anim/vec_math.h"
#include "core/autograd.h"

namespace pup::anim {

namespace {

constexpr double kDegToRad = 0.017453292519943295;

using V3 = std::array<double, 3>;

V3 normalized(const V3& v, const char* where) {
  double n = std::sqrt(vm::dot3(v.data(), v.data()));
  PUP_CHECK(n > 1e-12, where, "degenerate direction: got a zero-length vector");
  return {v[0] / n, v[1] / n, v[2] / n};
}

V3 cross3(const V3& a, const V3& b) {
  V3 o;
  vm::cross(a.data(), b.data(), o.data());
  return o;
}

// 4x4 row-major inverse by Gauss-Jordan with partial pivoting (camera matrices are tiny).
std::array<double, 16> inverse4(const std::array<double, 16>& m, const char* where) {
  double a[4][8];
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 8; ++c) a[r][c] = c < 4 ? m[size_t(4 * r + c)] : (c - 4 == r ? 1.0 : 0.0);
  for (int c = 0; c < 4; ++c) {
    int p = c;
    for (int r = c + 1; r < 4; ++r)
      if (std::abs(a[r][c]) > std::abs(a[p][c])) p = r;
    PUP_CHECK(std::abs(a[p][c]) > 1e-12, where, "singular camera matrix");
    if (p != c)
      for (int k = 0; k < 8; ++k) std::swap(a[p][k], a[c][k]);
    double d = a[c][c];
    for (int k = 0; k < 8; ++k) a[c][k] /= d;
    for (int r = 0; r < 4; ++r) {
      if (r == c || a[r][c] == 0) continue;
      double f = a[r][c];
      for (int k = 0; k < 8; ++k) a[r][k] -= f * a[c][k];
    }
  }
  std::array<double, 16> o;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) o[size_t(4 * r + c)] = a[r][c + 4];
  return o;
}

std::array<double, 16> mul4(const std::array<double, 16>& a, const std::array<double, 16>& b) {
  std::array<double, 16> o{};
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c)
      for (int k = 0; k < 4; ++k) o[size_t(4 * r + c)] += a[size_t(4 * r + k)] * b[size_t(4 * k + c)];
  return o;
}

// World -> camera from a 4x4 row-major matrix in PyTorch3D axes.
Camera from_world_to_camera(const std::array<double, 16>& m, int64_t size, double fov_deg) {
  Camera c;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c.R[size_t(3 * r + k)] = m[size_t(4 * r + k)];
    c.T[size_t(r)] = m[size_t(4 * r + 3)];
  }
  c.width = c.height = size;
  c.fov_deg = fov_deg;
  return c;
}

}  // namespace

double Camera::focal() const { return 1.0 / std::tan(fov_deg * kDegToRad / 2); }

std::array<double, 3> Camera::center() const {
  V3 c;
  vm::mat3_tvec(R.data(), T.data(), c.data());
  return {-c[0], -c[1], -c[2]};
}

std::array<double, 16> Camera::full_projection_rowvec() const {
  // Row-vector world-to-view [[R^T, 0], [T, 1]] times the transposed projection matrix K^T.
  std::array<double, 16> w2v{};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) w2v[size_t(4 * r + c)] = R[size_t(3 * c + r)];
    w2v[size_t(12 + r)] = T[size_t(r)];
  }
  w2v[15] = 1;
  const double s = focal(), a = zfar / (zfar - znear), b = -zfar * znear / (zfar - znear);
  std::array<double, 16> K{};  // column-vector K, then transposed below
  K[0] = s / aspect;
  K[5] = s;
  K[10] = a;
  K[11] = b;
  K[14] = 1;
  std::array<double, 16> Kt{};
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) Kt[size_t(4 * r + c)] = K[size_t(4 * c + r)];
  return mul4(w2v, Kt);
}

const std::vector<std::string>& view_names() {
  static const std::vector<std::string> names{"front",      "back",        "left",      "right",
                                              "front_left", "front_right", "back_left", "back_right"};
  return names;
}

Camera look_at_camera(const std::array<double, 3>& eye, const std::array<double, 3>& at,
                      const std::array<double, 3>& up, int64_t image_size, double fov_deg) {
  const char* where = "anim.look_at_camera";
  V3 z = normalized({at[0] - eye[0], at[1] - eye[1], at[2] - eye[2]}, where);
  V3 x = normalized(cross3(up, z), where);
  V3 y = normalized(cross3(z, x), where);
  Camera c;
  for (int k = 0; k < 3; ++k) {
    c.R[size_t(k)] = x[size_t(k)];
    c.R[size_t(3 + k)] = y[size_t(k)];
    c.R[size_t(6 + k)] = z[size_t(k)];
  }
  V3 re;
  vm::mat3_vec(c.R.data(), eye.data(), re.data());
  c.T = {-re[0], -re[1], -re[2]};
  c.width = c.height = image_size;
  c.fov_deg = fov_deg;
  return c;
}

Camera named_view(const std::string& name, int64_t image_size) {
  const double d = std::sqrt(2.0);
  static const std::vector<V3> eyes{{0, 0, 2}, {0, 0, -2}, {-2, 0, 0}, {2, 0, 0},
                                    {-d, 0, d}, {d, 0, d},   {-d, 0, -d}, {d, 0, -d}};
  const auto& names = view_names();
  for (size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return look_at_camera(eyes[i], {0, 0, 0}, {0, 1, 0}, image_size);
  std::string all;
  for (const auto& n : names) all += (all.empty() ? "" : ", ") + n;
  fail("anim.named_view", str("view: got '", name, "', expected one of ", all));
}

Camera camera_from_blender(const std::array<double, 16>& matrix_world, double x_fov_rad,
                           int64_t image_size) {
  const char* where = "anim.camera_from_blender";
  // Blender Z-up to Y-up, then OpenGL camera axes to PyTorch3D's (x and z flipped).
  const std::array<double, 16> swap{1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1};
  const std::array<double, 16> flip{-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1};
  std::array<double, 16> w2c = mul4(flip, inverse4(mul4(swap, matrix_world), where));
  PUP_CHECK(x_fov_rad > 0 && x_fov_rad < M_PI, where, "x_fov: got ", x_fov_rad,
            ", expected radians in (0, pi)");
  return from_world_to_camera(w2c, image_size, x_fov_rad / kDegToRad);
}

Camera make_camera(const CameraDesc& d) {
  const char* where = "anim.make_camera";
  const int64_t size = d.width > 0 ? d.width : 512;
  PUP_CHECK(d.height <= 0 || d.width <= 0 || d.height == d.width, where, "image size: got ", d.width,
            " x ", d.height, ", expected a square image (the reference renders S x S)");
  const double fov = d.fov_deg > 0 ? d.fov_deg : kReferenceFovDeg;
  Camera c;
  bool fov_from_blender = false;
  if (d.R_w2c && d.T) {
    c.R = *d.R_w2c;
    c.T = *d.T;
  } else if (d.world_to_camera_gl) {
    const auto& m = *d.world_to_camera_gl;
    std::array<double, 16> p3d = m;
    for (int k = 0; k < 4; ++k) {  // diag(-1, 1, -1) on the rows: GL axes -> PyTorch3D axes
      p3d[size_t(k)] = -m[size_t(k)];
      p3d[size_t(8 + k)] = -m[size_t(8 + k)];
    }
    c = from_world_to_camera(p3d, size, fov);
  } else if (d.position) {
    c = look_at_camera(*d.position, d.look_at.value_or(V3{0, 0, 0}), d.up.value_or(V3{0, 1, 0}), size, fov);
  } else if (d.blender_matrix_world) {
    c = camera_from_blender(*d.blender_matrix_world, d.blender_x_fov, size);
    fov_from_blender = d.fov_deg <= 0;
  } else {
    PUP_CHECK(!d.view.empty(), where, "camera: got no rotation, matrix, position or view, expected one");
    c = named_view(d.view, size);
  }
  if (!fov_from_blender) c.fov_deg = fov;
  c.width = c.height = size;
  c.znear = d.znear;
  c.zfar = d.zfar;
  PUP_CHECK(c.znear > 0 && c.zfar > c.znear, where, "clip planes: got near ", c.znear, ", far ", c.zfar,
            ", expected 0 < near < far");
  return c;
}

// ---- Projection ops -------------------------------------------------------------------------

namespace {

enum class Space { View, Ndc, Screen, Pixels };

struct Proj {
  double R[9], T[3], sx, sy, a, b, sc, cx, cy;
  explicit Proj(const Camera& c) {
    for (int i = 0; i < 9; ++i) R[i] = c.R[size_t(i)];
    for (int i = 0; i < 3; ++i) T[i] = c.T[size_t(i)];
    sy = c.focal();
    sx = sy / c.aspect;
    a = c.zfar / (c.zfar - c.znear);
    b = -c.zfar * c.znear / (c.zfar - c.znear);
    sc = double(std::min(c.width, c.height)) / 2;
    cx = double(c.width) / 2;
    cy = double(c.height) / 2;
  }
};

Tensor project(const Camera& cam, const Tensor& points, Space space, const char* where) {
  PUP_CHECK(points.defined() && is_compute_float(points.dtype()), where, "points: expected f32 or f64");
  PUP_CHECK(points.dim() >= 1 && points.size(-1) == 3, where, "points shape: got ",
            shape_str(points.shape()), ", expected [..., 3]");
  const Proj P(cam);
  const int64_t n = points.numel() / 3;
  const int out_w = space == Space::Pixels ? 2 : 3;
  auto in = std::make_shared<const std::vector<double>>(points.to_vector<double>());
  std::vector<double> out(size_t(n * out_w));
#pragma omp parallel for schedule(static) if (n > 8192)
  for (int64_t i = 0; i < n; ++i) {
    double X[3];
    vm::mat3_vec(P.R, in->data() + 3 * i, X);
    for (int k = 0; k < 3; ++k) X[k] += P.T[k];
    double* o = out.data() + i * out_w;
    if (space == Space::View) {
      for (int k = 0; k < 3; ++k) o[k] = X[k];
      continue;
    }
    double xn = P.sx * X[0] / X[2], yn = P.sy * X[1] / X[2], zn = P.a + P.b / X[2];
    if (space == Space::Ndc) {
      o[0] = xn, o[1] = yn, o[2] = zn;
    } else {
      o[0] = P.cx - P.sc * xn;
      o[1] = P.cy - P.sc * yn;
      if (out_w == 3) o[2] = zn;
    }
  }
  Shape os = points.shape();
  os.back() = out_w;
  Tensor result = from_vector<double>(out, os, points.dtype());
  if (needs_grad({points})) {
    attach(result, where, {points}, [P, in, n, space, out_w, ps = points.shape(), dt = points.dtype()](const Tensor& gout) {
      std::vector<double> g = gout.to_vector<double>(), gp(size_t(n * 3));
      for (int64_t i = 0; i < n; ++i) {
        const double* gi = g.data() + i * out_w;
        double X[3], dX[3];
        vm::mat3_vec(P.R, in->data() + 3 * i, X);
        for (int k = 0; k < 3; ++k) X[k] += P.T[k];
        if (space == Space::View) {
          for (int k = 0; k < 3; ++k) dX[k] = gi[k];
        } else {
          double gx = gi[0], gy = gi[1], gz = out_w == 3 ? gi[2] : 0.0;
          if (space != Space::Ndc) gx *= -P.sc, gy *= -P.sc;
          const double xn = P.sx * X[0] / X[2], yn = P.sy * X[1] / X[2];
          dX[0] = gx * P.sx / X[2];
          dX[1] = gy * P.sy / X[2];
          dX[2] = -(gx * xn + gy * yn) / X[2] - gz * P.b / (X[2] * X[2]);
        }
        vm::mat3_tvec(P.R, dX, gp.data() + 3 * i);
      }
      return std::vector<Tensor>{from_vector<double>(gp, ps, dt)};
    });
  }
  return result;
}

}  // namespace

Tensor transform_points_view(const Camera& cam, const Tensor& points) {
  return project(cam, points, Space::View, "anim.transform_points_view");
}
Tensor transform_points_ndc(const Camera& cam, const Tensor& points) {
  return project(cam, points, Space::Ndc, "anim.transform_points_ndc");
}
Tensor transform_points_screen(const Camera& cam, const Tensor& points) {
  return project(cam, points, Space::Screen, "anim.transform_points_screen");
}
Tensor project_points(const Camera& cam, const Tensor& points) {
  return project(cam, points, Space::Pixels, "anim.project_points");
}

}  // namespace pup::anim
