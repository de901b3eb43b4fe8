#include "io/weights_doc.h"

#include "core/error.h"
#include "nn/michelangelo.h"
#include "nn/param_table.h"
#include "nn/skeleton_gpt.h"
#include "nn/skinning_model.h"

namespace pup::io {

std::vector<std::string> weights_doc_models() {
  return {"skeleton_joint_token", "skeleton_bone_token", "michelangelo",
          "skinning_depth1",      "skinning_depth2",     "partfield"};
}

std::string weights_doc_table(const std::string& model) {
  const std::string enc = "point_encoder.", pf = "point_embed.";
  if (model == "skeleton_joint_token" || model == "skeleton_bone_token") {
    nn::SkeletonGPT m(model == "skeleton_bone_token" ? nn::SkeletonGPTConfig::bone_token()
                                                     : nn::SkeletonGPTConfig::joint_token(),
                      true);
    return nn::param_table_markdown(m.registry, {{}, {enc}});
  }
  if (model == "michelangelo") {
    nn::MichelangeloModel m(nn::MichelangeloConfig{}, "point_encoder", true);
    return nn::param_table_markdown(m.registry);
  }
  if (model == "skinning_depth1" || model == "skinning_depth2" || model == "partfield") {
    nn::SkinningModelConfig cfg;
    cfg.net.depth = model == "skinning_depth2" ? 2 : 1;
    nn::SkinningModel m(cfg, true);
    if (model == "partfield") return nn::param_table_markdown(m.registry, {{pf}, {}});
    return nn::param_table_markdown(m.registry, {{}, {enc, pf}});
  }
  fail("weights-doc", str("unknown model: got '", model, "'"));
}

std::string render_weights_doc(const std::string& text) {
  std::string out;
  size_t pos = 0;
  const std::string open = "<!-- generated:", close_tag = " -->";
  while (true) {
    size_t a = text.find(open, pos);
    if (a == std::string::npos) break;
    size_t name_end = text.find(close_tag, a);
    PUP_CHECK(name_end != std::string::npos, "weights-doc", "unterminated marker at byte ", a);
    std::string name = text.substr(a + open.size(), name_end - a - open.size());
    std::string end_marker = "<!-- end:" + name + " -->";
    size_t b = text.find(end_marker, name_end);
    PUP_CHECK(b != std::string::npos, "weights-doc", "missing '", end_marker, "'");
    out += text.substr(pos, name_end + close_tag.size() - pos);
    out += "\n" + weights_doc_table(name);
    pos = b;
  }
  out += text.substr(pos);
  return out;
}

}  // namespace pup::io
