#include "core/baselines/placement.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "gtest/gtest.h"
#include "tests/unit/baselines/blobs.h"

namespace scfl::baselines {
namespace {

using Matrix = Eigen::MatrixXd;
using Scalar = double;
using Vector = Eigen::VectorXd;

using testing::GaussianBlobs;

// The position after one action, as the environment moves a UAV (no clipping needed here).
Vector Apply(const Vector& position, int action, const MoveSteps& steps) {
  Vector next = position;
  switch (action) {
    case kPlusX: next(0) += steps.horizontal; break;
    case kMinusX: next(0) -= steps.horizontal; break;
    case kPlusY: next(1) += steps.horizontal; break;
    case kMinusY: next(1) -= steps.horizontal; break;
    case kPlusH: next(2) += steps.vertical; break;
    case kMinusH: next(2) -= steps.vertical; break;
    default: break;
  }
  return next;
}

// Moves needed on one axis: the least n with |e| - n step <= step / 2.
int MovesNeeded(Scalar error, Scalar step) {
  return std::max(0, static_cast<int>(std::ceil((std::abs(error) - 0.5 * step) / step)));
}

TEST(PlacementTest, TargetsAreBlobCentresAtHundredMetres) {
  Matrix centres(2, 4);
  centres << 300.0, 1500.0, 800.0, 1750.0,  //
      450.0, 250.0, 1600.0, 1300.0;
  Rng data_rng(21);
  const Matrix users = GaussianBlobs(centres, 150, 20.0, data_rng);
  Rng rng(4);
  absl::StatusOr<Matrix> targets = PlaceUavs(users, 4, 100.0, AreaBounds{}, rng);
  ASSERT_TRUE(targets.ok()) << targets.status();
  ASSERT_EQ(targets->rows(), 3);
  ASSERT_EQ(targets->cols(), 4);
  std::vector<bool> used(4, false);
  for (int c = 0; c < 4; ++c) {
    int hits = 0;
    for (int j = 0; j < 4; ++j) {
      if ((targets->col(j).head<2>() - centres.col(c)).norm() < 5.0 && !used[j]) {
        used[j] = true;
        ++hits;
      }
    }
    EXPECT_EQ(hits, 1) << "centre " << c;
  }
  for (int j = 0; j < 4; ++j) EXPECT_EQ((*targets)(2, j), 100.0);
}

TEST(PlacementTest, TargetsAreClippedIntoTheArea) {
  Matrix centres(2, 2);
  centres << 200.0, 1500.0,  //
      200.0, 1500.0;
  Rng data_rng(1);
  const Matrix users = GaussianBlobs(centres, 50, 10.0, data_rng);
  AreaBounds area;
  area.x_max = 1000.0;
  area.y_max = 1200.0;
  Rng rng(2);
  absl::StatusOr<Matrix> targets = PlaceUavs(users, 2, 150.0, area, rng);
  ASSERT_TRUE(targets.ok());
  const int far = (*targets)(0, 0) > (*targets)(0, 1) ? 0 : 1;
  EXPECT_EQ((*targets)(0, far), 1000.0);
  EXPECT_EQ((*targets)(1, far), 1200.0);
  EXPECT_NEAR((*targets)(0, 1 - far), 200.0, 5.0);
  EXPECT_EQ((*targets)(2, 0), 120.0);  // altitude clipped to H_max
  EXPECT_EQ((*targets)(2, 1), 120.0);
}

TEST(PlacementTest, RejectsTooFewUsers) {
  Rng rng(0);
  EXPECT_FALSE(PlaceUavs(Matrix::Zero(2, 3), 4, 100.0, AreaBounds{}, rng).ok());
  EXPECT_FALSE(PlaceUavs(Matrix::Zero(3, 8), 4, 100.0, AreaBounds{}, rng).ok());
  EXPECT_FALSE(PlaceUavs(Matrix::Zero(2, 8), 0, 100.0, AreaBounds{}, rng).ok());
}

// UAVs at x = 0 and 10, targets at x = 9 and 20: greedy would take (10 -> 9) then (0 -> 20), total 21;
// the optimum is (0 -> 9), (10 -> 20), total 19.
TEST(PlacementTest, MatchingMinimisesTotalDistance) {
  Matrix positions = Matrix::Zero(3, 2);
  positions(0, 1) = 10.0;
  Matrix targets = Matrix::Zero(3, 2);
  targets(0, 0) = 20.0;
  targets(0, 1) = 9.0;
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(positions, targets);
  ASSERT_TRUE(match.ok());
  EXPECT_EQ(*match, (std::vector<int>{1, 0}));
}

TEST(PlacementTest, ExhaustiveMatchingBeatsEveryRandomPermutation) {
  Rng rng(17);
  constexpr int kN = 6;
  Matrix positions(3, kN), targets(3, kN);
  for (int i = 0; i < kN; ++i) {
    positions.col(i) << rng.Uniform(0, 2000), rng.Uniform(0, 2000), rng.Uniform(80, 120);
    targets.col(i) << rng.Uniform(0, 2000), rng.Uniform(0, 2000), 100.0;
  }
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(positions, targets);
  ASSERT_TRUE(match.ok());
  auto cost = [&](const std::vector<int>& perm) {
    Scalar c = 0.0;
    for (int i = 0; i < kN; ++i) c += (positions.col(i) - targets.col(perm[i])).norm();
    return c;
  };
  std::vector<int> perm(kN);
  std::iota(perm.begin(), perm.end(), 0);
  do {
    EXPECT_LE(cost(*match), cost(perm) + 1e-9);
  } while (std::next_permutation(perm.begin(), perm.end()));
}

TEST(PlacementTest, GreedyMatchingForManyUavsIsAPermutation) {
  Rng rng(5);
  constexpr int kN = 12;
  Matrix positions(3, kN), targets(3, kN);
  for (int i = 0; i < kN; ++i) {
    positions.col(i) << rng.Uniform(0, 2000), rng.Uniform(0, 2000), 100.0;
    // Target i sits 1 m from UAV i, so the greedy answer is the identity.
    targets.col(i) = positions.col(i) + Vector::Constant(3, 1.0 / std::sqrt(3.0));
  }
  std::vector<int> order(kN);
  std::iota(order.begin(), order.end(), 0);
  std::reverse(order.begin(), order.end());
  Matrix shuffled(3, kN);
  for (int i = 0; i < kN; ++i) shuffled.col(i) = targets.col(order[i]);
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(positions, shuffled);
  ASSERT_TRUE(match.ok());
  for (int i = 0; i < kN; ++i) EXPECT_EQ(order[(*match)[i]], i);
}

TEST(PlacementTest, ActionRuleTakesTheLargestErrorAxisFirst) {
  Vector position(3), target(3);
  position << 500.0, 500.0, 90.0;
  target << 537.0, 462.0, 100.0;
  EXPECT_EQ(MoveTowardTarget(position, target), kMinusY);  // |dy| = 38 > |dx| = 37 > |dh| = 10
  target << 537.0, 530.0, 100.0;
  EXPECT_EQ(MoveTowardTarget(position, target), kPlusX);
  target << 504.0, 496.0, 70.0;
  EXPECT_EQ(MoveTowardTarget(position, target), kMinusH);
  target << 504.9, 495.1, 92.4;  // every axis within half a step
  EXPECT_EQ(MoveTowardTarget(position, target), kHover);
}

TEST(PlacementTest, ActionRuleReachesTargetsInTheExpectedNumberOfSteps) {
  Rng rng(99);
  const MoveSteps steps;
  for (int trial = 0; trial < 200; ++trial) {
    Vector position(3), target(3);
    position << rng.Uniform(0, 2000), rng.Uniform(0, 2000), rng.Uniform(80, 120);
    target << rng.Uniform(0, 2000), rng.Uniform(0, 2000), 100.0;
    const int expected = MovesNeeded(target(0) - position(0), steps.horizontal) +
                         MovesNeeded(target(1) - position(1), steps.horizontal) +
                         MovesNeeded(target(2) - position(2), steps.vertical);
    int moves = 0;
    while (MoveTowardTarget(position, target, steps) != kHover) {
      position = Apply(position, MoveTowardTarget(position, target, steps), steps);
      ++moves;
      ASSERT_LE(moves, expected) << "trial " << trial;
    }
    EXPECT_EQ(moves, expected) << "trial " << trial;
    EXPECT_LE(std::abs(target(0) - position(0)), 0.5 * steps.horizontal);
    EXPECT_LE(std::abs(target(1) - position(1)), 0.5 * steps.horizontal);
    EXPECT_LE(std::abs(target(2) - position(2)), 0.5 * steps.vertical);
  }
}

TEST(PlacementTest, SwarmFliesToDistinctCentroidsAndHovers) {
  Matrix centres(2, 4);
  centres << 300.0, 1500.0, 800.0, 1750.0,  //
      450.0, 250.0, 1600.0, 1300.0;
  Rng data_rng(8);
  const Matrix users = GaussianBlobs(centres, 100, 20.0, data_rng);
  Rng rng(3);
  absl::StatusOr<Matrix> targets = PlaceUavs(users, 4, 100.0, AreaBounds{}, rng);
  ASSERT_TRUE(targets.ok());
  Matrix positions(3, 4);  // SPEC 1 default start
  positions << 500.0, 1500.0, 500.0, 1500.0,  //
      500.0, 500.0, 1500.0, 1500.0,             //
      100.0, 100.0, 100.0, 100.0;
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(positions, *targets);
  ASSERT_TRUE(match.ok());
  std::vector<int> sorted = *match;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(sorted, (std::vector<int>{0, 1, 2, 3}));
  int budget = 0;
  for (int i = 0; i < 4; ++i) {
    const Vector e = targets->col((*match)[i]) - positions.col(i);
    budget = std::max(budget, MovesNeeded(e(0), 10.0) + MovesNeeded(e(1), 10.0) +
                                  MovesNeeded(e(2), 5.0));
  }
  const MoveSteps steps;
  for (int t = 0; t < budget; ++t) {
    const std::vector<int> actions = StaticKMeansActions(positions, *targets, *match, steps);
    for (int i = 0; i < 4; ++i) positions.col(i) = Apply(positions.col(i), actions[i], steps);
  }
  const std::vector<int> actions = StaticKMeansActions(positions, *targets, *match, steps);
  EXPECT_EQ(actions, (std::vector<int>(4, kHover)));
  for (int i = 0; i < 4; ++i) {
    const Vector e = targets->col((*match)[i]) - positions.col(i);
    EXPECT_LE(std::abs(e(0)), 5.0);
    EXPECT_LE(std::abs(e(1)), 5.0);
    EXPECT_LE(std::abs(e(2)), 2.5);
  }
}

// The whole baseline on the real environment: targets from the episode's users, flown to with env
// actions, then hovered at (the targets stay fixed for the episode while the users move).
TEST(PlacementTest, StaticKMeansOnTheSwarmEnv) {
  env::SwarmConfig config;
  absl::StatusOr<env::SwarmEnv> swarm = env::SwarmEnv::Create(config);
  ASSERT_TRUE(swarm.ok()) << swarm.status();
  env::PhaseSpec phase;
  phase.users.layout = env::UserLayout::kUrban;
  ASSERT_TRUE(swarm->Reset(env::EpisodeSeed(1, 0), phase).ok());
  Rng rng = Rng::Stream(1, "kmeans");
  absl::StatusOr<Matrix> targets =
      PlaceUavs(swarm->users().positions(), config.num_uavs, 100.0, BoundsOf(config), rng);
  ASSERT_TRUE(targets.ok());
  absl::StatusOr<std::vector<int>> match = MatchUavsToTargets(swarm->uav_positions(), *targets);
  ASSERT_TRUE(match.ok());
  const MoveSteps steps = StepsOf(config);
  int budget = 0;
  for (int i = 0; i < config.num_uavs; ++i) {
    const Vector e = targets->col((*match)[i]) - swarm->uav_positions().col(i);
    budget = std::max(budget, MovesNeeded(e(0), steps.horizontal) +
                                  MovesNeeded(e(1), steps.horizontal) +
                                  MovesNeeded(e(2), steps.vertical));
  }
  ASSERT_LT(budget, config.horizon);
  int collisions = 0;
  for (int t = 0; t < budget; ++t) {
    absl::StatusOr<const env::StepResult*> result = swarm->Step(
        StaticKMeansActions(swarm->uav_positions(), *targets, *match, steps));
    ASSERT_TRUE(result.ok());
    collisions += (*result)->violations_collision + (*result)->violations_boundary;
  }
  EXPECT_EQ(collisions, 0);
  EXPECT_EQ(StaticKMeansActions(swarm->uav_positions(), *targets, *match, steps),
            std::vector<int>(config.num_uavs, kHover));
  for (int i = 0; i < config.num_uavs; ++i) {
    EXPECT_EQ(swarm->uav_positions()(2, i), 100.0);
    const Vector e = targets->col((*match)[i]) - swarm->uav_positions().col(i);
    EXPECT_LE(std::abs(e(0)), 0.5 * steps.horizontal);
    EXPECT_LE(std::abs(e(1)), 0.5 * steps.horizontal);
  }
}

}  // namespace
}  // namespace scfl::baselines
