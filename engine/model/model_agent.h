// The learned agents: `stage1` (Stage-1 rough trajectory only) and `criticvla` (Stage-1, then the
// critic: language critique + refinement, k steps). Both load a checkpoint at setup, run
// Engine::infer on the front camera frame and drive the resulting plan with the same
// PlanController (engine/controller.h) the expert uses. No libtorch in this header.
//
// Registration: cvla_engine cannot depend on libtorch, so these agents live here and are added to
// the registry (engine/agents.h) by register_model_agents(). The `criticvla` binary calls it in
// main() before parsing the command line, so `route run`, the campaign catalogue and `criticvla
// worker` processes (the same binary) all know them. Idempotent.
//
// Planning rate: the engine runs every `plan_every` agent steps (default 2: 10 Hz on the 20 Hz
// simulation, design.md's planning rate); the controller runs on every step (20 Hz, the rate its
// PID gains assume) on the latest plan, moved rigidly into the current ego frame (GNSS + compass),
// so a held plan still points at the same place on the road. tick_interval() is 1.
//
// Settings (agent.<key>=<value>; an unknown key fails setup):
//   model       checkpoint path (default: the shipped models/default.ckpt, see default_model_path());
//   checkpoint  the same (a campaign spec's `checkpoint = "..."` becomes agent.checkpoint)
//   model_digest the checkpoint's file_digest (core/hash.h) the campaign was planned with
//               (pin_model adds it); setup fails when the file it loads has another. The stats
//               carry the loaded file's digest as "model_digest" either way.
//   mode        stage1 | critic | implicit  (`criticvla` default critic; `stage1` accepts only stage1)
//   steps       refinement steps k, 1..16 (default 1)
//   noise       Gaussian sigma (m) added to A0 before the critic (default 0)
//   noise_seed  seed of that noise (default 0; the stream also depends on the agent step)
//   decode      constrained | free (default constrained)
//   kv_cache    true | false (default true)
//   max_text    cap on critique tokens (default: the model's)
//   gate        off | risk: A1 = A0 when the critique flags no risk (default off)
//   risk_margin logit margin a risk's True needs over False (default 0)
//   action_margin logit margin reduce / increase speed need over maintain (default 0)
//   speed_merge refined | slower | input: with slower the critic may slow the plan, never speed it
//               up; with input it refines the route only (EngineSettings::speed_merge; default
//               refined, the paper's)
//   route_merge refined | flagged | input: with flagged the refined route is driven only when the
//               critique flags a direction risk, the input's otherwise; with input the critic
//               refines the speed only (EngineSettings::route_merge; default refined, the paper's)
//   expect_beams K: A1 = the probability-weighted mean of the refinements of the K most probable
//               decision prefixes (EngineSettings::expect_beams; default 0: the greedy critique's;
//               needs a model with refine_reads = decisions)
//   polish      on | off | route | speed: end each critic step with the model's polish adaptor,
//               when it has one, or only its route or speed part (ModelConfig::polish_targets;
//               EngineSettings::polish; default on)
//   standing_history dataset | known: for a critic that reads the ego's past speeds
//               (speed_history) or a polish adaptor, whether a past tick after more than kStillGrace s of standing is
//               unknown, as the dataset has it (default), or known
//   plan_every  run the engine every N agent steps, 1..20 (default 2)
//   creep       on | off: the controller's deadlock creep (default on)
//   speed       cap on the driven speed, m/s (default none): speed points scaled towards the ego
//               when the plan's desired speed is above it (the expert's agent.speed; smoke routes
//               set it)
// A critic mode needs a checkpoint whose stage is "stage2" (or "init": freshly initialised weights,
// for smoke tests); a Stage-1 checkpoint's critic is untrained, so that is a setup error.
//
// AgentOutput: `plan` = the plan driven (A_k, or A0 in stage1 mode), `rough_plan` = A0 (critic
// modes only), `critique` = the last critique text ("" in stage1/implicit mode); on the steps in
// between two engine runs the same (moved) plans and critique are reported again.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "core/status.h"

namespace cvla::model {

// Adds `stage1` and `criticvla` to the agent registry (idempotent).
void register_model_agents();

// The checkpoint used when agent.model is not set, the first that exists of:
//   1. $CRITICVLA_MODEL, when set (then nothing else is tried);
//   2. <d>/models/default.ckpt and <d>/share/criticvla/models/default.ckpt for <d> = the
//      executable's directory and its parents, three levels up (a build folder inside the source
//      tree finds <source>/models; an install under PREFIX/bin finds PREFIX/share/criticvla/models);
//   3. <the source tree this was compiled from>/models/default.ckpt.
// Error (one line) listing where it looked when none exists.
Result<std::string> default_model_path();

// The checkpoint file a model agent with these settings (its own keys, without "agent.") loads:
// agent.model or agent.checkpoint (which must agree), else default_model_path(); with
// agent.checkpoint_epoch=N, epoch_NN.ckpt in the folder agent.model names. One-line error when
// that file does not exist.
Result<std::string> model_checkpoint_path(const std::map<std::string, std::string>& agent_settings);

// The settings key pin_model adds.
inline constexpr const char* kModelDigestKey = "agent.model_digest";

// For a model agent (`stage1`, `criticvla`), adds kModelDigestKey = the file_digest of the
// checkpoint these settings (full keys: agent.*, sim.*) load, so a variant's config and config hash
// name the weights and not only their path; a digest already there must match it. Other agents:
// nothing. The campaign catalogue calls it for every variant (Catalog::pin).
Status pin_model(const std::string& agent, std::map<std::string, std::string>* settings);

// The ways a model agent's settings (full keys, canonical text as check_settings gives them) make
// its method differ from the paper's: one "agent.KEY=VALUE" per setting that is not in the paper
// (the risk gate, logit margins, merges, expected beams, the polish adaptor), then one
// "checkpoint: ..." per departure of the checkpoint it loads (engine/model/departures.h; for
// Stage-1 alone only its Stage-1's). Empty for the paper's method and its ablations (refinement
// steps, noise sigma, the implicit critic, Base data, earlier epochs) and for other agents.
std::vector<std::string> setting_departures(const std::string& agent, const std::map<std::string, std::string>& settings);

}  // namespace cvla::model
