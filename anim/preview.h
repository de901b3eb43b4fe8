#pragma once
// Preview images of a rig, made in memory (the io library writes them): the mesh shaded grey or
// in vertex colours by the rasteriser, the skeleton drawn over it (anti-aliased bones, joint
// discs, the root ringed), a skinning-weight heat map of one joint, and a contact sheet of frames.
//
// Meshes come in their own units and frame; preview_frame() maps them into the box the named
// views of anim/camera.h (distance 2, reference fov) see whole, and every drawing function takes
// that frame so the skeleton lands where the mesh is.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "anim/camera.h"
#include "rig/mesh.h"
#include "rig/skeleton.h"

namespace pup::anim {

using Rgb = std::array<uint8_t, 3>;

struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> pixels;  // [height][width][3], row 0 at the top

  RgbImage() = default;
  RgbImage(int w, int h, Rgb fill = {255, 255, 255});
  Rgb get(int y, int x) const;
  void set(int y, int x, Rgb c);
  // Mixes c over the pixel with coverage a in [0, 1]; outside the image does nothing.
  void blend(int y, int x, Rgb c, double a);
};

// world_view = (p - center) * scale: the bounding box centred at the origin with its diagonal
// 1.3 long, which the named views show whole with a margin.
struct PreviewFrame {
  std::array<double, 3> center{0, 0, 0};
  double scale = 1;
  std::array<double, 3> apply(const rig::Vec3& p) const;
};
PreviewFrame preview_frame(const std::vector<rig::Vec3>& positions);

// Pixel position (u = column, v = row, both continuous with pixel (i, j) centred at j + 0.5,
// i + 0.5) and view depth of a point after the frame; depth <= 0 means behind the camera.
std::array<double, 3> project_point(const Camera& cam, const PreviewFrame& f, const rig::Vec3& p);

struct MeshImage {
  RgbImage image;
  std::vector<float> depth;  // [H * W] view depth, -1 where no face is seen
};

// The shaded mesh (Phong, light at the camera). `colors` [V] in [0, 1] or empty for the mesh's
// own vertex colours, or light grey when it has none. The camera sets the image size.
MeshImage render_mesh(const rig::Mesh& mesh, const Camera& cam, const PreviewFrame& f,
                      const std::vector<rig::Vec3>& colors = {});

struct SkeletonStyle {
  Rgb bone{255, 140, 0}, joint{20, 90, 230}, root{220, 20, 60};
  double bone_width = 2.5;   // pixels
  double joint_radius = 4;   // pixels; the root disc is 1.5x with a dark ring
  // false: drawn on top of everything; true: parts behind the mesh surface drawn faint
  bool depth_aware = false;
  double hidden_alpha = 0.35;
};
// `depth` from render_mesh (only read when style.depth_aware).
void draw_skeleton(RgbImage& img, const rig::Skeleton& s, const Camera& cam, const PreviewFrame& f,
                   const SkeletonStyle& style = {}, const std::vector<float>* depth = nullptr);

enum class Colormap { Viridis, Turbo };
// t clamped to [0, 1]; components in [0, 1].
rig::Vec3 colormap(double t, Colormap map = Colormap::Viridis);
// Per-vertex colours of the weights of `joint` through the colormap (0 dark, 1 hot).
std::vector<rig::Vec3> weight_colors(const rig::SkinWeights& w, int32_t joint, Colormap map = Colormap::Viridis);

// `names` joints, or when empty the `count` joints with the largest total weight (descending,
// ties by index).
std::vector<int32_t> heat_joints(const rig::SkinWeights& w, int count = 4);

// A grid of equally sized frames, `columns` wide (0: about square), 2-pixel white gutters; each
// label (may be fewer than frames) is drawn small in the frame's top-left corner.
RgbImage contact_sheet(const std::vector<RgbImage>& frames, int columns = 0,
                       const std::vector<std::string>& labels = {});
// Text in a 3x5 pixel font scaled by `scale` (digits, A-Z, a-z as capitals, space and - _ . : / # %).
void draw_text(RgbImage& img, int x, int y, const std::string& text, Rgb color, int scale = 2);

}  // namespace pup::anim
