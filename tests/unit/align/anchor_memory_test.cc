#include "core/align/anchor_memory.h"

#include <cmath>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "tests/unit/align/test_vectors.h"

namespace scfl::align {
namespace {

using testing::BitEqual;
using testing::RandomVector;

TEST(AnchorMemoryTest, StoresFloat32InOrder) {
  Rng rng(61);
  const Vector a0 = RandomVector(rng, 100);
  const Vector a1 = RandomVector(rng, 100);
  AnchorMemory memory;
  EXPECT_TRUE(memory.empty());
  EXPECT_EQ(memory.dimension(), 0);
  ASSERT_TRUE(memory.Add("urban", a0).ok());
  ASSERT_TRUE(memory.Add("suburban", a1).ok());
  EXPECT_EQ(memory.size(), 2);
  EXPECT_EQ(memory.dimension(), 100);
  EXPECT_EQ(memory.task(0), "urban");
  EXPECT_EQ(memory.task(1), "suburban");
  const Eigen::VectorXf f0 = a0.cast<float>();
  EXPECT_TRUE(BitEqual(memory.anchor(0), f0));
  EXPECT_TRUE(BitEqual(Vector(memory.AsMatrix().col(0)), Vector(f0.cast<Scalar>())));
  EXPECT_DOUBLE_EQ(memory.SquaredNorms()(1), memory.AsMatrix().col(1).squaredNorm());
  memory.Clear();
  EXPECT_EQ(memory.size(), 0);
  EXPECT_EQ(memory.dimension(), 0);
  EXPECT_TRUE(memory.Add("rural", Vector::Ones(7)).ok());  // a new dimension after Clear
}

TEST(AnchorMemoryTest, AddRejectsBadAnchors) {
  AnchorMemory memory;
  EXPECT_EQ(memory.Add("t", Vector()).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(memory.Add("t", Vector::Zero(4)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(memory.Add("t", Vector::Constant(4, 1e-60)).code(),  // zero in float32
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(memory.Add("t", Vector::Constant(4, 1e300)).code(), absl::StatusCode::kInvalidArgument);
  Vector nan = Vector::Ones(4);
  nan(2) = std::nan("");
  EXPECT_EQ(memory.Add("t", nan).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(memory.size(), 0);
  ASSERT_TRUE(memory.Add("t", Vector::Ones(4)).ok());
  EXPECT_EQ(memory.Add("t", Vector::Ones(5)).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(memory.size(), 1);
}

TEST(AnchorMemoryTest, RoundTripsBitExactly) {
  Rng rng(62);
  AnchorMemory memory;
  Vector odd = RandomVector(rng, 64);
  odd(0) = -0.0;
  odd(1) = std::numeric_limits<float>::denorm_min();
  odd(2) = std::numeric_limits<float>::max();
  ASSERT_TRUE(memory.Add("urban", odd).ok());
  ASSERT_TRUE(memory.Add("", RandomVector(rng, 64)).ok());
  ASSERT_TRUE(memory.Add(std::string("rural\0x", 7), 1e-3 * RandomVector(rng, 64)).ok());
  std::string bytes;
  memory.AppendTo(&bytes);
  std::string_view in = bytes;
  absl::StatusOr<AnchorMemory> back = AnchorMemory::Parse(&in);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_TRUE(in.empty());
  ASSERT_EQ(back->size(), 3);
  for (int j = 0; j < 3; ++j) {
    EXPECT_EQ(back->task(j), memory.task(j));
    EXPECT_TRUE(BitEqual(back->anchor(j), memory.anchor(j))) << "anchor " << j;
  }
  EXPECT_TRUE(BitEqual(back->AsMatrix(), memory.AsMatrix()));
  std::string again;
  back->AppendTo(&again);
  EXPECT_EQ(again, bytes);

  std::string empty_bytes;
  AnchorMemory().AppendTo(&empty_bytes);
  std::string_view empty_in = empty_bytes;
  absl::StatusOr<AnchorMemory> empty = AnchorMemory::Parse(&empty_in);
  ASSERT_TRUE(empty.ok()) << empty.status();
  EXPECT_TRUE(empty->empty());
}

TEST(AnchorMemoryTest, ParseRejectsDamagedRecords) {
  AnchorMemory memory;
  ASSERT_TRUE(memory.Add("urban", Vector::LinSpaced(10, 1.0, 2.0)).ok());
  std::string bytes;
  memory.AppendTo(&bytes);
  std::string_view truncated(bytes.data(), bytes.size() - 3);
  EXPECT_EQ(AnchorMemory::Parse(&truncated).status().code(), absl::StatusCode::kInvalidArgument);
  std::string wrong_tag = bytes;
  wrong_tag[wrong_tag.find("AnchorMemory")] = 'X';
  std::string_view in = wrong_tag;
  EXPECT_EQ(AnchorMemory::Parse(&in).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace scfl::align
