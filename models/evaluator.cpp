#include "models/evaluator.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/error.h"
#include "models/layers.h"

namespace tmo {

namespace {

constexpr int64_t kP = kMotionFeatures,
                  kF = kEvalMotionFeatures;  // 262 per person; 258 without contacts
constexpr int64_t kInCols = 2 * kF + 2;      // features, bias column, query column

}  // namespace

Evaluator::Evaluator(std::shared_ptr<const ModelFile> model, int64_t max_batch, int64_t max_frames,
                     const g::CompileOptions& opt)
    : model_(std::move(model)),
      opt_(opt),
      tok_(model_->merges()),
      max_batch_(max_batch),
      max_frames_(max_frames) {
  const ModelConfig& c = model_->config();
  if (c.arch != Arch::evaluator)
    throw Error(model_->path() + ": is a " + to_string(c.arch) +
                " model, not an evaluator (convert InterGen's interclip.ckpt with "
                "tools/convert_checkpoint.py)");
  if (max_batch < 1) throw Error("evaluator: the batch must be at least 1");
  // pe rows 0..T: T + 1 <= max_len
  if (max_frames < 1 || max_frames + 1 > c.max_len)
    throw Error("evaluator: frames must be 1 to " + std::to_string(c.max_len - 1) + ", not " +
                std::to_string(max_frames));
  C_ = c.latent_dim;
  ctx_ = c.clip_ctx;
  latent_scale_ = model_->weights().evaluator.latent_scale[0];
  valid_.assign(size_t(max_batch_), 1);
  ids_.assign(size_t(max_batch_ * ctx_), 0);
  pick_.assign(size_t(max_batch_), 0);
}

void Evaluator::prepare_motion() {
  if (mprog_) return;
  const ModelFile& m = *model_;
  const ModelConfig& c = m.config();
  const int64_t B = max_batch_, C = C_;
  const g::Dim N = g::Dim::T() + 1, R = B * N;
  const EvaluatorW& w = m.weights().evaluator;
  pe_ = w.motion_pe;
  auto G = std::make_shared<g::Graph>(max_frames_);
  m_in_ = G->input("motion", R, kInCols);
  m_pe_ = G->input("pe[:T+1]", R, C);
  // [embed_motion.weight | embed_motion.bias | query_token]: the bias and the query token come
  // from the input's last two columns (models/weights.h)
  g::TId h = G->linear(m_in_, w.motion_in, C, nullptr, k::Act::none, m_pe_, "embed_motion");
  for (int64_t i = 0; i < c.num_layers; ++i)
    h = encoder_layer(*G, w.motion_layers[size_t(i)],
                      "motion_encoder.transformer.layers." + std::to_string(i) + ".", h, B, N, C,
                      c.num_heads, c.ff_size, g::IntSlot::valid, i + 1 == c.num_layers);
  h = G->layernorm(h, w.motion_ln.w, w.motion_ln.b, kLayerNormEps, "out_ln");
  m_out_ = G->linear(h, w.motion_out.W, kEmbedDim, w.motion_out.b, k::Act::none, -1, "out");
  G->mark_output(m_out_);
  g::CompileOptions o = opt_;
  if (!o.packs) o.packs = &m.packs();  // weights packed once per model
  mprog_ = std::make_unique<g::Program>(G, o);
  // the query token is row 0 of every item
  std::fill(pick_.begin(), pick_.end(), 0);
  mprog_->set_ints(g::IntSlot::pick, pick_.data(), pick_.size());
  mprog_->set_ints(g::IntSlot::valid, valid_.data(), valid_.size());
  m_frames_ = -1;
}

void Evaluator::prepare_text() {
  if (tprog_) return;
  const ModelFile& m = *model_;
  const ModelConfig& c = m.config();
  const int64_t B = max_batch_, N = ctx_, W = c.clip_width;
  const EvaluatorW& w = m.weights().evaluator;
  auto G = std::make_shared<g::Graph>();
  g::TId x = embed_tokens(*G, w.text_embed, c.clip_vocab, B, N, W);
  for (int64_t i = 0; i < c.text_enc_layers; ++i)
    x = encoder_layer(
        *G, w.text_layers[size_t(i)], "textTransEncoder.layers." + std::to_string(i) + ".", x, B, N,
        W, c.text_enc_heads, c.text_enc_ff, g::IntSlot::none, i + 1 == c.text_enc_layers);
  x = G->layernorm(x, w.text_ln.w, w.text_ln.b, kLayerNormEps, "text_ln");
  t_out_ = G->linear(x, w.text_out.W, kEmbedDim, w.text_out.b, k::Act::none, -1, "out");
  G->mark_output(t_out_);
  g::CompileOptions o = opt_;
  if (!o.packs) o.packs = &m.packs();
  tprog_ = std::make_unique<g::Program>(G, o);
}

g::Program& Evaluator::motion_program() {
  prepare_motion();
  return *mprog_;
}

g::Program& Evaluator::text_program() {
  prepare_text();
  return *tprog_;
}

// e / |e| * latent_scale per row, in float32 like the official code (the norm summed in double).
void Evaluator::scale_rows(const float* e, int64_t b, float* out) const {
  for (int64_t r = 0; r < b; ++r) {
    const float* x = e + r * kEmbedDim;
    double ss = 0;
    for (int64_t j = 0; j < kEmbedDim; ++j) ss += double(x[j]) * double(x[j]);
    const float n = float(std::sqrt(ss));
    for (int64_t j = 0; j < kEmbedDim; ++j) out[r * kEmbedDim + j] = x[j] / n * latent_scale_;
  }
}

void Evaluator::embed_motion(const float* motion, int64_t B, int64_t T, const int32_t* lens,
                             float* out) {
  if (B < 1) throw Error("evaluator: no motion to embed");
  if (T < 1 || T > max_frames_)
    throw Error("evaluator: motion of " + std::to_string(T) +
                " frames; this evaluator takes 1 to " + std::to_string(max_frames_));
  if (lens)
    for (int64_t i = 0; i < B; ++i)
      if (lens[i] < 1 || lens[i] > T)
        throw Error("evaluator: length " + std::to_string(lens[i]) + " of motion " +
                    std::to_string(i) + " is outside 1.." + std::to_string(T));
  prepare_motion();
  for (int64_t b0 = 0; b0 < B; b0 += max_batch_) {
    const int64_t b = std::min(max_batch_, B - b0);
    run_motion_chunk(motion + b0 * T * 2 * kP, b, T, lens ? lens + b0 : nullptr,
                     out + b0 * kEmbedDim);
  }
}

// Items [0, b) of a chunk; the compiled batch's remaining items repeat the last one.
void Evaluator::run_motion_chunk(const float* motion, int64_t b, int64_t T, const int32_t* lens,
                                 float* out) {
  g::Program& P = *mprog_;
  const int64_t N = T + 1;
  if (m_frames_ != T) {
    P.set_frames(T);
    float* dst = P.data(m_pe_);
    for (int64_t i = 0; i < max_batch_; ++i)
      std::memcpy(dst + i * N * C_, pe_, sizeof(float) * size_t(N * C_));
    m_frames_ = T;
  }
  float* x = P.data(m_in_);
  for (int64_t i = 0; i < max_batch_; ++i) {
    const int64_t src = std::min(i, b - 1);
    float* row = x + i * N * kInCols;
    std::memset(row, 0, sizeof(float) * kInCols);
    row[kInCols - 1] = 1.f;  // the query token
    for (int64_t t = 0; t < T; ++t) {
      const float* f = motion + (src * T + t) * 2 * kP;
      float* r = row + (1 + t) * kInCols;
      std::memcpy(r, f, sizeof(float) * kF);
      std::memcpy(r + kF, f + kP, sizeof(float) * kF);
      r[2 * kF] = 1.f;  // the bias
      r[2 * kF + 1] = 0.f;
    }
    valid_[size_t(i)] = int32_t(1 + (lens ? lens[src] : T));  // the query token and len frames
  }
  P.set_ints(g::IntSlot::valid, valid_.data(), valid_.size());
  P.run();
  scale_rows(P.data(m_out_), b, out);
}

void Evaluator::embed_text_ids(const int32_t* ids, int64_t B, float* out) {
  if (B < 1) throw Error("evaluator: no text to embed");
  const int64_t vocab = model_->config().clip_vocab;
  for (int64_t i = 0; i < B * ctx_; ++i)
    if (ids[i] < 0 || ids[i] >= vocab)
      throw Error("token id " + std::to_string(ids[i]) + " is outside the vocabulary (" +
                  std::to_string(vocab) + ")");
  prepare_text();
  for (int64_t b0 = 0; b0 < B; b0 += max_batch_) {
    const int64_t b = std::min(max_batch_, B - b0);
    run_text_chunk(ids + b0 * ctx_, b, out + b0 * kEmbedDim);
  }
}

void Evaluator::run_text_chunk(const int32_t* ids, int64_t b, float* out) {
  for (int64_t i = 0; i < max_batch_; ++i) {
    const int64_t src = std::min(i, b - 1);
    int32_t best = -1;
    for (int64_t n = 0; n < ctx_; ++n) {
      const int32_t id = ids[src * ctx_ + n];
      ids_[size_t(i * ctx_ + n)] = id;
      if (id > best) best = id, pick_[size_t(i)] = int32_t(n);  // argmax: the first largest id
    }
  }
  g::Program& P = *tprog_;
  P.set_ints(g::IntSlot::ids, ids_.data(), ids_.size());
  P.set_ints(g::IntSlot::pick, pick_.data(), pick_.size());
  P.run();
  scale_rows(P.data(t_out_), b, out);
}

std::vector<int32_t> Evaluator::tokenize77(const std::string& text) const {
  std::vector<int32_t> ids = tok_.context(text, int(ctx_));
  ids.resize(size_t(ctx_), 0);
  return ids;
}

std::vector<float> Evaluator::embed_text(const std::vector<std::string>& texts) {
  std::vector<int32_t> ids;
  ids.reserve(texts.size() * size_t(ctx_));
  for (const auto& t : texts) {
    std::vector<int32_t> v = tokenize77(t);
    ids.insert(ids.end(), v.begin(), v.end());
  }
  std::vector<float> out(texts.size() * size_t(kEmbedDim));
  if (!texts.empty()) embed_text_ids(ids.data(), int64_t(texts.size()), out.data());
  return out;
}

}  // namespace tmo
