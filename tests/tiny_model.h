// The small architecture the model tests use, so they run in seconds on one core.
#pragma once
#include <gtest/gtest.h>

#include "engine/model/config.h"

namespace cvla::testing {

inline model::ModelConfig tiny_model_config() {
  model::ModelConfig c;
  c.image_height = 32, c.image_width = 64;
  c.conv_channels = {8, 16};
  c.d_model = 32, c.n_heads = 2, c.n_layers = 2, c.d_ff = 64;
  c.state_hidden = 32, c.head_hidden = 32;
  c.lora_rank = 4, c.lora_alpha = 8;
  c.enc_hidden1 = 32, c.enc_hidden2 = 64, c.adaptor_hidden = 32;
  EXPECT_TRUE(c.finalize());
  return c;
}

}  // namespace cvla::testing
