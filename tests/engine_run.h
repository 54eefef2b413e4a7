// An engine that a test drives frame by frame (its map, one agent, every frame's result),
// and the same run restored through bytes, as a store keeps a map and an agent: for the
// core's and the simulator's engine tests alike.
#ifndef RATSLAM_TESTS_ENGINE_RUN_H_
#define RATSLAM_TESTS_ENGINE_RUN_H_

#include <cstddef>
#include <memory>
#include <utility>
#include <vector>

#include "core/agent.h"
#include "core/engine.h"
#include "core/map.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam::testing {

struct EngineRun {
  std::unique_ptr<Engine> engine;
  std::unique_ptr<Map> map;
  Agent agent;
  std::vector<FrameResult> results;
};

inline EngineRun StartEngineRun(const RatSlamOptions& options) {
  EngineRun run;
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  EXPECT_THAT(engine, IsOk());
  if (!engine.ok()) return run;
  run.engine = std::move(*engine);
  run.map = run.engine->NewMap();
  run.agent = run.engine->NewAgent();
  return run;
}

// Steps frames [from, to) of `frames` (anything with Get(i) giving a Frame).
template <class Frames>
void StepFrames(EngineRun& run, const Frames& frames, size_t from, size_t to) {
  for (size_t i = from; i < to; ++i) {
    FrameResult r;
    ASSERT_THAT(run.engine->Step(*run.map, run.agent, frames.Get(i), &r), IsOk()) << i;
    run.results.push_back(r);
  }
}

// A new run continuing `run` from its map and agent serialised and parsed back; its
// results start empty.
inline EngineRun RestoredThroughBytes(const EngineRun& run) {
  v1::MapSnapshot map_copy;
  EXPECT_TRUE(map_copy.ParseFromString(run.map->ToSnapshot().SerializeAsString()));
  v1::AgentState agent_copy;
  EXPECT_TRUE(agent_copy.ParseFromString(AgentToState(run.agent).SerializeAsString()));
  EngineRun restored = StartEngineRun(map_copy.options());
  absl::StatusOr<std::unique_ptr<Map>> map = Map::FromSnapshot(map_copy);
  EXPECT_THAT(map, IsOk());
  if (!map.ok()) return restored;
  restored.map = std::move(*map);
  absl::StatusOr<Agent> agent =
      AgentFromState(agent_copy, map_copy.options(), restored.map->templates().size(), restored.map->graph().size());
  EXPECT_THAT(agent, IsOk());
  if (agent.ok()) restored.agent = std::move(*agent);
  return restored;
}

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_ENGINE_RUN_H_
