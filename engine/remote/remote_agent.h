// `remote`: an agent that drives through a policy server over openpi's WebSocket + msgpack-numpy
// wire (docs/remote_policy.md). Its only knowledge of the world is core types.
//
// One connection per route: setup() connects to agent.url and reads the server's metadata; each
// query sends one observation and reads one action. The server is asked every 20 / hz ticks
// (metadata.hz, default 10); tick_interval() is 1, so between two queries a control action is held
// and a plan action is driven by the PlanController (engine/controller.h) at 20 Hz, moved rigidly
// into the current ego frame (as the model agents do).
//
// Settings (agent.<key>; an unknown key fails setup):
//   url                ws://host:port[/path] (default ws://127.0.0.1:8000, openpi's port)
//   timeout_s          per query: send + answer, (0, 3600] s (default 60); past it the route ends
//                      "Failed - Agent crashed". A slow server that answers in time is only slow.
//   connect_timeout_s  connect + handshake + metadata, (0, 600] s (default 20); past it, or on any
//                      connect failure, the route ends "Failed - Agent couldn't be set up".
//   server_digest      the metadata digest a campaign was planned with (pin_remote adds it); setup
//                      fails when the server's differs.
//   speed              cap on the driven speed of plan actions, m/s (smoke routes set 8); a control
//                      action is the server's own.
//   creep              on | off: the controller's deadlock creep for plan actions (default on).
//
// Errors: setup's and step's are one line starting "remote: ". agent_stats: server_name,
// server_version, server_digest, action (what the server sent: control | plan | any),
// queries (answered round trips, a refused answer included), plans_with_text / critiques (actions
// that carried them). Counts only.
#pragma once
#include <map>
#include <string>

#include "core/status.h"

namespace cvla::remote {

// Adds `remote` to the agent registry (engine/agents.h); idempotent. Called in main().
void register_remote_agent();

// The settings key pin_remote adds.
inline constexpr const char* kServerDigestKey = "agent.server_digest";

// For `remote`: connects to the server these settings name (agent.url, agent.connect_timeout_s),
// reads its metadata and adds kServerDigestKey (a digest of name, version, action, image, cameras,
// hz), so the config hash names the served model; a digest already there must match. Other agents:
// nothing. One-line error when the server cannot be reached ("start the policy server first").
Status pin_remote(const std::string& agent, std::map<std::string, std::string>* settings);

}  // namespace cvla::remote
