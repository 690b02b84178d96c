#include "coordinator/curve.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <filesystem>

#include "protocol/zmq_skin.h"

namespace cvla {
namespace fs = std::filesystem;

Result<KeyPair> make_keypair() {
  char pub[41] = {0}, sec[41] = {0};
  if (zmq_curve_keypair(pub, sec) != 0)
    return Status::error(std::string("zmq_curve_keypair: ") + zmq_strerror(zmq_errno()) +
                         " (libzmq built without CURVE?)");
  return KeyPair{pub, sec};
}

namespace {

Status write_new(const fs::path& p, const std::string& text, mode_t mode, bool force) {
  int flags = O_WRONLY | O_CREAT | (force ? O_TRUNC : O_EXCL);
  int fd = ::open(p.c_str(), flags, mode);
  if (fd < 0)
    return Status::error(fmt::format("{}: {}", p.string(),
                                     errno == EEXIST ? "exists (pass --force to replace it)" : std::strerror(errno)));
  bool ok = ::fchmod(fd, mode) == 0;
  ok = ok && ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ok = (::close(fd) == 0) && ok;
  if (!ok) return Status::error(fmt::format("{}: cannot write", p.string()));
  return Status::ok();
}

}  // namespace

Result<KeyPair> write_keypair(const std::string& dir, const std::string& name, bool force) {
  if (name.empty() || name.find('/') != std::string::npos || name[0] == '.')
    return Status::error(fmt::format("key name '{}': use a plain file name", name));
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return Status::error(fmt::format("{}: {}", dir, ec.message()));
  auto kp = make_keypair();
  if (!kp) return kp.status();
  fs::path pub = fs::path(dir) / (name + ".pub"), sec = fs::path(dir) / (name + ".secret");
  if (!force && (fs::exists(pub) || fs::exists(sec)))
    return Status::error(fmt::format("{}: exists (pass --force to replace it)", fs::exists(pub) ? pub.string() : sec.string()));
  if (Status st = write_new(sec, "# criticvla CURVE secret key (Z85) of '" + name + "'; keep it private\n" +
                                     kp->secret_z85 + "\n", 0600, force);
      !st)
    return st;
  if (Status st = write_new(pub, "# criticvla CURVE public key (Z85) of '" + name + "'\n" + kp->public_z85 + "\n", 0644, force);
      !st)
    return st;
  return kp;
}

Result<std::set<std::string>> load_allowed_keys(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Status::error(fmt::format("--curve-allowed {}: not a folder", dir));
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.path().extension() == ".pub") files.push_back(e.path());
  if (ec) return Status::error(fmt::format("--curve-allowed {}: {}", dir, ec.message()));
  std::sort(files.begin(), files.end());
  std::set<std::string> keys;
  for (const auto& f : files) {
    auto k = zmqx::read_key_file(f.string());
    if (!k) return k.status();
    keys.insert(*k);
  }
  if (keys.empty()) return Status::error(fmt::format("--curve-allowed {}: no *.pub key files", dir));
  return keys;
}

Status ZapHandler::start(zmq::context_t& ctx, std::set<std::string> allowed) {
  allowed_ = std::move(allowed);
  try {
    sock_ = std::make_unique<zmq::socket_t>(ctx, zmq::socket_type::rep);
    sock_->set(zmq::sockopt::linger, 0);
    sock_->bind("inproc://zeromq.zap.01");
  } catch (const zmq::error_t& e) {
    return Status::error(std::string("ZAP handler: ") + e.what());
  }
  thread_ = std::thread([this] { loop(); });
  return Status::ok();
}

void ZapHandler::stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  sock_.reset();
}

std::vector<std::string> ZapHandler::drain_refusals() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> out;
  out.swap(refusals_);
  return out;
}

void ZapHandler::loop() {
  while (!stop_) {
    auto ready = zmqx::wait_readable({sock_.get()}, 100);
    if (!ready[0]) continue;
    auto r = zmqx::try_recv(*sock_);
    if (r.code != zmqx::Io::Ok) continue;
    const auto& f = r.frames;
    // version, request id, domain, address, identity, mechanism, credentials...
    std::string request_id = f.size() > 1 ? f[1] : "";
    std::string status = "400", text = "malformed ZAP request";
    std::string key;
    if (f.size() >= 6 && f[0] == "1.0") {
      const std::string& mech = f[5];
      if (mech == "CURVE" && f.size() >= 7 && f[6].size() == 32) {
        char z85[41] = {0};
        zmq_z85_encode(z85, reinterpret_cast<const uint8_t*>(f[6].data()), 32);
        key = z85;
        if (allowed_.count(key)) {
          status = "200";
          text = "OK";
        } else {
          text = "unknown public key";
        }
      } else {
        text = "mechanism " + mech + " not allowed (CURVE only)";
      }
    }
    if (status == "200") {
      ++accepted_;
    } else {
      ++refused_;
      std::lock_guard<std::mutex> lock(mu_);
      refusals_.push_back(fmt::format("refused a worker from {}: {}{}", f.size() > 3 ? f[3] : "?", text,
                                      key.empty() ? "" : " " + key));
    }
    zmqx::send_frames(*sock_, {"1.0", request_id, status, text, status == "200" ? key : "", ""});
  }
}

}  // namespace cvla
