// The weights of every network, typed: one struct per block, resolved once when the model file
// is loaded (ModelFile::weights()), as llama2.c's TransformerWeights. A builder takes the
// block's struct; no builder looks a weight up by name.
//
// Every pointer is float32 data that lives as long as the model: a stored tensor (in the map,
// or converted from BF16/F16 at load), or a weight derived from stored ones at load and shared
// by every program and context on the model (ModelFile::derived): LPA's column slices, RWKV's
// transposed LoRA matrices, Mamba's A = -exp(A_log) and its halved out_proj. The matrix
// products then pack each pointer once per layout (g::PackCache).
#pragma once
#include <cstdint>
#include <vector>

namespace tmo {

class ModelFile;

// y = x W^T + b: W (out, in) row-major; b may be null.
struct LinearW {
  const float* W = nullptr;
  const float* b = nullptr;
};
struct NormW {  // LayerNorm / GroupNorm affine
  const float* w = nullptr;
  const float* b = nullptr;
};
// nn.MultiheadAttention: in_proj (3D, D) = [q; k; v], out_proj (D, D).
struct AttentionW {
  LinearW in_proj, out_proj;
};
// An AdaLN's [scale | shift] = Linear(SiLU(emb)) (emb_layers.1), width 2 * the normed width.
using AdaLNW = LinearW;

// ---- the denoiser (decoder.net.) --------------------------------------------------------------

struct FfnW {  // out = Y + linear2(gelu(linear1(AdaLN(Y))))
  AdaLNW norm;
  LinearW linear1, linear2;
};
struct TransformerMixW {  // h1 = X + MHA(AdaLN(X))
  AdaLNW norm;
  AttentionW attention;
};
struct RwkvTimeMixW {  // mixers.md, RWKV-6 time mix
  AdaLNW norm;
  const float* maa_x = nullptr;
  LinearW maa_w1;     // time_maa_w1^T, (5 L, D), no bias
  LinearW maa_w2[5];  // time_maa_w2[i]^T, (D, L), bias time_maa_{w,k,v,r,g}
  LinearW receptance, key, value, gate, output;
  LinearW decay_w1;  // time_decay_w1^T, (Ld, D), no bias
  LinearW decay_w2;  // time_decay_w2^T, (D, Ld), bias time_decay
  const float* faaaa = nullptr;
  NormW ln_x;
};
struct RwkvChannelMixW {
  AdaLNW norm;
  const float *mix_k = nullptr, *mix_r = nullptr;
  LinearW key, value, receptance;
};
struct MambaDirW {           // one scan direction (forward, or "_b" backward)
  NormW conv;                // depthwise conv1d: weight (d_inner, 1, d_conv), bias
  LinearW x_proj;            // (rank + 2 S, d_inner)
  LinearW dt_proj;           // (d_inner, rank), bias
  const float* A = nullptr;  // -exp(A_log), (d_inner, S)
  const float* D = nullptr;
};
struct MambaMixW {
  AdaLNW norm;
  LinearW in_proj;  // (2 d_inner, D)
  MambaDirW dir[2];
  LinearW out_proj;  // (D, d_inner); halved when bidirectional ((y_f + y_b) / 2 folded in)
};
struct LpaW {    // Local Pattern Amplification, one block
  AdaLNW norm1;  // absent (null) in block 0
  AdaLNW norm2;
  NormW conv1;     // (C, C, 3) + bias
  NormW conv2;     // (C, C, 1) + bias
  LinearW global;  // linear.weight[:, :C], linear.bias
  LinearW local;   // linear.weight[:, C:], no bias
};
struct TimotionBlockW {
  TransformerMixW transformer;  // the one of the three mixers the config names is filled
  RwkvTimeMixW rwkv_att;
  RwkvChannelMixW rwkv_ffn;  // RWKV's FFN; the others use `ffn`
  MambaMixW mamba;
  LpaW lpa;  // filled when the config has LPA
  FfnW ffn;
};
struct IntergenBlockW {  // weights shared by both persons
  AdaLNW sa_norm, ca_norm, xf_norm;
  AttentionW sa, ca;
  FfnW ffn;
};
struct DenoiserW {
  const float* seq_pe = nullptr;   // sequence_pos_encoder.pe (max_len, C)
  const float* time_pe = nullptr;  // embed_timestep.sequence_pos_encoder.pe (max_len, C)
  LinearW time_embed0, time_embed2, text_embed, motion_embed, out;
  std::vector<TimotionBlockW> timotion;  // one per layer (arch timotion)
  std::vector<IntergenBlockW> intergen;  // one per layer (arch intergen)
};

// ---- text encoders ----------------------------------------------------------------------------

// A post-norm nn.TransformerEncoderLayer: x = norm1(x + MHA(x)); x = norm2(x + FFN(x)).
struct EncoderLayerW {
  AttentionW self_attn;
  NormW norm1, norm2;
  LinearW linear1, linear2;
};
// token_embedding[ids] + positional_embedding
struct TokenEmbeddingW {
  const float* token = nullptr;       // (vocab, W)
  const float* positional = nullptr;  // (ctx, W)
};
struct ClipResBlockW {  // x += attn(ln_1(x)); x += c_proj(quick_gelu(c_fc(ln_2(x))))
  NormW ln_1, ln_2;
  AttentionW attn;
  LinearW c_fc, c_proj;
};
struct TextEncoderW {  // CLIP ViT-L/14's text tower + the condition encoder
  TokenEmbeddingW embed;
  std::vector<ClipResBlockW> clip;
  NormW ln_final;
  std::vector<EncoderLayerW> encoder;  // clipTransEncoder
  NormW clip_ln;
};

// ---- the evaluator (InterCLIP) ----------------------------------------------------------------

struct EvaluatorW {
  // motion: [embed_motion.weight | embed_motion.bias | query_token], (C, 2 * 258 + 2): one
  // product adds the bias (input column of ones) and makes the query token's row.
  const float* motion_in = nullptr;
  const float* motion_pe = nullptr;  // (max_len, C)
  std::vector<EncoderLayerW> motion_layers;
  NormW motion_ln;
  LinearW motion_out;
  TokenEmbeddingW text_embed;
  std::vector<EncoderLayerW> text_layers;
  NormW text_ln;
  LinearW text_out;
  const float* latent_scale = nullptr;
};

struct ModelWeights {
  DenoiserW denoiser;    // generators
  TextEncoderW text;     // generators
  EvaluatorW evaluator;  // arch evaluator
};

// Resolves (and derives) every weight of a loaded model, by the names and shapes
// expected_tensors() has checked. Called once, by the loader.
ModelWeights resolve_weights(const ModelFile& m);

}  // namespace tmo
