// Layer builders shared by the text encoder and the evaluator: they add one layer's nodes to a
// graph from its typed weights (models/weights.h).
#pragma once
#include <string>

#include "graph/graph.h"
#include "models/weights.h"

namespace tmo {

// x = token_embedding[ids] + positional_embedding, (B x N rows, W); the ids are the program's
// IntSlot::ids.
g::TId embed_tokens(g::Graph& G, const TokenEmbeddingW& w, int64_t vocab, int64_t B, int64_t N,
                    int64_t W);

// nn.MultiheadAttention self-attention over (B items x N rows, W): fused in_proj, heads,
// out_proj with `residual` added. `q_rows`: when true, only row `pick` of each item is queried
// (and the residual is that row's), after the keys and values are made for all rows.
g::TId self_attention(g::Graph& G, const AttentionW& w, const std::string& p, g::TId x,
                      g::TId residual, int64_t B, g::Dim N, int64_t W, int64_t H, bool causal,
                      g::IntSlot kv_valid, bool pick_row = false);

// One post-norm nn.TransformerEncoderLayer (batch first, GELU) on (B items x N rows, W):
//   x = norm1(x + out_proj(MHA(x))); x = norm2(x + linear2(gelu(linear1(x)))).
// last: only row `pick` of each item is read afterwards (B rows out).
g::TId encoder_layer(g::Graph& G, const EncoderLayerW& w, const std::string& p, g::TId x, int64_t B,
                     g::Dim N, int64_t W, int64_t H, int64_t ff, g::IntSlot kv_valid, bool last);

inline constexpr float kLayerNormEps = 1e-5f;  // nn.LayerNorm's default

}  // namespace tmo
