// The client side of one policy-server episode (docs/remote_policy.md): connect, read the
// server's metadata, then one observation -> one action per call.
//
// Contract:
//  - connect() returns by its deadline with the metadata read and validated, or an error naming
//    the URL or the metadata field ("metadata.image: expected [H, W] ...").
//  - infer() sends one binary message and returns the next binary message, by its deadline. A
//    text message is the server's error report (openpi sends its traceback so): the error carries
//    its first line, or a Python traceback's last line (the exception). After any error the
//    connection is closed and the episode is over.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "engine/remote/msgpack_numpy.h"
#include "engine/remote/ws_client.h"

namespace cvla::remote {

enum class ActionKind { Any, Control, Plan };
const char* to_string(ActionKind k);

// What the server's metadata asks for; defaults where it says nothing.
struct ServerInfo {
  std::string name = "unnamed";  // metadata.name (str), "unnamed" when absent
  std::string version;           // metadata.version (str or number as text), "" when absent
  ActionKind action = ActionKind::Any;   // metadata.action: "control" | "plan"
  int height = 64, width = 128;          // metadata.image: [H, W], each 8..2048
  std::vector<std::string> cameras = {"front"};  // metadata.cameras: subset of front, rear; may be []
  int hz = 10;                           // metadata.hz: 10 or 20
  // fnv1a64 over the fields above (canonical text): what a campaign pins (agent.server_digest).
  std::string digest;
};

// Validates a decoded metadata message; unknown metadata keys are kept by the server, ignored here.
Result<ServerInfo> parse_metadata(const msgpack::object& root);

// The text of a server's text frame as one line (see the contract above).
std::string error_line(const std::string& text);

class PolicyClient {
 public:
  // `url` as agent.url; errors start with "agent.url" for a bad URL.
  static Result<std::unique_ptr<PolicyClient>> connect(const std::string& url, Deadline deadline);
  const ServerInfo& server() const { return info_; }
  const WsUrl& url() const { return url_; }
  // One round trip; `timeout_what` names the limit in the timeout error (e.g. "agent.timeout_s = 2").
  Result<Message> infer(std::string_view observation, Deadline deadline, const std::string& timeout_what);
  void close() { ws_.close(); }

 private:
  PolicyClient() = default;
  WsUrl url_;
  WsClient ws_;
  ServerInfo info_;
};

}  // namespace cvla::remote
