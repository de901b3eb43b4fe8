#pragma once
// weights_format.md is partly generated: the tensor tables between
// "<!-- generated:NAME -->" and "<!-- end:NAME -->" come from the models' own registries, so the
// document cannot drift from the code that binds checkpoints. `puppeteer weights-doc` rewrites the
// file; a test fails when it is stale.
#include <string>
#include <vector>

namespace pup::io {

// Names of the models that have a generated table ("michelangelo", "skinning_depth1", ...).
std::vector<std::string> weights_doc_models();
// The table for one model (full-size configuration, nothing allocated).
std::string weights_doc_table(const std::string& model);
// `text` with every generated block replaced by the current table; unknown names are an error.
std::string render_weights_doc(const std::string& text);

}  // namespace pup::io
