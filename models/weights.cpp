#include "models/weights.h"

#include <cmath>
#include <cstring>
#include <string>

#include "models/model_file.h"

namespace tmo {

namespace {

// Looks weights up under one prefix; every name here is one expected_tensors() has checked.
struct Names {
  const ModelFile& m;
  std::string p;
  const float* f(const std::string& n) const { return m.f32(p + n); }
  LinearW linear(const std::string& n, bool bias = true) const {
    return {f(n + ".weight"), bias ? f(n + ".bias") : nullptr};
  }
  NormW norm(const std::string& n) const { return {f(n + ".weight"), f(n + ".bias")}; }
  AdaLNW adaln(const std::string& n) const { return linear(n + ".emb_layers.1"); }
  AttentionW attention(const std::string& n) const {
    return {{f(n + ".in_proj_weight"), f(n + ".in_proj_bias")}, linear(n + ".out_proj")};
  }
  Names sub(const std::string& n) const { return {m, p + n}; }
  // Derived weights, made once per model (ModelFile::derived), keyed by the full name.
  // W^T of the (K, N) row-major weight n at element offset off: the (N, K) matrix a linear
  // node takes.
  const float* transposed(const std::string& n, int64_t off, int64_t K, int64_t N) const {
    const float* src = f(n) + off;
    return m.derived(p + n + "+" + std::to_string(off) + ".T", K * N, [&](float* t) {
      for (int64_t k = 0; k < K; ++k)
        for (int64_t j = 0; j < N; ++j) t[j * K + k] = src[k * N + j];
    });
  }
  // Columns [c0, c0 + n) of the (R, ld) weight, contiguous.
  const float* col_slice(const std::string& n, int64_t R, int64_t ld, int64_t c0,
                         int64_t cols) const {
    const float* src = f(n);
    return m.derived(p + n + "[:, " + std::to_string(c0) + ":+" + std::to_string(cols) + "]",
                     R * cols, [&](float* d) {
                       for (int64_t r = 0; r < R; ++r)
                         std::memcpy(d + r * cols, src + r * ld + c0, sizeof(float) * size_t(cols));
                     });
  }
};

FfnW ffn(const Names& b) {
  return {b.adaln("ffn.norm"), b.linear("ffn.linear1"), b.linear("ffn.linear2")};
}

RwkvTimeMixW rwkv_att(const Names& b, const ModelConfig& c) {
  const int64_t D = c.width(), L = c.rwkv_mix_lora, Ld = c.rwkv_decay_lora;
  const Names a = b.sub("att.");
  RwkvTimeMixW r;
  r.norm = b.adaln("att_norm");
  r.maa_x = a.f("time_maa_x");
  r.maa_w1 = {a.transposed("time_maa_w1", 0, D, 5 * L), nullptr};
  const char* names[5] = {"w", "k", "v", "r", "g"};
  for (int i = 0; i < 5; ++i)
    r.maa_w2[i] = {a.transposed("time_maa_w2", i * L * D, L, D),
                   a.f(std::string("time_maa_") + names[i])};
  r.receptance = a.linear("receptance", false);
  r.key = a.linear("key", false);
  r.value = a.linear("value", false);
  r.gate = a.linear("gate", false);
  r.output = a.linear("output", false);
  r.decay_w1 = {a.transposed("time_decay_w1", 0, D, Ld), nullptr};
  r.decay_w2 = {a.transposed("time_decay_w2", 0, Ld, D), a.f("time_decay")};
  r.faaaa = a.f("time_faaaa");
  r.ln_x = a.norm("ln_x");
  return r;
}

RwkvChannelMixW rwkv_ffn(const Names& b) {
  const Names f = b.sub("ffn.");
  return {b.adaln("ffn_norm"),    f.f("spatial_mix_k"),     f.f("spatial_mix_r"),
          f.linear("key", false), f.linear("value", false), f.linear("receptance", false)};
}

MambaMixW mamba(const Names& b, const ModelConfig& c) {
  const int64_t D = c.width(), di = c.d_inner(), S = c.d_state;
  const Names q = b.sub("mixer.");
  MambaMixW r;
  r.norm = b.adaln("mix_norm");
  r.in_proj = q.linear("in_proj", false);
  const bool bi = c.direction == Direction::bi;
  for (int dir = 0; dir < (bi ? 2 : 1); ++dir) {
    const std::string sfx = dir ? "_b" : "", an = dir ? "A_b_log" : "A_log";
    MambaDirW& d = r.dir[dir];
    d.conv = q.norm("conv1d" + sfx);
    d.x_proj = q.linear("x_proj" + sfx, false);
    d.dt_proj = q.linear("dt_proj" + sfx);
    const float* alog = q.f(an);
    d.A = b.m.derived(q.p + an + ":-exp", di * S, [&](float* o) {
      for (int64_t i = 0; i < di * S; ++i) o[i] = -std::exp(alog[i]);
    });
    d.D = q.f("D" + sfx);
  }
  // (y_f + y_b) / 2 folded into the projection: 0.5 * W is exact in floating point.
  const float* wo = q.f("out_proj.weight");
  r.out_proj = {bi ? b.m.derived(q.p + "out_proj.weight*0.5", D * di,
                                 [&](float* o) {
                                   for (int64_t i = 0; i < D * di; ++i) o[i] = 0.5f * wo[i];
                                 })
                   : wo,
                nullptr};
  return r;
}

LpaW lpa(const Names& b, int64_t i, int64_t C) {
  const Names cb = b.sub("conv.blocks.0.");
  LpaW r;
  if (i > 0) r.norm1 = cb.adaln("norm1");
  r.norm2 = cb.adaln("norm2");
  r.conv1 = cb.norm("conv1");
  r.conv2 = cb.norm("conv2");
  // linear.weight (C, 2C) = [global | local]
  r.global = {b.col_slice("linear.weight", C, 2 * C, 0, C), b.f("linear.bias")};
  r.local = {b.col_slice("linear.weight", C, 2 * C, C, C), nullptr};
  return r;
}

DenoiserW denoiser(const ModelFile& m) {
  const ModelConfig& c = m.config();
  const Names n{m, "decoder.net."};
  DenoiserW d;
  d.seq_pe = n.f("sequence_pos_encoder.pe");
  d.time_pe = n.f("embed_timestep.sequence_pos_encoder.pe");
  d.time_embed0 = n.linear("embed_timestep.time_embed.0");
  d.time_embed2 = n.linear("embed_timestep.time_embed.2");
  d.text_embed = n.linear("text_embed");
  d.motion_embed = n.linear("motion_embed");
  d.out = n.linear("out.linear");
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const Names b = n.sub("blocks." + std::to_string(i) + ".");
    if (c.arch == Arch::intergen) {
      d.intergen.push_back({b.adaln("sa_block.norm"), b.adaln("ca_block.norm"),
                            b.adaln("ca_block.xf_norm"), b.attention("sa_block.attention"),
                            b.attention("ca_block.attention"), ffn(b)});
      continue;
    }
    TimotionBlockW t;
    if (c.mixer == Mixer::rwkv) {
      t.rwkv_att = rwkv_att(b, c);
      t.rwkv_ffn = rwkv_ffn(b);
    } else {
      if (c.mixer == Mixer::mamba)
        t.mamba = mamba(b, c);
      else
        t.transformer = {b.adaln("sa_block.norm"), b.attention("sa_block.attention")};
      t.ffn = ffn(b);
    }
    if (c.lpa) t.lpa = lpa(b, i, c.latent_dim);
    d.timotion.push_back(t);
  }
  return d;
}

EncoderLayerW encoder_layer(const Names& l) {
  return {l.attention("self_attn"), l.norm("norm1"), l.norm("norm2"), l.linear("linear1"),
          l.linear("linear2")};
}

TokenEmbeddingW token_embedding(const ModelFile& m) {
  return {m.f32("token_embedding.weight"), m.f32("positional_embedding")};
}

TextEncoderW text_encoder(const ModelFile& m) {
  const ModelConfig& c = m.config();
  const Names top{m, ""};
  TextEncoderW t;
  t.embed = token_embedding(m);
  for (int64_t i = 0; i < c.clip_layers; ++i) {
    const Names b = top.sub("clip_transformer.resblocks." + std::to_string(i) + ".");
    t.clip.push_back({b.norm("ln_1"), b.norm("ln_2"), b.attention("attn"), b.linear("mlp.c_fc"),
                      b.linear("mlp.c_proj")});
  }
  t.ln_final = top.norm("ln_final");
  for (int64_t i = 0; i < c.text_enc_layers; ++i)
    t.encoder.push_back(
        encoder_layer(top.sub("clipTransEncoder.layers." + std::to_string(i) + ".")));
  t.clip_ln = top.norm("clip_ln");
  return t;
}

EvaluatorW evaluator(const ModelFile& m) {
  const ModelConfig& c = m.config();
  const Names top{m, ""}, me = top.sub("motion_encoder.");
  const int64_t C = c.latent_dim, F = kEvalMotionFeatures, cols = 2 * F + 2;
  EvaluatorW e;
  const float* we = me.f("embed_motion.weight");
  const float* be = me.f("embed_motion.bias");
  const float* qt = me.f("query_token");
  e.motion_in = m.derived("motion_encoder.[embed_motion.weight|embed_motion.bias|query_token]",
                          C * cols, [&](float* w) {
                            for (int64_t o = 0; o < C; ++o) {
                              std::memcpy(w + o * cols, we + o * 2 * F, sizeof(float) * 2 * F);
                              w[o * cols + 2 * F] = be[o];
                              w[o * cols + 2 * F + 1] = qt[o];
                            }
                          });
  e.motion_pe = me.f("sequence_pos_encoder.pe");
  for (int64_t i = 0; i < c.num_layers; ++i)
    e.motion_layers.push_back(
        encoder_layer(me.sub("transformer.layers." + std::to_string(i) + ".")));
  e.motion_ln = me.norm("out_ln");
  e.motion_out = me.linear("out");
  e.text_embed = token_embedding(m);
  for (int64_t i = 0; i < c.text_enc_layers; ++i)
    e.text_layers.push_back(
        encoder_layer(top.sub("textTransEncoder.layers." + std::to_string(i) + ".")));
  e.text_ln = top.norm("text_ln");
  e.text_out = top.linear("out");
  e.latent_scale = m.f32("latent_scale");
  return e;
}

}  // namespace

ModelWeights resolve_weights(const ModelFile& m) {
  ModelWeights w;
  if (m.config().arch == Arch::evaluator) {
    w.evaluator = evaluator(m);
  } else {
    w.denoiser = denoiser(m);
    w.text = text_encoder(m);
  }
  return w;
}

}  // namespace tmo
