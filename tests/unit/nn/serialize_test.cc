#include "core/nn/serialize.h"

#include <bit>
#include <cstring>
#include <limits>

#include <gtest/gtest.h>

#include "core/common/random.h"

namespace scfl::nn {
namespace {

template <typename V>
bool BitEqual(const V& a, const V& b) {
  return a.size() == b.size() &&
         std::memcmp(a.data(), b.data(), sizeof(typename V::Scalar) * a.size()) == 0;
}

Eigen::VectorXd SpecialAndRandomDoubles() {
  using L = std::numeric_limits<double>;
  std::vector<double> values = {0.0, -0.0, L::denorm_min(), -L::denorm_min(), L::min() / 3,
                                L::infinity(), -L::infinity(), L::max(), L::lowest(), L::epsilon(),
                                L::quiet_NaN(), 1.0, -1.0};
  Rng rng(123);
  for (int i = 0; i < 200; ++i) values.push_back(std::bit_cast<double>(rng.Next()));  // any bits
  for (int i = 0; i < 100; ++i) values.push_back(rng.Normal());
  return Eigen::Map<const Eigen::VectorXd>(values.data(), values.size());
}

TEST(SerializeTest, DoublesRoundTripBitExactly) {
  const Eigen::VectorXd v = SpecialAndRandomDoubles();
  std::string buf;
  AppendDoubles(&buf, v);
  std::string_view in = buf;
  absl::StatusOr<Eigen::VectorXd> out = ReadDoubles(&in);
  ASSERT_TRUE(out.ok()) << out.status();
  EXPECT_TRUE(BitEqual(v, *out));
  EXPECT_TRUE(in.empty());
}

TEST(SerializeTest, NetworkVectorRoundTripsBitExactlyAsDoubles) {
  // Scalar values (float32) widen exactly on write and narrow back exactly, specials included
  // (NaN stays NaN); the item is the same 'v' item a double vector writes.
  using L = std::numeric_limits<Scalar>;
  std::vector<Scalar> values = {0, -0.0f, L::denorm_min(), L::min(), L::infinity(),
                                -L::infinity(), L::max(), L::lowest(), L::epsilon(), 1, -1};
  Rng rng(124);
  for (int i = 0; i < 200; ++i) values.push_back(static_cast<Scalar>(rng.Normal()));
  const Vector v = Eigen::Map<const Vector>(values.data(), values.size());
  std::string buf;
  AppendVector(&buf, v);
  EXPECT_EQ(buf.size(), 10u + 8u * values.size());
  std::string_view in = buf;
  absl::StatusOr<Vector> out = ReadVector(&in);
  ASSERT_TRUE(out.ok()) << out.status();
  EXPECT_TRUE(BitEqual(v, *out));
  std::string_view as_doubles = buf;
  absl::StatusOr<Eigen::VectorXd> wide = ReadDoubles(&as_doubles);
  ASSERT_TRUE(wide.ok());
  EXPECT_TRUE(BitEqual(Eigen::VectorXd(v.cast<double>()), *wide));
  // A NaN survives as a NaN.
  std::string nan_buf;
  AppendVector(&nan_buf, Vector::Constant(1, L::quiet_NaN()));
  std::string_view nan_in = nan_buf;
  EXPECT_TRUE(std::isnan((*ReadVector(&nan_in))(0)));
}

TEST(SerializeTest, ReadVectorRefusesAFiniteDoubleBeyondTheScalarRange) {
  if (sizeof(Scalar) == sizeof(double)) GTEST_SKIP() << "Scalar is double";
  std::string buf;
  AppendDoubles(&buf, Eigen::VectorXd::Constant(3, 1e300));
  std::string_view in = buf;
  absl::StatusOr<Vector> out = ReadVector(&in);
  EXPECT_EQ(out.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(out.status().message().find("outside the range"), std::string::npos) << out.status();
  EXPECT_EQ(in.size(), buf.size()) << "nothing consumed";
}

TEST(SerializeTest, MixedItemsRoundTripInOrder) {
  std::string buf;
  AppendScalar(&buf, -0.0);
  AppendInt(&buf, std::numeric_limits<int64_t>::min());
  AppendString(&buf, std::string("actor\0v1", 8));
  AppendVector(&buf, Vector());
  AppendScalar(&buf, std::numeric_limits<double>::denorm_min());
  std::string_view in = buf;
  absl::StatusOr<double> s = ReadScalar(&in);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(std::bit_cast<uint64_t>(*s), std::bit_cast<uint64_t>(-0.0));
  absl::StatusOr<int64_t> i = ReadInt(&in);
  ASSERT_TRUE(i.ok());
  EXPECT_EQ(*i, std::numeric_limits<int64_t>::min());
  absl::StatusOr<std::string> str = ReadString(&in);
  ASSERT_TRUE(str.ok());
  EXPECT_EQ(*str, std::string("actor\0v1", 8));
  absl::StatusOr<Vector> v = ReadVector(&in);
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(v->size(), 0);
  s = ReadScalar(&in);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(*s, std::numeric_limits<double>::denorm_min());
  EXPECT_TRUE(in.empty());
}

TEST(SerializeTest, EncodingIsLittleEndian) {
  std::string buf;
  AppendInt(&buf, 0x0102030405060708LL);
  ASSERT_EQ(buf.size(), 10u);
  EXPECT_EQ(static_cast<unsigned char>(buf[0]), 0xA5);
  EXPECT_EQ(buf[1], 'i');
  EXPECT_EQ(buf[2], 0x08);
  EXPECT_EQ(buf[9], 0x01);
}

TEST(SerializeTest, EveryTruncationFailsAndConsumesNothing) {
  Vector v(3);
  v << 1.0, -0.0, 2.5;
  std::string buf;
  AppendVector(&buf, v);
  for (size_t len = 0; len < buf.size(); ++len) {
    std::string_view in(buf.data(), len);
    absl::StatusOr<Vector> out = ReadVector(&in);
    ASSERT_FALSE(out.ok()) << "prefix of " << len << " bytes";
    EXPECT_EQ(out.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(out.status().message().find("truncated"), std::string_view::npos)
        << out.status().message();
    EXPECT_EQ(in.size(), len);
  }
  std::string sbuf;
  AppendString(&sbuf, "hello");
  std::string_view in(sbuf.data(), sbuf.size() - 1);
  EXPECT_FALSE(ReadString(&in).ok());
  std::string dbuf;
  AppendScalar(&dbuf, 1.0);
  in = std::string_view(dbuf.data(), 9);
  EXPECT_FALSE(ReadScalar(&in).ok());
}

TEST(SerializeTest, TagMismatchAndBadMagicFail) {
  std::string buf;
  AppendVector(&buf, Vector::Ones(2));
  std::string_view in = buf;
  absl::StatusOr<double> s = ReadScalar(&in);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("tag mismatch"), std::string_view::npos);
  EXPECT_EQ(in.size(), buf.size());
  buf[0] = 'x';
  in = buf;
  absl::StatusOr<Vector> v = ReadVector(&in);
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.status().message().find("magic"), std::string_view::npos);
}

TEST(SerializeTest, HugeDeclaredLengthFailsWithoutAllocating) {
  std::string buf;
  AppendVector(&buf, Vector::Ones(1));
  for (int i = 2; i < 10; ++i) buf[i] = static_cast<char>(0xFF);  // count = 2^64 - 1
  std::string_view in = buf;
  absl::StatusOr<Vector> v = ReadVector(&in);
  ASSERT_FALSE(v.ok());
  EXPECT_NE(v.status().message().find("truncated"), std::string_view::npos);
}

}  // namespace
}  // namespace scfl::nn
