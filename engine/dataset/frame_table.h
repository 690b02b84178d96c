// The /frames and /actors tables shared by shards and built datasets (internal to engine/dataset;
// the columns are listed in shard.h). Callers hold h5::lock().
#pragma once
#include <string>
#include <vector>

#include "engine/dataset/h5.h"
#include "engine/dataset/shard.h"

namespace cvla::dataset::detail {

// Creates every column with 0 rows.
Status create_frame_columns(hid_t frames, hid_t actors, int height, int width, const std::string& path);
// Appends frames (and their actors); actor_first is stored as actor_base + the running row.
Status append_frames(hid_t frames, hid_t actors, const std::vector<FrameRecord>& fr, int64_t actor_base, int height,
                     int width, const std::string& path);

// Read access to the two tables of an open file: every column opened and its shape checked
// against `rows` frames of height x width.
class FrameTable {
 public:
  Status open(hid_t frames, hid_t actors, int64_t rows, int height, int width, const std::string& path);
  int64_t rows() const { return rows_; }
  // Whole frames (images and actors included).
  Status read(int64_t first, int64_t count, std::vector<FrameRecord>* out) const;
  Status read_image(int64_t i, Image* out) const;

  // The small per-frame columns, all rows at once (for indexes kept in memory).
  struct Light {
    std::vector<int32_t> step;
    std::vector<float> speed;          // [N]
    std::vector<float> target_points;  // [N*4*2]
    std::vector<float> expert_route;   // [N*20*2]
    std::vector<float> expert_speed;   // [N*10*2]
  };
  Status read_light(Light* out) const;

 private:
  std::string path_;
  int64_t rows_ = 0, actor_rows_ = 0;
  int height_ = 0, width_ = 0;
  h5::Column step_, time_, image_, speed_, targets_, eroute_, espeed_, ego_speed_, ego_half_, wheelbase_, limit_,
      light_, stop_, weather_, preset_, pose_, control_, recovery_, afirst_, acount_;
  h5::Column aid_, aclass_, adyn_, ahalf_, anow_, afuture_;
};

// fsync(tmp), rename(tmp, path), fsync(folder); on failure tmp is removed.
Status commit_file(const std::string& tmp, const std::string& path, const WriteHooks& hooks);

// Plans from float rows (20x2 then 10x2).
void plan_from_floats(const float* route, const float* speed, Plan* out);
void plan_to_floats(const Plan& p, float* route, float* speed);

}  // namespace cvla::dataset::detail
