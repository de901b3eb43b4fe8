#include "rig/skeleton_decode.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>

#include "core/error.h"
#include "core/rng.h"

namespace pup::rig {

// ---------------------------------------------------------------- constraint

TokenConstraint::TokenConstraint(TokenLayout layout, int64_t generate_length, int64_t max_new_tokens, int64_t bins)
    : layout_(layout),
      generate_length_(generate_length),
      max_new_(max_new_tokens <= 0 ? generate_length : max_new_tokens),
      bins_(bins) {
  const char* where = "TokenConstraint";
  PUP_CHECK(bins >= 2, where, "bins: got ", bins, ", expected >= 2");
  PUP_CHECK(max_new_ <= generate_length, where, "max_new_tokens: got ", max_new_, ", expected <= generate_length ",
            generate_length);
  // Slot 0 is always dropped; with a full buffer the last slot is dropped too.
  last_ = std::min(max_new_ - 1, generate_length - 2);
  PUP_CHECK(cost(values_) <= last_, where, "budget: ", max_new_, " tokens (", generate_length,
            " in the buffer) cannot hold one bone of ", tokens_per_group(layout), "-token groups");
}

int64_t TokenConstraint::joint_cost(const std::vector<int64_t>& v) const {
  const int64_t n = int64_t(v.size()), c = n / 4, q = n % 4;
  auto same = [&](int64_t a, int64_t b) {  // joint a's coordinates equal joint b's (both known)
    return v[size_t(4 * a)] == v[size_t(4 * b)] && v[size_t(4 * a + 1)] == v[size_t(4 * b + 1)] &&
           v[size_t(4 * a + 2)] == v[size_t(4 * b + 2)];
  };
  int64_t maxp = 0;
  bool real_bone = false, pending = false;
  for (int64_t k = 0; k < c; ++k) {
    const int64_t p = v[size_t(4 * k + 3)];
    maxp = std::max(maxp, p);
    if (p <= 0) continue;
    const int64_t m = p - 1;
    if (m < c || (m == c && q == 3)) real_bone = real_bone || !same(m, k);
    else pending = true;  // the parent's coordinates are still free: they can differ from the child's
  }
  const int64_t joints_after = c + (q > 0 ? 1 : 0);
  const int64_t finish = q > 0 ? 4 - q : 0;
  int64_t groups = std::max<int64_t>(0, maxp - joints_after);
  if (joints_after == 0) groups = std::max<int64_t>(groups, 1);
  if (!real_bone && !pending) {
    int64_t need;
    if (q > 0) {
      // The open joint can still take an earlier joint with other coordinates as its parent.
      bool back = false;
      if (c >= 1) {
        if (q < 3) back = true;
        else
          for (int64_t m = 0; m < c && !back; ++m) back = !same(m, c);
      }
      need = back ? 0 : 1;  // else a parent among the joints still to come
    } else {
      need = c >= 1 ? 1 : 2;
    }
    groups = std::max(groups, need);
  }
  return finish + 4 * groups;
}

int64_t TokenConstraint::bone_cost(const std::vector<int64_t>& v) const {
  const int64_t n = int64_t(v.size()), c = n / 6, q = n % 6;
  if (q > 0) return 6 - q;  // the open bone still has a free child coordinate
  for (int64_t k = 0; k < c; ++k) {
    const size_t o = size_t(6 * k);
    if (v[o] != v[o + 3] || v[o + 1] != v[o + 4] || v[o + 2] != v[o + 5]) return 0;
  }
  return 6;
}

int64_t TokenConstraint::cost(const std::vector<int64_t>& v) const {
  return layout_ == TokenLayout::Joint ? joint_cost(v) : bone_cost(v);
}

bool TokenConstraint::allows(int64_t id) const {
  if (id < 0 || id >= vocab_size() || steps_ >= max_new_) return false;
  const int64_t i = steps_;
  if (i > last_) return true;  // dropped by the buffer rule
  if (i == 0) return id != kTokenEos;
  if (id == kTokenEos) return min_cost() == 0;
  const int64_t left = last_ - i;  // stream slots after this one
  if (is_special_token(id)) return min_cost() <= left;
  scratch_ = values_;
  scratch_.push_back(id - kTokenValueOffset);
  return cost(scratch_) <= left;
}

void TokenConstraint::allowed(std::vector<uint8_t>& mask) const {
  mask.assign(size_t(vocab_size()), 0);
  for (int64_t id = 0; id < vocab_size(); ++id) mask[size_t(id)] = allows(id) ? 1 : 0;
}

void TokenConstraint::push(int64_t id) {
  PUP_CHECK(allows(id), "TokenConstraint::push", "token ", id, " at step ", steps_,
            ": not allowed (no valid skeleton can follow)");
  if (steps_ >= 1 && steps_ <= last_ && !is_special_token(id)) values_.push_back(id - kTokenValueOffset);
  ++steps_;
}

// ---------------------------------------------------------------- decoding

namespace {

int64_t argmax_masked(const float* x, int64_t n, const uint8_t* mask) {
  int64_t best = -1;
  for (int64_t i = 0; i < n; ++i) {
    if (mask && !mask[i]) continue;
    if (best < 0 || x[i] > x[best]) best = i;  // first maximum, as torch.argmax
  }
  return best;
}

// HF's sampling warpers in generate()'s order, then a draw.
int64_t sample_token(const float* logits, int64_t n, const uint8_t* mask, const DecodeOptions& o, Generator& gen,
                     std::vector<double>& work) {
  const double ninf = -std::numeric_limits<double>::infinity();
  work.assign(size_t(n), ninf);
  for (int64_t i = 0; i < n; ++i)
    if (!mask || mask[i]) work[size_t(i)] = double(logits[i]) / o.temperature;
  if (o.top_k > 0 && o.top_k < n) {
    std::vector<double> s = work;
    std::nth_element(s.begin(), s.begin() + (o.top_k - 1), s.end(), std::greater<double>());
    const double kth = s[size_t(o.top_k - 1)];
    for (double& x : work)
      if (x < kth) x = ninf;
  }
  if (o.top_p < 1.0) {
    std::vector<int64_t> idx(static_cast<size_t>(n));
    std::iota(idx.begin(), idx.end(), 0);
    std::stable_sort(idx.begin(), idx.end(), [&](int64_t a, int64_t b) { return work[size_t(a)] < work[size_t(b)]; });
    const double m = work[size_t(idx.back())];
    double z = 0;
    for (double x : work) z += x == ninf ? 0.0 : std::exp(x - m);
    // Ascending cumulative probability; the tail at or below 1 - top_p goes, the top token stays.
    double cum = 0;
    for (size_t r = 0; r + 1 < idx.size(); ++r) {
      double& x = work[size_t(idx[r])];
      cum += x == ninf ? 0.0 : std::exp(x - m) / z;
      if (cum <= 1.0 - o.top_p) x = ninf;
    }
  }
  double m = ninf;
  for (double x : work) m = std::max(m, x);
  double z = 0;
  for (double& x : work) {
    x = x == ninf ? 0.0 : std::exp(x - m);
    z += x;
  }
  const double u = gen.uniform01(gen.advance(1)) * z;
  double acc = 0;
  int64_t last_ok = -1;
  for (int64_t i = 0; i < n; ++i) {
    if (work[size_t(i)] <= 0) continue;
    last_ok = i;
    acc += work[size_t(i)];
    if (u < acc) return i;
  }
  return last_ok;
}

}  // namespace

DecodeResult decode_skeleton_tokens(nn::SkeletonDecoderSession& session, const Tensor& prefix,
                                    const DecodeOptions& o) {
  const char* where = "decode_skeleton_tokens";
  const nn::SkeletonDecoderConfig& cfg = session.config();
  const int64_t N = cfg.generate_length(), V = cfg.vocab_size();
  const int64_t max_new = o.max_new_tokens > 0 ? o.max_new_tokens : N;
  PUP_CHECK(max_new <= N, where, "max_new_tokens: got ", max_new, ", expected <= ", N);
  if (o.mode == DecodeMode::Sample)
    PUP_CHECK(o.temperature > 0 && std::isfinite(o.temperature), where, "temperature: got ", o.temperature,
              ", expected > 0");
  const TokenLayout layout = cfg.joint_token_layout() ? TokenLayout::Joint : TokenLayout::Bone;
  const bool constrained =
      o.mode == DecodeMode::Constrained || (o.mode == DecodeMode::Sample && o.constrain_samples);
  std::optional<TokenConstraint> cons;
  if (constrained) cons.emplace(layout, N, max_new, cfg.n_discrete);

  DecodeResult r;
  std::span<const float> logits = session.prefill(prefix);
  Generator gen(o.seed);
  std::vector<uint8_t> mask;
  std::vector<double> work;
  int64_t values = 0;
  for (int64_t i = 0; i < max_new; ++i) {
    const float* lg = logits.data();
    if (o.record_logits) r.logits.insert(r.logits.end(), lg, lg + V);
    const int64_t top = argmax_masked(lg, V, nullptr);
    float second = -std::numeric_limits<float>::infinity();
    for (int64_t k = 0; k < V; ++k)
      if (k != top) second = std::max(second, lg[k]);
    r.top2_margin.push_back(lg[top] - second);

    const uint8_t* m = nullptr;
    if (constrained) {
      cons->allowed(mask);
      m = mask.data();
    }
    int64_t tok;
    if (o.mode == DecodeMode::Sample) {
      tok = sample_token(lg, V, m, o, gen, work);
    } else {
      tok = argmax_masked(lg, V, m);
      if (tok != top) ++r.masked_steps;
    }
    PUP_CHECK(tok >= 0, where, "step ", i, ": no token left to choose");
    if (constrained) cons->push(tok);
    // The value stream as the buffer rules will see it, for the progress report.
    if (i >= 1 && i <= std::min(max_new - 1, N - 2) && !is_special_token(tok)) ++values;
    r.tokens.push_back(tok);
    if (o.on_token) o.on_token({i + 1, max_new, tok, values / tokens_per_group(layout)});
    if (tok == kTokenEos) {
      r.ended_with_eos = true;
      break;
    }
    if (i + 1 == max_new) break;
    logits = session.step(tok);
  }
  return r;
}

DecodeResult decode_skeleton_tokens(const nn::SkeletonDecoder& decoder, const Tensor& prefix,
                                    const DecodeOptions& o) {
  nn::SkeletonDecoderSession session(decoder, o.token_indicators);
  return decode_skeleton_tokens(session, prefix, o);
}

}  // namespace pup::rig
