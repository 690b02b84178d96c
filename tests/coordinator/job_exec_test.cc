// Running one job in this process (worker/job_exec.h): unknown kinds, the noop record, and the
// process-level fault hooks read from (and stripped out of) the job's settings.
#include <gtest/gtest.h>

#include "worker/job_exec.h"

namespace cvla {
namespace {

TEST(JobExec, UnknownKindsAreErrorsAndFaultHooksAreStripped) {
  proto::Job j;
  j.id = "1:0";
  j.kind = "annotate";
  auto o = execute_job(j);
  EXPECT_FALSE(o.ok);
  EXPECT_EQ(o.error_class, "unknown_kind");
  EXPECT_NE(o.text.find("annotate"), std::string::npos);

  j.kind = "noop";  // the job's identity in an empty, valid record; no simulation
  j.suite = "smoke";
  j.route = 3;
  j.seed = 7;
  j.agent = "cruise";
  auto n = execute_job(j);
  ASSERT_TRUE(n.ok) << n.text;
  EXPECT_EQ(n.record["index"], 3);
  EXPECT_EQ(n.record["status"], "Perfect");
  EXPECT_EQ(n.record["criticvla"]["suite"], "smoke");
  EXPECT_EQ(n.record["criticvla"]["seed"], 7);

  j.kind = "route";
  j.route = 4;
  j.attempt = 2;
  j.settings = {{"sim.crash_worker", "1"}, {"sim.crash_worker_route", "4"}, {"sim.crash_worker_attempts", "2"},
                {"agent.speed", "6"}, {"sim.sleep_s", "0.5"}};
  auto h = fault_hooks(j);
  EXPECT_TRUE(h.crash);
  EXPECT_EQ(h.sleep_s, 0.5);
  EXPECT_FALSE(h.hang);
  j.attempt = 3;  // past crash_worker_attempts
  EXPECT_FALSE(fault_hooks(j).crash);
  j.attempt = 1;
  j.route = 5;  // another route
  EXPECT_FALSE(fault_hooks(j).crash);
  EXPECT_EQ(without_fault_hooks(j.settings), (std::map<std::string, std::string>{{"agent.speed", "6"}}));
  // A lost or doubled message is a faulty Link's job now (tests/protocol/faulty_link.h), not a
  // setting: sim.duplicate_result reaches the simulator, which refuses it as any unknown key.
  EXPECT_EQ(without_fault_hooks({{"sim.duplicate_result", "1"}}).size(), 1u);
}

}  // namespace
}  // namespace cvla
