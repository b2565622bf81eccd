#include "core/align/cosine_aggregation.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "tests/unit/align/test_vectors.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::RandomVector;
using testing::Vec2;
using scfl::testing::Tol;

TEST(CosineAggregationTest, IdenticalClientsGetEqualWeights) {
  Rng rng(31);
  const Vector g = RandomVector(rng, 400);
  std::vector<ClientUpdate> clients;
  for (int id : {3, 0, 2, 1}) clients.push_back({.client_id = id, .g = g});
  absl::StatusOr<Aggregate> a = CosineAggregate(clients);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->client_ids, (std::vector<int>{0, 1, 2, 3}));
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(a->weights[i], a->weights[0]);
    EXPECT_NEAR(a->weights[i], 0.25, 1e-15);
    EXPECT_NEAR(a->cosines[i], 1.0, 1e-14);
  }
  EXPECT_LE((a->g_agg - g).norm(), 1e-14 * g.norm());
}

TEST(CosineAggregationTest, OpposedClientGetsTheFloor) {
  // Three clients send g, one sends -g: g_avg = g / 2, cos = (1, 1, 1, -1),
  // omega = (1, 1, 1, delta), g_agg = (3 - delta) / (3 + delta) g.
  Rng rng(32);
  const Vector g = RandomVector(rng, 300);
  std::vector<ClientUpdate> clients = {{.client_id = 0, .g = g},
                                       {.client_id = 1, .g = g},
                                       {.client_id = 2, .g = -g},
                                       {.client_id = 3, .g = g}};
  const Scalar delta = 0.01;
  absl::StatusOr<Aggregate> a = CosineAggregate(clients, {.delta = delta});
  ASSERT_TRUE(a.ok()) << a.status();
  // float32: 16 eps = 1e-6 relative (eps = 6e-8). A cosine is a dot product and two norms over
  // P = 300 floats, each summed to a few eps, and the weights and g_agg a few roundings more
  // (g_avg = g / 2 is exact); the floor not applied or not normalised is off by > 1e-2.
  const double rel = Tol(0, 1e-6);
  EXPECT_NEAR(a->cosines[2], -1.0, Tol(1e-14, rel));
  // omega_2 = delta before normalising
  EXPECT_NEAR(a->weights[2] / a->weights[0], delta, Tol(1e-14, rel * delta));
  EXPECT_NEAR(a->weights[0], 1.0 / (3.0 + delta), Tol(1e-14, rel / 3));
  EXPECT_NEAR(a->weights[2], delta / (3.0 + delta), Tol(1e-14, rel * delta / 3));
  EXPECT_LE((a->g_agg - (3.0 - delta) / (3.0 + delta) * g).norm(), Tol(1e-13, rel) * g.norm());
}

TEST(CosineAggregationTest, HandComputedTwoDimensionalCase) {
  // g = (2, 0), (0, 1), (-1, 0): g_avg = (1/3, 1/3); cos = (1/sqrt2, 1/sqrt2, -1/sqrt2);
  // omega = (1/sqrt2, 1/sqrt2, delta).
  std::vector<ClientUpdate> clients = {{.client_id = 7, .g = Vec2(0, 1)},
                                       {.client_id = 2, .g = Vec2(2, 0)},
                                       {.client_id = 9, .g = Vec2(-1, 0)}};
  absl::StatusOr<Aggregate> a = CosineAggregate(clients);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->client_ids, (std::vector<int>{2, 7, 9}));
  // The exact values, in double (delta is the default's 0.01 as Scalar). float32: 8 eps
  // (eps = 6e-8) relative to each value: two-dimensional dot products and norms, a sum of three
  // weights and the divisions round a few times each; a cosine without the norms or a weight not
  // normalised is off by > 1e-2.
  const double c = 1.0 / std::sqrt(2.0);
  const double delta = Scalar{0.01};
  const double sum = 2.0 * c + delta;
  const auto tol = [](double x) { return Tol(1e-15, 8 * 6e-8 * std::abs(x)); };
  EXPECT_NEAR(a->cosines[0], c, tol(c));
  EXPECT_NEAR(a->cosines[1], c, tol(c));
  EXPECT_NEAR(a->cosines[2], -c, tol(c));
  EXPECT_NEAR(a->weights[0], c / sum, tol(c / sum));
  EXPECT_NEAR(a->weights[2], delta / sum, tol(delta / sum));
  EXPECT_NEAR(a->g_agg(0), (2.0 * c - delta) / sum, tol((2.0 * c - delta) / sum));
  EXPECT_NEAR(a->g_agg(1), c / sum, tol(c / sum));
}

TEST(CosineAggregationTest, ArrivalOrderChangesNothing) {
  Rng rng(33);
  std::vector<ClientUpdate> clients;
  for (int id : {40, 3, 17, 8, 25}) {
    clients.push_back({.client_id = id, .g = RandomVector(rng, 1000) + 0.3 * Vector::Ones(1000)});
  }
  absl::StatusOr<Aggregate> ref = CosineAggregate(clients);
  ASSERT_TRUE(ref.ok()) << ref.status();
  EXPECT_TRUE(std::is_sorted(ref->client_ids.begin(), ref->client_ids.end()));
  for (int trial = 0; trial < 10; ++trial) {
    for (int n = static_cast<int>(clients.size()) - 1; n > 0; --n) {
      std::swap(clients[n], clients[rng.UniformInt(n + 1)]);
    }
    absl::StatusOr<Aggregate> a = CosineAggregate(clients);
    ASSERT_TRUE(a.ok());
    EXPECT_TRUE(BitEqual(a->g_agg, ref->g_agg)) << "trial " << trial;
    EXPECT_EQ(a->weights, ref->weights);
    EXPECT_EQ(a->cosines, ref->cosines);
    EXPECT_EQ(a->client_ids, ref->client_ids);
  }
}

TEST(CosineAggregationTest, DegenerateCases) {
  const Scalar delta = 0.01;
  // A zero client: cosine 0, omega = delta; it adds nothing but keeps its share.
  {
    std::vector<ClientUpdate> clients = {{.client_id = 0, .g = Vec2(1, 1)},
                                         {.client_id = 1, .g = Vec2(0, 0)}};
    absl::StatusOr<Aggregate> a = CosineAggregate(clients);
    ASSERT_TRUE(a.ok()) << a.status();
    EXPECT_EQ(a->cosines[1], 0.0);
    // float32: 8 eps (eps = 6e-8) relative, the two-dimensional cosine, sum and divisions
    // rounding a few times (delta as Scalar, the references in double from it).
    EXPECT_NEAR(a->weights[1], delta / (1.0 + delta), Tol(1e-15, 8 * 6e-8 * delta));
    EXPECT_NEAR(a->g_agg(0), 1.0 / (1.0 + delta), Tol(1e-15, 8 * 6e-8));
  }
  // Exactly cancelling clients: g_avg = 0, equal weights, g_agg = g_avg = 0.
  {
    std::vector<ClientUpdate> clients = {{.client_id = 0, .g = Vec2(1, -2)},
                                         {.client_id = 1, .g = Vec2(-1, 2)}};
    absl::StatusOr<Aggregate> a = CosineAggregate(clients);
    ASSERT_TRUE(a.ok()) << a.status();
    EXPECT_EQ(a->weights, (std::vector<Scalar>{0.5, 0.5}));
    EXPECT_EQ(a->g_agg, Vec2(0, 0));
  }
  // All clients zero.
  {
    std::vector<ClientUpdate> clients = {{.client_id = 0, .g = Vec2(0, 0)},
                                         {.client_id = 5, .g = Vec2(0, 0)}};
    absl::StatusOr<Aggregate> a = CosineAggregate(clients);
    ASSERT_TRUE(a.ok()) << a.status();
    EXPECT_EQ(a->weights, (std::vector<Scalar>{0.5, 0.5}));
    EXPECT_EQ(a->g_agg, Vec2(0, 0));
  }
}

TEST(CosineAggregationTest, RejectsBadInput) {
  const auto code = [](const std::vector<ClientUpdate>& c, Scalar delta = 0.01) {
    return CosineAggregate(c, {.delta = delta}).status().code();
  };
  EXPECT_EQ(code({}), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vec2(1, 0)}, {.client_id = 1, .g = Vec2(0, 1)}}),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vec2(1, 0)}, {.client_id = 2, .g = Vector::Ones(3)}}),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vec2(std::nan(""), 0)}}),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vector()}}), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vec2(1, 0)}}, 0.0), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(code({{.client_id = 1, .g = Vec2(1, 0)}}, 1.5), absl::StatusCode::kInvalidArgument);
}

TEST(CosineTest, ValuesAndZeroConvention) {
  EXPECT_DOUBLE_EQ(Cosine(Vec2(1, 0), Vec2(0, 3)), 0.0);
  EXPECT_DOUBLE_EQ(Cosine(Vec2(2, 0), Vec2(-5, 0)), -1.0);
  EXPECT_EQ(Cosine(Vec2(0, 0), Vec2(1, 1)), 0.0);
}

}  // namespace
}  // namespace scfl::align
