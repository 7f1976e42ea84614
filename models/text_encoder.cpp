#include "models/text_encoder.h"

#include <algorithm>

#include "kernels/error.h"
#include "models/layers.h"

namespace tmo {

TextEncoder::TextEncoder(std::shared_ptr<const ModelFile> model, int64_t max_batch,
                         const g::CompileOptions& opt)
    : model_(std::move(model)), tok_(model_->merges()), max_batch_(max_batch) {
  const ModelFile& m = *model_;
  const ModelConfig& c = m.config();
  if (c.arch == Arch::evaluator) throw Error(evaluator_not_a_generator(m));
  ctx_ = c.clip_ctx;
  width_ = c.clip_width;
  const int64_t B = max_batch_, N = ctx_, W = width_;
  const TextEncoderW& w = m.weights().text;
  auto G = std::make_shared<g::Graph>();
  g::TId x = embed_tokens(*G, w.embed, c.clip_vocab, B, N, W);
  // CLIP blocks: x += attn(ln_1(x)) (causal); x += c_proj(quick_gelu(c_fc(ln_2(x))))
  for (int64_t i = 0; i < c.clip_layers; ++i) {
    const ClipResBlockW& l = w.clip[size_t(i)];
    std::string p = "clip_transformer.resblocks." + std::to_string(i) + ".";
    g::TId h = G->layernorm(x, l.ln_1.w, l.ln_1.b, kLayerNormEps, p + "ln_1");
    x = self_attention(*G, l.attn, p + "attn.", h, x, B, N, W, c.clip_heads, true,
                       g::IntSlot::none);
    h = G->layernorm(x, l.ln_2.w, l.ln_2.b, kLayerNormEps, p + "ln_2");
    h = G->linear(h, l.c_fc.W, c.clip_ff, l.c_fc.b, k::Act::quick_gelu, -1, p + "c_fc");
    x = G->linear(h, l.c_proj.W, W, l.c_proj.b, k::Act::none, x, p + "c_proj");
  }
  x = G->layernorm(x, w.ln_final.w, w.ln_final.b, kLayerNormEps, "ln_final");
  // clipTransEncoder: post-norm layers, no mask (padding positions are attended to)
  for (int64_t i = 0; i < c.text_enc_layers; ++i)
    x = encoder_layer(*G, w.encoder[size_t(i)],
                      "clipTransEncoder.layers." + std::to_string(i) + ".", x, B, N, W,
                      c.text_enc_heads, c.text_enc_ff, g::IntSlot::none, false);
  // cond = clip_ln(x)[EOT row]; the norm is per row, so pick first.
  x = G->pick_rows(x, B, N, "eot_row");
  out_ = G->layernorm(x, w.clip_ln.w, w.clip_ln.b, kLayerNormEps, "clip_ln");
  G->mark_output(out_);
  g::CompileOptions o = opt;
  if (!o.packs) o.packs = &m.packs();  // weights packed once per model
  prog_ = std::make_unique<g::Program>(G, o);
}

std::vector<int32_t> TextEncoder::tokenize77(const std::string& text) const {
  std::vector<int32_t> ids = tok_.context(text, int(ctx_));
  ids.resize(size_t(ctx_), 0);
  return ids;
}

std::vector<float> TextEncoder::encode_ids(const std::vector<int32_t>& ids, int64_t B) {
  if (B < 1 || B > max_batch_ || int64_t(ids.size()) != B * ctx_)
    throw Error("text encoder: expected " + std::to_string(B) + " x " + std::to_string(ctx_) +
                " token ids");
  const int64_t vocab = model_->config().clip_vocab;
  // Pad the batch to the compiled size with copies of the last prompt.
  std::vector<int32_t> all(static_cast<size_t>(max_batch_ * ctx_));
  std::vector<int32_t> pick(static_cast<size_t>(max_batch_));
  for (int64_t b = 0; b < max_batch_; ++b) {
    int64_t src = std::min(b, B - 1);
    int32_t best = -1;
    for (int64_t n = 0; n < ctx_; ++n) {
      int32_t id = ids[size_t(src * ctx_ + n)];
      if (id < 0 || id >= vocab)
        throw Error("token id " + std::to_string(id) + " is outside the vocabulary (" +
                    std::to_string(vocab) + ")");
      all[size_t(b * ctx_ + n)] = id;
      // argmax(ids): the first position of the largest id (the EOT token)
      if (id > best) best = id, pick[size_t(b)] = int32_t(n);
    }
  }
  prog_->set_ints(g::IntSlot::ids, all.data(), all.size());
  prog_->set_ints(g::IntSlot::pick, pick.data(), pick.size());
  prog_->run();
  const float* o = prog_->data(out_);
  return std::vector<float>(o, o + B * width_);
}

std::vector<float> TextEncoder::encode(const std::vector<std::string>& texts) {
  std::vector<int32_t> ids;
  for (const auto& t : texts) {
    std::vector<int32_t> v = tokenize77(t);
    ids.insert(ids.end(), v.begin(), v.end());
  }
  return encode_ids(ids, int64_t(texts.size()));
}

}  // namespace tmo
