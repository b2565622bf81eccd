# Fuzz harnesses (tests/fuzz/*_fuzz.cc, docs/reliability.md "Fuzzing"), label `fuzz`.
#  - Main build (g++): NAME_replay = the harness + standalone_main.cc: its seeds and a bounded count
#    of random mutations, seconds per harness (ctest -L fuzz).
#  - -DSCFL_FUZZ=ON with clang (the `fuzz` preset, build-fuzz/): fuzz_NAME = the harness with
#    libFuzzer, ASan and UBSan; ctest -L fuzz runs each 20,000 iterations from its seeds, and
#    scripts/fuzz.sh runs 1,000,000 each.
set(SCFL_FUZZ_HARNESSES convert env_requests federation_requests learner_requests scenario_json
    config_yaml)
set(SCFL_FUZZ_RUNS 20000 CACHE STRING "libFuzzer iterations per harness in ctest (SCFL_FUZZ)")
set(SCFL_FUZZ_REPLAY_RUNS 3000 CACHE STRING "Mutations per harness in ctest (main build)")
# What each harness links (no more, so that the instrumented build compiles only what it fuzzes).
set(SCFL_FUZZ_DEPS_convert scfl_service_common)
set(SCFL_FUZZ_DEPS_env_requests scfl_env_service)
set(SCFL_FUZZ_DEPS_federation_requests scfl_federation_service)
set(SCFL_FUZZ_DEPS_learner_requests scfl_learner_service scfl_env_service)
set(SCFL_FUZZ_DEPS_scenario_json scfl_experiment)
set(SCFL_FUZZ_DEPS_config_yaml scfl_experiment)
add_custom_target(fuzz_all)
foreach(h ${SCFL_FUZZ_HARNESSES})
  if(SCFL_FUZZ)
    set(target fuzz_${h})
    add_executable(${target} ${CMAKE_CURRENT_SOURCE_DIR}/${h}_fuzz.cc)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
    target_compile_definitions(${target} PRIVATE SCFL_LIBFUZZER)
  else()
    set(target fuzz_${h}_replay)
    add_executable(${target} ${CMAKE_CURRENT_SOURCE_DIR}/${h}_fuzz.cc
                   ${CMAKE_CURRENT_SOURCE_DIR}/standalone_main.cc)
  endif()
  target_link_libraries(${target} PRIVATE ${SCFL_FUZZ_DEPS_${h}} nlohmann_json::nlohmann_json)
  target_compile_definitions(${target} PRIVATE SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(fuzz_all ${target})
  if(SCFL_FUZZ)
    # The corpus starts from the harness's own seeds (FuzzSeeds, LLVMFuzzerInitialize).
    set(corpus ${CMAKE_CURRENT_BINARY_DIR}/corpus/${h})
    add_test(NAME Fuzz.${h}
             COMMAND ${CMAKE_COMMAND} -E env ASAN_OPTIONS=detect_leaks=0
                     $<TARGET_FILE:${target}> -runs=${SCFL_FUZZ_RUNS} -max_len=65536
                     -timeout=10 -rss_limit_mb=4096 ${corpus})
    set_tests_properties(Fuzz.${h} PROPERTIES LABELS fuzz TIMEOUT 600)
    file(MAKE_DIRECTORY ${corpus})
  else()
    # The config harness parses each input twice and round-trips it (~5 ms): a third of the count.
    set(runs ${SCFL_FUZZ_REPLAY_RUNS})
    if(h STREQUAL config_yaml)
      math(EXPR runs "${SCFL_FUZZ_REPLAY_RUNS} / 3")
    endif()
    add_test(NAME Fuzz.${h}.Replay COMMAND ${target} --runs ${runs})
    set_tests_properties(Fuzz.${h}.Replay PROPERTIES LABELS fuzz TIMEOUT 300)
  endif()
endforeach()
