// A thin layer over the HDF5 C API for the CriticDrive files (internal to engine/dataset): owned
// handles, typed attributes, and N-row datasets that are chunked, optionally deflate-compressed
// and extendible along their first axis (so a shard written at once and a dataset appended shard
// by shard use the same code). Every error is a Status "FILE: what: reason"; the HDF5 error stack
// is never printed.
//
// HDF5 (Debian's serial build) is not thread-safe: every call made through this layer must hold
// lock() (the readers do; the writers are used from one thread).
#pragma once
#include <hdf5.h>

#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::dataset::h5 {

// The process-wide HDF5 lock; also switches HDF5's automatic error printing off (first call).
std::recursive_mutex& lock();

// An owned hid_t, closed with the matching H5?close.
class Handle {
 public:
  enum Kind { File, Group, Dataset, Dataspace, Datatype, Attribute, Plist };
  Handle() = default;
  Handle(hid_t id, Kind kind) : id_(id), kind_(kind) {}
  ~Handle() { reset(); }
  Handle(Handle&& o) noexcept : id_(o.id_), kind_(o.kind_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept;
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  void reset();

 private:
  hid_t id_ = -1;
  Kind kind_ = File;
};

// Element types of the datasets: the native memory type and the little-endian file type.
template <class T> struct Type;
template <> struct Type<uint8_t> { static hid_t mem() { return H5T_NATIVE_UINT8; } static hid_t file() { return H5T_STD_U8LE; } static const char* name() { return "uint8"; } };
template <> struct Type<int32_t> { static hid_t mem() { return H5T_NATIVE_INT32; } static hid_t file() { return H5T_STD_I32LE; } static const char* name() { return "int32"; } };
template <> struct Type<int64_t> { static hid_t mem() { return H5T_NATIVE_INT64; } static hid_t file() { return H5T_STD_I64LE; } static const char* name() { return "int64"; } };
template <> struct Type<uint64_t> { static hid_t mem() { return H5T_NATIVE_UINT64; } static hid_t file() { return H5T_STD_U64LE; } static const char* name() { return "uint64"; } };
template <> struct Type<float> { static hid_t mem() { return H5T_NATIVE_FLOAT; } static hid_t file() { return H5T_IEEE_F32LE; } static const char* name() { return "float32"; } };
template <> struct Type<double> { static hid_t mem() { return H5T_NATIVE_DOUBLE; } static hid_t file() { return H5T_IEEE_F64LE; } static const char* name() { return "float64"; } };

// A variable-length UTF-8 string type (h5py reads it as str).
Handle string_type();

// ---------------------------------------------------------------- files and groups

// Creates (truncating) or opens a file; `path` names the file in every error.
Result<Handle> create_file(const std::string& path);
Result<Handle> open_file(const std::string& path);  // read-only
// Flushes the file's buffers to the OS (H5Fflush); the caller fsyncs.
Status flush(hid_t file, const std::string& path);
Result<Handle> create_group(hid_t loc, const std::string& name, const std::string& path);
Result<Handle> open_group(hid_t loc, const std::string& name, const std::string& path);
bool exists(hid_t loc, const std::string& name);

// ---------------------------------------------------------------- attributes (scalars)

Status set_attr(hid_t loc, const std::string& name, const std::string& value, const std::string& path);
Status set_attr(hid_t loc, const std::string& name, int64_t value, const std::string& path);
Status set_attr(hid_t loc, const std::string& name, uint64_t value, const std::string& path);
Status set_attr(hid_t loc, const std::string& name, double value, const std::string& path);
Result<std::string> attr_string(hid_t loc, const std::string& name, const std::string& path);
Result<int64_t> attr_int(hid_t loc, const std::string& name, const std::string& path);
Result<uint64_t> attr_uint(hid_t loc, const std::string& name, const std::string& path);
Result<double> attr_double(hid_t loc, const std::string& name, const std::string& path);

// ---------------------------------------------------------------- N-row datasets

// Shape of one row (the dims after the first); {} for a column of scalars.
using Shape = std::vector<hsize_t>;

struct Layout {
  hsize_t chunk_rows = 0;  // 0: about 64 KiB per chunk
  int deflate = 4;         // 0: no compression
};

// Creates `name` with 0 rows (extendible), element type T.
template <class T>
Status create(hid_t loc, const std::string& name, const Shape& row, const Layout& layout, const std::string& path);
Status create_strings(hid_t loc, const std::string& name, const Layout& layout, const std::string& path);
// Appends `rows` rows (row-major data, rows x prod(row) elements).
template <class T>
Status append(hid_t loc, const std::string& name, const T* data, hsize_t rows, const std::string& path);
Status append_strings(hid_t loc, const std::string& name, const std::vector<std::string>& values, const std::string& path);
// Create + append in one (a whole column).
template <class T>
Status write(hid_t loc, const std::string& name, const Shape& row, const std::vector<T>& data, const Layout& layout,
             const std::string& path) {
  if (Status st = create<T>(loc, name, row, layout, path); !st) return st;
  hsize_t per = 1;
  for (hsize_t d : row) per *= d;
  return append<T>(loc, name, data.data(), per ? data.size() / per : 0, path);
}
Status write_strings(hid_t loc, const std::string& name, const std::vector<std::string>& values, const Layout& layout,
                     const std::string& path);

// An open dataset for reading: its element class is checked against T and its row shape against
// `row` (a mismatch is "PATH: NAME: shape [..] (expected [N, ..])").
struct Column {
  Handle ds;
  hsize_t rows = 0;
  Shape row;
  std::string name;
};
template <class T>
Result<Column> open_column(hid_t loc, const std::string& name, const Shape& row, const std::string& path);
Result<Column> open_strings(hid_t loc, const std::string& name, const std::string& path);
// Rows [first, first + count) into `out` (resized).
template <class T>
Status read_rows(const Column& c, hsize_t first, hsize_t count, std::vector<T>* out, const std::string& path);
Status read_string_rows(const Column& c, hsize_t first, hsize_t count, std::vector<std::string>* out,
                        const std::string& path);
// The whole column, with an optional expected row count (-1: any).
template <class T>
Status read_all(hid_t loc, const std::string& name, const Shape& row, int64_t expect_rows, std::vector<T>* out,
                const std::string& path);
Status read_all_strings(hid_t loc, const std::string& name, int64_t expect_rows, std::vector<std::string>* out,
                        const std::string& path);

std::string shape_text(hsize_t rows, const Shape& row);

}  // namespace cvla::dataset::h5
