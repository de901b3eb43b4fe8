#include "cli/neural_models.h"

#include <algorithm>
#include <filesystem>

#include "core/error.h"
#include "io/safetensors.h"
#include "io/weights.h"

namespace pup::cli {

CheckpointPaths find_checkpoints(const std::string& dir, const std::string& where) {
  namespace fs = std::filesystem;
  PUP_CHECK(fs::is_directory(dir), where, "--weights '", dir, "': not a directory");
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    std::string ext = e.path().extension().string();
    if (e.is_regular_file() && (ext == ".pth" || ext == ".safetensors" || ext == ".pt")) files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  CheckpointPaths r;
  for (const std::string& f : files) {
    std::string variant;
    try {
      variant = io::check_model_weights(io::load_weights(f), "auto", f).variant;
    } catch (const Error&) {
      continue;  // not a checkpoint we run; the error below names what is missing
    }
    bool skin = variant.rfind("skin", 0) == 0;
    std::string& slot = skin ? r.skin : r.skeleton;
    if (slot.empty()) slot = f;
  }
  PUP_CHECK(!r.skeleton.empty(), where, "--weights '", dir, "': no skeleton checkpoint among its ", files.size(),
            " .pth/.safetensors files");
  PUP_CHECK(!r.skin.empty(), where, "--weights '", dir, "': no skinning checkpoint among its ", files.size(),
            " .pth/.safetensors files");
  return r;
}

int64_t parse_int_option(const std::string& value, const char* option) {
  size_t used = 0;
  long long v = 0;
  try {
    v = std::stoll(value, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used == 0 || used != value.size())
    throw UsageError(str("[", option, "] got '", value, "', expected an integer"));
  return v;
}

std::string json_string(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    o += c;
  }
  return o;
}

}  // namespace pup::cli
