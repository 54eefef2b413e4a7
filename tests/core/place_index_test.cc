// The place index and sequence recognition on views made here: descriptors, distances,
// runs, and a route localised from its own odometry. How well they do on real frames is
// tests/eval/place_recognition_test.cc (Nordland across seasons).
#include "core/place_index.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "core/engine.h"
#include "core/place_sequence.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/test_util.h"

namespace ratslam {
namespace {

using ::ratslam::testing::IsOk;
using ::ratslam::testing::StatusIs;
using ::testing::HasSubstr;

std::vector<uint8_t> RandomView(std::mt19937& rng, size_t cells) {
  std::vector<uint8_t> v(cells);
  for (uint8_t& c : v) c = static_cast<uint8_t>(rng() % 256);
  return v;
}

TEST(PlaceDescriberTest, KeepsStructureAndLosesBrightnessAndContrast) {
  constexpr int kX = 30, kY = 10;  // patches of 8 leave smaller ones at the edges
  std::mt19937 rng(3);
  const std::vector<uint8_t> view = RandomView(rng, kX * kY);
  std::vector<uint8_t> dimmer(view.size());
  for (size_t i = 0; i < view.size(); ++i) dimmer[i] = static_cast<uint8_t>(20 + view[i] / 2);
  const PlaceDescriber describer(kX, kY, 8);
  std::vector<uint8_t> a(describer.size()), b(describer.size());
  describer.Describe(view, a);
  describer.Describe(dimmer, b);
  for (size_t i = 0; i < a.size(); ++i) EXPECT_NEAR(a[i], b[i], 2) << i;
  // And the structure is kept: another view's descriptor is far.
  std::vector<uint8_t> c(describer.size());
  describer.Describe(RandomView(rng, kX * kY), c);
  double differ = 0;
  for (size_t i = 0; i < a.size(); ++i) differ += std::abs(int{a[i]} - int{c[i]});
  EXPECT_GT(differ / a.size(), 20);
}

TEST(PlaceDescriberTest, AFlatViewIsMidGrey) {
  const std::vector<uint8_t> flat(32 * 16, 200);
  for (int patch : {0, 4, 8}) {
    const PlaceDescriber describer(32, 16, patch);
    std::vector<uint8_t> d(describer.size());
    describer.Describe(flat, d);
    for (uint8_t v : d) EXPECT_EQ(v, 128) << patch;
  }
}

TEST(PlaceIndexTest, DistancesAreTheMeanAbsoluteDifference) {
  std::mt19937 rng(5);
  for (size_t cells : {size_t{37}, size_t{512}, size_t{1000}}) {
    PlaceIndex index(cells);
    std::vector<std::vector<uint8_t>> stored;
    for (uint32_t i = 0; i < 20; ++i) {
      stored.push_back(RandomView(rng, cells));
      index.Add(stored.back(), Place{0, 0, static_cast<double>(i)});
    }
    const std::vector<uint8_t> query = RandomView(rng, cells);
    std::vector<float> out(index.size());
    index.Distances(query, out);
    for (uint32_t i = 0; i < index.size(); ++i) {
      double sad = 0;
      for (size_t k = 0; k < cells; ++k) sad += std::abs(int{query[k]} - int{stored[i][k]});
      EXPECT_FLOAT_EQ(out[i], static_cast<float>(sad / static_cast<double>(cells))) << cells << " " << i;
    }
  }
}

TEST(PlaceIndexTest, RunsKeepTheirPlacesInOrder) {
  PlaceIndex index(4);
  const std::vector<uint8_t> d(4, 1);
  index.Add(d, Place{0, 0, 0});
  index.Add(d, Place{0, 1, 0});  // a second session begins
  index.Add(d, Place{1, 0, 2});
  index.Add(d, Place{1, 1, 5});
  ASSERT_EQ(index.run_count(), 2u);
  EXPECT_THAT(std::vector<uint32_t>(index.run(0).begin(), index.run(0).end()), ::testing::ElementsAre(0, 2));
  EXPECT_THAT(std::vector<uint32_t>(index.run(1).begin(), index.run(1).end()), ::testing::ElementsAre(1, 3));
  EXPECT_EQ(index.rank(3), 1u);
  EXPECT_GT(index.bytes(), 4 * 4u);
}

// A straight route of `places` places 1 m apart, each with a view of its own, laid as one
// run; the experience of place i is i / 5.
struct Route {
  static constexpr size_t kCells = 32 * 16;
  std::vector<std::vector<uint8_t>> views;
  PlaceIndex index{kCells};
  ExperienceGraph graph;

  explicit Route(int places) {
    std::mt19937 rng(11);
    for (int e = 0; e < (places + 4) / 5; ++e) graph.AddExperience(Experience{});
    for (int i = 0; i < places; ++i) views.push_back(RandomView(rng, kCells));
    const PlaceDescriber describer(32, 16, 8);
    std::vector<uint8_t> d(kCells);
    for (int i = 0; i < places; ++i) {
      describer.Describe(views[static_cast<size_t>(i)], d);
      index.Add(d, Place{static_cast<uint32_t>(i / 5), 0, static_cast<double>(i)});
    }
  }

  // Place i's view with every cell moved by up to `noise` levels.
  std::vector<uint8_t> Seen(int i, int noise, std::mt19937& rng) const {
    std::vector<uint8_t> v = views[static_cast<size_t>(i)];
    for (uint8_t& c : v)
      c = static_cast<uint8_t>(std::clamp<int>(c + static_cast<int>(rng() % (2 * noise + 1)) - noise, 0, 255));
    return v;
  }
};

TEST(PlaceSequenceTest, ASequenceOfNoisyViewsFindsItsPlaceAndOneAloneDoesNotSuffice) {
  const Route route(200);
  RatSlamOptions options;
  PlaceRecognitionOptions& pr = *options.mutable_place_recognition();
  ASSERT_THAT(ValidateOptions(options), IsOk());
  PlaceSequenceMatcher matcher(pr);
  const PlaceDescriber describer(32, 16, pr.patch_size());
  PlaceHistory history;
  std::mt19937 rng(2);
  std::vector<uint8_t> d(Route::kCells);
  PlaceMatch match;
  for (int i = 50; i < 50 + pr.sequence_length(); ++i) {
    describer.Describe(route.Seen(i, 90, rng), d);
    matcher.Observe(route.index, d, i == 50 ? 0.0 : 1.0, history);
    matcher.Match(route.index, route.graph, history, &match);
    if (i < 50 + pr.localised_frames() - 1) {
      EXPECT_NE(match.status, PlaceStatus::kLocalised) << i;
    }
  }
  EXPECT_EQ(match.place, 50u + static_cast<uint32_t>(pr.sequence_length()) - 1);
  EXPECT_EQ(match.status, PlaceStatus::kLocalised);
  EXPECT_GT(match.confidence, pr.localised_confidence());
  EXPECT_EQ(match.frames, static_cast<uint32_t>(pr.sequence_length()));
  EXPECT_LE(match.ideal_score, match.score + 1e-4);
  EXPECT_LT(match.score, match.rival_score);
}

TEST(PlaceSequenceTest, OdometrySaysWhereEarlierFramesWereThroughStopsAndSpeedChanges) {
  const Route route(200);
  RatSlamOptions options;
  PlaceSequenceMatcher matcher(options.place_recognition());
  const PlaceDescriber describer(32, 16, 8);
  PlaceHistory history;
  std::mt19937 rng(4);
  std::vector<uint8_t> d(Route::kCells);
  // Stops at 120 for three frames, then skips every other place: a matcher that assumed one
  // place per frame would line these up wrongly.
  const std::vector<int> seen = {118, 119, 120, 120, 120, 120, 122, 124, 126, 128, 130, 132};
  PlaceMatch match;
  for (size_t k = 0; k < seen.size(); ++k) {
    describer.Describe(route.Seen(seen[k], 60, rng), d);
    matcher.Observe(route.index, d, k == 0 ? 0.0 : seen[k] - seen[k - 1], history);
  }
  matcher.Match(route.index, route.graph, history, &match);
  EXPECT_EQ(match.place, 132u);
  EXPECT_EQ(match.status, PlaceStatus::kLocalised);
}

// A drive of `frames` random views, one metre apart, localised against `route`: how many
// frames were called localised; `each` sees every frame's match.
template <typename Each>
int LocalisedOnViewsNeverSeen(const Route& route, uint32_t seed, int frames, Each each) {
  RatSlamOptions options;
  PlaceSequenceMatcher matcher(options.place_recognition());
  const PlaceDescriber describer(32, 16, 8);
  PlaceHistory history;
  std::mt19937 rng(seed);
  std::vector<uint8_t> d(Route::kCells);
  PlaceMatch match;
  int localised = 0;
  for (int k = 0; k < frames; ++k) {
    describer.Describe(RandomView(rng, Route::kCells), d);
    matcher.Observe(route.index, d, 1.0, history);
    matcher.Match(route.index, route.graph, history, &match);
    each(match);
    localised += match.status == PlaceStatus::kLocalised;
  }
  return localised;
}

// A drive through places the map never saw is rarely called localised: each frame's
// nearest place is noise, and so is the sequence of them. Rarely, not never: the
// uniqueness test compares the best with its rival, not with chance (docs/localisation.md
// gives the rate on real frames).
TEST(PlaceSequenceTest, ViewsTheMapNeverSawAreRarelyLocalised) {
  constexpr int kFrames = 400;
  EXPECT_LE(LocalisedOnViewsNeverSeen(Route(200), 99, kFrames, [](const PlaceMatch&) {}), kFrames * 3 / 100);
}

// On a map so short that every place is in the best one's neighbourhood there is no rival
// to compare with: that is no evidence, and views it never saw are not localised.
TEST(PlaceSequenceTest, AMapTooShortForARivalIsNoEvidence) {
  EXPECT_EQ(LocalisedOnViewsNeverSeen(Route(15), 5, 100, [](const PlaceMatch& m) { EXPECT_EQ(m.rival, kNoId); }), 0);
}

// Ranked answers: best first, each outside the neighbourhood of every one before it along
// its run, places without a score left out, no more than asked for.
TEST(RankPlacesTest, DistinctAnswersBestFirst) {
  const Route route(40);  // one run, places 0-39 in order
  std::vector<float> scores(40, 5.0f);
  scores[10] = 0.0f;
  scores[11] = 0.5f;  // beside 10: the same answer again
  scores[30] = 1.0f;
  scores[20] = std::numeric_limits<float>::infinity();
  scores[25] = 1.0f;  // ties with 30: the lower id first
  EXPECT_EQ(RankPlaces(route.index, scores, 2, 3), (std::vector<uint32_t>{10, 25, 30}));
  const std::vector<uint32_t> all = RankPlaces(route.index, scores, 2, 100);
  // After 10, 25, 30: the places at 5.0 in id order, each more than 2 from all before.
  EXPECT_EQ(all, (std::vector<uint32_t>{10, 25, 30, 0, 3, 6, 13, 16, 19, 22, 33, 36, 39}));
  for (size_t a = 0; a < all.size(); ++a) {
    for (size_t b = a + 1; b < all.size(); ++b)
      EXPECT_GT(std::abs(static_cast<int>(all[a]) - static_cast<int>(all[b])), 2);
  }
  EXPECT_TRUE(RankPlaces(route.index, scores, 2, 0).empty());
}

// A mapping session's recent places are no candidates, in the run it lays and in the ones
// it laid before (a run that paused on a route the index holds: Engine::LayPlace), however
// many runs back the recent stretch began.
TEST(PlaceSequenceTest, TheSessionsRecentPlacesInAnyOfItsRunsAreNoCandidates) {
  Route route(60);  // run 0: an earlier drive
  std::mt19937 rng(4);
  const PlaceDescriber describer(32, 16, 8);
  std::vector<uint8_t> d(Route::kCells);
  while (route.graph.size() < 16) route.graph.AddExperience(Experience{});
  // This session's: run 1 from 60 m, run 2 from 70 m, run 3 (the current one) from 75 m.
  for (int i = 60; i < 80; ++i) {
    route.views.push_back(RandomView(rng, Route::kCells));
    describer.Describe(route.views.back(), d);
    const uint32_t run = i < 70 ? 1 : i < 75 ? 2 : 3;
    route.index.Add(d, Place{static_cast<uint32_t>(i / 5), run, static_cast<double>(i)});
  }
  // And the earlier drive's run goes on beyond the session's (another client's, say).
  describer.Describe(RandomView(rng, Route::kCells), d);
  const uint32_t other = route.index.Add(d, Place{15, 0, 90.0});
  ASSERT_EQ(route.index.run_count(), 4u);
  RatSlamOptions options;
  const PlaceRecognitionOptions& pr = options.place_recognition();
  PlaceSequenceMatcher matcher(pr);
  PlaceHistory history;
  for (int i = 80 - pr.sequence_length(); i < 80; ++i) {
    describer.Describe(route.Seen(i, 30, rng), d);
    matcher.Observe(route.index, d, history.count == 0 ? 0.0 : 1.0, history);
  }
  PlaceMatch match;
  matcher.Match(route.index, route.graph, history, &match);
  EXPECT_EQ(match.place, 79u) << "a sequence recognises itself";
  const std::vector<uint32_t> earlier = {1, 2};
  matcher.Match(route.index, route.graph, history, &match, PlaceExclusion{3, earlier, 65.0});
  EXPECT_LT(match.place, route.index.size());
  EXPECT_FALSE(match.place >= 66 && match.place < 80) << match.place;
  for (uint32_t place = 66; place < 80; ++place) EXPECT_TRUE(std::isinf(matcher.scores()[place])) << place;
  EXPECT_TRUE(std::isfinite(matcher.scores()[65]));
  EXPECT_TRUE(std::isfinite(matcher.scores()[other])) << "another drive's places are candidates";
  // Runs the index does not hold (a restored session's, say) exclude nothing more.
  const std::vector<float> scores(matcher.scores().begin(), matcher.scores().end());
  const std::vector<uint32_t> with_unknown = {1, 2, 7, 9};
  matcher.Match(route.index, route.graph, history, &match, PlaceExclusion{3, with_unknown, 65.0});
  EXPECT_EQ(std::vector<float>(matcher.scores().begin(), matcher.scores().end()), scores);
}

TEST(PlaceSequenceTest, PlacesAddedAfterAFrameCountAsThatFramesMean) {
  Route route(40);
  RatSlamOptions options;
  PlaceSequenceMatcher matcher(options.place_recognition());
  PlaceHistory history;
  std::vector<uint8_t> d(Route::kCells, 128);
  matcher.Observe(route.index, d, 0, history);
  route.index.Add(d, Place{7, 0, 40});  // another client maps on meanwhile
  PlaceMatch match;
  matcher.Match(route.index, route.graph, history, &match);
  EXPECT_LT(match.place, route.index.size());
  EXPECT_TRUE(std::isfinite(match.score));
}

}  // namespace
}  // namespace ratslam
