// Reads a checkpoint file (engine/model/engine.h's format) without libtorch: the magic, the JSON
// header, and the payload, a stored (uncompressed) zip holding a pickled Dict[str, Tensor] as
// torch::pickle_save writes it (data.pkl + one data/<key> file per storage).
//
// Only what that writer emits is understood: the pickle opcodes of protocol 2 it uses, float32
// storages, little-endian hosts. Anything else is an error naming what was met (and the tensor,
// when one is concerned); a malformed file is never a crash.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "engine/model/config.h"

namespace cvla::model::lean {

// A dense row-major float32 tensor.
struct HostTensor {
  std::vector<int64_t> shape;
  std::vector<float> data;
  int64_t numel() const;
};
using TensorMap = std::map<std::string, HostTensor>;

struct CheckpointFile {
  ModelConfig config;  // finalized
  std::string stage;
  nlohmann::json manifest = nlohmann::json::object();
  TensorMap tensors;
};

// The file's parts, checked: the magic, the header (line 2: a JSON object with config and
// payload_bytes) and the payload of that size. Errors "checkpoint PATH: <reason>". Shared with
// the libtorch loader (Engine::load), which unpickles the payload itself.
struct CheckpointParts {
  nlohmann::json header;
  std::vector<char> payload;
};
Result<CheckpointParts> read_checkpoint_parts(const std::string& path);
// The whole file; errors are "checkpoint PATH: <reason>".
Result<CheckpointFile> read_checkpoint(const std::string& path);
// The payload alone (bytes after the header line); errors name the entry or tensor.
Result<TensorMap> read_tensor_payload(const char* data, size_t size);

// "[2, 3]".
std::string shape_string(const std::vector<int64_t>& shape);

}  // namespace cvla::model::lean
