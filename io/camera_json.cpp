#include "io/camera_json.h"

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/error.h"

namespace pup::io {

namespace {

using json = nlohmann::json;

double number(const json& v, const std::string& where, const std::string& field) {
  PUP_CHECK(v.is_number(), where, field, ": got ", v.type_name(), ", expected a number");
  return v.get<double>();
}

// N numbers from a flat array (rows = 1) or from `rows` nested rows, row-major.
template <size_t N>
std::array<double, N> numbers(const json& v, size_t rows, const std::string& where, const std::string& field) {
  std::array<double, N> out{};
  const size_t cols = N / rows;
  if (rows == 1) {
    PUP_CHECK(v.is_array() && v.size() == N, where, field, ": got ", v.dump().substr(0, 80),
              ", expected an array of ", N, " numbers");
    for (size_t c = 0; c < N; ++c) out[c] = number(v[c], where, str(field, "[", c, "]"));
    return out;
  }
  PUP_CHECK(v.is_array() && v.size() == rows, where, field, ": got ", v.dump().substr(0, 80),
            ", expected ", rows, " rows of ", cols, " numbers");
  for (size_t r = 0; r < rows; ++r) {
    const json& row = v[r];
    PUP_CHECK(row.is_array() && row.size() == cols, where, field, " row ", r, ": got ",
              row.dump().substr(0, 80), ", expected ", cols, " numbers");
    for (size_t c = 0; c < cols; ++c) out[r * cols + c] = number(row[c], where, str(field, "[", r, "][", c, "]"));
  }
  return out;
}

}  // namespace

anim::CameraDesc parse_camera_json(const std::string& text, const std::string& name) {
  const std::string where = "io.camera_json " + name;
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    fail(where, str("not valid JSON: ", e.what()));
  }
  PUP_CHECK(j.is_object(), where, "top level: got ", j.type_name(), ", expected an object");
  anim::CameraDesc d;
  if (j.contains("view")) {
    PUP_CHECK(j["view"].is_string(), where, "view: got ", j["view"].type_name(), ", expected a string");
    d.view = j["view"].get<std::string>();
  }
  if (j.contains("image_size")) {
    auto hw = numbers<2>(j["image_size"], 1, where, "image_size");
    d.height = int64_t(hw[0]);
    d.width = int64_t(hw[1]);
  }
  if (j.contains("width")) d.width = int64_t(number(j["width"], where, "width"));
  if (j.contains("height")) d.height = int64_t(number(j["height"], where, "height"));
  PUP_CHECK(d.width >= 0 && d.height >= 0, where, "image size: got ", d.width, " x ", d.height,
            ", expected positive sizes");
  // PyTorch3D's fov is the vertical one (x follows through the aspect ratio).
  if (j.contains("fov_y_deg")) d.fov_deg = number(j["fov_y_deg"], where, "fov_y_deg");
  else if (j.contains("fov_x_deg")) d.fov_deg = number(j["fov_x_deg"], where, "fov_x_deg");
  if (j.contains("near")) d.znear = number(j["near"], where, "near");
  if (j.contains("far")) d.zfar = number(j["far"], where, "far");
  if (j.contains("pytorch3d")) {
    const json& p = j["pytorch3d"];
    PUP_CHECK(p.is_object(), where, "pytorch3d: got ", p.type_name(), ", expected an object");
    if (p.contains("R_w2c_rows") && p.contains("T")) {
      d.R_w2c = numbers<9>(p["R_w2c_rows"], 3, where, "pytorch3d.R_w2c_rows");
      d.T = numbers<3>(p["T"], 1, where, "pytorch3d.T");
    }
  }
  if (j.contains("world_to_camera_gl"))
    d.world_to_camera_gl = numbers<16>(j["world_to_camera_gl"], 4, where, "world_to_camera_gl");
  if (j.contains("position")) d.position = numbers<3>(j["position"], 1, where, "position");
  if (j.contains("look_at")) d.look_at = numbers<3>(j["look_at"], 1, where, "look_at");
  if (j.contains("up")) d.up = numbers<3>(j["up"], 1, where, "up");
  if (j.contains("matrix_world")) {
    d.blender_matrix_world = numbers<16>(j["matrix_world"], 4, where, "matrix_world");
    PUP_CHECK(j.contains("x_fov"), where, "x_fov: missing, expected it next to matrix_world");
    d.blender_x_fov = number(j["x_fov"], where, "x_fov");
  }
  if (j.contains("lighting") && j["lighting"].is_object() && j["lighting"].contains("point_light_position"))
    d.light_position = numbers<3>(j["lighting"]["point_light_position"], 1, where, "lighting.point_light_position");
  return d;
}

anim::CameraDesc read_camera_json(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  PUP_CHECK(f.good(), "io.camera_json", "cannot open '", path, "'");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_camera_json(ss.str(), path);
}

}  // namespace pup::io
