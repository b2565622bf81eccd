# The Python client's gRPC stubs, generated at build time into build/python by Debian's protoc and
# grpc_python_plugin (protobuf-compiler, protobuf-compiler-grpc: the same versions as the
# python3-protobuf and python3-grpcio runtimes). The health proto is compiled as
# grpc_health/v1/health.proto (the module path grpcio-health-checking uses), not grpc/health/v1:
# a generated top-level `grpc` package would shadow grpcio's own.
find_program(SCFL_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT SCFL_GRPC_PYTHON_PLUGIN)
  message(STATUS "grpc_python_plugin not found: no Python client stubs")
  return()
endif()
set(SCFL_PYTHON_STUBS ${CMAKE_BINARY_DIR}/python CACHE INTERNAL "Generated Python stubs")
set(py_out ${SCFL_PYTHON_STUBS})
set(health_dir ${CMAKE_CURRENT_BINARY_DIR}/protos/grpc_health/v1)
set(protos ${PROJECT_SOURCE_DIR}/protos)
set(outs)
foreach(name common env learner federation)
  list(APPEND outs ${py_out}/scfl/v1/${name}_pb2.py ${py_out}/scfl/v1/${name}_pb2.pyi
       ${py_out}/scfl/v1/${name}_pb2_grpc.py)
endforeach()
list(APPEND outs ${py_out}/grpc_health/v1/health_pb2.py ${py_out}/grpc_health/v1/health_pb2_grpc.py)
add_custom_command(
  OUTPUT ${outs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${py_out} ${health_dir}
  COMMAND ${CMAKE_COMMAND} -E copy ${protos}/grpc/health/v1/health.proto ${health_dir}/health.proto
  COMMAND protobuf::protoc --proto_path=${protos} --python_out=${py_out} --pyi_out=${py_out}
          --grpc_python_out=${py_out} --plugin=protoc-gen-grpc_python=${SCFL_GRPC_PYTHON_PLUGIN}
          scfl/v1/common.proto scfl/v1/env.proto scfl/v1/learner.proto scfl/v1/federation.proto
  COMMAND protobuf::protoc --proto_path=${CMAKE_CURRENT_BINARY_DIR}/protos --python_out=${py_out}
          --grpc_python_out=${py_out} --plugin=protoc-gen-grpc_python=${SCFL_GRPC_PYTHON_PLUGIN}
          grpc_health/v1/health.proto
  DEPENDS ${protos}/scfl/v1/common.proto ${protos}/scfl/v1/env.proto
          ${protos}/scfl/v1/learner.proto ${protos}/scfl/v1/federation.proto
          ${protos}/grpc/health/v1/health.proto
  COMMENT "Python stubs of protos/ into ${py_out}")
add_custom_target(scfl_python_stubs ALL DEPENDS ${outs})
