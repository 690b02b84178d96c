#include "engine/dataset/h5.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>

namespace cvla::dataset::h5 {

std::recursive_mutex& lock() {
  static std::recursive_mutex m;
  static bool quiet = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)quiet;
  return m;
}

namespace {

// Initialises the library's error printing off before any other call.
struct Quiet {
  Quiet() { (void)lock(); }
} quiet_at_start;

Status fail(const std::string& path, const std::string& what) { return Status::error(path + ": " + what); }

hsize_t per_row(const Shape& row) {
  hsize_t n = 1;
  for (hsize_t d : row) n *= d;
  return n;
}

Result<Handle> create_rows(hid_t loc, const std::string& name, hid_t file_type, size_t elem_bytes, const Shape& row,
                           const Layout& layout, const std::string& path) {
  std::vector<hsize_t> dims{0}, maxdims{H5S_UNLIMITED}, chunk;
  for (hsize_t d : row) dims.push_back(d), maxdims.push_back(d);
  hsize_t row_bytes = std::max<hsize_t>(1, per_row(row) * elem_bytes);
  hsize_t rows = layout.chunk_rows ? layout.chunk_rows : std::max<hsize_t>(1, (64 * 1024) / row_bytes);
  chunk.push_back(rows);
  for (hsize_t d : row) chunk.push_back(std::max<hsize_t>(1, d));
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), maxdims.data()), Handle::Dataspace);
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), Handle::Plist);
  if (!space.valid() || !dcpl.valid() || H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()) < 0)
    return fail(path, name + ": cannot set up the dataset");
  if (layout.deflate > 0 && (H5Pset_shuffle(dcpl.get()) < 0 || H5Pset_deflate(dcpl.get(), layout.deflate) < 0))
    return fail(path, name + ": deflate is not available");
  Handle ds(H5Dcreate2(loc, name.c_str(), file_type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
            Handle::Dataset);
  if (!ds.valid()) return fail(path, name + ": cannot create the dataset");
  return ds;
}

// Extends `ds` by `rows` and returns the file and memory spaces selecting the new rows.
Status extend(hid_t ds, hsize_t rows, Handle* file_space, Handle* mem_space, const std::string& name,
              const std::string& path) {
  Handle space(H5Dget_space(ds), Handle::Dataspace);
  int nd = space.valid() ? H5Sget_simple_extent_ndims(space.get()) : -1;
  if (nd < 1) return fail(path, name + ": bad dataspace");
  std::vector<hsize_t> dims(nd);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  hsize_t first = dims[0];
  dims[0] += rows;
  if (H5Dset_extent(ds, dims.data()) < 0) return fail(path, name + ": cannot extend the dataset");
  *file_space = Handle(H5Dget_space(ds), Handle::Dataspace);
  std::vector<hsize_t> start(nd, 0), count(dims);
  start[0] = first;
  count[0] = rows;
  if (H5Sselect_hyperslab(file_space->get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr) < 0)
    return fail(path, name + ": cannot select rows");
  *mem_space = Handle(H5Screate_simple(nd, count.data(), nullptr), Handle::Dataspace);
  return Status::ok();
}

Status select_rows(const Column& c, hsize_t first, hsize_t count, Handle* file_space, Handle* mem_space,
                   const std::string& path) {
  if (first + count > c.rows)
    return fail(path, fmt::format("{}: rows {}..{} out of range ({} rows)", c.name, first, first + count, c.rows));
  *file_space = Handle(H5Dget_space(c.ds.get()), Handle::Dataspace);
  std::vector<hsize_t> start(c.row.size() + 1, 0), cnt{count};
  start[0] = first;
  for (hsize_t d : c.row) cnt.push_back(d);
  if (H5Sselect_hyperslab(file_space->get(), H5S_SELECT_SET, start.data(), nullptr, cnt.data(), nullptr) < 0)
    return fail(path, c.name + ": cannot select rows");
  *mem_space = Handle(H5Screate_simple(static_cast<int>(cnt.size()), cnt.data(), nullptr), Handle::Dataspace);
  return Status::ok();
}

// "group/name" for messages.
std::string qualified(hid_t loc, const std::string& name) {
  char buf[512];
  ssize_t len = H5Iget_name(loc, buf, sizeof buf);
  if (len <= 1 || static_cast<size_t>(len) >= sizeof buf) return name;
  return std::string(buf + 1) + "/" + name;
}

Result<Column> open_any(hid_t loc, const std::string& name, const std::string& path, H5T_class_t want_class,
                        size_t want_size, const char* want_name) {
  if (!exists(loc, name)) return fail(path, "missing dataset " + qualified(loc, name));
  Column c;
  c.name = name;
  c.ds = Handle(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), Handle::Dataset);
  if (!c.ds.valid()) return fail(path, "cannot open dataset " + name);
  char full[512];
  ssize_t len = H5Iget_name(c.ds.get(), full, sizeof full);
  if (len > 1 && static_cast<size_t>(len) < sizeof full) c.name = full + 1;  // "frames/speed", not "/frames/speed"
  const std::string& nm = c.name;
  Handle t(H5Dget_type(c.ds.get()), Handle::Datatype);
  H5T_class_t cls = H5Tget_class(t.get());
  bool ok = cls == want_class;
  if (ok && want_class == H5T_STRING) ok = H5Tis_variable_str(t.get()) > 0;
  if (ok && want_class != H5T_STRING) ok = H5Tget_size(t.get()) == want_size;
  if (ok && want_class == H5T_INTEGER) {
    bool want_signed = std::strcmp(want_name, "uint8") != 0 && std::strcmp(want_name, "uint64") != 0;
    ok = (H5Tget_sign(t.get()) == H5T_SGN_2) == want_signed;
  }
  if (!ok) return fail(path, fmt::format("{}: wrong element type (expected {})", nm, want_name));
  Handle space(H5Dget_space(c.ds.get()), Handle::Dataspace);
  int nd = H5Sget_simple_extent_ndims(space.get());
  if (nd < 1) return fail(path, nm + ": not an array");
  std::vector<hsize_t> dims(nd);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  c.rows = dims[0];
  c.row.assign(dims.begin() + 1, dims.end());
  return c;
}

}  // namespace

Handle& Handle::operator=(Handle&& o) noexcept {
  if (this != &o) {
    reset();
    id_ = o.id_;
    kind_ = o.kind_;
    o.id_ = -1;
  }
  return *this;
}

void Handle::reset() {
  if (id_ < 0) return;
  switch (kind_) {
    case File: H5Fclose(id_); break;
    case Group: H5Gclose(id_); break;
    case Dataset: H5Dclose(id_); break;
    case Dataspace: H5Sclose(id_); break;
    case Datatype: H5Tclose(id_); break;
    case Attribute: H5Aclose(id_); break;
    case Plist: H5Pclose(id_); break;
  }
  id_ = -1;
}

Handle string_type() {
  Handle t(H5Tcopy(H5T_C_S1), Handle::Datatype);
  H5Tset_size(t.get(), H5T_VARIABLE);
  H5Tset_cset(t.get(), H5T_CSET_UTF8);
  return t;
}

std::string shape_text(hsize_t rows, const Shape& row) {
  std::string s = "[" + std::to_string(rows);
  for (hsize_t d : row) s += ", " + std::to_string(d);
  return s + "]";
}

Result<Handle> create_file(const std::string& path) {
  std::lock_guard<std::recursive_mutex> g(lock());
  Handle f(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), Handle::File);
  if (!f.valid()) return fail(path, "cannot create the HDF5 file");
  return f;
}

Result<Handle> open_file(const std::string& path) {
  std::lock_guard<std::recursive_mutex> g(lock());
  htri_t is = H5Fis_hdf5(path.c_str());
  if (is < 0) return fail(path, "cannot open (no such file or not readable)");
  if (is == 0) return fail(path, "not an HDF5 file");
  Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), Handle::File);
  if (!f.valid()) return fail(path, "cannot open the HDF5 file");
  return f;
}

Status flush(hid_t file, const std::string& path) {
  if (H5Fflush(file, H5F_SCOPE_GLOBAL) < 0) return fail(path, "cannot flush");
  return Status::ok();
}

Result<Handle> create_group(hid_t loc, const std::string& name, const std::string& path) {
  Handle g(H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), Handle::Group);
  if (!g.valid()) return fail(path, "cannot create group " + name);
  return g;
}

Result<Handle> open_group(hid_t loc, const std::string& name, const std::string& path) {
  if (!exists(loc, name)) return fail(path, "missing group " + name);
  Handle g(H5Gopen2(loc, name.c_str(), H5P_DEFAULT), Handle::Group);
  if (!g.valid()) return fail(path, "cannot open group " + name);
  return g;
}

bool exists(hid_t loc, const std::string& name) { return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0; }

// ---------------------------------------------------------------- attributes

namespace {
Status put_attr(hid_t loc, const std::string& name, hid_t type, const void* value, const std::string& path) {
  if (H5Aexists(loc, name.c_str()) > 0) H5Adelete(loc, name.c_str());
  Handle space(H5Screate(H5S_SCALAR), Handle::Dataspace);
  Handle a(H5Acreate2(loc, name.c_str(), type, space.get(), H5P_DEFAULT, H5P_DEFAULT), Handle::Attribute);
  if (!a.valid() || H5Awrite(a.get(), type, value) < 0) return fail(path, "cannot write attribute " + name);
  return Status::ok();
}

Result<Handle> get_attr(hid_t loc, const std::string& name, const std::string& path) {
  if (H5Aexists(loc, name.c_str()) <= 0) return fail(path, "missing attribute " + name);
  Handle a(H5Aopen(loc, name.c_str(), H5P_DEFAULT), Handle::Attribute);
  if (!a.valid()) return fail(path, "cannot open attribute " + name);
  return a;
}
}  // namespace

Status set_attr(hid_t loc, const std::string& name, const std::string& value, const std::string& path) {
  Handle t = string_type();
  const char* p = value.c_str();
  return put_attr(loc, name, t.get(), &p, path);
}

Status set_attr(hid_t loc, const std::string& name, int64_t value, const std::string& path) {
  return put_attr(loc, name, H5T_NATIVE_INT64, &value, path);
}

Status set_attr(hid_t loc, const std::string& name, uint64_t value, const std::string& path) {
  return put_attr(loc, name, H5T_NATIVE_UINT64, &value, path);
}

Status set_attr(hid_t loc, const std::string& name, double value, const std::string& path) {
  return put_attr(loc, name, H5T_NATIVE_DOUBLE, &value, path);
}

Result<std::string> attr_string(hid_t loc, const std::string& name, const std::string& path) {
  auto a = get_attr(loc, name, path);
  if (!a) return a.status();
  Handle t(H5Aget_type(a->get()), Handle::Datatype);
  if (H5Tget_class(t.get()) != H5T_STRING) return fail(path, "attribute " + name + " is not a string");
  if (H5Tis_variable_str(t.get()) > 0) {
    Handle mt = string_type();
    char* p = nullptr;
    if (H5Aread(a->get(), mt.get(), &p) < 0 || !p) return fail(path, "cannot read attribute " + name);
    std::string s(p);
    H5free_memory(p);
    return s;
  }
  size_t n = H5Tget_size(t.get());
  std::string s(n, '\0');
  if (H5Aread(a->get(), t.get(), s.data()) < 0) return fail(path, "cannot read attribute " + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

Result<int64_t> attr_int(hid_t loc, const std::string& name, const std::string& path) {
  auto a = get_attr(loc, name, path);
  if (!a) return a.status();
  Handle t(H5Aget_type(a->get()), Handle::Datatype);
  if (H5Tget_class(t.get()) != H5T_INTEGER) return fail(path, "attribute " + name + " is not an integer");
  int64_t v = 0;
  if (H5Aread(a->get(), H5T_NATIVE_INT64, &v) < 0) return fail(path, "cannot read attribute " + name);
  return v;
}

Result<uint64_t> attr_uint(hid_t loc, const std::string& name, const std::string& path) {
  auto a = get_attr(loc, name, path);
  if (!a) return a.status();
  Handle t(H5Aget_type(a->get()), Handle::Datatype);
  if (H5Tget_class(t.get()) != H5T_INTEGER) return fail(path, "attribute " + name + " is not an integer");
  uint64_t v = 0;
  if (H5Aread(a->get(), H5T_NATIVE_UINT64, &v) < 0) return fail(path, "cannot read attribute " + name);
  return v;
}

Result<double> attr_double(hid_t loc, const std::string& name, const std::string& path) {
  auto a = get_attr(loc, name, path);
  if (!a) return a.status();
  Handle t(H5Aget_type(a->get()), Handle::Datatype);
  H5T_class_t c = H5Tget_class(t.get());
  if (c != H5T_FLOAT && c != H5T_INTEGER) return fail(path, "attribute " + name + " is not a number");
  double v = 0;
  if (H5Aread(a->get(), H5T_NATIVE_DOUBLE, &v) < 0) return fail(path, "cannot read attribute " + name);
  return v;
}

// ---------------------------------------------------------------- datasets

template <class T>
Status create(hid_t loc, const std::string& name, const Shape& row, const Layout& layout, const std::string& path) {
  auto ds = create_rows(loc, name, Type<T>::file(), sizeof(T), row, layout, path);
  return ds.status();
}

Status create_strings(hid_t loc, const std::string& name, const Layout& layout, const std::string& path) {
  Handle t = string_type();
  Layout l = layout;
  if (!l.chunk_rows) l.chunk_rows = 1024;
  auto ds = create_rows(loc, name, t.get(), sizeof(char*), {}, l, path);
  return ds.status();
}

template <class T>
Status append(hid_t loc, const std::string& name, const T* data, hsize_t rows, const std::string& path) {
  if (rows == 0) return Status::ok();
  Handle ds(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), Handle::Dataset);
  if (!ds.valid()) return fail(path, "cannot open dataset " + name);
  Handle fs, ms;
  if (Status st = extend(ds.get(), rows, &fs, &ms, name, path); !st) return st;
  if (H5Dwrite(ds.get(), Type<T>::mem(), ms.get(), fs.get(), H5P_DEFAULT, data) < 0)
    return fail(path, "cannot write dataset " + name);
  return Status::ok();
}

Status append_strings(hid_t loc, const std::string& name, const std::vector<std::string>& values,
                      const std::string& path) {
  if (values.empty()) return Status::ok();
  Handle ds(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), Handle::Dataset);
  if (!ds.valid()) return fail(path, "cannot open dataset " + name);
  Handle fs, ms;
  if (Status st = extend(ds.get(), values.size(), &fs, &ms, name, path); !st) return st;
  std::vector<const char*> ptrs;
  ptrs.reserve(values.size());
  for (const auto& v : values) ptrs.push_back(v.c_str());
  Handle t = string_type();
  if (H5Dwrite(ds.get(), t.get(), ms.get(), fs.get(), H5P_DEFAULT, ptrs.data()) < 0)
    return fail(path, "cannot write dataset " + name);
  return Status::ok();
}

Status write_strings(hid_t loc, const std::string& name, const std::vector<std::string>& values, const Layout& layout,
                     const std::string& path) {
  if (Status st = create_strings(loc, name, layout, path); !st) return st;
  return append_strings(loc, name, values, path);
}

template <class T>
Result<Column> open_column(hid_t loc, const std::string& name, const Shape& row, const std::string& path) {
  H5T_class_t cls = std::is_floating_point<T>::value ? H5T_FLOAT : H5T_INTEGER;
  auto c = open_any(loc, name, path, cls, sizeof(T), Type<T>::name());
  if (!c) return c;
  if (c->row != row) {
    return fail(path, fmt::format("{}: shape {} (expected {})", c->name, shape_text(c->rows, c->row),
                                  shape_text(c->rows, row)));
  }
  return c;
}

Result<Column> open_strings(hid_t loc, const std::string& name, const std::string& path) {
  auto c = open_any(loc, name, path, H5T_STRING, 0, "variable-length string");
  if (!c) return c;
  if (!c->row.empty()) return fail(path, fmt::format("{}: shape {} (expected [N])", c->name, shape_text(c->rows, c->row)));
  return c;
}

template <class T>
Status read_rows(const Column& c, hsize_t first, hsize_t count, std::vector<T>* out, const std::string& path) {
  out->resize(count * per_row(c.row));
  if (count == 0) return Status::ok();
  Handle fs, ms;
  if (Status st = select_rows(c, first, count, &fs, &ms, path); !st) return st;
  if (H5Dread(c.ds.get(), Type<T>::mem(), ms.get(), fs.get(), H5P_DEFAULT, out->data()) < 0)
    return fail(path, "cannot read dataset " + c.name);
  return Status::ok();
}

Status read_string_rows(const Column& c, hsize_t first, hsize_t count, std::vector<std::string>* out,
                        const std::string& path) {
  out->clear();
  if (count == 0) return Status::ok();
  Handle fs, ms;
  if (Status st = select_rows(c, first, count, &fs, &ms, path); !st) return st;
  std::vector<char*> ptrs(count, nullptr);
  Handle t = string_type();
  if (H5Dread(c.ds.get(), t.get(), ms.get(), fs.get(), H5P_DEFAULT, ptrs.data()) < 0)
    return fail(path, "cannot read dataset " + c.name);
  out->reserve(count);
  for (char* p : ptrs) out->emplace_back(p ? p : "");
  H5Dvlen_reclaim(t.get(), ms.get(), H5P_DEFAULT, ptrs.data());
  return Status::ok();
}

template <class T>
Status read_all(hid_t loc, const std::string& name, const Shape& row, int64_t expect_rows, std::vector<T>* out,
                const std::string& path) {
  auto c = open_column<T>(loc, name, row, path);
  if (!c) return c.status();
  if (expect_rows >= 0 && c->rows != static_cast<hsize_t>(expect_rows)) {
    return fail(path, fmt::format("{}: shape {} (expected {})", c->name, shape_text(c->rows, c->row),
                                  shape_text(expect_rows, row)));
  }
  return read_rows<T>(*c, 0, c->rows, out, path);
}

Status read_all_strings(hid_t loc, const std::string& name, int64_t expect_rows, std::vector<std::string>* out,
                        const std::string& path) {
  auto c = open_strings(loc, name, path);
  if (!c) return c.status();
  if (expect_rows >= 0 && c->rows != static_cast<hsize_t>(expect_rows))
    return fail(path, fmt::format("{}: {} rows (expected {})", c->name, c->rows, expect_rows));
  return read_string_rows(*c, 0, c->rows, out, path);
}

#define CVLA_H5_INSTANTIATE(T)                                                                                   \
  template Status create<T>(hid_t, const std::string&, const Shape&, const Layout&, const std::string&);        \
  template Status append<T>(hid_t, const std::string&, const T*, hsize_t, const std::string&);                  \
  template Result<Column> open_column<T>(hid_t, const std::string&, const Shape&, const std::string&);          \
  template Status read_rows<T>(const Column&, hsize_t, hsize_t, std::vector<T>*, const std::string&);           \
  template Status read_all<T>(hid_t, const std::string&, const Shape&, int64_t, std::vector<T>*, const std::string&);
CVLA_H5_INSTANTIATE(uint8_t)
CVLA_H5_INSTANTIATE(int32_t)
CVLA_H5_INSTANTIATE(int64_t)
CVLA_H5_INSTANTIATE(uint64_t)
CVLA_H5_INSTANTIATE(float)
CVLA_H5_INSTANTIATE(double)
#undef CVLA_H5_INSTANTIATE

}  // namespace cvla::dataset::h5
