#include "cli/previews.h"

#include <cctype>
#include <filesystem>

#include "anim/preview.h"
#include "core/error.h"
#include "io/image.h"

namespace pup::cli {

namespace {

std::string file_safe(const std::string& name) {
  std::string s;
  for (char c : name) s += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.') ? c : '_';
  return s.empty() ? "joint" : s;
}

}  // namespace

void save_png(const anim::RgbImage& img, const std::string& path, const std::vector<std::string>& inputs) {
  io::Image out = io::make_image(img.width, img.height, 3);
  out.pixels = img.pixels;
  io::write_png(path, out, inputs);
}

bool preview_option(OptionParser& p, PreviewRequest& req) {
  if (p.is("--preview")) req.dir = p.value();
  else if (p.is("--preview-joints")) req.joints = p.list_value();
  else return false;
  return true;
}

std::vector<std::string> write_previews(const PreviewRequest& req, const rig::Mesh& mesh, const rig::Skeleton& s,
                                        const rig::SkinWeights* weights, const std::string& where) {
  std::vector<std::string> written;
  if (req.dir.empty()) return written;
  std::vector<int32_t> heat;
  if (weights && weights->num_joints == s.num_joints()) {
    if (req.joints.empty()) {
      heat = anim::heat_joints(*weights, 4);
    } else {
      for (const std::string& n : req.joints) {
        int32_t found = -1;
        for (int32_t j = 0; j < s.num_joints(); ++j)
          if (s.names[size_t(j)] == n) found = j;
        PUP_CHECK(found >= 0, where, "--preview-joints: got '", n, "', expected a joint of the skeleton (",
                  s.num_joints(), " joints, e.g. '", s.num_joints() ? s.names[0] : std::string(), "')");
        heat.push_back(found);
      }
    }
  }
  std::filesystem::create_directories(req.dir);
  const anim::PreviewFrame frame = anim::preview_frame(mesh.positions);
  for (const char* view : {"front", "side"}) {
    anim::Camera cam = anim::named_view(std::string(view) == "side" ? "right" : "front", req.size);
    anim::MeshImage mi = anim::render_mesh(mesh, cam, frame);
    anim::draw_skeleton(mi.image, s, cam, frame);
    std::string path = (std::filesystem::path(req.dir) / (std::string(view) + ".png")).string();
    save_png(mi.image, path, req.inputs);
    written.push_back(path);
  }
  // Front and side together: a quadruped's body hides behind its head from the front alone.
  anim::Camera front = anim::named_view("front", req.size), side = anim::named_view("right", req.size);
  for (int32_t j : heat) {
    std::vector<rig::Vec3> colors = anim::weight_colors(*weights, j, anim::Colormap::Viridis);
    std::vector<anim::RgbImage> pair;
    for (const anim::Camera* cam : {&front, &side}) {
      anim::MeshImage mi = anim::render_mesh(mesh, *cam, frame, colors);
      anim::SkeletonStyle st;
      st.bone_width = 1.5;
      st.joint_radius = 2.5;
      anim::draw_skeleton(mi.image, s, *cam, frame, st);
      pair.push_back(std::move(mi.image));
    }
    anim::RgbImage sheet = anim::contact_sheet(pair, 2, {s.names[size_t(j)], ""});
    std::string path = (std::filesystem::path(req.dir) / ("heat_" + file_safe(s.names[size_t(j)]) + ".png")).string();
    save_png(sheet, path, req.inputs);
    written.push_back(path);
  }
  return written;
}

}  // namespace pup::cli
