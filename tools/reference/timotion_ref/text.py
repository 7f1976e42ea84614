"""CLIP ViT-L/14 text tower + clipTransEncoder + clip_ln + EOT pick (official-models.md, "Text condition").

Module names match the official checkpoint (under `model.`): token_embedding, positional_embedding,
clip_transformer.resblocks.{i}.{attn,ln_1,mlp.c_fc,mlp.c_proj,ln_2}, ln_final,
clipTransEncoder.layers.{i}.*, clip_ln.
"""
from collections import OrderedDict

import torch
from torch import nn

CLIP_WIDTH = 768
CLIP_CONTEXT = 77
CLIP_VOCAB = 49408


class QuickGELU(nn.Module):
    # quick_gelu(x) = x * sigmoid(1.702 x)
    def forward(self, x):
        return x * torch.sigmoid(1.702 * x)


class ResidualAttentionBlock(nn.Module):
    """Pre-LN CLIP block: x += attn(ln_1(x)) (causal); x += c_proj(quick_gelu(c_fc(ln_2(x))))."""

    def __init__(self, width, heads):
        super().__init__()
        self.attn = nn.MultiheadAttention(width, heads)
        self.ln_1 = nn.LayerNorm(width, eps=1e-5)
        self.mlp = nn.Sequential(OrderedDict([
            ("c_fc", nn.Linear(width, 4 * width)),
            ("gelu", QuickGELU()),
            ("c_proj", nn.Linear(4 * width, width)),
        ]))
        self.ln_2 = nn.LayerNorm(width, eps=1e-5)

    def forward(self, x, attn_mask, taps=None):  # x: (L, B, D), sequence first as in CLIP
        h = self.ln_1(x)
        x = x + self.attn(h, h, h, need_weights=False, attn_mask=attn_mask)[0]
        x = x + self.mlp(self.ln_2(x))
        return x


class ClipTransformer(nn.Module):
    def __init__(self, width, layers, heads):
        super().__init__()
        self.resblocks = nn.ModuleList([ResidualAttentionBlock(width, heads) for _ in range(layers)])


def causal_mask(n):
    # CLIP's build_attention_mask: -inf strictly above the diagonal, 0 elsewhere.
    return torch.full((n, n), float("-inf")).triu_(1)


class TextEncoder(nn.Module):
    """ids (B, 77) int -> cond (B, 768). `taps`, if a dict, receives the intermediates."""

    def __init__(self, clip_layers=12, clip_heads=12, enc_layers=2, enc_heads=8, enc_ff=2048):
        super().__init__()
        self.token_embedding = nn.Embedding(CLIP_VOCAB, CLIP_WIDTH)
        self.positional_embedding = nn.Parameter(torch.zeros(CLIP_CONTEXT, CLIP_WIDTH))
        self.clip_transformer = ClipTransformer(CLIP_WIDTH, clip_layers, clip_heads)
        self.ln_final = nn.LayerNorm(CLIP_WIDTH, eps=1e-5)
        # Post-norm PyTorch layers, exact erf GELU, no mask at all (padding is attended to).
        layer = nn.TransformerEncoderLayer(d_model=CLIP_WIDTH, nhead=enc_heads, dim_feedforward=enc_ff,
                                           dropout=0.0, activation="gelu", batch_first=True)
        self.clipTransEncoder = nn.TransformerEncoder(layer, num_layers=enc_layers,
                                                      enable_nested_tensor=False)
        self.clip_ln = nn.LayerNorm(CLIP_WIDTH, eps=1e-5)

    def forward(self, ids, taps=None):
        ids = ids.long()
        # x = token_embedding[ids] + positional_embedding
        x = self.token_embedding(ids) + self.positional_embedding
        if taps is not None:
            taps["text_embed"] = x
        mask = causal_mask(ids.shape[1]).to(x.dtype)
        x = x.permute(1, 0, 2)
        for i, blk in enumerate(self.clip_transformer.resblocks):
            x = blk(x, mask)
            if taps is not None:
                taps[f"text_clip_block{i}"] = x.permute(1, 0, 2)
        x = self.ln_final(x.permute(1, 0, 2))
        if taps is not None:
            taps["text_ln_final"] = x
        for i, layer in enumerate(self.clipTransEncoder.layers):
            x = layer(x)
            if taps is not None:
                taps[f"text_encoder_layer{i}"] = x
        x = self.clip_ln(x)
        if taps is not None:
            taps["text_clip_ln"] = x
        # cond = out[argmax(ids)]: the EOT row (49407 is the largest id)
        cond = x[torch.arange(x.shape[0]), ids.argmax(dim=-1)]
        if taps is not None:
            taps["cond"] = cond
        return cond
