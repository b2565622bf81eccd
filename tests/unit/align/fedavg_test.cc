#include "core/align/fedavg.h"

#include <vector>

#include <gtest/gtest.h>

#include "tests/unit/align/test_vectors.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::RandomVector;
using testing::Vec2;

TEST(FedAvgTest, PlainMean) {
  std::vector<ClientUpdate> clients = {{.client_id = 2, .g = Vec2(3, 0), .num_samples = 1},
                                       {.client_id = 0, .g = Vec2(0, 6), .num_samples = 100},
                                       {.client_id = 1, .g = Vec2(-6, 3), .num_samples = 7}};
  absl::StatusOr<Aggregate> a = FedAvg(clients);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->client_ids, (std::vector<int>{0, 1, 2}));
  for (Scalar w : a->weights) EXPECT_SCALAR_EQ(w, 1.0 / 3.0);
  EXPECT_TRUE(a->cosines.empty());
  EXPECT_NEAR(a->g_agg(0), -1.0, 1e-15);
  EXPECT_NEAR(a->g_agg(1), 3.0, 1e-15);
}

TEST(FedAvgTest, SampleWeightedMean) {
  std::vector<ClientUpdate> clients = {{.client_id = 0, .g = Vec2(4, 0), .num_samples = 3},
                                       {.client_id = 1, .g = Vec2(0, 4), .num_samples = 1}};
  absl::StatusOr<Aggregate> a = FedAvg(clients, {.weight_by_samples = true});
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->weights, (std::vector<Scalar>{0.75, 0.25}));
  EXPECT_EQ(a->g_agg, Vec2(3, 1));
  clients[1].num_samples = 0;
  EXPECT_EQ(FedAvg(clients, {.weight_by_samples = true}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(FedAvg(clients).ok());  // counts are ignored by the plain mean
}

TEST(FedAvgTest, ArrivalOrderChangesNothing) {
  Rng rng(41);
  std::vector<ClientUpdate> clients;
  for (int id : {5, 1, 9, 4}) {
    clients.push_back({.client_id = id, .g = RandomVector(rng, 777), .num_samples = id + 10});
  }
  for (bool weighted : {false, true}) {
    absl::StatusOr<Aggregate> ref = FedAvg(clients, {.weight_by_samples = weighted});
    ASSERT_TRUE(ref.ok());
    std::vector<ClientUpdate> shuffled = {clients[2], clients[0], clients[3], clients[1]};
    absl::StatusOr<Aggregate> a = FedAvg(shuffled, {.weight_by_samples = weighted});
    ASSERT_TRUE(a.ok());
    EXPECT_TRUE(BitEqual(a->g_agg, ref->g_agg));
    EXPECT_EQ(a->weights, ref->weights);
  }
}

}  // namespace
}  // namespace scfl::align
