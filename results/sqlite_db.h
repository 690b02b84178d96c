// Private to results/: thin RAII wrappers over the SQLite C API (a connection, a prepared
// statement with typed binds and reads, a transaction that rolls back unless committed).
// Every statement that carries data is prepared and bound; exec() is only for fixed DDL/PRAGMAs.
#pragma once
#include <sqlite3.h>

#include <cstdint>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::sqlite {

class Stmt {
 public:
  Stmt() = default;
  Stmt(sqlite3* db, const std::string& sql, Status* st) : db_(db) {
    int rc = sqlite3_prepare_v3(db, sql.c_str(), static_cast<int>(sql.size()),
                                SQLITE_PREPARE_PERSISTENT, &s_, nullptr);
    if (rc != SQLITE_OK) {
      prep_error_ = sqlite3_errmsg(db);
      *st = Status::error(prep_error_);
      sqlite3_finalize(s_);
      s_ = nullptr;
    }
  }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  Stmt(Stmt&& o) noexcept : db_(o.db_), s_(o.s_), prep_error_(std::move(o.prep_error_)) {
    o.s_ = nullptr;
  }
  Stmt& operator=(Stmt&& o) noexcept {
    std::swap(db_, o.db_);
    std::swap(s_, o.s_);
    std::swap(prep_error_, o.prep_error_);
    return *this;
  }
  ~Stmt() { sqlite3_finalize(s_); }

  // Resets the statement for a new execution and clears its bindings.
  Stmt& reset() {
    error_.clear();
    bind_error_.clear();
    if (s_) {
      sqlite3_reset(s_);
      sqlite3_clear_bindings(s_);
    }
    return *this;
  }
  Stmt& bind(int i, int64_t v) {
    if (!s_) return *this;
    return check(sqlite3_bind_int64(s_, i, v));
  }
  Stmt& bind(int i, int v) {
    if (!s_) return *this;
    return check(sqlite3_bind_int64(s_, i, v));
  }
  Stmt& bind(int i, double v) {
    if (!s_) return *this;
    return check(sqlite3_bind_double(s_, i, v));
  }
  Stmt& bind(int i, const std::string& v) {
    if (!s_) return *this;
    return check(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind_blob(int i, const std::vector<uint8_t>& v) {
    if (!s_) return *this;
    return check(sqlite3_bind_blob(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind_null(int i) {
    if (!s_) return *this;
    return check(sqlite3_bind_null(s_, i));
  }
  // A double that is "absent" below zero (efficiency, comfort) is stored as NULL.
  Stmt& bind_opt(int i, double v) { return v < 0 ? bind_null(i) : bind(i, v); }

  // Steps once: true with a row, false when done; errors land in status().
  bool step() {
    if (!s_ || !bind_error_.empty()) return false;
    int rc = sqlite3_step(s_);
    if (rc == SQLITE_ROW) return true;
    if (rc != SQLITE_DONE) error_ = sqlite3_errmsg(db_);
    return false;
  }
  // Runs a statement that returns no rows.
  Status run() {
    step();
    return status();
  }
  Status status() const {
    if (!prep_error_.empty()) return Status::error(prep_error_);
    if (!s_) return Status::error("statement not prepared");
    if (!bind_error_.empty()) return Status::error(bind_error_);
    return error_.empty() ? Status::ok() : Status::error(error_);
  }

  int64_t i64(int c) const { return sqlite3_column_int64(s_, c); }
  int i32(int c) const { return sqlite3_column_int(s_, c); }
  double f64(int c) const { return sqlite3_column_double(s_, c); }
  bool is_null(int c) const { return sqlite3_column_type(s_, c) == SQLITE_NULL; }
  double f64_or(int c, double dflt) const { return is_null(c) ? dflt : f64(c); }
  std::string text(int c) const {
    const unsigned char* p = sqlite3_column_text(s_, c);
    return p ? std::string(reinterpret_cast<const char*>(p), sqlite3_column_bytes(s_, c)) : "";
  }
  std::vector<uint8_t> blob(int c) const {
    const uint8_t* p = static_cast<const uint8_t*>(sqlite3_column_blob(s_, c));
    return p ? std::vector<uint8_t>(p, p + sqlite3_column_bytes(s_, c)) : std::vector<uint8_t>();
  }

 private:
  Stmt& check(int rc) {
    if (s_ && rc != SQLITE_OK && bind_error_.empty()) bind_error_ = sqlite3_errmsg(db_);
    return *this;
  }
  sqlite3* db_ = nullptr;
  sqlite3_stmt* s_ = nullptr;
  std::string prep_error_, error_, bind_error_;
};

// Runs fixed SQL (DDL, PRAGMAs without data).
inline Status exec(sqlite3* db, const std::string& sql) {
  char* err = nullptr;
  int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err);
  if (rc == SQLITE_OK) return Status::ok();
  std::string msg = err ? err : sqlite3_errstr(rc);
  sqlite3_free(err);
  return Status::error(msg);
}

// BEGIN IMMEDIATE .. COMMIT; rolls back when destroyed uncommitted.
class Txn {
 public:
  explicit Txn(sqlite3* db) : db_(db) { st_ = exec(db, "BEGIN IMMEDIATE"); }
  ~Txn() {
    if (st_.is_ok() && !done_) exec(db_, "ROLLBACK");
  }
  const Status& begun() const { return st_; }
  Status commit() {
    Status s = exec(db_, "COMMIT");
    if (s.is_ok()) done_ = true;
    return s;
  }

 private:
  sqlite3* db_;
  Status st_;
  bool done_ = false;
};

}  // namespace cvla::sqlite
