// Python's html.unescape (Lib/html/__init__.py), on code points:
//   charref = &( #[0-9]+;? | #[xX][0-9a-fA-F]+;? | [^\t\n\f <&#;]{1,32};? )
// matched left to right without overlap; each match is replaced by
//   numeric n:  _invalid_charrefs[n] if listed; U+FFFD if n is a surrogate or > U+10FFFF;
//               nothing if n is in _invalid_codepoints; else chr(n);
//   named s:    html5[s] if s is a name; else html5[s[:x]] + s[x:] for the longest prefix
//               s[:x] (x >= 2) that is a name; else unchanged.
#include <algorithm>
#include <cstring>

#include "models/text_clean.h"

namespace tmo::text {

namespace {

struct HtmlEntity {
  const char* name;
  char32_t cp[2];
};
struct CharrefRemap {
  char32_t num, cp;
};
#include "models/html_entities.inc"

// The entity named by s (ASCII; code points >= 0x80 never name one), or nullptr.
const HtmlEntity* find_entity(const char32_t* s, size_t n) {
  char name[40];
  if (n >= sizeof name) return nullptr;
  for (size_t i = 0; i < n; ++i) {
    if (s[i] >= 0x80) return nullptr;
    name[i] = static_cast<char>(s[i]);
  }
  name[n] = 0;
  auto end = std::end(kHtmlEntities);
  auto it = std::lower_bound(
      std::begin(kHtmlEntities), end, name,
      [](const HtmlEntity& e, const char* k) { return std::strcmp(e.name, k) < 0; });
  return it != end && std::strcmp(it->name, name) == 0 ? &*it : nullptr;
}

void append_entity(std::u32string& out, const HtmlEntity& e) {
  out.push_back(e.cp[0]);
  if (e.cp[1]) out.push_back(e.cp[1]);
}

int hex_value(char32_t c) {
  if (c >= '0' && c <= '9') return static_cast<int>(c - '0');
  if (c >= 'a' && c <= 'f') return static_cast<int>(c - 'a' + 10);
  if (c >= 'A' && c <= 'F') return static_cast<int>(c - 'A' + 10);
  return -1;
}

void append_numeric(std::u32string& out, uint32_t num) {
  for (const auto& r : kInvalidCharrefs)
    if (r.num == num) return out.push_back(r.cp);
  if ((num >= 0xD800 && num <= 0xDFFF) || num > 0x10FFFF) return out.push_back(0xFFFD);
  if (std::binary_search(std::begin(kInvalidCodepoints), std::end(kInvalidCodepoints), num)) return;
  out.push_back(num);
}

bool name_char(char32_t c) {
  return c != '\t' && c != '\n' && c != '\f' && c != ' ' && c != '<' && c != '&' && c != '#' &&
         c != ';';
}

}  // namespace

std::u32string html_unescape(const std::u32string& s) {
  if (s.find(U'&') == std::u32string::npos) return s;
  std::u32string out;
  out.reserve(s.size());
  const size_t n = s.size();
  size_t i = 0;
  while (i < n) {
    if (s[i] != '&' || i + 1 >= n) {
      out.push_back(s[i++]);
      continue;
    }
    size_t j = i + 1;
    if (s[j] == '#') {
      // numeric: the value saturates past U+10FFFF (it only matters that it is too large)
      const bool hex = j + 1 < n && (s[j + 1] == 'x' || s[j + 1] == 'X');
      const int base = hex ? 16 : 10;
      size_t k = j + (hex ? 2 : 1), d = k;
      uint32_t num = 0;
      while (d < n) {
        int v = hex ? hex_value(s[d]) : (s[d] >= '0' && s[d] <= '9' ? int(s[d] - '0') : -1);
        if (v < 0) break;
        num = std::min<uint32_t>(num * base + v, 0x110000);
        ++d;
      }
      if (d == k) {  // "&#" without digits matches nothing: keep the '&'
        out.push_back(s[i++]);
        continue;
      }
      append_numeric(out, num);
      i = d < n && s[d] == ';' ? d + 1 : d;
      continue;
    }
    // named: up to 32 name characters, then an optional ';'
    size_t e = j;
    while (e < n && e - j < 32 && name_char(s[e])) ++e;
    if (e == j) {
      out.push_back(s[i++]);
      continue;
    }
    if (e < n && s[e] == ';') ++e;
    const char32_t* ref = s.data() + j;
    const size_t len = e - j;
    if (const HtmlEntity* ent = find_entity(ref, len)) {
      append_entity(out, *ent);
    } else {
      size_t x = len - 1;
      const HtmlEntity* pre = nullptr;
      for (; x > 1; --x)
        if ((pre = find_entity(ref, x))) break;
      if (pre) {
        append_entity(out, *pre);
        out.append(ref + x, len - x);
      } else {
        out.push_back('&');
        out.append(ref, len);
      }
    }
    i = e;
  }
  return out;
}

std::string html_unescape(const std::string& utf8) {
  return encode_utf8(html_unescape(decode_utf8(utf8)));
}

}  // namespace tmo::text
