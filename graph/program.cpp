// Program: a compiled Graph. Compile = fusion passes, each node's kernel objects created
// through the op table (graph/ops.cpp), memory planned into one arena. run() walks the node
// list through the same table; it allocates nothing.
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <sstream>

#include "graph/graph.h"
#include "graph/ops_impl.h"
#include "kernels/error.h"

namespace tmo::g {

namespace {

bool fusable_act(k::Act a) { return a != k::Act::none; }

}  // namespace

// Compiled at the graph's maximum frame count: kernels are created for the largest sizes
// (they accept fewer rows / a shorter T at run time) and the plan holds every tensor at its
// largest.
Program::Program(std::shared_ptr<const Graph> graph, const CompileOptions& opt)
    : g_(std::make_shared<Graph>(*graph)), opt_(opt), frames_(graph->max_frames()) {
  if (opt_.fuse) fuse();
  // kernel objects, created once
  kerns_.resize(g_->nodes_.size());
  for (size_t i = 0; i < g_->nodes_.size(); ++i) {
    kerns_[i] = std::make_unique<NodeKernels>();
    Node& n = g_->nodes_[i];
    if (n.dead) continue;
    const OpInfo& info = op_info(n.op());
    info.compile(*g_, opt_, n, *kerns_[i]);
    kerns_[i]->flops = info.flops(*g_, n, frames_);
    if (opt_.progress && !opt_.progress(int64_t(i + 1), int64_t(g_->nodes_.size())))
      throw Cancelled();
  }
  if (opt_.fuse && opt_.bf16_handoff) handoff_bf16();
  plan();
  ints_.resize(8);
  for (auto& v : ints_) v.reserve(4096);
  reset_stats();
}

Program::~Program() = default;

void Program::set_frames(int64_t frames) {
  const int64_t max = g_->max_frames();
  if (max < 1) throw Error("graph: set_frames on a graph built without max_frames");
  if (frames < 1 || frames > max)
    throw Error("graph: frames must be 1 to " + std::to_string(max) + " (compiled maximum)");
  frames_ = frames;
  for (Tensor& t : g_->tensors_) {
    t.rows = t.sym_rows.at(frames);
    t.row_off = t.sym_row_off.at(frames);
  }
  for (size_t i = 0; i < g_->nodes_.size(); ++i) {
    const Node& n = g_->nodes_[i];
    kerns_[i]->flops = n.dead ? 0 : op_info(n.op()).flops(*g_, n, frames);
    stats_[i].flops = kerns_[i]->flops;
  }
}

void Program::reset_stats() {
  stats_.assign(g_->nodes_.size(), NodeStat{});
  for (size_t i = 0; i < g_->nodes_.size(); ++i) {
    stats_[i].name = g_->nodes_[i].name;
    stats_[i].op = g_->nodes_[i].op();
    stats_[i].flops = kerns_.empty() ? 0 : kerns_[i]->flops;
  }
}

size_t Program::live_nodes() const {
  size_t n = 0;
  for (auto& nd : g_->nodes_) n += !nd.dead;
  return n;
}

size_t Program::kernel_buffer_bytes() const {
  size_t n = 0;
  for (const auto& kn : kerns_) {
    if (kn->mm) n += kn->mm->scratch_bytes();
    if (kn->conv) n += kn->conv->buffer_bytes();
  }
  return n;
}

size_t Program::bf16_handoffs() const {
  size_t n = 0;
  for (const auto& kn : kerns_) n += kn->in_bf16;
  return n;
}

std::string Program::matmul_kernel() const {
  for (const auto& kn : kerns_) {
    if (kn->mm) return kn->mm->impl_name();
    if (kn->dm) return std::string("oneDNN ") + kn->dm->impl_name();
  }
  return "";
}

double Program::flops_per_run() const {
  double f = 0;
  for (size_t i = 0; i < kerns_.size(); ++i)
    if (!g_->nodes_[i].dead) f += kerns_[i]->flops;
  return f;
}

// ---------------------------------------------------------------- fusion
// Pass 1: matmul -> add_row (bias) -> act -> add (residual) becomes one matmul with a fused
//         epilogue, when each intermediate has one consumer and is not an output.
// Pass 2: layernorm (no affine) -> modulate -> act(silu) becomes adaln, and a zero_padded of
//         its output becomes part of it (the padded rows zeroed in place after).
// Pass 3: split_sum -> interleave (one TIMotion block's output to the next one's input)
//         becomes split_sum_interleave, X' = interleave(split_sum(X)) in one pass; a' and b'
//         are no longer stored: every other view of them becomes a view of X' with twice its
//         row stride (a'[j] = X'[2j, :C], b'[j] = X'[2j, C:]).
void Program::fuse() {
  auto& nodes = g_->nodes_;
  auto& ts = g_->tensors_;
  std::vector<int> producer(ts.size(), -1);
  std::vector<int> consumers(ts.size(), 0);
  std::vector<int> only_consumer(ts.size(), -1);
  auto root = [&](TId t) { return ts[t].kind == Kind::view ? ts[t].base : t; };
  auto recount = [&] {
    std::fill(producer.begin(), producer.end(), -1);
    std::fill(consumers.begin(), consumers.end(), 0);
    for (size_t i = 0; i < nodes.size(); ++i) {
      if (nodes[i].dead) continue;
      producer[nodes[i].out] = int(i);
      for (TId t : nodes[i].in) {
        ++consumers[root(t)];
        if (root(t) != t) ++consumers[t];
        only_consumer[root(t)] = int(i);
        only_consumer[t] = int(i);
      }
    }
  };
  producer.resize(ts.size());
  consumers.resize(ts.size());
  only_consumer.resize(ts.size());
  recount();
  // a tensor may be folded away if exactly one node reads it (directly, not through a view)
  auto single_use = [&](TId t) { return !ts[t].is_output && consumers[t] == 1; };
  for (size_t i = 0; i < nodes.size(); ++i) {
    Node& m = nodes[i];
    if (m.dead || m.op() != Op::matmul) continue;
    MatmulP& mp = m.as<MatmulP>();
    for (;;) {
      TId y = m.out;
      if (!single_use(y)) break;
      int ci = only_consumer[y];
      Node& c = nodes[ci];
      if (c.in.empty() || c.in[0] != y) {
        if (!(c.op() == Op::add && c.in.size() == 2 && c.in[1] == y)) break;
      }
      if (c.op() == Op::add_row && !mp.bias && mp.act == k::Act::none && mp.residual < 0) {
        mp.bias = c.as<AddRowP>().v;
      } else if (c.op() == Op::act && fusable_act(c.as<ActP>().act) && mp.act == k::Act::none &&
                 mp.residual < 0) {
        mp.act = c.as<ActP>().act;
      } else if (c.op() == Op::add && c.as<AddP>().alpha == 1 && c.as<AddP>().beta == 1 &&
                 mp.residual < 0) {
        TId r = c.in[0] == y ? c.in[1] : c.in[0];
        if (r == y) break;
        int pr = producer[root(r)];
        if (pr >= int(i)) break;  // residual not computed yet at the matmul
        mp.residual = r;
        m.in.push_back(r);
      } else {
        break;
      }
      m.out = c.out;
      c.dead = true;
      recount();
    }
  }
  for (size_t i = 0; i < nodes.size(); ++i) {
    Node& ln = nodes[i];
    if (ln.dead || ln.op() != Op::layernorm) continue;
    const LayerNormP lp = ln.as<LayerNormP>();
    if (lp.gamma || lp.beta || !single_use(ln.out)) continue;
    Node& md = nodes[only_consumer[ln.out]];
    if (md.op() != Op::modulate || md.in[0] != ln.out) continue;
    const ModulateP& mp = md.as<ModulateP>();
    AdaLnP ap;
    ap.rows_per_item = mp.rows_per_item;
    ap.eps = lp.eps;
    ap.repeat = mp.repeat;
    ln.p = ap;
    ln.in.push_back(md.in[1]);
    ln.out = md.out;
    md.dead = true;
    recount();
    if (single_use(ln.out)) {
      Node& a = nodes[only_consumer[ln.out]];
      if (a.op() == Op::act && a.as<ActP>().act == k::Act::silu && a.in[0] == ln.out) {
        ln.as<AdaLnP>().silu = true;
        ln.out = a.out;
        a.dead = true;
        recount();
      }
    }
    if (single_use(ln.out)) {
      Node& z = nodes[only_consumer[ln.out]];
      if (z.op() == Op::zero_padded && z.in.size() == 1 && z.in[0] == ln.out &&
          ts[ln.out].ld == ts[z.out].ld) {
        AdaLnP& ap = ln.as<AdaLnP>();
        ap.zero_padded = true;
        ap.pad = z.as<ZeroPaddedP>();
        ln.out = z.out;
        z.dead = true;
        recount();
      }
    }
  }
  fuse_split_interleave();
}

// After the kernels exist: a product (a matmul, a Kw = 1 conv1d) that converts its input X
// to bf16 gets X in bf16 from X's producer instead, when X is a whole tensor (no view), not
// an output, read by that product alone (not also as its residual), and produced by
//   - a product whose kernel writes bf16 (Matmul::bf16_output): its epilogue rounds to bf16;
//   - an adaln without zeroing, C <= k::kAdaLnBf16MaxC: each row is rounded from a buffer on
//     the stack;
//   - an attention whose kernel writes bf16 (k::attention_bf16_output: AVX512-BF16's, dh a
//     multiple of 16).
// Each rounds as the conversion does (the same bits), and X's f32 values are never stored.
void Program::handoff_bf16() {
  auto& nodes = g_->nodes_;
  const auto& ts = g_->tensors_;
  std::vector<int> producer(ts.size(), -1), reads(ts.size(), 0);
  for (size_t i = 0; i < nodes.size(); ++i) {
    if (nodes[i].dead) continue;
    producer[nodes[i].out] = int(i);
    for (TId t : nodes[i].in) {
      ++reads[t];
      if (ts[t].kind == Kind::view) ++reads[ts[t].base];
    }
  }
  // the product a node runs: a matmul's, a pointwise (Kw = 1) conv1d's
  auto product = [&](size_t i) -> const k::Matmul* {
    const Node& n = nodes[i];
    if (n.dead) return nullptr;
    if (n.op() == Op::matmul) return kerns_[i]->mm.get();
    if (n.op() == Op::conv1d && kerns_[i]->conv) return kerns_[i]->conv->pointwise();
    return nullptr;
  };
  for (size_t i = 0; i < nodes.size(); ++i) {
    const Node& c = nodes[i];
    NodeKernels& kc = *kerns_[i];
    const k::Matmul* cm = product(i);
    if (!cm || !cm->bf16_input(nullptr)) continue;
    const TId x = c.in[0];
    if (ts[x].kind == Kind::view || ts[x].is_output || reads[x] != 1 || producer[x] < 0) continue;
    const Node& p = nodes[producer[x]];
    NodeKernels& kp = *kerns_[producer[x]];
    bool ok = false;
    if (const k::Matmul* pm = product(size_t(producer[x])))
      ok = pm->bf16_output();
    else if (p.op() == Op::adaln)
      ok = !p.as<AdaLnP>().zero_padded && k::adaln_bf16_supported(ts[x].cols);
    else if (p.op() == Op::attention) {
      k::AttnDesc d = p.as<AttentionP>().d;
      d.bf16 = true;  // bf16 precision (the consumer takes bf16)
      ok = k::attention_bf16_output(d);
    }
    if (!ok) continue;
    kp.out_bf16 = cm->bf16_input(&kp.out_bf16_ld);
    kc.in_bf16 = true;
  }
}

void Program::fuse_split_interleave() {
  auto& nodes = g_->nodes_;
  auto& ts = g_->tensors_;
  // sizes are Dims (affine in T): a condition that holds at T = 1 and at the maximum holds
  // at every T in between
  const int64_t T1 = 1, T2 = std::max<int64_t>(1, g_->max_frames());
  auto le = [&](Dim a, Dim b) { return a.at(T1) <= b.at(T1) && a.at(T2) <= b.at(T2); };
  std::vector<int> producer(ts.size(), -1);
  for (size_t i = 0; i < nodes.size(); ++i)
    if (!nodes[i].dead) producer[nodes[i].out] = int(i);
  for (size_t ii = 0; ii < nodes.size(); ++ii) {
    Node& I = nodes[ii];
    if (I.dead || I.op() != Op::interleave) continue;
    const InterleaveP ip = I.as<InterleaveP>();
    const Tensor &va = ts[I.in[0]], &vb = ts[I.in[1]];
    if (va.kind != Kind::view || vb.kind != Kind::view || va.base != vb.base) continue;
    const TId ab = va.base;
    const int si = producer[ab];
    if (si < 0 || nodes[si].op() != Op::split_sum || ts[ab].is_output) continue;
    const SplitSumP& S = nodes[si].as<SplitSumP>();
    const int64_t C = S.C;
    const Dim BT = S.items * S.T;
    if (S.items != ip.items || S.T != ip.T || S.C != ip.C) continue;
    if (va.sym_row_off != Dim(0) || vb.sym_row_off != BT || va.col_off || vb.col_off ||
        va.cols != C)
      continue;
    // every reader of a', b' must read through a view that lies in one half, after I
    bool ok = true;
    std::vector<TId> views;
    for (size_t t = 0; t < ts.size() && ok; ++t)
      if (ts[t].kind == Kind::view && ts[t].base == ab) {
        const Tensor& v = ts[t];
        ok = le(v.sym_row_off + v.sym_rows, BT) || le(BT, v.sym_row_off);
        views.push_back(TId(t));
      }
    for (size_t j = 0; j < nodes.size() && ok; ++j) {
      if (nodes[j].dead || j == ii) continue;
      for (TId t : nodes[j].in) {
        if (t == ab) ok = false;  // read directly
        if (ts[t].kind == Kind::view && ts[t].base == ab && j < ii) ok = false;
      }
    }
    if (!ok) continue;
    const TId X = nodes[si].in[0], Y = I.out;
    for (TId t : views) {
      Tensor& v = ts[t];
      const bool in_b = le(BT, v.sym_row_off);
      v.base = Y;
      v.ld = 2 * ts[Y].ld;
      if (in_b) v.sym_row_off = v.sym_row_off - BT;  // in rows of the view (2 rows of Y each)
      v.row_off = v.sym_row_off.at(T2);
      v.col_off += in_b ? C : 0;
    }
    nodes[si].dead = true;
    I.p = SplitSumInterleaveP{{ip.items, ip.T, ip.C}};
    I.in = {X};
  }
}

// ---------------------------------------------------------------- memory planning
// Lifetimes from the schedule (first write .. last read; inputs from the start, outputs to
// the end), then greedy placement, largest first, at the lowest offset that overlaps no
// placed tensor whose lifetime intersects. Offsets are 64-byte aligned.
void Program::plan() {
  auto& ts = g_->tensors_;
  auto& nodes = g_->nodes_;
  int end = int(nodes.size());
  auto root = [&](TId t) { return ts[t].kind == Kind::view ? ts[t].base : t; };
  for (auto& t : ts) t.first = t.last = -1, t.offset = -1;
  auto touch = [&](TId t, int i) {
    Tensor& r = ts[root(t)];
    if (r.kind == Kind::weight) return;
    if (r.first < 0 || i < r.first) r.first = i;
    if (i > r.last) r.last = i;
  };
  for (int i = 0; i < end; ++i) {
    const Node& n = nodes[i];
    if (n.dead) continue;
    touch(n.out, i);
    for (TId t : n.in) touch(t, i);
    if (n.scratch >= 0) touch(n.scratch, i);
  }
  std::vector<TId> order;
  for (TId t = 0; t < TId(ts.size()); ++t) {
    Tensor& r = ts[t];
    if (r.kind != Kind::arena && r.kind != Kind::input) continue;
    if (r.kind == Kind::input) r.first = 0;
    if (r.kind == Kind::input || r.is_output) r.last = end;
    if (r.first < 0) continue;  // unused (e.g. removed by fusion)
    if (r.last < r.first) r.last = r.first;
    order.push_back(t);
  }
  auto size_of = [&](TId t) { return (ts[t].rows * ts[t].ld + 15) / 16 * 16; };
  std::stable_sort(order.begin(), order.end(),
                   [&](TId a, TId b) { return size_of(a) > size_of(b); });
  std::vector<TId> placed;
  naive_floats_ = 0;
  arena_floats_ = 0;
  for (TId t : order) {
    int64_t sz = size_of(t);
    naive_floats_ += sz;
    // candidate offsets: 0 and the end of every conflicting placed tensor
    std::vector<std::pair<int64_t, int64_t>> busy;
    for (TId p : placed)
      if (!(ts[p].last < ts[t].first || ts[t].last < ts[p].first))
        busy.push_back({ts[p].offset, ts[p].offset + size_of(p)});
    std::sort(busy.begin(), busy.end());
    int64_t off = 0;
    for (auto& [b, e] : busy) {
      if (off + sz <= b) break;
      off = std::max(off, e);
    }
    ts[t].offset = off;
    arena_floats_ = std::max<size_t>(arena_floats_, size_t(off + sz));
    placed.push_back(t);
  }
  arena_storage_.resize(arena_floats_ + 16);
  arena_ = arena_storage_.data();
}

std::string Program::check_plan(int64_t frames) const {
  const auto& ts = g_->tensors_;
  const int64_t max = g_->max_frames();
  if (max > 0 && (frames < 1 || frames > max))
    return "frames " + std::to_string(frames) + " outside 1.." + std::to_string(max);
  // storage a tensor occupies at `frames`: compact rows (item b from row b * frames)
  auto floats = [&](const Tensor& t) { return t.sym_rows.at(frames) * t.ld; };
  for (size_t a = 0; a < ts.size(); ++a) {
    const Tensor& v = ts[a];
    if (v.kind != Kind::view || v.base < 0) continue;
    const Tensor& r = ts[size_t(v.base)];
    int64_t off = v.sym_row_off.at(frames), rows = v.sym_rows.at(frames);
    bool outside = off < 0 || off + rows > r.sym_rows.at(frames) || v.col_off + v.cols > r.cols;
    if (v.ld != r.ld)  // a strided view (fusion pass 3): check in floats
      outside = off < 0 || v.col_off + v.cols > v.ld ||
                (rows > 0 && (off + rows - 1) * v.ld + v.col_off + v.cols > floats(r));
    if (outside) return v.name + " is outside " + r.name;
  }
  for (size_t a = 0; a < ts.size(); ++a) {
    if (ts[a].offset < 0 || ts[a].kind == Kind::view || ts[a].kind == Kind::weight) continue;
    int64_t ea = ts[a].offset + floats(ts[a]);
    if (size_t(ea) > arena_floats_) return ts[a].name + " extends past the arena";
    for (size_t b = a + 1; b < ts.size(); ++b) {
      if (ts[b].offset < 0 || ts[b].kind == Kind::view || ts[b].kind == Kind::weight) continue;
      bool live_overlap = !(ts[a].last < ts[b].first || ts[b].last < ts[a].first);
      int64_t eb = ts[b].offset + floats(ts[b]);
      bool mem_overlap = ts[a].offset < eb && ts[b].offset < ea;
      if (live_overlap && mem_overlap)
        return ts[a].name + " and " + ts[b].name + " are live together and overlap";
    }
  }
  return "";
}

float* Program::ptr(TId id) { return tensor_storage(g_->tensors_, arena_, id); }

float* Program::data(TId t) { return ptr(t); }

void Program::set_ints(IntSlot slot, const int32_t* v, size_t n) {
  auto& dst = ints_[size_t(slot)];
  dst.assign(v, v + n);
}

// ---------------------------------------------------------------- execution
void Program::run() {
  const auto& nodes = g_->nodes_;
  const Exec e{g_->tensors_, arena_, ints_, frames_, opt_.wtype == k::WType::bf16};
  for (size_t i = 0; i < nodes.size(); ++i) {
    const Node& n = nodes[i];
    if (n.dead) continue;
    auto t0 =
        opt_.profile ? std::chrono::steady_clock::now() : std::chrono::steady_clock::time_point{};
    op_info(n.op()).run(e, n, *kerns_[i]);
    if (opt_.profile) {
      stats_[i].seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      stats_[i].calls += 1;
    }
  }
}

std::string Program::dot() const {
  std::ostringstream o;
  o << "digraph timotion {\n  rankdir=TB; node [shape=box, fontname=monospace];\n";
  const auto& ts = g_->tensors_;
  auto root = [&](TId t) { return ts[t].kind == Kind::view ? ts[t].base : t; };
  std::vector<int> producer(ts.size(), -1);
  for (size_t i = 0; i < g_->nodes_.size(); ++i)
    if (!g_->nodes_[i].dead) producer[g_->nodes_[i].out] = int(i);
  for (size_t i = 0; i < g_->nodes_.size(); ++i) {
    const Node& n = g_->nodes_[i];
    if (n.dead) continue;
    const OpInfo& info = op_info(n.op());
    std::string detail = info.label(n);
    if (kerns_[i]->in_bf16) detail += (detail.empty() ? "" : " ") + std::string("X in bf16");
    if (kerns_[i]->out_bf16) detail += (detail.empty() ? "" : " ") + std::string("writes bf16");
    o << "  n" << i << " [label=\"" << info.name << "\\n"
      << n.name << "\\n"
      << (detail.empty() ? "" : detail + "\\n") << ts[n.out].rows << "x" << ts[n.out].cols
      << "\"];\n";
    for (TId t : n.in) {
      int p = producer[root(t)];
      if (p >= 0)
        o << "  n" << p << " -> n" << i << ";\n";
      else if (ts[root(t)].kind == Kind::input)
        o << "  in" << root(t) << " [label=\"" << ts[root(t)].name << "\", shape=ellipse];\n"
          << "  in" << root(t) << " -> n" << i << ";\n";
    }
  }
  o << "}\n";
  return o.str();
}

}  // namespace tmo::g
