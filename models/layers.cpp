#include "models/layers.h"

#include <algorithm>
#include <vector>

namespace tmo {

g::TId embed_tokens(g::Graph& G, const TokenEmbeddingW& w, int64_t vocab, int64_t B, int64_t N,
                    int64_t W) {
  const int64_t R = B * N;
  g::TId x = G.gather(w.token, vocab, W, R, "token_embedding");
  std::vector<float> pos(static_cast<size_t>(R * W));
  for (int64_t b = 0; b < B; ++b)
    std::copy(w.positional, w.positional + N * W, pos.begin() + b * N * W);
  return G.add(x, G.constant("positional_embedding", std::move(pos), R, W), 1, 1, "embed");
}

g::TId self_attention(g::Graph& G, const AttentionW& w, const std::string& p, g::TId x,
                      g::TId residual, int64_t B, g::Dim N, int64_t W, int64_t H, bool causal,
                      g::IntSlot kv_valid, bool pick_row) {
  const g::Dim R = B * N;
  g::TId qkv = G.linear(x, w.in_proj.W, 3 * W, w.in_proj.b, k::Act::none, -1, p + "qkv");
  g::TId q = G.view(qkv, 0, R, 0, W), kk = G.view(qkv, 0, R, W, W), v = G.view(qkv, 0, R, 2 * W, W);
  if (pick_row) {
    q = G.pick_rows(q, B, N, p + "q_row");
    residual = G.pick_rows(residual, B, N, p + "residual_row");
  }
  k::AttnDesc d;
  d.B = B;  // Nq, Nk from the rows of q and k
  d.H = H;
  d.dh = W / H;
  d.causal = causal;
  g::TId att = G.attention(q, kk, v, d, kv_valid, p + "attention");
  return G.linear(att, w.out_proj.W, W, w.out_proj.b, k::Act::none, residual, p + "out_proj");
}

g::TId encoder_layer(g::Graph& G, const EncoderLayerW& w, const std::string& p, g::TId x, int64_t B,
                     g::Dim N, int64_t W, int64_t H, int64_t ff, g::IntSlot kv_valid, bool last) {
  g::TId s = self_attention(G, w.self_attn, p, x, x, B, N, W, H, false, kv_valid, last);
  g::TId h = G.layernorm(s, w.norm1.w, w.norm1.b, kLayerNormEps, p + "norm1");
  g::TId f = G.linear(h, w.linear1.W, ff, w.linear1.b, k::Act::gelu, -1, p + "linear1");
  s = G.linear(f, w.linear2.W, W, w.linear2.b, k::Act::none, h, p + "linear2");
  return G.layernorm(s, w.norm2.w, w.norm2.b, kLayerNormEps, p + "norm2");
}

}  // namespace tmo
