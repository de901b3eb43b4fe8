#include "io/clip_case.h"

#include <algorithm>
#include <cstring>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "io/camera_json.h"
#include "io/file_bytes.h"

namespace pup::io {

namespace {

using json = nlohmann::json;
namespace fs = std::filesystem;

json parse_json_file(const std::string& path, const std::string& where) {
  std::vector<uint8_t> bytes = read_file_bytes(path, where);
  try {
    return json::parse(bytes.begin(), bytes.end());
  } catch (const json::exception& e) {
    throw Error(str("[", where, "] '", path, "': not valid JSON: ", e.what()));
  }
}

const json& field(const json& j, const char* name, const std::string& file) {
  PUP_CHECK(j.is_object() && j.contains(name), "io.read_clip_case", "'", file, "': missing field '", name, "'");
  return j.at(name);
}

template <class T>
T get(const json& j, const char* name, const std::string& file) {
  const json& v = field(j, name, file);
  try {
    return v.get<T>();
  } catch (const json::exception&) {
    throw Error(str("[io.read_clip_case] '", file, "': field '", name, "': got ", v.dump().substr(0, 60),
                    ", expected another type"));
  }
}

std::vector<std::string> sorted_files(const std::string& dir, const char* ext) {
  std::vector<std::string> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file() && e.path().extension() == ext) out.push_back(e.path().string());
  std::sort(out.begin(), out.end());
  return out;
}

struct Bin {
  std::vector<uint8_t> bytes;
  json arrays;
  std::string file;

  // Copies array `name` (expected dtype and rank), keeping the first `keep_rows` rows of axis 0
  // when keep_rows >= 0.
  Tensor take(const char* name, const char* dtype, size_t rank, int64_t keep_rows) const {
    PUP_CHECK(arrays.contains(name), "io.read_clip_case", "'", file, "': gt.json lists no array '", name, "'");
    const json& a = arrays.at(name);
    std::string dt = a.value("dtype", "");
    PUP_CHECK(dt == dtype, "io.read_clip_case", "'", file, "': array '", name, "' dtype: got ", dt, ", expected ",
              dtype);
    Shape shape = a.at("shape").get<Shape>();
    PUP_CHECK(shape.size() == rank, "io.read_clip_case", "'", file, "': array '", name, "' rank: got ",
              shape.size(), ", expected ", rank);
    const size_t offset = a.at("offset").get<size_t>();
    const size_t esize = 4;
    if (!std::strcmp(dtype, "uint8")) {
      const size_t n = size_t(shape_numel(shape));
      PUP_CHECK(offset + n <= bytes.size(), "io.read_clip_case", "'", file, "': array '", name,
                "' runs past the end of gt.bin");
      if (keep_rows >= 0 && keep_rows < shape[0]) shape[0] = keep_rows;
      Tensor t = empty(shape, DType::U8);
      std::memcpy(t.data<uint8_t>(), bytes.data() + offset, size_t(shape_numel(shape)));
      return t;
    }
    const size_t n = size_t(shape_numel(shape));
    PUP_CHECK(offset % 4 == 0 && offset + n * esize <= bytes.size(), "io.read_clip_case", "'", file, "': array '",
              name, "' at offset ", offset, " with ", n, " elements does not fit gt.bin (", bytes.size(), " bytes)");
    if (keep_rows >= 0 && keep_rows < shape[0]) shape[0] = keep_rows;
    const size_t m = size_t(shape_numel(shape));
    if (!std::strcmp(dtype, "float32")) {
      Tensor t = empty(shape, DType::F32);
      std::memcpy(t.data<float>(), bytes.data() + offset, m * 4);  // little-endian host
      return t;
    }
    Tensor t = empty(shape, DType::I64);
    int64_t* o = t.data<int64_t>();
    for (size_t i = 0; i < m; ++i) {
      uint32_t u;
      std::memcpy(&u, bytes.data() + offset + 4 * i, 4);
      o[i] = int64_t(u);
    }
    return t;
  }
};

}  // namespace

ClipCase read_clip_case(const std::string& dir, const ClipCaseOptions& opts) {
  const char* where = "io.read_clip_case";
  ClipCase c;
  c.dir = dir;
  c.name = fs::path(dir).lexically_normal().filename().string();
  if (c.name.empty()) c.name = fs::path(dir).lexically_normal().parent_path().filename().string();
  PUP_CHECK(fs::is_directory(dir), where, "'", dir, "': not a directory");
  const std::string gt_file = (fs::path(dir) / "gt.json").string();
  const std::string cam_file = (fs::path(dir) / "camera.json").string();
  const std::string bin_file = (fs::path(dir) / "gt.bin").string();

  json gt = parse_json_file(gt_file, where);
  std::string format = gt.value("format", "");
  PUP_CHECK(format == "refvideo-gt-v1", where, "'", gt_file, "': format: got '", format,
            "', expected 'refvideo-gt-v1'");
  c.asset = gt.value("asset", "");
  c.asset_file = gt.value("asset_file", "");
  c.clip = gt.value("clip", "");
  c.mode = gt.value("mode", "rest");
  PUP_CHECK(c.mode == "rest" || c.mode == "clipstart", where, "'", gt_file, "': mode: got '", c.mode,
            "', expected rest or clipstart");
  c.fps = get<double>(gt, "fps", gt_file);
  c.speed = gt.value("speed", 1.0);
  int64_t T = get<int64_t>(gt, "num_frames", gt_file);
  c.num_joints = get<int64_t>(gt, "num_joints", gt_file);
  c.num_vertices = get<int64_t>(gt, "num_vertices", gt_file);
  c.num_faces = get<int64_t>(gt, "num_faces", gt_file);
  PUP_CHECK(T > 0 && c.num_joints > 0 && c.num_vertices > 0 && c.num_faces > 0, where, "'", gt_file,
            "': empty case: got T ", T, ", J ", c.num_joints, ", V ", c.num_vertices, ", F ", c.num_faces);
  c.joint_names = get<std::vector<std::string>>(gt, "joint_names", gt_file);
  c.parents = get<std::vector<int32_t>>(gt, "parents", gt_file);
  c.root_joint = get<int32_t>(gt, "root_joint", gt_file);
  c.joint_visible0 = get<std::vector<uint8_t>>(gt, "joint_visible0", gt_file);
  c.joint_visible0_strict = gt.contains("joint_visible0_strict")
                                ? get<std::vector<uint8_t>>(gt, "joint_visible0_strict", gt_file)
                                : c.joint_visible0;
  const size_t J = size_t(c.num_joints);
  PUP_CHECK(c.joint_names.size() == J && c.parents.size() == J && c.joint_visible0.size() == J &&
                c.joint_visible0_strict.size() == J,
            where, "'", gt_file, "': joint_names / parents / joint_visible0 sizes: got ", c.joint_names.size(), ", ",
            c.parents.size(), ", ", c.joint_visible0.size(), ", expected ", J);
  for (int32_t p : c.parents)
    PUP_CHECK(p >= -1 && p < int32_t(J), where, "'", gt_file, "': parent index: got ", p, ", expected -1..", J - 1);
  if (opts.max_frames > 0) T = std::min(T, opts.max_frames);
  c.num_frames = T;

  json cam = parse_json_file(cam_file, where);
  c.camera = parse_camera_json(cam.dump(), cam_file);
  c.image_size = cam.contains("width") && cam["width"].is_number_integer() ? cam["width"].get<int64_t>() : 512;
  const json& norm = field(cam, "normalization", cam_file);
  c.norm_center = get<std::array<double, 3>>(norm, "center", cam_file);
  c.norm_scale = get<double>(norm, "scale", cam_file);
  PUP_CHECK(c.norm_scale > 0, where, "'", cam_file, "': normalization.scale: got ", c.norm_scale, ", expected > 0");

  Bin bin;
  bin.file = bin_file;
  bin.bytes = read_file_bytes(bin_file, where);
  bin.arrays = field(gt, "arrays", gt_file);
  c.vertices = bin.take("vertices", "float32", 3, T);
  c.joint_positions = bin.take("joint_positions", "float32", 3, T);
  c.joint_world_matrices = bin.take("joint_world_matrices", "float32", 4, T);
  c.local_quats_delta = bin.take("local_quats_delta", "float32", 3, T);
  c.global_quats_delta = bin.take("global_quats_delta", "float32", 3, T);
  c.joints_2d = bin.take("joints_2d", "float32", 3, T);
  c.joints_depth = bin.take("joints_depth", "float32", 2, T);
  c.faces = bin.take("faces", "uint32", 2, -1);
  c.skin_joints = bin.take("skin_joints", "uint32", 2, -1);
  c.skin_weights = bin.take("skin_weights", "float32", 2, -1);
  c.vertex_visible0 = bin.take("vertex_visible0", "uint8", 1, -1);
  PUP_CHECK(c.vertices.size(1) == c.num_vertices && c.vertices.size(0) == T, where, "'", bin_file,
            "': vertices: got ", c.vertices.str(), ", expected [", T, ", ", c.num_vertices, ", 3]");
  PUP_CHECK(c.joint_positions.size(1) == c.num_joints, where, "'", bin_file, "': joint_positions: got ",
            c.joint_positions.str(), ", expected J = ", c.num_joints);
  PUP_CHECK(c.faces.size(0) == c.num_faces && c.faces.size(1) == 3, where, "'", bin_file, "': faces: got ",
            c.faces.str(), ", expected [", c.num_faces, ", 3]");
  PUP_CHECK(c.skin_joints.size(0) == c.num_vertices && c.skin_weights.size(0) == c.num_vertices, where, "'",
            bin_file, "': skin arrays: got ", c.skin_joints.str(), " and ", c.skin_weights.str(), ", expected V = ",
            c.num_vertices);
  for (int64_t f : c.faces.to_vector<int64_t>())
    PUP_CHECK(f >= 0 && f < c.num_vertices, where, "'", bin_file, "': face index: got ", f, ", expected < ",
              c.num_vertices);
  for (int64_t j : c.skin_joints.to_vector<int64_t>())
    PUP_CHECK(j >= 0 && j < c.num_joints, where, "'", bin_file, "': skin joint: got ", j, ", expected < ",
              c.num_joints);

  c.frames_dir = (fs::path(dir) / "frames").string();
  c.masks_dir = (fs::path(dir) / "masks").string();
  c.frame_files = sorted_files(c.frames_dir, ".png");
  c.mask_files = sorted_files(c.masks_dir, ".png");
  PUP_CHECK(int64_t(c.frame_files.size()) >= T, where, "'", c.frames_dir, "': frames: got ", c.frame_files.size(),
            ", expected ", T);
  c.frame_files.resize(size_t(T));
  if (int64_t(c.mask_files.size()) >= T) c.mask_files.resize(size_t(T));
  else c.mask_files.clear();
  return c;
}

Tensor clip_case_dense_weights(const ClipCase& c) {
  const int64_t V = c.num_vertices, J = c.num_joints;
  Tensor w = zeros({V, J}, DType::F32);
  float* o = w.data<float>();
  std::vector<int64_t> sj = c.skin_joints.to_vector<int64_t>();
  std::vector<float> sw = c.skin_weights.to_vector<float>();
  const int64_t K = c.skin_joints.size(1);
  for (int64_t v = 0; v < V; ++v)
    for (int64_t k = 0; k < K; ++k) o[v * J + sj[size_t(v * K + k)]] += sw[size_t(v * K + k)];
  return w;
}

}  // namespace pup::io
