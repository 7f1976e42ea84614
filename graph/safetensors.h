// safetensors files: an 8-byte little-endian header length N, N bytes of JSON
// {"name": {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}, ...,
//  "__metadata__": {"key": "value", ...}}, then the data section; offsets are relative to it.
// The reader validates everything before anything is used (see parse()); it accepts gaps between
// tensors but never overlaps. The writer pads the header with spaces so that the data section
// starts 8-byte aligned, and packs the tensors back to back with no gaps (the reference
// validator's rule), ordered by dtype size descending, then name: each tensor is aligned to its
// dtype size. Files are written atomically (temporary file + rename) by write_file_atomic.
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "kernels/error.h"

namespace tmo::st {

enum class DType { F32, BF16, F16, U8, I32, I64 };
size_t dtype_size(DType d);
const char* dtype_name(DType d);  // "F32", ...
// false if `s` is not one of the six names above.
bool dtype_from_name(const std::string& s, DType* out);

struct TensorInfo {
  std::string name;
  DType dtype = DType::F32;
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // byte range relative to the data section
  uint64_t numel() const;       // product of shape (validated not to overflow)
};

struct Header {
  std::vector<TensorInfo> tensors;  // sorted by name
  std::map<std::string, std::string> metadata;
  uint64_t data_offset = 0;  // where the data section starts in the buffer (8 + N)
  uint64_t data_size = 0;    // bytes from data_offset to the end of the buffer
  const TensorInfo* find(const std::string& name) const;
};

// Validates and parses a whole file image. Throws tmo::Error "<name>: ..." on any defect:
// header length past the end, JSON malformed or nested deeper than 8, an entry that is not
// {dtype, shape, data_offsets}, an unknown dtype, a negative or non-integer dimension, a byte
// range outside the data section or overlapping another one, a byte size that is not
// numel x dtype size (all arithmetic overflow-checked). Never reads outside [data, data+size).
Header parse(const uint8_t* data, size_t size, const std::string& name);

// A validated file image: a read-only mmap of a file, or an owned buffer.
class File {
 public:
  static std::unique_ptr<File> open(const std::string& path);  // mmap, read-only
  static std::unique_ptr<File> from_memory(std::vector<uint8_t> bytes, const std::string& name);
  ~File();
  File(const File&) = delete;
  File& operator=(const File&) = delete;

  const Header& header() const { return header_; }
  const std::string& name() const { return name_; }
  size_t size() const { return size_; }
  // The bytes of a tensor of this file's header.
  const uint8_t* bytes(const TensorInfo& t) const { return base_ + header_.data_offset + t.begin; }

 private:
  File() = default;
  std::string name_;
  const uint8_t* base_ = nullptr;
  size_t size_ = 0;
  void* map_ = nullptr;  // non-null when mmapped
  std::vector<uint8_t> owned_;
  Header header_;
};

// Writing: describe the tensors, get a zero-filled file image with the header written, fill
// each tensor's bytes at image.data() + offsets[i], then write_file_atomic it.
struct TensorDecl {
  std::string name;
  DType dtype = DType::F32;
  std::vector<int64_t> shape;
};
struct Image {
  std::vector<uint8_t> bytes;
  std::vector<size_t> offsets;  // absolute offset of each declared tensor in `bytes`
};
// Data are ordered by dtype size descending (I64; F32, I32; BF16, F16; U8), then by name, and
// packed without gaps from offset 0; offsets[i] still belongs to tensors[i].
Image layout(const std::vector<TensorDecl>& tensors,
             const std::map<std::string, std::string>& metadata);

}  // namespace tmo::st
