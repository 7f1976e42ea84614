// The text cleaning of CLIP's SimpleTokenizer, on Unicode code points, with Python's semantics:
// strict UTF-8 decoding, html.unescape, str.strip, regex `\s+` -> ' ', str.lower. ftfy.fix_text
// (the first step of CLIP's basic_clean) is NOT applied: it has no specification short of its
// own source. Plain text is unchanged by it; it would differ on mojibake, curly quotes
// (U+2018/U+2019/U+201C/U+201D -> ASCII), ligatures, full-width forms and non-NFC input.
#pragma once
#include <string>

namespace tmo::text {

// Strict UTF-8 (as Python's decoder: no overlongs, surrogates or code points past U+10FFFF).
// Throws tmo::Error "text is not valid UTF-8 (byte 0xff at offset 3)" naming the first byte of
// the first invalid sequence.
std::u32string decode_utf8(const std::string& s);
std::string encode_utf8(const std::u32string& s);
void append_utf8(std::string& out, char32_t c);

// Python's html.unescape: named references (HTML5, the legacy ones also without ';', longest
// prefix match), decimal/hex numeric references with the spec's replacements.
std::u32string html_unescape(const std::u32string& s);
std::string html_unescape(const std::string& utf8);

bool is_py_space(char32_t c);     // Python str.isspace (what str.strip removes)
bool is_white_space(char32_t c);  // Unicode White_Space: `\s` of the `regex` module CLIP uses
bool is_letter(char32_t c);       // \p{L}: Lu Ll Lt Lm Lo
bool is_number(char32_t c);       // \p{N}: Nd Nl No

// Python str.strip(): removes is_py_space at both ends.
std::u32string py_strip(const std::u32string& s);
// Python str.lower(): full lowercase (U+0130 -> "i\u0307") with the Final_Sigma rule.
std::u32string py_lower(const std::u32string& s);

// CLIP's cleaning: whitespace_clean(basic_clean(text)).lower() minus ftfy, i.e.
// unescape(unescape(.)), strip, `\s+` -> ' ', strip, lower.
std::u32string clip_clean(const std::u32string& s);

}  // namespace tmo::text
