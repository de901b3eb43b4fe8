// consumer <mesh> <out.glb>: rigs a mesh through the installed library (the README's example).
#include <puppeteer/puppeteer.h>

#include <cstddef>
#include <cstdio>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: consumer <mesh> <out.glb>\n");
    return 1;
  }
  puppeteer::Result<puppeteer::Mesh> mesh = puppeteer::load_mesh(argv[1]);
  if (!mesh.ok()) {
    std::fprintf(stderr, "%s\n", mesh.status().message().c_str());
    return 2;
  }
  puppeteer::RigOptions options;
  options.threads = 2;
  options.memory_budget = std::size_t(1) << 30;  // refused up front (ResourceExhausted) if it cannot fit
  options.progress = [](const std::string& stage, float fraction) { return true; };  // false cancels
  puppeteer::Result<puppeteer::Rig> rig = puppeteer::rig_geometric(mesh.value(), options);
  if (!rig.ok()) {
    std::fprintf(stderr, "%s\n", rig.status().message().c_str());
    return 2;
  }
  puppeteer::Status written = puppeteer::write_rigged_glb(argv[2], mesh.value(), rig.value());
  if (!written.ok()) {
    std::fprintf(stderr, "%s\n", written.message().c_str());
    return 2;
  }
  std::printf("%s: %d joints, wrote %s\n", argv[1], rig->skeleton.num_joints(), argv[2]);
  return 0;
}
