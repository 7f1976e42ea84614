# Fails when any C/C++ source of the project differs from clang-format's output.
file(GLOB_RECURSE files
  ${SRC}/kernels/*.cpp ${SRC}/kernels/*.h ${SRC}/graph/*.cpp ${SRC}/graph/*.h
  ${SRC}/models/*.cpp ${SRC}/models/*.h ${SRC}/diffusion/*.cpp ${SRC}/diffusion/*.h
  ${SRC}/tools/*.cpp ${SRC}/tools/*.h ${SRC}/tests/*.cpp ${SRC}/tests/*.h
  ${SRC}/perf/*.cpp ${SRC}/include/*.h ${SRC}/examples/*.c)
set(bad "")
foreach(f ${files})
  execute_process(COMMAND ${CLANG_FORMAT} --dry-run --Werror ${f}
                  RESULT_VARIABLE rc OUTPUT_QUIET ERROR_QUIET)
  if(NOT rc EQUAL 0)
    list(APPEND bad ${f})
  endif()
endforeach()
if(bad)
  string(REPLACE ";" "\n  " msg "${bad}")
  message(FATAL_ERROR "not clang-formatted (run tools/format.sh):\n  ${msg}")
endif()
list(LENGTH files n)
message(STATUS "${n} files formatted")
