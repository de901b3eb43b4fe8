#pragma once
// Choosing SkeletonGPT's tokens one at a time on the decoder's KV-cache session.
//
//   Greedy       argmax of every step, as the reference's generate(num_beams=1) does
//   Sample       temperature, then top-k, then top-p (HF's warper order), then a draw from a
//                seeded generator: the same seed gives the same tokens
//   Constrained  greedy over the tokens that can still end in a skeleton the reference accepts
//                (the default for users)
//
// The constraint (TokenConstraint) masks exactly the tokens after which no completion within the
// remaining budget detokenizes to a valid skeleton with at least one real bone: a value count
// that is a multiple of the group size, parents that name existing joints, no early <eos>. It
// never masks a token of a sequence the reference accepts, so when greedy decoding gives a valid
// skeleton the constrained tokens are identical; and some token always stays allowed, so it never
// fails. It follows the reference's buffer rules: the first generated slot is dropped whatever it
// is, special ids are removed anywhere, and with a full buffer the last token is dropped.
#include <cstdint>
#include <functional>
#include <vector>

#include "core/tensor.h"
#include "nn/skeleton_decoder.h"
#include "rig/skeleton_tokens.h"

namespace pup::rig {

enum class DecodeMode { Constrained, Greedy, Sample };

struct DecodeProgress {
  int64_t step = 0;       // tokens generated so far, this one included
  int64_t max_steps = 0;  // the budget
  int64_t token = 0;      // the token just chosen
  int64_t groups = 0;     // complete joints (joint tokens) or bones in the value stream
};

struct DecodeOptions {
  DecodeMode mode = DecodeMode::Constrained;
  // Sample mode (HF's defaults of the reference's sampling branch).
  double temperature = 1.0;
  int64_t top_k = 50;    // <= 0: off
  double top_p = 0.95;   // >= 1: off
  uint64_t seed = 0;
  bool constrain_samples = true;  // Sample mode draws only among tokens the constraint allows
  // false reproduces generate() without target_pos_embed forwarding (older transformers).
  bool token_indicators = true;
  int64_t max_new_tokens = -1;  // <= 0: the config's generate_length (the reference's budget)
  bool record_logits = false;   // keep every step's raw logits in the result
  std::function<void(const DecodeProgress&)> on_token;  // called after every token
};

struct DecodeResult {
  std::vector<int64_t> tokens;      // what generate() returns: the first prediction, eos if emitted
  bool ended_with_eos = false;
  std::vector<float> top2_margin;   // raw top-1 minus top-2 logit per step (near-ties flip easily)
  int64_t masked_steps = 0;         // argmax modes: steps where the constraint changed the argmax
  std::vector<float> logits;        // [steps, vocab] raw logits when record_logits
};

// Runs the prefix [cond_length, H] on `session` (reset first) and decodes.
DecodeResult decode_skeleton_tokens(nn::SkeletonDecoderSession& session, const Tensor& prefix,
                                    const DecodeOptions& opts = {});
// Convenience: a session made for this call (honours opts.token_indicators).
DecodeResult decode_skeleton_tokens(const nn::SkeletonDecoder& decoder, const Tensor& prefix,
                                    const DecodeOptions& opts = {});

// The feasibility mask (see above), independent of any model.
class TokenConstraint {
 public:
  // generate_length: the output buffer (max_length - cond_length); max_new_tokens <= 0 means the
  // same. Throws when the budget cannot hold even one bone.
  TokenConstraint(TokenLayout layout, int64_t generate_length, int64_t max_new_tokens = -1,
                  int64_t bins = kCoordBins);

  int64_t vocab_size() const { return bins_ + kTokenValueOffset; }
  int64_t steps() const { return steps_; }       // tokens pushed
  int64_t max_steps() const { return max_new_; }
  bool allows(int64_t id) const;                  // for the token at index steps()
  void allowed(std::vector<uint8_t>& mask) const;  // every id at once (resized to vocab_size())
  void push(int64_t id);                          // throws if the id is not allowed
  // Fewest further values any valid completion needs; 0 = the stream is a valid skeleton now.
  int64_t min_cost() const { return cost(values_); }
  int64_t groups() const { return int64_t(values_.size()) / tokens_per_group(layout_); }

 private:
  int64_t cost(const std::vector<int64_t>& v) const;
  int64_t joint_cost(const std::vector<int64_t>& v) const;
  int64_t bone_cost(const std::vector<int64_t>& v) const;

  TokenLayout layout_;
  int64_t generate_length_, max_new_, bins_;
  int64_t last_;  // last step index whose token reaches the value stream
  int64_t steps_ = 0;
  std::vector<int64_t> values_;
  mutable std::vector<int64_t> scratch_;
};

}  // namespace pup::rig
