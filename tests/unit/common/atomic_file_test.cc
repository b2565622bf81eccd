// WriteFileAtomically: the new bytes replace the old ones whole, a failed write leaves the old
// file and no temporary behind; TruncateFile cuts a log back and refuses to grow one.
#include "core/common/atomic_file.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/unit/common/temp_files.h"

namespace scfl {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

std::string Read(const std::string& path) { return testing::ReadBytes(path); }
std::string Fresh(const std::string& name) { return testing::FreshFolder("atomic_" + name); }

int Entries(const std::string& dir) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir)) n += e.is_regular_file() ? 1 : 0;
  return n;
}

TEST(AtomicFileTest, ReplacesTheWholeFileAndLeavesNoTemporary) {
  const std::string dir = Fresh("replace");
  const std::string path = dir + "/state.ckpt";
  ASSERT_TRUE(WriteFileAtomically(path, std::string(1000, 'a')).ok());
  ASSERT_TRUE(WriteFileAtomically(path, std::string("b\0c", 3)).ok());
  EXPECT_EQ(Read(path), std::string("b\0c", 3));
  EXPECT_EQ(Entries(dir), 1);
}

TEST(AtomicFileTest, AFailedWriteLeavesTheOldFile) {
  const std::string dir = Fresh("fail");
  const std::string path = dir + "/missing_folder/state.ckpt";
  absl::Status s = WriteFileAtomically(path, "x");
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr(path));
  // A folder where the file should be: the rename fails, the folder stays, no temporary is left.
  const std::string blocked = dir + "/blocked";
  fs::create_directories(blocked + "/inside");
  s = WriteFileAtomically(blocked, "x");
  EXPECT_FALSE(s.ok());
  EXPECT_TRUE(fs::is_directory(blocked));
  EXPECT_EQ(Entries(dir), 0);
}

TEST(AtomicFileTest, TruncateCutsBackAndRefusesToGrow) {
  const std::string dir = Fresh("truncate");
  const std::string path = dir + "/episodes.csv";
  ASSERT_TRUE(WriteFileAtomically(path, "header\nrow1\nrow2\n").ok());
  ASSERT_TRUE(TruncateFile(path, 12).ok());
  EXPECT_EQ(Read(path), "header\nrow1\n");
  absl::Status s = TruncateFile(path, 100);
  EXPECT_THAT(s.message(), HasSubstr("fewer than"));
  EXPECT_EQ(Read(path), "header\nrow1\n");
  EXPECT_FALSE(TruncateFile(dir + "/none", 0).ok());
  EXPECT_TRUE(SyncFile(path).ok());
}

}  // namespace
}  // namespace scfl
