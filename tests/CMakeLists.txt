# scfl_unit_tests(MODULE LABEL): one GoogleTest binary per core module, from tests/unit/MODULE/*_test.cc.
function(scfl_unit_tests module label)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/${module}/*_test.cc)
  if(NOT srcs)
    return()
  endif()
  add_executable(${module}_tests ${srcs})
  target_link_libraries(${module}_tests PRIVATE scfl_experiment GTest::gtest_main GTest::gmock)
  if(TARGET scfl_${module})
    target_link_libraries(${module}_tests PRIVATE scfl_${module})
  endif()
  target_compile_definitions(${module}_tests PRIVATE
    SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SCFL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(${module}_tests PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
endfunction()

scfl_unit_tests(common common)
scfl_unit_tests(env env)
scfl_unit_tests(nn learning)
scfl_unit_tests(rl learning)
scfl_unit_tests(align learning)
scfl_unit_tests(baselines learning)
scfl_unit_tests(experiment experiment)
scfl_unit_tests(cli cli)
# Outcome tests of learning (reward schemes, a small task that must learn, frozen evaluation).
scfl_unit_tests(learning learning)
# The learning report's statistics (scripts/learning_report.py) on hand-made evaluations.
find_package(Python3 COMPONENTS Interpreter)
if(Python3_Interpreter_FOUND)
  add_test(NAME LearningReport.PairedIntervalsMatchHandValues
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/scripts/learning_report_test.py
                   ${PROJECT_SOURCE_DIR})
  set_tests_properties(LearningReport.PairedIntervalsMatchHandValues PROPERTIES LABELS learning)
endif()
if(TARGET cli_tests)
  # The binary tests run build/bin/scfl and every service binary's --version.
  add_dependencies(cli_tests scfl scfl-env scfl-learner scfl-federation)
endif()

# Service classes and adapters (tests/unit/services), label `services`.
file(GLOB service_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/services/*_test.cc)
if(service_test_srcs AND TARGET scfl_federation_service AND TARGET scfl_env_service
   AND TARGET scfl_learner_service)
  add_executable(services_tests ${service_test_srcs})
  target_link_libraries(services_tests PRIVATE scfl_platform scfl_env_service scfl_learner_service
                        scfl_federation_service GTest::gtest_main GTest::gmock)
  target_compile_definitions(services_tests PRIVATE
    SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SCFL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  gtest_discover_tests(services_tests PROPERTIES LABELS services DISCOVERY_TIMEOUT 60)
endif()

# The run driver's pieces that need no process (progress line and summary), label `services`.
file(GLOB platform_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/platform/*_test.cc)
if(platform_test_srcs AND TARGET scfl_platform)
  add_executable(platform_tests ${platform_test_srcs})
  target_link_libraries(platform_tests PRIVATE scfl_platform GTest::gtest_main GTest::gmock)
  gtest_discover_tests(platform_tests PROPERTIES LABELS services DISCOVERY_TIMEOUT 60)
endif()

# The platform over real loopback sockets and processes (tests/integration), label `integration`.
file(GLOB integration_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/integration/*_test.cc)
if(integration_test_srcs AND TARGET scfl_platform)
  add_executable(integration_tests ${integration_test_srcs})
  target_link_libraries(integration_tests PRIVATE scfl_platform GTest::gtest_main GTest::gmock)
  target_compile_definitions(integration_tests PRIVATE
    SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SCFL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  add_dependencies(integration_tests scfl scfl-env scfl-learner scfl-federation)
  gtest_discover_tests(integration_tests PROPERTIES LABELS integration DISCOVERY_TIMEOUT 60)
endif()

# Deployment: the Python client against a real scfl-env (tests/deploy), label `deploy`. They need
# Debian's python3 with python3-grpcio and python3-protobuf (scripts/install-deps.sh).
find_program(SCFL_DEBIAN_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(SCFL_DEBIAN_PYTHON AND TARGET scfl_python_stubs)
  execute_process(COMMAND ${SCFL_DEBIAN_PYTHON} -c "import grpc, google.protobuf"
                  RESULT_VARIABLE _grpc_rc OUTPUT_QUIET ERROR_QUIET)
  if(_grpc_rc EQUAL 0)
    add_test(NAME Deploy.PythonClientAgainstScflEnv
             COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/python_client_test.py
                     ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${SCFL_PYTHON_STUBS})
    set_tests_properties(Deploy.PythonClientAgainstScflEnv PROPERTIES LABELS deploy TIMEOUT 300)
    # ScflParallelEnv against PettingZoo's parallel_api_test / parallel_seed_test checks.
    add_test(NAME Deploy.ParallelEnvPettingZooApiContract
             COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/parallel_env_api_test.py
                     ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${SCFL_PYTHON_STUBS})
    set_tests_properties(Deploy.ParallelEnvPettingZooApiContract PROPERTIES LABELS deploy TIMEOUT 300)
    add_test(NAME Deploy.ReflectionOnlyWithTheFlag
             COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/reflection_test.py
                     ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${SCFL_PYTHON_STUBS})
    set_tests_properties(Deploy.ReflectionOnlyWithTheFlag PROPERTIES LABELS deploy TIMEOUT 120)
    # The outside PPO reference (clients/python/examples/train_ppo.py): skipped (77) without
    # Debian's python3-torch, an optional dependency.
    add_test(NAME Deploy.TrainPpoReferenceAgainstScflEnv
             COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/train_ppo_test.py
                     ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${SCFL_PYTHON_STUBS})
    set_tests_properties(Deploy.TrainPpoReferenceAgainstScflEnv PROPERTIES
                         LABELS deploy TIMEOUT 300 SKIP_RETURN_CODE 77)
  else()
    message(STATUS "python3-grpcio / python3-protobuf missing: no Python client test")
  endif()
endif()
# deploy/docker-compose.yml checked and its topology run as local processes from its own commands;
# every Grafana panel query evaluated by Debian's prometheus against a live run (each test prints
# SKIP and is reported skipped where python3-yaml, prometheus or python3-grpcio is missing).
if(SCFL_DEBIAN_PYTHON AND TARGET scfl_platform)
  add_test(NAME Deploy.ComposeStackRunsAsLocalProcesses
           COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/compose_local_test.py
                   ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY})
  add_test(NAME Deploy.EveryDashboardQueryReturnsDataFromALiveRun
           COMMAND ${SCFL_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/dashboard_test.py
                   ${PROJECT_SOURCE_DIR} ${CMAKE_RUNTIME_OUTPUT_DIRECTORY} ${SCFL_PYTHON_STUBS})
  set_tests_properties(Deploy.ComposeStackRunsAsLocalProcesses
                       Deploy.EveryDashboardQueryReturnsDataFromALiveRun
                       PROPERTIES LABELS deploy TIMEOUT 300 RUN_SERIAL TRUE SKIP_RETURN_CODE 77)
endif()

# Experiments (label `experiments`): scfl sweep / scfl report (tests/unit/cli/experiments) and
# make run's job on the smoke config (tests/scripts/make_run_test.sh), a sweep killed with SIGKILL
# and resumed (tests/scripts/sweep_kill_test.sh).
file(GLOB experiments_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/unit/cli/experiments/*_test.cc)
if(experiments_test_srcs AND TARGET scfl_cli)
  add_executable(experiments_tests ${experiments_test_srcs})
  target_link_libraries(experiments_tests PRIVATE scfl_cli GTest::gtest_main GTest::gmock)
  target_compile_definitions(experiments_tests PRIVATE
    SCFL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SCFL_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}")
  add_dependencies(experiments_tests scfl)  # the sweep tests run build/bin/scfl
  gtest_discover_tests(experiments_tests PROPERTIES LABELS experiments DISCOVERY_TIMEOUT 60)
  add_test(NAME Experiments.MakeRunJobOnTheSmokeConfig
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scripts/make_run_test.sh ${PROJECT_SOURCE_DIR}
                   ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/scfl)
  set_tests_properties(Experiments.MakeRunJobOnTheSmokeConfig PROPERTIES LABELS experiments)
  add_test(NAME Experiments.KilledSweepResumesToTheSameReport
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scripts/sweep_kill_test.sh ${PROJECT_SOURCE_DIR}
                   ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}/scfl)
  set_tests_properties(Experiments.KilledSweepResumesToTheSameReport PROPERTIES LABELS experiments)
endif()

# Fuzz harnesses (tests/fuzz), label `fuzz`: replay builds here, libFuzzer ones with -DSCFL_FUZZ=ON.
if(TARGET scfl_platform)
  add_subdirectory(fuzz)
endif()

# Allocation counts of the hot path (tests/alloc): malloc interposed by bench/alloc_counter.cc.
add_executable(alloc_tests ${CMAKE_CURRENT_SOURCE_DIR}/alloc/hot_path_alloc_test.cc
               ${PROJECT_SOURCE_DIR}/bench/alloc_counter.cc
               ${PROJECT_SOURCE_DIR}/bench/hot_path_allocations.cc)
target_link_libraries(alloc_tests PRIVATE scfl_experiment GTest::gtest_main)
gtest_discover_tests(alloc_tests PROPERTIES LABELS experiment DISCOVERY_TIMEOUT 60)
