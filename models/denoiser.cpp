#include "models/denoiser.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "kernels/error.h"

namespace tmo {

namespace {

constexpr float kAdaEps = 1e-6f;

struct Ctx {
  g::Graph& G;
  const ModelConfig& c;
  int64_t B;
  g::Dim T;  // the frame count, symbolic: the graph runs at any T' <= the compiled maximum
  std::vector<AdaProjection>& ada;  // Linear(SiLU(emb)) of every AdaLN, made by the embedding
  // [scale | shift] of an AdaLN, (B, 2 * width): an input the embedding program fills.
  // `name` names the graph input ("blocks.0.sa_block.norm.").
  g::TId ada_ss(const AdaLNW& w, const std::string& name, int64_t width) const {
    AdaProjection a;
    a.name = name + "ss";
    a.W = w.W;
    a.bias = w.b;
    a.n = 2 * width;
    a.in = G.input(a.name, B, a.n);
    ada.push_back(a);
    return a.in;
  }
  g::TId linear(g::TId x, const LinearW& w, int64_t out, k::Act act, g::TId residual,
                const std::string& name) const {
    return G.linear(x, w.W, out, w.b, act, residual, name);
  }
};

// LPA's local branch, ResConv1DBlock(s) of official-models.md, on both persons at once: the
// persons share the weights, so a and b are stacked into one batch of 2B items (rows [0, BT)
// person a, [BT, 2BT) person b) and every product runs at twice the rows.
//   u = a (padded frames zeroed); h = [AdaLN + SiLU (blocks i > 0), padded frames zeroed] u;
//   h = conv3(h); h = AdaLN + SiLU (h); h = conv1(h) + u
// The second zeroing is ours: AdaLN + SiLU turns zero frames into silu(shift), which the k=3
// convolution would carry into the last valid frame. With it, every pair of a mixed-length
// batch sees true zero padding, as when run alone; with all frames valid (inference) it is a
// no-op, so the official numbers are unchanged.
g::TId lpa_local(Ctx& x, const LpaW& w, const std::string& p, int block, g::TId a, g::TId b,
                 g::TId ss1, g::TId ss2) {
  const int64_t C = x.c.latent_dim;
  g::TId u = x.G.zero_padded({a, b}, x.B, x.T, g::IntSlot::valid, p + "zero_padded");
  g::TId h = u;
  if (block > 0) {
    h = x.G.adaln(u, ss1, x.T, kAdaEps, true, p + "norm1", 2);
    h = x.G.zero_padded(h, x.B, x.T, g::IntSlot::valid, p + "norm1.zero_padded", 2);
  }
  h = x.G.conv1d(h, 2 * x.B, x.T, w.conv1.w, C, 3, 1, w.conv1.b, k::Act::none, -1, p + "conv1");
  h = x.G.adaln(h, ss2, x.T, kAdaEps, true, p + "norm2", 2);
  return x.G.conv1d(h, 2 * x.B, x.T, w.conv2.w, C, 1, 1, w.conv2.b, k::Act::none, u, p + "conv2");
}

// Transformer mixer: h1 = X + MHA(AdaLN(X)), add_zero_attn, key padding over 2*valid rows.
g::TId mix_transformer(Ctx& x, const TransformerMixW& w, const std::string& p, g::TId X) {
  const int64_t D = 2 * x.c.latent_dim;
  const g::Dim N = 2 * x.T, R = x.B * N;
  g::TId n1 = x.G.adaln(X, x.ada_ss(w.norm, p + "sa_block.norm.", D), N, kAdaEps, false,
                        p + "sa_block.norm");
  std::string a = p + "sa_block.attention.";
  g::TId qkv = x.linear(n1, w.attention.in_proj, 3 * D, k::Act::none, -1, a + "qkv");
  k::AttnDesc d;
  d.B = x.B;  // Nq = Nk = N, from the rows of q and k
  d.H = x.c.num_heads;
  d.dh = D / d.H;
  d.zero_attn = true;
  g::TId att =
      x.G.attention(x.G.view(qkv, 0, R, 0, D), x.G.view(qkv, 0, R, D, D),
                    x.G.view(qkv, 0, R, 2 * D, D), d, g::IntSlot::valid_rows2, a + "attention");
  return x.linear(att, w.attention.out_proj, D, k::Act::none, X, a + "out_proj");
}

// RWKV-6 time mix (mixers.md): h1 = X + att(AdaLN_att(X)).
g::TId mix_rwkv(Ctx& x, const RwkvTimeMixW& w, const std::string& p, g::TId X) {
  g::Graph& G = x.G;
  const int64_t D = 2 * x.c.latent_dim, hs = 64, L = x.c.rwkv_mix_lora, Ld = x.c.rwkv_decay_lora;
  const g::Dim N = 2 * x.T;
  const std::string a = p + "att.";
  g::TId h = G.adaln(X, x.ada_ss(w.norm, p + "att_norm.", D), N, kAdaEps, false, p + "att_norm");
  // xx = shift(x) - x; xxx = x + xx * maa_x; m = tanh(xxx @ maa_w1)  (5 x 32)
  g::TId sx = G.token_shift(h, x.B, N, hs, x.c.shift, a + "shift");
  g::TId xx = G.add(sx, h, 1, -1, a + "xx");
  g::TId xxx = G.mul_col(h, xx, w.maa_x, a + "xxx");
  g::TId mm = x.linear(xxx, w.maa_w1, 5 * L, k::Act::tanh, -1, a + "maa_w1");
  // x_i = x + xx * (maa_i + m_i @ maa_w2[i]),  i = w, k, v, r, g
  const char* names[5] = {"w", "k", "v", "r", "g"};
  g::TId xi[5];
  for (int i = 0; i < 5; ++i) {
    std::string nm = a + "maa_" + names[i];
    g::TId mi = x.linear(G.view(mm, 0, x.B * N, i * L, L), w.maa_w2[i], D, k::Act::none, -1, nm);
    xi[i] = G.add(h, G.mul_act(xx, mi, k::Act::none, nm + ".xx"), 1, 1, nm + ".x");
  }
  g::TId r = x.linear(xi[3], w.receptance, D, k::Act::none, -1, a + "r");
  g::TId kk = x.linear(xi[1], w.key, D, k::Act::none, -1, a + "k");
  g::TId v = x.linear(xi[2], w.value, D, k::Act::none, -1, a + "v");
  g::TId gt = x.linear(xi[4], w.gate, D, k::Act::silu, -1, a + "g");
  // w = time_decay + tanh(xw @ decay_w1) @ decay_w2
  g::TId wd = x.linear(xi[0], w.decay_w1, Ld, k::Act::tanh, -1, a + "decay_w1");
  wd = x.linear(wd, w.decay_w2, D, k::Act::none, -1, a + "decay_w2");
  g::TId y = G.wkv6(r, kk, v, wd, w.faaaa, x.B, N, hs, x.c.direction == Direction::bi, a + "wkv");
  y = G.groupnorm(y, D / hs, w.ln_x.w, w.ln_x.b, 1e-5f, a + "ln_x");
  y = G.mul_act(y, gt, k::Act::none, a + "gate_mul");
  return x.linear(y, w.output, D, k::Act::none, X, a + "output");
}

// RWKV channel mix: out = Y + ffn(AdaLN_ffn(Y)).
g::TId ffn_rwkv(Ctx& x, const RwkvChannelMixW& w, const std::string& p, g::TId Y) {
  g::Graph& G = x.G;
  const int64_t D = 2 * x.c.latent_dim;
  const g::Dim N = 2 * x.T;
  const std::string f = p + "ffn.";
  g::TId h = G.adaln(Y, x.ada_ss(w.norm, p + "ffn_norm.", D), N, kAdaEps, false, p + "ffn_norm");
  // xk = x * mix_k + xx * (1 - mix_k) = xx + (x - xx) * mix_k
  g::TId xx = G.token_shift(h, x.B, N, 64, x.c.shift, f + "shift");
  g::TId d = G.add(h, xx, 1, -1, f + "x_minus_xx");
  g::TId xk = G.mul_col(xx, d, w.mix_k, f + "xk");
  g::TId xr = G.mul_col(xx, d, w.mix_r, f + "xr");
  g::TId kk = x.linear(xk, w.key, x.c.ff_size, k::Act::relu_sq, -1, f + "key");
  g::TId kv = x.linear(kk, w.value, D, k::Act::none, -1, f + "value");
  g::TId r = x.linear(xr, w.receptance, D, k::Act::none, -1, f + "receptance");
  return G.add(Y, G.mul_act(kv, r, k::Act::sigmoid, f + "gate"), 1, 1, f + "residual");
}

// Mamba-1 mixer, bidirectional (or causal): h1 = X + out_proj((y_f + y_b) / 2), the halving
// folded into out_proj (models/weights.h).
g::TId mix_mamba(Ctx& x, const MambaMixW& w, const std::string& p, g::TId X) {
  g::Graph& G = x.G;
  const ModelConfig& c = x.c;
  const int64_t D = c.width(), di = c.d_inner(), S = c.d_state, rank = c.dt_rank_or_default();
  const g::Dim N = 2 * x.T, R = x.B * N;
  const std::string q = p + "mixer.";
  g::TId h = G.adaln(X, x.ada_ss(w.norm, p + "mix_norm.", D), N, kAdaEps, false, p + "mix_norm");
  g::TId uz = x.linear(h, w.in_proj, 2 * di, k::Act::none, -1, q + "in_proj");
  g::TId u = G.view(uz, 0, R, 0, di), z = G.view(uz, 0, R, di, di);
  const bool bi = c.direction == Direction::bi;
  g::TId y = -1;
  for (int dir = 0; dir < (bi ? 2 : 1); ++dir) {
    const MambaDirW& wd = w.dir[dir];
    const std::string sfx = dir ? "_b" : "";
    const bool rev = dir == 1;
    g::TId uc = G.dwconv(u, x.B, N, wd.conv.w, c.d_conv, wd.conv.b, true, rev, q + "conv1d" + sfx);
    g::TId dbc = x.linear(uc, wd.x_proj, rank + 2 * S, k::Act::none, -1, q + "x_proj" + sfx);
    // dt_proj's bias is added inside the scan (softplus(delta + bias)), not by the product
    g::TId delta = G.linear(G.view(dbc, 0, R, 0, rank), wd.dt_proj.W, di, nullptr, k::Act::none, -1,
                            q + "dt_proj" + sfx);
    y = G.scan(uc, delta, G.view(dbc, 0, R, rank, S), G.view(dbc, 0, R, rank + S, S), z,
               wd.dt_proj.b, wd.A, wd.D, x.B, N, rev, y, q + "scan" + sfx);
  }
  return x.linear(y, w.out_proj, D, k::Act::none, X, q + "out_proj");
}

// Transformer FFN: out = Y + linear2(gelu(linear1(AdaLN(Y)))).
// `nm` names the nodes (InterGen runs the same weights once per person).
g::TId ffn_transformer(Ctx& x, const FfnW& w, const std::string& nm, g::TId Y, g::Dim rows_per_item,
                       int64_t width, g::TId ss) {
  g::TId h = x.G.adaln(Y, ss, rows_per_item, kAdaEps, false, nm + "norm");
  h = x.linear(h, w.linear1, x.c.ff_size, k::Act::gelu, -1, nm + "linear1");
  return x.linear(h, w.linear2, width, k::Act::none, Y, nm + "linear2");
}

}  // namespace

// TIMotion block i on (a, b):
//   X = interleave(a, b); h1 = mixer(X) (residual inside)
//   LPA: g = split_sum(h1); l = local(a, b); f = linear(cat(g, l)); Y = interleave(f_a, f_b)
//   out = Y + FFN(AdaLN(Y)); (a', b') = split_sum(out)
void Denoiser::build_timotion(g::Graph& G, g::TId& a, g::TId& b) {
  const ModelConfig& c = model_->config();
  const g::Dim T = g::Dim::T(), BT = B_ * T;
  Ctx x{G, c, B_, T, ada_};
  const int64_t C = C_;
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const TimotionBlockW& w = model_->weights().denoiser.timotion[size_t(i)];
    const std::string p = "blocks." + std::to_string(i) + ".";
    g::TId X = G.interleave(a, b, B_, T, p + "interleave");
    g::TId h1 = c.mixer == Mixer::rwkv    ? mix_rwkv(x, w.rwkv_att, p, X)
                : c.mixer == Mixer::mamba ? mix_mamba(x, w.mamba, p, X)
                                          : mix_transformer(x, w.transformer, p, X);
    g::TId Y = h1;
    if (c.lpa) {
      g::TId gs = G.split_sum(h1, B_, T, p + "lpa.global");
      const std::string cp = p + "conv.blocks.0.";
      g::TId ss1 = i > 0 ? x.ada_ss(w.lpa.norm1, cp + "norm1.", C) : -1;
      g::TId ss2 = x.ada_ss(w.lpa.norm2, cp + "norm2.", C);
      // f = [g | l] W^T as g Wg^T + l Wl^T, both persons stacked (rows a then b)
      g::TId l = lpa_local(x, w.lpa, cp, int(i), a, b, ss1, ss2);
      g::TId f = x.linear(gs, w.lpa.global, C, k::Act::none, -1, p + "lpa.f.global");
      f = x.linear(l, w.lpa.local, C, k::Act::none, f, p + "lpa.f.local");
      Y = G.interleave(G.view(f, 0, BT, 0, C), G.view(f, BT, BT, 0, C), B_, T,
                       p + "lpa.interleave");
    }
    g::TId out = c.mixer == Mixer::rwkv
                     ? ffn_rwkv(x, w.rwkv_ffn, p, Y)
                     : ffn_transformer(x, w.ffn, p + "ffn.", Y, 2 * T, 2 * C,
                                       x.ada_ss(w.ffn.norm, p + "ffn.norm.", 2 * C));
    g::TId ab = G.split_sum(out, B_, T, p + "split_sum");
    a = G.view(ab, 0, BT, 0, C);
    b = G.view(ab, BT, BT, 0, C);
  }
}

// InterGen block (separate modeling), weights shared by both persons:
//   h1 = x + SA(AdaLN(x)); h2 = h1 + CA(AdaLN(h1), AdaLN_xf(y)); out = h2 + FFN(AdaLN(h2))
//   a' = block(a, b), b' = block(b, a)
void Denoiser::build_intergen(g::Graph& G, g::TId& a, g::TId& b) {
  const ModelConfig& c = model_->config();
  const g::Dim T = g::Dim::T(), BT = B_ * T;
  Ctx x{G, c, B_, T, ada_};
  const int64_t C = C_;
  k::AttnDesc d;
  d.B = B_;  // Nq = Nk = T, from the rows of q and k
  d.H = c.num_heads;
  d.dh = C / d.H;
  d.zero_attn = true;
  for (int64_t i = 0; i < c.num_layers; ++i) {
    const IntergenBlockW& w = model_->weights().denoiser.intergen[size_t(i)];
    const std::string p = "blocks." + std::to_string(i) + ".";
    const std::string sa = p + "sa_block.", ca = p + "ca_block.";
    g::TId ss_sa = x.ada_ss(w.sa_norm, sa + "norm.", C),
           ss_ca = x.ada_ss(w.ca_norm, ca + "norm.", C),
           ss_xf = x.ada_ss(w.xf_norm, ca + "xf_norm.", C),
           ss_ff = x.ada_ss(w.ffn.norm, p + "ffn.norm.", C);
    // The cross-attention's in_proj (3C, C) = [q; k; v]: q from the block's own stream, K and
    // V from the partner's block input, normalized by xf_norm — computed once per person and
    // read by the partner's block.
    const LinearW ca_q = w.ca.in_proj, ca_kv{w.ca.in_proj.W + C * C, w.ca.in_proj.b + C};
    g::TId kv[2];
    g::TId in[2] = {a, b};
    for (int s = 0; s < 2; ++s) {
      std::string nm = ca + (s ? "kv_b" : "kv_a");
      g::TId ny = G.adaln(in[s], ss_xf, T, kAdaEps, false, nm + ".xf_norm");
      kv[s] = x.linear(ny, ca_kv, 2 * C, k::Act::none, -1, nm);
    }
    g::TId out[2];
    for (int s = 0; s < 2; ++s) {
      std::string who = s ? "b." : "a.";
      g::TId xs = in[s];
      g::TId n1 = G.adaln(xs, ss_sa, T, kAdaEps, false, sa + who + "norm");
      g::TId qkv = x.linear(n1, w.sa.in_proj, 3 * C, k::Act::none, -1, sa + who + "qkv");
      g::TId att =
          G.attention(G.view(qkv, 0, BT, 0, C), G.view(qkv, 0, BT, C, C),
                      G.view(qkv, 0, BT, 2 * C, C), d, g::IntSlot::valid, sa + who + "attention");
      g::TId h1 = x.linear(att, w.sa.out_proj, C, k::Act::none, xs, sa + who + "out_proj");
      g::TId nq = G.adaln(h1, ss_ca, T, kAdaEps, false, ca + who + "norm");
      g::TId q = x.linear(nq, ca_q, C, k::Act::none, -1, ca + who + "q");
      g::TId o = kv[1 - s];
      g::TId att2 = G.attention(q, G.view(o, 0, BT, 0, C), G.view(o, 0, BT, C, C), d,
                                g::IntSlot::valid, ca + who + "attention");
      g::TId h2 = x.linear(att2, w.ca.out_proj, C, k::Act::none, h1, ca + who + "out_proj");
      out[s] = ffn_transformer(x, w.ffn, p + who + "ffn.", h2, T, C, ss_ff);
    }
    a = out[0];
    b = out[1];
  }
}

Denoiser::Denoiser(std::shared_ptr<const ModelFile> model, int64_t B, int64_t T,
                   const g::CompileOptions& opt, int64_t embed_steps)
    : model_(std::move(model)), B_(B), T_(T), T_max_(T), Kc_(embed_steps) {
  const ModelFile& m = *model_;
  const ModelConfig& c = m.config();
  if (c.arch == Arch::evaluator) throw Error(evaluator_not_a_generator(m));
  C_ = c.latent_dim;
  P_ = c.motion_dim;
  if (T < 1 || T > c.max_len) throw Error("frames must be 1 to " + std::to_string(c.max_len));
  if (B < 1 || Kc_ < 1) throw Error("batch and embed_steps must be at least 1");
  const int64_t C = C_;
  const g::Dim BT = B_ * g::Dim::T();
  const DenoiserW& w = m.weights().denoiser;
  auto G = std::make_shared<g::Graph>(T_max_);  // sizes follow T; compiled at the maximum
  x_ = G->input("x", BT, 2 * P_);
  // a = motion_embed(x[..., :262]) + pe[:T], b likewise (shared weights). pe[:T] tiled for
  // the B items depends on T: an input, filled by set_frames.
  seq_pe_ = w.seq_pe;
  pe_tiled_ = G->input("pe[:T]", BT, C);
  const g::TId pet = pe_tiled_;
  g::TId a = G->linear(G->view(x_, 0, BT, 0, P_), w.motion_embed.W, C, w.motion_embed.b,
                       k::Act::none, pet, "motion_embed.a");
  g::TId b = G->linear(G->view(x_, 0, BT, P_, P_), w.motion_embed.W, C, w.motion_embed.b,
                       k::Act::none, pet, "motion_embed.b");
  if (c.arch == Arch::intergen)
    build_intergen(*G, a, b);
  else
    build_timotion(*G, a, b);
  out_a_ = G->linear(a, w.out.W, P_, w.out.b, k::Act::none, -1, "out.a");
  out_b_ = G->linear(b, w.out.W, P_, w.out.b, k::Act::none, -1, "out.b");
  G->mark_output(out_a_);
  G->mark_output(out_b_);
  pe_ = w.time_pe;
  g::CompileOptions o = opt;
  if (!o.packs) o.packs = &m.packs();  // weights packed once per model
  prog_ = std::make_unique<g::Program>(G, o);
  build_embedding(o);
  valid_.assign(size_t(B_), int32_t(T_));
  valid2_.assign(size_t(B_), int32_t(2 * T_));
  cond_.assign(size_t(B_ * c.clip_width), 0.f);
  emb_cond_ = cond_;
  t_.assign(size_t(B_), 0);
  slot_t_.assign(size_t(Kc_ * B_), -1);
  set_frames(T_max_);
}

void Denoiser::set_frames(int64_t T) {
  if (T < 1 || T > T_max_)
    throw Error("frames must be 1 to " + std::to_string(T_max_) + " (the compiled maximum)");
  prog_->set_frames(T);
  T_ = T;
  float* pe = prog_->data(pe_tiled_);
  for (int64_t b = 0; b < B_; ++b)
    std::memcpy(pe + b * T * C_, seq_pe_, sizeof(float) * size_t(T * C_));
  set_lengths(nullptr);
}

// The embedding program, for R = embed_steps * B rows (slot k = rows [kB, (k+1)B)):
//   emb = time_embed(pe[t]) + text_embed(cond); ss_i = Linear_i(SiLU(emb)) for every AdaLN.
void Denoiser::build_embedding(const g::CompileOptions& opt) {
  const ModelFile& m = *model_;
  const int64_t C = C_, R = Kc_ * B_;
  const DenoiserW& w = m.weights().denoiser;
  auto E = std::make_shared<g::Graph>();
  e_temb_ = E->input("pe[t]", R, C);
  e_cond_ = E->input("cond", R, m.config().clip_width);
  g::TId te =
      E->linear(e_temb_, w.time_embed0.W, C, w.time_embed0.b, k::Act::silu, -1, "time_embed.0");
  te = E->linear(te, w.time_embed2.W, C, w.time_embed2.b, k::Act::none, -1, "time_embed.2");
  g::TId emb =
      E->linear(e_cond_, w.text_embed.W, C, w.text_embed.b, k::Act::none, te, "text_embed");
  g::TId semb = E->act(emb, k::Act::silu, "silu(emb)");
  for (AdaProjection& a : ada_) {
    a.out = E->linear(semb, a.W, a.n, a.bias, k::Act::none, -1, a.name);
    E->mark_output(a.out);
  }
  emb_prog_ = std::make_unique<g::Program>(E, opt);
  std::memset(emb_prog_->data(e_temb_), 0, sizeof(float) * size_t(R * C));
  std::memset(emb_prog_->data(e_cond_), 0, sizeof(float) * size_t(R * m.config().clip_width));
}

float* Denoiser::x() { return prog_->data(x_); }
float* Denoiser::cond() { return cond_.data(); }

void Denoiser::set_timesteps(const int32_t* t) {
  for (int64_t b = 0; b < B_; ++b) {
    if (t[b] < 0 || t[b] >= model_->config().max_len) throw Error("timestep out of range");
    t_[size_t(b)] = t[b];
  }
}

void Denoiser::set_schedule(const std::vector<int32_t>& steps) {
  for (int32_t t : steps)
    if (t < 0 || t >= model_->config().max_len) throw Error("timestep out of range");
  sched_ = steps;
}

// The table slot holding the current t for every row, made from the current cond; -1 if none.
int64_t Denoiser::find_slot() const {
  if (std::memcmp(cond_.data(), emb_cond_.data(), sizeof(float) * cond_.size()) != 0) return -1;
  for (int64_t k = 0; k < Kc_; ++k)
    if (std::equal(t_.begin(), t_.end(), slot_t_.begin() + k * B_)) return k;
  return -1;
}

// Runs the embedding program: slot 0 for the current t, and — when every row has the same t
// and it is in the schedule — slots 1.. for the schedule's next steps.
void Denoiser::fill_embeddings() {
  const int64_t C = C_, W = model_->config().clip_width;
  std::fill(slot_t_.begin(), slot_t_.end(), -1);
  std::copy(t_.begin(), t_.end(), slot_t_.begin());
  const bool same_t = std::all_of(t_.begin(), t_.end(), [&](int32_t v) { return v == t_[0]; });
  auto it = same_t ? std::find(sched_.begin(), sched_.end(), t_[0]) : sched_.end();
  for (int64_t k = 1; k < Kc_ && it != sched_.end() && it + k < sched_.end(); ++k)
    std::fill(slot_t_.begin() + k * B_, slot_t_.begin() + (k + 1) * B_, *(it + k));
  float* pe = emb_prog_->data(e_temb_);
  float* cd = emb_prog_->data(e_cond_);
  for (int64_t k = 0; k < Kc_; ++k) {
    if (slot_t_[size_t(k * B_)] < 0) continue;  // unused slot: left as it was (finite)
    for (int64_t b = 0; b < B_; ++b)
      std::memcpy(pe + (k * B_ + b) * C, pe_ + int64_t(slot_t_[size_t(k * B_ + b)]) * C,
                  sizeof(float) * C);
    std::memcpy(cd + k * B_ * W, cond_.data(), sizeof(float) * size_t(B_ * W));
  }
  emb_cond_ = cond_;  // same size: no allocation
  emb_prog_->run();
  ++emb_runs_;
}

void Denoiser::set_lengths(const int32_t* valid) {
  const ModelConfig& c = model_->config();
  for (int64_t b = 0; b < B_; ++b) {
    int32_t v = valid ? valid[b] : int32_t(T_);
    if (v < 1 || v > T_) throw Error("valid length out of range");
    // Key padding is the official semantics of attention; the scans of the RWKV and Mamba
    // mixers have none (mixers.md defines no mask), so padded batches are refused there.
    if (v < T_ && c.arch == Arch::timotion && c.mixer != Mixer::transformer)
      throw Error("pairs of different lengths in one batch need the transformer mixer (" +
                  std::string(to_string(c.mixer)) + " defines no padding)");
    valid_[size_t(b)] = v;
    valid2_[size_t(b)] = 2 * v;
  }
  prog_->set_ints(g::IntSlot::valid, valid_.data(), valid_.size());
  prog_->set_ints(g::IntSlot::valid_rows2, valid2_.data(), valid2_.size());
}

void Denoiser::run() {
  int64_t k = find_slot();
  if (k < 0) {
    fill_embeddings();
    k = 0;
  }
  for (const AdaProjection& a : ada_)
    std::memcpy(prog_->data(a.in), emb_prog_->data(a.out) + k * B_ * a.n,
                sizeof(float) * size_t(B_ * a.n));
  prog_->run();
}

const float* Denoiser::out(int p) { return prog_->data(p ? out_b_ : out_a_); }

void Denoiser::read(float* dst) {
  const float* oa = out(0);
  const float* ob = out(1);
  for (int64_t r = 0; r < B_ * T_; ++r) {
    std::memcpy(dst + r * 2 * P_, oa + r * P_, sizeof(float) * P_);
    std::memcpy(dst + r * 2 * P_ + P_, ob + r * P_, sizeof(float) * P_);
  }
}

}  // namespace tmo
