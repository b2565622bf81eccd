// Files for the tests of core/common's writers: a fresh folder under the test's temporary
// directory, a file's bytes.
#ifndef SCFL_TESTS_UNIT_COMMON_TEMP_FILES_H_
#define SCFL_TESTS_UNIT_COMMON_TEMP_FILES_H_

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "gtest/gtest.h"

namespace scfl::testing {

// The bytes of the file at `path` ("" when it cannot be read).
inline std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// An empty folder TempDir()/scfl_<name> (removed first if it exists).
inline std::string FreshFolder(const std::string& name) {
  const std::string dir = ::testing::TempDir() + "/scfl_" + name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace scfl::testing

#endif  // SCFL_TESTS_UNIT_COMMON_TEMP_FILES_H_
