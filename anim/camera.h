#pragma once
// The reference's camera (spec 5.2): PyTorch3D FoVPerspectiveCameras. Camera space has +X left,
// +Y up and +Z forward (the viewing direction); X_cam = R x + T with column vectors. NDC is
// x_ndc = s X / Z, y_ndc = s Y / Z with s = 1 / tan(fov / 2) (x divided by the aspect ratio);
// screen pixels are u = W/2 - (min(H, W)/2) x_ndc, v = H/2 - (min(H, W)/2) y_ndc, origin at the
// top-left corner of the image, pixel (i, j) centred at (i + 0.5, j + 0.5).
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/tensor.h"

namespace pup::anim {

// x_fov of the reference's camera jsons (radians); 39.5978 degrees.
constexpr double kReferenceFovRad = 0.6911112070083618;
constexpr double kReferenceFovDeg = kReferenceFovRad * 57.29577951308232;

struct Camera {
  std::array<double, 9> R{-1, 0, 0, 0, 1, 0, 0, 0, -1};  // world -> camera, row-major
  std::array<double, 3> T{0, 0, 2};
  double fov_deg = kReferenceFovDeg;
  double aspect = 1;
  double znear = 0.1, zfar = 100;
  int64_t width = 512, height = 512;  // the image the screen coordinates refer to

  double focal() const;                  // s = 1 / tan(fov / 2)
  std::array<double, 3> center() const;  // camera position in the world, -R^T T
  // PyTorch3D's get_full_projection_transform().get_matrix(): row-vector convention,
  // [x, y, z, 1] M = homogeneous NDC (x_ndc w, y_ndc w, z_ndc w, w), row-major.
  std::array<double, 16> full_projection_rowvec() const;
};

// The eight views of the reference (front, back, left, right, front_left, front_right,
// back_left, back_right): distance 2 from the origin, looking at it, world +Y up.
const std::vector<std::string>& view_names();
Camera named_view(const std::string& name, int64_t image_size = 512);
// PyTorch3D look_at_view_transform: camera at `eye` looking at `at` with `up` roughly up.
Camera look_at_camera(const std::array<double, 3>& eye, const std::array<double, 3>& at,
                      const std::array<double, 3>& up, int64_t image_size = 512,
                      double fov_deg = kReferenceFovDeg);
// The reference create_camera_from_blender_params: Blender matrix_world (row-major) and x_fov.
Camera camera_from_blender(const std::array<double, 16>& matrix_world, double x_fov_rad,
                           int64_t image_size = 512);

// What a camera file may say, filled by io::read_camera_json (anim reads no file formats). The
// most specific description wins: R_w2c + T, then world_to_camera_gl, then position / look_at /
// up, then the Blender matrix, then the named view.
struct CameraDesc {
  std::string view;
  int64_t width = 0, height = 0;  // 0: unset (512)
  double fov_deg = 0;             // 0: unset (the reference fov)
  double znear = 0.1, zfar = 100;
  std::optional<std::array<double, 9>> R_w2c;  // PyTorch3D camera axes, column vectors
  std::optional<std::array<double, 3>> T;
  std::optional<std::array<double, 16>> world_to_camera_gl;  // OpenGL axes, row-major
  std::optional<std::array<double, 3>> position, look_at, up;
  std::optional<std::array<double, 16>> blender_matrix_world;
  double blender_x_fov = 0;
  std::optional<std::array<double, 3>> light_position;  // world; the renderer's default otherwise
};
Camera make_camera(const CameraDesc& d);

// Differentiable projections of points [..., 3] (f32/f64), one fused node each.
Tensor transform_points_view(const Camera& cam, const Tensor& points);    // [..., 3] camera space
Tensor transform_points_ndc(const Camera& cam, const Tensor& points);     // [..., 3] x, y, z_ndc
Tensor transform_points_screen(const Camera& cam, const Tensor& points);  // [..., 3] u, v, z_ndc
Tensor project_points(const Camera& cam, const Tensor& points);           // [..., 2] u, v pixels

}  // namespace pup::anim
