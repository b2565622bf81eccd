# scfl_unit_tests(MODULE LABEL): one GoogleTest binary per core module, from tests/unit/MODULE/*_test.cc.
function(scfl_unit_tests module label)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/${module}/*_test.cc)
  if(NOT srcs)
    return()
  endif()
  add_executable(${module}_tests ${srcs})
  target_link_libraries(${module}_tests PRIVATE scfl_${module} scfl_experiment GTest::gtest_main GTest::gmock)
  target_compile_definitions(${module}_tests PRIVATE
    SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SCFL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(${module}_tests PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
endfunction()

scfl_unit_tests(env env)
scfl_unit_tests(nn learning)
scfl_unit_tests(rl learning)
scfl_unit_tests(align learning)
scfl_unit_tests(baselines learning)
scfl_unit_tests(experiment experiment)
scfl_unit_tests(cli cli)
if(TARGET cli_tests)
  add_dependencies(cli_tests scfl)  # the binary test runs build/bin/scfl
endif()
