#include "models/model_file.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <set>

#include "models/tokenizer.h"

namespace tmo {

namespace {

using Shape = std::vector<int64_t>;

std::string shape_str(const Shape& s) {
  std::string r = "[";
  for (size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  return r + "]";
}

// AdaLN: emb (C) -> [scale, shift] of a width-w stream.
void adaln(std::vector<TensorSpec>& v, const std::string& p, int64_t w, int64_t C) {
  v.push_back({p + ".emb_layers.1.weight", {2 * w, C}});
  v.push_back({p + ".emb_layers.1.bias", {2 * w}});
}
void linear(std::vector<TensorSpec>& v, const std::string& p, int64_t out, int64_t in,
            bool bias = true) {
  v.push_back({p + ".weight", {out, in}});
  if (bias) v.push_back({p + ".bias", {out}});
}
// nn.MultiheadAttention of width w (packed q, k, v projections).
void mha(std::vector<TensorSpec>& v, const std::string& p, int64_t w) {
  v.push_back({p + ".in_proj_weight", {3 * w, w}});
  v.push_back({p + ".in_proj_bias", {3 * w}});
  linear(v, p + ".out_proj", w, w);
}
void layernorm(std::vector<TensorSpec>& v, const std::string& p, int64_t w) {
  v.push_back({p + ".weight", {w}});
  v.push_back({p + ".bias", {w}});
}
// The Transformer block's FFN with its AdaLN (also used by Mamba and InterGen).
void ffn(std::vector<TensorSpec>& v, const std::string& p, int64_t D, int64_t ff, int64_t C) {
  adaln(v, p + ".norm", D, C);
  linear(v, p + ".linear1", ff, D);
  linear(v, p + ".linear2", D, ff);
}
// LPA: the fusing linear (2C -> C) and the ResConv1D block (block 0 of layer 0 has no norm1).
void lpa(std::vector<TensorSpec>& v, const std::string& b, int64_t i, int64_t C) {
  linear(v, b + "linear", C, 2 * C);
  std::string c = b + "conv.blocks.0.";
  if (i > 0) adaln(v, c + "norm1", C, C);
  adaln(v, c + "norm2", C, C);
  v.push_back({c + "conv1.weight", {C, C, 3}});
  v.push_back({c + "conv1.bias", {C}});
  v.push_back({c + "conv2.weight", {C, C, 1}});
  v.push_back({c + "conv2.bias", {C}});
}

void rwkv_block(std::vector<TensorSpec>& v, const std::string& b, const ModelConfig& c) {
  const int64_t C = c.latent_dim, D = c.width(), H = c.num_heads;
  adaln(v, b + "att_norm", D, C);
  for (const char* m : {"x", "w", "k", "v", "r", "g"})
    v.push_back({b + "att.time_maa_" + m, {1, 1, D}});
  v.push_back({b + "att.time_maa_w1", {D, 5 * c.rwkv_mix_lora}});
  v.push_back({b + "att.time_maa_w2", {5, c.rwkv_mix_lora, D}});
  v.push_back({b + "att.time_decay", {1, 1, D}});
  v.push_back({b + "att.time_decay_w1", {D, c.rwkv_decay_lora}});
  v.push_back({b + "att.time_decay_w2", {c.rwkv_decay_lora, D}});
  v.push_back({b + "att.time_faaaa", {H, D / H}});
  for (const char* m : {"key", "value", "receptance", "gate", "output"})
    linear(v, b + "att." + m, D, D, false);
  layernorm(v, b + "att.ln_x", D);
  adaln(v, b + "ffn_norm", D, C);
  v.push_back({b + "ffn.spatial_mix_k", {1, 1, D}});
  v.push_back({b + "ffn.spatial_mix_r", {1, 1, D}});
  linear(v, b + "ffn.key", c.ff_size, D, false);
  linear(v, b + "ffn.receptance", D, D, false);
  linear(v, b + "ffn.value", D, c.ff_size, false);
}

void mamba_branch(std::vector<TensorSpec>& v, const std::string& m, const std::string& sfx,
                  const ModelConfig& c) {
  const int64_t E = c.d_inner(), R = c.dt_rank_or_default(), N = c.d_state;
  v.push_back({m + (sfx.empty() ? "A_log" : "A_b_log"), {E, N}});
  v.push_back({m + "D" + sfx, {E}});
  if (sfx.empty()) linear(v, m + "in_proj", 2 * E, c.width(), false);
  v.push_back({m + "conv1d" + sfx + ".weight", {E, 1, c.d_conv}});
  v.push_back({m + "conv1d" + sfx + ".bias", {E}});
  linear(v, m + "x_proj" + sfx, R + 2 * N, E, false);
  linear(v, m + "dt_proj" + sfx, E, R);
  if (sfx.empty()) linear(v, m + "out_proj", c.width(), E, false);
}

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

// One pass over a weight: NaN, an infinity or a magnitude past kMaxWeight would make every
// output non-finite, so the file is refused naming the tensor.
void check_values(const std::string& fn, const std::string& name, const float* w, int64_t n) {
  bool ok = true;  // branch-free, so that the pass vectorizes; NaN fails the comparison
  for (int64_t i = 0; i < n; ++i) ok &= std::fabs(w[i]) <= kMaxWeight;
  if (ok) return;
  for (int64_t i = 0; i < n; ++i)
    if (!(std::fabs(w[i]) <= kMaxWeight))
      throw Error(fn + ": tensor '" + name + "' has " + num(w[i]) + " at index " +
                  std::to_string(i) +
                  (std::isfinite(w[i]) ? " (weights must be of magnitude 1e20 at most)"
                                       : " (weights must be finite)"));
}

// One post-norm nn.TransformerEncoderLayer of width w (the evaluator's and the text layers').
void encoder_layer(std::vector<TensorSpec>& v, const std::string& b, int64_t w, int64_t ff) {
  mha(v, b + "self_attn", w);
  linear(v, b + "linear1", ff, w);
  linear(v, b + "linear2", w, ff);
  layernorm(v, b + "norm1", w);
  layernorm(v, b + "norm2", w);
}

// InterCLIP (models/evaluator.h), in the order of its state dict.
std::vector<TensorSpec> evaluator_tensors(const ModelConfig& c) {
  const int64_t C = c.latent_dim, W = c.clip_width, E = kEvalEmbedDim;
  std::vector<TensorSpec> v;
  v.push_back({"positional_embedding", {c.clip_ctx, W}});
  v.push_back({"latent_scale", {1}});
  const std::string m = "motion_encoder.";
  v.push_back({m + "query_token", {1, C}});
  linear(v, m + "embed_motion", C, 2 * kEvalMotionFeatures);
  v.push_back({m + "sequence_pos_encoder.pe", {c.max_len, C}});
  for (int64_t i = 0; i < c.num_layers; ++i)
    encoder_layer(v, m + "transformer.layers." + std::to_string(i) + ".", C, c.ff_size);
  layernorm(v, m + "out_ln", C);
  linear(v, m + "out", E, C);
  v.push_back({"token_embedding.weight", {c.clip_vocab, W}});
  for (int64_t i = 0; i < c.text_enc_layers; ++i)
    encoder_layer(v, "textTransEncoder.layers." + std::to_string(i) + ".", W, c.text_enc_ff);
  layernorm(v, "text_ln", W);
  linear(v, "out", E, W);
  return v;
}

}  // namespace

std::vector<TensorSpec> expected_tensors(const ModelConfig& c) {
  if (c.arch == Arch::evaluator) return evaluator_tensors(c);
  const int64_t C = c.latent_dim, D = c.width(), W = c.clip_width;
  std::vector<TensorSpec> v;
  v.push_back({"positional_embedding", {c.clip_ctx, W}});
  const std::string n = "decoder.net.";
  v.push_back({n + "sequence_pos_encoder.pe", {c.max_len, C}});
  v.push_back({n + "embed_timestep.sequence_pos_encoder.pe", {c.max_len, C}});
  linear(v, n + "embed_timestep.time_embed.0", C, C);
  linear(v, n + "embed_timestep.time_embed.2", C, C);
  linear(v, n + "motion_embed", C, c.motion_dim);
  linear(v, n + "text_embed", C, W);
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const std::string b = n + "blocks." + std::to_string(i) + ".";
    if (c.arch == Arch::intergen) {
      adaln(v, b + "sa_block.norm", C, C);
      mha(v, b + "sa_block.attention", C);
      adaln(v, b + "ca_block.norm", C, C);
      adaln(v, b + "ca_block.xf_norm", C, C);
      mha(v, b + "ca_block.attention", C);
      ffn(v, b + "ffn", C, c.ff_size, C);
      continue;
    }
    if (c.mixer == Mixer::transformer) {
      adaln(v, b + "sa_block.norm", D, C);
      mha(v, b + "sa_block.attention", D);
      ffn(v, b + "ffn", D, c.ff_size, C);
    } else if (c.mixer == Mixer::rwkv) {
      rwkv_block(v, b, c);
    } else {
      adaln(v, b + "mix_norm", D, C);
      mamba_branch(v, b + "mixer.", "", c);
      if (c.direction == Direction::bi) mamba_branch(v, b + "mixer.", "_b", c);
      ffn(v, b + "ffn", D, c.ff_size, C);
    }
    if (c.lpa) lpa(v, b, i, C);
  }
  linear(v, n + "out.linear", c.motion_dim, C);
  v.push_back({"token_embedding.weight", {c.clip_vocab, W}});
  for (int64_t i = 0; i < c.clip_layers; ++i) {
    const std::string b = "clip_transformer.resblocks." + std::to_string(i) + ".";
    mha(v, b + "attn", W);
    layernorm(v, b + "ln_1", W);
    linear(v, b + "mlp.c_fc", c.clip_ff, W);
    linear(v, b + "mlp.c_proj", W, c.clip_ff);
    layernorm(v, b + "ln_2", W);
  }
  layernorm(v, "ln_final", W);
  for (int64_t i = 0; i < c.text_enc_layers; ++i) {
    const std::string b = "clipTransEncoder.layers." + std::to_string(i) + ".";
    mha(v, b + "self_attn", W);
    linear(v, b + "linear1", c.text_enc_ff, W);
    linear(v, b + "linear2", W, c.text_enc_ff);
    layernorm(v, b + "norm1", W);
    layernorm(v, b + "norm2", W);
  }
  layernorm(v, "clip_ln", W);
  return v;
}

int64_t count_merges(const std::string& m) {
  if (m.empty()) return 0;
  int64_t n = 1;
  for (char ch : m) n += ch == '\n';
  return n;
}

std::map<std::string, std::string> model_metadata(const ModelConfig& c) {
  return {{"format", "timotion"}, {"format_version", "1"}, {"config", config_to_json(c)}};
}

std::shared_ptr<const ModelFile> ModelFile::open(const std::string& path) {
  return load(st::File::open(path));
}

std::shared_ptr<const ModelFile> ModelFile::from_memory(std::vector<uint8_t> bytes,
                                                        const std::string& name) {
  return load(st::File::from_memory(std::move(bytes), name));
}

std::shared_ptr<const ModelFile> ModelFile::load(std::unique_ptr<st::File> f) {
  std::shared_ptr<ModelFile> m(new ModelFile());
  const std::string& fn = f->name();
  const st::Header& h = f->header();
  auto meta = [&](const char* k) -> const std::string& {
    auto it = h.metadata.find(k);
    if (it == h.metadata.end())
      throw Error(fn + ": not a timotion model file (__metadata__ has no '" + k +
                  "'; convert checkpoints with tools/convert_checkpoint.py)");
    return it->second;
  };
  if (meta("format") != "timotion")
    throw Error(fn + ": not a timotion model file (__metadata__ format is '" + meta("format") +
                "')");
  if (meta("format_version") != "1")
    throw Error(fn + ": model file format_version '" + meta("format_version") +
                "' is not supported (this engine reads version 1)");
  m->config_ = config_from_json(meta("config"), fn);
  const ModelConfig& c = m->config_;
  const std::string model = c.arch == Arch::timotion ? std::string("timotion/") + to_string(c.mixer)
                                                     : std::string(to_string(c.arch));

  std::set<std::string> want;
  std::set<std::string> dtypes;
  for (const TensorSpec& s : expected_tensors(c)) {
    want.insert(s.name);
    const st::TensorInfo* t = h.find(s.name);
    if (!t)
      throw Error(fn + ": tensor '" + s.name + "' is missing (a " + model + " model needs it)");
    if (t->shape != s.shape)
      throw Error(fn + ": tensor '" + s.name + "' has shape " + shape_str(t->shape) +
                  ", expected " + shape_str(s.shape));
    Entry e;
    e.shape = t->shape;
    e.numel = static_cast<int64_t>(t->numel());
    const uint8_t* src = f->bytes(*t);
    const bool aligned = reinterpret_cast<uintptr_t>(src) % alignof(float) == 0;
    if (t->dtype == st::DType::F32 && aligned) {
      e.data = reinterpret_cast<const float*>(src);
    } else if (t->dtype == st::DType::F32 || t->dtype == st::DType::BF16 ||
               t->dtype == st::DType::F16) {
      std::vector<float> buf(static_cast<size_t>(e.numel));
      for (size_t i = 0; i < buf.size(); ++i) {
        if (t->dtype == st::DType::F32) {
          std::memcpy(&buf[i], src + 4 * i, 4);
          continue;
        }
        uint16_t u;
        std::memcpy(&u, src + 2 * i, 2);
        buf[i] = t->dtype == st::DType::BF16 ? bf16_to_f32(u) : f16_to_f32(u);
      }
      m->owned_.push_back(std::move(buf));
      e.data = m->owned_.back().data();
    } else {
      throw Error(fn + ": tensor '" + s.name + "' has dtype " + st::dtype_name(t->dtype) +
                  "; weights must be F32, BF16 or F16");
    }
    check_values(fn, s.name, e.data, e.numel);
    dtypes.insert(t->dtype == st::DType::F32    ? "f32"
                  : t->dtype == st::DType::BF16 ? "bf16"
                                                : "f16");
    m->tensors_.emplace(s.name, std::move(e));
  }
  m->storage_dtype_ = dtypes.size() == 1 ? *dtypes.begin() : "mixed";

  for (const st::TensorInfo& t : h.tensors)
    if (!want.count(t.name) && t.name != kMergesName && t.name != kMeanName && t.name != kStdName)
      throw Error(fn + ": unexpected tensor '" + t.name + "' (not part of a " + model + " model)");

  const st::TensorInfo* mt = h.find(kMergesName);
  if (!mt) throw Error(fn + ": tensor 'tokenizer.merges' is missing (the BPE merges)");
  if (mt->dtype != st::DType::U8 || mt->shape.size() != 1)
    throw Error(fn + ": tensor 'tokenizer.merges' must be a 1-D U8 array (UTF-8 text)");
  m->merges_.assign(reinterpret_cast<const char*>(f->bytes(*mt)), mt->numel());
  int64_t nm = count_merges(m->merges_), line = 1;
  for (size_t i = 0, start = 0; i <= m->merges_.size(); ++i) {
    if (i < m->merges_.size() && m->merges_[i] != '\n') continue;
    if (!m->merges_.empty()) {
      std::string l = m->merges_.substr(start, i - start);
      if (merge_line_split(l) == std::string::npos)
        throw Error(fn + ": tensor 'tokenizer.merges': line " + std::to_string(line) +
                    " is not a pair \"a b\"");
    }
    start = i + 1;
    ++line;
  }
  try {
    Tokenizer check(m->merges_);  // every merge of symbols the vocabulary has
  } catch (const Error& e) {
    throw Error(fn + ": tensor 'tokenizer.merges': " + e.what());
  }
  if (vocab_rows(nm) != c.clip_vocab)
    throw Error(fn + ": tensor 'tokenizer.merges' has " + std::to_string(nm) +
                " merges, which make " + std::to_string(vocab_rows(nm)) +
                " tokens, but config field 'clip_vocab' is " + std::to_string(c.clip_vocab));

  for (const char* k : {kMeanName, kStdName}) {
    const st::TensorInfo* t = h.find(k);
    // The evaluator reads denormalized motion: a normalizer is optional there.
    if (!t && c.arch == Arch::evaluator) continue;
    if (!t) throw Error(fn + ": tensor '" + std::string(k) + "' is missing");
    if (t->dtype != st::DType::F32 || t->shape != Shape{c.motion_dim})
      throw Error(fn + ": tensor '" + std::string(k) + "' must be F32 [" +
                  std::to_string(c.motion_dim) + "], got " + st::dtype_name(t->dtype) + " " +
                  shape_str(t->shape));
    std::vector<float>& dst = std::string(k) == kMeanName ? m->mean_ : m->std_;
    dst.resize(static_cast<size_t>(c.motion_dim));
    std::memcpy(dst.data(), f->bytes(*t), dst.size() * 4);
    for (size_t i = 0; i < dst.size(); ++i) {
      if (!std::isfinite(dst[i]))
        throw Error(fn + ": tensor '" + std::string(k) + "' has a non-finite value (" +
                    num(dst[i]) + " at index " + std::to_string(i) + ")");
      if (dst[i] <= 0 && std::string(k) == kStdName)
        throw Error(fn + ": tensor 'normalizer.std' has " + num(dst[i]) + " at index " +
                    std::to_string(i) + " (a standard deviation must be positive)");
    }
  }
  m->path_ = fn;
  m->file_ = std::move(f);
  m->weights_ = resolve_weights(*m);
  return m;
}

const float* ModelFile::f32(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw Error(path_ + ": model has no tensor '" + name + "'");
  return it->second.data;
}

const std::vector<int64_t>& ModelFile::shape(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw Error(path_ + ": model has no tensor '" + name + "'");
  return it->second.shape;
}

int64_t ModelFile::numel(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) throw Error(path_ + ": model has no tensor '" + name + "'");
  return it->second.numel;
}

std::vector<std::string> ModelFile::names() const {
  std::vector<std::string> r;
  for (const auto& [k, v] : tensors_) r.push_back(k);
  return r;
}

int64_t ModelFile::parameters() const {
  if (config_.arch != Arch::evaluator) return denoiser_parameters();
  int64_t n = 0;
  for (const auto& [k, v] : tensors_) {
    bool pe = k.size() >= 3 && k.compare(k.size() - 3, 3, ".pe") == 0;
    if (!pe) n += v.numel;
  }
  return n;
}

int64_t ModelFile::denoiser_parameters() const {
  int64_t n = 0;
  for (const auto& [k, v] : tensors_) {
    bool pe = k.size() >= 3 && k.compare(k.size() - 3, 3, ".pe") == 0;
    if (k.rfind("decoder.net.", 0) == 0 && !pe) n += v.numel;
  }
  return n;
}

std::string evaluator_not_a_generator(const ModelFile& m) {
  return m.path() +
         ": is an evaluator model (InterCLIP): it embeds motion and text for the metrics and "
         "does not generate (use timotion embed or evaluate with it)";
}

std::string synthetic_notice(const ModelFile& m) {
  if (!m.config().synthetic) return "";
  if (m.config().arch == Arch::evaluator)
    return "note: " + m.path() + " has random weights (synthetic preset " + m.config().source +
           "): its embeddings and metrics mean nothing; convert InterGen's released "
           "interclip.ckpt with tools/convert_checkpoint.py for real ones";
  return "note: " + m.path() + " has random weights (synthetic preset " + m.config().source +
         "): its motion is noise; convert a released checkpoint with "
         "tools/convert_checkpoint.py for real motion";
}

}  // namespace tmo

namespace tmo {

const float* ModelFile::derived(const std::string& key, int64_t n,
                                const std::function<void(float*)>& make) const {
  std::lock_guard<std::mutex> lock(derived_mu_);
  auto it = derived_.find(key);
  if (it != derived_.end()) {
    if (int64_t(it->second.size()) != n)
      throw Error("derived weight '" + key + "' requested with two sizes");
    return it->second.data();
  }
  std::vector<float> v(static_cast<size_t>(n));
  make(v.data());
  return derived_.emplace(key, std::move(v)).first->second.data();
}

}  // namespace tmo
