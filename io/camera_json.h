#pragma once
// Camera files -> anim::CameraDesc. Two layouts are read: the camera.json of ../shared/clips
// (format "refvideo-camera-v1": view, image size, fov, clip planes, PyTorch3D R/T, the OpenGL
// world-to-camera matrix, position / look-at / up, light position) and the reference's own
// animation/utils/cameras/*.json (Blender matrix_world + x_fov). Every field is optional; what is
// present is checked (type and size) and an error names the file and the field.
#include <string>

#include "anim/camera.h"

namespace pup::io {

anim::CameraDesc read_camera_json(const std::string& path);
anim::CameraDesc parse_camera_json(const std::string& text, const std::string& name_for_errors);

}  // namespace pup::io
