// BackgroundWriter: the jobs land in order (the last one wins), a job's files are synced first, the
// destructor finishes what was submitted, and after a failure nothing more is written and every
// later call reports the first error.
#include "core/common/background_writer.h"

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
std::string Fresh(const std::string& name) { return testing::FreshFolder("bgw_" + name); }

TEST(BackgroundWriterTest, JobsLandInOrderAndTheLastWins) {
  const std::string dir = Fresh("order");
  const std::string log = dir + "/episodes.csv";
  std::ofstream(log) << "a,b\n";
  BackgroundWriter w;
  for (int i = 0; i < 50; ++i) {
    ASSERT_TRUE(w.Submit({log}, dir + "/resume.state", "state " + std::to_string(i)).ok()) << i;
    ASSERT_TRUE(w.Submit({}, dir + "/other", std::string(1000 + i, 'x')).ok()) << i;
  }
  ASSERT_TRUE(w.Flush().ok());
  EXPECT_EQ(Read(dir + "/resume.state"), "state 49");
  EXPECT_EQ(Read(dir + "/other").size(), 1049u);
  // No temporary file is left behind.
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 3);
}

// A job's obsolete files (an older replay log) go once its state is written, not before, and not
// when the write fails.
TEST(BackgroundWriterTest, ObsoleteFilesAreRemovedAfterTheWriteOnly) {
  const std::string dir = Fresh("remove");
  std::ofstream(dir + "/replay.0.log") << "old";
  std::ofstream(dir + "/replay.1.log") << "older";
  {
    BackgroundWriter w;
    ASSERT_TRUE(w.Submit({}, dir + "/resume.state", "state",
                         {dir + "/replay.0.log", dir + "/gone.log"})
                    .ok());
    ASSERT_TRUE(w.Flush().ok());
  }
  EXPECT_EQ(Read(dir + "/resume.state"), "state");
  EXPECT_FALSE(fs::exists(dir + "/replay.0.log"));
  EXPECT_TRUE(fs::exists(dir + "/replay.1.log"));
  BackgroundWriter w;
  ASSERT_TRUE(w.Submit({}, dir + "/missing/resume.state", "state", {dir + "/replay.1.log"}).ok());
  EXPECT_FALSE(w.Flush().ok());
  EXPECT_TRUE(fs::exists(dir + "/replay.1.log"));
}

TEST(BackgroundWriterTest, TheDestructorFinishesWhatWasSubmitted) {
  const std::string dir = Fresh("dtor");
  {
    BackgroundWriter w;
    ASSERT_TRUE(w.Submit({}, dir + "/a", std::string(3 << 20, 'a')).ok());
    ASSERT_TRUE(w.Submit({}, dir + "/b", "b").ok());
  }
  EXPECT_EQ(Read(dir + "/a").size(), static_cast<size_t>(3 << 20));
  EXPECT_EQ(Read(dir + "/b"), "b");
}

TEST(BackgroundWriterTest, AFailureIsReportedAgainAndStopsLaterWrites) {
  const std::string dir = Fresh("fail");
  BackgroundWriter w;
  ASSERT_TRUE(w.Submit({}, dir + "/missing/resume.state", "x").ok());  // fails on the thread
  absl::Status flushed = w.Flush();
  EXPECT_EQ(flushed.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(flushed.message(), HasSubstr(dir + "/missing/resume.state"));
  absl::Status later = w.Submit({}, dir + "/ok", "y");
  EXPECT_EQ(later, flushed);
  EXPECT_EQ(w.Flush(), flushed);
  EXPECT_FALSE(fs::exists(dir + "/ok"));
  // A log that cannot be synced fails its job before the target is touched.
  BackgroundWriter v;
  ASSERT_TRUE(v.Submit({dir + "/no_such_log"}, dir + "/state", "z").ok());
  EXPECT_THAT(v.Flush().message(), HasSubstr("no_such_log"));
  EXPECT_FALSE(fs::exists(dir + "/state"));
}

}  // namespace
}  // namespace scfl
