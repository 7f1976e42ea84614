"""The whole official-layout model (text tower + decoder.net) and `load(ckpt)`."""
import gzip
import io
import re

import torch
from torch import nn

from .denoiser import Denoiser
from .text import TextEncoder


class _Decoder(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net


class Model(TextEncoder):
    """The text tower (inherited: its names are top-level in the checkpoint) + decoder.net.
    state_dict names == the checkpoint's `model.` names."""

    def __init__(self, cfg):
        super().__init__(clip_layers=cfg["clip_layers"])
        self.cfg = dict(cfg)
        self.decoder = _Decoder(Denoiser(cfg["arch"], cfg["latent"], cfg["heads"], cfg["ff"], cfg["layers"],
                                         cfg["mixer"], cfg["lpa_first_norms"], cfg["shift"],
                                         cfg["direction"] == "bi"))

    def encode_text(self, ids, taps=None):
        return TextEncoder.forward(self, ids, taps)

    def denoise(self, x, t, cond, mask=None, taps=None):
        return self.decoder.net(x, t, cond, mask, taps)


def read_state_dict(path):
    """A Lightning checkpoint (plain or .gz) -> {name without 'model.': tensor}."""
    if str(path).endswith(".gz"):
        with gzip.open(path, "rb") as f:
            ck = torch.load(io.BytesIO(f.read()), map_location="cpu")
    else:
        ck = torch.load(path, map_location="cpu")
    sd = ck["state_dict"] if "state_dict" in ck else ck
    return {k[len("model."):]: v for k, v in sd.items() if k.startswith("model.")}


def config_from_state_dict(sd, heads=None, shift=1, direction="bi"):
    """Architecture from the keys/shapes. heads: MHA heads (transformer/intergen); rwkv uses D/64."""
    p = "decoder.net."
    nums = lambda pat: sorted({int(m.group(1)) for k in sd for m in [re.match(pat, k)] if m})  # noqa: E731
    layers = len(nums(re.escape(p) + r"blocks\.(\d+)\."))
    clip_layers = len(nums(r"clip_transformer\.resblocks\.(\d+)\."))
    C = sd[p + "motion_embed.weight"].shape[0]
    b0 = p + "blocks.0."
    if b0 + "ca_block.attention.in_proj_weight" in sd:
        arch, mixer = "intergen", "transformer"
    elif b0 + "sa_block.attention.in_proj_weight" in sd:
        arch, mixer = "timotion", "transformer"
    elif b0 + "att.time_faaaa" in sd:
        arch, mixer = "timotion", "rwkv"
    elif b0 + "mixer.in_proj.weight" in sd:
        arch, mixer = "timotion", "mamba"
    else:
        raise ValueError("unrecognized checkpoint: no known block keys")
    ff = sd[b0 + ("ffn.key.weight" if mixer == "rwkv" else "ffn.linear1.weight")].shape[0]
    lpa = None
    if arch == "timotion" and b0 + "linear.weight" in sd:
        lpa = []
        for i in range(layers):
            js = nums(re.escape(f"{p}blocks.{i}.conv.blocks.") + r"(\d+)\.")
            lpa.append([f"{p}blocks.{i}.conv.blocks.{j}.norm1.emb_layers.1.weight" in sd for j in js])
    if mixer == "mamba":
        direction = "bi" if b0 + "mixer.A_b_log" in sd else "causal"
    if mixer in ("transformer",) and heads is None:
        raise ValueError("heads is required for transformer / intergen checkpoints")
    if mixer == "rwkv":
        heads = 2 * C // 64
    return dict(arch=arch, mixer=mixer, latent=C, heads=heads or 1, ff=ff, layers=layers,
                clip_layers=clip_layers, lpa_first_norms=lpa, shift=shift, direction=direction)


def build(cfg):
    return Model(cfg).eval()


def load(ckpt_path, heads=None, shift=1, direction="bi"):
    """Builds the right model from the checkpoint's keys and loads it with strict=True."""
    sd = read_state_dict(ckpt_path)
    model = build(config_from_state_dict(sd, heads, shift, direction))
    model.load_state_dict(sd, strict=True)
    return model


def save_lightning(model, path):
    """Official layout: torch.save({"state_dict": {"model." + name: tensor}}); gzip when path ends
    in .gz. Key order as in the official files (positional_embedding, decoder.net.*, then the text
    tower); every tensor its own contiguous copy (no shared storage)."""
    sd = model.state_dict()
    first = ["positional_embedding"] + [k for k in sd if k.startswith("decoder.")]
    order = first + [k for k in sd if k not in first]
    out = {"state_dict": {"model." + k: sd[k].detach().clone().contiguous() for k in order}}
    if str(path).endswith(".gz"):
        buf = io.BytesIO()
        torch.save(out, buf)
        with gzip.open(path, "wb", compresslevel=6) as f:
            f.write(buf.getvalue())
    else:
        torch.save(out, path)
