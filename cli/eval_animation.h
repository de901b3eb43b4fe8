#pragma once
// `puppeteer eval <animated.glb> --ground-truth <case>`: an animated GLB scored against a reference
// clip of ../shared/clips (clips/README.md): mean per-vertex error and MPJPE in the case's
// normalised frame, 2D joint error in the case's pixels, all against holding the rest pose.
#include <string>

namespace pup::cli {

int eval_animation(const std::string& pred, const std::string& case_dir, const std::string& clip_name, bool json);

}  // namespace pup::cli
