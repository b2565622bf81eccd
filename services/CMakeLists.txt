# The gRPC platform. services/common: the shared adapters (proto <-> domain conversions, status
# mapping, server bootstrap with health checking, reflection, SIGTERM and a metrics exposer, client
# deadlines). services/{env,learner,federation}: one service class each over the proto messages
# (lib scfl_NAME_service) plus its binary scfl-NAME (main.cc). services/platform: the run driver and
# the in-process / gRPC bindings `scfl run` uses (lib scfl_platform).
set(SCFL_SERVICE_DEPS scfl_experiment scfl_proto gRPC::grpc++ gRPC::grpc++_reflection
    prometheus-cpp::core prometheus-cpp::pull CLI11::CLI11 ${SCFL_ABSL} absl::synchronization)

file(GLOB common_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/common/*.cc)
if(NOT common_srcs)
  return()  # the platform is being written; nothing to build yet
endif()
add_library(scfl_service_common STATIC ${common_srcs})
target_include_directories(scfl_service_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(scfl_service_common PUBLIC ${SCFL_SERVICE_DEPS})

# scfl_service(NAME): lib scfl_NAME_service from services/NAME/*.cc without main.cc, and scfl-NAME.
function(scfl_service name)
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/*.cc)
  list(REMOVE_ITEM srcs ${CMAKE_CURRENT_SOURCE_DIR}/${name}/main.cc)
  if(NOT srcs)
    return()
  endif()
  add_library(scfl_${name}_service STATIC ${srcs})
  target_link_libraries(scfl_${name}_service PUBLIC scfl_service_common)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}/main.cc)
    add_executable(scfl-${name} ${name}/main.cc)
    target_link_libraries(scfl-${name} PRIVATE scfl_${name}_service)
  endif()
endfunction()

scfl_service(env)
scfl_service(learner)
scfl_service(federation)

file(GLOB platform_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/platform/*.cc)
if(platform_srcs AND TARGET scfl_env_service AND TARGET scfl_learner_service
   AND TARGET scfl_federation_service)
  find_package(OpenSSL REQUIRED)  # the throw-away credentials of a distributed run
  add_library(scfl_platform STATIC ${platform_srcs})
  target_link_libraries(scfl_platform PUBLIC scfl_env_service scfl_learner_service
                        scfl_federation_service OpenSSL::Crypto)
endif()
