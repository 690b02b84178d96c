// The coordinator <-> worker wire protocol (version 1): message types, encode and decode. Its own
// module (protocol/), below both the coordinator and the worker; the transport is a Link (link.h).
//
// Transport: one ROUTER at the coordinator, one DEALER per worker (ZeroMQ). Every message is one
// frame holding a JSON object (at the ROUTER it arrives as [routing id, body]). Every body has
//   "version": kProtocolVersion   and   "type": one of the types below.
//
//   ready      worker -> coord   {worker, host, pid, kinds: ["route"], job_id: running job or "",
//                                 slots (optional): jobs it may hold at once, running + queued;
//                                 absent = 1 (a worker from before prefetch), queued (optional):
//                                 the ids it holds queued behind job_id, in the order it runs them}
//   job        coord  -> worker  {job: {id, kind, suite, route, seed, agent, settings{}, attempt,
//                                 timeout_s}, heartbeat_s, dead_beats}
//   heartbeat  both directions   {job_id: running job or "" (worker), heartbeat_s, dead_beats (coord)}
//   result     worker -> coord   {job_id, record: the route record JSON (sim/route_record.h),
//                                 frames (optional): the route's keyframe log (worker/keyframes.h)}
//   ack        coord  -> worker  {job_id}: the result is durably stored; the worker may forget it
//   error      both directions   {job_id (may be ""), class, text, fatal}
//                                class: protocol | bad_input | unknown_kind | crash | timeout | busy
//                                (busy: the worker already holds `slots` jobs; the job was not taken)
//   stop       coord  -> worker  {text}: the campaign is over, exit 0
//
// Contract:
// - decode() never throws and never crashes on any byte string; it returns a one-line error
//   naming the offending field. A body of another protocol version decodes to an error whose
//   text starts with "protocol version" (the receiver answers with a fatal "error").
// - encode(decode(x)) keeps every field the type defines; unknown extra fields are ignored
//   (forward-compatible additions within a version).
// - A peer is a worker only after its `ready`: anything else from a peer the coordinator does
//   not know (heartbeat, result, error, stop, ...) is answered with a non-fatal error of class
//   protocol and never with a job; a worker that gets such an error sends `ready` again.
// - Prefetch (credits): the coordinator keeps at most `slots` jobs outstanding at a worker (sent,
//   no result or error yet); the worker runs them one at a time in the order they arrived, so the
//   next job starts without waiting for a round trip. `slots` and `queued` are additions within
//   version 1: an older coordinator ignores them, and an older worker gets one job at a time.
//   A job's timeout_s counts from when the worker starts it, not from when it arrived.
// - A job's `kind` names what to run; only "route" (one route evaluation) exists now. A worker
//   answers an unknown kind with error class "unknown_kind".
#pragma once
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"
#include "protocol/job.h"

namespace cvla::proto {

constexpr int kProtocolVersion = 1;
// Bodies above this size are refused before parsing (a route record is a few KiB).
constexpr size_t kMaxBodyBytes = 16u << 20;
// The most jobs a worker may announce it holds at once (`slots` in ready).
constexpr int kMaxSlots = 1024;

enum class Type { Ready, Job, Heartbeat, Result, Ack, Error, Stop };
constexpr Type kAllTypes[] = {Type::Ready, Type::Job, Type::Heartbeat, Type::Result, Type::Ack, Type::Error, Type::Stop};

const char* to_string(Type t);
std::optional<Type> type_from_string(std::string_view s);

struct Message {
  Type type = Type::Heartbeat;
  int version = kProtocolVersion;
  // ready
  std::string worker, host;
  int64_t pid = 0;
  std::vector<std::string> kinds;
  int slots = 0;                     // jobs it may hold; 0 = not announced (one at a time)
  std::vector<std::string> queued;   // job ids held behind job_id, in run order
  // job
  proto::Job job;
  // liveness parameters the coordinator imposes (job, heartbeat from the coordinator); 0 = unset
  double heartbeat_s = 0;
  int dead_beats = 0;
  // ready / heartbeat (worker's running job), result, ack, error
  std::string job_id;
  // result
  nlohmann::json record;
  nlohmann::json frames;  // null when the worker sent none
  // error / stop
  std::string error_class, text;
  bool fatal = false;
};

// The host name a peer announces in `ready` (gethostname; "unknown" without one).
std::string host_name();

Message make(Type t);
Message make_error(const std::string& job_id, const std::string& cls, const std::string& text, bool fatal);

std::string encode(const Message& m);
Result<Message> decode(std::string_view body);

}  // namespace cvla::proto
