#include "models/text_clean.h"

#include <utf8proc.h>

#include <cstdio>

#include "kernels/error.h"

namespace tmo::text {

namespace {

[[noreturn]] void bad_utf8(const std::string& s, size_t at) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "text is not valid UTF-8 (byte 0x%02x at offset %zu)",
                static_cast<unsigned char>(s[at]), at);
  throw Error(buf);
}

utf8proc_category_t cat(char32_t c) { return utf8proc_category(static_cast<utf8proc_int32_t>(c)); }

// Unicode Case_Ignorable (DerivedCoreProperties): Mn Me Cf Lm Sk, plus Word_Break
// MidLetter / MidNumLet / Single_Quote.
bool case_ignorable(char32_t c) {
  switch (cat(c)) {
    case UTF8PROC_CATEGORY_MN:
    case UTF8PROC_CATEGORY_ME:
    case UTF8PROC_CATEGORY_CF:
    case UTF8PROC_CATEGORY_LM:
    case UTF8PROC_CATEGORY_SK:
      return true;
    default:
      break;
  }
  static const char32_t mid[] = {0x27,   0x2E,   0x3A,   0xB7,   0x387,  0x55F,
                                 0x5F4,  0x2018, 0x2019, 0x2024, 0x2027, 0xFE13,
                                 0xFE52, 0xFE55, 0xFF07, 0xFF0E, 0xFF1A};
  for (char32_t m : mid)
    if (c == m) return true;
  return false;
}

// Unicode Cased: Lu Ll Lt, anything with a case mapping, and the Other_Lowercase letters
// ª º (the other Other_Lowercase/Uppercase characters have mappings or are Lm/Mn, which the
// Final_Sigma scan skips as case-ignorable anyway).
bool cased(char32_t c) {
  auto g = cat(c);
  if (g == UTF8PROC_CATEGORY_LU || g == UTF8PROC_CATEGORY_LL || g == UTF8PROC_CATEGORY_LT)
    return true;
  auto i = static_cast<utf8proc_int32_t>(c);
  return utf8proc_tolower(i) != i || utf8proc_toupper(i) != i || c == 0xAA || c == 0xBA;
}

// Final_Sigma (as CPython's handle_capital_sigma): Σ at i lowercases to ς when
//   \p{Cased} \p{Case_Ignorable}* Σ  !( \p{Case_Ignorable}* \p{Cased} )
bool final_sigma(const std::u32string& s, size_t i) {
  size_t j = i;
  while (j > 0 && case_ignorable(s[j - 1])) --j;
  if (j == 0 || !cased(s[j - 1])) return false;
  size_t k = i + 1;
  while (k < s.size() && case_ignorable(s[k])) ++k;
  return k == s.size() || !cased(s[k]);
}

}  // namespace

// UTF-8 sequences accepted (Python's strict decoder, Unicode Table 3-7):
//   00..7F | C2..DF 80..BF | E0 A0..BF 80..BF | E1..EC,EE..EF (80..BF){2} | ED 80..9F 80..BF
//   | F0 90..BF (80..BF){2} | F1..F3 (80..BF){3} | F4 80..8F (80..BF){2}
std::u32string decode_utf8(const std::string& s) {
  std::u32string out;
  out.reserve(s.size());
  const size_t n = s.size();
  size_t i = 0;
  while (i < n) {
    const unsigned b0 = static_cast<unsigned char>(s[i]);
    if (b0 < 0x80) {
      out.push_back(b0);
      ++i;
      continue;
    }
    int len;
    unsigned lo = 0x80, hi = 0xBF;  // range of the second byte
    char32_t c;
    if (b0 >= 0xC2 && b0 <= 0xDF) {
      len = 2, c = b0 & 0x1F;
    } else if (b0 >= 0xE0 && b0 <= 0xEF) {
      len = 3, c = b0 & 0x0F;
      if (b0 == 0xE0) lo = 0xA0;
      if (b0 == 0xED) hi = 0x9F;
    } else if (b0 >= 0xF0 && b0 <= 0xF4) {
      len = 4, c = b0 & 0x07;
      if (b0 == 0xF0) lo = 0x90;
      if (b0 == 0xF4) hi = 0x8F;
    } else {
      bad_utf8(s, i);
    }
    if (i + len > n) bad_utf8(s, i);
    for (int k = 1; k < len; ++k) {
      const unsigned b = static_cast<unsigned char>(s[i + k]);
      if (b < (k == 1 ? lo : 0x80) || b > (k == 1 ? hi : 0xBF)) bad_utf8(s, i);
      c = (c << 6) | (b & 0x3F);
    }
    out.push_back(c);
    i += len;
  }
  return out;
}

void append_utf8(std::string& out, char32_t c) {
  utf8proc_uint8_t buf[4];
  auto n = utf8proc_encode_char(static_cast<utf8proc_int32_t>(c), buf);
  out.append(reinterpret_cast<const char*>(buf), static_cast<size_t>(n));
}

std::string encode_utf8(const std::u32string& s) {
  std::string out;
  out.reserve(s.size());
  for (char32_t c : s) append_utf8(out, c);
  return out;
}

// str.isspace: bidirectional class WS/B/S or category Zs; that is White_Space plus the
// information separators U+001C..U+001F.
bool is_py_space(char32_t c) { return (c >= 0x1C && c <= 0x1F) || is_white_space(c); }

// White_Space (PropList.txt): 0009..000D 0020 0085 00A0 1680 2000..200A 2028 2029 202F 205F 3000
bool is_white_space(char32_t c) {
  if (c <= 0x20) return c == 0x20 || (c >= 0x09 && c <= 0x0D);
  if (c < 0x85) return false;
  return c == 0x85 || c == 0xA0 || c == 0x1680 || (c >= 0x2000 && c <= 0x200A) || c == 0x2028 ||
         c == 0x2029 || c == 0x202F || c == 0x205F || c == 0x3000;
}

bool is_letter(char32_t c) {
  if (c < 0x80) return (c | 0x20) >= 'a' && (c | 0x20) <= 'z';
  auto g = cat(c);
  return g >= UTF8PROC_CATEGORY_LU && g <= UTF8PROC_CATEGORY_LO;
}

bool is_number(char32_t c) {
  if (c < 0x80) return c >= '0' && c <= '9';
  auto g = cat(c);
  return g >= UTF8PROC_CATEGORY_ND && g <= UTF8PROC_CATEGORY_NO;
}

std::u32string py_strip(const std::u32string& s) {
  size_t b = 0, e = s.size();
  while (b < e && is_py_space(s[b])) ++b;
  while (e > b && is_py_space(s[e - 1])) --e;
  return s.substr(b, e - b);
}

// lower(c) = the simple mapping of UnicodeData.txt, except SpecialCasing's unconditional
// U+0130 -> U+0069 U+0307 and the Final_Sigma context U+03A3 -> U+03C2.
std::u32string py_lower(const std::u32string& s) {
  std::u32string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    const char32_t c = s[i];
    if (c < 0x80) {
      out.push_back(c >= 'A' && c <= 'Z' ? c + 32 : c);
    } else if (c == 0x130) {
      out.push_back(0x69);
      out.push_back(0x307);
    } else if (c == 0x3A3) {
      out.push_back(final_sigma(s, i) ? 0x3C2 : 0x3C3);
    } else {
      out.push_back(static_cast<char32_t>(utf8proc_tolower(static_cast<utf8proc_int32_t>(c))));
    }
  }
  return out;
}

std::u32string clip_clean(const std::u32string& s) {
  // basic_clean: html.unescape(html.unescape(ftfy(text))).strip()   (ftfy skipped)
  std::u32string t = py_strip(html_unescape(html_unescape(s)));
  // whitespace_clean: regex.sub(r'\s+', ' ', text).strip()
  std::u32string w;
  w.reserve(t.size());
  for (size_t i = 0; i < t.size();) {
    if (!is_white_space(t[i])) {
      w.push_back(t[i++]);
      continue;
    }
    while (i < t.size() && is_white_space(t[i])) ++i;
    w.push_back(' ');
  }
  return py_lower(py_strip(w));
}

}  // namespace tmo::text
