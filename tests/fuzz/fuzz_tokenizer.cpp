// libFuzzer: arbitrary bytes as a prompt for models/tokenizer.h, with a byte-level Tokenizer("")
// and one with a small merges list: encode() and context(). Valid UTF-8 (strict: no overlong
// forms, surrogates or code points past U+10FFFF, as Python's decode) must tokenize; invalid
// UTF-8 must throw tmo::Error; nothing else may happen. The first byte picks the context length.
// Inputs starting with "M\n" are instead a merges list for the Tokenizer constructor.
#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "kernels/error.h"
#include "models/tokenizer.h"

namespace {

void require(bool ok) {
  if (!ok) std::abort();
}

// RFC 3629 well-formed UTF-8: a lead byte C2..DF, E0..EF or F0..F4 and its 1, 2 or 3
// continuation bytes 10xxxxxx; the code point not overlong, not a surrogate, <= U+10FFFF.
bool valid_utf8(const std::string& s) {
  for (size_t i = 0; i < s.size();) {
    const unsigned char c = s[i];
    int n;  // continuation bytes
    if (c < 0x80)
      n = 0;
    else if (c >= 0xC2 && c <= 0xDF)
      n = 1;
    else if (c >= 0xE0 && c <= 0xEF)
      n = 2;
    else if (c >= 0xF0 && c <= 0xF4)
      n = 3;
    else
      return false;
    if (s.size() - i < size_t(n) + 1) return false;
    uint32_t cp = n == 0 ? c : c & (0x3F >> n);
    for (int k = 1; k <= n; ++k) {
      const unsigned char d = s[i + k];
      if ((d & 0xC0) != 0x80) return false;
      cp = cp << 6 | (d & 0x3F);
    }
    if ((n == 2 && cp < 0x800) || (n == 3 && (cp < 0x10000 || cp > 0x10FFFF)) ||
        (cp >= 0xD800 && cp <= 0xDFFF))
      return false;
    i += size_t(n) + 1;
  }
  return true;
}

// The first CLIP merges (bpe_simple_vocab_16e6.txt lines 1..) and a few more, two of them on
// UTF-8 byte symbols (é = C3 A9 -> byte symbols "Ã" "©").
const char* kMerges =
    "i n\nt h\na n\nr e\na r\ne r\nth e</w>\nin g</w>\no u\no n\ns t\no r\ne n\no n</w>\na l\n"
    "a t\ne r</w>\nin g\na s\nw a\nl k</w>\nwa lk</w>\n\xc3\x83 \xc2\xa9\n\xc3\x83\xc2\xa9 s</w>";

void check(const tmo::Tokenizer& tok, const std::string& text, int ctx, bool valid) {
  std::vector<int32_t> ids;
  try {
    ids = tok.encode(text);
  } catch (const tmo::Error&) {
    require(!valid);
    return;
  }
  require(valid);
  for (int32_t id : ids) require(id >= 0 && id < tok.vocab_size());  // SOT/EOT text is allowed
  std::vector<int32_t> c = tok.context(text, ctx);
  require(c.size() == std::min(ids.size() + 2, size_t(ctx)));
  require(c.front() == (ctx == 1 ? tok.eot() : tok.sot()) && c.back() == tok.eot());
  for (size_t i = 1; i + 1 < c.size(); ++i) require(c[i] == ids[i - 1]);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const tmo::Tokenizer bytes("");
  static const tmo::Tokenizer small(kMerges);
  if (size == 0) return 0;
  std::string rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  if (size >= 2 && data[0] == 'M' && data[1] == '\n') {
    try {
      tmo::Tokenizer t(rest.substr(1));
      require(t.vocab_size() >= 514);
      check(t, "a person walks in a circle", 77, true);
    } catch (const tmo::Error&) {
    }
    return 0;
  }
  const int ctx = 1 + data[0] % 80;
  const bool valid = valid_utf8(rest);
  check(bytes, rest, ctx, valid);
  check(small, rest, ctx, valid);
  return 0;
}
