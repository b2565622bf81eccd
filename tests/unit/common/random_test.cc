// Rng's serialisation: a stream saved mid-way (a Normal() spare pending included) and loaded
// continues with exactly the draws the original makes.
#include "core/common/random.h"

#include <string>

#include "gtest/gtest.h"

namespace scfl {
namespace {

TEST(RngStateTest, SaveLoadContinuesTheStreamExactly) {
  Rng a = Rng::Stream(7, "maddpg");
  for (int i = 0; i < 13; ++i) a.Next();
  a.Normal();  // leaves a spare pending: the next Normal() returns it without drawing
  const std::string bytes = a.Save();
  ASSERT_EQ(bytes.size(), Rng::kStateBytes);
  std::optional<Rng> b = Rng::Load(bytes);
  ASSERT_TRUE(b.has_value());
  EXPECT_TRUE(*b == a);
  EXPECT_EQ(b->Normal(), a.Normal());  // the spare
  for (int i = 0; i < 100; ++i) {
    ASSERT_EQ(b->Next(), a.Next());
    ASSERT_EQ(b->Normal(), a.Normal());
    ASSERT_EQ(b->UniformInt(1000), a.UniformInt(1000));
  }
}

TEST(RngStateTest, ASavedStreamDiffersFromAFreshOne) {
  Rng a = Rng::Stream(7, "kmeans");
  const Rng fresh = a;
  a.Next();
  std::optional<Rng> b = Rng::Load(a.Save());
  ASSERT_TRUE(b.has_value());
  EXPECT_FALSE(*b == fresh);
  Rng f = fresh;
  EXPECT_NE(b->Next(), f.Next());
}

TEST(RngStateTest, LoadRefusesBytesThatAreNotAState) {
  const std::string good = Rng(3).Save();
  EXPECT_FALSE(Rng::Load("").has_value());
  EXPECT_FALSE(Rng::Load(good.substr(1)).has_value());
  EXPECT_FALSE(Rng::Load(good + "x").has_value());
  std::string tag = good;
  tag[0] = 'x';
  EXPECT_FALSE(Rng::Load(tag).has_value());
  std::string flag = good;
  flag.back() = 2;
  EXPECT_FALSE(Rng::Load(flag).has_value());
  std::string zero = good;
  for (int i = 4; i < 36; ++i) zero[i] = 0;  // xoshiro's all-zero state never advances
  EXPECT_FALSE(Rng::Load(zero).has_value());
}

}  // namespace
}  // namespace scfl
