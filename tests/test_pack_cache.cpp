// Weights are packed once per model (g::PackCache, ModelFile::packs): InterGen's products of
// the two persons share one pack per weight, a second denoiser on the same model packs
// nothing new, and a second precision packs once more; results are the bits of private packs.
// The typed weights (ModelFile::weights, models/weights.h) are resolved and derived at load.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "diffusion/rng.h"
#include "models/denoiser.h"
#include "models/synthetic.h"
#include "support/support.h"

namespace {

std::shared_ptr<const tmo::ModelFile> tiny(const char* preset) {
  std::string p = tmo::test::temp_dir() + "/" + preset + ".safetensors";
  tmo::write_synthetic(p, preset, 5, {});
  return tmo::ModelFile::open(p);
}

int64_t matmul_nodes(const tmo::g::Program& p) {
  int64_t n = 0;
  for (const auto& nd : p.graph().nodes())
    n += !nd.dead && (nd.op() == tmo::g::Op::matmul || nd.op() == tmo::g::Op::conv1d);
  return n;
}

std::vector<float> run(tmo::Denoiser& d) {
  const int64_t n = d.batch() * d.frames() * d.motion_dim();
  tmo::diff::Rng(3).normal(d.x(), n);
  std::vector<int32_t> t(size_t(d.batch()), 500);
  d.set_timesteps(t.data());
  for (int64_t i = 0; i < d.batch() * 768; ++i) d.cond()[i] = 0.01f * float(i % 97);
  d.run();
  std::vector<float> out(static_cast<size_t>(n));
  d.read(out.data());
  return out;
}

TEST(PackCache, InterGenPersonsShareOnePackPerWeight) {
  auto m = tiny("tiny-intergen");
  tmo::Denoiser a(m, 2, 9);
  const int64_t nodes = matmul_nodes(a.program()) + matmul_nodes(a.embed_program());
  const size_t packs = m->packs().entries();
  // Every block's products run once per person on the same weights: about half the nodes.
  EXPECT_LT(int64_t(packs), nodes * 3 / 4) << packs << " packs for " << nodes << " products";
  EXPECT_GT(m->packs().hits(), 0u);
  // A second denoiser (another context) packs nothing new and reads the same panels.
  const size_t bytes = m->packs().bytes();
  tmo::Denoiser b(m, 2, 9);
  EXPECT_EQ(m->packs().entries(), packs);
  EXPECT_EQ(m->packs().bytes(), bytes);
  std::vector<float> ya = run(a), yb = run(b);
  EXPECT_EQ(ya, yb);
  // Packs of its own (a cache of its own): the same bits, and the model's cache untouched.
  tmo::g::PackCache mine;
  tmo::g::CompileOptions own;
  own.packs = &mine;
  tmo::Denoiser c(m, 2, 9, own);
  EXPECT_EQ(mine.entries(), packs);
  EXPECT_EQ(m->packs().entries(), packs);
  EXPECT_EQ(run(c), ya);
  // bf16: one more pack per weight, once.
  tmo::g::CompileOptions bf;
  bf.wtype = tmo::k::WType::bf16;
  tmo::Denoiser d(m, 2, 9, bf);
  const size_t with_bf16 = m->packs().entries();
  EXPECT_EQ(with_bf16, 2 * packs);
  tmo::Denoiser e(m, 2, 9, bf);
  EXPECT_EQ(m->packs().entries(), with_bf16);
}

TEST(PackCache, DerivedWeightsAreMadeOncePerModel) {
  for (const char* preset : {"tiny-transformer", "tiny-rwkv", "tiny-mamba"}) {
    auto m = tiny(preset);
    tmo::Denoiser a(m, 1, 7);
    const size_t packs = m->packs().entries();
    tmo::Denoiser b(m, 1, 7);
    EXPECT_EQ(m->packs().entries(), packs) << preset;  // derived weights have stable addresses
    EXPECT_EQ(run(a), run(b)) << preset;
  }
}

// Every field of a block struct points at its own tensor: a swapped or shifted name fails here
// (and in the golden tests), and the derived weights hold what their formulas say.
std::string blk(int i) { return "decoder.net.blocks." + std::to_string(i) + "."; }

TEST(ModelWeights, RwkvBlocksPointAtTheirTensorsAndTransposes) {
  auto m = tiny("tiny-rwkv");
  const tmo::ModelConfig& c = m->config();
  const auto& ws = m->weights().denoiser.timotion;
  ASSERT_EQ(int64_t(ws.size()), c.num_layers);
  EXPECT_TRUE(m->weights().denoiser.intergen.empty());
  const int64_t D = c.width(), L = c.rwkv_mix_lora, Ld = c.rwkv_decay_lora;
  for (int i = 0; i < int(c.num_layers); ++i) {
    const auto& w = ws[size_t(i)].rwkv_att;
    const std::string a = blk(i) + "att.";
    EXPECT_EQ(w.key.W, m->f32(a + "key.weight"));
    EXPECT_EQ(w.value.W, m->f32(a + "value.weight"));
    EXPECT_EQ(w.receptance.W, m->f32(a + "receptance.weight"));
    EXPECT_EQ(w.gate.W, m->f32(a + "gate.weight"));
    EXPECT_EQ(w.output.W, m->f32(a + "output.weight"));
    EXPECT_EQ(w.ln_x.b, m->f32(a + "ln_x.bias"));
    EXPECT_EQ(w.norm.W, m->f32(blk(i) + "att_norm.emb_layers.1.weight"));
    EXPECT_EQ(ws[size_t(i)].rwkv_ffn.norm.b, m->f32(blk(i) + "ffn_norm.emb_layers.1.bias"));
    EXPECT_EQ(ws[size_t(i)].rwkv_ffn.value.W, m->f32(blk(i) + "ffn.value.weight"));
    // maa_w1 (D, 5L) -> (5L, D); maa_w2[j] = time_maa_w2[j] (L, D) -> (D, L), bias maa_j
    const float* w1 = m->f32(a + "time_maa_w1");
    for (int64_t k = 0; k < D; k += 7)
      for (int64_t n = 0; n < 5 * L; n += 3) ASSERT_EQ(w.maa_w1.W[n * D + k], w1[k * 5 * L + n]);
    const float* w2 = m->f32(a + "time_maa_w2");
    const char* names[5] = {"w", "k", "v", "r", "g"};
    for (int j = 0; j < 5; ++j) {
      EXPECT_EQ(w.maa_w2[j].b, m->f32(a + "time_maa_" + names[j])) << j;
      for (int64_t l = 0; l < L; l += 5)
        for (int64_t n = 0; n < D; n += 11)
          ASSERT_EQ(w.maa_w2[j].W[n * L + l], w2[(j * L + l) * D + n]) << j;
    }
    const float* d2 = m->f32(a + "time_decay_w2");
    for (int64_t l = 0; l < Ld; l += 3)
      for (int64_t n = 0; n < D; n += 13) ASSERT_EQ(w.decay_w2.W[n * Ld + l], d2[l * D + n]);
    EXPECT_EQ(w.decay_w2.b, m->f32(a + "time_decay"));
  }
}

TEST(ModelWeights, MambaDerivesAAndHalvesOutProjOnlyWhenBidirectional) {
  for (const char* preset : {"tiny-mamba", "tiny-mamba-causal"}) {
    auto m = tiny(preset);
    const tmo::ModelConfig& c = m->config();
    const bool bi = c.direction == tmo::Direction::bi;
    const int64_t n = c.d_inner() * c.d_state;
    for (int i = 0; i < int(c.num_layers); ++i) {
      const auto& w = m->weights().denoiser.timotion[size_t(i)].mamba;
      const std::string q = blk(i) + "mixer.";
      for (int dir = 0; dir < (bi ? 2 : 1); ++dir) {
        const float* alog = m->f32(q + (dir ? "A_b_log" : "A_log"));
        for (int64_t j = 0; j < n; ++j) ASSERT_EQ(w.dir[dir].A[j], -std::exp(alog[j])) << preset;
        EXPECT_EQ(w.dir[dir].dt_proj.b, m->f32(q + (dir ? "dt_proj_b.bias" : "dt_proj.bias")));
        EXPECT_EQ(w.dir[dir].D, m->f32(q + (dir ? "D_b" : "D")));
      }
      if (!bi) {
        EXPECT_EQ(w.dir[1].A, nullptr) << preset;
      }
      const float* wo = m->f32(q + "out_proj.weight");
      if (!bi) {
        EXPECT_EQ(w.out_proj.W, wo) << preset;
        continue;
      }
      for (int64_t j = 0; j < c.width() * c.d_inner(); ++j)
        ASSERT_EQ(w.out_proj.W[j], 0.5f * wo[j]) << preset;
    }
  }
}

TEST(ModelWeights, LpaSlicesTheFusedLinearAndBlockZeroHasNoNorm1) {
  auto m = tiny("tiny-transformer");
  const tmo::ModelConfig& c = m->config();
  ASSERT_TRUE(c.lpa);
  const int64_t C = c.latent_dim;
  for (int i = 0; i < int(c.num_layers); ++i) {
    const auto& w = m->weights().denoiser.timotion[size_t(i)];
    EXPECT_EQ(w.transformer.attention.in_proj.W,
              m->f32(blk(i) + "sa_block.attention.in_proj_weight"));
    EXPECT_EQ(w.ffn.linear2.b, m->f32(blk(i) + "ffn.linear2.bias"));
    const float* lw = m->f32(blk(i) + "linear.weight");  // (C, 2C) = [global | local]
    for (int64_t r = 0; r < C; ++r)
      for (int64_t k = 0; k < C; ++k) {
        ASSERT_EQ(w.lpa.global.W[r * C + k], lw[r * 2 * C + k]);
        ASSERT_EQ(w.lpa.local.W[r * C + k], lw[r * 2 * C + C + k]);
      }
    EXPECT_EQ(w.lpa.global.b, m->f32(blk(i) + "linear.bias"));
    EXPECT_EQ(w.lpa.local.b, nullptr);
    EXPECT_EQ(w.lpa.norm1.W == nullptr, i == 0) << i;
    EXPECT_EQ(w.lpa.conv1.w, m->f32(blk(i) + "conv.blocks.0.conv1.weight"));
  }
  // The text tower: one struct per CLIP block and per condition-encoder layer.
  const tmo::TextEncoderW& t = m->weights().text;
  ASSERT_EQ(int64_t(t.clip.size()), c.clip_layers);
  ASSERT_EQ(int64_t(t.encoder.size()), c.text_enc_layers);
  if (c.clip_layers > 0) {
    EXPECT_EQ(t.clip.back().c_proj.W,
              m->f32("clip_transformer.resblocks." + std::to_string(c.clip_layers - 1) +
                     ".mlp.c_proj.weight"));
  }
  EXPECT_EQ(t.encoder[0].norm2.w, m->f32("clipTransEncoder.layers.0.norm2.weight"));
}

TEST(ModelWeights, InterGenAndEvaluatorBlocks) {
  auto m = tiny("tiny-intergen");
  const auto& ig = m->weights().denoiser.intergen;
  ASSERT_EQ(int64_t(ig.size()), m->config().num_layers);
  EXPECT_TRUE(m->weights().denoiser.timotion.empty());
  EXPECT_EQ(ig[1].xf_norm.W, m->f32(blk(1) + "ca_block.xf_norm.emb_layers.1.weight"));
  EXPECT_EQ(ig[1].ca.out_proj.b, m->f32(blk(1) + "ca_block.attention.out_proj.bias"));
  auto e = tiny("tiny-evaluator");
  const tmo::EvaluatorW& w = e->weights().evaluator;
  const int64_t C = e->config().latent_dim, F = tmo::kEvalMotionFeatures, cols = 2 * F + 2;
  const float* we = e->f32("motion_encoder.embed_motion.weight");
  const float* be = e->f32("motion_encoder.embed_motion.bias");
  const float* qt = e->f32("motion_encoder.query_token");
  for (int64_t o = 0; o < C; ++o) {
    for (int64_t j = 0; j < 2 * F; ++j) ASSERT_EQ(w.motion_in[o * cols + j], we[o * 2 * F + j]);
    ASSERT_EQ(w.motion_in[o * cols + 2 * F], be[o]);
    ASSERT_EQ(w.motion_in[o * cols + 2 * F + 1], qt[o]);
  }
  ASSERT_EQ(int64_t(w.text_layers.size()), e->config().text_enc_layers);
  EXPECT_EQ(w.text_out.W, e->f32("out.weight"));
  EXPECT_EQ(w.latent_scale, e->f32("latent_scale"));
}

}  // namespace
